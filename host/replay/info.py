"""``python -m host.replay info LOG``: channels, types, counts, rates, gaps of a log."""
from __future__ import annotations

import json

from mrobot_common import channels
from host.replay.logread import ReadStats, events


def summarize(path) -> dict:
    stats = ReadStats()
    per: dict[str, dict] = {}
    first = last = None
    for ev in events(path, stats):
        first = ev.utime if first is None else min(first, ev.utime)
        last = ev.utime if last is None else max(last, ev.utime)
        row = per.get(ev.channel)
        if row is None:
            entry = channels.lookup(ev.channel)
            row = per[ev.channel] = {
                "channel": ev.channel,
                "type": entry[0].type_name if entry else None,
                "count": 0, "bytes": 0, "first_utime": ev.utime, "last_utime": ev.utime,
                "decode_errors": 0, "seq_gaps": 0, "_last_seq": None}
        row["count"] += 1
        row["bytes"] += ev.size
        row["first_utime"] = min(row["first_utime"], ev.utime)
        row["last_utime"] = max(row["last_utime"], ev.utime)
        if row["type"] is not None and ev.msg is None:
            row["decode_errors"] += 1
        seq = getattr(ev.msg, "seq", None)
        if seq is not None:
            if row["_last_seq"] is not None and seq > row["_last_seq"] + 1:
                row["seq_gaps"] += seq - row["_last_seq"] - 1
            row["_last_seq"] = seq
    rows = []
    for row in sorted(per.values(), key=lambda r: r["channel"]):
        row.pop("_last_seq")
        span = (row["last_utime"] - row["first_utime"]) / 1e6
        row["rate_hz"] = (row["count"] - 1) / span if span > 0 and row["count"] > 1 else 0.0
        rows.append(row)
    duration = (last - first) / 1e6 if first is not None else 0.0
    return {"log": str(path), "events": stats.events, "duration_s": duration,
            "truncated": stats.truncated, "unknown_channel_events": stats.unknown_channel,
            "channels": rows}


def register(sub) -> None:
    p = sub.add_parser("info", help="list the channels of a log with types, counts and rates",
                       description="List every channel in an LCM log: its registry type, "
                                   "message count, bytes, mean rate, sequence gaps and "
                                   "undecodable messages.")
    p.add_argument("log", help="LCM log file")
    p.add_argument("--json", action="store_true", help="print JSON instead of a table")
    p.set_defaults(func=run)


def run(args) -> int:
    s = summarize(args.log)
    if args.json:
        print(json.dumps(s, indent=2))
        return 0
    print(f"{s['log']}: {s['events']} events over {s['duration_s']:.1f} s"
          + ("  (last record truncated)" if s["truncated"] else ""))
    print(f"{'channel':<28} {'type':<22} {'count':>7} {'rate_hz':>8} {'gaps':>5} {'bad':>4}")
    for r in s["channels"]:
        print(f"{r['channel']:<28} {str(r['type']):<22} {r['count']:>7} {r['rate_hz']:>8.2f} "
              f"{r['seq_gaps']:>5} {r['decode_errors']:>4}")
    return 0
