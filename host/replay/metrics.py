"""``python -m host.replay metrics LOG [--json] [--plots DIR]``: deployment
metrics from a recorded LCM log, and the scan metrics of thermal-scanner runs.

Ground truth comes from ``SIM_GROUND_TRUTH`` (sim_ground_truth_t, one snapshot
of every robot per message) when the log has it; otherwise from the robots'
own ``R<id>_STATE`` poses (the pose each names in ``pose_source``), sampled every
``--dt`` seconds of log time (latest
pose of each robot at each sample; a robot not yet heard is NaN and takes part
in no pair). Radii come from ground truth, else ``--radius`` (default 0.3 m).

Metrics (see :mod:`host.planner.metrics` for the definitions): collisions
(max simultaneous pairs in contact, contact events, closest gap), the average
inter-neighbour distance per sample (``--neighbourhood``, Gabriel by default), its
settling step/time (5 % band around the equilibrium), the final mean distance and the
energy (4.20-4.22, with w_a = E_l / E_a of this log unless ``--w-a`` is given). The same
functions and conventions as ``host.planner.experiment``: on a log of the same
trajectories, with its ``--comm-range`` and ``--w-a``, the numbers are the batch's.

With tile samples in the log (``R<id>_TILE_SAMPLE``), the scan metrics of
:mod:`host.replay.scan` are added under ``scan`` (a scan log without poses gets only those).
"""
from __future__ import annotations

import json
import math
import os

from mrobot_common import cliargs
from host.planner.params import NEIGHBOURHOODS
from host.replay import logread, scan
from host.replay.errors import LogError
from mrobot_common.robot_pose import robot_pose


def load_poses(path, dt: float = 0.2, radius: float = 0.3, stale_s: float = 1.0, counts=None):
    """Returns (t_s, ids, x, y, theta, radius, source) with arrays (samples, robots).

    A robot repeated within one ground-truth message keeps its first entry; a
    state that states no pose (``pose_source``, non-finite fields) is skipped; a robot
    whose last state is
    older than ``stale_s`` at a sample is NaN there (it vanished). ``counts``
    (a dict) receives ``duplicate_ids``, ``bad_states`` and ``stale_samples``."""
    import numpy as np              # numpy and scipy only when computing (light CLI start)
    counts = {} if counts is None else counts
    counts.update(duplicate_ids=0, bad_states=0, stale_samples=0)
    gt = [ev.msg for ev in logread.events(path, only={"SIM_GROUND_TRUTH"}) if ev.msg is not None]
    states = [] if gt else [(ev.utime, ev.robot_id, ev.msg)
                            for ev in logread.events(path, only={"STATE"}) if ev.msg is not None]
    if gt:
        ids = sorted({int(i) for m in gt for i in m.robot_id})
        col = {rid: k for k, rid in enumerate(ids)}
        S, N = len(gt), len(ids)
        x = np.full((S, N), np.nan)
        y = np.full((S, N), np.nan)
        th = np.full((S, N), np.nan)
        rad = np.full(N, radius)
        t = np.zeros(S)
        # simulated time when the simulator gives it (it starts at 0), else message time
        sim = any(m.sim_time_s for m in gt)
        for s, m in enumerate(gt):
            t[s] = m.sim_time_s if sim else m.utime * 1e-6
            seen = set()
            for k in range(m.n):
                rid = int(m.robot_id[k])
                if rid in seen:
                    counts["duplicate_ids"] += 1
                    continue
                seen.add(rid)
                c = col[rid]
                x[s, c], y[s, c], th[s, c] = m.x_m[k], m.y_m[k], m.theta_rad[k]
                if m.radius_m[k] > 0:
                    rad[c] = m.radius_m[k]
        return t - t[0], ids, x, y, th, rad, "SIM_GROUND_TRUTH"
    if not states:
        raise LogError(f"{path}: no SIM_GROUND_TRUTH and no R*_STATE messages: "
                       f"no poses to compute deployment metrics from")
    states.sort(key=lambda e: e[0])
    ids = sorted({rid for _, rid, _ in states})
    col = {rid: k for k, rid in enumerate(ids)}
    t0 = states[0][0]
    t_end = states[-1][0]
    S = int((t_end - t0) * 1e-6 / dt) + 1
    N = len(ids)
    x = np.full((S, N), np.nan)
    y = np.full((S, N), np.nan)
    th = np.full((S, N), np.nan)
    cur = np.full((3, N), np.nan)
    last = np.full(N, -np.inf)
    j = 0
    for s in range(S):
        limit = t0 + int(round(s * dt * 1e6))
        while j < len(states) and states[j][0] <= limit:
            ut, rid, m = states[j]
            pose = robot_pose(m)
            if pose is not None:
                cur[:, col[rid]] = pose[:3]
                last[col[rid]] = ut
            else:
                counts["bad_states"] += 1
            j += 1
        gone = (limit - last) * 1e-6 > stale_s
        counts["stale_samples"] += int(np.count_nonzero(gone & np.isfinite(last)))
        x[s], y[s], th[s] = np.where(gone, np.nan, cur)
    return np.arange(S) * dt, ids, x, y, th, np.full(N, radius), "R*_STATE"


