"""Pose from 3+ identified landmarks: undistort, all-root P3P, root selection,
least-squares refinement and covariance.  One code path serves the per-frame API
(:func:`solve`) and the batch API (:func:`solve_batch`, vectorised over poses).

Root selection, in order:
1. one candidate                -> ``unique``;
2. 4+ landmarks                 -> the candidate with the smallest reprojection error over
   all landmarks after refinement (``landmarks``); if the two best are indistinguishable
   and a prior is given, the prior decides (``prior``);
3. 3 landmarks and a prior      -> the candidate closest to the prior (``prior``):
   score = |C - C_p|^2 / sigma_pos^2 + angle(R R_p^T)^2 / sigma_rot^2;
4. otherwise                    -> ``ambiguous``: ok is False, all candidates reported.

Refinement: a few batched Gauss-Newton steps (:mod:`host.localizer.gauss_newton`).
With 4+ landmarks a pose whose refined RMS reprojection is well above what sigma_px
explains, or slightly above it while its other refined root ends nearly as low, also
gets a global start from OpenCV's SQPnP (kept only if it ends lower; ``global_start``):
all roots of a noise-sensitive triple can lie outside the right basin.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Optional

import numpy as np

from . import gn_native
from . import p3p as _p3p
from . import solve_native as _native
from .intrinsics import Intrinsics
from .refine import covariance as _covariance
from .gauss_newton import refine_gn, reprojection_cost
from .refine import information, rotation_angle

__all__ = ["Solution", "Candidate", "BatchSolution", "solve", "solve_batch",
           "SELECT_UNIQUE", "SELECT_LANDMARKS", "SELECT_PRIOR", "SELECT_AMBIGUOUS",
           "SELECT_NONE", "SELECTED_BY_NAME"]

# Codes match camera_pose_t.SELECT_* (SELECT_NONE = no candidate at all).
SELECT_UNIQUE, SELECT_LANDMARKS, SELECT_PRIOR, SELECT_AMBIGUOUS, SELECT_NONE = 0, 1, 2, 3, -1
SELECTED_BY_NAME = {0: "unique", 1: "landmarks", 2: "prior", 3: "ambiguous", -1: "none"}

DEFAULT_PRIOR_SIGMA_MM = 100.0
DEFAULT_PRIOR_SIGMA_DEG = 5.0


@dataclass
class Candidate:
    position: np.ndarray        # optical centre, world frame, mm
    rotation: np.ndarray        # world -> camera
    axis: np.ndarray            # optical axis (Eq. 3.12), world frame
    distances: np.ndarray       # ||PL_i|| of the P3P triple, mm
    reprojection_px: float      # RMS over all landmarks (before refinement)

    def to_dict(self) -> dict:
        return {"position": _jl(self.position), "rotation": _jl(self.rotation),
                "axis": _jl(self.axis), "distances": _jl(self.distances),
                "reprojection_px": _jf(self.reprojection_px)}


@dataclass
class Solution:
    ok: bool
    position: Optional[np.ndarray] = None
    rotation: Optional[np.ndarray] = None
    axis: Optional[np.ndarray] = None
    candidates: list = field(default_factory=list)
    chosen: int = -1
    selected_by: str = "none"
    covariance: Optional[np.ndarray] = None
    reprojection_px: float = float("nan")
    error: str = ""
    n_landmarks: int = 0
    triple: tuple = ()
    runner_up_px: float = float("nan")   # 4+ landmarks: RMS of the best rejected root
    global_start: bool = False           # refined from the SQPnP fallback start


    @property
    def selected_by_code(self) -> int:
        return {v: k for k, v in SELECTED_BY_NAME.items()}[self.selected_by]

    def to_dict(self) -> dict:
        return {"ok": bool(self.ok), "position": _jl(self.position),
                "rotation": _jl(self.rotation), "axis": _jl(self.axis),
                "candidates": [c.to_dict() for c in self.candidates],
                "chosen": int(self.chosen), "selected_by": self.selected_by,
                "covariance": _jl(self.covariance),
                "reprojection_px": _jf(self.reprojection_px), "error": self.error,
                "n_landmarks": int(self.n_landmarks), "triple": list(self.triple),
                "runner_up_px": _jf(self.runner_up_px),
                "global_start": bool(self.global_start)}


def _jf(x):
    x = float(x)
    return x if np.isfinite(x) else None


def _jl(a):
    if a is None:
        return None
    a = np.asarray(a, dtype=float)
    if not np.all(np.isfinite(a)):
        return None
    return a.tolist()


@dataclass
class BatchSolution:
    """Arrays over N poses (see :class:`Solution` for the meaning of each field)."""
    ok: np.ndarray                 # [N] bool
    position: np.ndarray           # [N, 3]
    rotation: np.ndarray           # [N, 3, 3]
    axis: np.ndarray               # [N, 3]
    covariance: np.ndarray         # [N, 6, 6]
    reprojection_px: np.ndarray    # [N]
    chosen: np.ndarray             # [N] index into the candidate axis, -1 if none
    selected_by: np.ndarray        # [N] SELECT_* code
    cand_valid: np.ndarray         # [N, 4]
    cand_position: np.ndarray      # [N, 4, 3]
    cand_rotation: np.ndarray      # [N, 4, 3, 3]
    cand_axis: np.ndarray          # [N, 4, 3]
    cand_distances: np.ndarray     # [N, 4, 3]
    cand_reprojection: np.ndarray  # [N, 4]
    triple: np.ndarray             # [N, 3] landmark indices used for P3P
    error: list                    # [N] str
    runner_up_px: np.ndarray = None  # [N] refined RMS of the best rejected root (4+)
    global_start: np.ndarray = None  # [N] pose came from the SQPnP fallback start

    @property
    def n_candidates(self) -> np.ndarray:
        return self.cand_valid.sum(axis=1)

    def __len__(self):
        return len(self.ok)

    def item(self, i: int) -> Solution:
        cands = [Candidate(self.cand_position[i, j], self.cand_rotation[i, j],
                           self.cand_axis[i, j], self.cand_distances[i, j],
                           float(self.cand_reprojection[i, j]))
                 for j in range(self.cand_valid.shape[1]) if self.cand_valid[i, j]]
        # chosen indexes the compacted candidate list
        order = list(np.nonzero(self.cand_valid[i])[0])
        chosen = order.index(self.chosen[i]) if self.chosen[i] in order else -1
        ok = bool(self.ok[i])
        return Solution(
            ok=ok,
            position=self.position[i] if ok else None,
            rotation=self.rotation[i] if ok else None,
            axis=self.axis[i] if ok else None,
            candidates=cands, chosen=chosen,
            selected_by=SELECTED_BY_NAME[int(self.selected_by[i])],
            covariance=self.covariance[i] if ok else None,
            reprojection_px=float(self.reprojection_px[i]),
            error=self.error[i], n_landmarks=int(self._k),
            triple=tuple(int(t) for t in self.triple[i]),
            runner_up_px=float(self.runner_up_px[i]) if self.runner_up_px is not None else np.nan,
            global_start=bool(self.global_start[i]) if self.global_start is not None else False)

    _k: int = 0


# --------------------------------------------------------------------- helpers
def _choose_triple(xn: np.ndarray) -> np.ndarray:
    """Indices [N, 3] of a well-spread triple in the (undistorted) image, greedy."""
    n, k, _ = xn.shape
    if k == 3:
        return np.tile(np.arange(3), (n, 1))
    x = np.where(np.isfinite(xn), xn, 0.0)
    cen = x.mean(axis=1, keepdims=True)
    a = np.argmax(np.sum((x - cen) ** 2, axis=-1), axis=1)
    pa = x[np.arange(n), a][:, None]
    b = np.argmax(np.sum((x - pa) ** 2, axis=-1), axis=1)
    pb = x[np.arange(n), b][:, None]
    area = np.abs((pb[..., 0] - pa[..., 0]) * (x[..., 1] - pa[..., 1])
                  - (pb[..., 1] - pa[..., 1]) * (x[..., 0] - pa[..., 0]))
    area[np.arange(n), a] = -1.0
    area[np.arange(n), b] = -1.0
    c = np.argmax(area, axis=1)
    return np.stack([a, b, c], axis=1)


def _normalise_priors(priors, n):
    """-> (pos [N,3] NaN where none, rot [N,3,3] NaN where none, sig_mm [N], sig_rad [N])."""
    pos = np.full((n, 3), np.nan)
    rot = np.full((n, 3, 3), np.nan)
    sig_p = np.full(n, DEFAULT_PRIOR_SIGMA_MM)
    sig_r = np.full(n, np.deg2rad(DEFAULT_PRIOR_SIGMA_DEG))
    if priors is None:
        return pos, rot, sig_p, sig_r
    if isinstance(priors, dict):
        p = priors.get("position")
        if p is not None:
            pos[:] = np.asarray(p, dtype=float).reshape(-1, 3)
        r = priors.get("rotation")
        if r is not None:
            r = np.asarray(r, dtype=float)
            rot[:] = r.reshape(-1, 3, 3)
        if priors.get("sigma_mm") is not None:
            sig_p[:] = priors["sigma_mm"]
        if priors.get("sigma_deg") is not None:
            sig_r[:] = np.deg2rad(np.asarray(priors["sigma_deg"], dtype=float))
        return pos, rot, sig_p, sig_r
    for i, pr in enumerate(priors):
        if pr is None:
            continue
        if pr.get("position") is not None:
            pos[i] = np.asarray(pr["position"], dtype=float).reshape(3)
        if pr.get("rotation") is not None:
            rot[i] = np.asarray(pr["rotation"], dtype=float).reshape(3, 3)
        if pr.get("sigma_mm") is not None:
            sig_p[i] = float(pr["sigma_mm"])
        if pr.get("sigma_deg") is not None:
            sig_r[i] = np.deg2rad(float(pr["sigma_deg"]))
    return pos, rot, sig_p, sig_r


def _prior_score(cpos, crot, ppos, prot, sig_p, sig_r):
    """[N, M] score of candidates against priors (NaN prior terms count as 0)."""
    dp = np.sum((cpos - ppos[:, None]) ** 2, axis=-1) / sig_p[:, None] ** 2
    dp = np.where(np.isfinite(ppos).all(axis=-1)[:, None], dp, 0.0)
    with np.errstate(invalid="ignore"):
        ang = rotation_angle(crot, prot[:, None])
    dr = np.where(np.isfinite(prot).all(axis=(-2, -1))[:, None], (ang / sig_r[:, None]) ** 2, 0.0)
    return dp + dr


def _validate(world, pixels):
    """Per-pose error strings ('' = fine) for shapes and values."""
    n, k = world.shape[0], world.shape[1]
    errs = [""] * n
    if k < 3:
        return [f"need at least 3 landmarks, got {k}"] * n
    fin_w = np.isfinite(world).all(axis=(1, 2))
    fin_p = np.isfinite(pixels).all(axis=(1, 2))
    for i in np.nonzero(~(fin_w & fin_p))[0]:
        errs[i] = ("world coordinates contain NaN or inf" if not fin_w[i]
                   else "pixels contain NaN or inf")
    # Collinear or coincident landmarks are caught on the P3P triple (the spread-out
    # triple chosen from all landmarks is collinear only if all of them are).
    return errs


RETRY_FACTOR = 1.5
CLOSE_RUNNER = 1.6


def _sqpnp_starts(intr, world, pixels):
    """Poses from cv2.solvePnP(SOLVEPNP_SQPNP) (a globally optimal PnP), NaN on failure."""
    import cv2
    K, dist = intr.opencv()
    n = len(world)
    R = np.full((n, 3, 3), np.nan)
    C = np.full((n, 3), np.nan)
    for i in range(n):
        try:
            ok, rv, tv = cv2.solvePnP(world[i], pixels[i], K, dist, flags=cv2.SOLVEPNP_SQPNP)
        except cv2.error:
            continue
        if ok:
            Ri = cv2.Rodrigues(rv)[0]
            R[i], C[i] = Ri, -Ri.T @ tv.reshape(3)
    return R, C




def _try_starts(intr, world, pixels, r, si, R2, C2, k, native=False):
    """Refine extra starts (pose indices si, possibly repeated) and keep, per pose, the
    best one where it ends with a lower RMS than the current solution."""
    if not len(si):
        return
    Rr, Cr, cr, Hr = refine_gn(intr, world[si], pixels[si], R2, C2, native=native)
    rr = np.where(np.isfinite(cr), np.sqrt(cr / k), np.inf)
    order = np.lexsort((rr, si))                    # by pose, then by RMS
    first = np.ones(len(order), dtype=bool)
    first[1:] = si[order[1:]] != si[order[:-1]]
    best = order[first]
    pi = si[best]
    better = rr[best] < r["rms"][pi] - 1e-9
    bi, b = pi[better], best[better]
    r["R"][bi], r["C"][bi], r["H"][bi], r["rms"][bi] = Rr[b], Cr[b], Hr[b], rr[b]
    r["sel"][bi] = SELECT_LANDMARKS
    r["global_start"][bi] = True


def _from_triple(intr, world, pixels, bear, tri, good, refine, has_prior, prior,
                 ambiguity_ratio, thorough=False, wt=None, bt=None, native=False):
    """Candidates of one landmark triple per pose, their selection and refinement.
    thorough: refine every candidate, not only the best and a close runner-up.
    wt, bt: the triple's landmarks and bearings if already gathered (as below)."""
    n, k = pixels.shape[:2]
    ar = np.arange(n)[:, None]
    if wt is None:
        wt = np.where(good[:, None, None], world[ar, tri], np.eye(3) * 1000.0)
    if bt is None:
        bt = np.where(good[:, None, None], bear[ar, tri], np.eye(3))
    cd = _candidates(intr, world, pixels, wt, bt, good, has_prior, prior, native)
    if k >= 4:
        top, Rt, Ct, Ht, rms = _refine_top(intr, world, pixels, cd, refine, thorough, native)
        out = _pick_refined(cd, top, Rt, Ct, Ht, rms, has_prior, ambiguity_ratio)
    else:
        out = _pick_by_prior(cd, has_prior)
    ok = (cd["ncand"] > 0) & (out["chosen"] >= 0)
    return {"valid": cd["valid"], "c": cd["c"], "creproj": cd["creproj"], **out, "ok": ok,
            "global_start": np.zeros(n, dtype=bool)}


