/* One control cycle of the deployment planner (host/planner/controller.py) in C.
 *
 * The numpy modules (neighbours, laws, avoidance, dynamics, controller) are the
 * reference; this kernel computes the same quantities in one pass and is tested
 * against them (tests/planner/test_plan_native.py).  Stages (bit flags):
 *
 *   1  neighbourhood + law + CA I + layer depths/release  -> fx fy ft alert depth released,
 *      edges (src, dst, dist) and the guard's sensing pairs (ssrc, sdst)
 *   2  accelerations (4.5) with the limits, CA II hold and the braking guard
 *   4  semi-implicit Euler integration (writes the state in place)
 *
 * Candidate pairs within range come from an all-pairs scan (groups of at most
 * dense_max points: the "dense" path) or from a uniform grid of cells one range
 * wide (the "spatial" path); both feed the same Gabriel test, so both give the
 * same edges.  Groups (independent teams of a batch) must be contiguous.
 * Edges come out grouped by source, each source's edges by increasing distance.
 */
#include <math.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

typedef struct {
    int32_t law;            /* 0: (4.7), 1: (4.8) */
    int32_t nb_kind;        /* 0: gabriel, 1: range */
    int32_t avoidance;      /* 0: none, 1: slowdown, 2: layered */
    int32_t robot;          /* 0: holonomic, 1: nonholonomic */
    int32_t weights;        /* 0: unit, 1: uniform */
    int32_t guard;
    int32_t K;              /* critical neighbours of (4.8); 0 = all */
    int32_t release_rule;   /* 0: outer neighbours far enough, 1: outer neighbours released */
    int32_t release_latch;
    int32_t depth_needed;
    double a, b, k, k_r, k_a, order, chi, fmax, damping, k_theta;
    double alert, k_c, max_sector, release_distance, guard_margin;
    double a_max, alpha_max, v_max, omega_max, dt, comm_range;
} pl_params;

typedef struct {
    int64_t n;
    double *x, *y, *th, *vx, *vy, *om;
    const double *radius, *mass, *inertia;
    const uint8_t *valid;           /* NULL: all */
    const int64_t *group_start;     /* ngroups + 1 offsets; NULL: one group */
    int64_t ngroups;
    const uint8_t *released_prev;   /* NULL: nobody released yet */
    int64_t dense_max;              /* groups up to this size use the all-pairs scan */
    /* stage 1 outputs (stage 2 reads fx fy ft released ssrc sdst nsense) */
    double *fx, *fy, *ft;
    uint8_t *alert, *released, *guard, *ok;
    int64_t *depth;
    int64_t *src, *dst; double *dist; int64_t cap, nedges;
    int64_t *ssrc, *sdst; int64_t scap, nsense;
    int64_t dropped;
    /* stage 2 outputs */
    double *ax, *ay, *alpha, *at;
} pl_io;

#define DISC_TOL 1e-9
#define APPROACH_EPS 1e-9       /* avoidance.APPROACH_EPS */
#define UNSET 1073741823LL
#define PI 3.14159265358979323846

/* ---- growable workspace --------------------------------------------------- */
typedef struct { int64_t *j; double *d2; int64_t len, cap; } cand_t;

static int cand_push(cand_t *c, int64_t j, double d2) {
    if (c->len == c->cap) {
        int64_t nc = c->cap ? 2 * c->cap : 1024;
        int64_t *nj = realloc(c->j, nc * sizeof(int64_t));
        if (!nj) return -1;
        c->j = nj;
        double *nd = realloc(c->d2, nc * sizeof(double));
        if (!nd) return -1;
        c->d2 = nd;
        c->cap = nc;
    }
    c->j[c->len] = j;
    c->d2[c->len] = d2;
    c->len++;
    return 0;
}

static double wrap(double a) {           /* (-pi, pi], as numpy's pi - mod(pi - a, 2 pi) */
    double r = fmod(PI - a, 2.0 * PI);
    if (r != 0 && r < 0) r += 2.0 * PI;      /* numpy's mod: the sign of the divisor */
    return PI - r;
}

