"""Native (C) control step of the planner, loaded through ctypes.

``_step_kernel.c`` (next to this module) computes one control cycle, the same
quantities as :func:`host.planner.controller.control`,
:func:`~host.planner.controller.step_accelerations` and
:func:`host.planner.dynamics.integrate` (the numpy reference, tested against it in
``tests/planner/test_plan_native.py``). Candidate pairs come from an all-pairs scan
for teams of at most ``dense_max`` robots (the dense path) and from a grid of cells
one range wide for larger ones (the spatial path); both feed the same Gabriel test.
``DENSE_MAX`` is the measured crossover (``python -m bench.bench_planner`` prints
both paths).

The source is compiled on first use with the system C compiler into
``_step_kernel-<hash>.so`` by :class:`mrobot_common.native.NativeLib` (where it goes,
hashing and atomic builds are described there). Without a compiler, or with env
``MROBOT_NO_NATIVE=1``, :func:`available` is False and the numpy path is used.

    python -m host.planner.native --build      # compile now
"""
from __future__ import annotations

import ctypes as C
import sys
from pathlib import Path

import numpy as np

from mrobot_common import native as native_build

from .params import Params


SOURCE = Path(__file__).with_name("_step_kernel.c")
#: teams up to this size use the all-pairs scan (measured crossover, see docs/planner.md)
DENSE_MAX = 128

STAGE_CONTROL, STAGE_ACCEL, STAGE_INTEGRATE = 1, 2, 4


_D = C.POINTER(C.c_double)
_U8 = C.POINTER(C.c_uint8)
_I64 = C.POINTER(C.c_int64)


class PlParams(C.Structure):
    _fields_ = [(name, C.c_int32) for name in
                ("law", "nb_kind", "avoidance", "robot", "weights", "guard", "K",
                 "release_rule", "release_latch", "depth_needed")] + \
               [(name, C.c_double) for name in
                ("a", "b", "k", "k_r", "k_a", "order", "chi", "fmax", "damping", "k_theta",
                 "alert", "k_c", "max_sector", "release_distance", "guard_margin",
                 "a_max", "alpha_max", "v_max", "omega_max", "dt", "comm_range")]


class PlIO(C.Structure):
    _fields_ = [("n", C.c_int64),
                ("x", _D), ("y", _D), ("th", _D), ("vx", _D), ("vy", _D), ("om", _D),
                ("radius", _D), ("mass", _D), ("inertia", _D),
                ("valid", _U8), ("group_start", _I64), ("ngroups", C.c_int64),
                ("released_prev", _U8), ("dense_max", C.c_int64),
                ("fx", _D), ("fy", _D), ("ft", _D),
                ("alert", _U8), ("released", _U8), ("guard", _U8), ("ok", _U8),
                ("depth", _I64),
                ("src", _I64), ("dst", _I64), ("dist", _D), ("cap", C.c_int64),
                ("nedges", C.c_int64),
                ("ssrc", _I64), ("sdst", _I64), ("scap", C.c_int64), ("nsense", C.c_int64),
                ("dropped", C.c_int64),
                ("ax", _D), ("ay", _D), ("alpha", _D), ("at", _D)]


def _bind(lib):
    lib.pl_step.argtypes = [C.POINTER(PlParams), C.POINTER(PlIO), C.c_int]
    lib.pl_step.restype = C.c_int
    if lib.pl_abi_version() != 1:
        raise OSError(f"{lib._name}: unexpected kernel ABI")
    return lib


LIB = native_build.NativeLib("_step_kernel", (SOURCE,), bind=_bind,
                             what="planner native kernel")
disabled = native_build.disabled


def library_path(build_dir: Path | None = None) -> Path:
    return LIB.library_path(build_dir)


def load(build_dir: Path | None = None, cc: str | None = None):
    """Compile if needed and load the kernel; raises OSError on failure."""
    return LIB.load(build_dir, cc)


def kernel():
    """The loaded kernel, or None (no compiler, failed build, MROBOT_NO_NATIVE)."""
    return LIB.kernel()


def available() -> bool:
    return kernel() is not None