def _candidates(intr, world, pixels, wt, bt, good, has_prior, prior, native):
    """The P3P roots of the triple (landmarks wt, bearings bt) per pose: the P3P result
    ``c``, ``valid`` [N, 4], the roots with placeholders where not valid (``R``, ``C``),
    their RMS reprojection over all landmarks ``creproj`` (NaN where not valid), their
    number ``ncand`` and their prior score ``pscore`` (inf where not valid)."""
    k = pixels.shape[1]
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        c = _p3p.p3p(wt, bt, native=native)
    valid = c["valid"] & good[:, None]
    fill_R = np.where(valid[..., None, None], c["rotation"], np.eye(3))
    fill_C = np.where(valid[..., None], c["position"], 0.0)
    creproj = np.full(valid.shape, np.nan)
    vi, vj = np.nonzero(valid)                  # only the real roots (about 2 of 4)
    if len(vi):
        creproj[vi, vj] = np.sqrt(reprojection_cost(intr, world[vi], pixels[vi],
                                                    fill_R[vi, vj], fill_C[vi, vj],
                                                    native=native) / k)
    if np.any(has_prior):
        pscore = np.where(valid, _prior_score(fill_C, fill_R, *prior), np.inf)
    else:                                       # only read where a pose has a prior
        pscore = np.where(valid, 0.0, np.inf)
    return {"c": c, "valid": valid, "R": fill_R, "C": fill_C, "creproj": creproj,
            "ncand": valid.sum(axis=1), "pscore": pscore}


