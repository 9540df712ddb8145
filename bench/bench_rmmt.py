"""Benchmark: RMMT scan time per tile, in simulated seconds, against its floor.

Runs a scripted serpentine scan through the real daemons (onboard.arcosd,
onboard.rmmt_daq) and simulators (sim.arcos PatrolBot, sim.rmmt box and CAN node) in
one process on simulated time (sim.rmmt.rig: the figures do not depend on how loaded
the machine is), and measures, from the registered samples' times:

* **per tile**: simulated seconds from one registered tile to the next along a lane
  (f: move, stop, snap, settle, trigger, read, commit);
* **per U-turn**: the extra time of a lane change (l/r, f, l/r);
* **whole scan**: simulated seconds per registered tile, turns included.

Baseline, computed in the same run from the running firmware's limits: the floor of
one tile = settle (3 s) + trigger (2 s) + the fastest rest-to-rest run of 609.6 mm at
the firmware's working acceleration, deceleration and top speed. Goal: per tile
within 1.2 x the floor. Wall-clock speed (simulated s per wall s) is printed for
information; ``--processes K`` also runs the multi-process stack at time scale K.

    python -m bench.bench_rmmt [--quick] [--tiles N] [--processes K]
"""
from __future__ import annotations

import argparse
import math
import sqlite3
import statistics
import sys
import tempfile
import time
from pathlib import Path

from mrobot_common import cliargs
from sim.rmmt.script import lane_intervals, move_floor_s

GOAL = 1.2
SETTLE_S, TRIGGER_S = 3.0, 2.0


def _times(dataset: str):
    db = sqlite3.connect(dataset)
    return [(u / 1e6, (x, y, h)) for u, x, y, h in
            db.execute("SELECT utime, tile_x, tile_y, heading_deg FROM samples ORDER BY id")]


def in_process(tiles: int, lane_len: int):
    from sim.rmmt.rig import C, Rig
    from sim.rmmt.script import serpentine
    with tempfile.TemporaryDirectory() as tmp:
        r = Rig(tmp, layout="southbury.layout")
        try:
            f = r.sim.fleet
            limits = (float(f.acc[0]) / 1000, float(f.dec[0]) / 1000, float(f.vmax[0]) / 1000)
            r.wait_ready()
            cmds, plan = serpentine(r.layout, r.start, lane_len, math.ceil(tiles / lane_len))
            r.do(C.CMD_START, argument="bench", timeout=5)
            t_wall, t_sim = time.perf_counter(), r.clock.monotonic()
            for code, fields in cmds:
                r.do(code, **fields)
            wall, sim = time.perf_counter() - t_wall, r.clock.monotonic() - t_sim
            samples = _times(r.dataset_path)
            return samples, sim, wall, limits, len(plan)
        finally:
            r.close()


def processes(tiles: int, lane_len: int, scale: float):
    from mrobot_common import layout as L
    from mrobot_common.lcmbus import Bus, open_lcm
    from mrobot_common.simtime import ScaledClock
    from mrobot_common.rmmt_commands import C
    from onboard.rmmt_daq.send import Operator
    from sim.rmmt.procs import REPO, Stack
    from sim.rmmt.script import serpentine
    path = REPO / "layouts" / "southbury.layout"
    lay = L.load(path)
    cmds, plan = serpentine(lay, lay.start, lane_len, math.ceil(tiles / lane_len))
    with tempfile.TemporaryDirectory() as tmp:
        st = Stack(Path(tmp), lay, path, lay.start, scale=scale)
        try:
            st.start_all()
            clock = ScaledClock(float(st.env["MROBOT_TIME_SCALE"]), float(st.env["MROBOT_TIME_ANCHOR"]))
            op = Operator(Bus(open_lcm(None), clock.monotonic, clock.utime), 0, clock, "bench",
                          timeout_s=300, retry_errors=3, signer=st.signer("bench", clock))
            op.wait_status(600)
            op.run(C.CMD_START, argument="bench")
            t_wall, t_sim = time.perf_counter(), clock.monotonic()
            for code, fields in cmds:
                op.run(code, **fields)
            wall, sim = time.perf_counter() - t_wall, clock.monotonic() - t_sim
        finally:
            st.stop_all()
        return _times(str(st.dataset)), sim, wall, len(plan)


def report(name, samples, sim, wall, n_plan, floor):
    lane, turn = lane_intervals(samples)
    per = statistics.median(lane)
    print(f"{name}: {len(samples)}/{n_plan} tiles in {sim:.0f} simulated s ({wall:.1f} wall s, "
          f"x{sim / wall:.1f} real time)")
    print(f"  per tile along a lane: median {per:.2f} s, min {min(lane):.2f}, max {max(lane):.2f} "
          f"(n={len(lane)})  floor {floor:.2f} s  ratio x{per / floor:.3f}")
    if turn:
        print(f"  per U-turn tile: median {statistics.median(turn):.2f} s (n={len(turn)})")
    print(f"  whole scan: {sim / len(samples):.2f} s per tile; "
          f"{sim / len(samples) * 500 / 60:.1f} simulated min for 500 tiles "
          f"(the thesis's manual cart: about 60 min for 2000 sq ft)")
    return per / floor


def build_parser():
    p = argparse.ArgumentParser(prog="python -m bench.bench_rmmt", description=__doc__.splitlines()[0])
    p.add_argument("--quick", action="store_true", help="20 tiles instead of 60")
    p.add_argument("--tiles", type=cliargs.int_range(4, 1000), default=None)
    p.add_argument("--lane-length", type=cliargs.int_range(2, 100), default=20)
    p.add_argument("--processes", type=cliargs.float_range(0.5, 50.0), default=None, metavar="K",
                   help="also run the multi-process stack at time scale K")
    return p


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    tiles = args.tiles or (20 if args.quick else 60)
    lane = min(args.lane_length, tiles)
    samples, sim, wall, (acc, dec, vmax), n = in_process(tiles, lane)
    move = move_floor_s(0.6096, acc, dec, vmax)
    floor = SETTLE_S + TRIGGER_S + move
    print(f"robot limits (firmware, this run): accel {acc:.2f} m/s^2, decel {dec:.2f} m/s^2, "
          f"top speed {vmax:.2f} m/s -> one tile {move:.2f} s; floor per tile = settle {SETTLE_S:g} + "
          f"trigger {TRIGGER_S:g} + {move:.2f} = {floor:.2f} s")
    ratio = report("in-process (simulated time)", samples, sim, wall, n, floor)
    ok = ratio <= GOAL and len(samples) == n
    if args.processes:
        ps, psim, pwall, pn = processes(tiles, lane, args.processes)
        pr = report(f"processes at x{args.processes:g}", ps, psim, pwall, pn, floor)
        ok = ok and len(ps) == pn
        print(f"  (processes ratio x{pr:.3f}: scheduling jitter of the shared machine included)")
    print(f"goal: per tile <= {GOAL:g} x floor: {'PASS' if ok else 'FAIL'} (x{ratio:.3f})")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