static double clipd(double v, double m) { return v > m ? m : (v < -m ? -m : v); }

static void clip_norm(double *vx, double *vy, double vmax) {
    double n = hypot(*vx, *vy);
    if (n > vmax) { double s = vmax / n; *vx *= s; *vy *= s; }
}

static double stopping_path(double speed, const pl_params *P) {
    double s = fabs(speed) + P->a_max * P->dt;
    return s * P->dt + s * s / (2.0 * 0.9 * P->a_max);
}

static double turn_margin(double speed, const pl_params *P) {
    if (P->robot != 1) return 0.0;
    double T = fabs(speed) / (0.9 * P->a_max) + P->dt;
    double ang = P->omega_max * T;
    if (ang > PI / 2) ang = PI / 2;
    return fabs(speed) * sin(ang);
}

/* sort one row's candidates by (d2, j): insertion sort for short rows, else qsort */
typedef struct { double d2; int64_t j; } pair_t;
static int cmp_pair(const void *a, const void *b) {
    const pair_t *p = a, *q = b;
    if (p->d2 < q->d2) return -1;
    if (p->d2 > q->d2) return 1;
    return (p->j > q->j) - (p->j < q->j);
}
static void sort_row(pair_t *r, int64_t m) {
    if (m > 24) { qsort(r, (size_t)m, sizeof(pair_t), cmp_pair); return; }
    for (int64_t i = 1; i < m; i++) {
        pair_t v = r[i];
        int64_t k = i - 1;
        while (k >= 0 && cmp_pair(&r[k], &v) > 0) { r[k + 1] = r[k]; k--; }
        r[k + 1] = v;
    }
}

/* candidates of every point of one group within radius R (both directions) */
static int candidates_group(const pl_io *io, int64_t g0, int64_t g1, double R,
                            int64_t *rowlen, cand_t *c) {
    const double *x = io->x, *y = io->y;
    double R2 = R * R;
    int64_t m = g1 - g0;
    if (m <= io->dense_max) {
        for (int64_t i = g0; i < g1; i++) {
            if (!io->ok[i]) continue;
            for (int64_t j = g0; j < g1; j++) {
                if (j == i || !io->ok[j]) continue;
                double dx = x[i] - x[j], dy = y[i] - y[j];
                double d2 = dx * dx + dy * dy;
                if (d2 < R2) {
                    if (cand_push(c, j, d2)) return -1;
                    rowlen[i]++;
                }
            }
        }
        return 0;
    }
    /* spatial: counting sort of the points into cells of side R */
    double xmin = INFINITY, ymin = INFINITY, xmax = -INFINITY, ymax = -INFINITY;
    for (int64_t i = g0; i < g1; i++) {
        if (!io->ok[i]) continue;
        if (x[i] < xmin) xmin = x[i];
        if (x[i] > xmax) xmax = x[i];
        if (y[i] < ymin) ymin = y[i];
        if (y[i] > ymax) ymax = y[i];
    }
    if (!(xmin <= xmax)) return 0;
    double cell = R > 0 ? R : 1.0;
    int64_t nx = (int64_t)((xmax - xmin) / cell) + 1, ny = (int64_t)((ymax - ymin) / cell) + 1;
    /* keep the table at most ~4 cells per point */
    while (nx * ny > 4 * m + 16) { cell *= 1.5; nx = (int64_t)((xmax - xmin) / cell) + 1;
                                   ny = (int64_t)((ymax - ymin) / cell) + 1; }
    int64_t ncell = nx * ny;
    int64_t *head = calloc((size_t)ncell + 1, sizeof(int64_t));
    int64_t *order = malloc((size_t)m * sizeof(int64_t));
    int64_t *cid = malloc((size_t)m * sizeof(int64_t));
    if (!head || !order || !cid) { free(head); free(order); free(cid); return -1; }
    for (int64_t i = g0; i < g1; i++) {
        int64_t k = -1;
        if (io->ok[i]) {
            int64_t cx = (int64_t)((x[i] - xmin) / cell), cy = (int64_t)((y[i] - ymin) / cell);
            if (cx >= nx) cx = nx - 1;
            if (cy >= ny) cy = ny - 1;
            k = cy * nx + cx;
            head[k + 1]++;
        }
        cid[i - g0] = k;
    }
    for (int64_t k = 0; k < ncell; k++) head[k + 1] += head[k];
    int64_t *fill = malloc((size_t)ncell * sizeof(int64_t));
    if (!fill) { free(head); free(order); free(cid); return -1; }
    memcpy(fill, head, (size_t)ncell * sizeof(int64_t));
    for (int64_t i = g0; i < g1; i++)
        if (cid[i - g0] >= 0) order[fill[cid[i - g0]]++] = i;
    int64_t reach = (int64_t)ceil(R / cell);
    for (int64_t i = g0; i < g1; i++) {
        int64_t k = cid[i - g0];
        if (k < 0) continue;
        int64_t cx = k % nx, cy = k / nx;
        for (int64_t yy = cy - reach; yy <= cy + reach; yy++) {
            if (yy < 0 || yy >= ny) continue;
            for (int64_t xx = cx - reach; xx <= cx + reach; xx++) {
                if (xx < 0 || xx >= nx) continue;
                int64_t kk = yy * nx + xx;
                for (int64_t q = head[kk]; q < head[kk + 1]; q++) {
                    int64_t j = order[q];
                    if (j == i) continue;
                    double dx = x[i] - x[j], dy = y[i] - y[j];
                    double d2 = dx * dx + dy * dy;
                    if (d2 < R * R) {
                        if (cand_push(c, j, d2)) { free(head); free(order); free(cid);
                                                   free(fill); return -1; }
                        rowlen[i]++;
                    }
                }
            }
        }
    }
    free(head); free(order); free(cid); free(fill);
    return 0;
}

