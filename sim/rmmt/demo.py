"""``make demo-rmmt``: the autonomous thermal scan of a room through the real daemons,
in simulation.

Starts ``sim.arcos`` (a PatrolBot towing the cart), ``sim.rmmt`` (the cart, its
interface box and the data board's CAN node on ptys, the thermal field of the
layout), ``onboard.arcosd`` and ``onboard.rmmt_daq`` as separate processes on one
scaled clock, then runs the autonomous scan as another process, ``python -m host.rmmt
scan`` (the coverage plan fed to the daemon, replanned around tiles found blocked:
``--block``), and afterwards ``python -m host.rmmt maps`` and ``report`` on the
dataset. Writes OUT/scan.sqlite, OUT/scan.csv, OUT/maps/, OUT/report/,
OUT/scan_result.json and OUT/summary.json: the scan time in simulated minutes beside
its floor (tiles x (settle + trigger) + the path at the robot's limits) and beside the
manual cart of the thesis (about 60 minutes for 2000 sq ft), the tile IBM's software
reconstructs from the pulses against the registered one, phase error, invalid
readings. ``--scripted`` runs the earlier operator script (a serpentine of ``--tiles``)
instead. Run it in the isolated network: ``make demo-rmmt``.

The web console runs beside it (``python -m host.console --layout ... --scanner 0`` with
the stack's key, and ``sim.camera publish --layout`` for the cart's camera) on
``--console-port``; the URL it prints goes to stdout (``make demo-rmmt`` forwards the
port out of the namespace). ``--no-console`` runs without.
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
from mrobot_common.daemon import EXIT_CODES_HELP, EXIT_LINK, EXIT_OK, EXIT_USAGE
from mrobot_common.lcmbus import Bus, open_lcm
from mrobot_common.subproc import die_with_parent
from mrobot_common import rmmt_commands as cm
from mrobot_launch import console_proc
from onboard.rmmt_daq.scanner import ScanSettings
from onboard.rmmt_daq.send import CommandFailed, Operator
from sim.rmmt import maperror, timeline
from sim.rmmt.obstacles import parse_tile
from sim.rmmt.procs import REPO, Stack
from sim.rmmt.requirements import EXIT_REQUIREMENT, failures
from sim.rmmt.script import lane_intervals, move_floor_s, path_floor_s, serpentine

DEFAULT_LAYOUT = REPO / "layouts" / "southbury.layout"
# PatrolBot working limits of the firmware simulator (sim/arcos/models.py)
ROBOT_LIMITS = {"accel": 0.3, "decel": 0.3, "vmax": 1.5,
                "racc": math.radians(100), "rdec": math.radians(100), "rvmax": math.radians(300)}
MANUAL_CART_MIN = 60.0          # the thesis: about an hour for 2000 sq ft with the manual cart
#: the demo's settle: 1.5 s, not the daemon's (the thesis's) 3 s, with the maps made from
#: settled values estimated from the sensors' first-order response (bench/bench_settle.py,
#: docs/rmmt_host.md); the trigger is the daemon's (``--trigger`` for a shorter one)
SETTLE_S, TRIGGER_S = 1.5, ScanSettings.trigger_s


def _tile(text: str):
    try:
        return parse_tile(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: expected X,Y or a tile name (e.g. G4)") from None


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m sim.rmmt.demo", description=__doc__.splitlines()[0],
                                epilog=EXIT_CODES_HELP + "; 3 a pulse requirement broke: A/B phase "
                                "error >= 45 deg, a count mismatch, an illegal transition or a "
                                "board underrun (each named on stderr).")
    p.add_argument("--layout", type=Path, default=DEFAULT_LAYOUT)
    p.add_argument("--scripted", action="store_true",
                   help="the operator script (a serpentine of --tiles) instead of the autonomous scan")
    p.add_argument("--tiles", type=cliargs.int_range(1, 2000), default=120,
                   help="--scripted: tiles to scan (default %(default)s)")
    p.add_argument("--lane-length", type=cliargs.int_range(1, 500), default=20)
    p.add_argument("--block", type=_tile, action="append", default=[], metavar="X,Y",
                   help="a tile with an obstacle on it (the cart meets it; repeatable)")
    p.add_argument("--time-scale", type=cliargs.float_range(0.1, 100.0), default=8.0, metavar="K",
                   help="simulated seconds per wall second (default %(default)s; lower it on a "
                        "busy machine: the daemons hold the robot when its state is more than "
                        "1 simulated second late)")
    p.add_argument("--time-source", choices=("wall", "bus"), default="wall",
                   help="wall: every process on the wall clock sped up K times; bus: on the "
                        "simulated time of python -m sim.clock, at most K times real time and "
                        "in lock-step with the slowest process (default %(default)s)")
    p.add_argument("--out", type=Path, default=REPO / "out" / "demo-rmmt")
    p.add_argument("--seed", type=cliargs.nonneg_int, default=0)
    p.add_argument("--open-sensors", default="13", help="dead thermocouples of the cart (default 13)")
    p.add_argument("--garble", type=cliargs.fraction, default=0.01,
                   help="chance of a malformed box reply (default %(default)s)")
    p.add_argument("--settle", type=cliargs.float_range(0.0, 30.0), default=SETTLE_S, metavar="S",
                   help="the daemon's settle time before each trigger (default %(default)s s; the "
                        "maps estimate the settled values)")
    p.add_argument("--trigger", type=cliargs.float_range(0.05, 30.0), default=TRIGGER_S, metavar="S",
                   help="the daemon's trigger time (default %(default)s s, the thesis's; the box "
                        "counts a trigger of 50 ms)")
    p.add_argument("--scanners", type=cliargs.int_range(1, 4), default=1, metavar="K",
                   help="scanners in the room (default %(default)s; K >= 2: one stack per robot, "
                        "python -m host.rmmt fleet, the datasets merged: sim.rmmt.demo_fleet)")
    p.add_argument("--no-maps", action="store_true", help="skip the maps and the report")
    p.add_argument("--no-console", action="store_true",
                   help="do not start the web console and the simulated camera")
    p.add_argument("--console-port", type=cliargs.int_range(1, 65535), default=8080, metavar="PORT",
                   help="the console's port (default %(default)s)")
    return p


def _clean(out: Path):
    out.mkdir(parents=True, exist_ok=True)
    for f in ("scan.sqlite", "scan.sqlite-wal", "scan.sqlite-shm", "sim_report.jsonl", "scan.csv",
              "scan_result.json", "summary.json"):
        (out / f).unlink(missing_ok=True)


def run(args) -> int:
    lay = layout_mod.load(args.layout)
    if lay.start is None:
        print(f"demo: {args.layout} has no start tile", file=sys.stderr)
        return EXIT_USAGE
    bad = [t for t in args.block if not lay.is_free(*t)]
    if bad:
        print(f"demo: --block {bad[0]}: not a free tile of {args.layout}", file=sys.stderr)
        return EXIT_USAGE
    out = args.out
    _clean(out)
    if args.scanners > 1 and args.scripted:
        print("demo: --scripted drives one scanner; --scanners must be 1", file=sys.stderr)
        return EXIT_USAGE
    iso = os.environ.get("MROBOT_ISOLATION", "none")
    what = "scripted serpentine" if args.scripted else "autonomous scan"
    print(f"demo-rmmt: {what} of {lay.name} ({len(lay.free_tiles())} free tiles, "
          f"{lay.room_area_sqft:.0f} sq ft), time x{args.time_scale:g}, isolation={iso}, "
          f"obstacles {[layout_mod.tile_name(*t) for t in args.block] or 'none'}, output {out}",
          flush=True)
    if iso == "none":
        print("demo-rmmt: WARNING: not isolated; run it with `make demo-rmmt`", file=sys.stderr)
    if args.scanners > 1:
        return run_fleet(args, lay, out)
    stack = Stack(out, lay, args.layout, lay.start, scale=args.time_scale, seed=args.seed,
                  time_source=args.time_source,
                  sim_args=["--open-sensors", args.open_sensors, "--garble", args.garble],
                  daq_args=["--settle", args.settle, "--trigger", args.trigger], blocked=args.block)
    t_wall = time.monotonic()
    watchers, scan = [], None
    try:
        if not args.scripted:       # the scan's start-up while time stands at 0 (bus clock)
            if args.time_source == "bus":
                stack.start_clock()
            scan = start_scan(args, stack, lay, out)
        stack.start_all()
        if not args.no_console:
            watchers = start_console(args, stack, out)
        if args.scripted:
            res = scripted(args, stack, lay)
        else:
            res = scan_result(scan, out)
    except (CommandFailed, RuntimeError) as e:
        print(f"demo-rmmt: {e}", file=sys.stderr)
        res = None
    finally:
        _stop(watchers + [scan] if scan is not None else watchers)
        codes = stack.stop_all()
    if res is None:
        broken = _sim_requirements(out)
        for text in broken:
            print(f"demo-rmmt: REQUIREMENT FAILED: {text}", file=sys.stderr, flush=True)
        return EXIT_REQUIREMENT if broken else EXIT_LINK
    res["wall_s"] = round(time.monotonic() - t_wall, 1)
    res["exit_codes"] = codes
    return finish(out, stack, lay, res, args)


def run_fleet(args, lay, out: Path) -> int:
    """K >= 2 scanners: K stacks, the fleet, the merge, maps and report of the merged dataset."""
    from sim.rmmt import demo_fleet
    t_wall, watchers, res, clock, stacks, fleet = time.monotonic(), [], None, None, [], None
    try:
        clock = demo_fleet.shared_clock(args, out)
        stacks = demo_fleet.make_stacks(args, lay, out, time.time(), clock)
        fleet = demo_fleet.start_fleet(args, stacks, lay, out)   # its start-up at time 0
        for s in stacks:
            s.start_all()
        if not args.no_console:
            watchers = start_console(args, stacks[0], out, [s.robot_id for s in stacks])
        res = demo_fleet.fleet_result(fleet, out)
    except RuntimeError as e:
        print(f"demo-rmmt: {e}", file=sys.stderr)
    finally:
        _stop(watchers + [fleet] if fleet is not None else watchers)
        codes = [s.stop_all() for s in stacks]
        if clock is not None:
            codes.append({"sim_clock": clock.stop()})
    if res is None:
        broken = [t for s in stacks for t in _sim_requirements(s.out)]
        for text in broken:
            print(f"demo-rmmt: REQUIREMENT FAILED: {text}", file=sys.stderr, flush=True)
        return EXIT_REQUIREMENT if broken else EXIT_LINK
    summary = demo_fleet.summarise(args, stacks, lay, res, out, ROBOT_LIMITS, args.trigger,
                                   MANUAL_CART_MIN, lambda s: dataset_checks(s.out, s))
    summary.update(wall_s=round(time.monotonic() - t_wall, 1), exit_codes=codes,
                   time_source=args.time_source)
    if clock is not None:
        summary["sim_clock"] = clock.summary()
    summary["timeline"] = {str(s.robot_id): timeline.breakdown(s.dataset, ROBOT_LIMITS, lay.tile_m,
                                                                s.offset_m, args.settle, args.trigger)
                           for s in stacks}
    maps_ok = True
    if not args.no_maps:
        maps_ok = _tool(["host.rmmt", "maps", str(out / "scan.sqlite"), "--layout", str(args.layout),
                         "--out", str(out / "maps")], stacks[0].env, "maps")
        maps_ok &= _tool(["host.rmmt", "report", str(out / "scan.sqlite"), "--layout",
                          str(args.layout), "--out", str(out / "report")], stacks[0].env, "report")
    broken = [t for c in summary["carts"] for t in c["requirements_broken"]]
    code = demo_fleet.report(summary, demo_fleet.verdict(summary, args), out, maps_ok)
    for rid, b in summary["timeline"].items():
        print(f"demo-rmmt: where R{rid}'s time went: " + timeline.format_breakdown(b), flush=True)
    for text in broken:
        print(f"demo-rmmt: REQUIREMENT FAILED: {text}", file=sys.stderr, flush=True)
    return EXIT_REQUIREMENT if broken else code


def _stop(watchers):
    for w in watchers:
        w.terminate()
    for w in watchers:
        try:
            w.wait(5)
        except subprocess.TimeoutExpired:
            w.kill()


def start_console(args, stack, out: Path, scanners=(0,)) -> list:
    """The console on the layout for the scanners' robots and robot 0's simulated camera;
    the console's URL lines go to stdout as it prints them (its log: OUT/console.log)."""
    env = stack.env                   # the stack's key ($MROBOT_KEY_FILE) and time scale
    log = open(out / "console.log", "w")
    con = subprocess.Popen([sys.executable, "-m", "host.console", "--port", str(args.console_port),
                            "--layout", str(args.layout),
                            *[a for r in scanners for a in ("--scanner", str(r))]], env=env, cwd=REPO,
                           stdout=subprocess.PIPE, stderr=log, text=True, preexec_fn=die_with_parent)

    def read_line():
        line = con.stdout.readline()
        if not line:
            return None
        log.write(line)
        log.flush()
        return line
    console_proc.follow_urls(read_line, "demo-rmmt", args.console_port)
    cam = subprocess.Popen([sys.executable, "-m", "sim.camera", "publish", "--robot-id", "0",
                            "--rate", "2", "--layout", str(args.layout)], env=env, cwd=REPO,
                           stdout=subprocess.DEVNULL, stderr=open(out / "camera.log", "w"),
                           preexec_fn=die_with_parent)
    return [con, cam]


