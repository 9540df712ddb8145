"""``python -m host.replay info LOG [--json]``: what a log holds and how healthy it is.

Per channel: registry type, count, bytes, mean rate, sequence gaps, undecodable
messages. For the log: records, damage (resyncs, bytes skipped, records lost, a
truncated last record), the recorder's clock range, the messages' own clock range and
how far the two differ (receive delay, or clock offset between machines), simulated time
when the log has ground truth. Per robot: its channels and messages, state rate,
distance driven by its own pose (the one ``pose_source`` names), commands received, the
last link state.
"""
from __future__ import annotations

import datetime as _dt
import json
import math
import statistics

from mrobot_common import channels
from mrobot_common.robot_pose import robot_pose
from host.replay.logread import ReadStats, events

LINK_STATES = {0: "down", 1: "connecting", 2: "up", 3: "error"}


def _iso(us: int | None) -> str | None:
    if us is None:
        return None
    return _dt.datetime.fromtimestamp(us / 1e6, _dt.timezone.utc).isoformat(
        timespec="milliseconds").replace("+00:00", "Z")


class _Robot:
    def __init__(self, rid):
        self.rid = rid
        self.channels: set[str] = set()
        self.messages = 0
        self.states = 0
        self.first = self.last = None
        self.dist = 0.0
        self.pose = None
        self.commands = 0
        self.stops = 0
        self.link = None

    def state(self, ts, m):
        self.states += 1
        self.first = ts if self.first is None else self.first
        self.last = ts
        p = robot_pose(m)                   # the pose the state names (pose_source)
        if p is not None:
            p = p[:3]
            if self.pose is not None:
                self.dist += math.hypot(p[0] - self.pose[0], p[1] - self.pose[1])
            self.pose = p

    def as_dict(self):
        span = (self.last - self.first) / 1e6 if self.states > 1 else 0.0
        return {"robot_id": self.rid, "channels": sorted(self.channels), "messages": self.messages,
                "states": self.states,
                "state_rate_hz": (self.states - 1) / span if span > 0 else 0.0,
                "odometry_distance_m": self.dist,
                "final_odometry_pose": list(self.pose) if self.pose else None,
                "commands": self.commands, "stop_commands": self.stops,
                "last_link_state": self.link}


def summarize(path) -> dict:
    stats = ReadStats()
    per: dict[str, dict] = {}
    robots: dict[int, _Robot] = {}
    first = last = None
    msg_lo = msg_hi = None
    skew = []
    sim = [None, None]
    for ev in events(path, stats):
        ts = ev.utime
        first = ts if first is None else min(first, ts)
        last = ts if last is None else max(last, ts)
        row = per.get(ev.channel)
        if row is None:
            entry = channels.lookup(ev.channel)
            row = per[ev.channel] = {
                "channel": ev.channel,
                "type": entry[0].type_name if entry else None,
                "count": 0, "bytes": 0, "first_utime": ts, "last_utime": ts,
                "decode_errors": 0, "seq_gaps": 0, "_last_seq": None}
        row["count"] += 1
        row["bytes"] += ev.size
        row["first_utime"] = min(row["first_utime"], ts)
        row["last_utime"] = max(row["last_utime"], ts)
        m = ev.msg
        if row["type"] is not None and m is None:
            row["decode_errors"] += 1
        if m is None:
            continue
        seq = getattr(m, "seq", None)
        if seq is not None:
            if row["_last_seq"] is not None and seq > row["_last_seq"] + 1:
                row["seq_gaps"] += seq - row["_last_seq"] - 1
            row["_last_seq"] = seq
        mu = getattr(m, "utime", 0)
        if mu and mu > 0:
            msg_lo = mu if msg_lo is None else min(msg_lo, mu)
            msg_hi = mu if msg_hi is None else max(msg_hi, mu)
            if len(skew) < 200_000:
                skew.append(ts - mu)
        if ev.robot_id is not None:
            _robot_event(robots, ev, m)
        elif type(m).__name__ == "sim_ground_truth_t":
            sim[0] = m.sim_time_s if sim[0] is None else sim[0]
            sim[1] = m.sim_time_s
    rows = []
    for row in sorted(per.values(), key=lambda r: r["channel"]):
        row.pop("_last_seq")
        span = (row["last_utime"] - row["first_utime"]) / 1e6
        row["rate_hz"] = (row["count"] - 1) / span if span > 0 and row["count"] > 1 else 0.0
        rows.append(row)
    duration = (last - first) / 1e6 if first is not None else 0.0
    clock = {"log_first_utime": first, "log_last_utime": last,
             "log_first": _iso(first), "log_last": _iso(last),
             "message_first": _iso(msg_lo), "message_last": _iso(msg_hi),
             "receive_minus_message_s": None if not skew else {
                 "median": statistics.median(skew) / 1e6, "min": min(skew) / 1e6,
                 "max": max(skew) / 1e6},
             "sim_time_s": None if sim[0] is None else [sim[0], sim[1]]}
    return {"log": str(path), "events": stats.events, "bytes": stats.file_bytes,
            "duration_s": duration, "truncated": stats.truncated,
            "truncated_bytes": stats.truncated_bytes, "resyncs": stats.resyncs,
            "bytes_skipped": stats.bytes_skipped, "records_lost": stats.records_lost,
            "decode_errors": stats.decode_errors,
            "unknown_channel_events": stats.unknown_channel, "clock": clock,
            "channels": rows, "robots": [robots[k].as_dict() for k in sorted(robots)]}


