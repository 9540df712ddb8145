"""Batch deployment experiments (Ch. 4.2.5, 4.3.1, 4.4).

Usage::

    python -m host.planner.experiment --law 4.7 --neighbourhood gabriel --order 2 \\
        --avoidance slowdown --robot holonomic --trials 12 --robots 50 --steps 2000 \\
        --seed 1 --json out.json [--trajectories out.npz] [--csv out.csv] [--plots DIR]

Trials are split over ``--jobs`` worker processes (default: all cores); inside
a worker its trials are stepped together (vectorised). The seed of trial t is
``(seed, t)`` for numpy's ``default_rng``; the calibration trial of the energy
weight w_a (Ch. 4.4.3) uses ``(seed, 1_000_000)``. Progress goes to stderr.
"""
from __future__ import annotations

import argparse
import csv
import json
import multiprocessing as mp
import os
import sys
import time

import numpy as np

from mrobot_common import cliargs

from . import cli_common, metrics
from .params import (AVOIDANCE, LAWS, MODELS, NEIGHBOURHOODS, ROBOT_KINDS, START_SIDE, Params,
                     model, preset)
from .jsonsafe import clean
from .placement import hex_pack, place
from .sim import run_batch

CALIB_TRIAL = 1_000_000


def placements(n, radius, side, seed, trials, start="random", min_gap=0.0, max_gap=None):
    out = []
    for t in trials:
        rng = np.random.default_rng([seed, t])
        if start == "hex":
            out.append(hex_pack(n, radius, gap=max(min_gap, 0.01), rng=rng))
        else:
            out.append(place(n, radius, side, rng, min_gap=min_gap, max_gap=max_gap))
    return out


def _worker(job):
    p, trials, cfg = job
    pl = placements(cfg["robots"], cfg["radius"], cfg["side"], cfg["seed"], trials,
                    cfg["start"], cfg.get("min_gap", 0.0))
    x0 = np.array([q.x for q in pl])
    y0 = np.array([q.y for q in pl])
    th0 = np.array([q.theta for q in pl])
    prog = None
    if cfg.get("progress"):
        def prog(msg, _t=trials):
            print(f"[{cfg.get('label', '')} trials {_t[0]}..{_t[-1]}] {msg}", file=sys.stderr,
                  flush=True)
    res = run_batch(p, x0, y0, th0, cfg["radius"], cfg["mass"], cfg["inertia"], cfg["steps"],
                    record=True, progress=prog)
    return trials, [q.side_m for q in pl], res


def trial_metrics(res, t, p: Params, w_a: float):
    x, y, th = res.x[t], res.y[t], res.theta[t]
    per = res.contacts[t]
    step, eq = metrics.settling_step(res.avg_dist[t])
    El, Ea = metrics.energy(x, y, th)
    last = np.flatnonzero(per)
    return {
        "max_simultaneous_collisions": int(per.max()),
        "contact_events": int(res.contact_events[t]),
        "closest_gap_m": float(np.min(res.min_gap[t])),
        "collisions_disappear_step": int(last[-1] + 1) if len(last) else 0,
        "t0_counted": True,
        "settling_step": step,
        "settling_time_s": None if step is None else step * p.dt,
        "equilibrium_mean_distance_m": eq,
        "final_mean_distance_m": float(res.avg_dist[t, -1]),
        "E_l": El, "E_a": Ea, "energy": metrics.total_energy(El, Ea, w_a),
        "coverage_area_m2": metrics.coverage_area(res.final_x[t], res.final_y[t]),
        "components_final": metrics.connectivity(res.final_x[t], res.final_y[t], p.comm_range),
        "max_alerted": int(res.alerted[t].max()),
        "held_final": int(res.x.shape[2] - res.released[t, -1]),
    }


def summarise(per_trial):
    out = {}
    keys = per_trial[0].keys() if per_trial else []
    for k in keys:
        vals = [r[k] for r in per_trial]
        if all(isinstance(v, bool) for v in vals):
            continue
        num = [v for v in vals if isinstance(v, (int, float)) and v is not None]
        if not num:
            out[k] = {"mean": None, "unsettled_trials": len(vals)}
            continue
        arr = np.asarray(num, dtype=float)
        out[k] = {"mean": float(np.mean(arr)), "min": float(np.min(arr)),
                  "max": float(np.max(arr)), "n": len(num)}
        if len(num) < len(vals):
            out[k]["missing"] = len(vals) - len(num)
    return out


