/* Native pose solver: the whole of host.localizer.solver.solve_batch for one pose at a
 * time, in the numpy reference's order of operations (solver.py, p3p.py, intrinsics.py,
 * gauss_newton.py, refine.py):
 *
 *   checks of the input -> undistortion (Newton inversion of the Bouguet model) ->
 *   bearings -> well-spread triple -> collinearity test -> side lengths, visual cosines,
 *   Grunert's quartic (Ferrari in complex arithmetic, numpy's complex operations) ->
 *   the P3P back end of _p3p_kernel.c -> reprojection of every root -> selection
 *   (4+ landmarks: refine the best and a close runner-up, keep the lower cost, the prior
 *   breaks ties; 3 landmarks: the prior decides) -> retry flag for the SQPnP global
 *   start -> information matrix and covariance sigma^2 (J^T J)^-1.
 *
 * What stays in Python: OpenCV's SQPnP for the flagged poses (loc_retry refines its
 * start and keeps it if it ends lower), the companion-matrix eigenvalues of a quartic
 * whose Ferrari roots do not check out (the pose is flagged for the numpy path), and the
 * eigen-decomposition of an ill-conditioned information matrix (flagged likewise).
 * One output row of O_SIZE doubles per pose; the offsets are mirrored in solve_native.py.
 */
#include <complex.h>
#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "_loc_native.h"

enum {
    O_OK = 0, O_ERR = 1, O_SEL = 2, O_CHOSEN = 3, O_NCAND = 4, O_RETRY = 5, O_FALLBACK = 6,
    O_COVSLOW = 7, O_GLOBAL = 8, O_RMS = 9, O_RUNNER = 10, O_TRI = 11, O_R = 14, O_C = 23,
    O_H = 26, O_COV = 62, O_CVALID = 98, O_CPOS = 102, O_CROT = 114, O_CAXIS = 150,
    O_CDIST = 162, O_CREPROJ = 174, O_SIZE = 178
};
enum { SEL_UNIQUE = 0, SEL_LANDMARKS = 1, SEL_PRIOR = 2, SEL_AMBIGUOUS = 3, SEL_NONE = -1 };
enum { E_NONE = 0, E_WORLD = 1, E_PIXELS = 2, E_UNDISTORT = 3, E_COLLINEAR = 4,
       E_NOROOT = 5, E_AMBIGUOUS = 6 };

int loc_layout(void) { return O_SIZE; }

/* ------------------------------------------------ complex numbers, numpy's way */
typedef struct { double re, im; } cx;

static cx C(double re, double im) { cx z = {re, im}; return z; }
static cx R_(double x) { return C(x, 0.0); }                 /* float -> complex */
static cx cadd(cx a, cx b) { return C(a.re + b.re, a.im + b.im); }
static cx csub(cx a, cx b) { return C(a.re - b.re, a.im - b.im); }
static cx cneg(cx a) { return C(-a.re, -a.im); }
static cx cmul(cx a, cx b) { return C(a.re * b.re - a.im * b.im, a.re * b.im + a.im * b.re); }
static cx cdiv(cx a, cx b)                                   /* numpy's (Smith's) division */
{
    const double br = fabs(b.re), bi = fabs(b.im);
    if (br >= bi) {
        if (br == 0 && bi == 0) return C(a.re / br, a.im / br);
        const double rat = b.im / b.re, scl = 1.0 / (b.re + b.im * rat);
        return C((a.re + a.im * rat) * scl, (a.im - a.re * rat) * scl);
    }
    const double rat = b.re / b.im, scl = 1.0 / (b.im + b.re * rat);
    return C((a.re * rat + a.im) * scl, (a.im * rat - a.re) * scl);
}
static double cabs_(cx a) { return hypot(a.re, a.im); }
static cx csqrt_(cx a)
{
    double complex z = csqrt(a.re + a.im * I);
    return C(creal(z), cimag(z));
}
static cx ccbrt_(cx a)                                       /* a ** (1/3) */
{
    if (a.re == 0.0 && a.im == 0.0) return C(0.0, 0.0);
    double complex z = cpow(a.re + a.im * I, 1.0 / 3.0);
    return C(creal(z), cimag(z));
}