_CODES = {"law": {"4.7": 0, "4.8": 1}, "nb": {"gabriel": 0, "range": 1},
          "av": {"none": 0, "slowdown": 1, "layered": 2},
          "robot": {"holonomic": 0, "nonholonomic": 1}, "w": {"unit": 0, "uniform": 1},
          "rule": {"distance": 0, "released": 1}}
_pcache: dict = {}


def params_struct(p: Params) -> PlParams:
    s = _pcache.get(p)
    if s is None:
        s = PlParams(law=_CODES["law"][p.law], nb_kind=_CODES["nb"][p.neighbourhood],
                     avoidance=_CODES["av"][p.avoidance], robot=_CODES["robot"][p.robot],
                     weights=_CODES["w"][p.weights], guard=int(p.guard),
                     K=int(p.critical_neighbours), release_rule=_CODES["rule"][p.release_rule],
                     release_latch=int(p.release_latch), depth_needed=1,
                     a=p.a, b=p.b, k=p.k, k_r=p.k_r, k_a=p.k_a, order=p.order, chi=p.chi,
                     fmax=p.pair_force_max_n, damping=p.damping, k_theta=p.k_theta,
                     alert=p.alert_distance_m, k_c=p.k_c, max_sector=p.max_sector_rad,
                     release_distance=p.release_distance, guard_margin=p.guard_margin_m,
                     a_max=p.a_max, alpha_max=p.alpha_max, v_max=p.v_max,
                     omega_max=p.omega_max, dt=p.dt, comm_range=p.comm_range)
        if len(_pcache) > 256:
            _pcache.clear()
        _pcache[p] = s
    return s


def _ptr(a, typ):
    return a.ctypes.data_as(typ)


def group_starts(group, n):
    """Offsets of contiguous groups (None if ``group`` is None); None also when the
    groups are not contiguous and sorted (the kernel then cannot be used)."""
    if group is None:
        return np.array([0, n], dtype=np.int64)
    g = np.asarray(group)
    if len(g) == 0:
        return np.array([0, 0], dtype=np.int64)
    if np.any(g[1:] < g[:-1]):
        return None
    cut = np.flatnonzero(g[1:] != g[:-1]) + 1
    return np.r_[0, cut, len(g)].astype(np.int64)


