"""Planner benchmark: one full control step (law + Gabriel neighbourhood +
collision avoidance I/II + braking guard + integration) for N = 50, 500, 5000
robots, beside the straightforward dense O(N^2) reference (distance matrices,
dense forces and approach test; "dense range" uses the range neighbourhood,
"dense Gabriel" the brute-force witness search, O(N^3)) measured in the same
run; and the 12-trial, 50-robot, 2000-step batch of one configuration.

    python -m bench.bench_planner [--quick] [--json OUT.json]

The planner step is the native kernel (host/planner/native.py); it picks the
all-pairs candidate search up to native.DENSE_MAX robots and the grid above. Both
kernel paths and the numpy reference path of the planner are timed at every N, and
the two kernel paths are checked to give the same edges. Timings are the best of
several alternating rounds (the machine is shared). The dense Gabriel reference is
timed on a subset of rows at N = 5000 and scaled to all N rows ("estimated").
Goals: <= 0.25 ms per step at N = 50, <= 2.5 ms at 500, <= 25 ms at 5000; batch <= 10 s.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time

import numpy as np

from host.planner import laws, native
from host.planner.controller import control, step_accelerations
from host.planner.dynamics import State, integrate
from host.planner.experiment import run_experiment
from host.planner.params import P3DX, Params

GOALS_S = {50: 0.25e-3, 500: 2.5e-3, 5000: 25e-3}


def team(n, seed=0, spacing=2.0):
    """A jittered lattice of n robots (a mid-deployment configuration)."""
    rng = np.random.default_rng(seed)
    m = int(math.ceil(math.sqrt(n)))
    g = np.array([(i % m, i // m) for i in range(n)], dtype=float) * spacing
    g += rng.uniform(-0.4, 0.4, g.shape) * spacing
    st = State.at_rest(g[:, 0], g[:, 1], rng.uniform(-math.pi, math.pi, n))
    st.vx[:] = rng.uniform(-0.2, 0.2, n)
    st.vy[:] = rng.uniform(-0.2, 0.2, n)
    return st


def numpy_step(st, p, r, m, inertia, released):
    c = control(st, p, r, released=released, depth_needed=False, path="numpy")
    ax, ay, al, at = step_accelerations(st, c, m, inertia, p, path="numpy")
    integrate(st, ax, ay, al, at, p)
    return c.released


def reference_gabriel(x, y, rows=None):
    """Brute force: j is a Gabriel neighbour of i iff no k has d_ik^2 + d_jk^2 <= d_ij^2."""
    n = len(x)
    d2 = (x[:, None] - x[None, :]) ** 2 + (y[:, None] - y[None, :]) ** 2
    rows = range(n) if rows is None else rows
    out = np.zeros((n, n), dtype=bool)
    for i in rows:
        s = d2[i][None, :] + d2                  # s[j, k] = d_ik^2 + d_jk^2
        np.fill_diagonal(s, np.inf)
        s[:, i] = np.inf
        out[i] = ~(s <= d2[i][:, None]).any(axis=1)
        out[i, i] = False
    return out


def reference_step(st, p, r, m, inertia, rows=None, kind="gabriel"):
    x, y = st.x, st.y
    n = len(x)
    dx = x[:, None] - x[None, :]
    dy = y[:, None] - y[None, :]
    d = np.hypot(dx, dy)
    if kind == "gabriel":
        G = reference_gabriel(x, y, rows) & (d < p.comm_range)
    else:
        G = (d < p.comm_range) & ~np.eye(n, dtype=bool)
    mag = np.where(G, laws.power_law(d, p.a, p.k, p.order), 0.0) / np.where(d > 0, d, 1)
    fx = (mag * dx).sum(axis=1)
    fy = (mag * dy).sum(axis=1)
    deg = np.maximum(G.sum(axis=1), 1)
    cx = (G * x[None, :]).sum(axis=1) / deg
    cy = (G * y[None, :]).sum(axis=1) / deg
    ft = p.chi * laws.wrap(np.arctan2(cy - y, cx - x) - st.th)
    rv = (st.vx[None, :] - st.vx[:, None]) * (-dx) + (st.vy[None, :] - st.vy[:, None]) * (-dy)
    near = (d < p.alert_distance_m) & ~np.eye(n, dtype=bool)
    alert = (near & (rv < 0)).any(axis=1)
    fx = fx - np.where(alert, p.k_c * st.vx, 0)
    fy = fy - np.where(alert, p.k_c * st.vy, 0)
    ax, ay = fx / m - p.damping * st.vx / m, fy / m - p.damping * st.vy / m
    nrm = np.hypot(ax, ay)
    s = np.where(nrm > p.a_max, p.a_max / np.maximum(nrm, 1e-12), 1)
    st.vx += ax * s * p.dt
    st.vy += ay * s * p.dt
    st.x += st.vx * p.dt
    st.y += st.vy * p.dt
    st.om += np.clip(ft / inertia, -p.alpha_max, p.alpha_max) * p.dt
    return ft


def _models(n):
    return np.full(n, 0.3), np.full(n, 12.0), np.full(n, P3DX.inertia_kgm2)


def make_native(n, p, dense_max):
    st = team(n)
    r, m, inertia = _models(n)
    s = native.Stepper(st.x, st.y, st.th, st.vx, st.vy, st.om, r, m, inertia, p,
                       dense_max=dense_max)
    s.step()                                          # warm-up (and first layer depths)
    return s


def timer_native(n, p, dense_max):
    s = make_native(n, p, dense_max)

    def run(steps):
        t = time.perf_counter()
        for _ in range(steps):
            s.step()
        return (time.perf_counter() - t) / steps
    return run


def timer_numpy(n, p):
    st = team(n)
    r, m, inertia = _models(n)
    box = [numpy_step(st, p, r, m, inertia, None)]

    def run(steps):
        t = time.perf_counter()
        for _ in range(steps):
            box[0] = numpy_step(st, p, r, m, inertia, box[0])
        return (time.perf_counter() - t) / steps
    return run


def timer_reference(n, p, row_limit=None, kind="gabriel"):
    st = team(n)
    r, m, inertia = _models(n)
    rows = None if row_limit is None or row_limit >= n else range(row_limit)

    def run(steps):
        t = time.perf_counter()
        for _ in range(steps):
            reference_step(st, p, r, m, inertia, rows, kind)
        per = (time.perf_counter() - t) / steps
        # the Gabriel rows dominate; scale the measured time to all n rows
        return per * n / row_limit if rows is not None else per
    return run


def best_of(timers: dict, steps: dict, rounds: int) -> dict:
    """Alternating rounds; the best round of each candidate."""
    best = {k: math.inf for k in timers}
    for _ in range(rounds):
        for k, run in timers.items():
            best[k] = min(best[k], run(steps[k]))
    return best


def same_edges(n, p):
    a = make_native(n, p, 1 << 62)
    b = make_native(n, p, 0)
    ea, eb = a.edges, b.edges
    return (set(zip(ea[0].tolist(), ea[1].tolist())) == set(zip(eb[0].tolist(), eb[1].tolist()))
            and np.allclose(a.x, b.x, rtol=0, atol=1e-12))


def verdict(value, goal):
    return "PASS" if value <= goal else "FAIL"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m bench.bench_planner", description=__doc__)
    ap.add_argument("--quick", action="store_true", help="fewer steps, smaller batch")
    ap.add_argument("--json", metavar="OUT.json")
    a = ap.parse_args(argv)
    if not native.available():
        print("native kernel unavailable (no C compiler?): the planner step is the numpy path")
    p = Params(law="4.7", avoidance="layered", robot="holonomic")
    out = {"step": [], "batch": None, "dense_max": native.DENSE_MAX}
    print("full control step: law (4.7) + Gabriel + CA I + CA II layers + guard + integration,")
    print("jittered lattice team (2 m spacing, a = 3 m); best of alternating rounds, ms per step")
    print("baseline: dense O(N^2) numpy step (distance matrices) with the range neighbourhood;")
    print("'dense Gabriel' is the same with the brute-force O(N^3) Gabriel witness search")
    print(f"planner = native kernel, all-pairs search up to N = {native.DENSE_MAX}, grid above")
    hdr = (f"{'N':>5s} {'planner':>8s} {'(path)':>9s} {'kernel dense':>12s} {'kernel grid':>11s} "
           f"{'numpy path':>10s} {'dense range':>11s} {'x':>6s} {'dense Gabriel':>13s} {'x':>7s}"
           f"  goal")
    print(hdr)
    rounds = 3 if a.quick else 5
    failed = False
    for n in (50, 500, 5000):
        q = a.quick
        timers = {"dense": timer_native(n, p, 1 << 62), "grid": timer_native(n, p, 0),
                  "numpy": timer_numpy(n, p), "ref_range": timer_reference(n, p, None, "range"),
                  "ref_gabriel": timer_reference(n, p, (10 if q else 25) if n == 5000 else None)}
        steps = {50: dict(dense=400 if q else 2000, grid=400 if q else 2000, numpy=50 if q else 200,
                          ref_range=100 if q else 400, ref_gabriel=10 if q else 40),
                 500: dict(dense=20 if q else 100, grid=20 if q else 100, numpy=5 if q else 20,
                           ref_range=2 if q else 5, ref_gabriel=1),
                 5000: dict(dense=1, grid=3 if q else 10, numpy=1 if q else 3, ref_range=1,
                            ref_gabriel=1)}[n]
        if n == 5000:
            rounds_n = 2 if q else 3
        else:
            rounds_n = rounds
        best = best_of(timers, steps, rounds_n)
        path = "dense" if n <= native.DENSE_MAX else "grid"
        f = best[path]
        goal = GOALS_S[n]
        ok = verdict(f, goal)
        failed |= ok == "FAIL"
        same = same_edges(n, p)
        est = " (est.)" if n == 5000 else ""
        print(f"{n:5d} {f * 1e3:8.3f} {path:>9s} {best['dense'] * 1e3:12.3f} "
              f"{best['grid'] * 1e3:11.3f} {best['numpy'] * 1e3:10.3f} "
              f"{best['ref_range'] * 1e3:11.2f} {best['ref_range'] / f:6.1f} "
              f"{best['ref_gabriel'] * 1e3:13.1f} {best['ref_gabriel'] / f:7.0f}{est}  "
              f"<= {goal * 1e3:g} ms: {ok}; dense/grid same edges: {'yes' if same else 'NO'}")
        failed |= not same
        out["step"].append({"n": n, "planner_s": f, "path": path, "kernel_dense_s": best["dense"],
                            "kernel_grid_s": best["grid"], "numpy_path_s": best["numpy"],
                            "dense_range_s": best["ref_range"],
                            "dense_gabriel_s": best["ref_gabriel"],
                            "dense_gabriel_estimated": n == 5000, "goal_s": goal, "verdict": ok,
                            "same_edges": bool(same)})
    trials, steps = (4, 500) if a.quick else (12, 2000)
    jobs = os.cpu_count() or 1
    pb = Params(law="4.7", avoidance="slowdown", robot="holonomic")
    t = time.perf_counter()
    rep, _, _ = run_experiment(pb, trials=trials, robots=50, steps=steps, seed=1, jobs=jobs,
                               progress=False, w_a=1.0, calibrate=False)
    wall = time.perf_counter() - t
    print(f"batch: {trials} trials x 50 robots x {steps} steps, law 4.7 + slowdown, "
          f"{jobs} processes: {wall:.2f} s (goal <= 10 s for 12 x 2000: "
          f"{'quick run' if a.quick else verdict(wall, 10.0)})")
    out["batch"] = {"trials": trials, "steps": steps, "jobs": jobs, "wall_s": wall}
    if a.json:
        with open(a.json, "w") as fh:
            json.dump(out, fh, indent=1)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
