"""The native pose solver: :func:`host.localizer.solver.solve` and ``solve_batch`` through
the C kernel ``_solve_kernel.c`` (built and loaded by :mod:`host.localizer.gn_native`).

The kernel does, per pose, every step of the numpy reference in ``solver.py`` (same
order of operations) and writes one row of ``O_SIZE`` numbers (offsets below, mirrored
from the C source).  What stays here, as in the reference:

* OpenCV's SQPnP global start for the poses the kernel flags (``O_RETRY``); the kernel's
  ``loc_retry`` refines it and keeps it where it ends lower;
* the numpy path for the rare pose whose quartic needs the companion-matrix eigenvalues
  (``O_FALLBACK``) and for an ill-conditioned information matrix (``O_COVSLOW``).
"""
from __future__ import annotations

import math

import numpy as np

from .intrinsics import Intrinsics

# Row layout (see _solve_kernel.c).
O_OK, O_ERR, O_SEL, O_CHOSEN, O_NCAND, O_RETRY, O_FALLBACK, O_COVSLOW, O_GLOBAL = range(9)
O_RMS, O_RUNNER, O_TRI, O_R, O_C, O_H, O_COV = 9, 10, 11, 14, 23, 26, 62
O_CVALID, O_CPOS, O_CROT, O_CAXIS, O_CDIST, O_CREPROJ, O_SIZE = 98, 102, 114, 150, 162, 174, 178

ERRORS = {1: "world coordinates contain NaN or inf",
          2: "pixels contain NaN or inf",
          3: "pixel could not be undistorted (outside the calibrated field)",
          4: "landmarks are collinear or coincident",
          5: "no real solution of the visual-angle equations"}
E_AMBIGUOUS = 6


def error_text(code: int, ncand: int) -> str:
    if code == E_AMBIGUOUS:
        return (f"ambiguous: {ncand} candidate poses fit the 3 landmarks; "
                "give a prior or a 4th landmark")
    return ERRORS.get(code, "")


def error_code(text: str) -> int:
    if text.startswith("ambiguous"):
        return E_AMBIGUOUS
    for code, t in ERRORS.items():
        if t == text:
            return code
    return 0


def cam_row(intr: Intrinsics) -> np.ndarray:
    return np.array([intr.fc[0], intr.fc[1], intr.cc[0], intr.cc[1], intr.alpha_c,
                     *intr.kc], dtype=float)


def cam_intrinsics(cam) -> Intrinsics:
    return Intrinsics(fc=(cam[0], cam[1]), cc=(cam[2], cam[3]), alpha_c=cam[4],
                      kc=tuple(cam[5:10]))


def prior_rows(priors, n: int):
    """[n, 14] (position, rotation, sigma_mm, sigma_rad; NaN where not given) from the
    priors of solver.solve_batch, or None without any prior."""
    if priors is None:
        return None
    from .solver import _normalise_priors
    pos, rot, sp, sr = _normalise_priors(priors, n)
    return np.ascontiguousarray(np.concatenate([pos, rot.reshape(n, 9), sp[:, None],
                                                sr[:, None]], axis=1))


def _sqpnp(cam, W, P):
    """(R, C) from cv2.solvePnP(SOLVEPNP_SQPNP), or None."""
    import cv2
    K = np.array([[cam[0], cam[4] * cam[0], cam[2]], [0.0, cam[1], cam[3]], [0.0, 0.0, 1.0]])
    try:
        ok, rv, tv = cv2.solvePnP(W, P, K, np.asarray(cam[5:10]), flags=cv2.SOLVEPNP_SQPNP)
    except cv2.error:
        return None
    if not ok:
        return None
    R = cv2.Rodrigues(rv)[0]
    C = -R.T @ tv.reshape(3)
    if not np.all(np.isfinite(C)):
        return None
    return R, C


def solve_rows(fn, cams, world, pixels, priors=None, sigma_px=1.0, refine=True,
               ambiguity_ratio=1.5):
    """Rows [N, O_SIZE] for world [N, k, 3], pixels [N, k, 2] (C-contiguous floats),
    cams [10] (one camera) or [N, 10], priors None or [N, 14].  Poses flagged for the
    numpy path keep O_FALLBACK set (see :func:`finish_fallbacks`)."""
    n, k = pixels.shape[:2]
    cams = np.ascontiguousarray(cams, dtype=float)
    stride = 10 if cams.ndim == 2 else 0
    out = np.empty((n, O_SIZE))
    pr = None if priors is None else np.ascontiguousarray(priors, dtype=float)
    rc = fn.solve(n, k, world.ctypes.data, pixels.ctypes.data, cams.ctypes.data, stride,
                  None if pr is None else pr.ctypes.data, 14 if pr is not None else 0,
                  float(sigma_px), int(bool(refine)), float(ambiguity_ratio),
                  out.ctypes.data)
    if rc != 0:
        raise MemoryError("native solver: out of memory")
    global_starts(fn, out, world, pixels, cams, sigma_px)
    slow_covariances(out, sigma_px)
    return out