class Stepper:
    """Persistent buffers for stepping one set of robots (a team or a batch of
    contiguous teams) in place with the kernel; :meth:`step` is one C call."""

    def __init__(self, x, y, th, vx, vy, om, radius, mass, inertia, p: Params, group=None,
                 valid=None, dense_max: int | None = None):
        self.lib = kernel()
        if self.lib is None:
            raise OSError("native kernel unavailable")
        f = lambda a: np.ascontiguousarray(np.asarray(a, dtype=np.float64)).copy()  # noqa: E731
        self.x, self.y, self.th, self.vx, self.vy, self.om = map(f, (x, y, th, vx, vy, om))
        n = len(self.x)
        self.n = n
        self.radius = np.broadcast_to(np.asarray(radius, dtype=np.float64), (n,)).copy()
        self.mass = np.broadcast_to(np.asarray(mass, dtype=np.float64), (n,)).copy()
        self.inertia = np.broadcast_to(np.asarray(inertia, dtype=np.float64), (n,)).copy()
        gs = group_starts(group, n)
        if gs is None:
            raise ValueError("groups must be contiguous")
        self.group_start = gs
        self.valid = None if valid is None else np.ascontiguousarray(valid, dtype=np.uint8)
        self.p = p
        self.P = params_struct(p)
        self.P_depth = PlParams.from_buffer_copy(self.P)
        self.P_nodepth = PlParams.from_buffer_copy(self.P)
        self.P_depth.depth_needed = 1
        self.P_nodepth.depth_needed = 0
        z = lambda dt=np.float64: np.zeros(n, dtype=dt)  # noqa: E731
        self.fx, self.fy, self.ft = z(), z(), z()
        self.ax, self.ay, self.alpha, self.at = z(), z(), z(), z()
        self.alert, self.released, self.guard, self.ok = (z(np.uint8) for _ in range(4))
        self.released_prev = z(np.uint8)
        self.depth = z(np.int64)
        self.io = PlIO()
        io = self.io
        io.n = n
        for name in ("x", "y", "th", "vx", "vy", "om", "radius", "mass", "inertia",
                     "fx", "fy", "ft", "ax", "ay", "alpha", "at"):
            setattr(io, name, _ptr(getattr(self, name), _D))
        for name in ("alert", "released", "guard", "ok"):
            setattr(io, name, _ptr(getattr(self, name), _U8))
        io.depth = _ptr(self.depth, _I64)
        io.valid = _ptr(self.valid, _U8) if self.valid is not None else None
        io.group_start = _ptr(self.group_start, _I64)
        io.ngroups = len(self.group_start) - 1
        io.released_prev = None
        io.dense_max = DENSE_MAX if dense_max is None else int(dense_max)
        self._alloc_edges(max(16 * n, 64), max(8 * n, 64))
        self.first = True

    def _alloc_edges(self, cap, scap):
        self.src = np.empty(cap, dtype=np.int64)
        self.dst = np.empty(cap, dtype=np.int64)
        self.dist = np.empty(cap, dtype=np.float64)
        self.ssrc = np.empty(scap, dtype=np.int64)
        self.sdst = np.empty(scap, dtype=np.int64)
        io = self.io
        io.src, io.dst, io.dist = _ptr(self.src, _I64), _ptr(self.dst, _I64), _ptr(self.dist, _D)
        io.cap = cap
        io.ssrc, io.sdst = _ptr(self.ssrc, _I64), _ptr(self.sdst, _I64)
        io.scap = scap

    def _run(self, P, stages):
        r = self.lib.pl_step(C.byref(P), C.byref(self.io), stages)
        if r == 1:                       # lists too small: grow and redo stage 1
            self._alloc_edges(int(self.io.nedges * 1.5) + 64, int(self.io.nsense * 1.5) + 64)
            r = self.lib.pl_step(C.byref(P), C.byref(self.io), stages)
        if r != 0:
            raise MemoryError("planner kernel: out of memory")

    def control(self, depth_needed=True):
        """Stage 1 only (forces, flags, edges); the latched release carries over."""
        self._run(self.P_depth if depth_needed else self.P_nodepth, STAGE_CONTROL)
        self._latch()

    def step(self, depth_needed=False, integrate=True):
        """One full cycle: control, accelerations (with the guard), integration."""
        P = self.P_depth if (depth_needed or self.first) else self.P_nodepth
        self._run(P, STAGE_CONTROL | STAGE_ACCEL | (STAGE_INTEGRATE if integrate else 0))
        self._latch()

    def advance(self):
        """Stages 2 and 4 on the last :meth:`control` (accelerations, guard, integration)."""
        self._run(self.P_nodepth, STAGE_ACCEL | STAGE_INTEGRATE)

    def _latch(self):
        self.first = False
        self.released_prev[:] = self.released
        self.io.released_prev = _ptr(self.released_prev, _U8)

    # views of the last cycle's lists
    @property
    def edges(self):
        m = self.io.nedges
        return self.src[:m], self.dst[:m], self.dist[:m]

    @property
    def sense_pairs(self):
        m = self.io.nsense
        return self.ssrc[:m], self.sdst[:m]


def _f64(a):
    return np.ascontiguousarray(a, dtype=np.float64)


def _state_io(io, state, radius, mass=None, inertia=None):
    keep = []
    for name, arr in (("x", state.x), ("y", state.y), ("th", state.th), ("vx", state.vx),
                      ("vy", state.vy), ("om", state.om), ("radius", radius),
                      ("mass", mass), ("inertia", inertia)):
        if arr is None:
            continue
        a = _f64(np.broadcast_to(arr, (io.n,)))
        keep.append(a)
        setattr(io, name, _ptr(a, _D))
    return keep


