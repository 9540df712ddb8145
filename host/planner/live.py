"""The live planner daemon: ``python -m host.planner --lcm-url URL [--team TEAM.toml]``.

Every control cycle (default 0.2 s) the planner takes the latest pose of every
robot (``R<id>_STATE`` robot_state_t, ``R<id>_FUSED_POSE`` with
``--source fused``, or odometry corrected by the team estimate with ``--source team``)
and computes each robot's command *from what that robot
could sense*: only the robots within its communication range enter its
neighbourhood (one-hop Gabriel graph computed on that local view), only the
robots within its sensing range enter its collision avoidance, and its layer
depth is computed from its own border test and the depths its neighbours
announced in the previous cycle (one exchange round per cycle). It publishes

- ``R<id>_MOTION_CMD`` motion_cmd_t, ``MODE_ACCEL``: ``accel_mps2`` along the
  heading, ``alpha_radps2``, ``max_v_mps``/``max_omega_radps`` (the limits of
  4.9), ``valid_for_s``; the onboard daemon integrates them into velocity
  set-points;
- ``R<id>_LAYER_DEPTH`` layer_depth_t (``depth`` 0 = outer layer, i.e. the
  thesis depth minus one; ``released``; the neighbour ids), when it changes and at
  least once a second.

Robots whose last state is older than ``--stale-after`` (default 1 s), and
robots of the team never heard from, are dropped from every neighbourhood and
sent ``MODE_STOP``; states with non-finite fields or a robot id that does not
match the channel are dropped and counted; a duplicate id in the team file is
a configuration error (exit 2). On shutdown every known robot gets MODE_STOP.

Frames: robot_state_t poses are each robot's own odometry (the daemon's encoder
odometry or the firmware's, as ``pose_source`` states; read through
``mrobot_common.robot_pose``), which starts at zero where the robot was switched on;
a state that states no pose is dropped and counted like a non-finite one. A team
entry gives the pose of that
origin in the common frame (``start = [x_m, y_m, theta_deg]`` as in the
launcher's team file, or ``x_m``/``y_m``/``theta_rad``); without it the identity
is assumed (the robots' poses already share one frame, e.g. fused poses).

``--source team``: each robot's ``R<id>_TEAM_POSE`` (the team localiser, about 1 Hz)
corrects its odometry as a map->odom transform does
(:mod:`mrobot_common.team_correction`): the pose used is the latest correction composed
with the latest ``R<id>_STATE`` odometry, the velocities are the state's, and the team
file's origins are not used. Until its first team pose matches its odometry a robot is
treated as never heard from (dropped from every neighbourhood and sent ``MODE_STOP``,
counted in ``awaiting_team``); a correction older than ``--team-stale-after`` (default
5 s) is still used and each such robot-cycle is counted in ``team_stale``; a restarted
state stream (seq back) drops the robot's correction until the next team pose.
"""
from __future__ import annotations

import argparse
import json
import logging
import math
import re
import sys
from dataclasses import dataclass

import numpy as np

from mrobot_common import auth, channels, cliargs, cmdcheck
from mrobot_common.daemon import EXIT_CODES_HELP, Clock, ConfigError, Loop, run_main, setup_logging
from mrobot_common.lcmbus import Bus, add_lcm_args, open_lcm
from mrobot_common.robot_pose import robot_pose
from mrobot_common.simtime import add_time_args, clock_from_args
from mrobot_common.team_correction import TeamCorrection

from . import avoidance
from .controller import control, guard_range, step_accelerations
from .dynamics import State
from .params import AVOIDANCE, LAWS, NEIGHBOURHOODS, Params, RobotModel, model, preset

log = logging.getLogger("host.planner")

SENDER = "planner@base"
DEPTH_KEEPALIVE_S = 1.0


@dataclass
class TeamEntry:
    robot_id: int
    model: RobotModel
    origin: tuple = (0.0, 0.0, 0.0)     # odometry origin in the common frame


@dataclass
class Track:
    entry: TeamEntry
    x: float = math.nan
    y: float = math.nan
    th: float = math.nan
    v: float = 0.0
    om: float = 0.0
    utime: int = 0
    received_at: float | None = None
    depth: int = 0                      # thesis depth (1 = border), 0 = unknown
    released: bool = False
    commands: int = 0
    seq: int | None = None              # seq of the last accepted state
    fw: tuple = (math.nan, math.nan, math.nan)   # its firmware pose (robot_state_t fw_*)
    odo: tuple | None = None            # --source team: latest odometry pose, its receive time
    odo_at: float | None = None


