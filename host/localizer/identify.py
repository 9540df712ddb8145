"""Which detected blob is which landmark: the concentric-circle pattern of Fig. 3.2.

Works in undistorted pixel coordinates, where the board-to-image map is a homography,
so the pattern's projective invariants hold exactly:

1. **Rays.**  The three markers at one angle lie on a line through the common centre
   (lines map to lines).  Each detection with two near neighbours on opposite sides,
   collinear with it, gives a candidate triple (inner, middle, outer).
2. **Centre vote by cross-ratio.**  Along a ray the board positions 0 (centre), r1, r2,
   r3 are fixed, so the 1-D projective map fitted to a triple predicts where the centre
   projects.  Triples from true rays agree on one point; spurious blobs do not.
3. **Angular labelling.**  Two neighbouring rays with a hypothesised index gap (1..3)
   and sense give a homography (7 points); the hypothesis that predicts the most of the
   remaining detections wins; the homography is refined on all matches.
4. **Absolute rotation from the checkerboard.**  The 12-fold circle pattern is
   disambiguated by sampling the checkerboard squares through each of the 12 rotated
   homographies (signed contrast white - black).  The board of ``board.py`` has 7 x 6
   squares: a half turn maps it onto itself with the colours swapped (contrast -c), a
   quarter turn does not map it onto itself (contrast ~0), so one rotation stands out
   and a single image gives a unique labelling (``resolved_by == "checker"``).  When it
   does not stand out (a symmetric board such as 6 x 6, or too little of the
   checkerboard in view) the near-best rotations are all kept, ordered by a prior if
   given (predicted pixels of some landmarks, ``"prior"``), else the result is flagged
   ``ambiguous``.

Blobs that match no predicted landmark are reported as rejected.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np

from host.localizer.board import THESIS_BOARD, Board, landmark_id

__all__ = ["Identification", "identify"]


@dataclass
class Labelling:
    ids: np.ndarray             # landmark ids
    index: np.ndarray           # indices into the detection array
    rotation: int               # absolute index of the reference ray (0..n-1)
    checker_score: float


@dataclass
class Identification:
    ok: bool = False
    error: str = ""
    labellings: list = field(default_factory=list)   # best first
    ambiguous: bool = False
    centre_px: tuple = (np.nan, np.nan)              # undistorted pixels
    n_rays: int = 0
    rejected: np.ndarray = field(default_factory=lambda: np.zeros(0, int))
    homography: np.ndarray | None = None             # board mm -> undistorted px (best)
    resolved_by: str = "none"        # absolute rotation from: checker | prior | ambiguous
    checker_margin: float = 0.0      # (best - second contrast) / best; 1 = clear, 0 = tie

    @property
    def ids(self):
        return self.labellings[0].ids if self.labellings else np.zeros(0, int)

    @property
    def index(self):
        return self.labellings[0].index if self.labellings else np.zeros(0, int)


def _undistort(intr, px):
    if intr is None:
        return np.asarray(px, float).copy()
    return intr.undistort_points(np.asarray(px, float))


def _find_triples(q: np.ndarray, max_angle_deg=6.0, max_ratio=2.2):
    n = len(q)
    if n < 3:
        return np.zeros((0, 3), int)
    d = np.linalg.norm(q[:, None] - q[None], axis=2)
    np.fill_diagonal(d, np.inf)
    k = min(4, n - 1)
    nb = np.argsort(d, axis=1)[:, :k]
    pairs = [(a, b) for a in range(k) for b in range(a + 1, k)]
    cosmax = -np.cos(np.deg2rad(max_angle_deg))
    out = []
    for a, b in pairs:
        i, kk = nb[:, a], nb[:, b]
        e1 = q[i] - q
        e2 = q[kk] - q
        n1 = np.linalg.norm(e1, axis=1)
        n2 = np.linalg.norm(e2, axis=1)
        cos = (e1 * e2).sum(1) / (n1 * n2 + 1e-12)
        ratio = np.maximum(n1, n2) / (np.minimum(n1, n2) + 1e-12)
        ok = (cos < cosmax) & (ratio < max_ratio)
        for j in np.nonzero(ok)[0]:
            out.append((i[j], j, kk[j]))
    return np.array(out, int).reshape(-1, 3)


def _centre_votes(q, triples, radii):
    """For each triple and both orientations: predicted centre, orientation flag."""
    r1, r2, r3 = radii
    votes = []
    for (i, j, k) in triples:
        direction = q[k] - q[i]
        length = np.linalg.norm(direction)
        u = direction / length
        ti, tk = float((q[i] - q[j]) @ u), float((q[k] - q[j]) @ u)
        for flip, (ta, tc) in enumerate(((ti, tk), (tk, ti))):
            # t = (al s + be) / (ga s + 1) through (r1, ta), (r2, 0), (r3, tc)
            A = np.array([[r1, 1.0, -r1 * ta], [r2, 1.0, 0.0], [r3, 1.0, -r3 * tc]])
            try:
                al, be, ga = np.linalg.solve(A, [ta, 0.0, tc])
            except np.linalg.LinAlgError:
                continue
            if abs(be - ta) > 25 * length or (be - ta) * (tc - ta) >= 0:
                continue              # the centre must lie beyond the inner marker
            votes.append((q[j] + be * u, length, i if flip == 0 else k, j, k if flip == 0 else i))
    return votes


def _consensus(votes, min_support):
    if not votes:
        return None
    cs = np.array([v[0] for v in votes])
    tol = np.array([0.12 * v[1] for v in votes])
    d = np.linalg.norm(cs[:, None] - cs[None], axis=2)
    support = d < np.maximum(tol[:, None], tol[None, :])
    mids = np.array([v[3] for v in votes])
    best, best_n = None, 0
    for a in range(len(votes)):
        n = len(set(mids[support[a]].tolist()))
        if n > best_n:
            best, best_n = a, n
    if best_n < min_support:
        return None
    chosen, seen = [], set()
    for b in np.nonzero(support[best])[0]:
        if votes[b][3] not in seen:
            seen.add(votes[b][3])
            chosen.append(votes[b])
    return chosen


def _line_intersection(q, rays):
    A, rhs = [], []
    for inner, mid, outer in rays:
        d = q[outer] - q[inner]
        nrm = np.array([-d[1], d[0]]) / np.linalg.norm(d)
        A.append(nrm)
        rhs.append(nrm @ q[mid])
    sol, *_ = np.linalg.lstsq(np.array(A), np.array(rhs), rcond=None)
    return sol


def _homography(src, dst):
    H, _ = cv2.findHomography(np.asarray(src, np.float64), np.asarray(dst, np.float64), 0)
    return H


def _apply(H, pts):
    p = np.c_[pts, np.ones(len(pts))] @ H.T
    return p[:, :2] / p[:, 2:3]


def _orientation(H):
    """Sign of the Jacobian determinant of board (X, Y) -> image (u, v) at the centre.

    Negative for a camera on the +Z side of the board with image v pointing down.
    """
    J = H[:2, :2] * H[2, 2] - np.outer(H[:2, 2], H[2, :2])
    return float(np.sign(np.linalg.det(J) * np.sign(H[2, 2])))


def _match(pred, q, tol):
    """Mutual nearest neighbours within tol: list of (pred index, detection index)."""
    d = np.linalg.norm(pred[:, None] - q[None], axis=2)
    a = d.argmin(1)
    b = d.argmin(0)
    return [(i, a[i]) for i in range(len(pred)) if d[i, a[i]] < tol and b[a[i]] == i]


def identify(pixels, intr=None, gray=None, board: Board = THESIS_BOARD, prior_px=None,
             min_rays: int = 3, min_contrast: float = 20.0, min_checker_coverage: float = 0.3,
             checker_margin: float = 0.5) -> Identification:
    """Label detected marker centres (distorted pixels [n, 2]) with board landmark ids.

    ``gray``: the image, used to fix the absolute rotation from the checkerboard.
    ``prior_px``: optional {landmark id: predicted distorted pixel} to order the
    labellings (e.g. from the last pose) when the checkerboard does not decide.

    The absolute rotation is taken from the checkerboard alone (``resolved_by`` =
    ``"checker"``) when the best rotation's contrast (white - black grey levels) is at
    least ``min_contrast``, at least ``min_checker_coverage`` of its sample points are
    inside the image, and every other rotation's contrast is below
    ``(1 - checker_margin)`` of it.  Otherwise (symmetric board, checkerboard occluded or
    out of view) every rotation within 70 % of the best is kept and ``prior_px`` orders
    them (``"prior"``), else ``"ambiguous"`` with all of them in ``labellings``.
    """
    res = Identification()
    px = np.asarray(pixels, float).reshape(-1, 2)
    if len(px) < 3 * min_rays:
        res.error = f"too few blobs ({len(px)})"
        return res
    q = _undistort(intr, px)
    chosen = _consensus(_centre_votes(q, _find_triples(q), tuple(board.radii_mm)), min_rays)
    if chosen is None:
        res.error = "no concentric ray structure found"
        return res
    centre, r0, r1 = _reference_rays(q, chosen)
    res.centre_px = tuple(centre)
    res.n_rays = len(chosen)
    fit = _fit_pattern(q, centre, r0, r1, board)
    if fit is None:
        res.error = "no homography hypothesis with the board's orientation"
        return res
    H, m, keys = fit
    if len(m) < 3 * min_rays - 1:
        res.error = f"pattern fit matched only {len(m)} blobs"
        return res
    used = {b for _, b in m}
    res.rejected = np.array(sorted(set(range(len(px))) - used), int)
    # ---- absolute rotation: score the checkerboard through each rotation
    npc = board.n_per_circle
    if gray is not None:
        scores, coverage = _checker_scores(H, board, gray, intr, npc)
    else:
        scores, coverage = np.zeros(npc), np.zeros(npc)
    idx = np.array([b for _, b in m])

    def labelling(k):
        ids = np.array([landmark_id(keys[a][0] + 1, (keys[a][1] + k) % npc + 1) for a, _ in m])
        return Labelling(ids=ids, index=idx, rotation=k, checker_score=float(scores[k]))

    _choose_rotation(res, labelling, scores, coverage,
                     (min_contrast, min_checker_coverage, checker_margin), px, prior_px)
    res.ambiguous = res.resolved_by == "ambiguous"
    res.homography = _absolute_homography(H, res.labellings[0].rotation, npc)
    res.ok = True
    return res


def _reference_rays(q, chosen):
    """The common centre of the rays of the chosen votes (least squares through their
    lines) and the two rays, neighbours in angle, with the smallest angle between them:
    (centre, r0, r1), each ray (inner, middle, outer) detection indices."""
    rays = [(v[2], v[3], v[4]) for v in chosen]
    centre = _line_intersection(q, rays)
    ang = np.array([np.arctan2(*(q[m] - centre)[::-1]) for _, m, _ in rays])
    order = np.argsort(ang)
    rays = [rays[o] for o in order]
    ang = ang[order]
    gaps = np.diff(np.r_[ang, ang[0] + 2 * np.pi])
    ref = int(np.argmin(gaps))
    return centre, rays[ref], rays[(ref + 1) % len(rays)]


def _relative_board(board: Board):
    """The markers in the "relative" frame (the reference ray at index 0): {(circle,
    index): (x, y) mm}, its keys in order and their points [n, 2]."""
    npc = board.n_per_circle
    step = 2 * np.pi / npc
    a0 = np.deg2rad(board.first_angle_deg)
    rel_xy = {}
    for c, r in enumerate(tuple(board.radii_mm)):
        for j in range(npc):
            rel_xy[(c, j)] = (r * np.cos(a0 + j * step), r * np.sin(a0 + j * step))
    keys = list(rel_xy)
    return rel_xy, keys, np.array([rel_xy[k] for k in keys])


def _fit_pattern(q, centre, r0, r1, board: Board):
    """Homography relative board mm -> undistorted px from the centre and the reference
    rays r0, r1 (index gap 1..3), the hypothesis that predicts the most detections,
    refined on its matches: (H, matches [(board point, detection)], board point keys),
    or None when no hypothesis has the board's orientation."""
    npc = board.n_per_circle
    rel_xy, keys, rel = _relative_board(board)
    spacing = min(np.linalg.norm(q[r0[1]] - q[r0[0]]), np.linalg.norm(q[r0[2]] - q[r0[1]]))
    tol = max(1.5, 0.35 * spacing)
    best = None
    # The view is orientation-reversing (camera on the board's +Z side), so increasing
    # image angle means decreasing board index: only sense -1 can fit.
    for sense in (-1,):
        for gap in (1, 2, 3):
            src = [(0.0, 0.0)] + [rel_xy[(c, 0)] for c in range(3)] + \
                  [rel_xy[(c, (sense * gap) % npc)] for c in range(3)]
            dst = [centre] + [q[i] for i in r0] + [q[i] for i in r1]
            H = _homography(src, dst)
            if H is None or _orientation(H) >= 0:
                continue              # mirrored view: the camera is on the board's +Z side
            pred = _apply(H, rel)
            m = _match(pred, q, tol)
            err = float(np.mean(np.linalg.norm(pred[[a for a, _ in m]] - q[[b for _, b in m]],
                                               axis=1))) if m else 1e9
            if best is None or (len(m), -err) > (len(best[1]), -best[2]):
                best = (H, m, err)
    if best is None:
        return None
    H, m, _ = best
    for _ in range(2):                       # refine on every match
        if len(m) < 4:
            break
        H = _homography(rel[[a for a, _ in m]], q[[b for _, b in m]])
        m = _match(_apply(H, rel), q, tol)
    return H, m, keys


