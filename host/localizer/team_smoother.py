"""One pose estimate for the whole team (dissertation Ch. 6 #1): a factor graph over every
robot's planar pose, solved incrementally by gtsam's iSAM2 on the base station.

Graph
-----
One node per robot per :meth:`TeamSmoother.tick` (``X(r, k)``, a ``Pose2`` in the room
frame).  ``TeamParams.lag_s`` None keeps every node in iSAM2; a number uses gtsam's
``IncrementalFixedLagSmoother`` (iSAM2 that marginalises nodes older than lag_s, so the
cost per update stays bounded on long runs).  Factors:

* **odometry** between a robot's consecutive nodes: the increment of its own odometry
  (``o_{k-1}^-1 (+) o_k``), with the covariance model of the per-robot EKF
  (:class:`host.localizer.fusion.FilterParams`: variances linear in distance, turn and
  time);
* **board fix**: a prior on a node from a camera pose on one board of the map
  (:func:`host.localizer.room_obs.board_fix`), covariance from the solver;
* **sighting**: a between factor from the observer's node to the target's node (the
  target's pose in the observer's frame from the tag it carries), covariance from the
  tag fit.

Observations taken at time t are carried to the tick's time by each robot's odometry
increment since t (interpolated in its odometry history), as the EKF does.

Outliers
--------
Each observation is gated before it enters the graph: its innovation against the
prediction from the last estimate (its marginal covariance grown by the odometry noise
since) must satisfy ``nu^T S^-1 nu <= gate`` (chi-square, 3 dof, p = 0.999).  For a
sighting ``S = Ja Pa Ja^T + Jb Pb Jb^T + R`` with the two robots' marginals taken as
independent.  A wrong marker id (the sighting attached to another robot), a wrong board
id or a wrong P3P root gives an innovation of metres or tens of degrees and is rejected
and counted; accepted factors carry a Huber kernel as a second line of defence.

A robot enters the graph with :meth:`add_robot` (a known start), or at its first board
fix, or at the first sighting of it by a robot already in the graph.
"""
from __future__ import annotations

import math
import time
from bisect import bisect_left
from collections import deque
from dataclasses import dataclass, field

import gtsam
import numpy as np

from host.localizer.fusion import FilterParams, compose, relative, wrap

__all__ = ["TeamParams", "TeamSmoother", "Counters"]


@dataclass
class TeamParams:
    odometry: FilterParams = field(default_factory=FilterParams)
    gate: float = 16.27                 # chi-square 3 dof, p = 0.999
    huber_k: float = 3.0                # Huber threshold on the whitened residual
    history_s: float = 30.0             # odometry history per robot for carrying observations
    max_obs_age_s: float = 10.0         # older observations are dropped
    relinearize_threshold: float = 0.01
    lag_s: float | None = None          # None: keep every node (iSAM2); else a fixed-lag
                                        # smoother marginalising nodes older than lag_s
    join_sigma: tuple = (0.05, 0.05, math.radians(3.0))   # added when a robot joins by a sighting
    sighting_sigma_floor: tuple = (0.01, 0.01, math.radians(1.0))  # tag placement on the body
    min_odom_sigma_m: float = 1e-3      # floor of the odometry factor's position sigma


@dataclass
class Counters:
    board_accepted: int = 0
    board_rejected: int = 0
    sighting_accepted: int = 0
    sighting_rejected: int = 0
    stale: int = 0
    unknown_robot: int = 0


def _pose2(p):
    return gtsam.Pose2(float(p[0]), float(p[1]), float(p[2]))


def _vec(p2):
    return np.array([p2.x(), p2.y(), p2.theta()])


def _key(rid, k):
    return gtsam.symbol("r", int(rid) * 10_000_000 + int(k))


@dataclass
class _Robot:
    rid: int
    hist: deque = field(default_factory=deque)   # (utime, odometry pose)
    k: int = -1                                  # index of the last node
    node_odom: np.ndarray | None = None          # odometry pose at the last node
    node_us: int = 0
    est: np.ndarray | None = None                # estimate of the last node
    cov: np.ndarray | None = None
    pending_init: tuple | None = None            # (pose, cov) to start at the next tick
    counters: Counters = field(default_factory=Counters)