@dataclass
class Counters:
    states: int = 0
    bad_states: int = 0                 # non-finite fields
    id_mismatch: int = 0                # robot_id != channel id
    unknown_robot: int = 0              # not in the team file
    stale_drops: int = 0                # robot-cycles dropped as stale
    missing_drops: int = 0              # robot-cycles of team robots never heard
    stops_sent: int = 0
    commands_sent: int = 0
    commands_resent: int = 0            # repeats within the period (loss tolerance)
    commands_refused: int = 0           # a field not finite or out of range: a stop sent instead
    cycles: int = 0
    lost_states: int = 0                # sequence gaps on the state channels
    out_of_order: int = 0               # older utime than the one held
    seq_anomalies: int = 0              # repeated/backward seq on a state channel
                                        # (a restarted robot or two using one id)
    reanchors: int = 0                  # odometry origins re-anchored after a daemon restart
    reanchors_blind: int = 0            # ... without a usable firmware pose (no motion assumed)
    team_poses: int = 0                 # --source team: team poses turned into a correction
    team_unmatched: int = 0             # ... with no odometry held at their utime
    bad_team_poses: int = 0             # ... non-finite, wrong id or not in the team file
    awaiting_team: int = 0              # robot-cycles of robots heard but without a correction
    team_stale: int = 0                 # robot-cycles run on a correction older than the limit
    team_resets: int = 0                # corrections dropped: the state stream restarted

    def as_dict(self):
        return dict(self.__dict__)


def team_model(name: str, where: str) -> RobotModel:
    """Model by name; a variant suffix ("p3dx-sh", "amigo_2") maps to its base model."""
    try:
        return model(name)
    except ValueError:
        pass
    base = re.split(r"[-_ ]", name.strip().lower(), maxsplit=1)[0]
    try:
        return model(base)
    except ValueError as e:
        raise ConfigError(f"{where}.model: {e}") from e


def load_team(path: str) -> list[TeamEntry]:
    """The robots of a team file, read with the launcher's parser (``mrobot_launch.team``,
    so errors name the file, line and field).

    Per robot: ``id``, ``model`` (variants such as "p3dx-sh" map to the base model),
    optional ``radius_m`` (overrides the model's radius), and the pose of the robot's
    odometry origin in the common frame: ``start = [x_m, y_m, theta_deg]`` (the
    simulator places the robot there and its odometry starts at zero), or
    ``x_m``/``y_m``/``theta_rad``; the identity when neither is given.
    """
    from mrobot_launch import team as team_file
    team = team_file.load(path)
    if not team.robots:
        raise ConfigError(f"{path}: needs a [[robot]] list")
    out = []
    for k, r in enumerate(team.robots):
        where = f"{path}: robot[{k}]"
        m = team_model(r.model, where)
        if r.radius_m is not None:
            rad = float(r.radius_m)
            m = RobotModel(m.name, rad, m.mass_kg, 0.5 * m.mass_kg * rad ** 2)
        if r.start is not None:
            origin = (r.start[0], r.start[1], math.radians(r.start[2]))
        else:
            origin = []
            for key in ("x_m", "y_m", "theta_rad"):
                v = r.extra.get(key, 0.0)
                if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                    raise ConfigError(f"{where}.{key}: must be a finite number")
                origin.append(float(v))
            origin = tuple(origin)
        out.append(TeamEntry(r.id, m, origin))
    return out


_ID_RE = re.compile(r"^R([0-9]+)_")


def firmware_motion(old, new):
    """What the firmware's own pose says the robot did from firmware pose ``old`` to
    ``new`` (x, y, theta): (forward, left, turn) in the robot's frame at ``old``; None
    when either is not finite or the step is over 5 m (the firmware pose was reset)."""
    if not all(math.isfinite(v) for v in tuple(old) + tuple(new)):
        return None
    c, s = math.cos(old[2]), math.sin(old[2])
    dx, dy = new[0] - old[0], new[1] - old[1]
    bx, by = c * dx + s * dy, -s * dx + c * dy
    if math.hypot(bx, by) > 5.0:
        return None
    return bx, by, math.atan2(math.sin(new[2] - old[2]), math.cos(new[2] - old[2]))