def _absolute_homography(H, k, npc):
    """Absolute board mm -> undistorted px, from the relative homography H of
    :func:`_fit_pattern` and the absolute index k of its reference ray."""
    step = 2 * np.pi / npc
    rot = np.array([[np.cos(k * step), np.sin(k * step), 0], [-np.sin(k * step), np.cos(k * step), 0],
                    [0, 0, 1]])
    return H @ rot


def _choose_rotation(res: Identification, labelling, scores, coverage, limits, px, prior_px):
    """Set res.labellings (best first), resolved_by and checker_margin from the
    checkerboard contrast ``scores`` [n] of each absolute rotation and the fraction
    ``coverage`` [n] of its samples in view; limits: (min_contrast,
    min_checker_coverage, checker_margin) of :func:`identify`."""
    min_contrast, min_checker_coverage, checker_margin = limits
    best_k = int(np.argmax(scores))
    top = float(scores[best_k])
    second = float(np.max(np.delete(scores, best_k)))
    res.checker_margin = (top - second) / top if top > 0 else 0.0
    if (top >= min_contrast and coverage[best_k] >= min_checker_coverage
            and second <= (1.0 - checker_margin) * top):
        # An asymmetric checkerboard (odd x even squares: a half turn swaps the colours)
        # leaves exactly one rotation with the right contrast: unique from this image alone.
        res.labellings = [labelling(best_k)]
        res.resolved_by = "checker"
        return
    # Fallback: symmetric board, or too little of the checkerboard visible.  Keep every
    # rotation whose contrast is close to the best and let the prior order them.
    cands = list(range(len(scores)))      # no checkerboard contrast: no information
    if top >= min_contrast:
        cands = [k for k in range(len(scores)) if scores[k] >= 0.7 * top]
        cands.sort(key=lambda k: -scores[k])
    labs = [labelling(k) for k in cands]
    res.resolved_by = "ambiguous" if len(labs) > 1 else "checker"
    if prior_px and len(labs) > 1:
        labs, decided = _order_by_prior(labs, px, prior_px)
        if decided:
            res.resolved_by = "prior"
    res.labellings = labs


