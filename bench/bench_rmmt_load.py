"""Benchmark: the RMMT pulse requirements under CPU load (issue: scanner timing).

The whole multi-process RMMT stack (``sim.arcos`` PatrolBot, ``sim.rmmt`` box and CAN
node on ptys, ``onboard.arcosd``, ``onboard.rmmt_daq`` through python-can's slcan
driver) runs a scripted serpentine of Southbury at ``--time-scale`` while two
CPU-bound processes (nice 0, started and stopped by this benchmark) compete for the
cores. From the simulator's independent decoder and the dataset:

* the worst A/B phase error (requirement: < 45 deg, thesis Ch. 5.3.2);
* count mismatches (scans whose counts are not whole Table 5.1 movements, samples whose
  box counts differ from what the mimicker generated): requirement 0;
* data-board underruns during movements and illegal transitions: requirement 0;
* every planned tile registered once, on the tile IBM's software reconstructs.

Baseline in the same run: the same stack without the load for ``--baseline-tiles``
tiles (default 10); its simulated seconds per tile against the loaded run's give the
load's cost. ``--quick``: 20 loaded tiles, no baseline.

    python -m bench bench_rmmt_load [--quick]
    python -m sim.isolate -- python -m bench.bench_rmmt_load [--tiles N] [--time-scale K]
"""
from __future__ import annotations

import argparse
import math
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from mrobot_common import cliargs

BURNER = "while True: pass"


def _cpu_s(pid: int) -> float:
    """CPU seconds (user + system) a process has used, from /proc."""
    with open(f"/proc/{pid}/stat") as f:
        fields = f.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def scan(tiles: int, lane_len: int, scale: float, out: Path) -> dict:
    """One scripted scan through the process stack; the demo's independent checks."""
    from mrobot_common import layout as L
    from mrobot_common.lcmbus import Bus, open_lcm
    from mrobot_common.simtime import ScaledClock
    from mrobot_common.rmmt_commands import C
    from onboard.rmmt_daq.send import CommandFailed, Operator
    from sim.rmmt.demo import dataset_checks
    from sim.rmmt.procs import REPO, Stack
    from sim.rmmt.script import serpentine
    path = REPO / "layouts" / "southbury.layout"
    lay = L.load(path)
    cmds, plan = serpentine(lay, lay.start, lane_len, math.ceil(tiles / lane_len))
    st = Stack(out, lay, path, lay.start, scale=scale)
    error = ""
    t_wall = time.perf_counter()
    sim_s = math.nan
    try:
        st.start_all()
        clock = ScaledClock(float(st.env["MROBOT_TIME_SCALE"]), float(st.env["MROBOT_TIME_ANCHOR"]))
        op = Operator(Bus(open_lcm(None), clock.monotonic, clock.utime), 0, clock, "bench-load",
                      timeout_s=300, retry_errors=3, signer=st.signer("bench-load", clock))
        op.wait_status(600)
        op.run(C.CMD_START, argument="load")
        t_sim = clock.monotonic()
        for code, fields in cmds:
            op.run(code, **fields)
        sim_s = clock.monotonic() - t_sim
        op.run(C.CMD_STOP)
    except (CommandFailed, RuntimeError) as e:
        error = str(e)
    finally:
        codes = st.stop_all()
    res = dataset_checks(out, st)
    res.update(planned=len(plan), simulated_s=sim_s, wall_s=time.perf_counter() - t_wall,
               error=error, sim_exit=codes.get("sim_rmmt"))
    return res


def _print(name: str, r: dict):
    print(f"{name}: {r['samples']}/{r['planned']} tiles ({r['distinct_tiles']} distinct, "
          f"{r['box_tile_agrees']} on IBM's reconstructed tile) in {r['simulated_s']:.0f} simulated s, "
          f"{r['wall_s']:.0f} wall s; {r['simulated_s'] / max(1, r['samples']):.2f} simulated s per tile")
    print(f"  phase error max {r['phase_error_max_deg']:.2f} deg (limit 45), count mismatches "
          f"{r['count_mismatches']}, underruns {r['board_underruns']}, illegal transitions "
          f"{r['illegal_transitions']}, sim.rmmt exit {r['sim_exit']}"
          + (f"; error: {r['error']}" if r["error"] else ""))
    for text in r["requirements_broken"]:
        print(f"  REQUIREMENT FAILED: {text}")


def _ok(r: dict) -> bool:
    return (not r["error"] and r["samples"] == r["distinct_tiles"] == r["planned"]
            and r["box_tile_agrees"] == r["samples"] and r["phase_error_max_deg"] < 45.0
            and r["count_mismatches"] == 0 and r["board_underruns"] == 0
            and r["illegal_transitions"] == 0 and not r["requirements_broken"] and r["sim_exit"] == 0)


def build_parser():
    p = argparse.ArgumentParser(prog="python -m bench.bench_rmmt_load", description=__doc__.splitlines()[0])
    p.add_argument("--quick", action="store_true", help="20 loaded tiles, no baseline")
    p.add_argument("--tiles", type=cliargs.int_range(2, 1000), default=None, help="default 100")
    p.add_argument("--lane-length", type=cliargs.int_range(2, 100), default=20)
    p.add_argument("--time-scale", type=cliargs.float_range(0.5, 50.0), default=3.0, metavar="K",
                   help="simulated s per wall s (default %(default)s: the robot's motion watchdog, "
                        "0.5 simulated s, is then 170 ms of wall time)")
    p.add_argument("--burners", type=cliargs.int_range(0, 8), default=2,
                   help="CPU-bound processes beside the stack (default 2)")
    p.add_argument("--baseline-tiles", type=cliargs.int_range(0, 1000), default=10)
    return p


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    tiles = args.tiles or (20 if args.quick else 100)
    base_n = 0 if args.quick else args.baseline_tiles
    lane = min(args.lane_length, tiles)
    with tempfile.TemporaryDirectory() as tmp:
        base = scan(base_n, min(lane, base_n), args.time_scale, Path(tmp) / "base") if base_n else None
        if base:
            _print(f"baseline, no load, x{args.time_scale:g}", base)
        burners = [subprocess.Popen([sys.executable, "-c", BURNER]) for _ in range(args.burners)]
        try:
            time.sleep(0.5)
            cpu0 = [_cpu_s(b.pid) for b in burners]
            loaded = scan(tiles, lane, args.time_scale, Path(tmp) / "loaded")
            cpu = [_cpu_s(b.pid) - c for b, c in zip(burners, cpu0)]
        finally:
            for b in burners:
                b.kill()
                b.wait()
    _print(f"under load ({args.burners} CPU-bound processes, nice 0, "
           f"{', '.join(f'{c:.0f}' for c in cpu)} CPU s of {loaded['wall_s']:.0f} wall s), "
           f"x{args.time_scale:g}", loaded)
    if base and base["sim_s_per_tile_along_lanes"] and loaded["sim_s_per_tile_along_lanes"]:
        per_b, per_l = base["sim_s_per_tile_along_lanes"], loaded["sim_s_per_tile_along_lanes"]
        print(f"  simulated s per tile along a lane: loaded {per_l:.2f} / baseline {per_b:.2f} "
              f"= x{per_l / per_b:.3f}")
    ok = _ok(loaded) and (base is None or _ok(base))
    print(f"requirements under load: {'PASS' if ok else 'FAIL'}")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