/* Gabriel test of pair (i, j) with i's candidates sorted by distance: blocked iff some
 * other point k has (p_i - p_k).(p_j - p_k) <= DISC_TOL |p_i - p_k| |p_j - p_k|. */
static int gabriel_ok(const pl_io *io, int64_t i, int64_t j, double d2ij,
                      const pair_t *row, int64_t m) {
    const double *x = io->x, *y = io->y;
    double lim = d2ij / (1.0 - DISC_TOL) * (1.0 + 1e-12);
    for (int64_t q = 0; q < m; q++) {
        if (row[q].d2 > lim) break;
        int64_t k = row[q].j;
        if (k == j) continue;
        double ax = x[i] - x[k], ay = y[i] - y[k], bx = x[j] - x[k], by = y[j] - y[k];
        double dot = ax * bx + ay * by;
        if (dot <= 0) return 0;
        if (dot <= DISC_TOL * sqrt((ax * ax + ay * ay) * (bx * bx + by * by))) return 0;
    }
    return 1;
}

static int push_edge(pl_io *io, int64_t s, int64_t d, double dist) {
    if (io->nedges < io->cap) {
        io->src[io->nedges] = s; io->dst[io->nedges] = d; io->dist[io->nedges] = dist;
    }
    io->nedges++;
    return 0;
}

static void push_sense(pl_io *io, int64_t s, int64_t d) {
    if (io->nsense < io->scap) { io->ssrc[io->nsense] = s; io->sdst[io->nsense] = d; }
    io->nsense++;
}