/* All roots of the quartic coef[5] (highest power first), as p3p.quartic_roots: real
 * parts v[4] and near-real flags.  Returns 0, or 1 when Ferrari's roots do not check out
 * (numpy then uses the companion matrix: the pose goes to the numpy path). */
static int quartic(const double *coef, double *v, double *nearf)
{
    double scale = fabs(coef[0]);            /* (a NaN coefficient fails `ok` below) */
    for (int i = 1; i < 5; i++) scale = fmax(scale, fabs(coef[i]));
    double c[5];
    for (int i = 0; i < 5; i++) c[i] = coef[i] / (scale > 0 ? scale : 1.0);
    int ok = fabs(c[0]) > 1e-12;
    for (int i = 0; i < 5; i++) ok = ok && isfinite(c[i]);
    if (!ok) {
        for (int j = 0; j < 4; j++) { v[j] = NAN; nearf[j] = 0.0; }
        return 0;
    }
    const double a = c[1] / c[0], b = c[2] / c[0], cc = c[3] / c[0], d = c[4] / c[0];
    const double p = b - 0.375 * a * a;
    const double q = cc - 0.5 * a * b + 0.125 * pow(a, 3);
    const double r = d - 0.25 * a * cc + a * a * b / 16.0 - 3.0 * pow(a, 4) / 256.0;
    const double B = 0.25 * p * p - r;
    const double P = B - p * p / 3.0;
    const double Q = 2.0 * pow(p, 3) / 27.0 - p * B / 3.0 - q * q / 8.0;
    const cx disc = csqrt_(R_(0.25 * Q * Q + pow(P, 3) / 27.0));
    const cx w1 = cadd(R_(-0.5 * Q), disc), w2 = csub(R_(-0.5 * Q), disc);
    const cx u = ccbrt_(cabs_(w1) >= cabs_(w2) ? w1 : w2);
    const int nz = cabs_(u) > 0;
    const cx m = csub(nz ? csub(u, cdiv(R_(P), cmul(R_(3.0), u))) : R_(0.0), R_(p / 3.0));
    const cx s = csqrt_(cmul(R_(2.0), m));
    const cx kk = cdiv(R_(sqrt(2.0) * q), csqrt_(cabs_(m) > 0 ? m : R_(1.0)));
    const cx base = cadd(R_(2.0 * p), cmul(R_(2.0), m));
    const cx r1 = csqrt_(cneg(cadd(base, kk))), r2 = csqrt_(cneg(csub(base, kk)));
    cx x[4] = {cadd(s, r1), csub(s, r1), cadd(cneg(s), r2), csub(cneg(s), r2)};
    for (int j = 0; j < 4; j++) {
        x[j] = csub(cmul(x[j], R_(0.5)), R_(0.25 * a));
        for (int it = 0; it < 2; it++) {
            const cx f = cadd(cmul(cadd(cmul(cadd(cmul(cadd(x[j], R_(a)), x[j]), R_(b)),
                                             x[j]), R_(cc)), x[j]), R_(d));
            const cx df = cadd(cmul(cadd(cmul(cadd(cmul(R_(4.0), x[j]), R_(3.0 * a)), x[j]),
                                         R_(2.0 * b)), x[j]), R_(cc));
            const cx st = cabs_(df) > 0 ? cdiv(f, df) : R_(0.0);
            x[j] = csub(x[j], st);
        }
    }
    int good = 1;
    for (int j = 0; j < 4; j++) {
        const cx val = cadd(cmul(cadd(cmul(cadd(cmul(cadd(cmul(R_(c[0]), x[j]), R_(c[1])),
                                                     x[j]), R_(c[2])), x[j]), R_(c[3])),
                                      x[j]), R_(c[4]));
        const double ax = cabs_(x[j]);
        const double size = (((fabs(c[0]) * ax + fabs(c[1])) * ax + fabs(c[2])) * ax
                              + fabs(c[3])) * ax + fabs(c[4]);
        good = good && cabs_(val) <= 1e-8 * size;
    }
    if (!good) return 1;
    for (int j = 0; j < 4; j++) {
        v[j] = x[j].re;
        nearf[j] = (fabs(x[j].im) <= 1e-2 * (1.0 + fabs(x[j].re)) && isfinite(x[j].re)) ? 1.0 : 0.0;
    }
    return 0;
}

