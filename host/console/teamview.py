"""The live picture of a team, aggregated from LCM for the Team page.

Every message updates one slot per robot (latest wins); :meth:`TeamView.snapshot`
turns the whole team into one compact JSON-ready dict, built at most once per
frame budget whatever the message rate (50 robots publish ~1700 messages/s at
the registry's nominal rates; the browser gets ~30 snapshots/s).

Frames: ``R<id>_STATE`` poses are each robot's own odometry; with a team file the
odometry origin (``start = [x_m, y_m, theta_deg]``, as the planner reads it) maps
them into the common frame of the fused poses and the simulator's ground truth.
``R<id>_TEAM_POSE`` (the team localiser's estimate, in the common frame, about 1 Hz) is
shown as it is, with its position standard deviation; it is stale after
``TEAM_STALE_S`` (it comes ten times less often than a state).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

from mrobot_common import auth, channels
from mrobot_common.robot_pose import robot_pose

_R = 3  # decimals in snapshots (mm, mrad)
TEAM_STALE_S = 5.0


def _f(v):
    return round(v, _R) if v is not None and math.isfinite(v) else None


def _pose(p):
    return [_f(p["x"]), _f(p["y"]), _f(p["th"])]


def _wrap(a):
    return math.atan2(math.sin(a), math.cos(a))


@dataclass
class RobotSlot:
    robot_id: int
    model: str = ""
    radius_m: float | None = None
    origin: tuple = (0.0, 0.0, 0.0)
    state: dict | None = None
    fused: dict | None = None
    team: dict | None = None
    truth: dict | None = None
    cmd: dict | None = None
    depth: dict | None = None
    links: dict = field(default_factory=dict)
    seen: dict = field(default_factory=dict)     # kind -> monotonic receive time
    js: dict = field(default_factory=dict)       # kind -> its snapshot part, made on receipt


MODE_NAMES = {0: "stop", 1: "velocity", 2: "accel", 3: "wheel", 4: "estop"}
LINK_NAMES = {0: "down", 1: "connecting", 2: "up", 3: "error"}
STOP_MODES = (0, 4)
PROC_NAMES = {0: "starting", 1: "running", 2: "backoff", 3: "stopping", 4: "stopped", 5: "failed"}


class TeamView:
    def __init__(self, bus, clock, team=None, stale_s: float = 1.0):
        """``team``: entries with ``robot_id``, ``model`` (``.name``, ``.radius_m``)
        and ``origin`` (``host.planner.live.load_team``); robots not in it are
        added when first heard."""
        self.bus = bus
        self.clock = clock
        self.stale_s = stale_s
        self.robots: dict[int, RobotSlot] = {}
        self.processes: dict[tuple[str, str], dict] = {}
        self.sim_time_s = None
        self.collisions_now = None
        self.bad = 0              # robot id in the message differs from the channel's
        self.messages = 0
        self.version = 0          # bumped on every accepted message
        for e in team or []:
            self.robots[e.robot_id] = RobotSlot(e.robot_id, e.model.name, e.model.radius_m,
                                                tuple(e.origin))
        self._ids: dict[str, int | None] = {}    # channel name -> robot id (None: not a robot's)

        def sub(key, cb):     # the type given: no registry look-up per message (50 robots: ~1700/s)
            c = channels.get(key)
            bus.subscribe(c.regex(), cb, msg_type=c.type)
        sub("STATE", self._on_state)
        sub("FUSED_POSE", self._on_fused)
        sub("TEAM_POSE", self._on_team)
        sub("MOTION_CMD", self._on_cmd)
        sub("LAYER_DEPTH", self._on_depth)
        sub("LINK", self._on_link)
        sub = bus.subscribe
        sub(channels.channel("SIM_GROUND_TRUTH"), self._on_truth)
        sub(channels.channel("PROCESS_STATUS"), self._on_process)

    # -- input -----------------------------------------------------------------
    def _slot(self, ch: str, msg_id: int | None) -> RobotSlot | None:
        rid = self._ids.get(ch, -1)
        if rid == -1:
            entry = channels.lookup(ch)
            rid = self._ids[ch] = entry[1] if entry else None
        if rid is None or (msg_id is not None and msg_id != rid):
            self.bad += 1
            return None
        s = self.robots.get(rid)
        if s is None:
            s = self.robots[rid] = RobotSlot(rid)
        self.messages += 1
        self.version += 1
        return s

    def _seen(self, s: RobotSlot, kind: str):
        s.seen[kind] = self.clock.monotonic()

    def _on_state(self, ch, m):
        s = self._slot(ch, m.robot_id)
        if s is None:
            return
        ox, oy, oth = s.origin
        c, si = math.cos(oth), math.sin(oth)
        # the pose the state names in pose_source (encoder odometry or the firmware's);
        # none: NaN, shown as no pose
        px, py, pth = (robot_pose(m) or (math.nan,) * 3)[:3]
        s.state = {"x": ox + c * px - si * py, "y": oy + si * px + c * py,
                   "th": _wrap(pth + oth), "v": m.v_mps, "w": m.omega_radps,
                   "battery_v": m.battery_v, "stall": bool(m.stall_left or m.stall_right),
                   "bumpers": bool(m.front_bumpers or m.rear_bumpers),
                   "motors": bool(m.motors_enabled), "link": m.link_state, "utime": m.utime}
        st = s.state
        s.js["state"] = {"odo": _pose(st), "v": _f(st["v"]), "w": _f(st["w"]),
                         "battery_v": _f(st["battery_v"]), "stall": st["stall"]}
        self._seen(s, "state")

    def _on_fused(self, ch, m):
        s = self._slot(ch, m.robot_id)
        if s is None:
            return
        s.fused = {"x": m.x_m, "y": m.y_m, "th": m.theta_rad, "v": m.v_mps,
                   "camera_updates": m.camera_updates, "utime": m.utime}
        s.js["fused"] = _pose(s.fused)
        self._seen(s, "fused")

    def _on_team(self, ch, m):
        s = self._slot(ch, m.robot_id)
        if s is None:
            return
        if not all(math.isfinite(v) for v in (m.x_m, m.y_m, m.theta_rad)):
            self.bad += 1                                  # no pose to draw: dropped, counted
            return
        var = m.covariance[0] + m.covariance[4]          # x and y variances
        s.team = {"x": m.x_m, "y": m.y_m, "th": m.theta_rad, "utime": m.utime,
                  "sd": math.sqrt(var) if math.isfinite(var) and var >= 0 else math.nan}
        s.js["team"] = _pose(s.team)
        s.js["team_sd"] = _f(s.team["sd"])
        self._seen(s, "team")

    def _on_cmd(self, ch, m):
        s = self._slot(ch, m.robot_id)
        if s is None:
            return
        s.cmd = {"mode": MODE_NAMES.get(m.mode, str(m.mode)), "v": m.v_mps, "w": m.omega_radps,
                 "a": m.accel_mps2, "alpha": m.alpha_radps2, "vmax": m.max_v_mps,
                 "left": m.left_mps, "right": m.right_mps,
                 "sender": auth.split_sender(m.auth.sender_id)[0],   # without an Ed25519 half
                 "utime": m.utime}
        s.js["cmd"] = {k: (_f(v) if isinstance(v, float) else v) for k, v in s.cmd.items()
                       if k != "utime"}
        self._seen(s, "cmd")
        if m.mode in STOP_MODES:
            s.js["stop"] = s.js["cmd"]
            self._seen(s, "stop")

    def _on_depth(self, ch, m):
        s = self._slot(ch, m.robot_id)
        if s is None:
            return
        s.depth = {"depth": m.depth, "released": bool(m.released),
                   "nbrs": list(m.neighbour_id)}
        self._seen(s, "depth")

    def _on_link(self, ch, m):
        s = self._slot(ch, m.robot_id)
        if s is None:
            return
        s.links[m.link_name or "link"] = {
            "state": LINK_NAMES.get(m.state, str(m.state)), "ok": m.packets_ok,
            "bad": m.packets_bad, "age": m.last_packet_age_s, "error": m.last_error}
        s.js["links"] = {k: {**v, "age": _f(v["age"])} for k, v in s.links.items()}
        self._seen(s, "link")

    def _on_truth(self, ch, m):
        self.messages += 1
        self.version += 1
        now = self.clock.monotonic()
        self.sim_time_s = m.sim_time_s
        self.collisions_now = m.collisions_now
        for i in range(m.n):
            rid = m.robot_id[i]
            if not 0 <= rid <= channels.MAX_ROBOT_ID:
                self.bad += 1
                continue
            s = self.robots.get(rid)
            if s is None:
                s = self.robots[rid] = RobotSlot(rid)
            s.truth = {"x": m.x_m[i], "y": m.y_m[i], "th": m.theta_rad[i], "v": m.v_mps[i]}
            s.js["truth"] = (_pose(s.truth), _f(s.truth["v"]))
            if s.radius_m is None and m.radius_m[i] > 0:
                s.radius_m = m.radius_m[i]
            s.seen["truth"] = now

    def _on_process(self, ch, m):
        self.messages += 1
        self.version += 1
        self.processes[(m.host, m.name)] = {
            "host": m.host, "name": m.name, "pid": m.pid,
            "state": PROC_NAMES.get(m.state, str(m.state)), "restarts": m.restarts,
            "exit": m.last_exit_code, "uptime": _f(m.uptime_s), "message": m.message,
            "seen": self.clock.monotonic()}

    # -- output ----------------------------------------------------------------
    def robot_ids(self) -> list[int]:
        return sorted(self.robots)

    def snapshot(self) -> dict:
        now = self.clock.monotonic()
        robots = [self._robot_json(s, now) for _, s in sorted(self.robots.items())]
        procs = []
        for _, p in sorted(self.processes.items()):
            q = {k: v for k, v in p.items() if k != "seen"}
            q["stale"] = now - p["seen"] > 3.0     # the launcher publishes every second
            procs.append(q)
        return {"utime": self.clock.utime(), "robots": robots, "processes": procs,
                "sim_time_s": _f(self.sim_time_s), "collisions_now": self.collisions_now,
                "messages": self.messages, "bad": self.bad}

    def _robot_json(self, s: RobotSlot, now: float) -> dict:
        age = {k: round(now - t, 2) for k, t in s.seen.items()}
        stale = {k: a > (TEAM_STALE_S if k == "team" else self.stale_s) for k, a in age.items()}
        js = s.js
        st = js.get("state")
        truth, v_truth = js.get("truth", (None, None))
        out = {"id": s.robot_id, "model": s.model, "r": _f(s.radius_m) or 0.3,
               "odo": st["odo"] if st else None, "fused": js.get("fused"), "truth": truth,
               "team": js.get("team"), "team_sd": js.get("team_sd"),
               "v": st["v"] if st else None, "w": st["w"] if st else None, "v_truth": v_truth,
               "battery_v": st["battery_v"] if st else None,
               "stall": st["stall"] if st else False, "age": age, "stale": stale}
        # a stop heard within --stale-after wins over the commands between its repeats
        # (stop-all re-sends it; the robot's daemon takes the newest command)
        cmd = js["stop"] if "stop" in js and not stale.get("stop", True) else js.get("cmd")
        if cmd is not None:
            out["cmd"] = cmd
        dp = s.depth
        if dp is not None:
            out["depth"], out["released"], out["nbrs"] = dp["depth"], dp["released"], dp["nbrs"]
        if s.links:
            out["links"] = js["links"]
        return out
