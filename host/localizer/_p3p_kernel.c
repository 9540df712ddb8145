/* Native all-root P3P back end for host.localizer.p3p.p3p: everything after the quartic.
 *
 * Given the side lengths a, b, c, the visual cosines and the (real parts of the) roots v
 * of Grunert's quartic with their near-real flags (both from the numpy code), one pose
 * and one root at a time, with the same arithmetic order as p3p.py:
 *   u = s2/s1 by back substitution (quadratic fallback near den = 0), s1 = b / |..|;
 *   3 Newton steps on the law-of-cosines equations (Eq. 3.3); exact / approximate root
 *   tests; removal of repeated roots; trilateration (Eq. 3.4) with both mirror points
 *   and the handedness test; rotation from the two triangles' triads; axis by Eq. 3.12.
 * Built into the same library as _gn_kernel.c by host/localizer/gn_native.py.
 */
#include <math.h>

#include "_loc_native.h"

#define APPROX_ROOT_TOL 2e-3
#define DEDUPE_REL 1e-7

static double sgn(double x) { return x > 0 ? 1.0 : (x < 0 ? -1.0 : (x == 0 ? 0.0 : NAN)); }

static double nanmax2(double a, double b) { return (isnan(a) || a >= b) ? a : b; }

static void resid(const double *s, double a2, double b2, double c2, double ca, double cb,
                  double cg, double *f)
{
    const double s1 = s[0], s2 = s[1], s3 = s[2];
    f[0] = s1 * s1 + s2 * s2 - 2.0 * cg * s1 * s2 - c2;
    f[1] = s1 * s1 + s3 * s3 - 2.0 * cb * s1 * s3 - b2;
    f[2] = s2 * s2 + s3 * s3 - 2.0 * ca * s2 * s3 - a2;
}

static double maxabs3(const double *f)
{
    return nanmax2(nanmax2(fabs(f[0]), fabs(f[1])), fabs(f[2]));
}

static void triad(const double *p0, const double *p1, const double *p2, double e[3][3])
{
    double e1[3], t[3], e3[3];
    for (int c = 0; c < 3; c++) e1[c] = p1[c] - p0[c];
    const double n1 = sqrt(e1[0] * e1[0] + e1[1] * e1[1] + e1[2] * e1[2]);
    for (int c = 0; c < 3; c++) e1[c] = e1[c] / n1;
    for (int c = 0; c < 3; c++) t[c] = p2[c] - p0[c];
    e3[0] = e1[1] * t[2] - e1[2] * t[1];
    e3[1] = e1[2] * t[0] - e1[0] * t[2];
    e3[2] = e1[0] * t[1] - e1[1] * t[0];
    const double n3 = sqrt(e3[0] * e3[0] + e3[1] * e3[1] + e3[2] * e3[2]);
    for (int c = 0; c < 3; c++) e3[c] = e3[c] / n3;
    for (int c = 0; c < 3; c++) { e[0][c] = e1[c]; e[2][c] = e3[c]; }
    e[1][0] = e3[1] * e1[2] - e3[2] * e1[1];
    e[1][1] = e3[2] * e1[0] - e3[0] * e1[2];
    e[1][2] = e3[0] * e1[1] - e3[1] * e1[0];
}

static double det3(const double *m0, const double *m1, const double *m2)
{
    const double x = m1[1] * m2[2] - m1[2] * m2[1];
    const double y = m1[2] * m2[0] - m1[0] * m2[2];
    const double z = m1[0] * m2[1] - m1[1] * m2[0];
    return m0[0] * x + m0[1] * y + m0[2] * z;
}

/* n poses: world [n,3,3], bear [n,3,3], abc [n,3], cs [n,3] (cos23, cos13, cos12),
 * v [n,4], nearf [n,4] (0/1).  Outputs: valid [n,4] (0/1), dist [n,4,3] (NaN where not
 * valid), pos [n,4,3], rot [n,4,3,3], axis [n,4,3] (NaN where not valid). */
