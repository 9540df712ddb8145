"""Fast batched pose refinement: a few damped Gauss-Newton steps on the reprojection
error, for the solver's batch path.

Same model and parameters as :mod:`host.localizer.refine` (camera-frame point
X = R (L - C), perturbation (dC [mm], w [rad]) with R <- R exp([w]x), residuals in
distorted pixels), but written for speed over many poses at once:

* everything is kept as per-component arrays [N, k] (no stacking of small matrices):
  the projection, the Bouguet distortion and the analytic Jacobian are a fixed sequence
  of element-wise operations over all poses and landmarks;
* a small number of steps (the P3P start is already close: the error comes only
  from the pixel noise on the landmarks), each one residual + Jacobian evaluation, and
  only for the poses still moving (an active set); a step is kept only where it lowers
  the cost (else the damping grows ten-fold), so a pose never gets worse than its start;
* the 6x6 normal equations are kept as one [27, N] array (lower triangle of J^T J and
  J^T r, one dot product each) and solved by a Cholesky factorisation written out
  element-wise over all poses.

Returns the information matrix J^T J at the returned pose (for the covariance).
"""
from __future__ import annotations

import numpy as np

from . import gn_native
from .intrinsics import Intrinsics

__all__ = ["refine_gn", "reprojection_cost", "inv_spd6"]


def _terms(intr: Intrinsics, Wc, Pc, R, C, jacobian: bool):
    """Residuals (ru, rv) [k, N] and, if asked, the Jacobian [6, 2k, N] (parameter,
    residual u-then-v, pose).  Wc = (Wx, Wy, Wz), Pc = (pu, pv): components [k, N] (the
    pose axis last, so every element-wise operation runs along long contiguous rows;
    products are accumulated in place to keep temporaries few)."""
    x, y, iz, D, Rf, t = _normalised(Wc, R, C)
    xd, yd, dist = _distort(intr.kc, x, y, t)
    ru, rv = _residuals(intr, xd, yd, Pc)
    if not jacobian:
        return ru, rv, None
    J = _pose_jacobian(_distortion_jacobian(intr, x, y, dist), x, y, iz, D, Rf, t)
    k, n = ru.shape
    return ru, rv, J.reshape(6, 2 * k, n)


def _normalised(Wc, R, C):
    """Normalised image coordinates (x, y) [k, N] of the world points Wc in the cameras
    (R [N, 3, 3], C [N, 3]), 1 / Z (NaN behind the camera), the offsets D = L - C, the
    nine rotation entries [N] row by row, and a scratch array t [k, N]."""
    Wx, Wy, Wz = Wc
    Dx = Wx - C[:, 0]
    Dy = Wy - C[:, 1]
    Dz = Wz - C[:, 2]
    Rf = R.reshape(-1, 9).T.copy()
    R00, R01, R02, R10, R11, R12, R20, R21, R22 = Rf
    t = np.empty_like(Dx)

    def lin(a, b, c):            # a * Dx + b * Dy + c * Dz
        out = a * Dx
        np.multiply(b, Dy, out=t)
        out += t
        np.multiply(c, Dz, out=t)
        out += t
        return out
    X = lin(R00, R01, R02)
    Y = lin(R10, R11, R12)
    Z = lin(R20, R21, R22)
    Z[~(Z > 0)] = np.nan
    iz = np.divide(1.0, Z, out=Z)
    x = np.multiply(X, iz, out=X)
    y = np.multiply(Y, iz, out=Y)
    return x, y, iz, (Dx, Dy, Dz), Rf, t


def _distort(kc, x, y, t):
    """Bouguet distortion of the normalised points: (xd, yd) and the terms the Jacobian
    reuses (xx, yy, xy, r2, radial); t: a scratch array."""
    k1, k2, p1, p2, k3 = kc
    xx, yy, xy = x * x, y * y, x * y
    r2 = xx + yy
    radial = r2 * k3
    radial += k2
    radial *= r2
    radial += k1
    radial *= r2
    radial += 1.0
    # xd = radial x + 2 p1 xy + p2 (r2 + 2 xx);  yd = radial y + p1 (r2 + 2 yy) + 2 p2 xy
    xd = radial * x
    np.multiply(xx, 2.0, out=t)
    t += r2
    t *= p2
    xd += t
    np.multiply(xy, 2.0 * p1, out=t)
    xd += t
    yd = radial * y
    np.multiply(yy, 2.0, out=t)
    t += r2
    t *= p1
    yd += t
    np.multiply(xy, 2.0 * p2, out=t)
    yd += t
    return xd, yd, (xx, yy, xy, r2, radial)