/* ------------------------------------------------------------ camera model */
static int has_distortion(const cam_t *c)
{
    return c->k1 != 0.0 || c->k2 != 0.0 || c->p1 != 0.0 || c->p2 != 0.0 || c->k3 != 0.0;
}

/* Distorted pixel -> undistorted normalised coordinates (Intrinsics.undistort_normalized:
 * 20 Newton steps at most; NaN where the inverse does not reproduce the input). */
static void undistort(const cam_t *c, double u, double v, double *xo, double *yo)
{
    const double yd = (v - c->cy) / c->fy;
    const double xd = (u - c->cx) / c->fx - c->a * yd;
    if (!has_distortion(c)) { *xo = xd; *yo = yd; return; }
    const double k1 = c->k1, k2 = c->k2, p1 = c->p1, p2 = c->p2, k3 = c->k3;
    double x = xd, y = yd;
    for (int it = 0; it < 20; it++) {
        const double xx = x * x, yy = y * y, xy = x * y, r2 = xx + yy;
        const double radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3));
        double fx = radial * x + 2.0 * p1 * xy + p2 * (r2 + 2.0 * xx);
        double fy = radial * y + p1 * (r2 + 2.0 * yy) + 2.0 * p2 * xy;
        const double drad2 = 2.0 * (k1 + r2 * (2.0 * k2 + 3.0 * k3 * r2));
        const double j00 = radial + xx * drad2 + 2.0 * p1 * y + 6.0 * p2 * x;
        const double j01 = xy * drad2 + 2.0 * p1 * x + 2.0 * p2 * y;
        const double j11 = radial + yy * drad2 + 6.0 * p1 * y + 2.0 * p2 * x;
        fx -= xd;
        fy -= yd;
        const double det = j00 * j11 - j01 * j01;
        const double dx = (j11 * fx - j01 * fy) / det;
        const double dy = (j00 * fy - j01 * fx) / det;
        x = x - dx;
        y = y - dy;
        const double step = fmax(fabs(dx), fabs(dy));
        if (!isfinite(step) || step < 1e-15) break;
    }
    const double xx = x * x, yy = y * y, xy = x * y, r2 = xx + yy;
    const double radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3));
    const double fx = radial * x + 2.0 * p1 * xy + p2 * (r2 + 2.0 * xx);
    const double fy = radial * y + p1 * (r2 + 2.0 * yy) + 2.0 * p2 * xy;
    if (!(fmax(fabs(fx - xd), fabs(fy - yd)) < 1e-10)) { x = NAN; y = NAN; }
    *xo = x;
    *yo = y;
}

/* ---------------------------------------------------------- small helpers */
static double nrm3(const double *a) { return sqrt(a[0] * a[0] + a[1] * a[1] + a[2] * a[2]); }

/* Well-spread triple in the image (solver._choose_triple; first index on ties). */
static void choose_triple(int k, const double *xn, int *t)
{
    if (k == 3) { t[0] = 0; t[1] = 1; t[2] = 2; return; }
    double cx_ = 0.0, cy_ = 0.0;
    for (int i = 0; i < k; i++) { cx_ += xn[2 * i]; cy_ += xn[2 * i + 1]; }
    cx_ /= k;
    cy_ /= k;
    int a = 0, b = 0, c = 0;
    double best = -INFINITY;
    for (int i = 0; i < k; i++) {
        const double dx = xn[2 * i] - cx_, dy = xn[2 * i + 1] - cy_, d = dx * dx + dy * dy;
        if (d > best) { best = d; a = i; }
    }
    best = -INFINITY;
    for (int i = 0; i < k; i++) {
        const double dx = xn[2 * i] - xn[2 * a], dy = xn[2 * i + 1] - xn[2 * a + 1];
        const double d = dx * dx + dy * dy;
        if (d > best) { best = d; b = i; }
    }
    best = -INFINITY;
    const double pax = xn[2 * a], pay = xn[2 * a + 1], pbx = xn[2 * b], pby = xn[2 * b + 1];
    for (int i = 0; i < k; i++) {
        double ar = fabs((pbx - pax) * (xn[2 * i + 1] - pay) - (pby - pay) * (xn[2 * i] - pax));
        if (i == a || i == b) ar = -1.0;
        if (ar > best) { best = ar; c = i; }
    }
    t[0] = a; t[1] = b; t[2] = c;
}

