"""Walk search benchmark: the coverage plans of bench_coverage's rooms with the walk
search's windows alone (``host.rmmt.walk_improve.PASSES = ("windows",)``, the search
before the sweep re-order and the wide windows) and with every pass, in the same run;
moves, turns, drive, plan CPU and the goals (moves <= 1.05 x move bound, turns <= 1.3 x
turn bound; the move bound the larger of the planner's and the Held-Karp one, as in
bench_coverage); the plan CPU of the 1237-tile room and of Southbury, best of a few.

    python -m bench.bench_walk_search [--quick] [--only TEXT] [--repeats N] [--json OUT.json]
"""
from __future__ import annotations

import argparse
import json
import sys
import time

from bench import bench_coverage as bc
from host.rmmt import coverage, walk_improve
from host.rmmt.grid import from_layout
from host.rmmt.rooms import KINDS, random_room
from mrobot_common import layout as L

BEFORE = ("windows",)


def rooms(only=None):
    out = [(name, bc.rack_rows(**kw)) for name, kw in bc.LAYOUTS.items()]
    out += [(f"{kind} #{seed}", from_layout(random_room(kind, seed))) for kind in KINDS for seed in range(3)]
    out += [(f"layouts/{n}.layout", from_layout(L.load(bc.REPO / "layouts" / f"{n}.layout"))) for n in bc.SHIPPED]
    return [(n, g) for n, g in out if only is None or only in n]


def _plan(g, passes, repeats=1):
    """(plan report, best CPU s over ``repeats``) with the walk search's ``passes``."""
    keep, best, r = walk_improve.PASSES, None, None
    walk_improve.PASSES = passes
    try:
        for _ in range(repeats):
            c = time.process_time()
            r = coverage.plan(g).report()
            cpu = time.process_time() - c
            best = cpu if best is None else min(best, cpu)
    finally:
        walk_improve.PASSES = keep
    return r, best


def _row(name, g):
    before, cb = _plan(g, BEFORE)
    after, ca = _plan(g, walk_improve.PASSES)
    bc.with_hk_bound(g, before, 300)
    mb, tb = before["move_bound"], before["turn_bound"]
    res = {"layout": name, "tiles": int(g.free.sum()), "move_bound": mb, "turn_bound": tb}
    for tag, r, cpu in (("before", before, cb), ("after", after, ca)):
        good = r["moves"] <= 1.05 * mb and r["turns"] <= 1.3 * max(tb, 1)
        res[tag] = {"moves": r["moves"], "turns": r["turns"], "drive_s": r["drive_s"],
                    "cpu_s": round(cpu, 3), "pass": bool(good)}
    b, a = res["before"], res["after"]
    print(f"{name:32s} {res['tiles']:5d} {mb:5d} {tb:4d} | {b['moves']:5d} {b['turns']:4d} "
          f"{b['drive_s'] / 60:6.2f} {b['cpu_s']:5.2f} {'PASS' if b['pass'] else 'FAIL'} | "
          f"{a['moves']:5d} {a['turns']:4d} {a['drive_s'] / 60:6.2f} {a['cpu_s']:5.2f} "
          f"{'PASS' if a['pass'] else 'FAIL'}", flush=True)
    return res


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m bench.bench_walk_search",
                                description=__doc__.splitlines()[0])
    p.add_argument("--quick", action="store_true", help="the timing rooms only, one repeat")
    p.add_argument("--only", default=None, help="rooms whose name holds this text only")
    p.add_argument("--repeats", type=int, default=3, help="timing repeats (best of)")
    p.add_argument("--json", default=None)
    args = p.parse_args(argv)
    rows = []
    if not args.quick:
        print(f"{'layout':32s} {'N':>5s} {'mb':>5s} {'tb':>4s} | windows only: moves turns drive "
              f"cpu goal | every pass: moves turns drive cpu goal")
        rows = [_row(name, g) for name, g in rooms(args.only)]
        nb = sum(r["before"]["pass"] for r in rows)
        na = sum(r["after"]["pass"] for r in rows)
        db = sum(r["before"]["drive_s"] for r in rows) / 60
        da = sum(r["after"]["drive_s"] for r in rows) / 60
        print(f"PASS: {nb} -> {na} of {len(rows)}; drive summed {db:.1f} -> {da:.1f} min")
    reps = 1 if args.quick else args.repeats
    timing = {}
    for name, g in (("1200-tile room #0", from_layout(random_room(*bc.BIG))),
                    ("southbury", from_layout(L.load(bc.REPO / "layouts" / "southbury.layout")))):
        _, cb = _plan(g, BEFORE, reps)
        _, ca = _plan(g, walk_improve.PASSES, reps)
        timing[name] = {"before_cpu_s": round(cb, 3), "after_cpu_s": round(ca, 3)}
        print(f"plan CPU, {name}: windows only {cb * 1e3:.0f} ms, every pass {ca * 1e3:.0f} ms "
              f"(x{ca / cb:.2f}; best of {reps})", flush=True)
    ok = timing["1200-tile room #0"]["after_cpu_s"] < 1.0
    print(f"1237-tile room under 1 s CPU: {'PASS' if ok else 'FAIL'}")
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"rooms": rows, "timing": timing}, f, indent=2)
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