def _residuals(intr: Intrinsics, xd, yd, Pc):
    """Model minus measured pixel (ru, rv) [k, N] of the distorted points (xd, yd)."""
    pu, pv = Pc
    fx, fy = intr.fc
    a = intr.alpha_c
    if a != 0.0:
        ru = yd * a
        ru += xd
        ru *= fx
    else:
        ru = xd * fx
    ru += intr.cc[0]
    ru -= pu
    rv = yd * fy
    rv += intr.cc[1]
    rv -= pv
    return ru, rv


def _distortion_jacobian(intr: Intrinsics, x, y, dist):
    """d pixel / d (x, y) normalised: the entries (a00, a01, a10, a11) [k, N] of
    A (d xd / d xn), A the pixel matrix (focal lengths and skew)."""
    k1, k2, p1, p2, k3 = intr.kc
    fx, fy = intr.fc
    a = intr.alpha_c
    xx, yy, xy, r2, radial = dist
    drad2 = r2 * (3.0 * k3)                                   # 2 d radial / d r2
    drad2 += 2.0 * k2
    drad2 *= r2
    drad2 += k1
    drad2 *= 2.0
    j00 = xx * drad2
    j00 += radial
    j00 += (2.0 * p1) * y
    j00 += (6.0 * p2) * x
    j01 = xy * drad2
    j01 += (2.0 * p1) * x
    j01 += (2.0 * p2) * y
    j11 = yy * drad2
    j11 += radial
    j11 += (6.0 * p1) * y
    j11 += (2.0 * p2) * x
    if a != 0.0:
        a00, a01 = fx * (j00 + a * j01), fx * (j01 + a * j11)
    else:
        a00, a01 = fx * j00, fx * j01
    return a00, a01, fy * j01, fy * j11


def _pose_jacobian(A, x, y, iz, D, Rf, t):
    """Jacobian [6, 2, k, N] of the pixels with respect to (dC, w), from d pixel / d
    (x, y) normalised A = (a00, a01, a10, a11) (overwritten), the camera points and the
    offsets D = L - C and rotation entries Rf of :func:`_normalised`."""
    a00, a01, a10, a11 = A
    R00, R01, R02, R10, R11, R12, R20, R21, R22 = Rf
    Dx, Dy, Dz = D
    k, n = x.shape
    J = np.empty((6, 2, k, n))
    # d pixel / d (X, Y, Z) = A(xd/xn) [[iz, 0, -x iz], [0, iz, -y iz]]
    for row, (q0, q1) in enumerate(((a00, a01), (a10, a11))):
        q0 *= iz
        q1 *= iz
        q2 = q0 * x
        np.multiply(q1, y, out=t)
        q2 += t
        np.negative(q2, out=q2)
        # g = q @ R  (d pixel / d L in the world frame); dpx/dC = -g; dpx/dw = -(g x D)
        g0, g1, g2 = J[0, row], J[1, row], J[2, row]
        for gc, (ra, rb, rc) in ((g0, (R00, R10, R20)), (g1, (R01, R11, R21)),
                                 (g2, (R02, R12, R22))):
            np.multiply(q0, ra, out=gc)
            np.multiply(q1, rb, out=t)
            gc += t
            np.multiply(q2, rc, out=t)
            gc += t
        for out, (u, du, v, dv) in ((J[3, row], (g2, Dy, g1, Dz)), (J[4, row], (g0, Dz, g2, Dx)),
                                    (J[5, row], (g1, Dx, g0, Dy))):
            np.multiply(u, du, out=out)
            np.multiply(v, dv, out=t)
            out -= t
        np.negative(g0, out=g0)
        np.negative(g1, out=g1)
        np.negative(g2, out=g2)
    return J


def _cholesky6(A):
    """Lower Cholesky factors of N symmetric 6x6 matrices A [N, 6, 6] (see _cholesky6_c)."""
    return _cholesky6_c([[A[:, i, j] for j in range(i + 1)] for i in range(6)])