def _refine_top(intr, world, pixels, cd, refine, thorough, native):
    """Refine the best candidate by reprojection, and the runner-up too when its
    reprojection is within reach of the best one's (every candidate if thorough).
    -> (top [N, nt] candidate indices, their R, C, information H (NaN where not
    refined) and RMS (inf where not valid))."""
    valid, creproj = cd["valid"], cd["creproj"]
    n, k = pixels.shape[:2]
    ar = np.arange(n)[:, None]
    order = np.argsort(np.where(valid, creproj, np.inf), axis=1)
    nt = order.shape[1] if thorough else 2
    top = order[:, :nt]
    tvalid = np.take_along_axis(valid, top, axis=1)
    Rt = cd["R"][ar, top]
    Ct = cd["C"][ar, top]
    Ht = np.full((n, nt, 6, 6), np.nan)
    pi = ()
    if refine:
        raw = np.take_along_axis(creproj, top, axis=1)
        need = tvalid.copy()
        if not thorough:
            need[:, 1] &= raw[:, 1] < 2.0 * raw[:, 0] + 1.0
        pi, ci = np.nonzero(need)
    rms = np.where(tvalid, np.take_along_axis(creproj, top, axis=1), np.inf)
    if refine and len(pi):
        Rr, Cr, cr, Hr = refine_gn(intr, world[pi], pixels[pi], Rt[pi, ci], Ct[pi, ci],
                                   native=native)
        fin = np.isfinite(cr)
        Rt[pi[fin], ci[fin]] = Rr[fin]
        Ct[pi[fin], ci[fin]] = Cr[fin]
        Ht[pi[fin], ci[fin]] = Hr[fin]
        rms[pi[fin], ci[fin]] = np.sqrt(cr[fin] / k)
    rms = np.where(np.isfinite(rms), rms, np.inf)
    return top, Rt, Ct, Ht, rms


