"""Localiser benchmark: this solver (all-root P3P + selection + Gauss-Newton refinement,
batch mode) against OpenCV SQPnP, SQPnP + solvePnPRefineLM, AP3P and ITERATIVE on the
same synthetic views of the thesis landmark board (thesis intrinsics incl. distortion,
Gaussian pixel noise).

Reports range error (along the line of sight to the landmarks), lateral error, rotation
(axis-angle) error, wrong-root rate, time per pose, and the Cramer-Rao bound of each pose.

Goals, each printed with PASS / FAIL beside its baseline measured in the same run:
with 4 landmarks, RMS over poses of (position error / CRB) <= 1.2 (over poses with the
right root) and a wrong-root rate <= SQPnP + LM's; with 3 landmarks and a prior
150 mm / 3 deg off, <= 5 % wrong roots; the per-frame ``solve()`` (covariance and
candidates included) at most 100 us per pose and faster than OpenCV SQPnP +
solvePnPRefineLM per call, with the batch's accuracy; the batch time per pose <= OpenCV
AP3P per call; ``python -m host.localizer solve`` >= 20,000 poses/s on one core (CPU
time of the process, start-up included), beside the per-line path (json, ``solve()``,
``to_dict``) it replaced.

Team smoother (``--team`` runs only this part; the full run ends with it): the 10-robot
room of ``sim.camera.team_world`` for ``--team-minutes`` simulated minutes, one iSAM2
update per second (a node per robot, that second's board fixes and sightings, the
10 marginal covariances published).  CPU time per update (mean, p99, max, and over the
last minute) against two baselines from the same run: a batch Levenberg-Marquardt
solution of the whole graph so far plus its marginals (what a non-incremental smoother
would do every second; warm-started from the iSAM2 estimate, timed at checkpoints), and
the 10 per-robot EKFs on the same data.  Goal: p99 update <= 100 ms (10 % of the 1 s
tick: it keeps up in real time) and below the batch solution at the end.
"""
from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

from mrobot_common import cliargs
from host.localizer import cli_solve, gn_native
from host.localizer.board import THESIS_BOARD
from host.localizer.error_analysis import look_rotation
from host.localizer.intrinsics import THESIS_INTRINSICS
from host.localizer.refine import (cramer_rao, project_world, refine_lm, rotation_angle,
                                   so3_exp)
from host.localizer.solver import (DEFAULT_PRIOR_SIGMA_DEG, DEFAULT_PRIOR_SIGMA_MM, solve,
                                   solve_batch)

INTR = THESIS_INTRINSICS
K, DIST = INTR.opencv()


def make_views(n, rng, n_landmarks=4, sigma_px=0.5):
    """Random cameras 1.5-4.5 m from the board, looking roughly at its centre, and
    n_landmarks well-spread visible markers (no three collinear, >= 30 px apart)."""
    board = THESIS_BOARD
    ids_all = board.marker_ids()
    W_all = board.world(ids_all)
    out = {"R": [], "C": [], "W": [], "px": [], "clean": []}
    while len(out["R"]) < n:
        d = rng.uniform(1500, 4500)
        elev = np.deg2rad(rng.uniform(25, 80))
        az = rng.uniform(0, 2 * np.pi)
        C = d * np.array([np.cos(elev) * np.cos(az), np.cos(elev) * np.sin(az), np.sin(elev)])
        R = look_rotation(-C / d + np.deg2rad(3.0) * rng.normal(size=3))
        px = project_world(INTR, W_all, R, C)
        vis = np.nonzero(np.isfinite(px).all(1) & (px[:, 0] > 5) & (px[:, 1] > 5)
                         & (px[:, 0] < 635) & (px[:, 1] < 475))[0]
        if len(vis) < n_landmarks:
            continue
        sel = rng.choice(vis, n_landmarks, replace=False)
        p = px[sel]
        dmin = min(np.linalg.norm(p[i] - p[j]) for i in range(len(p)) for j in range(i))
        if dmin < 30:
            continue
        W = W_all[sel]
        ok = True
        for i in range(len(W)):
            for j in range(i):
                for k in range(j):
                    a = np.linalg.norm(np.cross(W[j] - W[i], W[k] - W[i]))
                    if a < 0.05 * max(np.linalg.norm(W[j] - W[i]), np.linalg.norm(W[k] - W[i])) ** 2:
                        ok = False
        if not ok:
            continue
        out["R"].append(R)
        out["C"].append(C)
        out["W"].append(W)
        out["clean"].append(p)
        out["px"].append(p + rng.normal(scale=sigma_px, size=p.shape))
    return {k: np.array(v) for k, v in out.items()}