def _robot_event(robots, ev, m):
    r = robots.get(ev.robot_id)
    if r is None:
        r = robots[ev.robot_id] = _Robot(ev.robot_id)
    r.channels.add(ev.channel)
    r.messages += 1
    kind = type(m).__name__
    if kind == "robot_state_t":
        r.state(ev.utime, m)
    elif kind == "motion_cmd_t":
        r.commands += 1
        r.stops += int(m.mode in (m.MODE_STOP, m.MODE_ESTOP))
    elif kind == "link_status_t":
        r.link = LINK_STATES.get(m.state, str(m.state))


def register(sub) -> None:
    p = sub.add_parser("info", help="channels, damage, clocks and robots of a log",
                       description=__doc__.split("\n\n")[0] + "\n\n" + __doc__.split("\n\n")[1],
                       epilog="exit codes: 0 ok (a damaged log is still read), 1 not a log or "
                              "unreadable, 2 usage error")
    p.add_argument("log", help="LCM log file")
    p.add_argument("--json", action="store_true", help="print JSON instead of a table")
    p.set_defaults(func=run)


def _damage(s) -> str:
    parts = []
    if s["resyncs"]:
        parts.append(f"{s['resyncs']} resync(s) over damaged data ({s['bytes_skipped']} bytes "
                     f"skipped, {s['records_lost']} record(s) lost)")
    if s["truncated"]:
        parts.append(f"last record truncated ({s['truncated_bytes']} bytes)")
    if s["decode_errors"]:
        parts.append(f"{s['decode_errors']} undecodable message(s)")
    return "; ".join(parts) if parts else "no damage"


def run(args) -> int:
    s = summarize(args.log)
    if args.json:
        print(json.dumps(s, indent=2))
        return 0
    c = s["clock"]
    print(f"{s['log']}: {s['events']} events, {s['bytes']} bytes over {s['duration_s']:.1f} s"
          + ("  (empty log)" if not s["events"] else ""))
    print(f"damage: {_damage(s)}")
    if s["events"]:
        print(f"log clock: {c['log_first']} .. {c['log_last']}")
        if c["message_first"]:
            sk = c["receive_minus_message_s"]
            print(f"message clock: {c['message_first']} .. {c['message_last']}; receive - "
                  f"message time: median {sk['median'] * 1e3:.1f} ms, "
                  f"min {sk['min'] * 1e3:.1f} ms, "
                  f"max {sk['max'] * 1e3:.1f} ms")
        if c["sim_time_s"]:
            print(f"simulated time: {c['sim_time_s'][0]:.2f} .. {c['sim_time_s'][1]:.2f} s")
    print(f"{'channel':<28} {'type':<22} {'count':>7} {'rate_hz':>8} {'gaps':>5} {'bad':>4}")
    for r in s["channels"]:
        print(f"{r['channel']:<28} {str(r['type']):<22} {r['count']:>7} {r['rate_hz']:>8.2f} "
              f"{r['seq_gaps']:>5} {r['decode_errors']:>4}")
    if s["robots"]:
        print(f"{'robot':>5} {'channels':>8} {'messages':>8} {'state_hz':>8} {'odom_m':>7} "
              f"{'cmds':>6} {'stops':>5}  link")
        for r in s["robots"]:
            print(f"{r['robot_id']:>5} {len(r['channels']):>8} {r['messages']:>8} "
                  f"{r['state_rate_hz']:>8.2f} {r['odometry_distance_m']:>7.2f} {r['commands']:>6} "
                  f"{r['stop_commands']:>5}  {r['last_link_state'] or '-'}")
    return 0
