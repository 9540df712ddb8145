/* Native per-pose Gauss-Newton refinement for host.localizer.gauss_newton.refine_gn.
 *
 * Same model, same arithmetic order and same termination rules as the numpy version
 * (gauss_newton.py), one pose at a time:
 *   camera point X = R (L - C); Bouguet distortion (k1 r^2, k2 r^4, k3 r^6 radial,
 *   p1/p2 tangential, skew alpha); residuals in distorted pixels; perturbation
 *   (dC [mm], w [rad]) with R <- R exp([w]x); damped normal equations
 *   A = H + diag(lam H_ii + 1e-12) solved by a Cholesky factorisation; a step is kept
 *   only if it does not raise the cost (else lam grows ten-fold).
 * Build: cc -O2 -shared -fPIC -ffp-contract=off -o lib.so _gn_kernel.c -lm
 * (loaded by host/localizer/gn_native.py through ctypes).
 */
#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "_loc_native.h"

/* Residuals r[2k] (u of every point, then v) and, if J != NULL, the Jacobian J[6][2k]
 * (row-major, parameter-major).  Returns the cost sum (ru^2 + rv^2) over the points,
 * NaN when a point is not in front of the camera. */
double loc_terms(const cam_t *c, int k, const double *W, const double *P,
                    const double *R, const double *C, double *r, double *J)
{
    const int m = 2 * k;
    double cost = 0.0;
    for (int p = 0; p < k; p++) {
        const double Dx = W[3 * p] - C[0], Dy = W[3 * p + 1] - C[1], Dz = W[3 * p + 2] - C[2];
        const double X = R[0] * Dx + R[1] * Dy + R[2] * Dz;
        const double Y = R[3] * Dx + R[4] * Dy + R[5] * Dz;
        double Z = R[6] * Dx + R[7] * Dy + R[8] * Dz;
        if (!(Z > 0)) Z = NAN;
        const double iz = 1.0 / Z;
        const double x = X * iz, y = Y * iz;
        const double xx = x * x, yy = y * y, xy = x * y;
        const double r2 = xx + yy;
        const double radial = (((r2 * c->k3 + c->k2) * r2) + c->k1) * r2 + 1.0;
        double xd = radial * x;
        xd += (xx * 2.0 + r2) * c->p2;
        xd += xy * (2.0 * c->p1);
        double yd = radial * y;
        yd += (yy * 2.0 + r2) * c->p1;
        yd += xy * (2.0 * c->p2);
        double ru;
        if (c->a != 0.0) ru = (yd * c->a + xd) * c->fx;
        else ru = xd * c->fx;
        ru += c->cx;
        ru -= P[2 * p];
        double rv = yd * c->fy;
        rv += c->cy;
        rv -= P[2 * p + 1];
        r[p] = ru;
        r[k + p] = rv;
        if (p == 0) cost = ru * ru + rv * rv;
        else cost += ru * ru + rv * rv;
        if (!J) continue;
        const double drad2 = (((r2 * (3.0 * c->k3)) + 2.0 * c->k2) * r2 + c->k1) * 2.0;
        const double j00 = xx * drad2 + radial + (2.0 * c->p1) * y + (6.0 * c->p2) * x;
        const double j01 = xy * drad2 + (2.0 * c->p1) * x + (2.0 * c->p2) * y;
        const double j11 = yy * drad2 + radial + (6.0 * c->p1) * y + (2.0 * c->p2) * x;
        double q[2][2];
        if (c->a != 0.0) {
            q[0][0] = c->fx * (j00 + c->a * j01);
            q[0][1] = c->fx * (j01 + c->a * j11);
        } else {
            q[0][0] = c->fx * j00;
            q[0][1] = c->fx * j01;
        }
        q[1][0] = c->fy * j01;
        q[1][1] = c->fy * j11;
        for (int row = 0; row < 2; row++) {
            const double q0 = q[row][0] * iz, q1 = q[row][1] * iz;
            const double q2 = -(q0 * x + q1 * y);
            const double g0 = q0 * R[0] + q1 * R[3] + q2 * R[6];
            const double g1 = q0 * R[1] + q1 * R[4] + q2 * R[7];
            const double g2 = q0 * R[2] + q1 * R[5] + q2 * R[8];
            const int o = row * k + p;
            J[0 * m + o] = -g0;
            J[1 * m + o] = -g1;
            J[2 * m + o] = -g2;
            J[3 * m + o] = g2 * Dy - g1 * Dz;
            J[4 * m + o] = g0 * Dz - g2 * Dx;
            J[5 * m + o] = g1 * Dx - g0 * Dy;
        }
    }
    return cost;
}

