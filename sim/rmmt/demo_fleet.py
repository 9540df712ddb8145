"""``make demo-rmmt DEMO_ARGS="--scanners K"``: K scanners in one room (``sim.rmmt.demo``
with K >= 2).

K :class:`~sim.rmmt.procs.Stack` (robot ids 0 .. K-1, each its own simulators, daemons,
ptys, box, data board and dataset under OUT/r<id>/, its own ground-truth bus; one key,
one clock: the scaled wall clock with one anchor, or with ``--time-source bus`` one
``sim.clock`` master for all of them, :class:`~sim.rmmt.procs.SharedClock`), started on
the first tiles of K equal bands of the room (:func:`host.rmmt.split.fleet_starts`);
``python -m host.rmmt fleet`` runs the scan, ``python -m host.rmmt merge`` merges the K
datasets into OUT/scan.sqlite, then the maps and the report of the merged dataset. The summary gives the scan time beside its floor
(the slowest cart's: its acquisitions and executed path at the robot's limits) and the
60-minute manual cart, and the map error per level against the simulator's true field.
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

from host.rmmt.split import fleet_starts
from mrobot_common import auth
from mrobot_common.daemon import EXIT_LINK, EXIT_OK
from mrobot_common.subproc import die_with_parent
from sim.rmmt import maperror
from sim.rmmt.procs import REPO, SharedClock, Stack, truth_url
from sim.rmmt.script import path_floor_s

DEFAULT_URL = "udpm://239.255.76.67:7667?ttl=0"


def starts(lay, k) -> list[tuple]:
    ny = lay.free_array().shape[0]
    return [(c, ny - 1 - r, 90 * h) for (r, c), h in fleet_starts(lay.free_array(), k)]


STALE = ("scan.sqlite", "scan.sqlite-wal", "scan.sqlite-shm", "sim_report.jsonl", "sim_summary.json")


def shared_clock(args, out: Path) -> SharedClock | None:
    """With ``--time-source bus``: the one clock master of every stack (before them)."""
    if args.time_source != "bus":
        return None
    return SharedClock(out, args.scanners, scale=args.time_scale)


def make_stacks(args, lay, out: Path, anchor: float, clock: SharedClock | None = None) -> list[Stack]:
    for i in range(args.scanners):                    # a new scan, not the last run's datasets
        for f in STALE:
            (out / f"r{i}" / f).unlink(missing_ok=True)
    key = out / "fleet.key"
    auth.write_keyring(key, auth.Keyring(key, {1: os.urandom(auth.KEY_BYTES)}, 1))
    env = dict(os.environ, MROBOT_KEY_FILE=str(key))
    base = os.environ.get("LCM_DEFAULT_URL", DEFAULT_URL)
    # one seed for every cart: the same simulated sensors, so the map error's
    # "against settled sensors" truth (sim.rmmt.maperror.sim_bias) holds for the merge
    return [Stack(out / f"r{i}", lay, args.layout, st, scale=args.time_scale, robot_id=i,
                  seed=args.seed, env=env, anchor=anchor, truth_url=truth_url(base, i),
                  sim_args=["--open-sensors", args.open_sensors, "--garble", args.garble],
                  daq_args=["--settle", args.settle, "--trigger", args.trigger], blocked=args.block,
                  clock=clock)
            for i, st in enumerate(starts(lay, args.scanners))]


def ready_timeout_s(args) -> float:
    """How long the fleet waits for the daemons: on the bus clock 60 simulated s (time
    starts once every process has joined); on the scaled clock their start-up in wall
    time, 60 s of it, scaled."""
    return 60.0 if args.time_source == "bus" else 60.0 * args.time_scale


def start_fleet(args, stacks, lay, out: Path) -> subprocess.Popen:
    """``python -m host.rmmt fleet`` as a process, before the stacks start: on the bus
    clock its start-up passes while time stands at 0."""
    argv = [sys.executable, "-m", "host.rmmt", "fleet", str(args.layout),
            *[a for s in stacks for a in ("--robot", str(s.robot_id))],
            "--name", f"{lay.name}-auto", "--settle", str(args.settle), "--trigger", str(args.trigger),
            "--json", str(out / "scan_result.json"), "--ready-timeout", str(ready_timeout_s(args)),
            "--retry-errors", "20", *stacks[0].time_args()]
    return subprocess.Popen(argv, env=stacks[0].env, cwd=REPO, stdout=subprocess.PIPE,
                            preexec_fn=die_with_parent, stderr=open(out / "scan.log", "w"), text=True)


def fleet_result(proc, out: Path) -> dict:
    """What the fleet process printed (forwarded) and wrote, once it has exited."""
    for line in proc.stdout:
        if line.startswith("fleet: "):
            print(f"demo-rmmt: {line[7:].rstrip()}", flush=True)
    proc.wait()
    try:
        res = json.loads((out / "scan_result.json").read_text())
    except (OSError, ValueError):
        raise RuntimeError(f"the fleet exited {proc.returncode} without a result; "
                           f"see {out / 'scan.log'}") from None
    if not res["ok"]:
        raise RuntimeError(f"the fleet's scan failed: see {out / 'scan.log'}")
    return res


def summarise(args, stacks, lay, res, out: Path, limits, trigger_s, manual_min, checks_of) -> dict:
    """The fleet's summary: time, floor, per-cart checks, the merged dataset's map error."""
    merged = out / "scan.sqlite"
    r = subprocess.run([sys.executable, "-m", "host.rmmt", "merge", str(merged),
                        *[str(s.dataset) for s in stacks], "--layout", str(args.layout),
                        "--json", str(out / "merge.json")], env=stacks[0].env, cwd=REPO,
                       capture_output=True, text=True)
    print(f"demo-rmmt: {(r.stdout or r.stderr).strip()}", flush=True)
    if r.returncode != 0:
        raise RuntimeError("merging the datasets failed")
    merge = json.loads((out / "merge.json").read_text())
    carts, floors = [], []
    for s in stacks:
        one = res["scanners"][str(s.robot_id)]
        fl = path_floor_s(one["executed"], limits, lay.tile_m, s.offset_m, args.settle, trigger_s)
        floors.append(fl["total_s"])
        carts.append({"robot_id": s.robot_id, "acquired": one["acquired"], "moves": one["moves"],
                      "turns": one["turns"], "resends": one["resends"], "resumes": one["resumes"],
                      "simulated_min": round((one["simulated_s"] or 0) / 60, 1),
                      "floor_min": round(fl["total_s"] / 60, 1), **checks_of(s)})
    sim_s = res["simulated_s"]
    dead = [int(v) for v in args.open_sensors.split(",") if v.strip().isdigit()]
    return {"layout": lay.name, "room_sqft": round(lay.room_area_sqft), "mode": "fleet",
            "scanners": len(stacks), "simulated_s": sim_s, "simulated_min": round(sim_s / 60, 1),
            "floor_min": round(max(floors) / 60, 1), "ratio_to_floor": round(sim_s / max(floors), 3),
            "manual_cart_min": manual_min,
            "manual_cart_min_for_this_room": round(manual_min * lay.room_area_sqft / 2000.0, 1),
            "parts": res["parts"], "gate_waits": res["gate_waits"], "give_ways": res["detours"],
            "dead": res["dead"], "carts": carts, "merge": {k: merge[k] for k in (
                "tiles", "free_tiles", "missing_names", "duplicates", "integrity")},
            "samples": sum(c["samples"] for c in carts),
            "map_error": maperror.summary(merged, lay, seed=args.seed, open_sensors=dead)}


def verdict(summary, args) -> bool:
    m = summary["merge"]
    return (m["integrity"] == "ok" and not m["duplicates"] and not summary["dead"]
            and (not m["missing_names"] or bool(args.block))
            and all(c["box_tile_agrees"] == c["samples"] == c["true_tile_agrees"] and
                    not c["requirements_broken"] for c in summary["carts"]))


def report(summary, good, out: Path, maps_ok: bool) -> int:
    (out / "summary.json").write_text(json.dumps(summary, indent=2))
    print(json.dumps(summary, indent=2))
    print(f"demo-rmmt: {summary['scanners']} scanners, {summary['merge']['tiles']} tiles in "
          f"{summary['simulated_min']} simulated min: floor {summary['floor_min']} min "
          f"(x{summary['ratio_to_floor']}); the manual cart of the thesis: about "
          f"{summary['manual_cart_min']:g} min for 2000 sq ft", flush=True)
    me = summary["map_error"]["estimated"]["vs_air"]
    per = ", ".join(f"{lv['level_ft']:g} ft {lv['rms_c']}/{lv['worst_c']}" for lv in me["levels"])
    print(f"demo-rmmt: map error at {me['tiles']} rack inlets against the simulated air: RMS "
          f"{me['rms_c']} C, worst {me['worst_c']} C; per level RMS/worst C: {per}", flush=True)
    ok = good and maps_ok
    print(f"demo-rmmt: {'OK' if ok else 'PROBLEMS'}: merged dataset {out / 'scan.sqlite'}")
    return EXIT_OK if ok else EXIT_LINK