def global_starts(fn, out, world, pixels, cams, sigma_px):
    """SQPnP starts for the rows flagged O_RETRY, refined and kept by the kernel where
    they end lower.  world, pixels, cams: C-contiguous (cams [10] or [N, 10])."""
    retry = np.nonzero(out[:, O_RETRY] != 0)[0]
    if not len(retry):
        return
    stride = 10 if cams.ndim == 2 else 0
    k = world.shape[1]
    idx, R2, C2 = [], [], []
    for i in retry:
        st = _sqpnp(cams[i] if stride else cams, world[i], pixels[i])
        if st is not None:
            idx.append(i)
            R2.append(st[0])
            C2.append(st[1])
    if idx:
        ia = np.array(idx, dtype=np.int32)
        R2a = np.ascontiguousarray(R2, dtype=float)
        C2a = np.ascontiguousarray(C2, dtype=float)
        fn.retry(len(ia), ia.ctypes.data, k, world.ctypes.data, pixels.ctypes.data,
                 cams.ctypes.data, stride, R2a.ctypes.data, C2a.ctypes.data,
                 float(sigma_px), out.ctypes.data)


def slow_covariances(out, sigma_px):
    """The numpy covariance (eigen-decomposition) for the rows flagged O_COVSLOW."""
    slow = np.nonzero(out[:, O_COVSLOW] != 0)[0]
    if len(slow):
        from .refine import covariance
        H = out[slow, O_H:O_H + 36].reshape(-1, 6, 6)
        out[slow, O_COV:O_COV + 36] = covariance(None, None, None, None, sigma_px,
                                                 H=H).reshape(-1, 36)


def rows_from_batch(b, out, idx):
    """Write the poses of a numpy BatchSolution ``b`` into rows ``out[idx]``."""
    for j, i in enumerate(idx):
        o = out[i]
        o[:] = np.nan
        o[O_OK] = b.ok[j]
        o[O_ERR] = error_code(b.error[j])
        o[O_SEL] = b.selected_by[j]
        o[O_CHOSEN] = b.chosen[j]
        o[O_NCAND] = b.cand_valid[j].sum()
        o[O_RETRY] = o[O_FALLBACK] = o[O_COVSLOW] = 0
        o[O_GLOBAL] = b.global_start[j]
        o[O_RMS] = b.reprojection_px[j]
        o[O_RUNNER] = b.runner_up_px[j]
        o[O_TRI:O_TRI + 3] = b.triple[j]
        o[O_R:O_R + 9] = b.rotation[j].reshape(9)
        o[O_C:O_C + 3] = b.position[j]
        o[O_COV:O_COV + 36] = b.covariance[j].reshape(36)
        o[O_CVALID:O_CVALID + 4] = b.cand_valid[j]
        o[O_CPOS:O_CPOS + 12] = b.cand_position[j].reshape(12)
        o[O_CROT:O_CROT + 36] = b.cand_rotation[j].reshape(36)
        o[O_CAXIS:O_CAXIS + 12] = b.cand_axis[j].reshape(12)
        o[O_CDIST:O_CDIST + 12] = b.cand_distances[j].reshape(12)
        o[O_CREPROJ:O_CREPROJ + 4] = b.cand_reprojection[j]


def finish_fallbacks(out, world, pixels, intr_of, priors, sigma_px, refine,
                     ambiguity_ratio):
    """Solve the poses flagged O_FALLBACK with the numpy reference (intr_of(i) gives
    pose i's Intrinsics) and write them into their rows."""
    from .solver import _solve_batch_numpy
    fb = np.nonzero(out[:, O_FALLBACK] != 0)[0]
    for i in fb:
        pr = None
        if priors is not None:
            p = priors[i]
            pr = [{"position": p[:3] if np.all(np.isfinite(p[:3])) else None,
                   "rotation": p[3:12].reshape(3, 3) if np.all(np.isfinite(p[3:12])) else None,
                   "sigma_mm": p[12], "sigma_deg": np.rad2deg(p[13])}]
        b = _solve_batch_numpy(intr_of(i), world[i:i + 1], pixels[i:i + 1], pr, sigma_px,
                               refine, ambiguity_ratio)
        rows_from_batch(b, out, [i])
    return out


