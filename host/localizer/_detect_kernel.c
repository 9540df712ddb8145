/* Native per-blob refinement of host.localizer.detect.detect_markers: for each candidate
 * component, in its window, the same steps as detect._refine (numpy / OpenCV):
 *
 *   ellipse test (blobs of at least shape_test_min_area px): binary moments of the
 *   component, Mahalanobis radius of every boundary pixel (a pixel of the component
 *   with a neighbour outside it, as lab - erode(lab, 3x3)), spread std / mean against
 *   the tolerance;
 *   region = dilate(lab, 5x5 ellipse); fg = darkest component pixel; bg = mean of the
 *   surrounding pixels, then of the brighter ones only; contrast test;
 *   weights clip((bg - I) / contrast, 0, 1) over the region in float32 (numpy's float32
 *   arithmetic), and their moments in double (as cv2.moments of a float image).
 * The component, its boundary and its dilation are worked on the bounding box grown by
 * a few pixels only; the rest of the window is surroundings by construction.
 *
 * Built into the localiser's native library by host/localizer/gn_native.py.
 */
#include <math.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

enum { D_OK = 0, D_CU, D_CV, D_WSUM, D_AX0, D_AX1, D_ANG, D_CON, D_SIZE };

/* cv2.getStructuringElement(MORPH_ELLIPSE, (5, 5)) is
 *   0 0 1 0 0 / 1 1 1 1 1 / 1 1 1 1 1 / 1 1 1 1 1 / 0 0 1 0 0   (used below, written out) */

int det_layout(void) { return D_SIZE; }

/* One candidate: component `label` with bounding box (x, y, bw, bh) in the image and
 * window [x0, x0 + ww) x [y0, y0 + wh).  P, Rg: scratch of (bw + 8) (bh + 8) bytes each
 * (the component and its dilation on the bounding box grown by 4 px, zero outside).
 * Returns 1 if accepted. */