def average_distance(x, y, kind: str = "gabriel", comm_range: float = 1e9, chunk: int = 500):
    """:func:`host.planner.metrics.average_neighbour_distance`, many samples per call.

    Each sample is a group of the batched neighbourhood (as the batch experiments step
    their trials together), so one triangulation serves ``chunk`` samples; the range is
    capped at the extent of the points, which changes no edge. Per sample the mean over
    the (directed) edges, as the batch simulation sums it."""
    import numpy as np
    from host.planner import neighbours
    S, N = x.shape
    out = np.full(S, np.nan)
    for a in range(0, S, chunk):
        b = min(S, a + chunk)
        px, py = x[a:b].ravel(), y[a:b].ravel()
        pts = np.column_stack([px, py])
        ok = np.isfinite(pts).all(axis=1)
        if not ok.any():
            continue
        ext = float(np.hypot(*(pts[ok].max(axis=0) - pts[ok].min(axis=0)))) + 1.0
        group = np.repeat(np.arange(b - a), N)
        src, dst = neighbours.neighbour_edges(kind, pts, min(comm_range, ext), group, ok)
        g = group[src]
        d = np.hypot(px[src] - px[dst], py[src] - py[dst])
        cnt = np.bincount(g, minlength=b - a)
        out[a:b] = np.where(cnt > 0, np.bincount(g, weights=d, minlength=b - a)
                            / np.maximum(cnt, 1), np.nan)
    return out


def compute(path, dt: float = 0.2, radius: float = 0.3, comm_range: float = 1e9,
            w_a: float | None = None, tol: float = 0.05, desired: float | None = None,
            neighbourhood: str = "gabriel") -> dict:
    """Deployment metrics of a log (see module doc)."""
    import numpy as np
    from host.planner import metrics as pm
    counts = {}
    t, ids, x, y, th, rad, source = load_poses(path, dt, radius, counts=counts)
    col = pm.collisions(x, y, rad)
    avg = average_distance(x, y, neighbourhood, comm_range)
    step, eq = pm.settling_step(avg, tol)
    El, Ea = pm.energy(x, y, th)
    wa = w_a if w_a is not None else pm.weight_from_calibration(El, Ea)
    sample_dt = float(np.median(np.diff(t))) if len(t) > 1 else dt
    final = np.isfinite(x[-1]) & np.isfinite(y[-1])
    return {
        "log": str(path), "source": source, "robots": ids, "samples": int(len(t)),
        "duration_s": float(t[-1]) if len(t) else 0.0,
        "max_simultaneous_collisions": col["max_simultaneous"],
        "contact_events": col["contact_events"],
        "closest_gap_m": col["closest_gap_m"],
        "t0_counted": col["t0_counted"],
        # as the batch experiments report it: 0 when no pair is ever in contact
        "collisions_disappear_step": col["collisions_disappear_step"] or 0,
        "settling_step": step,
        "settling_time_s": None if step is None else float(t[min(step, len(t) - 1)]),
        "equilibrium_mean_distance_m": eq,
        "final_mean_distance_m": float(avg[-1]) if len(avg) else float("nan"),
        "energy": pm.total_energy(El, Ea, wa), "E_l": El, "E_a": Ea, "w_a": wa,
        "coverage_area_m2": pm.coverage_area(x[-1][final], y[-1][final]),
        "components_final": pm.connectivity(x[-1][final], y[-1][final], comm_range),
        "sample_dt_s": sample_dt,
        **counts,
        "desired_distance_m": desired,
        "final_error_pct": (None if not desired or not len(avg)
                            else float(100.0 * (avg[-1] - desired) / desired)),
        "_avg": avg, "_x": x, "_y": y, "_th": th, "_r": rad,
    }