def run_experiment(p: Params, trials=12, robots=50, steps=2000, seed=1, model_name="p3dx",
                   side=None, start="random", jobs=None, progress=True, w_a=None,
                   calibrate=True, label=""):
    """Run one configuration; returns (report dict, merged BatchResult parts)."""
    m = model(model_name)
    side = START_SIDE["ch4.3.1"] if side is None else side
    ids = list(range(trials))
    if calibrate and w_a is None:
        ids.append(CALIB_TRIAL)
    jobs = max(1, min(jobs or os.cpu_count() or 1, len(ids)))
    chunks = [c.tolist() for c in np.array_split(np.array(ids), jobs) if len(c)]
    cfg = dict(robots=robots, radius=m.radius_m, mass=m.mass_kg, inertia=m.inertia_kgm2,
               side=side, seed=seed, steps=steps, start=start, progress=progress, label=label)
    t0 = time.perf_counter()
    jobs_list = [(p, c, cfg) for c in chunks]
    if len(chunks) == 1:
        parts = [_worker(jobs_list[0])]
    else:
        ctx = mp.get_context("fork")
        with ctx.Pool(len(chunks)) as pool:
            parts = pool.map(_worker, jobs_list)
    wall = time.perf_counter() - t0
    rows, arrays = {}, {}
    calib = None
    # calibration weight first
    for tr, sd, res in parts:
        for j, t in enumerate(tr):
            if t == CALIB_TRIAL:
                El, Ea = metrics.energy(res.x[j], res.y[j], res.theta[j])
                calib = {"seed": [seed, CALIB_TRIAL], "E_l": El, "E_a": Ea,
                         "w_a": metrics.weight_from_calibration(El, Ea)}
    wa = w_a if w_a is not None else (calib["w_a"] if calib else 1.0)
    for tr, sd, res in parts:
        for j, t in enumerate(tr):
            if t == CALIB_TRIAL:
                continue
            rows[t] = trial_metrics(res, j, p, wa)
            rows[t].update(trial=t, seed=[seed, t], start_side_m=sd[j])
            arrays[t] = (res.x[j], res.y[j], res.theta[j], res.avg_dist[j], res.depth_final[j],
                         res.contacts[j])
    per_trial = [rows[t] for t in range(trials)]
    report = {
        "config": {"law": p.law, "neighbourhood": p.neighbourhood, "order": p.order,
                   "avoidance": p.avoidance, "robot": p.robot, "trials": trials,
                   "robots": robots, "steps": steps, "seed": seed, "model": m.name,
                   "requested_side_m": side, "start": start},
        "params": p.as_dict(),
        "seeds": [[seed, t] for t in range(trials)],
        "w_a": wa, "w_a_calibration": calib,
        "per_trial": per_trial,
        "summary": summarise(per_trial),
        "wall_time_s": wall, "jobs": len(chunks),
    }
    return report, arrays, m


#: refuse runs whose recorded trajectories (x, y, theta) would exceed this
MAX_RECORD_BYTES = 2 * 1024 ** 3


def build_parser():
    ap = argparse.ArgumentParser(prog="python -m host.planner.experiment",
                                 description="Batch deployment experiments of dissertation Ch. 4.",
                                 epilog="exit codes: 0 done, 1 I/O error writing an output, "
                                        "2 usage or parameter error")
    ap.add_argument("--preset", default="ch4.3.1", choices=["ch4.2.5", "ch4.3.1", "ch4.3.3"],
                    help="thesis parameter family (default %(default)s)")
    ap.add_argument("--law", choices=LAWS, default="4.7")
    ap.add_argument("--neighbourhood", choices=NEIGHBOURHOODS, default="gabriel")
    ap.add_argument("--order", type=cliargs.positive_float, default=2.0,
                    help="exponent c = c_a = c_r (default %(default)s)")
    ap.add_argument("--avoidance", choices=AVOIDANCE, default="none")
    ap.add_argument("--robot", choices=ROBOT_KINDS, default="holonomic")
    ap.add_argument("--no-guard", action="store_true",
                    help="thesis collision avoidance only (no braking guard)")
    ap.add_argument("--weights", choices=["unit", "uniform"], default=None)
    ap.add_argument("--trials", type=cliargs.int_range(1, 10000), default=12)
    ap.add_argument("--robots", type=cliargs.int_range(1, 10000), default=50)
    ap.add_argument("--steps", type=cliargs.int_range(1, 10**6), default=2000)
    ap.add_argument("--seed", type=cli_common.seed, default=1)
    ap.add_argument("--model", type=cli_common.model_name, default="p3dx",
                    help=f"robot model ({', '.join(MODELS)}; default %(default)s)")
    ap.add_argument("--side", type=cliargs.positive_float, default=None,
                    help="start square side in m (default: the preset's; grown if infeasible)")
    ap.add_argument("--start", choices=["random", "hex"], default="random",
                    help="random = rejection sampling (Ch. 4.2.2); hex = densest packing")
    ap.add_argument("--desired-distance", type=cliargs.positive_float, default=None,
                    help="a_ij in m (default: the preset's)")
    ap.add_argument("--alert-distance", type=cliargs.nonneg_float, default=None,
                    help="CA I alert distance in m (default: the preset's)")
    ap.add_argument("--w-a", type=cliargs.nonneg_float, default=None,
                    help="energy weight w_a of (4.20) (default: calibrated per strategy)")
    ap.add_argument("--jobs", type=cli_common.jobs, default=None,
                    help="worker processes (default: all cores)")
    ap.add_argument("--json", metavar="OUT.json", help="write the report here")
    ap.add_argument("--trajectories", metavar="OUT.npz")
    ap.add_argument("--csv", metavar="OUT.csv", help="per-trial metrics")
    ap.add_argument("--plots", metavar="DIR", help="write PNG figures here")
    ap.add_argument("--quiet", action="store_true", help="no progress on stderr")
    return ap


