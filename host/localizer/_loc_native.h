/* Shared declarations of the localiser's native kernels (_gn_kernel.c, _p3p_kernel.c,
 * _solve_kernel.c), compiled into one library by host/localizer/gn_native.py. */
#ifndef LOC_NATIVE_H
#define LOC_NATIVE_H

typedef struct {
    double fx, fy, cx, cy, a, k1, k2, p1, p2, k3;
} cam_t;

/* Residuals r[2k] (u of every point, then v) and, if J != NULL, the Jacobian J[6][2k];
 * returns the cost (NaN when a point is not in front of the camera). */
double loc_terms(const cam_t *c, int k, const double *W, const double *P,
                 const double *R, const double *C, double *r, double *J);

/* Hg[27]: lower triangle of J^T J (row-major pairs), then J^T r. */
void loc_normal_terms(int m, const double *J, const double *r, double *Hg);

/* Gauss-Newton refinement of one pose in place; returns the cost, H [36] = J^T J. */
double loc_refine_one(const cam_t *c, int k, const double *Wp, const double *Pp, double *Rp,
                      double *Cp, double *Hp, double *buf, int iterations,
                      int max_iterations, double damping, double step_px2,
                      double continue_px2);

/* The P3P stage after the quartic for one landmark triple (see _p3p_kernel.c). */
void loc_p3p_one(const double *W, const double *B, const double *abc, const double *cs,
                 const double *vv, const double *nearf, double *validf, double *dist,
                 double *pos, double *rot, double *axis);

#endif