/* Grunert's quartic (p3p.grunert_coefficients). */
static void grunert(const double *abc, const double *cs, double *A)
{
    const double a = abc[0], b = abc[1], c = abc[2];
    const double ca = cs[0], cb = cs[1], cg = cs[2];
    const double a2 = a * a, b2 = b * b, c2 = c * c;
    const double p = (a2 - c2) / b2, q = (a2 + c2) / b2;
    A[0] = (p - 1.0) * (p - 1.0) - 4.0 * c2 / b2 * (ca * ca);
    A[1] = 4.0 * (p * (1.0 - p) * cb - (1.0 - q) * ca * cg + 2.0 * c2 / b2 * (ca * ca) * cb);
    A[2] = 2.0 * (p * p - 1.0 + 2.0 * (p * p) * (cb * cb) + 2.0 * (b2 - c2) / b2 * (ca * ca)
                  - 4.0 * q * ca * cb * cg + 2.0 * (b2 - a2) / b2 * (cg * cg));
    A[3] = 4.0 * (-p * (1.0 + p) * cb + 2.0 * a2 / b2 * (cg * cg) * cb - (1.0 - q) * ca * cg);
    A[4] = (1.0 + p) * (1.0 + p) - 4.0 * a2 / b2 * (cg * cg);
}

static double clip1(double x) { return x < -1.0 ? -1.0 : (x > 1.0 ? 1.0 : x); }

/* Angle of Ra Rb^T (refine.rotation_angle). */
static double rot_angle(const double *Ra, const double *Rb)
{
    double tr = 0.0;
    for (int i = 0; i < 9; i++) tr += Ra[i] * Rb[i];
    return acos(clip1((tr - 1.0) / 2.0));
}

static int all_finite(const double *a, int n)
{
    for (int i = 0; i < n; i++) if (!isfinite(a[i])) return 0;
    return 1;
}

static inline int tri_(int i, int j) { return i * (i + 1) / 2 + j; }

/* sigma^2 (J^T J)^-1 as refine.covariance: unit-diagonal scaling, written-out Cholesky
 * inverse (gauss_newton.inv_spd6), accepted if its diagonal stays below 1e12 / 6.
 * Returns 1 when the numpy eigen-decomposition path is needed (cov left NaN). */
static int covariance(const double *H, double sigma, double *cov)
{
    for (int i = 0; i < 36; i++) cov[i] = NAN;
    if (!all_finite(H, 36)) return 0;
    double d[6], A[21], L[21], inv_d[6], M[21];
    for (int i = 0; i < 6; i++) d[i] = sqrt(fmax(H[7 * i], 1e-300));
    for (int i = 0; i < 6; i++)
        for (int j = 0; j <= i; j++) A[tri_(i, j)] = H[6 * i + j] / d[i] / d[j];
    for (int j = 0; j < 6; j++) {
        double s = A[tri_(j, j)];
        for (int q = 0; q < j; q++) s = s - L[tri_(j, q)] * L[tri_(j, q)];
        s = sqrt(s > 0 ? s : NAN);
        inv_d[j] = 1.0 / s;
        L[tri_(j, j)] = s;
        for (int i = j + 1; i < 6; i++) {
            double v = A[tri_(i, j)];
            for (int q = 0; q < j; q++) v = v - L[tri_(i, q)] * L[tri_(j, q)];
            L[tri_(i, j)] = v * inv_d[j];
        }
    }
    for (int i = 0; i < 6; i++) {
        M[tri_(i, i)] = inv_d[i];
        for (int j = i - 1; j >= 0; j--) {
            double v = L[tri_(i, j)] * M[tri_(j, j)];
            for (int q = j + 1; q < i; q++) v = v + L[tri_(i, q)] * M[tri_(q, j)];
            M[tri_(i, j)] = -v * inv_d[i];
        }
    }
    double inv[36];
    for (int i = 0; i < 6; i++)
        for (int j = 0; j <= i; j++) {
            double v = M[tri_(i, i)] * M[tri_(i, j)];
            for (int q = i + 1; q < 6; q++) v = v + M[tri_(q, i)] * M[tri_(q, j)];
            inv[6 * i + j] = v;
            inv[6 * j + i] = v;
        }
    for (int i = 0; i < 6; i++) {
        const double b = fabs(inv[7 * i]);
        if (!isfinite(b) || !(b < 1e12 / 6.0)) return 1;
    }
    const double s2 = sigma * sigma;
    for (int i = 0; i < 6; i++)
        for (int j = 0; j < 6; j++) cov[6 * i + j] = s2 * (inv[6 * i + j] / d[i] / d[j]);
    return 0;
}

