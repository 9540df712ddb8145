"""Team localisation daemon (base station): every robot's odometry, board fixes and
sightings -> one factor graph (:mod:`host.localizer.team_smoother`, iSAM2) -> each
robot's fused pose with its covariance.

| channel | type | direction |
|---|---|---|
| ``R<id>_STATE`` | robot_state_t | in: odometry (the pose ``pose_source`` names) |
| ``R<id>_BOARD_FIX`` | board_fix_t | in: pose in the room from one board |
| ``R<id>_SIGHTING`` | robot_sighting_t | in: another robot seen by robot <id> |
| ``R<id>_TEAM_POSE`` | team_pose_t | out: once per tick (``--rate`` Hz) per robot in the graph |

A message with a non-finite value, a non-symmetric or non-positive covariance or a
robot id out of range is dropped and counted (``TeamCore.dropped``), never fed to the
graph.  Robots enter the graph with ``--initial-pose ID:X,Y,THETA`` (repeatable), else at
their first board fix, else at the first sighting of them by a robot in the graph.

    python -m host.localizer team --rate 1 --initial-pose 1:1.0,2.0,0 --initial-pose 2:3,2,1.57
    python -m host.localizer team --lag 120      # bounded cost: nodes older than 120 s marginalised
"""
from __future__ import annotations

import argparse
import logging
import math
import sys

import numpy as np

import lcmtypes
from mrobot_common import channels, cliargs
from mrobot_common.daemon import EXIT_CODES_HELP, Clock, ConfigError, Loop, run_main, setup_logging
from mrobot_common.lcmbus import Bus, add_lcm_args, open_lcm
from mrobot_common.robot_pose import robot_pose
from host.localizer.team_smoother import TeamParams, TeamSmoother

log = logging.getLogger("host.localizer.teamd")


def _cov(values):
    C = np.asarray(values, float).reshape(3, 3)
    if not np.all(np.isfinite(C)) or not np.allclose(C, C.T, rtol=1e-6, atol=1e-12):
        return None
    try:
        np.linalg.cholesky(C)
    except np.linalg.LinAlgError:
        return None
    return C


class TeamCore:
    def __init__(self, bus: Bus, clock, smoother: TeamSmoother | None = None, initial=None):
        self.bus, self.clock = bus, clock
        self.ts = smoother or TeamSmoother()
        self.dropped: dict[str, int] = {}
        self.seq = 0
        self.pose_source: dict[int, int] = {}
        for rid, pose in (initial or {}).items():
            self.ts.add_robot(rid, pose)
        bus.subscribe(channels.get("STATE").regex(), self.on_state, lcmtypes.robot_state_t)
        bus.subscribe(channels.get("BOARD_FIX").regex(), self.on_fix, lcmtypes.board_fix_t)
        bus.subscribe(channels.get("SIGHTING").regex(), self.on_sighting, lcmtypes.robot_sighting_t)

    def _drop(self, why):
        self.dropped[why] = self.dropped.get(why, 0) + 1
        log.debug("dropped: %s", why)

    @staticmethod
    def _rid(ch):
        entry = channels.lookup(ch)
        return None if entry is None else entry[1]

    def on_state(self, ch, msg):
        rid = self._rid(ch)
        pose = robot_pose(msg)
        if rid is None or pose is None or not all(math.isfinite(v) for v in pose[:3]):
            self._drop("state without a finite pose")
            return
        if self.pose_source.get(rid, pose[3]) != pose[3]:
            self._drop("odometry source changed")    # a new frame: restart its history
            self.ts.robot(rid).hist.clear()
        self.pose_source[rid] = pose[3]
        self.ts.odometry(rid, int(msg.utime), pose[:3])

    def on_fix(self, ch, msg):
        rid = self._rid(ch)
        z = (msg.x_m, msg.y_m, msg.theta_rad)
        C = _cov(msg.covariance)
        if rid is None or rid != msg.robot_id:
            self._drop("board fix: channel and robot_id disagree")
        elif not all(math.isfinite(v) for v in z) or C is None:
            self._drop("board fix: non-finite pose or bad covariance")
        else:
            self.ts.board_fix(rid, int(msg.utime), z, C, int(msg.board_id))

    def on_sighting(self, ch, msg):
        rid = self._rid(ch)
        rel = (msg.dx_m, msg.dy_m, msg.dtheta_rad)
        C = _cov(msg.covariance)
        if rid is None or rid != msg.observer_id:
            self._drop("sighting: channel and observer_id disagree")
        elif not 0 <= msg.target_id <= channels.MAX_ROBOT_ID or msg.target_id == rid:
            self._drop("sighting: target_id out of range")
        elif not all(math.isfinite(v) for v in rel) or C is None:
            self._drop("sighting: non-finite pose or bad covariance")
        else:
            self.ts.sighting(rid, int(msg.target_id), int(msg.utime), rel, C)

    def tick(self, t_us: int | None = None):
        """Update the graph at ``t_us`` (default: now) and publish every robot's pose."""
        t_us = self.clock.utime() if t_us is None else int(t_us)
        self.ts.tick(t_us)
        ms = 1e3 * self.ts.update_s[-1]
        for rid, r in sorted(self.ts.robots.items()):
            est = self.ts.estimate(rid)
            if est is None:
                continue
            pose, cov, node_us = est
            m = lcmtypes.team_pose_t()
            m.utime, m.seq, m.robot_id = node_us, self.seq, rid
            m.x_m, m.y_m, m.theta_rad = (float(v) for v in pose)
            m.covariance = cov.reshape(-1).tolist()
            c = r.counters
            m.board_accepted, m.board_rejected = c.board_accepted, c.board_rejected
            m.sighting_accepted, m.sighting_rejected = c.sighting_accepted, c.sighting_rejected
            m.update_ms = ms
            self.bus.publish(channels.channel("TEAM_POSE", rid), m)
        self.seq += 1


