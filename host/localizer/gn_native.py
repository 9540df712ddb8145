"""Native (C) kernels of the localiser, loaded through ctypes: the batched Gauss-Newton
refinement (``_gn_kernel.c``), the all-root P3P stage after the quartic
(``_p3p_kernel.c``, used by :func:`host.localizer.p3p.p3p`), the whole per-pose
solver (``_solve_kernel.c``, used through :mod:`host.localizer.solve_native`) and the
per-blob refinement of the marker detector (``_detect_kernel.c``, used by
:func:`host.localizer.detect.detect_markers`).

The sources (next to this module) are compiled together on first use with the
system C compiler into ``_gn_kernel-<hash>.so`` by :class:`mrobot_common.native.NativeLib`
(where it goes, hashing and atomic builds are described there).  If no compiler is found or the build fails, :func:`kernel` returns None once
with a logged warning and :mod:`host.localizer.gauss_newton` uses its numpy path (same
results; :mod:`host.localizer.p3p` likewise).  Env ``MROBOT_NO_NATIVE=1`` forces the
numpy path.

    python -m host.localizer.gn_native --build     # compile now (e.g. from make setup)
    python -m host.localizer.gn_native             # report only: built and loadable?
"""
from __future__ import annotations

import ctypes
import sys
from pathlib import Path
from typing import Optional

import numpy as np

from mrobot_common import native

__all__ = ["kernel", "load", "refine", "cost", "p3p_solve", "library_path", "disabled",
           "main"]


SOURCE = Path(__file__).with_name("_gn_kernel.c")
SOURCES = (SOURCE, Path(__file__).with_name("_p3p_kernel.c"),   # one library
           Path(__file__).with_name("_solve_kernel.c"),
           Path(__file__).with_name("_detect_kernel.c"))
HEADERS = (Path(__file__).with_name("_loc_native.h"),)


def _bind(lib):
    """Argument types of every entry point; the Gauss-Newton function carries the rest."""
    fn = lib.gn_refine
    P = ctypes.c_void_p
    fn.argtypes = [ctypes.c_int, ctypes.c_int, P, P, P, P, P, P, P, ctypes.c_int,
                   ctypes.c_int, ctypes.c_double, ctypes.c_double, ctypes.c_double]
    fn.restype = ctypes.c_int
    cost = lib.gn_cost
    cost.argtypes = [ctypes.c_int, ctypes.c_int, P, P, P, P, P, P]
    cost.restype = ctypes.c_int
    fn.cost = cost
    p3p = lib.p3p_solve
    p3p.argtypes = [ctypes.c_int] + [P] * 11
    p3p.restype = ctypes.c_int
    fn.p3p = p3p
    solve = lib.loc_solve
    solve.argtypes = [ctypes.c_int, ctypes.c_int, P, P, P, ctypes.c_int, P, ctypes.c_int,
                      ctypes.c_double, ctypes.c_int, ctypes.c_double, P]
    solve.restype = ctypes.c_int
    fn.solve = solve
    retry = lib.loc_retry
    retry.argtypes = [ctypes.c_int, P, ctypes.c_int, P, P, P, ctypes.c_int, P, P,
                      ctypes.c_double, P]
    retry.restype = ctypes.c_int
    fn.retry = retry
    quartic = lib.loc_quartic
    quartic.argtypes = [ctypes.c_int, P, P, P, P]
    quartic.restype = ctypes.c_int
    fn.quartic = quartic
    fn.layout = lib.loc_layout()
    det = lib.det_refine
    det.argtypes = [P, ctypes.c_int, ctypes.c_int, ctypes.c_int, P, ctypes.c_int, P, P,
                    ctypes.c_int, P, P]
    det.restype = ctypes.c_int
    fn.detect = det
    fn.det_layout = lib.det_layout()
    fn._keepalive = lib
    return fn


LIB = native.NativeLib("_gn_kernel", SOURCES, HEADERS, bind=_bind,
                       what="native localiser kernel")
disabled = native.disabled


def library_path(build_dir: Optional[Path] = None) -> Path:
    """Where the compiled kernel for the current sources lives."""
    return LIB.library_path(build_dir)


def load(build_dir: Optional[Path] = None, cc: Optional[str] = None):
    """Compile (if needed) and load the kernel; returns the ctypes function.  Raises
    OSError (compiler missing, build failed, library unloadable) or subprocess errors."""
    return LIB.load(build_dir, cc)


def kernel():
    """The loaded kernel, or None (numpy fallback: MROBOT_NO_NATIVE set, or the build
    failed; the failure is logged once as a warning)."""
    return LIB.kernel()