def _cholesky6_c(A):
    """Lower Cholesky factors of N symmetric 6x6 matrices given as the lower-triangle
    components A[i][j] (i >= j, arrays [N]): nested lists of [N] arrays (L[i][j], i >= j)
    and the reciprocal diagonal; NaN rows where a pivot is not positive."""
    n = 6
    L = [[None] * n for _ in range(n)]
    inv_d = [None] * n
    with np.errstate(invalid="ignore", divide="ignore"):
        for j in range(n):
            d = A[j][j]
            for k in range(j):
                d = d - L[j][k] * L[j][k]
            d = np.sqrt(np.where(d > 0, d, np.nan))
            inv_d[j] = 1.0 / d
            L[j][j] = d
            for i in range(j + 1, n):
                v = A[i][j]
                for k in range(j):
                    v = v - L[i][k] * L[j][k]
                L[i][j] = v * inv_d[j]
    return L, inv_d


def _cholesky_solve_c(L, inv_d, g, with_y=False):
    """x [6 arrays] with L L^T x = g (g: 6 arrays [N]); with_y: (y, x), L y = g."""
    n = 6
    with np.errstate(invalid="ignore"):
        y = [None] * n
        for i in range(n):                                   # L y = g
            v = g[i]
            for k in range(i):
                v = v - L[i][k] * y[k]
            y[i] = v * inv_d[i]
        x = [None] * n
        for i in range(n - 1, -1, -1):                       # L^T x = y
            v = y[i]
            for k in range(i + 1, n):
                v = v - L[k][i] * x[k]
            x[i] = v * inv_d[i]
    return (y, x) if with_y else x


def _solve_spd6(A, g):
    """Solve A x = g for N symmetric positive definite 6x6 systems (A [N, 6, 6], g [N, 6])
    by a Cholesky factorisation written out over the N systems at once (one element-wise
    operation per matrix entry instead of one LAPACK call per system).  Rows whose
    factorisation breaks down (a non-positive pivot) give NaN."""
    L, inv_d = _cholesky6(A)
    return np.stack(_cholesky_solve_c(L, inv_d, [g[:, i] for i in range(6)]), axis=1)


def inv_spd6(A):
    """Inverses [N, 6, 6] of N symmetric positive definite 6x6 matrices (written-out
    Cholesky, A^-1 = L^-T L^-1); NaN where the factorisation breaks down."""
    n = 6
    L, inv_d = _cholesky6(A)
    M = [[None] * n for _ in range(n)]                       # M = L^-1 (lower)
    with np.errstate(invalid="ignore"):
        for i in range(n):
            M[i][i] = inv_d[i]
            for j in range(i - 1, -1, -1):
                v = L[i][j] * M[j][j]
                for k in range(j + 1, i):
                    v = v + L[i][k] * M[k][j]
                M[i][j] = -v * inv_d[i]
        out = np.empty(A.shape)
        for i in range(n):
            for j in range(i + 1):
                v = M[i][i] * M[i][j]
                for k in range(i + 1, n):
                    v = v + M[k][i] * M[k][j]
                out[:, i, j] = v
                out[:, j, i] = v
    return out


def _exp_update(R, w):
    """R exp([w]x) for rotation vectors w [N, 3] (Rodrigues, element-wise)."""
    wx, wy, wz = w[:, 0], w[:, 1], w[:, 2]
    th2 = wx * wx + wy * wy + wz * wz
    th = np.sqrt(th2)
    small = th2 < 1e-16
    ths = np.where(small, 1.0, th)
    sa = np.where(small, 1.0 - th2 / 6.0, np.sin(ths) / ths)
    sb = np.where(small, 0.5 - th2 / 24.0, (1.0 - np.cos(ths)) / np.where(small, 1.0, th2))
    E = np.empty(R.shape)
    E[:, 0, 0] = 1.0 - sb * (wy * wy + wz * wz)
    E[:, 1, 1] = 1.0 - sb * (wx * wx + wz * wz)
    E[:, 2, 2] = 1.0 - sb * (wx * wx + wy * wy)
    bxy, bxz, byz = sb * wx * wy, sb * wx * wz, sb * wy * wz
    E[:, 0, 1] = bxy - sa * wz
    E[:, 1, 0] = bxy + sa * wz
    E[:, 0, 2] = bxz + sa * wy
    E[:, 2, 0] = bxz - sa * wy
    E[:, 1, 2] = byz - sa * wx
    E[:, 2, 1] = byz + sa * wx
    return np.matmul(R, E)


