"""Vectorised batch simulation: T independent trials of N robots stepped together.

All trials share one neighbourhood computation per step (teams laid far apart,
see :mod:`neighbours`), so the cost of a 12-trial batch is close to that of one
600-robot team. Per step the simulation records the pose of every robot, the
average inter-neighbour distance of each trial, the number of pairs in contact
(centre distance below r_i + r_j), the closest gap and the contact events.
"""
from __future__ import annotations

import sys
import time
from dataclasses import dataclass, field

import numpy as np

from . import native, neighbours
from .controller import control, step_accelerations
from .dynamics import State, integrate
from .params import Params

#: gaps are tracked for pairs closer than 2 r_max + NEAR_M (closest approach)
NEAR_M = 0.5


@dataclass
class BatchResult:
    params: Params
    dt: float
    radius: np.ndarray            # (N,)
    x: np.ndarray                 # (T, S+1, N) or None
    y: np.ndarray
    theta: np.ndarray
    avg_dist: np.ndarray          # (T, S+1) average inter-neighbour distance
    contacts: np.ndarray          # (T, S+1) pairs in contact at each step
    min_gap: np.ndarray           # (T, S+1) smallest d_ij - r_i - r_j (inf if none near)
    contact_events: np.ndarray    # (T,) contacts begun (t = 0 contacts counted at t = 0)
    alerted: np.ndarray           # (T, S+1) robots with CA I active
    released: np.ndarray          # (T, S+1) robots released (CA II)
    depth0: np.ndarray            # (T, N) layer depths at step 0 (CA II) else zeros
    depth_final: np.ndarray       # (T, N)
    final_x: np.ndarray = field(default=None)
    final_y: np.ndarray = field(default=None)
    step_time_s: float = 0.0


def _contacts(x, y, radius_flat, group, rmax, pairs=None):
    """Directed-free contact pairs (a<b) and per-pair gaps within 2 rmax."""
    if pairs is None:
        a, b = neighbours.range_edges(np.column_stack([x, y]), 2 * rmax + NEAR_M, group)
    else:
        a, b = pairs
    keep = a < b
    a, b = a[keep], b[keep]
    gap = np.hypot(x[a] - x[b], y[a] - y[b]) - radius_flat[a] - radius_flat[b]
    return a, b, gap


@dataclass
class _Team:
    """The ``T`` trials of ``N`` robots as one flat team of ``T * N`` (trial = group)."""
    T: int
    N: int
    radius: np.ndarray            # (N,)
    rflat: np.ndarray             # (T * N,)
    mflat: np.ndarray
    iflat: np.ndarray
    group: np.ndarray             # trial of each robot


def _flat_team(x0, radius, mass, inertia) -> _Team:
    T, N = x0.shape
    radius = np.broadcast_to(np.asarray(radius, dtype=float), (N,)).copy()
    return _Team(T, N, radius, np.tile(radius, T),
                 np.tile(np.broadcast_to(np.asarray(mass, dtype=float), (N,)), T),
                 np.tile(np.broadcast_to(np.asarray(inertia, dtype=float), (N,)), T),
                 np.repeat(np.arange(T), N))