def _sim_requirements(out: Path) -> list[str]:
    """What the simulator found broken (its summary at exit), when the run broke off."""
    try:
        return json.loads((out / "sim_summary.json").read_text()).get("requirements_broken", [])
    except (OSError, ValueError):
        return []


def scripted(args, stack, lay) -> dict:
    lanes = math.ceil(args.tiles / args.lane_length)
    cmds, tiles = serpentine(lay, lay.start, args.lane_length, lanes)
    clock = stack.clock("demo")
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
                  progress=progress, signer=stack.signer("demo@sim", clock))
    op.wait_status(60.0 * args.time_scale)
    t_sim0 = clock.monotonic()
    op.run(cm.C.CMD_START, argument=f"{lay.name}-demo")
    for code, fields in cmds:
        op.run(code, **fields)
    sim_s = clock.monotonic() - t_sim0
    op.run(cm.C.CMD_STOP)
    return {"mode": "scripted", "tiles_planned": len(tiles), "simulated_s": round(sim_s, 1),
            "daemon": _daemon(op.status), "operator_resumes": op.resumes, "ok": True}


def start_scan(args, stack, lay, out) -> subprocess.Popen:
    """``python -m host.rmmt scan`` as a process; on the bus clock started before the
    stack's daemons, so its start-up passes while time stands at 0."""
    argv = [sys.executable, "-m", "host.rmmt", "scan", str(args.layout), "--robot-id", "0",
            "--name", f"{lay.name}-auto", "--json", str(out / "scan_result.json"),
            "--ready-timeout", str(60.0 * args.time_scale),
            # a 415-tile scan on a shared machine meets a few late-state errors; each is resumed
            "--retry-errors", "20"]
    return subprocess.Popen(argv, env=stack.env, cwd=REPO, stdout=subprocess.PIPE,
                            preexec_fn=die_with_parent, stderr=open(out / "scan.log", "w"), text=True)