/* J^T J at a pose (refine.information): unit pixel noise. */
static void information(const cam_t *c, int k, const double *W, const double *R,
                        const double *Cp, double *H, double *zeros, double *r, double *J)
{
    double Hg[27];
    loc_terms(c, k, W, zeros, R, Cp, r, J);
    loc_normal_terms(2 * k, J, r, Hg);
    for (int i = 0; i < 6; i++)
        for (int j = 0; j <= i; j++) H[6 * i + j] = H[6 * j + i] = Hg[tri_(i, j)];
}

/* numpy's argsort order for a few keys: NaN last, ties by index. */
static int key_lt(double a, double b) { return !isnan(a) && (isnan(b) || a < b); }

static const double EYE[9] = {1, 0, 0, 0, 1, 0, 0, 0, 1};

#define GN_ARGS 3, 10, 1e-6, 1e-4, 1e-2   /* refine_gn's defaults */

/* ------------------------------------------------------------- one pose */
static void solve_one(const cam_t *c, int k, const double *W, const double *P,
                      const double *pr, double sigma, int refine, double amb, double *o,
                      double *scr)
{
    double *xn = scr, *bear = xn + 2 * k, *rbuf = bear + 3 * k, *zeros = rbuf + 28 * k;
    double *rr = zeros + 2 * k, *JJ = rr + 2 * k;
    for (int i = 0; i < O_SIZE; i++) o[i] = NAN;
    o[O_OK] = 0; o[O_ERR] = E_NONE; o[O_SEL] = SEL_NONE; o[O_CHOSEN] = -1; o[O_NCAND] = 0;
    o[O_RETRY] = 0; o[O_FALLBACK] = 0; o[O_COVSLOW] = 0; o[O_GLOBAL] = 0;
    for (int j = 0; j < 4; j++) o[O_CVALID + j] = 0;
    int err = E_NONE;
    if (!all_finite(W, 3 * k)) err = E_WORLD;
    else if (!all_finite(P, 2 * k)) err = E_PIXELS;
    int fin_ud = 1;
    for (int i = 0; i < k; i++) {
        undistort(c, P[2 * i], P[2 * i + 1], xn + 2 * i, xn + 2 * i + 1);
        if (!isfinite(xn[2 * i]) || !isfinite(xn[2 * i + 1])) fin_ud = 0;
    }
    if (err == E_NONE && !fin_ud) err = E_UNDISTORT;
    for (int i = 0; i < 2 * k; i++) if (!isfinite(xn[i])) xn[i] = 0.0;
    for (int i = 0; i < k; i++) {
        const double x = xn[2 * i], y = xn[2 * i + 1], n = sqrt(x * x + y * y + 1.0);
        bear[3 * i] = x / n; bear[3 * i + 1] = y / n; bear[3 * i + 2] = 1.0 / n;
    }
    int t[3];
    choose_triple(k, xn, t);
    for (int q = 0; q < 3; q++) o[O_TRI + q] = t[q];
    double wt[9], bt[9];
    for (int i = 0; i < 3; i++)
        for (int q = 0; q < 3; q++) {
            wt[3 * i + q] = W[3 * t[i] + q];
            bt[3 * i + q] = bear[3 * t[i] + q];
        }
    if (err == E_NONE) {
        double e1[3], e2[3], cr[3];
        for (int q = 0; q < 3; q++) { e1[q] = wt[3 + q] - wt[q]; e2[q] = wt[6 + q] - wt[q]; }
        cr[0] = e1[1] * e2[2] - e1[2] * e2[1];
        cr[1] = e1[2] * e2[0] - e1[0] * e2[2];
        cr[2] = e1[0] * e2[1] - e1[1] * e2[0];
        const double area = nrm3(cr);
        double size = fmax(fmax(0.0, nrm3(e1)), nrm3(e2));
        size = size * size;
        if (area <= 1e-9 * fmax(size, 1e-300)) err = E_COLLINEAR;
    }
    o[O_ERR] = err;
    if (err != E_NONE) return;

    /* ---- all roots of the triple */
    double abc[3], cs[3], coef[5], v[4], nearf[4];
    {
        double d[3];
        for (int q = 0; q < 3; q++) d[q] = wt[3 + q] - wt[6 + q];
        abc[0] = nrm3(d);
        for (int q = 0; q < 3; q++) d[q] = wt[q] - wt[6 + q];
        abc[1] = nrm3(d);
        for (int q = 0; q < 3; q++) d[q] = wt[q] - wt[3 + q];
        abc[2] = nrm3(d);
        cs[0] = clip1(bt[3] * bt[6] + bt[4] * bt[7] + bt[5] * bt[8]);
        cs[1] = clip1(bt[0] * bt[6] + bt[1] * bt[7] + bt[2] * bt[8]);
        cs[2] = clip1(bt[0] * bt[3] + bt[1] * bt[4] + bt[2] * bt[5]);
    }
    grunert(abc, cs, coef);
    if (quartic(coef, v, nearf)) { o[O_FALLBACK] = 1; return; }
    double validf[4];
    loc_p3p_one(wt, bt, abc, cs, v, nearf, validf, o + O_CDIST, o + O_CPOS, o + O_CROT,
                o + O_CAXIS);
    int valid[4], ncand = 0;
    double creproj[4], fR[4][9], fC[4][3];
    for (int j = 0; j < 4; j++) {
        valid[j] = validf[j] != 0.0;
        ncand += valid[j];
        o[O_CVALID + j] = valid[j];
        memcpy(fR[j], valid[j] ? o + O_CROT + 9 * j : EYE, sizeof fR[j]);
        for (int q = 0; q < 3; q++) fC[j][q] = valid[j] ? o[O_CPOS + 3 * j + q] : 0.0;
        creproj[j] = valid[j] ? sqrt(loc_terms(c, k, W, P, fR[j], fC[j], rr, NULL) / k) : NAN;
        o[O_CREPROJ + j] = creproj[j];
    }
    o[O_NCAND] = ncand;

    /* ---- prior scores */
    const int prior_pos = pr && all_finite(pr, 3), prior_rot = pr && all_finite(pr + 3, 9);
    const int has_prior = prior_pos || prior_rot;
    double pscore[4];
    for (int j = 0; j < 4; j++) {
        if (!valid[j]) { pscore[j] = INFINITY; continue; }
        double dp = 0.0, dr = 0.0;
        if (prior_pos) {
            const double dx = fC[j][0] - pr[0], dy = fC[j][1] - pr[1], dz = fC[j][2] - pr[2];
            dp = (dx * dx + dy * dy + dz * dz) / (pr[12] * pr[12]);
        }
        if (prior_rot) {
            const double q = rot_angle(fR[j], pr + 3) / pr[13];
            dr = q * q;
        }
        pscore[j] = dp + dr;
    }

    /* ---- selection */
    int chosen, sel;
    double Rout[9], Cout[3], Hout[36], rms_best, runner = NAN;
    for (int i = 0; i < 36; i++) Hout[i] = NAN;
    if (k >= 4) {
        int order[4] = {0, 1, 2, 3};
        double key[4];
        for (int j = 0; j < 4; j++) key[j] = valid[j] ? creproj[j] : INFINITY;
        for (int i = 1; i < 4; i++)
            for (int j = i; j > 0 && key_lt(key[order[j]], key[order[j - 1]]); j--) {
                const int tmp = order[j]; order[j] = order[j - 1]; order[j - 1] = tmp;
            }
        const int top[2] = {order[0], order[1]};
        double Rt[2][9], Ct[2][3], Ht[2][36], rms[2];
        for (int s = 0; s < 2; s++) {
            memcpy(Rt[s], fR[top[s]], sizeof Rt[s]);
            memcpy(Ct[s], fC[top[s]], sizeof Ct[s]);
            for (int i = 0; i < 36; i++) Ht[s][i] = NAN;
            rms[s] = valid[top[s]] ? creproj[top[s]] : INFINITY;
        }
        if (refine) {
            int need[2] = {valid[top[0]], valid[top[1]]};
            need[1] = need[1] && creproj[top[1]] < 2.0 * creproj[top[0]] + 1.0;
            for (int s = 0; s < 2; s++) {
                if (!need[s]) continue;
                double R1[9], C1[3], H1[36];
                memcpy(R1, Rt[s], sizeof R1);
                memcpy(C1, Ct[s], sizeof C1);
                const double cst = loc_refine_one(c, k, W, P, R1, C1, H1, rbuf, GN_ARGS);
                if (isfinite(cst)) {
                    memcpy(Rt[s], R1, sizeof R1);
                    memcpy(Ct[s], C1, sizeof C1);
                    memcpy(Ht[s], H1, sizeof H1);
                    rms[s] = sqrt(cst / k);
                }
            }
        }
        for (int s = 0; s < 2; s++) if (!isfinite(rms[s])) rms[s] = INFINITY;
        const int best = rms[1] < rms[0] ? 1 : 0, second = 1 - best;
        const double rb = rms[best], ro = rms[second];
        const int tie = isfinite(ro) && ro <= amb * rb + 1e-3;
        const int use_prior = tie && has_prior;
        const int pick = (use_prior && pscore[top[second]] < pscore[top[best]]) ? second : best;
        const int other = pick == best ? second : best;
        chosen = ncand > 0 ? top[pick] : -1;
        runner = isfinite(rms[other]) ? rms[other] : NAN;
        memcpy(Rout, Rt[pick], sizeof Rout);
        memcpy(Cout, Ct[pick], sizeof Cout);
        memcpy(Hout, Ht[pick], sizeof Hout);
        rms_best = rms[pick];
        sel = ncand == 1 ? SEL_UNIQUE : (use_prior ? SEL_PRIOR : SEL_LANDMARKS);
    } else {
        int bestp = 0, first = 0;
        for (int j = 1; j < 4; j++)
            if (!isnan(pscore[bestp]) && (isnan(pscore[j]) || pscore[j] < pscore[bestp])) bestp = j;
        for (int j = 3; j >= 0; j--) if (valid[j]) first = j;
        const int single = ncand == 1, byprior = ncand > 1 && has_prior;
        chosen = single ? first : (byprior ? bestp : -1);
        sel = single ? SEL_UNIQUE : (byprior ? SEL_PRIOR : SEL_AMBIGUOUS);
        const int idx = chosen > 0 ? chosen : 0;
        memcpy(Rout, fR[idx], sizeof Rout);
        memcpy(Cout, fC[idx], sizeof Cout);
        rms_best = creproj[idx];
    }
    const int ok = ncand > 0 && chosen >= 0;
    if (k >= 4 && refine && ok) {
        const double expect = sigma * sqrt((2.0 * k - 6.0) / k);
        int retry = rms_best > 1.5 * expect + 0.05;
        retry = retry || (rms_best > expect + 0.05 && runner < 1.6 * rms_best);
        o[O_RETRY] = retry;
    }
    if (ncand == 0) sel = SEL_NONE;
    o[O_SEL] = sel;
    o[O_CHOSEN] = chosen;
    o[O_RUNNER] = runner;
    o[O_RMS] = rms_best;
    o[O_OK] = ok;
    if (!ok) {
        o[O_ERR] = ncand == 0 ? E_NOROOT : E_AMBIGUOUS;
        return;
    }
    memcpy(o + O_R, Rout, sizeof Rout);
    memcpy(o + O_C, Cout, sizeof Cout);
    if (!all_finite(Hout, 36)) information(c, k, W, Rout, Cout, Hout, zeros, rr, JJ);
    memcpy(o + O_H, Hout, sizeof Hout);
    o[O_COVSLOW] = covariance(Hout, sigma, o + O_COV);
}