def _pick_refined(cd, top, Rt, Ct, Ht, rms, has_prior, ambiguity_ratio):
    """4+ landmarks: keep the refined candidate with the lower RMS; when the two best are
    within ambiguity_ratio of each other and a pose has a prior, the prior decides."""
    ar = np.arange(len(top))
    srt = np.argsort(rms, axis=1)
    best, second = srt[:, 0], srt[:, 1]
    rb, ro = rms[ar, best], rms[ar, second]
    tie = np.isfinite(ro) & (ro <= ambiguity_ratio * rb + 1e-3)
    use_prior = tie & has_prior
    ps = np.take_along_axis(cd["pscore"], top, axis=1)
    ps_pair = np.stack([ps[ar, best], ps[ar, second]], 1)
    pick = np.where(use_prior & (ps_pair[:, 1] < ps_pair[:, 0]), second, best)
    other = np.where(pick == best, second, best)
    ncand = cd["ncand"]
    return {"chosen": np.where(ncand > 0, top[ar, pick], -1),
            "sel": np.where(ncand == 1, SELECT_UNIQUE,
                            np.where(use_prior, SELECT_PRIOR, SELECT_LANDMARKS)),
            "runner": np.where(np.isfinite(rms[ar, other]), rms[ar, other], np.nan),
            "R": Rt[ar, pick], "C": Ct[ar, pick], "H": Ht[ar, pick], "rms": rms[ar, pick]}