def _split(world, pixels):
    """Components [k, N] of world [N, k, 3] and pixels [N, k, 2]."""
    world = np.asarray(world, dtype=float)
    pixels = np.asarray(pixels, dtype=float)
    return (tuple(np.ascontiguousarray(world[..., i].T) for i in range(3)),
            tuple(np.ascontiguousarray(pixels[..., i].T) for i in range(2)))


def reprojection_cost(intr: Intrinsics, world, pixels, R, C, native: bool = True):
    """Sum of squared pixel residuals [N] (NaN where a point is behind the camera);
    through the C kernel of :mod:`host.localizer.gn_native` when available."""
    fn = gn_native.kernel() if native else None
    if fn is not None:
        out = gn_native.cost(fn, intr, world, pixels, R, C)
        if out is not None:
            return out
    Wc, Pc = _split(world, pixels)
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        ru, rv, _ = _terms(intr, Wc, Pc, np.asarray(R, float), np.asarray(C, float), False)
    return np.sum(ru * ru + rv * rv, axis=0)


_PAIRS = [(i, j) for i in range(6) for j in range(i + 1)]   # lower triangle, row-major
_IDX = {p: n for n, p in enumerate(_PAIRS)}
_DIAG = [_IDX[(i, i)] for i in range(6)]


def _normal_terms(J, ru, rv, out=None):
    """[27, N]: rows 0-20 the lower triangle of H = J^T J (order _PAIRS), rows 21-26
    g = J^T r, from the Jacobian [6, 2k, N] and the residuals [k, N] (one dot product
    over the 2k residuals per entry, along contiguous rows)."""
    r = np.concatenate([ru, rv], axis=0)
    if out is None:
        out = np.empty((27, r.shape[1]))
    for p, (i, j) in enumerate(_PAIRS):
        np.einsum("kn,kn->n", J[i], J[j], out=out[p])
    for i in range(6):
        np.einsum("kn,kn->n", J[i], r, out=out[21 + i])
    return out


def refine_gn(intr: Intrinsics, world, pixels, R, C, iterations: int = 3,
              max_iterations: int = 10, damping: float = 1e-6, step_px2: float = 1e-4,
              continue_px2: float = 1e-2, native: bool = True):
    """Damped Gauss-Newton on the reprojection error, all poses at once.

    world [N, k, 3], pixels [N, k, 2], start R [N, 3, 3], C [N, 3].  ``iterations``
    steps over all poses; the few poses whose last step still moved their model pixels by
    more than sqrt(continue_px2) px in total then continue alone, up to
    ``max_iterations``, until a step moves them by less than sqrt(step_px2) px.  (Gauss-
    Newton converges quadratically near the solution: after a step of 0.1 px the next
    one is orders of magnitude smaller, far below the pixel noise.)  A pose stops as
    soon as a step moves it by less than sqrt(step_px2) px, and the later steps are
    computed only for the poses still moving (an active set).
    A step is kept only where it lowers the cost (else the damping grows ten-fold).
    Returns (R, C, cost [N], H [N, 6, 6] = J^T J at the returned pose).  Poses whose
    start is not finite keep cost NaN.

    State per pose: R, C, cost and the normal equations (H, g) at the current pose as
    one [27, N] array, so the active set is gathered and scattered in one operation.

    native: use the C kernel of :mod:`host.localizer.gn_native` (the same steps, one
    pose at a time) when it is available; False forces this numpy implementation.
    """
    fn = gn_native.kernel() if native else None
    if fn is not None:
        out = gn_native.refine(fn, intr, world, pixels, R, C, iterations, max_iterations,
                               damping, step_px2, continue_px2)
        if out is not None:
            return out
    R = np.array(R, dtype=float)
    C = np.array(C, dtype=float)
    Wc, Pc = _split(world, pixels)
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        s = _GNState(intr, Wc, Pc, R, C, damping)
        for it in range(max_iterations):
            if it == iterations:
                # past the common steps only the poses whose last step was large go on
                s.act = s.act[s.moved > continue_px2]
                s.full = False
            if not len(s.act):
                break
            step = _gn_step(s, step_px2)
            if step is None:
                break
            _try_step(intr, Wc, Pc, s, *step, damping)
        Hm = s.information()
    return s.R, s.C, np.where(s.ok, s.cost, np.nan), Hm