static cam_t cam_of(const double *p)
{
    cam_t c = {p[0], p[1], p[2], p[3], p[4], p[5], p[6], p[7], p[8], p[9]};
    return c;
}

static double *scratch(int k) { return malloc(sizeof(double) * (size_t)(49 * k + 8)); }

/* Solve n poses.  world [n, k, 3], pixels [n, k, 2]; cams: 10 numbers per pose (fx, fy,
 * cx, cy, alpha, k1, k2, p1, p2, k3), cam_stride 0 (one camera) or 10; priors: NULL or
 * 14 numbers per pose (position 3, rotation 9 world->camera, sigma_mm, sigma_rad; NaN
 * where not given), prior_stride 0 or 14.  out [n, O_SIZE].  Returns 0, -1 on no memory. */
int loc_solve(int n, int k, const double *world, const double *pixels, const double *cams,
              int cam_stride, const double *priors, int prior_stride, double sigma_px,
              int refine, double ambiguity_ratio, double *out)
{
    double *scr = scratch(k);
    if (!scr) return -1;
    for (int i = 0; i < n; i++) {
        const cam_t c = cam_of(cams + (size_t)i * cam_stride);
        solve_one(&c, k, world + (size_t)i * 3 * k, pixels + (size_t)i * 2 * k,
                  priors ? priors + (size_t)i * prior_stride : NULL, sigma_px, refine,
                  ambiguity_ratio, out + (size_t)i * O_SIZE, scr);
    }
    free(scr);
    return 0;
}