def _pick_by_prior(cd, has_prior):
    """3 landmarks: the only candidate, else the one closest to the prior, else none
    (ambiguous); no refinement, so no information matrix and no runner-up."""
    valid, ncand = cd["valid"], cd["ncand"]
    n = len(valid)
    ar = np.arange(n)
    bestp = np.argmin(cd["pscore"], axis=1)
    first = np.argmax(valid, axis=1)
    single = ncand == 1
    byprior = (ncand > 1) & has_prior
    chosen = np.where(single, first, np.where(byprior, bestp, -1))
    idx = np.maximum(chosen, 0)
    return {"chosen": chosen,
            "sel": np.where(single, SELECT_UNIQUE,
                            np.where(byprior, SELECT_PRIOR, SELECT_AMBIGUOUS)),
            "runner": np.full(n, np.nan), "R": cd["R"][ar, idx], "C": cd["C"][ar, idx],
            "H": np.full((n, 6, 6), np.nan), "rms": cd["creproj"][ar, idx]}


# ------------------------------------------------------------------------ API
def _batch_arrays(world, pixels):
    pixels = np.asarray(pixels, dtype=float)
    world = np.asarray(world, dtype=float)
    if pixels.ndim == 2:
        pixels = pixels[None]
    if world.ndim == 2:
        world = np.broadcast_to(world, pixels.shape[:2] + (3,))
    if world.ndim != 3 or world.shape[-1] != 3 or pixels.ndim != 3 or pixels.shape[-1] != 2 \
            or world.shape[:2] != pixels.shape[:2]:
        raise ValueError(f"shape mismatch: world {world.shape}, pixels {pixels.shape}; "
                         "expected [N, k, 3] and [N, k, 2]")
    return np.ascontiguousarray(world), np.ascontiguousarray(pixels)