REPEATS = 3   # timings are the minimum over repeats (the machine is shared and noisy)


def timed(fn, repeats=None):
    """(result of the first call, minimum CPU time of this process over ``repeats``
    calls).  CPU time, not wall time: on the shared machine other jobs stretch the wall
    clock of every method, and OpenCV runs with one thread (main), so both sides of
    every comparison are the time of one core."""
    best, out = np.inf, None
    for i in range(repeats or REPEATS):
        t0 = time.process_time()
        res = fn()
        best = min(best, time.process_time() - t0)
        if i == 0:
            out = res
    return out, best


def _cv_pose(rvec, tvec):
    R = cv2.Rodrigues(np.asarray(rvec, dtype=float).reshape(3))[0]
    return R, -R.T @ np.asarray(tvec, dtype=float).reshape(3)


def run_opencv(name, W, P):
    n = len(W)
    Rs = np.full((n, 3, 3), np.nan)
    Cs = np.full((n, 3), np.nan)
    flags = {"SQPnP": cv2.SOLVEPNP_SQPNP, "SQPnP+LM": cv2.SOLVEPNP_SQPNP,
             "AP3P": cv2.SOLVEPNP_AP3P, "P3P": cv2.SOLVEPNP_P3P,
             "ITERATIVE": cv2.SOLVEPNP_ITERATIVE}[name]

    def loop():
        for i in range(n):
            try:
                ok, rv, tv = cv2.solvePnP(W[i], P[i], K, DIST, flags=flags)
                if ok and name == "SQPnP+LM":
                    rv, tv = cv2.solvePnPRefineLM(W[i], P[i], K, DIST, rv, tv)
            except cv2.error:
                ok = False
            if ok:
                Rs[i], Cs[i] = _cv_pose(rv, tv)
    _, t = timed(loop)
    return Rs, Cs, t / n


def run_opencv_p3p_prior(W, P, prior_C, prior_R, flag=cv2.SOLVEPNP_AP3P):
    """cv2.solveP3P (all roots) with the same prior rule as our solver."""
    n = len(W)
    Rs = np.full((n, 3, 3), np.nan)
    Cs = np.full((n, 3), np.nan)
    sp, sr = DEFAULT_PRIOR_SIGMA_MM, np.deg2rad(DEFAULT_PRIOR_SIGMA_DEG)

    def loop():
        for i in range(n):
            try:
                cnt, rvs, tvs = cv2.solveP3P(W[i], P[i], K, DIST, flags=flag)
            except cv2.error:
                cnt = 0
            best = np.inf
            for j in range(cnt):
                R, C = _cv_pose(rvs[j], tvs[j])
                score = (np.sum((C - prior_C[i]) ** 2) / sp ** 2
                         + (rotation_angle(R, prior_R[i]) / sr) ** 2)
                if score < best:
                    best, Rs[i], Cs[i] = score, R, C
    _, t = timed(loop)
    return Rs, Cs, t / n


def reference_estimate(W, P, R0, C0):
    """The right-root estimate: least squares on the noisy pixels started at the truth
    (with 3 landmarks: the exact P3P root in the truth's basin)."""
    R, C, _, _, _ = refine_lm(INTR, W, P, R0, C0, iterations=50, tol=1e-14, step_px2=1e-12,
                              step_mm=1e-9, step_rad=1e-12)
    return C


