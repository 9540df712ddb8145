"""Where a scan's time goes: ``python -m sim.rmmt.timeline DATASET [--json]``.

Reads the acquisition daemon's journal (every ``done`` record has the command's
``timing`` marks, onboard/rmmt_daq/timeline.py) and adds up, over the whole scan,
in minutes:

* ``idle``: the daemon waiting for its next command (taken after the previous done);
* ``drive floor``: each drive at the firmware's limits, rest to rest (``move_floor_s``:
  a tile, the cart offset, a quarter spin); ``drive above floor``: start to reached
  beyond that; ``stop``: reached (the stop sent) to the drive's end (a robot state below the stop
  speed);
* ``between drives``: a drive's end to the next drive of the same command (a turn's phases);
* ``until still``: the drive's end to a robot state at rest (the settle's start);
* ``settle``: the wheels still (or the drive's end) to the trigger, up to the settle asked; ``settle above``: the rest
  of it (the pulses not yet out, the box's counts, the wheels not yet still);
* ``trigger``: the trigger's own length; ``read above trigger``: trigger to done
  beyond it (the scan awaited, fetched, registered);
* ``other``: what the marks do not cover (a command without them, the journal writes).

Commands without ``timing`` (a dataset from an older daemon) count whole, under
``other``, beside their durations per command kind."""
from __future__ import annotations

import argparse
import json
import math
import sqlite3
import sys
from collections import defaultdict

from sim.rmmt.script import move_floor_s

PARTS = ("idle", "drive floor", "drive above floor", "stop", "between drives", "until still", "settle",
         "settle above", "trigger", "read above trigger", "other")
NAMES = {1: "forward", 2: "backward", 3: "turn-left", 4: "turn-right", 9: "acquire",
         15: "move-forward", 16: "move-backward"}


def drive_floor_s(what: str, lim: dict, tile_m: float, offset_m: float) -> float:
    """A drive (its mark's name) at the firmware's limits, rest to rest."""
    if "nudge" in what:
        return 0.0
    if "spin" in what:
        return move_floor_s(math.pi / 2, lim["racc"], lim["rdec"], lim["rvmax"])
    d = abs(offset_m) if what.startswith("drive turn") else tile_m
    return move_floor_s(d, lim["accel"], lim["decel"], lim["vmax"])


def _split(marks, total_s, lim, tile_m, offset_m, settle_s, trigger_s, out):
    """Add one command's marks (``[[name, s], ...]``, ``total_s`` long) to ``out``."""
    covered, last_rest, drive = 0.0, None, None
    t = dict((n, s) for n, s in marks if n in ("pulses out", "trigger", "scan", "read", "done"))
    marks_d = dict(marks)
    for name, s in marks:
        if name.startswith("drive "):
            if last_rest is not None:
                out["between drives"] += s - last_rest
                covered += s - last_rest
            drive = (name, s, None)
        elif name == "reached" and drive:
            drive = (drive[0], drive[1], s)
        elif name == "stopped" and drive:
            what, t0, tr = drive
            tr = s if tr is None else tr
            fl = min(tr - t0, drive_floor_s(what, lim, tile_m, offset_m))
            out["drive floor"] += fl
            out["drive above floor"] += tr - t0 - fl
            out["stop"] += s - tr
            covered += s - t0
            last_rest, drive = s, None
    if "trigger" in t:
        rest = last_rest if last_rest is not None else 0.0
        if "still" in marks_d:
            out["until still"] += marks_d["still"] - rest
            covered += marks_d["still"] - rest
            rest = marks_d["still"]
        st = t["trigger"] - rest
        out["settle"] += min(st, settle_s)
        out["settle above"] += max(0.0, st - settle_s)
        end = t.get("done", total_s)
        out["trigger"] += min(end - t["trigger"], trigger_s)
        out["read above trigger"] += max(0.0, end - t["trigger"] - trigger_s)
        covered += st + end - t["trigger"]
    elif last_rest is not None:
        out["other"] += t.get("done", total_s) - last_rest
        covered += t.get("done", total_s) - last_rest
    out["other"] += max(0.0, total_s - covered)


def breakdown(path, lim: dict, tile_m: float, offset_m: float, settle_s: float,
              trigger_s: float = 2.0) -> dict:
    """Seconds per part over the dataset's commands, and per command kind."""
    db = sqlite3.connect(f"file:{path}?mode=ro", uri=True)
    rows = db.execute("SELECT kind, utime, data FROM journal ORDER BY id").fetchall()
    db.close()
    out = dict.fromkeys(PARTS, 0.0)
    kinds = defaultdict(list)
    intent, last_done, timed = {}, None, 0
    for kind, utime, data in rows:
        d = json.loads(data)
        if kind == "intent":
            intent[d["seq"]] = utime
            if last_done is not None:
                out["idle"] += max(0.0, (utime - last_done) / 1e6)
        elif kind == "done" and d.get("seq") in intent:
            total = (utime - intent.pop(d["seq"])) / 1e6
            last_done = utime
            kinds[NAMES.get(d.get("cmd"), str(d.get("cmd")))].append(total)
            if d.get("timing"):
                timed += 1
                _split(d["timing"], total, lim, tile_m, offset_m, settle_s, trigger_s, out)
            else:
                out["other"] += total
        elif kind == "aborted":
            last_done = utime
    per_kind = {k: {"n": len(v), "median_s": round(sorted(v)[len(v) // 2], 3),
                    "total_min": round(sum(v) / 60, 2)} for k, v in sorted(kinds.items())}
    return {"parts_min": {k: round(v / 60, 2) for k, v in out.items()},
            "total_min": round(sum(out.values()) / 60, 2), "commands": sum(map(len, kinds.values())),
            "timed_commands": timed, "per_kind": per_kind}


def format_breakdown(b: dict) -> str:
    lines = [f"{b['commands']} commands ({b['timed_commands']} with timing marks), "
             f"{b['total_min']} min from the first command taken to the last done"]
    lines += [f"  {k:<20} {v:7.2f} min" for k, v in b["parts_min"].items()]
    lines += [f"  {k:<14} n {v['n']:4d}  median {v['median_s']:6.2f} s  total {v['total_min']:6.2f} min"
              for k, v in b["per_kind"].items()]
    return "\n".join(lines)


def main(argv=None) -> int:
    from sim.rmmt.demo import ROBOT_LIMITS           # the firmware simulator's limits
    p = argparse.ArgumentParser(prog="python -m sim.rmmt.timeline", description=__doc__.split("\n")[0])
    p.add_argument("dataset")
    p.add_argument("--settle", type=float, default=1.5, help="the settle the daemon was given (s)")
    p.add_argument("--tile-m", type=float, default=0.6096)
    p.add_argument("--offset", type=float, default=-0.75, help="the cart offset (m)")
    p.add_argument("--json", action="store_true")
    a = p.parse_args(argv)
    try:
        b = breakdown(a.dataset, ROBOT_LIMITS, a.tile_m, a.offset, a.settle)
    except sqlite3.Error as e:
        print(f"{a.dataset}: {e}", file=sys.stderr)
        return 1
    print(json.dumps(b) if a.json else format_breakdown(b))
    return 0


if __name__ == "__main__":
    sys.exit(main())