def solve_batch(intr: Intrinsics, world, pixels, priors=None, sigma_px: float = 1.0,
                refine: bool = True, ambiguity_ratio: float = 1.5,
                native: bool = True) -> BatchSolution:
    """Solve N poses at once.

    world [N, k, 3] mm (or [k, 3], shared by all poses), pixels [N, k, 2] distorted
    pixels as detected.  priors: None, a dict {position, rotation, sigma_mm, sigma_deg}
    of arrays over N, or a list of per-pose dicts/None.  sigma_px scales the covariance.
    Never raises on bad values; shape errors raise ValueError.

    native: through the C kernel (:mod:`host.localizer.solve_native`) when it is
    available; False forces the numpy reference below (same results).
    """
    world, pixels = _batch_arrays(world, pixels)
    n, k = pixels.shape[:2]
    fn = gn_native.kernel() if native and n > 0 and k >= 3 else None
    if fn is not None:
        pr = _native.prior_rows(priors, n)
        out = _native.solve_rows(fn, _native.cam_row(intr), world, pixels, pr, sigma_px,
                                 refine, ambiguity_ratio)
        _native.finish_fallbacks(out, world, pixels, lambda i: intr, pr, sigma_px, refine,
                                 ambiguity_ratio)
        return _native.batch_from_rows(out, k)
    return _solve_batch_numpy(intr, world, pixels, priors, sigma_px, refine, ambiguity_ratio)


def _solve_batch_numpy(intr: Intrinsics, world, pixels, priors=None, sigma_px: float = 1.0,
                       refine: bool = True, ambiguity_ratio: float = 1.5,
                       native: bool = False) -> BatchSolution:
    """The numpy reference of :func:`solve_batch` (world, pixels: [N, k, 3], [N, k, 2]);
    native: let its P3P back end and refinement use their C kernels."""
    world = np.ascontiguousarray(world)
    n, k = pixels.shape[:2]
    errs = _validate(world, pixels)
    good = np.array([e == "" for e in errs], dtype=bool)
    xn, bear = _bearings(intr, pixels, good, errs)
    tri = _choose_triple(xn)
    wt, bt, deg_t = _gather_triple(world, bear, tri, good, errs)
    ppos, prot, sig_p, sig_r = _normalise_priors(priors, n)
    prior = (ppos, prot, sig_p, sig_r)
    has_prior = np.isfinite(ppos).all(axis=-1) | np.isfinite(prot).all(axis=(-2, -1))
    if np.any(deg_t):                          # same placeholder triple as any bad pose
        wt[deg_t] = np.eye(3) * 1000.0
        bt[deg_t] = np.eye(3)
    r = _from_triple(intr, world, pixels, bear, tri, good, refine, has_prior, prior,
                     ambiguity_ratio, wt=wt, bt=bt, native=native)
    if k >= 4 and refine:
        _retry_global(intr, world, pixels, r, sigma_px, native)
    return _batch_solution(intr, world, r, good, errs, tri, sigma_px)


def _bearings(intr: Intrinsics, pixels, good, errs):
    """Undistorted normalised points xn [N, k, 2] (0 where not finite) and unit bearings
    [N, k, 3]; a pose whose pixels cannot be undistorted gets its error and leaves good."""
    n, k = pixels.shape[:2]
    with np.errstate(invalid="ignore", over="ignore", divide="ignore"):
        xn = intr.undistort_normalized(intr.pixels_to_normalized(pixels))
    bad_ud = ~np.isfinite(xn).all(axis=(1, 2)) & good
    for i in np.nonzero(bad_ud)[0]:
        errs[i] = "pixel could not be undistorted (outside the calibrated field)"
    good &= ~bad_ud
    xn = np.where(np.isfinite(xn), xn, 0.0)
    bear = np.concatenate([xn, np.ones((n, k, 1))], axis=-1)
    bear /= np.linalg.norm(bear, axis=-1, keepdims=True)
    return xn, bear