/* ---- stage 1 -------------------------------------------------------------- */
static int stage_control(const pl_params *P, pl_io *io) {
    int64_t n = io->n;
    const double *x = io->x, *y = io->y;
    io->dropped = 0;
    for (int64_t i = 0; i < n; i++) {
        int fin = isfinite(x[i]) && isfinite(y[i]) && isfinite(io->th[i]) &&
                  isfinite(io->vx[i]) && isfinite(io->vy[i]) && isfinite(io->om[i]);
        io->ok[i] = (uint8_t)(fin && (io->valid ? io->valid[i] : 1));
        if (!io->ok[i]) io->dropped++;
    }
    int av = P->avoidance != 0;
    double rmax = 0.0;
    for (int64_t i = 0; i < n; i++) if (io->radius[i] > rmax) rmax = io->radius[i];
    double sense = 0.0;
    if (av) {
        double gr = P->guard ? 2.0 * rmax + P->guard_margin + 2.0 * stopping_path(P->v_max, P) : 0.0;
        sense = P->alert > gr ? P->alert : gr;
        if (sense < 1e-9) sense = 1e-9;
    }
    double R = P->comm_range > sense ? P->comm_range : sense;
    double Rc = R * (1.0 + 1e-9);       /* witnesses just outside the range still count */

    int64_t *rowlen = calloc((size_t)n + 1, sizeof(int64_t));
    cand_t c = {0};
    if (!rowlen) return -1;
    int64_t ng = io->group_start ? io->ngroups : 1;
    for (int64_t g = 0; g < ng; g++) {
        int64_t g0 = io->group_start ? io->group_start[g] : 0;
        int64_t g1 = io->group_start ? io->group_start[g + 1] : n;
        if (candidates_group(io, g0, g1, Rc, rowlen, &c)) {
            free(rowlen); free(c.j); free(c.d2); return -1;
        }
    }
    /* rows in point order: candidates were pushed row by row in point order */
    int64_t *rowptr = malloc(((size_t)n + 1) * sizeof(int64_t));
    pair_t *rows = malloc(((size_t)c.len + 1) * sizeof(pair_t));
    if (!rowptr || !rows) { free(rowlen); free(c.j); free(c.d2); free(rowptr); free(rows); return -1; }
    rowptr[0] = 0;
    for (int64_t i = 0; i < n; i++) rowptr[i + 1] = rowptr[i] + rowlen[i];
    for (int64_t q = 0; q < c.len; q++) { rows[q].d2 = c.d2[q]; rows[q].j = c.j[q]; }
    free(c.j); free(c.d2); free(rowlen);
    for (int64_t i = 0; i < n; i++) sort_row(rows + rowptr[i], rowptr[i + 1] - rowptr[i]);

    /* edges and sensing pairs */
    io->nedges = 0;
    io->nsense = 0;
    double Rn2 = P->comm_range * P->comm_range, S2 = sense * sense;
    int64_t *estart = malloc(((size_t)n + 1) * sizeof(int64_t));
    if (!estart) { free(rowptr); free(rows); return -1; }
    for (int64_t i = 0; i < n; i++) {
        estart[i] = io->nedges;
        const pair_t *row = rows + rowptr[i];
        int64_t m = rowptr[i + 1] - rowptr[i];
        for (int64_t q = 0; q < m; q++) {
            int64_t j = row[q].j;
            double d2 = row[q].d2;
            if (av && d2 < S2) push_sense(io, i, j);
            if (d2 >= Rn2) continue;
            if (P->nb_kind == 0) {
                if (d2 <= 0.0) continue;          /* coincident points have no Gabriel edge */
                if (!gabriel_ok(io, i, j, d2, row, m)) continue;
            }
            push_edge(io, i, j, sqrt(d2));
        }
    }
    estart[n] = io->nedges;
    free(rowptr);
    free(rows);
    if (io->nedges > io->cap || io->nsense > io->scap) { free(estart); return 1; }
    /* the Gabriel test is symmetric: both ends search the same witnesses (any witness
     * lies within d_ij / sqrt(1 - DISC_TOL) of both), so the edge list is symmetric */

    /* forces (4.7)/(4.8) and the torque */
    for (int64_t i = 0; i < n; i++) {
        int64_t e0 = estart[i], e1 = estart[i + 1], deg = e1 - e0;
        double fx = 0, fy = 0, cx = 0, cy = 0;
        for (int64_t e = e0; e < e1; e++) {
            int64_t j = io->dst[e];
            double dx = x[i] - x[j], dy = y[i] - y[j];
            double d = hypot(dx, dy);
            double w = P->weights == 0 ? 1.0 : 1.0 / (double)deg;
            if (d > 1e-9) {
                double m;
                if (P->law == 0) {
                    double er = P->a - d;
                    double sg = er > 0 ? 1.0 : (er < 0 ? -1.0 : 0.0);
                    m = P->k * sg * pow(fabs(er), P->order);
                } else {
                    double dd = d > 1e-6 ? d : 1e-6;
                    double gap = P->b - dd;
                    if (gap < 1e-6) gap = 1e-6;
                    int crit = P->K <= 0 || (e - e0) < P->K;
                    m = P->k_r / pow(dd, P->order) - (crit ? P->k_a / pow(gap, P->order) : 0.0);
                }
                m = clipd(m, P->fmax);
                double mag = m * w / d;
                fx += mag * dx;
                fy += mag * dy;
            }
            cx += x[j] / (double)deg;
            cy += y[j] / (double)deg;
        }
        io->fx[i] = fx;
        io->fy[i] = fy;
        double ex = cx - x[i], ey = cy - y[i];
        io->ft[i] = (deg > 0 && hypot(ex, ey) > 1e-9) ?
                    P->chi * wrap(atan2(ey, ex) - io->th[i]) : 0.0;
    }

    /* CA I: approaching robots inside the alert distance -> -k_c v */
    for (int64_t i = 0; i < n; i++) { io->alert[i] = 0; io->guard[i] = 0; }
    if (av) {
        for (int64_t e = 0; e < io->nsense; e++) {
            int64_t i = io->ssrc[e], j = io->sdst[e];
            if (io->alert[i]) continue;
            double px = x[j] - x[i], py = y[j] - y[i];
            double dd = hypot(px, py);
            if (!(dd < P->alert)) continue;
            double vxr = io->vx[j] - io->vx[i], vyr = io->vy[j] - io->vy[i];
            if (px * vxr + py * vyr < -APPROACH_EPS) io->alert[i] = 1;
        }
        for (int64_t i = 0; i < n; i++)
            if (io->alert[i]) { io->fx[i] += -P->k_c * io->vx[i]; io->fy[i] += -P->k_c * io->vy[i]; }
    }

    /* CA II: border test, layer depths (multi-source BFS = converged synchronous rounds),
     * release */
    for (int64_t i = 0; i < n; i++) { io->depth[i] = 0; io->released[i] = 1; }
    if (P->avoidance == 2) {
        int all_prev = 1;
        for (int64_t i = 0; i < n; i++)
            if (!(io->released_prev && io->released_prev[i])) { all_prev = 0; break; }
        if (P->depth_needed || !all_prev) {
            int64_t *queue = malloc(((size_t)n + 1) * sizeof(int64_t));
            double *ang = malloc(((size_t)io->nedges + 1) * sizeof(double));
            if (!queue || !ang) { free(queue); free(ang); free(estart); return -1; }
            int64_t qh = 0, qt = 0;
            double need = 2.0 * PI - P->max_sector - 1e-12;
            for (int64_t i = 0; i < n; i++) {
                int64_t e0 = estart[i], m = estart[i + 1] - e0;
                int border = 1;
                if (m > 0) {
                    double *a = ang + e0;
                    for (int64_t q = 0; q < m; q++) {
                        int64_t j = io->dst[e0 + q];
                        a[q] = atan2(y[j] - y[i], x[j] - x[i]);
                    }
                    for (int64_t q = 1; q < m; q++) {        /* insertion sort */
                        double v = a[q];
                        int64_t k = q - 1;
                        while (k >= 0 && a[k] > v) { a[k + 1] = a[k]; k--; }
                        a[k + 1] = v;
                    }
                    double maxgap = a[0] + 2.0 * PI - a[m - 1];
                    for (int64_t q = 0; q + 1 < m; q++)
                        if (a[q + 1] - a[q] > maxgap) maxgap = a[q + 1] - a[q];
                    border = maxgap >= need;
                }
                if (border) { io->depth[i] = 1; queue[qt++] = i; } else io->depth[i] = UNSET;
            }
            while (qh < qt) {
                int64_t i = queue[qh++];
                for (int64_t e = estart[i]; e < estart[i + 1]; e++) {
                    int64_t j = io->dst[e];
                    if (io->depth[j] == UNSET) { io->depth[j] = io->depth[i] + 1; queue[qt++] = j; }
                }
            }
            for (int64_t i = 0; i < n; i++) if (io->depth[i] >= UNSET) io->depth[i] = 0;
            free(queue);
            free(ang);
            for (int64_t i = 0; i < n; i++) {
                int rel = (P->release_latch && io->released_prev && io->released_prev[i]) ||
                          io->depth[i] <= 1;
                int held = 0;
                for (int64_t e = estart[i]; e < estart[i + 1] && !held; e++) {
                    int64_t j = io->dst[e];
                    if (!(io->depth[j] < io->depth[i])) continue;
                    if (P->release_rule == 0) held = io->dist[e] < P->release_distance;
                    else held = !(io->released_prev && io->released_prev[j]);
                }
                io->released[i] = (uint8_t)(rel || !held);
            }
        }
    }
    for (int64_t i = 0; i < n; i++)
        if (!io->ok[i]) { io->fx[i] = 0; io->fy[i] = 0; io->ft[i] = 0; }
    free(estart);
    return 0;
}