class _GNState:
    """The state of :func:`refine_gn` per pose: R [N, 3, 3], C [N, 3], cost [N], the
    damping lam [N] and the normal equations Hg [27, N] (:func:`_normal_terms`) at the
    current pose; ok: the start was finite; act: indices of the poses still moving (all
    of them while ``full``), moved: the squared pixel motion of their last step."""

    def __init__(self, intr, Wc, Pc, R, C, damping):
        n = len(R)
        ru, rv, J = _terms(intr, Wc, Pc, R, C, True)
        self.R, self.C = R, C
        self.cost = np.sum(ru * ru + rv * rv, axis=0)
        self.ok = ok = np.isfinite(self.cost)
        if not np.all(ok):
            J[..., ~ok] = 0.0
            ru[:, ~ok] = 0.0
            rv[:, ~ok] = 0.0
        self.Hg = _normal_terms(J, ru, rv)
        self.lam = np.full(n, damping)
        self.act = np.nonzero(ok)[0]
        self.full = len(self.act) == n
        self.moved = np.full(len(self.act), np.inf)

    def information(self):
        """J^T J [N, 6, 6] at the current poses (zero where the start was not finite)."""
        Hm = np.empty((len(self.R), 6, 6))
        for p, (i, j) in enumerate(_PAIRS):
            Hm[:, i, j] = self.Hg[p]
            Hm[:, j, i] = self.Hg[p]
        if not np.all(self.ok):
            Hm[~self.ok] = 0.0
        return Hm


def _gn_step(s: _GNState, step_px2):
    """The damped Gauss-Newton step of every active pose, as (-step [n_act, 6], their
    damping), or None when no pose would move by more than sqrt(step_px2) px.  Sets
    s.moved and drops the poses that would not move from the active set."""
    if s.full:
        Ha, la = s.Hg, s.lam
    else:
        Ha, la = s.Hg[:, s.act], s.lam[s.act]
    # damped system A = H + diag(lam H_ii + 1e-12), solved as A (-delta) = g
    f = 1.0 + la
    A = [[Ha[_IDX[(i, j)]] for j in range(i + 1)] for i in range(6)]
    dg = [A[i][i] * f + 1e-12 for i in range(6)]
    for i in range(6):
        A[i][i] = dg[i]
    Lc, inv_d = _cholesky6_c(A)
    y, d = _cholesky_solve_c(Lc, inv_d, [Ha[21 + i] for i in range(6)], True)
    # squared pixel motion of the step: d^T H d = d^T A d - sum (A_ii - H_ii) d_i^2
    # with d^T A d = |y|^2 (L y = g)
    moved = y[0] * y[0]
    for i in range(1, 6):
        moved += y[i] * y[i]
    for i in range(6):
        moved -= (dg[i] - Ha[_DIAG[i]]) * (d[i] * d[i])
    fin = np.isfinite(moved)
    if not np.all(fin):
        moved[~fin] = 0.0
    s.moved = moved
    mv = moved > step_px2
    if not np.any(mv):
        return None
    if not np.all(mv):
        s.act, s.moved, la = s.act[mv], moved[mv], la[mv]
        d = [x[mv] for x in d]
        s.full = False
    return np.stack(d, axis=1), la


def _try_step(intr, Wc, Pc, s: _GNState, delta, la, damping):
    """Take the step -delta [n_act, 6] of the active poses where it lowers the cost
    (their damping then shrinks ten-fold, else it grows ten-fold)."""
    act = s.act
    if s.full:
        Wa, Pa, Ra, Ca, ca = Wc, Pc, s.R, s.C, s.cost
    else:
        Wa = tuple(w[:, act] for w in Wc)
        Pa = tuple(p[:, act] for p in Pc)
        Ra, Ca, ca = s.R[act], s.C[act], s.cost[act]
    Cn = Ca - delta[:, :3]
    Rn = _exp_update(Ra, -delta[:, 3:])
    run, rvn, Jn = _terms(intr, Wa, Pa, Rn, Cn, True)
    cn = np.sum(run * run + rvn * rvn, axis=0)
    better = np.isfinite(cn) & (cn <= ca)
    lam_n = np.where(better, np.maximum(la * 0.1, damping), la * 10.0)
    if s.full and np.all(better):
        s.R, s.C, s.cost, s.lam = Rn, Cn, cn, lam_n
        _normal_terms(Jn, run, rvn, out=s.Hg)
        return
    s.lam[act] = lam_n
    if np.any(better):
        bi = act[better]
        s.R[bi], s.C[bi], s.cost[bi] = Rn[better], Cn[better], cn[better]
        s.Hg[:, bi] = _normal_terms(Jn[..., better], run[:, better], rvn[:, better])
    s.full = False