def _gather_triple(world, bear, tri, good, errs):
    """The triple's landmarks wt and bearings bt [N, 3, 3] (placeholders where not good)
    and the poses whose triple is degenerate (deg_t [N]: they get their error and leave
    good)."""
    ar = np.arange(len(tri))[:, None]
    wt = np.where(good[:, None, None], world[ar, tri], np.eye(3) * 1000.0)
    bt = np.where(good[:, None, None], bear[ar, tri], np.eye(3))
    # A triple whose rays are (nearly) coplanar or whose landmarks are collinear.
    area_w = np.linalg.norm(np.cross(wt[:, 1] - wt[:, 0], wt[:, 2] - wt[:, 0]), axis=-1)
    size_w = np.max(np.linalg.norm(wt - wt[:, :1], axis=-1), axis=-1) ** 2
    deg_t = (area_w <= 1e-9 * np.maximum(size_w, 1e-300)) & good
    for i in np.nonzero(deg_t)[0]:
        errs[i] = "landmarks are collinear or coincident"
    good &= ~deg_t
    return wt, bt, deg_t


def _retry_global(intr, world, pixels, r, sigma_px, native):
    """4+ landmarks, refined: poses whose fit the pixel noise does not explain get a
    second, global start from OpenCV's SQPnP, kept only if it ends with a lower cost."""
    k = pixels.shape[1]
    # A refined RMS well above what the pixel noise explains means the triple's roots
    # may all have lain outside the right basin (a noise-sensitive triple).
    expect = sigma_px * np.sqrt((2.0 * k - 6.0) / k)
    retry = r["ok"] & (r["rms"] > RETRY_FACTOR * expect + 0.05)
    # Also a fit only slightly above the noise when the other refined root is nearly
    # as good: two basins of similar cost, so a third (the right one) may exist.
    with np.errstate(invalid="ignore"):
        retry |= r["ok"] & (r["rms"] > expect + 0.05) & (r["runner"] < CLOSE_RUNNER * r["rms"])
    si = np.nonzero(retry)[0]
    if len(si):
        R2, C2 = _sqpnp_starts(intr, world[si], pixels[si])
        okp = np.isfinite(C2).all(axis=1)
        _try_starts(intr, world, pixels, r, si[okp], R2[okp], C2[okp], k, native)


def _pose_errors(errs, ok, ncand):
    """Error strings of the poses without a solution that have none yet."""
    for i in np.nonzero(~ok)[0]:
        if errs[i]:
            continue
        if ncand[i] == 0:
            errs[i] = "no real solution of the visual-angle equations"
        elif not ok[i]:
            errs[i] = (f"ambiguous: {ncand[i]} candidate poses fit the 3 landmarks; "
                       "give a prior or a 4th landmark")


def _batch_solution(intr: Intrinsics, world, r, good, errs, tri, sigma_px) -> BatchSolution:
    """The BatchSolution of the selected poses r (:func:`_from_triple`): NaN where a
    pose has none, the covariance from the information matrix (computed where the
    refinement gave none)."""
    valid, c, chosen = r["valid"], r["c"], r["chosen"]
    ncand = valid.sum(axis=1)
    sel = np.where(ncand == 0, SELECT_NONE, r["sel"])
    ok = good & (ncand > 0) & (chosen >= 0)
    _pose_errors(errs, ok, ncand)
    R_out = np.where(ok[:, None, None], r["R"], np.nan)
    C_out = np.where(ok[:, None], r["C"], np.nan)
    fR = np.where(ok[:, None, None], R_out, np.eye(3))
    fC = np.where(ok[:, None], C_out, 0.0)
    H_out = r["H"]
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        have_H = np.isfinite(H_out).all(axis=(-2, -1))
        if not np.all(have_H):
            H_out[~have_H] = information(intr, world[~have_H], fR[~have_H], fC[~have_H])
        cov = _covariance(intr, world, fR, fC, sigma_px, H=H_out)
    cov = np.where(ok[:, None, None], cov, np.nan)
    # r["rms"] is the RMS at the returned pose (refined, or the raw candidate's)
    rms_out = np.where(ok & np.isfinite(r["rms"]), r["rms"], np.nan)
    out = BatchSolution(ok=ok, position=C_out, rotation=R_out, axis=R_out[:, 2, :],
                        covariance=cov, reprojection_px=rms_out, chosen=chosen,
                        selected_by=sel, cand_valid=valid, cand_position=c["position"],
                        cand_rotation=c["rotation"], cand_axis=c["axis"],
                        cand_distances=c["dist"], cand_reprojection=r["creproj"],
                        triple=tri, error=errs, runner_up_px=r["runner"],
                        global_start=r["global_start"])
    out._k = world.shape[1]
    return out


