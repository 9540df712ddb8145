"""Where a tile's time goes, and what the acquisition daemon's stop rule saves.

The in-process rig (sim/rmmt/rig.py: the real daemons and simulators on simulated time,
so the figures do not depend on the machine's load) runs the same commands on the lab
layout (an acquire, tile moves, two turns, a move through; settle 1.5 s as the demo) twice: with a goal
done only at rest (below 2 mm/s and 0.5 deg/s: the baseline, the rule before) and with
the daemon's rule (done once braking below 2 cm/s and 2 deg/s; the settle still from
the real stop). For each: the simulated time and the breakdown per part
(sim.rmmt.timeline), then the ratio.

    python -m bench.bench_rmmt_timeline [--json OUT.json]
"""
from __future__ import annotations

import argparse
import json
import sys
import tempfile


def one(limits) -> dict:
    from onboard.rmmt_daq.scanner import ScanSettings
    from sim.rmmt.demo import ROBOT_LIMITS
    from sim.rmmt.rig import C, Rig
    from sim.rmmt.timeline import breakdown
    cmds = [C.CMD_ACQUIRE, C.CMD_FORWARD, C.CMD_FORWARD, C.CMD_TURN_RIGHT, C.CMD_FORWARD,
            C.CMD_TURN_RIGHT, C.CMD_MOVE_FORWARD, C.CMD_FORWARD]      # the daemon queues 8
    with tempfile.TemporaryDirectory() as tmp:
        r = Rig(tmp, scan=ScanSettings(settle_s=1.5), limits=limits)
        try:
            r.wait_ready()
            r.do(C.CMD_START, argument="timeline", timeout=5)
            t0 = r.clock.monotonic()
            seqs = [r.send(c) for c in cmds]
            r.run_until(lambda: r.status is not None and r.status.last_done_seq >= seqs[-1], 300.0,
                        "the commands done")
            elapsed = r.clock.monotonic() - t0
        finally:
            r.close()
        b = breakdown(r.dataset_path, ROBOT_LIMITS, r.layout.tile_m, -0.75, 1.5)
    return {"simulated_s": round(elapsed, 2), "commands": len(cmds), "breakdown": b}


def main(argv=None) -> int:
    from onboard.rmmt_daq.motion import MotionLimits
    p = argparse.ArgumentParser(prog="python -m bench.bench_rmmt_timeline",
                                description=__doc__.splitlines()[0])
    p.add_argument("--quick", action="store_true", help="(the same: it is short)")
    p.add_argument("--json", metavar="OUT.json")
    args = p.parse_args(argv)
    d = MotionLimits()
    base = one(MotionLimits(stop_mps=d.rest_mps, stop_degps=d.rest_degps))
    now = one(d)
    parts = base["breakdown"]["parts_min"]
    print(f"{'part':<20s} {'at rest (s)':>11s} {'braking (s)':>11s}")
    for k in parts:
        print(f"{k:<20s} {parts[k] * 60:11.2f} {now['breakdown']['parts_min'][k] * 60:11.2f}")
    print(f"{base['commands']} commands: baseline (goal done at rest) {base['simulated_s']:.2f} s, "
          f"done once braking {now['simulated_s']:.2f} s, x{now['simulated_s'] / base['simulated_s']:.3f}")
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"baseline": base, "now": now}, f, indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(main())
