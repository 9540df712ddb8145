"""Map error against settle time: the study behind the acquisition daemon's default
``--settle`` (thesis: 3 s with sensors of tau about 2.6 s).

The in-process rig (sim/rmmt/rig.py: the real daemons and simulators on simulated
time) scans two lanes of layouts/southbury.layout's first cold aisle (46 tiles, 24 of
them rack inlets, entering the aisle from the open floor) once per settle time. For
each: the time per tile, and the map's error at the rack inlets against the
simulator's true field (sim.rmmt.maperror: RMS and worst over tiles and levels),
with the settled values estimated from the sensors' first-order response
(host.rmmt.settle) and with the raw readings, against the air and against what
settled sensors read (air + each sensor's bias: the part the settle time changes).
The baseline is the thesis's 3 s with raw readings, in the same run.

    python -m bench.bench_settle [--settles 0.5,1,1.5,2,3,5] [--json OUT.json]
"""
from __future__ import annotations

import argparse
import json
import sqlite3
import statistics
import sys
import tempfile
import time


def one(settle_s: float) -> dict:
    from onboard.rmmt_daq.scanner import ScanSettings
    from sim.rmmt import maperror
    from sim.rmmt.rig import C, Rig
    from sim.rmmt.script import serpentine
    with tempfile.TemporaryDirectory() as tmp:
        r = Rig(tmp, layout="southbury.layout", start=(1, 17, 0),
                scan=ScanSettings(settle_s=settle_s, premature_below_s=0.0))
        try:
            r.wait_ready()
            cmds, tiles = serpentine(r.layout, r.start, 23, 2)
            r.do(C.CMD_START, argument="settle", timeout=5)
            t_sim, t_wall = r.clock.monotonic(), time.perf_counter()
            for code, fields in cmds:
                r.do(code, **fields)
            sim_s, wall = r.clock.monotonic() - t_sim, time.perf_counter() - t_wall
            db = sqlite3.connect(r.dataset_path)
            settles = [s for (s,) in db.execute("SELECT settle_s FROM samples")]
            db.close()
            b = maperror.sim_bias(0)
            out = {"settle_s": settle_s, "settle_measured_s": round(statistics.median(settles), 2),
                   "tiles": len(tiles), "s_per_tile": round(sim_s / len(tiles), 2),
                   "wall_s": round(wall, 1)}
            for name, est in (("estimated", True), ("raw", False)):
                air = maperror.map_error(r.dataset_path, r.layout, estimate=est)
                st = maperror.map_error(r.dataset_path, r.layout, bias=b, estimate=est)
                out[name] = {"rms_c": air["rms_c"], "worst_c": air["worst_c"],
                             "settled_rms_c": st["rms_c"], "settled_worst_c": st["worst_c"],
                             "inlets": air["tiles"]}
            return out
        finally:
            r.close()


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m bench.bench_settle", description=__doc__.splitlines()[0])
    p.add_argument("--settles", default="0.5,1,1.5,2,3,5")
    p.add_argument("--json", default=None)
    args = p.parse_args(argv)
    rows = [one(float(s)) for s in args.settles.split(",")]
    base = next((r for r in rows if r["settle_s"] == 3.0), rows[0])
    print(f"{'settle':>6s} {'meas':>5s} {'s/tile':>6s} | {'estimated: rms':>14s} {'worst':>6s} "
          f"{'lag rms':>7s} {'lag worst':>9s} | {'raw: rms':>8s} {'worst':>6s} {'lag rms':>7s} "
          f"{'lag worst':>9s}   (C, rack inlets; lag = against air + bias)")
    for r in rows:
        e, w = r["estimated"], r["raw"]
        print(f"{r['settle_s']:6.1f} {r['settle_measured_s']:5.2f} {r['s_per_tile']:6.2f} | "
              f"{e['rms_c']:14.3f} {e['worst_c']:6.2f} {e['settled_rms_c']:7.3f} {e['settled_worst_c']:9.2f} | "
              f"{w['rms_c']:8.3f} {w['worst_c']:6.2f} {w['settled_rms_c']:7.3f} {w['settled_worst_c']:9.2f}",
              flush=True)
    print(f"baseline (thesis, 3 s, raw): rms {base['raw']['rms_c']:.3f} C, worst {base['raw']['worst_c']:.2f} C, "
          f"{base['s_per_tile']:.2f} s per tile")
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"rows": rows}, f, indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(main())