def solve(intr: Intrinsics, world, pixels, prior: Optional[dict] = None,
          sigma_px: float = 1.0, refine: bool = True, native: bool = True) -> Solution:
    """Pose of one frame.  Never raises: bad input gives Solution(ok=False, error=...).
    native: through the C kernel when it is available (False: the numpy reference)."""
    try:
        w = np.asarray(world, dtype=float)
        p = np.asarray(pixels, dtype=float)
    except (TypeError, ValueError) as e:
        return Solution(ok=False, error=f"bad input: {e}")
    if w.ndim != 2 or w.shape[-1] != 3:
        return Solution(ok=False, error=f"world must be a list of [x, y, z], got shape {w.shape}")
    if p.ndim != 2 or p.shape[-1] != 2:
        return Solution(ok=False, error=f"pixels must be a list of [u, v], got shape {p.shape}")
    if w.shape[0] != p.shape[0]:
        return Solution(ok=False, error=f"world has {w.shape[0]} points, pixels {p.shape[0]}")
    if w.shape[0] < 3:
        return Solution(ok=False, error=f"need at least 3 landmarks, got {w.shape[0]}",
                        n_landmarks=w.shape[0])
    try:
        fn = gn_native.kernel() if native else None
        if fn is not None:
            return _solve_one_native(fn, intr, w, p, prior, sigma_px, refine)
        priors = None if prior is None else [prior]
        b = _solve_batch_numpy(intr, w[None], p[None], priors=priors, sigma_px=sigma_px,
                               refine=refine)
    except (ValueError, TypeError, np.linalg.LinAlgError) as e:
        return Solution(ok=False, error=f"solver failed: {e}", n_landmarks=w.shape[0])
    return b.item(0)


_CAM_ROWS: dict = {}                 # id(Intrinsics) -> (the object, its camera row)


def _cam_row(intr):
    hit = _CAM_ROWS.get(id(intr))
    if hit is None or hit[0] is not intr:
        if len(_CAM_ROWS) > 64:
            _CAM_ROWS.clear()
        hit = _CAM_ROWS[id(intr)] = (intr, _native.cam_row(intr))
    return hit[1]


def _solve_one_native(fn, intr, w, p, prior, sigma_px, refine):
    """One pose through the kernel with as little Python around it as possible; a pose
    flagged for the global start or a numpy step gets it on its own row."""
    k = len(w)
    buf = np.concatenate((w.reshape(-1), p.reshape(-1), _cam_row(intr)))
    pr = None
    if prior is not None:
        pr = np.full(14, np.nan)
        if prior.get("position") is not None:
            pr[:3] = np.asarray(prior["position"], dtype=float).reshape(3)
        if prior.get("rotation") is not None:
            pr[3:12] = np.asarray(prior["rotation"], dtype=float).reshape(9)
        pr[12] = (DEFAULT_PRIOR_SIGMA_MM if prior.get("sigma_mm") is None
                  else float(prior["sigma_mm"]))
        pr[13] = np.deg2rad(DEFAULT_PRIOR_SIGMA_DEG if prior.get("sigma_deg") is None
                            else float(prior["sigma_deg"]))
    rows = np.empty((1, _native.O_SIZE))
    out = rows[0]
    base = buf.ctypes.data
    fn.solve(1, k, base, base + 24 * k, base + 40 * k, 0,
             None if pr is None else pr.ctypes.data, 14, float(sigma_px),
             1 if refine else 0, 1.5, rows.ctypes.data)
    if out[_native.O_RETRY] or out[_native.O_FALLBACK] or out[_native.O_COVSLOW]:
        W1, P1 = buf[:3 * k].reshape(1, k, 3), buf[3 * k:5 * k].reshape(1, k, 2)
        _native.global_starts(fn, rows, W1, P1, buf[5 * k:5 * k + 10], sigma_px)
        _native.slow_covariances(rows, sigma_px)
        prs = None if pr is None else pr.reshape(1, 14)
        _native.finish_fallbacks(rows, W1, P1, lambda i: intr, prs, sigma_px, refine, 1.5)
    return _native.solution_from_row(out, k)