def layered_release(was_released: bool, depth: int, nb_depths, nb_dist, release_distance) -> bool:
    """CA II: a robot once released stays released, as does the border (depth 1); with no
    depth yet it holds; else it goes when no neighbour of a smaller depth is within
    ``release_distance``."""
    if was_released or depth == 1:
        return True
    if depth == 0:
        return False
    blocking = (nb_depths > 0) & (nb_depths < depth) & (nb_dist < release_distance)
    return not bool(blocking.any())


def poses_now(tracks, now: float, stale_s: float):
    """Arrays x, y, theta, v, omega of ``tracks`` at ``now``. States arrive at different
    times: each pose is advanced by its age (receive time to now, at most ``stale_s``) at
    the reported velocities."""
    V = np.array([t.v for t in tracks])
    OM = np.array([t.om for t in tracks])
    age = np.array([min(max(now - t.received_at, 0.0), stale_s) for t in tracks])
    TH = np.array([t.th for t in tracks]) + OM * age
    X = np.array([t.x for t in tracks]) + V * np.cos(TH) * age
    Y = np.array([t.y for t in tracks]) + V * np.sin(TH) * age
    return X, Y, TH, V, OM


class PlannerCore:
    """Injectable core: give it a :class:`Bus` and a :class:`Clock`, call
    :meth:`tick` every period (``run`` does this in a select loop)."""

    def __init__(self, bus: Bus, clock: Clock, params: Params, team: list[TeamEntry] | None = None,
                 source: str = "state", stale_s: float = 1.0, valid_for_s: float = 0.4,
                 default_model: str = "p3dx", sensing_range_m: float | None = None,
                 signer: auth.Signer | None = None, drain_every: int = 8,
                 state_queue: int = 2000, team_stale_s: float = 5.0):
        import lcmtypes
        self._lt = lcmtypes
        self.bus = bus
        self.clock = clock
        self.p = params
        self.stale_s = stale_s
        self.valid_for_s = valid_for_s
        self._last_sent: dict[int, tuple[float, object]] = {}   # robot -> (time, command)
        self._last_depth: dict[int, tuple[tuple, float]] = {}
        # take pending states off the socket every N robots of a control cycle, so a long
        # cycle (many robots) does not let the receive buffer overflow (0 = between cycles)
        self.drain_every = drain_every
        self.default_model = model(default_model)
        self.fixed_team = team is not None
        self.tracks: dict[int, Track] = {}
        self.count = Counters()
        self.refusals = cmdcheck.Counts("planner")       # commands it refused to sign, by reason
        self.sensing_range = sensing_range_m
        # every command is signed (mrobot_common.auth); None: unsigned, for tests
        self.signer = signer or auth.Signer(SENDER, None, wall=clock.time, mono=clock.monotonic)
        for e in team or []:
            self.tracks[e.robot_id] = Track(e)
        key = "FUSED_POSE" if source == "fused" else "STATE"
        self.source = source
        # one subscription carries every robot's states: LCM's default queue (30 messages)
        # overflows during one control cycle of a large team
        self.bus.subscribe(channels.get(key).regex(), self._on_pose, queue_capacity=state_queue)
        self.team = None
        if source == "team":
            self.team = TeamCorrection(stale_s=team_stale_s)
            self.bus.subscribe(channels.get("TEAM_POSE").regex(), self._on_team_pose,
                               msg_type=self._lt.team_pose_t)

    # -- input ---------------------------------------------------------------
    def _on_pose(self, ch, msg):
        m = _ID_RE.match(ch)
        cid = int(m.group(1)) if m else -1
        self.count.states += 1
        if msg.robot_id != cid:
            self.count.id_mismatch += 1
            return
        pose = robot_pose(msg)
        if pose is None or not (math.isfinite(msg.v_mps) and math.isfinite(msg.omega_radps)):
            self.count.bad_states += 1
            return
        px, py, pth, _ = pose
        tr = self.tracks.get(cid)
        if tr is None:
            if self.fixed_team:
                self.count.unknown_robot += 1
                return
            tr = self.tracks[cid] = Track(TeamEntry(cid, self.default_model))
        if tr.received_at is not None and msg.utime and msg.utime < tr.utime:
            self.count.out_of_order += 1
            return
        if (self.source == "state" and tr.seq is not None and msg.seq < tr.seq
                and math.isfinite(tr.x)):
            self._reanchor(tr, msg, px, py, pth)
        if self.team is not None and tr.seq is not None and msg.seq < tr.seq:
            self.team.reset(cid)                 # a new odometry frame: the correction is void
            tr.received_at = None
            self.count.team_resets += 1
        tr.seq = msg.seq
        tr.fw = (getattr(msg, "fw_x_m", math.nan), getattr(msg, "fw_y_m", math.nan),
                 getattr(msg, "fw_theta_rad", math.nan))
        tr.v, tr.om, tr.utime = msg.v_mps, msg.omega_radps, msg.utime
        if self.team is not None:
            self.team.odometry(cid, msg.utime, (px, py, pth))
            tr.odo, tr.odo_at = (px, py, pth), self.clock.monotonic()
            self._apply_team(tr)
            return
        ox, oy, oth = tr.entry.origin
        c, s = math.cos(oth), math.sin(oth)
        tr.x = ox + c * px - s * py
        tr.y = oy + s * px + c * py
        tr.th = math.atan2(math.sin(pth + oth), math.cos(pth + oth))
        tr.received_at = self.clock.monotonic()

    def _on_team_pose(self, ch, msg):
        m = _ID_RE.match(ch)
        cid = int(m.group(1)) if m else -1
        pose = (msg.x_m, msg.y_m, msg.theta_rad)
        tr = self.tracks.get(cid)
        if msg.robot_id != cid or not all(math.isfinite(v) for v in pose) or (
                tr is None and self.fixed_team):
            self.count.bad_team_poses += 1
            return
        if not self.team.team(cid, msg.utime, pose, self.clock.monotonic()):
            self.count.team_unmatched += 1
            return
        self.count.team_poses += 1
        if tr is not None:
            self._apply_team(tr)

    def _apply_team(self, tr: Track):
        """The track's pose: its latest odometry moved by the team correction (the state's
        receive time stays its age); no correction yet: the robot stays unheard."""
        p = self.team.pose(tr.entry.robot_id, tr.odo) if tr.odo is not None else None
        if p is not None:
            tr.x, tr.y, tr.th = p
            tr.received_at = tr.odo_at

    def _reanchor(self, tr: Track, msg, px: float, py: float, pth: float):
        """The robot's daemon restarted (its state seq went back): its own odometry starts
        again at zero wherever the robot now is. Keep the common-frame pose continuous: the
        new origin maps the new odometry onto the last known pose moved by what the
        firmware's own pose says the robot did meanwhile (the controller keeps integrating
        while the daemon is down); with no usable firmware pose, no motion is assumed."""
        moved = firmware_motion(tr.fw, (msg.fw_x_m, msg.fw_y_m, msg.fw_theta_rad))
        if moved is None:                        # firmware pose reset or missing
            self.count.reanchors_blind += 1
        bx, by, dth = moved or (0.0, 0.0, 0.0)
        c, s = math.cos(tr.th), math.sin(tr.th)
        nx, ny, nth = tr.x + c * bx - s * by, tr.y + s * bx + c * by, tr.th + dth
        oth = nth - pth                          # (px, py, pth): the new pose reading
        co, so = math.cos(oth), math.sin(oth)
        tr.entry.origin = (nx - (co * px - so * py), ny - (so * px + co * py), oth)
        self.count.reanchors += 1
        log.warning("robot %d: state stream restarted (seq %d after %d): odometry re-anchored at "
                    "(%.3f, %.3f, %.1f deg), firmware says it moved %.3f m meanwhile",
                    tr.entry.robot_id, msg.seq, tr.seq, nx, ny, math.degrees(nth),
                    math.hypot(bx, by))

    # -- one cycle -------------------------------------------------------------
    def fresh_ids(self):
        now = self.clock.monotonic()
        fresh, stale, missing = [], [], []
        for rid, tr in sorted(self.tracks.items()):
            if tr.received_at is None:
                missing.append(rid)
                if tr.odo is not None:
                    self.count.awaiting_team += 1
            elif now - tr.received_at > self.stale_s:
                stale.append(rid)
            else:
                fresh.append(rid)
        return fresh, stale, missing

    def tick(self):
        self.count.cycles += 1
        fresh, stale, missing = self.fresh_ids()
        self.count.stale_drops += len(stale)
        self.count.missing_drops += len(missing)
        for rid in stale + missing:
            self._publish_stop(rid)
            tr = self.tracks[rid]
            tr.depth = 0
        if self.team is not None:
            now = self.clock.monotonic()
            self.count.team_stale += sum(self.team.stale(rid, now) for rid in fresh)
        if fresh:
            self._control(fresh)
        mine = [st for ch, st in self.bus.seq.stats.items()
                if ch.endswith("_STATE") or ch.endswith("_FUSED_POSE")]
        self.count.lost_states = sum(st.seq_gaps for st in mine)
        self.count.seq_anomalies = sum(st.duplicates + st.seq_resets for st in mine)

    def _control(self, ids):
        p = self.p
        tr = [self.tracks[i] for i in ids]
        X, Y, TH, V, OM = poses_now(tr, self.clock.monotonic(), self.stale_s)
        R = np.array([t.entry.model.radius_m for t in tr])
        M = np.array([t.entry.model.mass_kg for t in tr])
        I = np.array([t.entry.model.inertia_kgm2 for t in tr])
        prev_depth = np.array([t.depth for t in tr])
        n = len(ids)
        sense = max(p.comm_range, p.alert_distance_m, self.sensing_range or 0.0,
                    guard_range(float(R.max()), p) if p.guard else 0.0)
        dist = np.hypot(X[:, None] - X[None, :], Y[:, None] - Y[None, :])
        results = []
        for k in range(n):
            if self.drain_every and k and k % self.drain_every == 0:
                self.bus.drain(0.0)          # poses were snapshotted above: safe
            view = np.flatnonzero(dist[k] < sense)
            view = np.r_[k, view[view != k]]          # the robot itself first
            st = State(X[view], Y[view], TH[view], V[view] * np.cos(TH[view]),
                       V[view] * np.sin(TH[view]), OM[view])
            rel = np.array([self.tracks[ids[j]].released for j in view])
            # law + CA I on the local view (layered handled below, per robot)
            pl = p if p.avoidance != "layered" else p.with_(avoidance="slowdown")
            c = control(st, pl, R[view])
            # own neighbour list
            own = c.src == 0
            nb = c.dst[own]
            border = avoidance.border_flags(st.x, st.y, c.src, c.dst, len(view),
                                            p.max_sector_rad)[0]
            ndep = prev_depth[view[nb]]
            known = ndep[ndep > 0]
            depth_k = 1 if border else (int(known.min()) + 1 if len(known) else 0)
            released_k = True
            if p.avoidance == "layered":
                released_k = layered_release(self.tracks[ids[k]].released, depth_k, ndep,
                                             c.dist[own], p.release_distance)
                rel[0] = released_k
            c.released = rel
            ax, ay, alpha, at = step_accelerations(st, c, M[view], I[view], p)
            results.append((depth_k, released_k, float(at[0]), float(alpha[0]),
                            [ids[view[j]] for j in nb]))
        for k, rid in enumerate(ids):
            depth_k, released_k, at, alpha, nb_ids = results[k]
            t = self.tracks[rid]
            t.depth, t.released = depth_k, released_k
            self._publish_cmd(rid, at, alpha)
            self._publish_depth(rid, depth_k, released_k, nb_ids)

    # -- output ----------------------------------------------------------------
    def _cmd(self, rid, mode):
        m = self._lt.motion_cmd_t()
        m.utime = self.clock.utime()
        m.robot_id = rid
        m.mode = mode
        m.valid_for_s = self.valid_for_s
        return m

    def _publish_cmd(self, rid, at, alpha):
        m = self._cmd(rid, self._lt.motion_cmd_t.MODE_ACCEL)
        m.accel_mps2 = at
        m.alpha_radps2 = alpha
        m.max_v_mps = self.p.v_max
        m.max_omega_radps = self.p.omega_max
        self._send(rid, m)
        self.count.commands_sent += 1
        self.tracks[rid].commands += 1

    def _publish_stop(self, rid):
        m = self._cmd(rid, self._lt.motion_cmd_t.MODE_STOP)
        self._send(rid, m)
        self.count.stops_sent += 1

    def _send(self, rid, m):
        """Check, sign and publish; a command with a field that is not finite or out of
        range (mrobot_common.cmdcheck) is never signed: the robot gets a stop instead."""
        ch = channels.channel("MOTION_CMD", rid)
        p = self.refusals.check(m, ch)
        if p is not None:
            self.count.commands_refused += 1
            log.error("robot %d: refusing to send %s; sending a stop instead", rid, p)
            m = self._cmd(rid, self._lt.motion_cmd_t.MODE_STOP)
        self.signer.publish(self.bus, ch, m)
        self._last_sent[rid] = (self.clock.monotonic(), m)

    def resend(self, max_age_s: float):
        """Send each robot's latest command again (fresh counter and signature), if it is
        younger than ``max_age_s``: one lost datagram then no longer lets a robot's
        command watchdog stop it, so ``valid_for_s`` can stay short (a dead planner's
        robots are at rest sooner)."""
        now = self.clock.monotonic()
        for rid, (t, m) in list(self._last_sent.items()):
            if now - t <= max_age_s:
                again = self._lt.motion_cmd_t.decode(m.encode())
                again.utime = self.clock.utime()
                self.signer.publish(self.bus, channels.channel("MOTION_CMD", rid), again)
                self.count.commands_resent += 1

    def _publish_depth(self, rid, depth, released, nb_ids):
        """On change, and at least once a second (every receiver of the team's bus gets
        every datagram: 5 Hz of unchanged depths per robot was most of the traffic)."""
        key = (depth, bool(released), tuple(nb_ids))
        now = self.clock.monotonic()
        last = self._last_depth.get(rid)
        if last is not None and last[0] == key and now - last[1] < DEPTH_KEEPALIVE_S:
            return
        self._last_depth[rid] = (key, now)
        m = self._lt.layer_depth_t()
        m.utime = self.clock.utime()
        m.robot_id = rid
        m.depth = max(depth - 1, 0)
        m.released = bool(released)
        m.n_neighbours = len(nb_ids)
        m.neighbour_id = list(nb_ids)
        self.bus.publish(channels.channel("LAYER_DEPTH", rid), m)

    def stop_all(self):
        for rid in self.tracks:
            self._publish_stop(rid)

    def lost_per_robot(self) -> dict[int, int]:
        """States missed per robot (sequence gaps on its state channel)."""
        out = {}
        for ch, st in self.bus.seq.stats.items():
            m = _ID_RE.match(ch)
            if m and (ch.endswith("_STATE") or ch.endswith("_FUSED_POSE")):
                out[int(m.group(1))] = st.seq_gaps
        return dict(sorted(out.items()))


