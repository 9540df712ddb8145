"""Can a coverage plan meet both ratio goals at once? Exact answers on the lab and on
floors of 50-70 tiles cut out of every room kind (``bench.coverage_front``).

For each floor: the planner's plan (the baseline, same run), the lower bounds (the
planner's and the Held-Karp move bound, the turn bound), the goal box (moves <= 1.05 x
the move bound and turns <= 1.3 x the turn bound, rounded down: counts are integers),
whether any covering path lies in it ("plan" when the plan does, else an exact search;
"unknown" at the node limit),
and the least driving time of any covering path (branch and bound below the plan's),
so the plan's drive against the optimum.

    python -m bench.bench_coverage_front [--quick] [--node-limit N] [--json FILE]
"""
from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

from bench import coverage_exact, coverage_front
from bench.bench_coverage import with_hk_bound
from host.rmmt import coverage
from host.rmmt.grid import Grid, from_layout, heading_index
from host.rmmt.rooms import KINDS, random_room
from mrobot_common import layout as L

REPO = Path(__file__).resolve().parent.parent
GOAL_MOVES, GOAL_TURNS = 1.05, 1.3
NODE_LIMIT = 300_000       # per question in `make bench` (the docs' table: --node-limit 1000000)


def floors(quick: bool):
    """[(name, grid)]: the lab, then crops of 50-70 tiles (two per kind; quick: one of
    25-40 tiles) from each kind's seed-0 room and from Southbury."""
    out = [("layouts/lab.layout", from_layout(L.load(REPO / "layouts" / "lab.layout")))]
    sources = [(kind, from_layout(random_room(kind, 0)).free) for kind in KINDS]
    sources.append(("southbury", from_layout(L.load(REPO / "layouts" / "southbury.layout")).free))
    sizes, tiles, count = (((5, 7), (6, 8)), (25, 40), 1) if quick else (((7, 9), (8, 10)), (50, 70), 2)
    for kind, free in sources:
        for n, (part, first) in enumerate(coverage_exact.crops(free, sizes=sizes, tiles=tiles,
                                                               count=count, seed=3)):
            out.append((f"{kind} crop {n}", Grid(part, first, 0.0)))
    return out


def row(name: str, g: Grid, node_limit: int) -> dict:
    r = coverage.plan(g).report()
    with_hk_bound(g, r, 300)
    k0 = heading_index(g.heading_deg)
    mg = math.floor(GOAL_MOVES * r["move_bound"] + 1e-9)
    tg = math.floor(GOAL_TURNS * r["turn_bound"] + 1e-9)
    fl = coverage_front.GroupFloor(g.free)
    c = time.process_time()
    if r["moves"] <= mg and r["turns"] <= tg:
        ok, n_goal = True, 0                  # the plan itself lies in the goal box
    else:
        ok, _, n_goal = coverage_front.feasible(fl, g.start, k0, mg, tg, node_limit)
    goal_s = time.process_time() - c
    c = time.process_time()
    d, m, t, proven, n_drive = coverage_front.least_drive(
        g.free, g.start, k0, coverage.MOVE_S, coverage.TURN_S, r["drive_s"] + 1e-6, node_limit)
    drive_s = time.process_time() - c
    if d is None and proven:
        d, m, t = r["drive_s"], r["moves"], r["turns"]      # nothing beats the plan: it is optimal
    out = {"floor": name, "tiles": int(g.free.sum()), "moves": r["moves"], "turns": r["turns"],
           "drive_s": round(r["drive_s"], 2), "move_bound": r["move_bound"],
           "turn_bound": r["turn_bound"], "goal_moves": mg, "goal_turns": tg,
           "goal_reachable": ok, "goal_nodes": n_goal, "goal_cpu_s": round(goal_s, 2),
           "least_drive_s": None if d is None else round(d, 2), "least_moves": m,
           "least_turns": t, "least_proven": proven, "drive_nodes": n_drive,
           "drive_cpu_s": round(drive_s, 2)}
    reach = "plan" if ok and not n_goal else {True: "yes", False: "NO", None: "unknown"}[ok]
    least = "unknown" if d is None else f"{d:7.1f}s ({m}/{t}){'' if proven else ' best found'}"
    ratio = "" if d is None else f"x{r['drive_s'] / d:.3f}"
    print(f"{name:32s} {out['tiles']:4d} | {r['moves']:4d} {r['turns']:3d} {r['drive_s']:7.1f}s | "
          f"{r['move_bound']:4d} {r['turn_bound']:3d} | <= {mg:3d} <= {tg:3d}: {reach:7s} | "
          f"{least:28s} {ratio}", flush=True)
    return out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m bench.bench_coverage_front",
                                description=__doc__.splitlines()[0])
    p.add_argument("--quick", action="store_true", help="the lab and one floor of 25-40 tiles a kind")
    p.add_argument("--node-limit", type=int, default=NODE_LIMIT,
                   help=f"search nodes per question before it answers 'unknown' (default "
                        f"{NODE_LIMIT}, about 30 s of CPU at most: a count, the same on any load)")
    p.add_argument("--json", default=None)
    args = p.parse_args(argv)
    print(f"{'floor':32s} {'N':>4s} | plan: moves turns drive | bounds: moves turns | "
          f"goal box: any path? | least drive of any path (moves/turns)  plan x")
    rows = [row(name, g, args.node_limit) for name, g in floors(args.quick)]
    known = [r for r in rows if r["goal_reachable"] is not None]
    print(f"\ngoal box reachable on {sum(bool(r['goal_reachable']) for r in known)} of {len(known)} "
          f"floors answered ({len(rows) - len(known)} unknown at the node limit); the plan at the "
          f"proven least drive on {sum(r['least_proven'] and r['least_drive_s'] == r['drive_s'] for r in rows)}"
          f" of {sum(r['least_proven'] for r in rows)} proven")
    if args.json:
        with open(args.json, "w") as f:
            json.dump(rows, f, indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(main())