/* ---- stage 2 -------------------------------------------------------------- */
static void accel_one(const pl_params *P, const pl_io *io, int64_t i, int hold,
                      double *ax, double *ay, double *alpha, double *at) {
    double k = P->damping, dt = P->dt;
    double th = io->th[i], c = cos(th), s = sin(th);
    double vx = io->vx[i], vy = io->vy[i], om = io->om[i];
    double m = io->mass[i];
    *alpha = clipd((io->ft[i] - P->k_theta * om) / io->inertia[i], P->alpha_max);
    if (P->robot == 0) {
        double gx = (io->fx[i] - k * vx) / m, gy = (io->fy[i] - k * vy) / m;
        clip_norm(&gx, &gy, P->a_max);
        *ax = gx; *ay = gy;
        *at = gx * c + gy * s;
    } else {
        double v = vx * c + vy * s;
        double t = (io->fx[i] * c + io->fy[i] * s - k * v) / m;
        double an = v * om;
        double lim2 = P->a_max * P->a_max - an * an;
        double lim = sqrt(lim2 > 0 ? lim2 : 0.0);
        t = t > lim ? lim : (t < -lim ? -lim : t);
        *at = t;
        *ax = t * c - an * s;
        *ay = t * s + an * c;
    }
    if (hold) {
        double bx = -vx / dt, by = -vy / dt;
        clip_norm(&bx, &by, P->a_max);
        *ax = bx; *ay = by;
        *at = bx * c + by * s;
        *alpha = clipd(-om / dt, P->alpha_max);
    }
}