def scan_result(proc, out) -> dict:
    """What the scan process printed (forwarded) and wrote, once it has exited."""
    for line in proc.stdout:
        if line.startswith("scan: "):
            print(f"demo-rmmt: {line[6:].rstrip()}", flush=True)
    proc.wait()
    try:
        res = json.loads((out / "scan_result.json").read_text())
    except (OSError, ValueError):
        raise RuntimeError(f"the autonomous scan exited {proc.returncode} without a result; "
                           f"see {out / 'scan.log'}") from None
    if not res["ok"]:
        raise RuntimeError(f"the autonomous scan failed: {res['error']}; see {out / 'scan.log'}")
    return {"mode": "autonomous", **{k: res[k] for k in (
        "targets", "acquired", "skipped_names", "obstacle_names", "replans", "moves", "turns",
        "moves_through", "commands", "resends", "resumes", "simulated_s")},
        "plan": res["plan"], "executed": res.get("executed", []), "ok": True}


def _daemon(st) -> dict:
    if st is None:
        return {}
    return {"box_retries": st.box_retries, "box_replies_bad": st.box_replies_bad,
            "errors": st.errors, "obstacles": st.obstacles}


def dataset_checks(out: Path, stack) -> dict:
    """What the dataset and the simulator's report say, independently of the operator."""
    db = sqlite3.connect(stack.dataset)
    reg = db.execute("SELECT box_scan, tile_x, tile_y, heading_deg, utime FROM samples "
                     "ORDER BY id").fetchall()
    reports = {r["scan"]: r for r in map(json.loads, (out / "sim_report.jsonl").read_text().splitlines())}
    agree = sum(1 for s in reg if s[0] in reports and tuple(reports[s[0]]["tmapr_tile"]) == (s[1], s[2])
                and reports[s[0]]["tmapr_heading_deg"] == s[3])
    truth = sum(1 for s in reg if s[0] in reports and reports[s[0]]["true_tile"] == [s[1], s[2]])
    sim = json.loads((out / "sim_summary.json").read_text())
    dataset_mismatches = int(db.execute(
        "SELECT COUNT(*) FROM samples WHERE counts_left != generated_left "
        "OR counts_right != generated_right").fetchone()[0])
    lane, turn = lane_intervals([(u / 1e6, (x, y, h)) for _, x, y, h, u in reg])
    return {
        "samples": len(reg), "distinct_tiles": len({(s[1], s[2]) for s in reg}),
        "box_tile_agrees": agree, "true_tile_agrees": truth,
        "sim_s_per_tile_along_lanes": round(statistics.median(lane), 2) if lane else None,
        "invalid_readings": int(db.execute("SELECT COUNT(*) FROM readings WHERE status != 'ok'").fetchone()[0]),
        "phase_error_max_deg": max(sim["decoder"]["left"]["max_phase_error_deg"],
                                   sim["decoder"]["right"]["max_phase_error_deg"]),
        "illegal_transitions": sim["decoder"]["left"]["illegal"] + sim["decoder"]["right"]["illegal"],
        "board_underruns": sim["underruns"], "box_replies_garbled": sim["garbled"],
        "count_mismatches": len(sim.get("count_mismatches", [])) + dataset_mismatches,
        "integrity": db.execute("PRAGMA integrity_check").fetchone()[0],
        "requirements_broken": failures(sim, dataset_mismatches),
    }