/* Hg[27]: lower triangle of J^T J (row-major pairs (i, j), j <= i), then J^T r. */
void loc_normal_terms(int m, const double *J, const double *r, double *Hg)
{
    int p = 0;
    for (int i = 0; i < 6; i++)
        for (int j = 0; j <= i; j++) {
            const double *a = J + i * m, *b = J + j * m;
            double s = 0.0;
            for (int t = 0; t < m; t++) s += a[t] * b[t];
            Hg[p++] = s;
        }
    for (int i = 0; i < 6; i++) {
        const double *a = J + i * m;
        double s = 0.0;
        for (int t = 0; t < m; t++) s += a[t] * r[t];
        Hg[21 + i] = s;
    }
}

static inline int tri(int i, int j) { return i * (i + 1) / 2 + j; }   /* j <= i */

/* R exp([w]x) with w = -(d[3], d[4], d[5]) into Rn. */
static void exp_update(const double *R, const double *d, double *Rn)
{
    const double wx = -d[3], wy = -d[4], wz = -d[5];
    const double th2 = wx * wx + wy * wy + wz * wz;
    double sa, sb;
    if (th2 < 1e-16) {
        sa = 1.0 - th2 / 6.0;
        sb = 0.5 - th2 / 24.0;
    } else {
        const double th = sqrt(th2);
        sa = sin(th) / th;
        sb = (1.0 - cos(th)) / th2;
    }
    double E[9];
    E[0] = 1.0 - sb * (wy * wy + wz * wz);
    E[4] = 1.0 - sb * (wx * wx + wz * wz);
    E[8] = 1.0 - sb * (wx * wx + wy * wy);
    const double bxy = sb * wx * wy, bxz = sb * wx * wz, byz = sb * wy * wz;
    E[1] = bxy - sa * wz;
    E[3] = bxy + sa * wz;
    E[2] = bxz + sa * wy;
    E[6] = bxz - sa * wy;
    E[5] = byz - sa * wx;
    E[7] = byz + sa * wx;
    for (int i = 0; i < 3; i++)
        for (int j = 0; j < 3; j++)
            Rn[3 * i + j] = R[3 * i] * E[j] + R[3 * i + 1] * E[3 + j] + R[3 * i + 2] * E[6 + j];
}

/* Refine one pose in place (R [9], C [3]); H [36] (out) = J^T J at the returned pose
 * (zero if the start is not finite).  buf: scratch of 28 k doubles.  Returns the cost
 * (NaN if the start is not finite). */