def metrics(views, Rs, Cs, bound, ref_C):
    R0, C0, W = views["R"], views["C"], views["W"]
    ok = np.isfinite(Cs).all(1) & np.isfinite(Rs).all(axis=(1, 2))
    e = Cs - C0
    los = W.mean(axis=1) - C0
    los /= np.linalg.norm(los, axis=1, keepdims=True)
    rng_err = np.sum(e * los, axis=1)
    lat = np.linalg.norm(e - rng_err[:, None] * los, axis=1)
    with np.errstate(invalid="ignore"):
        rot = np.degrees(rotation_angle(np.where(ok[:, None, None], Rs, np.eye(3)), R0))
    err = np.linalg.norm(e, axis=1)
    # wrong root: off by more than 6 CRB sigmas (capped at 10 % of the range) and 20 mm
    rng_mm = np.linalg.norm(W.mean(axis=1) - C0, axis=1)
    thresh = np.maximum(np.fmin(6.0 * bound, 0.1 * rng_mm), 20.0)
    gross = ok & (err > thresh)
    # wrong root: far from the right-root estimate (noise amplification is not counted)
    wrong = ok & (np.linalg.norm(Cs - ref_C, axis=1) > thresh)
    good = ok & ~gross
    fin = np.isfinite(bound)
    ratio = np.where(fin, err / np.where(fin, bound, 1.0), np.nan)

    def rms(x, m):
        m = m & np.isfinite(x)
        return float(np.sqrt(np.mean(x[m] ** 2))) if np.any(m) else float("nan")
    return {"fail": float(np.mean(~ok)), "wrong": float(np.mean(wrong)),
            "gross": float(np.mean(gross)),
            "range": rms(rng_err, good), "lateral": rms(lat, good), "rot": rms(rot, good),
            "ratio_good": rms(ratio, good), "ratio_all": rms(ratio, ok)}


def print_table(title, rows):
    print(f"\n{title}")
    print(f"{'method':<28}{'fail%':>6}{'wrong%':>7}{'gross%':>7}{'range':>8}{'lateral':>8}{'rot deg':>8}"
          f"{'err/CRB':>9}{'(all)':>9}{'us/pose':>10}")
    for name, m, t in rows:
        print(f"{name:<28}{100 * m['fail']:>6.2f}{100 * m['wrong']:>7.2f}{100 * m['gross']:>7.2f}"
              f"{m['range']:>8.2f}{m['lateral']:>8.2f}{m['rot']:>8.3f}{m['ratio_good']:>9.3f}{m['ratio_all']:>9.2f}"
              f"{t * 1e6:>10.1f}")
    print("T = max(min(6 CRB, 10 % of range), 20 mm).  wrong%: estimate farther than T from "
          "the right-root estimate (LM on the noisy pixels from the truth); gross%: farther\n"
          "than T from the truth.  range / lateral / rot: RMS over poses without a gross "
          "error; err/CRB: RMS of |position error| / CRB (same poses; (all) = every pose)")


def build_parser():
    p = argparse.ArgumentParser(prog="python -m bench.bench_localizer",
                                description=__doc__.splitlines()[0],
                                epilog="exit codes: 0 benchmark ran (goal verdicts are printed), "
                                       "2 usage error")
    p.add_argument("--quick", action="store_true", help="300 poses instead of 2000")
    p.add_argument("--poses", type=cliargs.int_range(10, 10**6), default=2000)
    p.add_argument("--sigma-px", type=cliargs.positive_float, default=0.5)
    p.add_argument("--seed", type=cliargs.nonneg_int, default=7)
    p.add_argument("--cli-lines", type=cliargs.int_range(100, 10**7), default=None,
                   help="lines streamed through the CLI (default 50000, --quick 20000)")
    p.add_argument("--per-pose", action="store_true", help="print the CRB of every pose")
    p.add_argument("--team", action="store_true", help="only the team smoother benchmark")
    p.add_argument("--team-minutes", type=cliargs.positive_float, default=None,
                   help="simulated minutes of the team benchmark (default 5, --quick 1)")
    return p