def public(res: dict) -> dict:
    return {k: (None if isinstance(v, float) and not math.isfinite(v) else v)
            for k, v in res.items() if not k.startswith("_")}


def cmd_metrics(args) -> int:
    scans = scan.compute(args.log, args.turn_deg)
    try:
        res = compute(args.log, args.dt, args.radius, args.comm_range, args.w_a,
                      desired=args.desired_distance, neighbourhood=args.neighbourhood)
    except LogError:
        if not scans:
            raise
        res = {"log": str(args.log), "source": None}
    out = public(res)
    if scans:
        out["scan"] = scans
    if args.json:
        print(json.dumps(out, indent=1))
    else:
        for k, v in out.items():
            if k != "scan":
                print(f"{k:32s} {v}")
        for sc in out.get("scan", []):
            print(f"scan R{sc['robot_id']}: " + ", ".join(
                f"{k} {v:.2f}" if isinstance(v, float) else f"{k} {v}"
                for k, v in sc.items() if k != "robot_id"))
    if args.json_out:
        with open(args.json_out, "w") as f:
            json.dump(out, f, indent=1)
    if args.plots and "_x" in res:
        from host.planner import plots
        os.makedirs(args.plots, exist_ok=True)
        name = os.path.basename(str(args.log))
        n = len(res["_x"])
        # like Figs. 4.20-4.23: the distribution at the start, a third, two thirds, the end
        for label, k in (("initial", 0), ("third", n // 3), ("two_thirds", 2 * n // 3),
                         ("final", n - 1)):
            plots.final_configuration(os.path.join(args.plots, f"{label}_configuration.png"),
                                      res["_x"][k], res["_y"][k], res["_r"], theta=res["_th"][k],
                                      title=f"{name}: distribution at "
                                            f"t = {k * res['sample_dt_s']:.1f} s ({label})")
        plots.average_distance(os.path.join(args.plots, "average_distance.png"), res["_avg"],
                               res["sample_dt_s"], args.desired_distance,
                               title="average inter-neighbour distance", per_trial=False)
    return 0


def register(subparsers):
    p = subparsers.add_parser("metrics", help="deployment metrics (collisions, settling, energy); "
                                              "scan metrics of RMMT runs",
                              description=__doc__.split("\n\n")[0],
                              epilog="exit codes: 0 ok, 1 log unreadable or without poses "
                                     "or tile samples, 2 usage error")
    p.add_argument("log", help="LCM log file")
    p.add_argument("--json", action="store_true", help="print JSON")
    p.add_argument("--json-out", metavar="FILE", help="also write the metrics as JSON to FILE")
    p.add_argument("--plots", metavar="DIR", help="write PNG figures here")
    p.add_argument("--dt", type=cliargs.positive_float, default=0.2,
                   help="sampling of R*_STATE logs (s)")
    p.add_argument("--radius", type=cliargs.positive_float, default=0.3,
                   help="robot radius without ground truth (m)")
    p.add_argument("--comm-range", type=cliargs.positive_float, default=1e9,
                   help="neighbourhood range for the inter-neighbour distance (default unlimited)")
    p.add_argument("--neighbourhood", choices=NEIGHBOURHOODS, default="gabriel",
                   help="neighbour graph of the average distance (default %(default)s)")
    p.add_argument("--w-a", type=cliargs.nonneg_float, default=None,
                   help="energy weight (default E_l/E_a)")
    p.add_argument("--desired-distance", type=cliargs.positive_float, default=None, metavar="M",
                   help="desired distance: drawn in the figure, final error reported")
    p.add_argument("--turn-deg", type=cliargs.float_range(0.0, 180.0, lo_open=True), default=45.0,
                   help="scan metrics: a heading change above this is a turn (default 45)")
    p.set_defaults(func=cmd_metrics)
    return p