def run(lc, clock: Clock, core_kwargs: dict, period_s: float = 0.2, until=None,
        repeat: int = 1) -> PlannerCore:
    """Select loop: LCM fd + a fixed-period control timer, and ``repeat`` evenly spaced
    re-sends of the latest commands within each period."""
    bus = Bus(lc, clock.monotonic, clock.utime)
    core = PlannerCore(bus, clock, **core_kwargs)
    loop = Loop(clock)
    loop.add_reader(bus.fileno(), lambda: bus.drain(0.0))
    loop.call_every(period_s, core.tick)
    for k in range(1, repeat + 1):
        loop.call_every(period_s, lambda: core.resend(period_s),
                        first_delay=period_s * (1 + k / (repeat + 1)))
    loop.install_signal_handlers()
    try:
        loop.run(until=until)
    finally:
        core.stop_all()
        loop.close()
        log.info("planner stopped (%s); counters %s", loop.stop_reason, core.count.as_dict())
    return core


def build_parser():
    ap = argparse.ArgumentParser(prog="python -m host.planner",
                                 description="Live decentralised deployment planner (Ch. 4).",
                                 epilog=EXIT_CODES_HELP)
    add_lcm_args(ap)
    ap.add_argument("--team", metavar="TEAM.toml",
                    help="[[robot]] id=.. model=.. list (default: discover robots from R*_STATE)")
    ap.add_argument("--source", choices=["state", "fused", "team"], default="state",
                    help="pose source: R*_STATE (odometry), R*_FUSED_POSE, or team: R*_STATE "
                         "odometry corrected by the team localiser's R*_TEAM_POSE (a robot "
                         "without a team pose yet is stopped as if unheard)")
    ap.add_argument("--team-stale-after", type=cliargs.float_range(0.0, 3600.0, lo_open=True),
                    default=5.0, metavar="S",
                    help="--source team: a team correction older than this (s) is still used "
                         "but counted in team_stale (default %(default)s)")
    ap.add_argument("--law", choices=LAWS, default="4.7")
    ap.add_argument("--neighbourhood", choices=NEIGHBOURHOODS, default="gabriel")
    ap.add_argument("--avoidance", choices=AVOIDANCE, default="slowdown")
    ap.add_argument("--order", type=cliargs.positive_float, default=2.0)
    ap.add_argument("--desired-distance", type=cliargs.positive_float, default=1.3,
                    help="a_ij in m (Ch. 4.3.3)")
    ap.add_argument("--alert-distance", type=cliargs.nonneg_float, default=0.9,
                    help="safety distance in m")
    ap.add_argument("--comm-range", type=cliargs.positive_float, default=None,
                    help="default 2 x desired distance")
    ap.add_argument("--damping", type=cliargs.nonneg_float, default=None,
                    help="k_x = k_y (default 1, Ch. 4.3.3)")
    ap.add_argument("--k", type=cliargs.nonneg_float, default=None,
                    help="force coefficient (default: preset)")
    ap.add_argument("--period", type=cliargs.float_range(0.0, 60.0, lo_open=True), default=0.2,
                    help="control period in s")
    ap.add_argument("--stale-after", type=cliargs.float_range(0.0, 3600.0, lo_open=True), default=1.0,
                    help="drop states older than this (s)")
    ap.add_argument("--valid-for", type=cliargs.float_range(0.0, 60.0, lo_open=True), default=0.4,
                    help="valid_for_s of each command (default %(default)s: with one repeat per "
                         "0.2 s period, three lost datagrams in a row stop a robot; a dead "
                         "planner's robots are at rest within about 0.5 s)")
    ap.add_argument("--cmd-repeat", type=cliargs.int_range(0, 10), default=1, metavar="N",
                    help="send every command N more times, evenly spaced within the period, "
                         "each freshly signed (default %(default)s; 0 = once)")
    ap.add_argument("--state-queue", type=cliargs.int_range(1, 1_000_000), default=2000, metavar="N",
                    help="states LCM may hold for the planner between reads (default "
                         "%(default)s; LCM's own default, 30, loses states of large teams)")
    ap.add_argument("--drain-every", type=cliargs.nonneg_int, default=8, metavar="N",
                    help="read pending states every N robots of a control cycle (default "
                         "%(default)s; 0 = only between cycles)")
    ap.add_argument("--model", default="p3dx", help="model of discovered robots")
    ap.add_argument("--no-guard", action="store_true", help="thesis collision avoidance only")
    auth.add_auth_args(ap)
    add_time_args(ap)
    ap.add_argument("-v", "--verbose", action="count", default=0)
    return ap