def team_bench(minutes: float) -> bool:
    """iSAM2 team smoother vs batch LM + marginals vs 10 EKFs on one simulated run."""
    import gtsam
    from host.localizer.fusion import FilterParams, PoseFilter
    from host.localizer.team_smoother import TeamParams, TeamSmoother
    from sim.camera.team_world import World, WorldParams
    world = World(WorldParams(n_robots=10, seed=1))
    ts = TeamSmoother(TeamParams(), keep_graph=True)
    lag = TeamSmoother(TeamParams(lag_s=30.0))
    err = {"isam2": [], "lag": [], "ekf": []}
    ekf = {r.rid: PoseFilter(FilterParams()) for r in world.robots}
    for r in world.robots:
        ts.odometry(r.rid, 0, r.odom)
        ts.add_robot(r.rid, r.truth, t_us=0)
        lag.odometry(r.rid, 0, r.odom)
        lag.add_robot(r.rid, r.truth, t_us=0)
        ekf[r.rid].initialise(r.truth, (0.02, 0.02, 0.017), 0)
    n_ticks = int(round(minutes * 60))
    checkpoints = set(np.linspace(n_ticks / 4, n_ticks, 4).astype(int))
    ekf_cpu, batch = 0.0, []
    for k in range(1, n_ticks + 1):
        for _ in range(10):
            world.step()
            t_us = int(round(world.t * 1e6))
            c0 = time.process_time()
            for r in world.robots:
                ekf[r.rid].odometry(t_us, r.odom)
            ekf_cpu += time.process_time() - c0
            for r in world.robots:
                ts.odometry(r.rid, t_us, r.odom)
                lag.odometry(r.rid, t_us, r.odom)
        obs = world.observe()
        for rid, fix, _ in obs.fixes:
            if fix.ok:
                c0 = time.process_time()
                ekf[rid].correct(t_us, fix.pose, fix.cov)
                ekf_cpu += time.process_time() - c0
                ts.board_fix(rid, t_us, fix.pose, fix.cov, fix.board_id)
                lag.board_fix(rid, t_us, fix.pose, fix.cov, fix.board_id)
        for o, sgt, _ in obs.sightings:
            if sgt.ok:
                ts.sighting(o, sgt.target_id, t_us, sgt.rel, sgt.cov)
                lag.sighting(o, sgt.target_id, t_us, sgt.rel, sgt.cov)
        ts.tick(t_us)
        lag.tick(t_us)
        for r in world.robots:
            for name, est in (("isam2", ts.estimate(r.rid)[0]), ("lag", lag.estimate(r.rid)[0]),
                              ("ekf", ekf[r.rid].x)):
                err[name].append(np.hypot(*(est - r.truth)[:2]))
        if k in checkpoints:
            c0 = time.process_time()
            params = gtsam.LevenbergMarquardtParams()
            res = gtsam.LevenbergMarquardtOptimizer(ts.graph, ts.isam.calculateEstimate(),
                                                    params).optimize()
            marg = gtsam.Marginals(ts.graph, res)
            for r in ts.robots.values():
                marg.marginalCovariance(gtsam.symbol("r", r.rid * 10_000_000 + r.k))
            batch.append((k, ts.graph.size(), time.process_time() - c0))
    up = np.array(ts.update_s[1:]) * 1e3
    last = up[-60:]
    print(f"\nteam smoother: 10 robots, {n_ticks} updates (1 per simulated second), "
          f"{ts.graph.size()} factors, {sum(r.k + 1 for r in ts.robots.values())} poses; "
          f"{ts.counters.board_accepted} board fixes, {ts.counters.sighting_accepted} sightings "
          f"in the graph")
    print(f"  iSAM2 update (incl. 10 marginals) CPU ms: mean {up.mean():.2f}, p99 "
          f"{np.percentile(up, 99):.2f}, max {up.max():.2f}; last minute mean {last.mean():.2f}")
    for k, nf, t in batch:
        print(f"  baseline batch LM + marginals at update {k} ({nf} factors): {t * 1e3:.1f} ms")
    ul = np.array(lag.update_s[1:]) * 1e3
    print(f"  fixed-lag iSAM2 (30 s lag) update CPU ms: mean {ul.mean():.2f}, p99 "
          f"{np.percentile(ul, 99):.2f}, max {ul.max():.2f}; last minute mean {ul[-60:].mean():.2f}")
    print(f"  baseline 10 per-robot EKFs: {ekf_cpu / n_ticks * 1e3:.3f} ms per second of data")
    rms = {k: float(np.sqrt(np.mean(np.square(v)))) for k, v in err.items()}
    print(f"  position RMS over robots and time: iSAM2 {rms['isam2']:.3f} m, fixed-lag "
          f"{rms['lag']:.3f} m, per-robot EKFs {rms['ekf']:.3f} m")
    ratio = batch[-1][2] * 1e3 / last.mean()
    ok = np.percentile(up, 99) <= 100.0 and last.mean() < batch[-1][2] * 1e3
    print(f"  [{'PASS' if ok else 'FAIL'}] p99 update {np.percentile(up, 99):.1f} ms <= 100 ms "
          f"and the last minute's mean {last.mean():.1f} ms below the batch solution's "
          f"{batch[-1][2] * 1e3:.1f} ms (x{ratio:.1f})")
    return ok


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    cv2.setNumThreads(1)
    team_minutes = args.team_minutes or (1.0 if args.quick else 5.0)
    if args.team:
        team_bench(team_minutes)
        return 0
    global REPEATS
    REPEATS = 1 if args.quick else 3
    n = 300 if args.quick else args.poses
    sigma = args.sigma_px
    rng = np.random.default_rng(args.seed)
    print(f"poses: {n}, pixel noise sigma {sigma} px, thesis intrinsics (with distortion), "
          f"OpenCV {cv2.__version__} (1 thread); times: CPU time of one core, min of {REPEATS} runs")
    views = make_views(n, rng, 4, sigma)
    W, P = views["W"], views["px"]
    _, bound4, _ = cramer_rao(INTR, W, views["R"], views["C"], sigma)
    _, bound3, _ = cramer_rao(INTR, W[:, :3], views["R"], views["C"], sigma)
    print("CRB position bound sqrt(trace) mm, 4 landmarks: median %.1f, p10 %.1f, p90 %.1f; "
          "3 landmarks: median %.1f, p90 %.1f" % (np.median(bound4), np.percentile(bound4, 10),
                                                 np.percentile(bound4, 90), np.nanmedian(bound3),
                                                 np.nanpercentile(bound3, 90)))
    print(f"3-landmark poses with a singular Fisher matrix (no finite CRB): "
          f"{int(np.sum(~np.isfinite(bound3)))}")
    if args.per_pose:
        for i in range(n):
            print(f"pose {i}: C {np.round(views['C'][i], 1)}  CRB4 {bound4[i]:.2f} mm  "
                  f"CRB3 {bound3[i]:.2f} mm")

    # ---------------------------------------------------------- 4 landmarks
    solve_batch(INTR, W[:10], P[:10], sigma_px=sigma)                 # warm-up
    b, t_ours = timed(lambda: solve_batch(INTR, W, P, sigma_px=sigma))
    t_ours /= n
    singles, t_single = timed(lambda: [solve(INTR, W[i], P[i], sigma_px=sigma)
                                       for i in range(n)])
    t_single /= n
    m = min(n, 100)
    _, t_single_np = timed(lambda: [solve(INTR, W[i], P[i], sigma_px=sigma, native=False)
                                    for i in range(m)], 1)
    t_single_np /= m
    b_np, t_np = timed(lambda: solve_batch(INTR, W, P, sigma_px=sigma, native=False), 1)
    t_np /= n
    ref4 = reference_estimate(W, P, views["R"], views["C"])
    sR = np.array([x.rotation if x.ok else np.full((3, 3), np.nan) for x in singles])
    sC = np.array([x.position if x.ok else np.full(3, np.nan) for x in singles])
    rows = [("ours (batch)", metrics(views, b.rotation, b.position, bound4, ref4), t_ours),
            ("ours, per-frame solve()", metrics(views, sR, sC, bound4, ref4), t_single),
            ("ours (batch, numpy ref.)", metrics(views, b_np.rotation, b_np.position, bound4,
                                                 ref4), t_np)]
    b_nr, t_nr = timed(lambda: solve_batch(INTR, W, P, sigma_px=sigma, refine=False))
    t_nr /= n
    rows.append(("ours, no refine (batch)", metrics(views, b_nr.rotation, b_nr.position, bound4, ref4),
                 t_nr))
    times = {}
    for name in ("SQPnP", "SQPnP+LM", "AP3P", "P3P", "ITERATIVE"):
        Rs, Cs, t = run_opencv(name, W, P)
        times[name] = t
        rows.append((f"OpenCV {name}", metrics(views, Rs, Cs, bound4, ref4), t))
    print_table("4 landmarks", rows)
    print(f"ours per-frame solve(), numpy reference (native=False): {t_single_np * 1e6:.1f} "
          f"us/pose over {m} poses; native kernel "
          f"{'on' if gn_native.kernel() is not None else 'OFF (numpy fallback)'}")
    res4 = {name: mm for name, mm, _ in rows}

    # ------------------------------------------------- 3 landmarks + prior
    off = rng.normal(size=(n, 3))
    prior_C = views["C"] + 150.0 * off / np.linalg.norm(off, axis=1, keepdims=True)
    ax = rng.normal(size=(n, 3))
    prior_R = views["R"] @ so3_exp(np.deg2rad(3.0) * ax / np.linalg.norm(ax, axis=1, keepdims=True))
    W3, P3 = W[:, :3].copy(), P[:, :3].copy()
    b3, t3 = timed(lambda: solve_batch(INTR, W3, P3, priors={"position": prior_C,
                                                             "rotation": prior_R},
                                       sigma_px=sigma))
    t3 /= n
    ref3 = reference_estimate(W3, P3, views["R"], views["C"])
    rows3 = [("ours + prior (batch)", metrics(views, b3.rotation, b3.position, bound3, ref3), t3)]
    Rs, Cs, t = run_opencv_p3p_prior(W3, P3, prior_C, prior_R)
    rows3.append(("OpenCV solveP3P AP3P+prior", metrics(views, Rs, Cs, bound3, ref3), t))
    Rs, Cs, t = run_opencv("SQPnP", W3, P3)
    rows3.append(("OpenCV SQPnP (no prior)", metrics(views, Rs, Cs, bound3, ref3), t))
    print_table("3 landmarks, prior 150 mm / 3 deg off the truth", rows3)
    b3n = solve_batch(INTR, W3, P3, sigma_px=sigma)
    print(f"without a prior: {100 * np.mean(b3n.selected_by == 3):.1f} % of 3-landmark poses "
          f"are reported ambiguous; mean real roots per pose {b3n.n_candidates.mean():.2f}")

    # ----------------------------------------------------------------- CLI
    n_cli = args.cli_lines or (20000 if args.quick else 50000)
    cli = run_cli(views, n_cli, sigma)

    # ------------------------------------------------------------- verdicts
    ours, sq = res4["ours (batch)"], res4["OpenCV SQPnP+LM"]
    single = res4["ours, per-frame solve()"]
    t_sq, t_ap = times["SQPnP+LM"], times["AP3P"]
    goals = [
        (f"4 landmarks: RMS(err/CRB) = {ours['ratio_good']:.3f} <= 1.2 (SQPnP+LM "
         f"{sq['ratio_good']:.3f})", ours["ratio_good"] <= 1.2),
        (f"4 landmarks: wrong roots {100 * ours['wrong']:.2f} % <= SQPnP+LM {100 * sq['wrong']:.2f} %",
         ours["wrong"] <= sq["wrong"]),
        (f"3 landmarks + prior: wrong roots {100 * rows3[0][1]['wrong']:.2f} % <= 5 % "
         f"(AP3P + same prior rule {100 * rows3[1][1]['wrong']:.2f} %)",
         rows3[0][1]["wrong"] <= 0.05),
        (f"per-frame solve() {t_single * 1e6:.1f} us/pose <= 100 us and < SQPnP+LM "
         f"{t_sq * 1e6:.1f} us/call (ratio {t_single / t_sq:.2f}; numpy reference "
         f"{t_single_np * 1e6:.0f} us)", t_single <= 100e-6 and t_single < t_sq),
        (f"per-frame solve() accuracy = batch: err/CRB {single['ratio_good']:.3f} vs "
         f"{ours['ratio_good']:.3f}, wrong {100 * single['wrong']:.2f} vs "
         f"{100 * ours['wrong']:.2f} %",
         abs(single["ratio_good"] - ours["ratio_good"]) < 1e-3 and single["wrong"] == ours["wrong"]),
        (f"batch {t_ours * 1e6:.1f} us/pose <= AP3P {t_ap * 1e6:.1f} us/call (ratio "
         f"{t_ours / t_ap:.2f}; numpy reference {t_np * 1e6:.1f} us/pose)", t_ours <= t_ap),
        (f"(same work as AP3P, no refinement) batch {t_nr * 1e6:.1f} us/pose <= AP3P "
         f"{t_ap * 1e6:.1f} us/call", t_nr <= t_ap),
        (f"CLI {cli['rate_cpu']:,.0f} poses/s >= 20,000 (one core, CPU time, start-up "
         f"included; {cli['rate_wall']:,.0f}/s wall) beside the per-line path "
         f"{cli['rate_ref']:,.0f} poses/s (x{cli['rate_cpu'] / cli['rate_ref']:.0f})",
         cli["rate_cpu"] >= 20000),
    ]
    print(f"\nCLI: {cli['lines']} lines in {cli['cpu']:.2f} s CPU ({cli['wall']:.2f} s wall) "
          f"on CPU {cli['cpu_id']}; start-up alone {cli['startup_cpu']:.2f} s CPU, so "
          f"{cli['rate_steady']:,.0f} poses/s after it; {cli['bad']} lines without a pose; "
          f"answers equal to the per-line path on {cli['checked']} lines: {cli['same']}")
    print("\ngoals (each beside its baseline from this run):")
    for text, ok in goals:
        print(f"  [{'PASS' if ok else 'FAIL'}] {text}")
    print(f"ratio batch time / AP3P time: {t_ours / t_ap:.2f}; "
          f"3-landmark batch {t3 * 1e6:.1f} us/pose")
    team_bench(team_minutes)
    return 0