def batch_from_rows(out, k):
    """BatchSolution over the rows (arrays are copies)."""
    from .solver import BatchSolution
    n = len(out)
    ok = out[:, O_OK] != 0
    R = out[:, O_R:O_R + 9].reshape(n, 3, 3).copy()
    C = out[:, O_C:O_C + 3].copy()
    R[~ok] = np.nan
    C[~ok] = np.nan
    cov = out[:, O_COV:O_COV + 36].reshape(n, 6, 6).copy()
    cov[~ok] = np.nan
    rms = out[:, O_RMS].copy()
    rms[~(ok & np.isfinite(rms))] = np.nan
    ncand = out[:, O_NCAND].astype(int)
    errs = [error_text(int(e), int(m)) for e, m in zip(out[:, O_ERR], ncand)]
    b = BatchSolution(
        ok=ok, position=C, rotation=R, axis=R[:, 2, :].copy(), covariance=cov,
        reprojection_px=rms, chosen=out[:, O_CHOSEN].astype(int),
        selected_by=out[:, O_SEL].astype(int), cand_valid=out[:, O_CVALID:O_CVALID + 4] != 0,
        cand_position=out[:, O_CPOS:O_CPOS + 12].reshape(n, 4, 3).copy(),
        cand_rotation=out[:, O_CROT:O_CROT + 36].reshape(n, 4, 3, 3).copy(),
        cand_axis=out[:, O_CAXIS:O_CAXIS + 12].reshape(n, 4, 3).copy(),
        cand_distances=out[:, O_CDIST:O_CDIST + 12].reshape(n, 4, 3).copy(),
        cand_reprojection=out[:, O_CREPROJ:O_CREPROJ + 4].copy(),
        triple=out[:, O_TRI:O_TRI + 3].astype(int), error=errs,
        runner_up_px=out[:, O_RUNNER].copy(), global_start=out[:, O_GLOBAL] != 0)
    b._k = k
    return b


def solution_from_row(o, k):
    """Solution of one row (arrays are views of the row: give each call its own row)."""
    from .solver import SELECTED_BY_NAME, Candidate, Solution
    h = o[:O_R].tolist()
    ok = h[O_OK] != 0.0
    chosen_row, chosen = int(h[O_CHOSEN]), -1
    cands = []
    if h[O_NCAND]:
        cp = o[O_CPOS:O_CPOS + 12].reshape(4, 3)
        cr = o[O_CROT:O_CROT + 36].reshape(4, 3, 3)
        ca = o[O_CAXIS:O_CAXIS + 12].reshape(4, 3)
        cd = o[O_CDIST:O_CDIST + 12].reshape(4, 3)
        ce = o[O_CREPROJ:O_CREPROJ + 4].tolist()
        for j, v in enumerate(o[O_CVALID:O_CVALID + 4].tolist()):
            if v:
                if j == chosen_row:
                    chosen = len(cands)
                cands.append(Candidate(cp[j], cr[j], ca[j], cd[j], ce[j]))
    tri = (int(h[O_TRI]), int(h[O_TRI + 1]), int(h[O_TRI + 2]))
    sel = SELECTED_BY_NAME[int(h[O_SEL])]
    if ok:
        R = o[O_R:O_R + 9].reshape(3, 3)
        rms = h[O_RMS]
        return Solution(ok=True, position=o[O_C:O_C + 3], rotation=R, axis=R[2],
                        candidates=cands, chosen=chosen, selected_by=sel,
                        covariance=o[O_COV:O_COV + 36].reshape(6, 6),
                        reprojection_px=rms if math.isfinite(rms) else float("nan"),
                        error="", n_landmarks=k, triple=tri, runner_up_px=h[O_RUNNER],
                        global_start=h[O_GLOBAL] != 0.0)
    return Solution(ok=False, candidates=cands, chosen=chosen, selected_by=sel,
                    error=error_text(int(h[O_ERR]), int(h[O_NCAND])), n_landmarks=k,
                    triple=tri, runner_up_px=h[O_RUNNER], global_start=h[O_GLOBAL] != 0.0)