static int stage_accel(const pl_params *P, pl_io *io) {
    int64_t n = io->n;
    int layered = P->avoidance == 2;
    for (int64_t i = 0; i < n; i++) {
        int hold = layered && !io->released[i];
        accel_one(P, io, i, hold, &io->ax[i], &io->ay[i], &io->alpha[i], &io->at[i]);
        io->guard[i] = 0;
    }
    if (!(P->avoidance != 0 && P->guard) || io->nsense == 0) return 0;
    double *spd = malloc((size_t)n * 4 * sizeof(double));
    double *bx = malloc((size_t)n * 3 * sizeof(double));
    uint8_t *g = calloc((size_t)n, 1);
    if (!spd || !bx || !g) { free(spd); free(bx); free(g); return -1; }
    double *kap = spd + n, *stop = spd + 2 * n, *pvx = spd + 3 * n;
    for (int64_t i = 0; i < n; i++) {
        double sp = hypot(io->vx[i], io->vy[i]);
        spd[i] = sp;
        kap[i] = turn_margin(sp, P);
        stop[i] = stopping_path(sp, P);
    }
    double *by = bx + n, *bat = bx + 2 * n;
    int have_brake = 0;
    double *pvy = malloc((size_t)n * sizeof(double));
    if (!pvy) { free(spd); free(bx); free(g); return -1; }
    for (int64_t round = 0; round <= n; round++) {
        for (int64_t i = 0; i < n; i++) {
            pvx[i] = io->vx[i] + io->ax[i] * P->dt;
            pvy[i] = io->vy[i] + io->ay[i] * P->dt;
        }
        int changed = 0;
        for (int64_t e = 0; e < io->nsense; e++) {
            int64_t i = io->ssrc[e], j = io->sdst[e];
            if (io->guard[i] || g[i]) continue;
            double px = io->x[j] - io->x[i], py = io->y[j] - io->y[i];
            double d = hypot(px, py);
            double sep = (px * (pvx[j] - pvx[i]) + py * (pvy[j] - pvy[i])) / (d > 1e-9 ? d : 1e-9);
            if (!(sep < kap[i] + kap[j] - APPROACH_EPS)) continue;
            double gap = d - io->radius[i] - io->radius[j] - P->guard_margin;
            if (gap <= stop[i] + stop[j]) { g[i] = 1; changed = 1; }
        }
        if (!changed) break;
        if (!have_brake) {
            for (int64_t i = 0; i < n; i++) {
                double al;
                accel_one(P, io, i, 1, &bx[i], &by[i], &al, &bat[i]);
            }
            have_brake = 1;
        }
        for (int64_t i = 0; i < n; i++)
            if (g[i] && !io->guard[i]) {
                io->guard[i] = 1;
                io->ax[i] = bx[i]; io->ay[i] = by[i]; io->at[i] = bat[i];
            }
    }
    free(spd); free(bx); free(g); free(pvy);
    return 0;
}