def _pinned():
    """Run the child on one CPU (the last one this process may use)."""
    cpus = sorted(os.sched_getaffinity(0))
    os.sched_setaffinity(0, {cpus[-1]})


def _child_run(cmd, stdin_path, out_path, env):
    r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    with open(stdin_path, "rb") as fi, open(out_path, "wb") as fo:
        res = subprocess.run(cmd, stdin=fi, stdout=fo, stderr=subprocess.PIPE, env=env,
                             preexec_fn=_pinned, timeout=1800)
    wall = time.perf_counter() - t0
    r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (r1.ru_utime - r0.ru_utime) + (r1.ru_stime - r0.ru_stime)
    if res.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)}: exit {res.returncode}: {res.stderr[-500:]}")
    return cpu, wall, res.stderr.decode()


def run_cli(views, n_lines, sigma):
    """Stream n_lines JSON lines (the bench views, repeated) through
    ``python -m host.localizer solve`` on one CPU; and the per-line path in-process."""
    cam = {"fc": list(INTR.fc), "cc": list(INTR.cc), "kc": list(INTR.kc)}
    base = [json.dumps(dict(cam, world=w.tolist(), pixels=p.tolist(), id=i))
            for i, (w, p) in enumerate(zip(views["W"], views["px"]))]
    lines = [base[i % len(base)] for i in range(n_lines)]
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1", OMP_NUM_THREADS="1")
    root = Path(__file__).resolve().parents[1]
    env["PYTHONPATH"] = str(root) + os.pathsep + env.get("PYTHONPATH", "")
    cmd = [sys.executable, "-m", "host.localizer", "solve", "--sigma-px", str(sigma)]
    with tempfile.TemporaryDirectory() as tmp:
        src, dst, empty = Path(tmp) / "in.jsonl", Path(tmp) / "out.jsonl", Path(tmp) / "e"
        src.write_text("\n".join(lines) + "\n")
        empty.write_text("")
        startup = min(_child_run(cmd, empty, dst, env)[0] for _ in range(2))
        cpu, wall, err = _child_run(cmd, src, dst, env)
        out = dst.read_bytes().splitlines()
    assert len(out) == n_lines, (len(out), n_lines)
    # the per-line path (what the CLI did before batching), in this process
    m = min(1000, n_lines)
    t0 = time.process_time()
    ref = [json.dumps(cli_solve.solve_line(x, sigma_px=sigma)) for x in lines[:m]]
    rate_ref = m / (time.process_time() - t0)
    same = all(json.loads(a)["position"] == json.loads(b)["position"]
               and json.loads(a)["covariance"] == json.loads(b)["covariance"]
               for a, b in zip(out[:m], ref))
    bad = sum(1 for x in out if not json.loads(x)["ok"])
    return {"lines": n_lines, "cpu": cpu, "wall": wall, "startup_cpu": startup,
            "rate_cpu": n_lines / cpu, "rate_wall": n_lines / wall,
            "rate_steady": n_lines / max(cpu - startup, 1e-9), "rate_ref": rate_ref,
            "bad": bad, "same": same, "checked": m,
            "cpu_id": sorted(os.sched_getaffinity(0))[-1]}


if __name__ == "__main__":
    sys.exit(main())