def _tool(argv, env, what) -> bool:
    res = subprocess.run([sys.executable, "-m", *argv], env=env, cwd=REPO, capture_output=True,
                         text=True)
    for line in (res.stdout.strip().splitlines() or res.stderr.strip().splitlines())[-2:]:
        print(f"demo-rmmt: {what}: {line}", flush=True)
    return res.returncode == 0


def finish(out, stack, lay, res, args) -> int:
    env = stack.env
    _tool(["onboard.rmmt_daq", "export", str(stack.dataset), "--csv", str(out / "scan.csv")], env,
          "export")
    checks = dataset_checks(out, stack)
    summary = {"layout": lay.name, "room_sqft": round(lay.room_area_sqft), **res, **checks}
    dead = [int(v) for v in args.open_sensors.split(",") if v.strip().isdigit()]
    summary["map_error"] = maperror.summary(stack.dataset, lay, seed=args.seed, open_sensors=dead)
    summary["timeline"] = timeline.breakdown(stack.dataset, ROBOT_LIMITS, lay.tile_m, stack.offset_m,
                                             args.settle, args.trigger)
    summary.pop("executed", None)
    if res["mode"] == "autonomous":
        floor = path_floor_s(res["executed"], ROBOT_LIMITS, lay.tile_m, stack.offset_m,
                             args.settle, args.trigger)
        sim_min = res["simulated_s"] / 60
        summary.update(
            simulated_min=round(sim_min, 1), floor_min=round(floor["total_s"] / 60, 1),
            ratio_to_floor=round(res["simulated_s"] / floor["total_s"], 3), floor=floor,
            manual_cart_min=MANUAL_CART_MIN,
            manual_cart_min_for_this_room=round(MANUAL_CART_MIN * lay.room_area_sqft / 2000.0, 1))
    else:
        one = args.settle + args.trigger + move_floor_s(lay.tile_m, ROBOT_LIMITS["accel"],
                                                  ROBOT_LIMITS["decel"], ROBOT_LIMITS["vmax"])
        summary.update(floor_s_per_tile=round(one, 2), ratio_to_floor=round(
            checks["sim_s_per_tile_along_lanes"] / one, 3) if checks["sim_s_per_tile_along_lanes"] else None)
    maps_ok = True
    if not args.no_maps:
        maps_ok = _tool(["host.rmmt", "maps", str(stack.dataset), "--layout", str(args.layout),
                         "--out", str(out / "maps")], env, "maps")
        maps_ok &= _tool(["host.rmmt", "report", str(stack.dataset), "--layout", str(args.layout),
                          "--out", str(out / "report")], env, "report")
    want = res.get("acquired", res.get("tiles_planned"))
    broken = checks["requirements_broken"]
    good = (checks["samples"] == want and checks["distinct_tiles"] == want
            and checks["box_tile_agrees"] == checks["samples"] and checks["illegal_transitions"] == 0
            and checks["integrity"] == "ok" and maps_ok
            and (not res.get("skipped_names") or bool(args.block))) and not broken
    summary["ok"] = good
    (out / "summary.json").write_text(json.dumps(summary, indent=2))
    print(json.dumps(summary, indent=2))
    if res["mode"] == "autonomous":
        print(f"demo-rmmt: {checks['samples']} tiles in {summary['simulated_min']} simulated min "
              f"({summary['wall_s']:.0f} s wall): floor {summary['floor_min']} min "
              f"(x{summary['ratio_to_floor']}); the manual cart of the thesis: about "
              f"{MANUAL_CART_MIN:g} min for 2000 sq ft", flush=True)
    me = summary["map_error"]
    print(f"demo-rmmt: map error at {me['estimated']['vs_air']['tiles']} rack inlets against the "
          f"simulated air: RMS {me['estimated']['vs_air']['rms_c']} C, worst "
          f"{me['estimated']['vs_air']['worst_c']} C (raw readings: RMS {me['raw']['vs_air']['rms_c']} C, "
          f"worst {me['raw']['vs_air']['worst_c']} C)", flush=True)
    print("demo-rmmt: where the time went: " + timeline.format_breakdown(summary["timeline"]), flush=True)
    for text in broken:
        print(f"demo-rmmt: REQUIREMENT FAILED: {text}", file=sys.stderr, flush=True)
    print(f"demo-rmmt: {'OK' if good else 'PROBLEMS'}: dataset {stack.dataset}, CSV {out / 'scan.csv'}"
          + ("" if args.no_maps else f", maps {out / 'maps'}, report {out / 'report'}"))
    if broken:
        return EXIT_REQUIREMENT
    return EXIT_OK if good else EXIT_LINK


def main(argv=None) -> int:
    return run(build_parser().parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