def params_from_args(a) -> Params:
    kw = dict(law=a.law, neighbourhood=a.neighbourhood, avoidance=a.avoidance, order=a.order,
              desired_distance_m=a.desired_distance, alert_distance_m=a.alert_distance,
              comm_range_m=a.comm_range, guard=not a.no_guard, dt=a.period)
    if a.damping is not None:
        kw["k_x"] = a.damping
    if a.k is not None:
        kw.update(k=a.k, k_r=a.k, k_a=a.k)
    try:
        return preset("ch4.3.3", **kw)
    except ValueError as e:
        raise ConfigError(str(e)) from e


def main(argv=None) -> int:
    a = build_parser().parse_args(argv)
    setup_logging(a.verbose, "planner")

    def body():
        p = params_from_args(a)
        for name in ("period", "stale_after", "valid_for"):
            if not getattr(a, name) > 0:
                raise ConfigError(f"--{name.replace('_', '-')}: must be > 0")
        team = load_team(a.team) if a.team else None
        try:
            model(a.model)
        except ValueError as e:
            raise ConfigError(f"--model: {e}") from e
        lc = open_lcm(a.lcm_url, a.lcm_recv_buf)
        clock = clock_from_args(a)
        signer = auth.signer_from_args(a, SENDER, mono=clock.monotonic,   # one planner per team
                                       wall=clock.time)
        core = run(lc, clock, dict(params=p, team=team, source=a.source, stale_s=a.stale_after,
                                     valid_for_s=a.valid_for, default_model=a.model,
                                     signer=signer, drain_every=a.drain_every,
                                     state_queue=a.state_queue,
                                     team_stale_s=a.team_stale_after), a.period,
                   repeat=a.cmd_repeat)
        print("planner stopped; " + ", ".join(f"{k} {v}" for k, v in core.count.as_dict().items()),
              file=sys.stderr, flush=True)
        print("planner lost states per robot: " + json.dumps(core.lost_per_robot()),
              file=sys.stderr, flush=True)
    return run_main(body)


if __name__ == "__main__":
    sys.exit(main())
