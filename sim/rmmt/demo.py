"""``make demo-rmmt``: a scripted thermal scan through the real daemons, in simulation.

Starts ``sim.arcos`` (a PatrolBot), ``sim.rmmt`` (the cart, its interface box and the
data board's CAN node on ptys, the thermal field of the layout), ``onboard.arcosd`` and
``onboard.rmmt_daq`` as separate processes on one scaled clock, then acts as the
operator: START, a serpentine of ``--tiles`` tiles (acquire, f, and the U-turns' l/r),
STOP. Writes OUT/scan.sqlite, its CSV export OUT/scan.csv, the simulator's per-scan
report and OUT/summary.json (tiles, simulated time per tile beside the floor
settle + trigger + one tile's motion at the robot's limits, the tile IBM's software
reconstructs from the pulses against the registered one, phase error, invalid
readings). Run it in the isolated network: ``make demo-rmmt``.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import sqlite3
import statistics
import subprocess
import sys
import time
from pathlib import Path

from mrobot_common import cliargs
from mrobot_common import layout as layout_mod
from mrobot_common.daemon import EXIT_CODES_HELP, EXIT_LINK, EXIT_OK
from mrobot_common.lcmbus import Bus, open_lcm
from mrobot_common.simtime import ScaledClock
from onboard.rmmt_daq import commands as cm
from onboard.rmmt_daq.send import CommandFailed, Operator
from sim.rmmt.procs import REPO, Stack
from sim.rmmt.script import lane_intervals, move_floor_s, serpentine

DEFAULT_LAYOUT = REPO / "layouts" / "southbury.layout"
# PatrolBot working limits of the firmware simulator (sim/arcos/models.py)
ROBOT_ACCEL_MPS2 = 0.3
ROBOT_VMAX_MPS = 1.5


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m sim.rmmt.demo", description=__doc__.splitlines()[0],
                                epilog=EXIT_CODES_HELP + ".")
    p.add_argument("--layout", type=Path, default=DEFAULT_LAYOUT)
    p.add_argument("--tiles", type=cliargs.int_range(1, 2000), default=120,
                   help="tiles to scan (default %(default)s; a serpentine of --lane-length lanes)")
    p.add_argument("--lane-length", type=cliargs.int_range(1, 500), default=20)
    p.add_argument("--time-scale", type=cliargs.float_range(0.1, 100.0), default=10.0, metavar="K",
                   help="simulated seconds per wall second (default %(default)s)")
    p.add_argument("--out", type=Path, default=REPO / "out" / "demo-rmmt")
    p.add_argument("--seed", type=cliargs.nonneg_int, default=0)
    p.add_argument("--open-sensors", default="13", help="dead thermocouples of the cart (default 13)")
    p.add_argument("--garble", type=cliargs.fraction, default=0.01,
                   help="chance of a malformed box reply (default %(default)s)")
    return p


def run(args) -> int:
    lay = layout_mod.load(args.layout)
    if lay.start is None:
        print(f"demo: {args.layout} has no start tile", file=sys.stderr)
        return 2
    lanes = math.ceil(args.tiles / args.lane_length)
    cmds, tiles = serpentine(lay, lay.start, args.lane_length, lanes)
    out = args.out
    out.mkdir(parents=True, exist_ok=True)
    for f in ("scan.sqlite", "scan.sqlite-wal", "scan.sqlite-shm", "sim_report.jsonl", "scan.csv"):
        (out / f).unlink(missing_ok=True)
    iso = os.environ.get("MROBOT_ISOLATION", "none")
    print(f"demo-rmmt: {lay.name}, {len(tiles)} tiles in {lanes} lanes, time x{args.time_scale:g}, "
          f"isolation={iso}, output {out}", flush=True)
    if iso == "none":
        print("demo-rmmt: WARNING: not isolated; run it with `make demo-rmmt`", file=sys.stderr)
    stack = Stack(out, lay, args.layout, lay.start, scale=args.time_scale, seed=args.seed,
                  sim_args=["--open-sensors", args.open_sensors, "--garble", args.garble])
    t_wall = time.monotonic()
    ok = False
    try:
        stack.start_all()
        env = stack.env
        clock = ScaledClock(float(env["MROBOT_TIME_SCALE"]), float(env["MROBOT_TIME_ANCHOR"]))
        bus = Bus(open_lcm(None), clock.monotonic, clock.utime)
        done = [0]

        def progress(code, st, dt):
            if code in cm.ACQUISITION:
                done[0] += 1
                if done[0] % 10 == 0 or done[0] == len(tiles):
                    print(f"demo-rmmt: {done[0]}/{len(tiles)} tiles, at {st.tile_id}, "
                          f"{st.samples_recorded} samples, last mean {st.last_sample_mean_c:.1f} C",
                          flush=True)

        op = Operator(bus, 0, clock, "demo@sim", resend_s=1.0, timeout_s=120.0, retry_errors=3,
                      progress=progress)
        op.wait_status(60.0 * args.time_scale)
        t_sim0 = clock.monotonic()
        op.run(cm.C.CMD_START, argument=f"{lay.name}-demo")
        for code, fields in cmds:
            op.run(code, **fields)
        sim_s = clock.monotonic() - t_sim0
        op.run(cm.C.CMD_STOP)
        ok = True
    except (CommandFailed, RuntimeError) as e:
        print(f"demo-rmmt: {e}", file=sys.stderr)
    finally:
        codes = stack.stop_all()
    wall_s = time.monotonic() - t_wall
    if not ok:
        return EXIT_LINK
    return report(out, stack, lay, tiles, sim_s, wall_s, codes, op)


def report(out, stack, lay, tiles, sim_s, wall_s, codes, op) -> int:
    res = subprocess.run([sys.executable, "-m", "onboard.rmmt_daq", "export", str(stack.dataset),
                          "--csv", str(out / "scan.csv")], env=stack.env, capture_output=True, text=True)
    print(res.stdout.strip() or res.stderr.strip(), flush=True)
    db = sqlite3.connect(stack.dataset)
    reg = db.execute("SELECT box_scan, tile_x, tile_y, heading_deg, settle_s, n_valid FROM samples "
                     "ORDER BY id").fetchall()
    times = [(u / 1e6, (x, y, h)) for u, x, y, h in
             db.execute("SELECT utime, tile_x, tile_y, heading_deg FROM samples ORDER BY id")]
    lane, turn = lane_intervals(times)
    per_tile = statistics.median(lane) if lane else float("nan")
    reports = {r["scan"]: r for r in map(json.loads, (out / "sim_report.jsonl").read_text().splitlines())}
    agree = sum(1 for s in reg if s[0] in reports and tuple(reports[s[0]]["tmapr_tile"]) == (s[1], s[2])
                and reports[s[0]]["tmapr_heading_deg"] == s[3])
    truth = sum(1 for s in reg if s[0] in reports and reports[s[0]]["true_tile"] == [s[1], s[2]])
    sim = json.loads((out / "sim_summary.json").read_text())
    floor = 3.0 + 2.0 + move_floor_s(0.6096, ROBOT_ACCEL_MPS2, ROBOT_ACCEL_MPS2, ROBOT_VMAX_MPS)
    summary = {
        "layout": lay.name, "tiles_planned": len(tiles), "samples": len(reg),
        "distinct_tiles": len({(s[1], s[2]) for s in reg}), "simulated_s": round(sim_s, 1),
        "wall_s": round(wall_s, 1), "sim_s_per_tile_whole_scan": round(sim_s / max(1, len(reg)), 2),
        "sim_s_per_tile_along_lanes": round(per_tile, 2),
        "sim_s_per_u_turn_tile": round(statistics.median(turn), 2) if turn else None,
        "floor_s_per_tile": round(floor, 2), "ratio_to_floor": round(per_tile / floor, 3),
        "box_tile_agrees": agree, "true_tile_agrees": truth,
        "invalid_readings": int(db.execute("SELECT COUNT(*) FROM readings WHERE status != 'ok'").fetchone()[0]),
        "phase_error_max_deg": max(sim["decoder"]["left"]["max_phase_error_deg"],
                                   sim["decoder"]["right"]["max_phase_error_deg"]),
        "illegal_transitions": sim["decoder"]["left"]["illegal"] + sim["decoder"]["right"]["illegal"],
        "board_underruns": sim["underruns"], "box_replies_garbled": sim["garbled"],
        "operator_resumes": op.resumes, "exit_codes": codes,
        "daemon_box_retries": op.status.box_retries if op.status else None,
        "daemon_box_replies_bad": op.status.box_replies_bad if op.status else None,
        "daemon_errors": op.status.errors if op.status else None,
        "integrity": db.execute("PRAGMA integrity_check").fetchone()[0],
    }
    (out / "summary.json").write_text(json.dumps(summary, indent=2))
    print(json.dumps(summary, indent=2))
    good = (summary["samples"] == len(tiles) and summary["distinct_tiles"] == len(tiles)
            and agree == len(reg) and summary["illegal_transitions"] == 0 and summary["integrity"] == "ok")
    print(f"demo-rmmt: {'OK' if good else 'PROBLEMS'}: dataset {stack.dataset}, CSV {out / 'scan.csv'}")
    return EXIT_OK if good else EXIT_LINK


def main(argv=None) -> int:
    return run(build_parser().parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