def control(state, p: Params, radius, group=None, valid=None, released=None,
            depth_needed=True, dense_max: int | None = None):
    """Stage 1 for one call (see :func:`host.planner.controller.control`); returns a
    dict of arrays, or None when the kernel cannot serve the call."""
    lib = kernel()
    if lib is None:
        return None
    n = len(state.x)
    gs = group_starts(group, n)
    if gs is None:
        return None
    io = PlIO()
    io.n = n
    keep = _state_io(io, state, radius)
    out = {k: np.zeros(n) for k in ("fx", "fy", "ft")}
    for k in ("alert", "released", "guard", "ok"):
        out[k] = np.zeros(n, dtype=np.uint8)
    out["depth"] = np.zeros(n, dtype=np.int64)
    for k in ("fx", "fy", "ft"):
        setattr(io, k, _ptr(out[k], _D))
    for k in ("alert", "released", "guard", "ok"):
        setattr(io, k, _ptr(out[k], _U8))
    io.depth = _ptr(out["depth"], _I64)
    if valid is not None:
        v = np.ascontiguousarray(valid, dtype=np.uint8)
        keep.append(v)
        io.valid = _ptr(v, _U8)
    io.group_start = _ptr(gs, _I64)
    io.ngroups = len(gs) - 1
    if released is not None:
        r = np.ascontiguousarray(released, dtype=np.uint8)
        keep.append(r)
        io.released_prev = _ptr(r, _U8)
    io.dense_max = DENSE_MAX if dense_max is None else int(dense_max)
    P = PlParams.from_buffer_copy(params_struct(p))
    P.depth_needed = int(bool(depth_needed))
    cap, scap = max(16 * n, 64), max(8 * n, 64)
    for _ in range(3):
        src, dst = np.empty(cap, dtype=np.int64), np.empty(cap, dtype=np.int64)
        dist = np.empty(cap)
        ssrc, sdst = np.empty(scap, dtype=np.int64), np.empty(scap, dtype=np.int64)
        io.src, io.dst, io.dist = _ptr(src, _I64), _ptr(dst, _I64), _ptr(dist, _D)
        io.ssrc, io.sdst = _ptr(ssrc, _I64), _ptr(sdst, _I64)
        io.cap, io.scap = cap, scap
        r = lib.pl_step(C.byref(P), C.byref(io), STAGE_CONTROL)
        if r != 1:
            break
        cap, scap = int(io.nedges) + 64, int(io.nsense) + 64
    if r != 0:
        raise MemoryError("planner kernel: out of memory")
    m, ms = io.nedges, io.nsense
    out.update(src=src[:m], dst=dst[:m], dist=dist[:m], ssrc=ssrc[:ms], sdst=sdst[:ms],
               dropped=int(io.dropped))
    return out


def accelerations(state, fx, fy, ft, released, radius, mass, inertia, sense_pairs,
                  p: Params):
    """Stage 2 (see :func:`host.planner.controller.step_accelerations`); returns
    ``(ax, ay, alpha, at, guard)`` or None when the kernel is unavailable."""
    lib = kernel()
    if lib is None:
        return None
    n = len(state.x)
    io = PlIO()
    io.n = n
    keep = _state_io(io, state, radius, mass, inertia)
    for k, arr in (("fx", fx), ("fy", fy), ("ft", ft)):
        a = _f64(arr)
        keep.append(a)
        setattr(io, k, _ptr(a, _D))
    rel = np.ascontiguousarray(np.broadcast_to(released, (n,)), dtype=np.uint8)
    io.released = _ptr(rel, _U8)
    guard = np.zeros(n, dtype=np.uint8)
    io.guard = _ptr(guard, _U8)
    if sense_pairs is not None and len(sense_pairs[0]):
        ss = np.ascontiguousarray(sense_pairs[0], dtype=np.int64)
        sd = np.ascontiguousarray(sense_pairs[1], dtype=np.int64)
        keep += [ss, sd]
        io.ssrc, io.sdst = _ptr(ss, _I64), _ptr(sd, _I64)
        io.nsense = len(ss)
    out = [np.empty(n) for _ in range(4)]
    for k, a in zip(("ax", "ay", "alpha", "at"), out):
        setattr(io, k, _ptr(a, _D))
    P = params_struct(p)
    if sense_pairs is None and P.guard:
        P = PlParams.from_buffer_copy(P)
        P.guard = 0
    if lib.pl_step(C.byref(P), C.byref(io), STAGE_ACCEL) != 0:
        raise MemoryError("planner kernel: out of memory")
    return (*out, guard.view(bool))


def main(argv=None) -> int:
    return LIB.main("python -m host.planner.native", argv)


if __name__ == "__main__":
    sys.exit(main())