def _order_by_prior(labs, px, prior_px):
    """The labellings sorted by the median distance of their detections (distorted px)
    to the prior's predicted pixels, and whether the best is clearly the closest (less
    than half the second's)."""
    def cost(lab):
        d = [np.linalg.norm(px[i] - np.asarray(prior_px[l]))
             for l, i in zip(lab.ids, lab.index) if int(l) in prior_px]
        return np.median(d) if d else np.inf
    labs = sorted(labs, key=cost)
    costs = [cost(lab) for lab in labs]
    return labs, bool(np.isfinite(costs[0]) and costs[0] < 0.5 * costs[1])


def _checker_scores(H, board: Board, gray, intr, npc):
    """Contrast (white - black) of the checker squares for each absolute rotation k, and
    the fraction of the sample points inside the image."""
    cols, rows = board.squares
    s = board.square_mm
    xs, ys = -cols * s / 2, -rows * s / 2
    f = np.array([(0.3, 0.3), (0.7, 0.3), (0.3, 0.7), (0.7, 0.7)])
    r, c = np.mgrid[0:rows, 0:cols]
    r, c = r.reshape(-1, 1), c.reshape(-1, 1)
    pts = np.stack([xs + (c + f[:, 0]) * s, ys + (r + f[:, 1]) * s], axis=-1).reshape(-1, 2)
    sign = np.repeat(np.where((r + c).reshape(-1) % 2 == 0, 1.0, -1.0), len(f))   # +1 = black
    a = -2 * np.pi * np.arange(npc) / npc            # absolute -> relative board coordinates
    ca, sa = np.cos(a)[:, None], np.sin(a)[:, None]
    rel = np.stack([ca * pts[:, 0] - sa * pts[:, 1], sa * pts[:, 0] + ca * pts[:, 1]], axis=-1)
    qq = _apply(H, rel.reshape(-1, 2))
    if intr is not None:
        qq = intr.normalized_to_pixels(intr.distort_normalized(intr.pixels_to_normalized(qq)))
    qq = qq.reshape(npc, -1, 2)
    h, w = gray.shape[:2]
    out = np.zeros(npc)
    cov = np.zeros(npc)
    with np.errstate(invalid="ignore"):
        ui, vi = np.rint(qq[..., 0]), np.rint(qq[..., 1])
        inside = (ui >= 0) & (ui < w) & (vi >= 0) & (vi < h)
    ui = np.where(inside, ui, 0).astype(int)
    vi = np.where(inside, vi, 0).astype(int)
    vals = gray[vi, ui].astype(float)
    for k in range(npc):
        m = inside[k]
        white, black = m & (sign < 0), m & (sign > 0)
        if m.sum() < 8 or not white.any() or not black.any():
            continue
        out[k] = vals[k][white].mean() - vals[k][black].mean()
        cov[k] = m.mean()
    return out, cov