class _Stats:
    """What a batch records per step: poses, neighbour distance, contacts, CA counts."""

    def __init__(self, team: _Team, S: int, record: bool):
        T, N = team.T, team.N
        shape = (T, S + 1, N)
        self.team, self.record = team, record
        self.rmax = float(team.radius.max())
        self.X = np.empty(shape) if record else None
        self.Y = np.empty(shape) if record else None
        self.TH = np.empty(shape) if record else None
        self.avg = np.zeros((T, S + 1))
        self.ncont = np.zeros((T, S + 1), dtype=np.int64)
        self.mgap = np.full((T, S + 1), np.inf)
        self.nalert = np.zeros((T, S + 1), dtype=np.int64)
        self.nrel = np.zeros((T, S + 1), dtype=np.int64)
        self.events = np.zeros(T, dtype=np.int64)
        self.prev_keys = np.zeros(0, dtype=np.int64)

    def poses(self, k: int, st: State) -> None:
        if self.record:
            T, N = self.team.T, self.team.N
            self.X[:, k] = st.x.reshape(T, N)
            self.Y[:, k] = st.y.reshape(T, N)
            self.TH[:, k] = st.th.reshape(T, N)

    def step(self, k: int, st: State, src, dist, pairs, alert, released) -> None:
        """Step ``k``'s statistics; ``pairs``: the guard's sensing pairs (>= 2 r_max +
        NEAR_M), which serve the contact count too, or None."""
        T, N, group = self.team.T, self.team.N, self.team.group
        g_src = group[src]
        cnt = np.bincount(g_src, minlength=T)
        sm = np.bincount(g_src, weights=dist, minlength=T)
        self.avg[:, k] = np.where(cnt > 0, sm / np.maximum(cnt, 1), np.nan)
        a, b, gap = _contacts(st.x, st.y, self.team.rflat, group, self.rmax, pairs)
        if len(a):
            ga = group[a]
            inc = gap < 0
            self.ncont[:, k] = np.bincount(ga[inc], minlength=T)
            np.minimum.at(self.mgap[:, k], ga, gap)
            keys = a[inc].astype(np.int64) * (T * N) + b[inc]
            new = keys[~np.isin(keys, self.prev_keys)]
            if len(new):
                self.events += np.bincount(group[new // (T * N)], minlength=T)
            self.prev_keys = keys
        else:
            self.prev_keys = np.zeros(0, dtype=np.int64)
        self.nalert[:, k] = np.bincount(group[alert], minlength=T)
        self.nrel[:, k] = np.bincount(group[released], minlength=T)


def _sense(k: int, S: int, stepper, st: State, p: Params, team: _Team, released, guarded):
    """Step ``k``'s control: (numpy control or None, src, dist, sensing pairs, alert,
    released, depth), from the native stepper when there is one."""
    depth_needed = k == 0 or k == S
    if stepper is not None:
        stepper.control(depth_needed=depth_needed)
        src, _, dist = stepper.edges
        pairs = stepper.sense_pairs if guarded else None
        return (None, src, dist, pairs, stepper.alert.view(bool), stepper.released.view(bool),
                stepper.depth)
    c = control(st, p, team.rflat, group=team.group, released=released,
                depth_needed=depth_needed, path="numpy")
    return c, c.src, c.dist, c.sense_pairs, c.alert, c.released, c.depth


def run_batch(p: Params, x0, y0, th0, radius, mass, inertia, steps: int,
              record: bool = True, progress=None, label: str = "",
              path: str = "auto") -> BatchResult:
    """Simulate ``T = x0.shape[0]`` trials of ``N = x0.shape[1]`` robots.

    ``path="auto"`` steps with the native kernel when it is available
    (:class:`native.Stepper`), ``"numpy"`` with the reference modules."""
    x0 = np.atleast_2d(np.asarray(x0, dtype=float))
    team = _flat_team(x0, radius, mass, inertia)
    T, N = team.T, team.N
    st = State.at_rest(np.ravel(x0), np.ravel(np.asarray(y0, dtype=float)),
                       np.ravel(np.asarray(th0, dtype=float)))
    stepper = None
    if path != "numpy" and native.available():
        stepper = native.Stepper(st.x, st.y, st.th, st.vx, st.vy, st.om, team.rflat,
                                 team.mflat, team.iflat, p, group=team.group)
        st = State(stepper.x, stepper.y, stepper.th, stepper.vx, stepper.vy, stepper.om)
    S = int(steps)
    stats = _Stats(team, S, record)
    released = None
    depth0 = np.zeros((T, N), dtype=np.int64)
    depth = np.zeros(T * N, dtype=np.int64)
    guarded = p.avoidance != "none" and p.guard
    t_start = time.perf_counter()
    for k in range(S + 1):
        stats.poses(k, st)
        c, src, dist, pairs, alert, released, cdepth = _sense(k, S, stepper, st, p, team,
                                                               released, guarded)
        if k == S or cdepth.any():
            depth = cdepth.copy()
        if k == 0:
            depth0 = cdepth.reshape(T, N).copy()
        stats.step(k, st, src, dist, pairs, alert, released)
        if k == S:
            break
        if stepper is not None:
            stepper.advance()
        else:
            ax, ay, alpha, at = step_accelerations(st, c, team.mflat, team.iflat, p, path="numpy")
            integrate(st, ax, ay, alpha, at, p)
        if progress is not None and (k + 1) % max(1, S // 10) == 0:
            progress(f"{label}step {k + 1}/{S}")
    elapsed = time.perf_counter() - t_start
    return BatchResult(p, p.dt, team.radius, stats.X, stats.Y, stats.TH, stats.avg, stats.ncont,
                       stats.mgap, stats.events, stats.nalert, stats.nrel, depth0,
                       depth.reshape(T, N), st.x.reshape(T, N).copy(),
                       st.y.reshape(T, N).copy(), elapsed / max(S, 1))


def stderr_progress(msg: str):
    print(msg, file=sys.stderr, flush=True)
