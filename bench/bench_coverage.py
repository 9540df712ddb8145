"""Coverage planner benchmark: plans on rack-row rooms beside their lower bounds
and beside a plain row-by-row sweep (the baseline, planned in the same run by the
same chaining over all horizontal segments), and the planning time for a
500-tile room.

    python -m bench.bench_coverage [--quick] [--json OUT.json]

Goals (issue "Autonomous scan"): moves <= 1.05 x max(N - 1, 2 max(B, W) - 2),
turns <= 1.3 x the turn bound, on rack-row layouts; a plan under 1 s for 500 tiles.
"""
from __future__ import annotations

import argparse
import json
import sys
import time

import numpy as np

from host.rmmt import coverage
from host.rmmt.grid import heading_index, rack_rows

LAYOUTS = {
    "2000 sq ft, 2-tile end aisles": {},
    "2000 sq ft, 3-tile end aisles": {"end_aisle": 3},
    "2000 sq ft, 4-tile end aisles": {"end_aisle": 4},
    "racks 2 tiles deep": {"rack_depth": 2},
    "3-tile aisles, 25 x 20": {"rows": 25, "cols": 20, "aisle": 3},
    "cross-aisle gap in every row": {"gap_at": 12},
}
BIG = {"rows": 26, "cols": 25, "end_aisle": 3, "aisle": 3}     # the 500-tile timing room


def baseline_rows(g):
    floor = coverage._Floor(g.free, 1.5)
    lines = coverage._lines(g.free, g.free, "h")
    states, _ = coverage._chain(floor, g.free, lines, g.start, heading_index(g.heading_deg))
    return coverage._plan_from_states(states, g.free)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m bench.bench_coverage", description=__doc__.splitlines()[0])
    p.add_argument("--quick", action="store_true", help="one timing repeat")
    p.add_argument("--json", default=None)
    args = p.parse_args(argv)
    ok = True
    rows = []
    print(f"{'layout':32s} {'N':>4s} {'moves':>6s} {'bound':>6s} {'ratio':>6s} {'turns':>6s} "
          f"{'bound':>6s} {'ratio':>6s} | baseline rows: {'moves':>6s} {'turns':>6s}   goal")
    for name, kw in LAYOUTS.items():
        g = rack_rows(**kw)
        pl = coverage.plan(g)
        r = pl.report()
        base = baseline_rows(g)
        good = r["move_ratio"] <= 1.05 and r["turn_ratio"] <= 1.3
        ok &= good
        print(f"{name:32s} {int(g.free.sum()):4d} {r['moves']:6d} {r['move_bound']:6d} "
              f"{r['move_ratio']:6.3f} {r['turns']:6d} {r['turn_bound']:6d} {r['turn_ratio']:6.2f} | "
              f"{'':15s}{base.moves:6d} {base.turns:6d}   {'PASS' if good else 'FAIL'}")
        rows.append({"layout": name, "tiles": int(g.free.sum()), **{k: v for k, v in r.items()
                     if k != "unreachable"}, "baseline_moves": base.moves, "baseline_turns": base.turns})
    g = rack_rows(**BIG)
    n = int(g.free.sum())
    reps = 1 if args.quick else 5
    times, btimes = [], []
    for _ in range(reps):
        t = time.perf_counter()
        coverage.plan(g)
        times.append(time.perf_counter() - t)
        t = time.perf_counter()
        baseline_rows(g)
        btimes.append(time.perf_counter() - t)
    best, bbest = min(times), min(btimes)
    good = best < 1.0
    ok &= good
    print(f"\nplan time, {n} tiles: {best * 1e3:.0f} ms (best of {reps}; baseline rows sweep "
          f"{bbest * 1e3:.0f} ms, x{best / bbest:.1f}; bounds included)   goal < 1 s: "
          f"{'PASS' if good else 'FAIL'}")
    print(f"overall: {'PASS' if ok else 'FAIL'}")
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"layouts": rows, "plan_s": best, "baseline_s": bbest, "tiles": n,
                       "pass": bool(ok)}, f, indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(main())