void loc_p3p_one(const double *W, const double *B, const double *abc, const double *cs,
                 const double *vv, const double *nearf, double *validf, double *dist,
                 double *pos, double *rot, double *axis)
{
    {
        const int k = 0;
        const double a = abc[0], b = abc[1], c = abc[2];
        const double ca = cs[0], cb = cs[1], cg = cs[2];
        const double a2 = a * a, b2 = b * b, c2 = c * c;
        const double scale = nanmax2(nanmax2(a2, b2), c2);
        const double p = (a * a - c * c) / (b * b);
        double S[4][3];
        int valid[4];
        for (int j = 0; j < 4; j++) {
            const double v = vv[4 * k + j];
            const double den = 2.0 * (cg - v * ca);
            double u = ((p - 1.0) * v * v - 2.0 * p * cb * v + 1.0 + p) / den;
            if (fabs(den) < 1e-8 * (1.0 + fabs(v))) {
                const double disc = cg * cg - 1.0 + (c * c) / (b * b) * (1.0 + v * v - 2.0 * v * cb);
                const double sq = sqrt(isnan(disc) ? disc : (disc > 0.0 ? disc : 0.0));
                const double s1sq = (b * b) / (1.0 + v * v - 2.0 * v * cb);
                const double u1 = cg + sq, u2 = cg - sq;
                const double r1 = fabs(s1sq * (u1 * u1 + v * v - 2.0 * u1 * v * ca) - a * a);
                const double r2 = fabs(s1sq * (u2 * u2 + v * v - 2.0 * u2 * v * ca) - a * a);
                u = (r2 < r1) ? u2 : u1;
            }
            const double s1 = b / sqrt(1.0 + v * v - 2.0 * v * cb);
            double s0[3] = {s1, u * s1, v * s1};
            int valid0 = nearf[4 * k + j] != 0.0;
            for (int i = 0; i < 3; i++) valid0 = valid0 && isfinite(s0[i]) && s0[i] > 0;
            if (!valid0) { valid[j] = 0; S[j][0] = S[j][1] = S[j][2] = NAN; continue; }
            /* Newton on Eq. 3.3 (Jacobian pattern [[a1,a2,0],[b1,0,b3],[0,c2,c3]]) */
            double x1_ = s0[0], x2_ = s0[1], x3_ = s0[2];
            for (int it = 0; it < 3; it++) {
                const double f1 = x1_ * x1_ + x2_ * x2_ - 2.0 * cg * x1_ * x2_ - c2;
                const double f2 = x1_ * x1_ + x3_ * x3_ - 2.0 * cb * x1_ * x3_ - b2;
                const double f3 = x2_ * x2_ + x3_ * x3_ - 2.0 * ca * x2_ * x3_ - a2;
                const double j_a1 = 2.0 * (x1_ - cg * x2_), j_a2 = 2.0 * (x2_ - cg * x1_);
                const double j_b1 = 2.0 * (x1_ - cb * x3_), j_b3 = 2.0 * (x3_ - cb * x1_);
                const double j_c2 = 2.0 * (x2_ - ca * x3_), j_c3 = 2.0 * (x3_ - ca * x2_);
                const double b3c2 = j_b3 * j_c2, b1c3 = j_b1 * j_c3;
                const double det = -(j_a1 * b3c2 + j_a2 * b1c3);
                const double t = f2 * j_c3 - j_b3 * f3;
                const double d1 = (-f1 * b3c2 - j_a2 * t) / det;
                const double d2 = (j_a1 * t - f1 * b1c3) / det;
                const double d3 = (-j_a1 * f2 * j_c2 - j_a2 * j_b1 * f3 + f1 * j_b1 * j_c2) / det;
                if (isfinite(d1) && isfinite(d2) && isfinite(d3) && det != 0) {
                    x1_ = x1_ - d1; x2_ = x2_ - d2; x3_ = x3_ - d3;
                }
            }
            double s[3] = {x1_, x2_, x3_}, f[3];
            int exact = 1;
            for (int i = 0; i < 3; i++) exact = exact && isfinite(s[i]) && s[i] > 0;
            if (exact) {
                resid(s, a2, b2, c2, ca, cb, cg, f);
                exact = maxabs3(f) <= 1e-7 * scale;
            }
            int approx = 0;
            if (!exact) {
                resid(s0, a2, b2, c2, ca, cb, cg, f);
                approx = maxabs3(f) <= APPROX_ROOT_TOL * scale;
            }
            for (int i = 0; i < 3; i++) S[j][i] = exact ? s[i] : s0[i];
            valid[j] = exact || approx;
        }
        for (int i = 1; i < 4; i++) {              /* drop repeated roots */
            for (int j = 0; j < i; j++) {
                if (!valid[j] || !valid[i]) continue;
                const double size = nanmax2(nanmax2(fabs(S[j][0]), fabs(S[j][1])), fabs(S[j][2]));
                const double tol = DEDUPE_REL * (1.0 + size);
                const double d0 = fabs(S[i][0] - S[j][0]), d1 = fabs(S[i][1] - S[j][1]),
                             d2 = fabs(S[i][2] - S[j][2]);
                if (nanmax2(nanmax2(d0, d1), d2) <= tol) valid[i] = 0;
            }
        }
        /* landmark-frame quantities for trilateration (Eq. 3.4) */
        const double *L1 = W, *L2 = W + 3, *L3 = W + 6;
        double ex[3], ey[3], ez[3], t[3];
        for (int q = 0; q < 3; q++) ex[q] = L2[q] - L1[q];
        const double d = sqrt(ex[0] * ex[0] + ex[1] * ex[1] + ex[2] * ex[2]);
        for (int q = 0; q < 3; q++) { ex[q] = ex[q] / d; t[q] = L3[q] - L1[q]; }
        const double ii = ex[0] * t[0] + ex[1] * t[1] + ex[2] * t[2];
        for (int q = 0; q < 3; q++) ey[q] = t[q] - ii * ex[q];
        const double jj = sqrt(ey[0] * ey[0] + ey[1] * ey[1] + ey[2] * ey[2]);
        for (int q = 0; q < 3; q++) ey[q] = ey[q] / jj;
        ez[0] = ex[1] * ey[2] - ex[2] * ey[1];
        ez[1] = ex[2] * ey[0] - ex[0] * ey[2];
        ez[2] = ex[0] * ey[1] - ex[1] * ey[0];
        const double sign_b = sgn(det3(B, B + 3, B + 6));
        double Fw[3][3];
        triad(W, W + 3, W + 6, Fw);
        for (int j = 0; j < 4; j++) {
            double *Pj = pos + 12 * k + 3 * j, *Rj = rot + 36 * k + 9 * j;
            double *Aj = axis + 12 * k + 3 * j, *Dj = dist + 12 * k + 3 * j;
            int ok = valid[j];
            if (ok) {
                const double r1 = S[j][0], r2 = S[j][1], r3 = S[j][2];
                const double x = (r1 * r1 - r2 * r2 + d * d) / (2.0 * d);
                const double y = (r1 * r1 - r3 * r3 + ii * ii + jj * jj) / (2.0 * jj) - ii * x / jj;
                const double zz = r1 * r1 - x * x - y * y;
                const double z = sqrt(isnan(zz) ? zz : (zz > 0.0 ? zz : 0.0));
                double pp[3], pm[3], base;
                for (int q = 0; q < 3; q++) {
                    base = L1[q] + x * ex[q] + y * ey[q];
                    pp[q] = base + z * ez[q];
                    pm[q] = base - z * ez[q];
                }
                double dp[3][3];
                for (int i = 0; i < 3; i++)
                    for (int q = 0; q < 3; q++) dp[i][q] = W[3 * i + q] - pp[q];
                const double sign_p = sgn(det3(dp[0], dp[1], dp[2]));
                const double *P = (sign_p == sign_b) ? pp : pm;
                for (int q = 0; q < 3; q++) Pj[q] = P[q];
                /* rotation between the camera-frame and world triangles' triads */
                double X[3][3], Fc[3][3];
                for (int i = 0; i < 3; i++)
                    for (int q = 0; q < 3; q++) X[i][q] = S[j][i] * B[3 * i + q];
                triad(X[0], X[1], X[2], Fc);
                for (int r = 0; r < 3; r++)
                    for (int q = 0; q < 3; q++)
                        Rj[3 * r + q] = Fc[0][r] * Fw[0][q] + Fc[1][r] * Fw[1][q] + Fc[2][r] * Fw[2][q];
                for (int q = 0; q < 3; q++) ok = ok && isfinite(Pj[q]);
                for (int q = 0; q < 9; q++) ok = ok && isfinite(Rj[q]);
            }
            if (ok) {
                /* optical axis, Eq. 3.12: (L_i - P) . axis = s_i b_iz (Cramer) */
                double A[3][3], rhs[3];
                for (int i = 0; i < 3; i++) {
                    for (int q = 0; q < 3; q++) A[i][q] = W[3 * i + q] - Pj[q];
                    rhs[i] = S[j][i] * B[3 * i + 2];
                }
                double bc[3], cax[3], ab[3];
#define CROSS(o, u, w) o[0] = u[1] * w[2] - u[2] * w[1]; o[1] = u[2] * w[0] - u[0] * w[2]; \
                       o[2] = u[0] * w[1] - u[1] * w[0];
                CROSS(bc, A[1], A[2]) CROSS(cax, A[2], A[0]) CROSS(ab, A[0], A[1])
#undef CROSS
                const double det = A[0][0] * bc[0] + A[0][1] * bc[1] + A[0][2] * bc[2];
                double pv[3];
                for (int q = 0; q < 3; q++) pv[q] = rhs[0] * bc[q] + rhs[1] * cax[q] + rhs[2] * ab[q];
                const double nrm = sqrt(pv[0] * pv[0] + pv[1] * pv[1] + pv[2] * pv[2]);
                double sc = fabs(A[0][0]);
                for (int i = 0; i < 3; i++)
                    for (int q = 0; q < 3; q++) sc = nanmax2(sc, fabs(A[i][q]));
                const int good = isfinite(det) && fabs(det) > 1e-12 * (sc * sc * sc);
                const double f = sgn(det) / nrm;
                for (int q = 0; q < 3; q++) Aj[q] = good ? pv[q] * f : NAN;
            }
            validf[4 * k + j] = ok ? 1.0 : 0.0;
            for (int q = 0; q < 3; q++) Dj[q] = valid[j] ? S[j][q] : NAN;
            if (!ok) {
                for (int q = 0; q < 3; q++) { Pj[q] = NAN; Aj[q] = NAN; }
                for (int q = 0; q < 9; q++) Rj[q] = NAN;
            }
        }
    }
}

int p3p_solve(int n, const double *world, const double *bear, const double *abc,
              const double *cs, const double *vv, const double *nearf, double *validf,
              double *dist, double *pos, double *rot, double *axis)
{
    for (int k = 0; k < n; k++)
        loc_p3p_one(world + 9 * k, bear + 9 * k, abc + 3 * k, cs + 3 * k, vv + 4 * k,
                    nearf + 4 * k, validf + 4 * k, dist + 12 * k, pos + 12 * k,
                    rot + 36 * k, axis + 12 * k);
    return 0;
}