def _initial(specs):
    out = {}
    for s in specs or []:
        try:
            rid_s, xyz = s.split(":", 1)
            rid = channels.check_robot_id(int(rid_s))
            v = [float(x) for x in xyz.split(",")]
        except ValueError:
            raise ConfigError(f"--initial-pose: expected ID:X,Y,THETA, got {s!r}") from None
        if len(v) != 3 or not all(math.isfinite(x) for x in v):
            raise ConfigError(f"--initial-pose: expected ID:X,Y,THETA (finite), got {s!r}")
        if rid in out:
            raise ConfigError(f"--initial-pose: robot {rid} given twice")
        out[rid] = v
    return out


def add_arguments(p: argparse.ArgumentParser):
    p.add_argument("--rate", type=cliargs.positive_float, default=1.0,
                   help="graph updates (one node per robot) per second [> 0]")
    p.add_argument("--initial-pose", action="append", metavar="ID:X,Y,THETA",
                   help="known start of robot ID [m, m, rad] (repeatable)")
    p.add_argument("--gate", type=cliargs.positive_float, default=TeamParams.gate,
                   help="Mahalanobis gate (chi-square, 3 dof; default %(default)s)")
    p.add_argument("--lag", type=cliargs.positive_float, default=None, metavar="S",
                   help="keep only the last S seconds of nodes (fixed-lag iSAM2; default: all)")
    add_lcm_args(p)
    p.add_argument("-v", "--verbose", action="count", default=0)


def register(subparsers):
    p = subparsers.add_parser("team", help="team localisation (iSAM2 over every robot)",
                              description=__doc__, epilog=EXIT_CODES_HELP,
                              formatter_class=argparse.RawDescriptionHelpFormatter)
    add_arguments(p)
    p.set_defaults(func=lambda a: run_main(lambda: _body(a)))


def _body(a, lc=None, clock=None, until=None):
    setup_logging(a.verbose, "teamd")
    init = _initial(a.initial_pose)
    lc = lc or open_lcm(a.lcm_url, a.lcm_recv_buf)
    clock = clock or Clock()
    bus = Bus(lc, clock.monotonic, clock.utime)
    core = TeamCore(bus, clock, TeamSmoother(TeamParams(gate=a.gate, lag_s=a.lag)), init)
    loop = Loop(clock)
    loop.add_reader(bus.fileno(), lambda: bus.drain(0.0))
    loop.call_every(1.0 / a.rate, core.tick)
    loop.install_signal_handlers()
    log.info("team localiser running at %.2f Hz", a.rate)
    try:
        loop.run(until=until)
    finally:
        loop.close()
    return 0


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m host.localizer.teamd", description=__doc__,
                                epilog=EXIT_CODES_HELP, formatter_class=argparse.RawDescriptionHelpFormatter)
    add_arguments(p)
    a = p.parse_args(argv)
    return run_main(lambda: _body(a))


if __name__ == "__main__":
    sys.exit(main())