static int refine_one(const uint8_t *gray, int gstride, const int32_t *labels, int lstride,
                      int label, int x, int y, int bw, int bh, int x0, int y0, int ww,
                      int wh, int area, const double *prm, unsigned char *P,
                      unsigned char *Rg, double *o)
{
    const double min_area = prm[0], shape_min = prm[1], spread = prm[2], min_con = prm[3];
    if (area < min_area) return 0;
    const int PW = bw + 8, PH = bh + 8;
    memset(P, 0, (size_t)PW * PH);
    memset(Rg, 0, (size_t)PW * PH);
    double fg = INFINITY;
    for (int i = 0; i < bh; i++) {
        const int32_t *L = labels + (size_t)(y + i) * lstride + x;
        const uint8_t *G = gray + (size_t)(y + i) * gstride + x;
        unsigned char *row = P + (size_t)(i + 4) * PW + 4;
        for (int j = 0; j < bw; j++)
            if (L[j] == label) {
                row[j] = 1;
                if (G[j] < fg) fg = G[j];
            }
    }
#define AT(A, i, j) (A)[(size_t)((i) + 4) * PW + (j) + 4]      /* bounding-box coords */
    if (area >= shape_min) {
        double n = 0, m10 = 0, m01 = 0, m20 = 0, m11 = 0, m02 = 0;
        for (int i = 0; i < bh; i++)
            for (int j = 0; j < bw; j++)
                if (AT(P, i, j)) {
                    n += 1; m10 += j; m01 += i;
                    m20 += (double)j * j; m11 += (double)j * i; m02 += (double)i * i;
                }
        const double mx = m10 / n, my = m01 / n;
        const double sxx = (m20 - m10 * mx) / n + 1.0 / 12, syy = (m02 - m01 * my) / n + 1.0 / 12;
        const double sxy = (m11 - m10 * my) / n;
        const double det = sxx * syy - sxy * sxy;
        if (det <= 0) return 0;
        double s = 0, s2 = 0;
        int nb = 0;
        for (int i = 0; i < bh; i++)
            for (int j = 0; j < bw; j++) {
                if (!AT(P, i, j)) continue;
                /* boundary = lab - erode(lab, 3x3): a neighbour outside the component */
                if (AT(P, i - 1, j - 1) && AT(P, i - 1, j) && AT(P, i - 1, j + 1) &&
                    AT(P, i, j - 1) && AT(P, i, j + 1) &&
                    AT(P, i + 1, j - 1) && AT(P, i + 1, j) && AT(P, i + 1, j + 1)) continue;
                const double ex = j - mx, ey = i - my;
                const double md = sqrt((syy * ex * ex - 2 * sxy * ex * ey + sxx * ey * ey) / det);
                s += md;
                s2 += md * md;
                nb++;
            }
        const double mean = s / nb;
        double var = s2 / nb - mean * mean;
        if (var < 0) var = 0;
        const double lmin = 0.5 * (sxx + syy) - sqrt(0.25 * (sxx - syy) * (sxx - syy) + sxy * sxy);
        const double tol = spread + 0.35 / (2.0 * sqrt(lmin > 1e-6 ? lmin : 1e-6));
        if (sqrt(var) / (mean + 1e-9) > tol) return 0;
    }
    /* region = dilate(lab, 5x5 ellipse): rows -1..1 over 5 columns, rows -2, +2 centre
     * only; kept where it lies in the window (OpenCV's border is the window's edge) */
    const int ia = y0 - y > -2 ? y0 - y : -2, ib = y0 + wh - y < bh + 2 ? y0 + wh - y : bh + 2;
    const int ja = x0 - x > -2 ? x0 - x : -2, jb = x0 + ww - x < bw + 2 ? x0 + ww - x : bw + 2;
    int n_reg = 0;
    double sum_reg = 0;
    for (int i = ia; i < ib; i++) {
        const uint8_t *G = gray + (size_t)(y + i) * gstride + x;
        for (int j = ja; j < jb; j++) {
            int r = AT(P, i - 2, j) | AT(P, i + 2, j);
            for (int di = -1; di <= 1 && !r; di++)
                r = AT(P, i + di, j - 2) | AT(P, i + di, j - 1) | AT(P, i + di, j) |
                    AT(P, i + di, j + 1) | AT(P, i + di, j + 2);
            if (r) {
                AT(Rg, i, j) = 1;
                n_reg++;
                sum_reg += G[j];
            }
        }
    }
    /* the surroundings: every window pixel outside the region */
    double sum_win = 0;
    for (int i = 0; i < wh; i++) {
        const uint8_t *G = gray + (size_t)(y0 + i) * gstride + x0;
        unsigned s = 0;
        for (int j = 0; j < ww; j++) s += G[j];
        sum_win += s;
    }
    const int n_out = ww * wh - n_reg;
    if (n_out < 4) return 0;
    const double m1 = (sum_win - sum_reg) / n_out;
    const float thr = (float)(m1 - 0.25 * (m1 - fg));
    int n_br = 0;
    double sum_br = 0;
    for (int i = 0; i < wh; i++) {
        const uint8_t *G = gray + (size_t)(y0 + i) * gstride + x0;
        const int bi = y0 + i - y;                 /* bounding-box row */
        const int in_rows = bi >= ia && bi < ib;
        for (int j = 0; j < ww; j++) {
            const float g = G[j];
            if (!(g > thr)) continue;
            const int bj = x0 + j - x;
            if (in_rows && bj >= ja && bj < jb && AT(Rg, bi, bj)) continue;
            n_br++;
            sum_br += g;
        }
    }
    const double bg = n_br >= 4 ? sum_br / n_br : m1;
    const double contrast = bg - fg;
    if (contrast < min_con) return 0;
    const float bgf = (float)bg, invc = (float)(1.0 / contrast);
    double w00 = 0, w10 = 0, w01 = 0, w20 = 0, w11 = 0, w02 = 0;
    for (int i = ia; i < ib; i++) {
        const uint8_t *G = gray + (size_t)(y + i) * gstride + x;
        const double wi = y + i - y0;              /* window coordinates, as cv2.moments */
        double r00 = 0, r10 = 0, r20 = 0;
        for (int j = ja; j < jb; j++) {
            if (!AT(Rg, i, j)) continue;
            const double wj = x + j - x0;
            float w = (bgf - (float)G[j]) * invc;
            w = w < 0.0f ? 0.0f : (w > 1.0f ? 1.0f : w);
            r00 += w;
            r10 += (double)w * wj;
            r20 += (double)w * wj * wj;
        }
        w00 += r00;
        w10 += r10;
        w20 += r20;
        w01 += r00 * wi;
        w11 += r10 * wi;
        w02 += r00 * wi * wi;
    }
#undef AT
    if (!(w00 > 0)) return 0;
    const double cu = w10 / w00, cv = w01 / w00;
    const double cxx = (w20 - w10 * cu) / w00, cyy = (w02 - w01 * cv) / w00;
    const double cxy = (w11 - w10 * cv) / w00;
    const double half_tr = 0.5 * (cxx + cyy);
    const double disc = sqrt(0.25 * (cxx - cyy) * (cxx - cyy) + cxy * cxy);
    o[D_CU] = cu + x0;
    o[D_CV] = cv + y0;
    o[D_WSUM] = w00;
    o[D_AX0] = 2.0 * sqrt(half_tr + disc);
    o[D_AX1] = 2.0 * sqrt(half_tr - disc > 0.0 ? half_tr - disc : 0.0);
    o[D_ANG] = 0.5 * atan2(2 * cxy, cxx - cyy);
    o[D_CON] = contrast;
    return 1;
}

/* n candidates: cand [n] component indices (label - 1), stats [*, 5] int32 (x, y, w, h,
 * area) of the components without the background; prm: min_area, shape_test_min_area,
 * max_shape_spread, min_contrast.  out [n, D_SIZE] (D_OK 0 for a rejected one). */
int det_refine(const uint8_t *gray, int h, int w, int gstride, const int32_t *labels,
               int lstride, const int32_t *stats, const int32_t *cand, int n,
               const double *prm, double *out)
{
    unsigned char *buf = NULL;
    size_t cap = 0;
    for (int t = 0; t < n; t++) {
        const int ci = cand[t];
        const int32_t *st = stats + 5 * (size_t)ci;
        const int x = st[0], y = st[1], bw = st[2], bh = st[3], area = st[4];
        const double big = 0.6 * (bw > bh ? bw : bh);
        const int m = big > 3 ? (int)big : 3;
        const int x0 = x - m > 0 ? x - m : 0, y0 = y - m > 0 ? y - m : 0;
        const int x1 = x + bw + m < w ? x + bw + m : w, y1 = y + bh + m < h ? y + bh + m : h;
        const int ww = x1 - x0, wh = y1 - y0;
        const size_t half = (size_t)(bw + 8) * (bh + 8), need = 2 * half;
        if (need > cap) {
            free(buf);
            buf = malloc(need);
            if (!buf) return -1;
            cap = need;
        }
        double *o = out + (size_t)t * D_SIZE;
        for (int q = 0; q < D_SIZE; q++) o[q] = 0.0;
        o[D_OK] = refine_one(gray, gstride, labels, lstride, ci + 1, x, y, bw, bh, x0, y0,
                             ww, wh, area, prm, buf, buf + half, o);
    }
    free(buf);
    return 0;
}