/* The SQPnP global starts: for the m poses idx[] (rows of out), refine the start R2, C2
 * [m] and keep it where it ends with a lower RMS (then also the covariance). */
int loc_retry(int m, const int *idx, int k, const double *world, const double *pixels,
              const double *cams, int cam_stride, const double *R2, const double *C2,
              double sigma_px, double *out)
{
    double *scr = scratch(k);
    if (!scr) return -1;
    for (int t = 0; t < m; t++) {
        const int i = idx[t];
        const cam_t c = cam_of(cams + (size_t)i * cam_stride);
        const double *W = world + (size_t)i * 3 * k, *P = pixels + (size_t)i * 2 * k;
        double R[9], Cp[3], H[36];
        memcpy(R, R2 + 9 * (size_t)t, sizeof R);
        memcpy(Cp, C2 + 3 * (size_t)t, sizeof Cp);
        const double cst = loc_refine_one(&c, k, W, P, R, Cp, H, scr, GN_ARGS);
        const double rms = isfinite(cst) ? sqrt(cst / k) : INFINITY;
        double *o = out + (size_t)i * O_SIZE;
        if (!(rms < o[O_RMS] - 1e-9)) continue;
        memcpy(o + O_R, R, sizeof R);
        memcpy(o + O_C, Cp, sizeof Cp);
        memcpy(o + O_H, H, sizeof H);
        o[O_RMS] = rms;
        o[O_SEL] = SEL_LANDMARKS;
        o[O_GLOBAL] = 1;
        o[O_COVSLOW] = covariance(H, sigma_px, o + O_COV);
    }
    free(scr);
    return 0;
}

/* The quartic stage alone (for the tests against p3p.quartic_roots): coef [n, 5] ->
 * v [n, 4], nearf [n, 4], status [n] (1: Ferrari's roots do not check out). */
int loc_quartic(int n, const double *coef, double *v, double *nearf, double *status)
{
    for (int i = 0; i < n; i++)
        status[i] = quartic(coef + 5 * (size_t)i, v + 4 * (size_t)i, nearf + 4 * (size_t)i);
    return 0;
}