def params_from_args(a) -> Params:
    kw = dict(law=a.law, neighbourhood=a.neighbourhood, order=a.order, avoidance=a.avoidance,
              robot=a.robot, guard=not a.no_guard)
    if a.weights:
        kw["weights"] = a.weights
    if a.desired_distance is not None:
        kw["desired_distance_m"] = a.desired_distance
    if a.alert_distance is not None:
        kw["alert_distance_m"] = a.alert_distance
    return preset(a.preset, **kw)


def main(argv=None) -> int:
    ap = build_parser()
    a = ap.parse_args(argv)
    try:
        p = params_from_args(a)
    except ValueError as e:
        ap.error(str(e))
    # every output is checked before the run, not after it
    cli_common.check_outputs(ap, files=[("--json", a.json), ("--trajectories", a.trajectories),
                                        ("--csv", a.csv)], dirs=[("--plots", a.plots)])
    need = 3 * 8 * (a.trials + 1) * (a.steps + 1) * a.robots
    if need > MAX_RECORD_BYTES:
        ap.error(f"--trials {a.trials} x --steps {a.steps} x --robots {a.robots} would record "
                 f"{need / 1024 ** 3:.1f} GiB of trajectories (limit "
                 f"{MAX_RECORD_BYTES / 1024 ** 3:.0f} GiB)")
    side = a.side if a.side is not None else START_SIDE[a.preset]
    report, arrays, m = run_experiment(p, a.trials, a.robots, a.steps, a.seed, a.model, side,
                                       a.start, a.jobs, progress=not a.quiet, w_a=a.w_a)
    s = report["summary"]
    print(f"law {p.law} {p.neighbourhood} c={p.order:g} avoidance {p.avoidance} {p.robot}: "
          f"max collisions {s['max_simultaneous_collisions']['max']:.0f}, "
          f"settling {s['settling_step'].get('mean')} steps, "
          f"energy {s['energy']['mean']:.3f} (w_a {report['w_a']:.4g}), "
          f"wall {report['wall_time_s']:.1f} s", file=sys.stderr)
    try:
        write_outputs(a, p, report, arrays, m)
    except OSError as e:
        print(f"error: writing the results: {e}", file=sys.stderr)
        return 1
    return 0


def write_outputs(a, p, report, arrays, m):
    if a.json:
        with open(a.json, "w") as f:
            json.dump(clean(report), f, indent=1, allow_nan=False)
    if a.csv:
        write_csv(a.csv, report["per_trial"])
    if a.trajectories:
        T = a.trials
        np.savez_compressed(a.trajectories,
                            x=np.stack([arrays[t][0] for t in range(T)]),
                            y=np.stack([arrays[t][1] for t in range(T)]),
                            theta=np.stack([arrays[t][2] for t in range(T)]),
                            avg_dist=np.stack([arrays[t][3] for t in range(T)]),
                            radius=np.full(a.robots, m.radius_m), dt=p.dt,
                            seeds=np.array(report["seeds"]))
    if a.plots:
        from . import plots
        os.makedirs(a.plots, exist_ok=True)
        tag = f"law{p.law}_{p.neighbourhood}_c{p.order:g}_{p.avoidance}_{p.robot}"
        plots.final_configuration(os.path.join(a.plots, f"{tag}_final.png"),
                                  arrays[0][0][-1], arrays[0][1][-1], m.radius_m,
                                  depth=arrays[0][4] if p.avoidance == "layered" else None,
                                  title=tag)
        plots.average_distance(os.path.join(a.plots, f"{tag}_avgdist.png"),
                               np.stack([arrays[t][3] for t in range(a.trials)]), p.dt,
                               p.a, title=tag)


def write_csv(path, rows):
    keys = [k for k in rows[0] if k not in ("seed",)]
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(keys + ["seed"])
        for r in rows:
            w.writerow([r[k] for k in keys] + [" ".join(map(str, r["seed"]))])


if __name__ == "__main__":
    sys.exit(main())