double loc_refine_one(const cam_t *c, int k, const double *Wp, const double *Pp, double *Rp,
                      double *Cp, double *Hp, double *buf, int iterations,
                      int max_iterations, double damping, double step_px2,
                      double continue_px2)
{
    const int m = 2 * k;
    double *r = buf, *J = buf + m, *rn = J + 6 * m, *Jn = rn + m;
    double Hg[27];
    double cst = loc_terms(c, k, Wp, Pp, Rp, Cp, r, J);
    if (!isfinite(cst)) {
        memset(Hp, 0, 36 * sizeof(double));
        return NAN;
    }
    loc_normal_terms(m, J, r, Hg);
    double lam = damping, moved = INFINITY;
    for (int it = 0; it < max_iterations; it++) {
        if (it == iterations && !(moved > continue_px2)) break;
        /* damped system, Cholesky (reciprocal pivots), L y = g, L^T d = y */
        const double f = 1.0 + lam;
        double L[21], inv_d[6], dg[6], y[6], d[6];
        for (int i = 0; i < 6; i++) dg[i] = Hg[tri(i, i)] * f + 1e-12;
        for (int j = 0; j < 6; j++) {
            double s = dg[j];
            for (int q = 0; q < j; q++) s = s - L[tri(j, q)] * L[tri(j, q)];
            s = sqrt(s > 0 ? s : NAN);
            inv_d[j] = 1.0 / s;
            L[tri(j, j)] = s;
            for (int i = j + 1; i < 6; i++) {
                double v = Hg[tri(i, j)];
                for (int q = 0; q < j; q++) v = v - L[tri(i, q)] * L[tri(j, q)];
                L[tri(i, j)] = v * inv_d[j];
            }
        }
        for (int i = 0; i < 6; i++) {
            double v = Hg[21 + i];
            for (int q = 0; q < i; q++) v = v - L[tri(i, q)] * y[q];
            y[i] = v * inv_d[i];
        }
        for (int i = 5; i >= 0; i--) {
            double v = y[i];
            for (int q = i + 1; q < 6; q++) v = v - L[tri(q, i)] * d[q];
            d[i] = v * inv_d[i];
        }
        /* squared pixel motion d^T H d = |y|^2 - sum (A_ii - H_ii) d_i^2 */
        moved = y[0] * y[0];
        for (int i = 1; i < 6; i++) moved += y[i] * y[i];
        for (int i = 0; i < 6; i++) moved -= (dg[i] - Hg[tri(i, i)]) * (d[i] * d[i]);
        if (!isfinite(moved)) moved = 0.0;
        if (!(moved > step_px2)) break;
        double Cn[3] = {Cp[0] - d[0], Cp[1] - d[1], Cp[2] - d[2]}, Rn[9];
        exp_update(Rp, d, Rn);
        const double cn = loc_terms(c, k, Wp, Pp, Rn, Cn, rn, Jn);
        if (isfinite(cn) && cn <= cst) {
            lam = fmax(lam * 0.1, damping);
            memcpy(Rp, Rn, sizeof Rn);
            memcpy(Cp, Cn, sizeof Cn);
            cst = cn;
            loc_normal_terms(m, Jn, rn, Hg);
        } else {
            lam = lam * 10.0;
        }
    }
    for (int i = 0; i < 6; i++)
        for (int j = 0; j <= i; j++) {
            Hp[6 * i + j] = Hg[tri(i, j)];
            Hp[6 * j + i] = Hg[tri(i, j)];
        }
    return cst;
}

/* Refine n poses in place.  world [n, k, 3], pixels [n, k, 2], R [n, 3, 3], C [n, 3]
 * (updated), cost [n] and H [n, 6, 6] (out).  cam: fx, fy, cx, cy, alpha, k1, k2, p1,
 * p2, k3.  Returns 0, or -1 if the scratch memory could not be allocated. */
int gn_refine(int n, int k, const double *world, const double *pixels, double *R,
              double *C, double *cost, double *H, const double *cam, int iterations,
              int max_iterations, double damping, double step_px2, double continue_px2)
{
    const cam_t c = {cam[0], cam[1], cam[2], cam[3], cam[4],
                     cam[5], cam[6], cam[7], cam[8], cam[9]};
    double *buf = malloc(sizeof(double) * (size_t)(14 * 2 * k + 2));
    if (!buf) return -1;
    for (int ip = 0; ip < n; ip++)
        cost[ip] = loc_refine_one(&c, k, world + (size_t)ip * 3 * k,
                                  pixels + (size_t)ip * 2 * k, R + 9 * (size_t)ip,
                                  C + 3 * (size_t)ip, H + 36 * (size_t)ip, buf, iterations,
                                  max_iterations, damping, step_px2, continue_px2);
    free(buf);
    return 0;
}

/* Sum of squared pixel residuals cost [n] of n poses (NaN where a point is not in front
 * of the camera).  Returns 0, or -1 if the scratch memory could not be allocated. */
int gn_cost(int n, int k, const double *world, const double *pixels, const double *R,
            const double *C, double *cost, const double *cam)
{
    const cam_t c = {cam[0], cam[1], cam[2], cam[3], cam[4],
                     cam[5], cam[6], cam[7], cam[8], cam[9]};
    double *r = malloc(sizeof(double) * (size_t)(2 * k + 2));
    if (!r) return -1;
    for (int ip = 0; ip < n; ip++)
        cost[ip] = loc_terms(&c, k, world + (size_t)ip * 3 * k, pixels + (size_t)ip * 2 * k,
                         R + 9 * (size_t)ip, C + 3 * (size_t)ip, r, NULL);
    free(r);
    return 0;
}