/* ---- stage 4 -------------------------------------------------------------- */
static void stage_integrate(const pl_params *P, pl_io *io) {
    double dt = P->dt;
    for (int64_t i = 0; i < io->n; i++) {
        double om = clipd(io->om[i] + io->alpha[i] * dt, P->omega_max);
        double vx, vy, th;
        if (P->robot == 0) {
            vx = io->vx[i] + io->ax[i] * dt;
            vy = io->vy[i] + io->ay[i] * dt;
            clip_norm(&vx, &vy, P->v_max);
            th = io->th[i] + om * dt;
        } else {
            double c = cos(io->th[i]), s = sin(io->th[i]);
            double v = io->vx[i] * c + io->vy[i] * s;
            v = clipd(v + io->at[i] * dt, P->v_max);
            th = io->th[i] + om * dt;
            vx = v * cos(th);
            vy = v * sin(th);
        }
        io->x[i] += vx * dt;
        io->y[i] += vy * dt;
        double t = fmod(th + PI, 2.0 * PI);
        if (t < 0) t += 2.0 * PI;
        io->th[i] = t - PI;
        io->vx[i] = vx;
        io->vy[i] = vy;
        io->om[i] = om;
    }
}

/* returns 0 on success, 1 when an output list was too small (nedges / nsense hold the
 * sizes needed; call again with larger buffers), -1 when memory ran out */
int pl_step(const pl_params *P, pl_io *io, int stages) {
    if (stages & 1) {
        int r = stage_control(P, io);
        if (r) return r;
    }
    if (stages & 2) {
        if (stage_accel(P, io)) return -1;
    }
    if (stages & 4) stage_integrate(P, io);
    return 0;
}

int pl_abi_version(void) { return 1; }