class TeamSmoother:
    """iSAM2 over every robot's poses. Feed odometry, observations, then :meth:`tick`."""

    def __init__(self, params: TeamParams | None = None, keep_graph: bool = False):
        """keep_graph: also collect every factor and initial value in :attr:`graph` and
        :attr:`values` (for a batch solution of the same problem, e.g. the benchmark)."""
        self.p = params or TeamParams()
        self.graph = gtsam.NonlinearFactorGraph() if keep_graph else None
        self.values = gtsam.Values() if keep_graph else None
        ip = gtsam.ISAM2Params()
        ip.setRelinearizeThreshold(self.p.relinearize_threshold)
        ip.relinearizeSkip = 1
        if self.p.lag_s is None:
            self.isam = gtsam.ISAM2(ip)
        else:
            if not (self.p.lag_s > 0 and math.isfinite(self.p.lag_s)):
                raise ValueError(f"lag_s: must be a finite number > 0, got {self.p.lag_s!r}")
            self.isam = gtsam.IncrementalFixedLagSmoother(float(self.p.lag_s), ip)
        self.robots: dict[int, _Robot] = {}
        self.queue: list = []
        self.counters = Counters()
        self.t_us = 0
        self.ticks = 0
        self.update_s: list[float] = []          # CPU seconds of each tick
        self.decisions: list = []                # (tag, accepted) of the last tick's observations

    # ------------------------------------------------------------ inputs
    def robot(self, rid: int) -> _Robot:
        r = self.robots.get(int(rid))
        if r is None:
            r = self.robots[int(rid)] = _Robot(int(rid))
        return r

    def add_robot(self, rid: int, pose, sigma=(0.02, 0.02, math.radians(1.0)), t_us=None):
        """A robot with a known start pose at ``t_us`` (default: the next tick's time); its
        first node is made at the next tick, the start carried there by its odometry."""
        self.robot(rid).pending_init = (np.array(pose, float), np.diag(np.square(sigma)), t_us)

    def odometry(self, rid: int, t_us: int, odom_pose) -> None:
        r = self.robot(rid)
        if r.hist and t_us <= r.hist[-1][0]:
            return
        r.hist.append((int(t_us), np.array(odom_pose, float)))
        while len(r.hist) > 2 and r.hist[1][0] < t_us - self.p.history_s * 1e6:
            r.hist.popleft()

    def board_fix(self, rid: int, t_us: int, z, R, board_id: int = -1, tag=None) -> None:
        """Robot ``rid``'s pose ``z`` (room frame) at ``t_us`` from a board, covariance R.
        ``tag``: returned with the decision in :attr:`decisions` after the next tick."""
        self.queue.append(("board", int(rid), int(t_us), np.array(z, float), np.array(R, float),
                           int(board_id), tag))

    def sighting(self, observer: int, target: int, t_us: int, rel, R, tag=None) -> None:
        """Robot ``target``'s pose in robot ``observer``'s frame at ``t_us``, covariance R."""
        self.queue.append(("sight", int(observer), int(t_us), np.array(rel, float),
                           np.array(R, float), int(target), tag))

    # ------------------------------------------------------------ odometry helpers
    @staticmethod
    def _odom_at(r: _Robot, t_us):
        h = r.hist
        if not h or t_us < h[0][0]:
            return None
        if t_us >= h[-1][0]:
            return h[-1][1]
        times = [e[0] for e in h]
        i = bisect_left(times, t_us)
        if times[i] == t_us:
            return h[i][1]
        (t0, o0), (t1, o1) = h[i - 1], h[i]
        return compose(o0, relative(o0, o1) * ((t_us - t0) / (t1 - t0)))

    def _odom_cov(self, d, dt):
        fp = self.p.odometry
        dist = math.hypot(d[0], d[1])
        vd = fp.k_dist ** 2 * dist + self.p.min_odom_sigma_m ** 2
        vth = fp.k_rot ** 2 * abs(d[2]) + fp.k_rot_dist ** 2 * dist + fp.q_theta * max(dt, 0.0)
        return np.diag([vd, vd, vth + 1e-10])

    def _carry(self, r: _Robot, t_obs, t_tick):
        """Odometry increment of robot r from t_obs to t_tick (None if not covered)."""
        a, b = self._odom_at(r, t_obs), self._odom_at(r, t_tick)
        if a is None or b is None:
            return None
        return relative(a, b)

    def _noise(self, cov):
        g = gtsam.noiseModel.Gaussian.Covariance(np.asarray(cov, float))
        return gtsam.noiseModel.Robust.Create(gtsam.noiseModel.mEstimator.Huber.Create(self.p.huber_k), g)

    # ------------------------------------------------------------ the tick
    def tick(self, t_us: int) -> None:
        """Make a node per robot at ``t_us``, add the queued observations that pass the
        gate, update iSAM2 and the estimates."""
        cpu0 = time.process_time()
        graph, values = gtsam.NonlinearFactorGraph(), gtsam.Values()
        pred = {}
        for r in self.robots.values():
            if r.pending_init is not None and r.k < 0:
                pose, cov, t_init = r.pending_init
                d = self._carry(r, t_init, t_us) if t_init is not None else None
                if d is not None:
                    pose = compose(pose, d)
                    cov = cov + self._odom_cov(d, (t_us - t_init) * 1e-6)
                self._start(r, t_us, pose, cov, graph, values, pred)
                r.pending_init = None
            elif r.k >= 0:
                self._extend(r, t_us, graph, values, pred)
        queue, self.queue = self.queue, []
        self.decisions = []
        for obs in sorted(queue, key=lambda o: o[0] != "board"):    # board fixes first
            accepted = self._observe(obs[:-1], t_us, graph, values, pred)
            self.decisions.append((obs[-1], bool(accepted)))
        if graph.size():
            if self.graph is not None:
                self.graph.push_back(graph)
                self.values.insert(values)
            if self.p.lag_s is None:
                self.isam.update(graph, values)
            else:
                stamps = gtsam.FixedLagSmootherKeyTimestampMap()
                for key in values.keys():
                    stamps.insert((key, t_us * 1e-6))
                self.isam.update(graph, values, stamps)
            est = self.isam.calculateEstimate()
            for rid, (k, _, _) in pred.items():
                r = self.robots[rid]
                r.est = _vec(est.atPose2(_key(rid, k)))
                r.cov = np.asarray(self.isam.marginalCovariance(_key(rid, k)))
        self.t_us = t_us
        self.ticks += 1
        self.update_s.append(time.process_time() - cpu0)

    def _start(self, r, t_us, pose, cov, graph, values, pred):
        r.k = 0
        key = _key(r.rid, 0)
        graph.add(gtsam.PriorFactorPose2(key, _pose2(pose), gtsam.noiseModel.Gaussian.Covariance(cov)))
        values.insert(key, _pose2(pose))
        r.node_odom = self._odom_at(r, t_us)
        r.node_us = t_us
        r.est, r.cov = np.array(pose, float), np.array(cov, float)
        pred[r.rid] = (0, r.est.copy(), r.cov.copy())

    def _extend(self, r, t_us, graph, values, pred):
        o = self._odom_at(r, t_us)
        if o is None or r.node_odom is None:
            d = np.zeros(3)
            r.node_odom = o if r.node_odom is None else r.node_odom
        else:
            d = relative(r.node_odom, o)
            r.node_odom = o
        Q = self._odom_cov(d, (t_us - r.node_us) * 1e-6)
        k = r.k + 1
        graph.add(gtsam.BetweenFactorPose2(_key(r.rid, k - 1), _key(r.rid, k), _pose2(d),
                                           gtsam.noiseModel.Gaussian.Covariance(Q)))
        x = compose(r.est, d)
        th = r.est[2]
        c, s = math.cos(th), math.sin(th)
        F = np.array([[1.0, 0.0, -s * d[0] - c * d[1]], [0.0, 1.0, c * d[0] - s * d[1]], [0.0, 0.0, 1.0]])
        G = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        P = F @ r.cov @ F.T + G @ Q @ G.T
        values.insert(_key(r.rid, k), _pose2(x))
        r.k, r.node_us = k, t_us
        pred[r.rid] = (k, x, P)

    # ------------------------------------------------------------ observations
    def _observe(self, obs, t_us, graph, values, pred):
        kind, rid, t_obs, z, R, other = obs
        if (t_us - t_obs) > self.p.max_obs_age_s * 1e6 or t_obs > t_us:
            self._count(rid, "stale")
            return False
        if kind == "board":
            return self._observe_board(rid, t_obs, t_us, z, R, graph, values, pred)
        return self._observe_sighting(rid, other, t_obs, t_us, z, R, graph, values, pred)

    def _count(self, rid, name):
        setattr(self.counters, name, getattr(self.counters, name) + 1)
        if rid in self.robots:
            c = self.robots[rid].counters
            setattr(c, name, getattr(c, name) + 1)

    def _observe_board(self, rid, t_obs, t_us, z, R, graph, values, pred):
        r = self.robots.get(rid)
        if r is None:
            self._count(rid, "unknown_robot")
            return False
        d = self._carry(r, t_obs, t_us)
        if d is None:
            self._count(rid, "stale")
            return False
        c, s = math.cos(z[2]), math.sin(z[2])
        Jz = np.array([[1.0, 0.0, -s * d[0] - c * d[1]], [0.0, 1.0, c * d[0] - s * d[1]], [0.0, 0.0, 1.0]])
        z, R = compose(z, d), Jz @ R @ Jz.T
        if rid not in pred:                 # not in the graph yet: the fix starts it
            if r.k >= 0:
                self._count(rid, "stale")
                return False
            self._start(r, t_us, z, R, graph, values, pred)
            self._count(rid, "board_accepted")
            return True
        k, x, P = pred[rid]
        nu = z - x
        nu[2] = wrap(nu[2])
        d2 = float(nu @ np.linalg.solve(P + R, nu))
        if d2 > self.p.gate:
            self._count(rid, "board_rejected")
            return False
        graph.add(gtsam.PriorFactorPose2(_key(rid, k), _pose2(z), self._noise(R)))
        self._count(rid, "board_accepted")
        pred[rid] = (k,) + self._kalman(x, P, z, R, nu)
        return True

    @staticmethod
    def _kalman(x, P, z, R, nu):
        """Fold an accepted fix into the prediction used by later gates of the same tick."""
        K = P @ np.linalg.inv(P + R)
        x2 = x + K @ nu
        x2[2] = wrap(x2[2])
        return x2, (np.eye(3) - K) @ P

    def _observe_sighting(self, obs_id, tgt_id, t_obs, t_us, rel, R, graph, values, pred):
        ro, rt = self.robots.get(obs_id), self.robots.get(tgt_id)
        if ro is None or rt is None or obs_id == tgt_id:
            self._count(obs_id, "unknown_robot")
            return False
        do, dt_ = self._carry(ro, t_obs, t_us), self._carry(rt, t_obs, t_us)
        if do is None or dt_ is None or obs_id not in pred:
            self._count(obs_id, "stale")
            return False
        # target at t_us in observer's frame at t_us: do^-1 (+) rel (+) dt
        rel_now = compose(relative(do, np.zeros(3)), compose(rel, dt_))
        Jr = _num_jac(lambda v: compose(relative(do, np.zeros(3)), compose(v, dt_)), rel)
        R = Jr @ (R + np.diag(np.square(self.p.sighting_sigma_floor))) @ Jr.T
        ko, xo, Po = pred[obs_id]
        if tgt_id not in pred:                 # target joins the graph through this sighting
            if rt.k >= 0:
                self._count(obs_id, "stale")
                return False
            Jo = _num_jac(lambda v: compose(v, rel_now), xo)
            Jm = _num_jac(lambda v: compose(xo, v), rel_now)
            cov = Jo @ Po @ Jo.T + Jm @ R @ Jm.T + np.diag(np.square(self.p.join_sigma))
            self._start(rt, t_us, compose(xo, rel_now), cov, graph, values, pred)
            self._count(obs_id, "sighting_accepted")
            return True
        kt, xt, Pt = pred[tgt_id]
        h = relative(xo, xt)
        nu = rel_now - h
        nu[2] = wrap(nu[2])
        Ja = _num_jac(lambda v: relative(v, xt), xo)
        Jb = _num_jac(lambda v: relative(xo, v), xt)
        S = Ja @ Po @ Ja.T + Jb @ Pt @ Jb.T + R
        d2 = float(nu @ np.linalg.solve(S, nu))
        if d2 > self.p.gate:
            self._count(obs_id, "sighting_rejected")
            return False
        graph.add(gtsam.BetweenFactorPose2(_key(obs_id, ko), _key(tgt_id, kt), _pose2(rel_now),
                                           self._noise(R)))
        self._count(obs_id, "sighting_accepted")
        return True

    # ------------------------------------------------------------ outputs
    def estimate(self, rid: int):
        """(pose, 3x3 covariance, node time us) of robot ``rid``'s latest node, or None."""
        r = self.robots.get(int(rid))
        if r is None or r.est is None:
            return None
        return r.est.copy(), r.cov.copy(), r.node_us


def _num_jac(f, x, h=1e-6):
    x = np.asarray(x, float)
    f0 = f(x)
    J = np.empty((3, 3))
    for i in range(3):
        e = np.zeros(3)
        e[i] = h
        d = f(x + e) - f0
        d[2] = wrap(d[2])
        J[:, i] = d / h
    return J