def _cam(intr):
    return np.array([intr.fc[0], intr.fc[1], intr.cc[0], intr.cc[1], intr.alpha_c,
                     *intr.kc], dtype=float)


def _arrays(world, pixels, R, C, copy_pose):
    """C-contiguous float arrays (R, C copied if copy_pose), or None for shapes the
    kernel does not take."""
    world = np.ascontiguousarray(world, dtype=float)
    pixels = np.ascontiguousarray(pixels, dtype=float)
    if copy_pose:
        R = np.array(R, dtype=float, order="C")
        C = np.array(C, dtype=float, order="C")
    else:
        R = np.ascontiguousarray(R, dtype=float)
        C = np.ascontiguousarray(C, dtype=float)
    n = len(R)
    k = world.shape[1] if world.ndim == 3 else 0
    if world.shape != (n, k, 3) or pixels.shape != (n, k, 2) or R.shape != (n, 3, 3) \
            or C.shape != (n, 3) or k == 0 or n == 0:
        return None
    return world, pixels, R, C


def cost(fn, intr, world, pixels, R, C):
    """reprojection_cost through the kernel fn (see gauss_newton.reprojection_cost);
    None for other shapes or a kernel failure."""
    a = _arrays(world, pixels, R, C, False)
    if a is None:
        return None
    world, pixels, R, C = a
    out = np.empty(len(R))
    cam = _cam(intr)                          # kept referenced during the call
    rc = fn.cost(len(R), world.shape[1], world.ctypes.data, pixels.ctypes.data,
                 R.ctypes.data, C.ctypes.data, out.ctypes.data, cam.ctypes.data)
    return out if rc == 0 else None


def refine(fn, intr, world, pixels, R, C, iterations, max_iterations, damping, step_px2,
           continue_px2):
    """refine_gn through the kernel fn (see gauss_newton.refine_gn); None for shapes
    other than world [N, k, 3], pixels [N, k, 2], R [N, 3, 3], C [N, 3] with N, k > 0, or
    if the kernel reports a failure (then the caller uses numpy)."""
    a = _arrays(world, pixels, R, C, True)
    if a is None:
        return None                           # unusual shapes: left to the numpy path
    world, pixels, R, C = a
    n, k = world.shape[:2]
    cost = np.empty(n)
    H = np.empty((n, 6, 6))
    cam = _cam(intr)
    rc = fn(n, k, world.ctypes.data, pixels.ctypes.data, R.ctypes.data, C.ctypes.data,
            cost.ctypes.data, H.ctypes.data, cam.ctypes.data, int(iterations),
            int(max_iterations), float(damping), float(step_px2), float(continue_px2))
    if rc != 0:
        return None
    return R, C, cost, H


def p3p_solve(fn, world, bearings, abc, cos, v, near):
    """The P3P stage after the quartic through the kernel fn (see p3p.p3p: u from v,
    Newton polish of Eq. 3.3, root tests, de-duplication, trilateration with the mirror
    test, rotation, Eq. 3.12 axis).  world, bearings [N, 3, 3], abc, cos [N, 3], v, near
    [N, 4].  Returns the dict of p3p.p3p, or None for other shapes or a kernel failure."""
    world = np.ascontiguousarray(world, dtype=float)
    bearings = np.ascontiguousarray(bearings, dtype=float)
    abc = np.ascontiguousarray(abc, dtype=float)
    cos = np.ascontiguousarray(cos, dtype=float)
    v = np.ascontiguousarray(v, dtype=float)
    nearf = np.ascontiguousarray(near, dtype=float)
    n = len(world)
    if n == 0 or world.shape != (n, 3, 3) or bearings.shape != (n, 3, 3) \
            or abc.shape != (n, 3) or cos.shape != (n, 3) or v.shape != (n, 4) \
            or nearf.shape != (n, 4):
        return None
    validf = np.empty((n, 4))
    dist = np.empty((n, 4, 3))
    pos = np.empty((n, 4, 3))
    rot = np.empty((n, 4, 3, 3))
    axis = np.empty((n, 4, 3))
    rc = fn.p3p(n, world.ctypes.data, bearings.ctypes.data, abc.ctypes.data,
                cos.ctypes.data, v.ctypes.data, nearf.ctypes.data, validf.ctypes.data,
                dist.ctypes.data, pos.ctypes.data, rot.ctypes.data, axis.ctypes.data)
    if rc != 0:
        return None
    return {"valid": validf != 0.0, "dist": dist, "position": pos, "rotation": rot,
            "axis": axis}


def main(argv=None) -> int:
    return LIB.main("python -m host.localizer.gn_native", argv)


if __name__ == "__main__":
    sys.exit(main())
