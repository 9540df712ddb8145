"""Evaluation of the team localisation in one run (issue 25 item 4).

``python -m sim.camera.team_eval [--minutes 10] [--robots 10] [--seed 1] [--out DIR]``

A simulated room (:mod:`sim.camera.team_world`: 12 x 10 m, 4 wall boards, 10 robots on
random waypoints, at most 30 % of them seeing a board at any moment) runs for 10
simulated minutes in one process.  Every robot's pose is estimated three ways from the
same data: odometry alone (dead reckoning from the known start), the per-robot EKF of
:mod:`host.localizer.fusion` (odometry + its own board fixes) and the team smoother of
:mod:`host.localizer.team_smoother` (everyone's odometry, board fixes and sightings).
Errors are sampled once per second against ground truth, after that second's update
(causal estimates, what each would publish).  Prints the RMS table and writes
``team_eval.json``, ``team_eval.md`` and ``team_eval.png`` to ``--out``.
"""
from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

from host.localizer.fusion import FilterParams, PoseFilter, compose, relative
from host.localizer.team_smoother import TeamParams, TeamSmoother
from host.localizer.room_detect import observe_frame
from sim.camera.room_render import render_room
from sim.camera.team_world import World, WorldParams

START_SIGMA = (0.02, 0.02, math.radians(1.0))


def run(minutes=10.0, params: WorldParams | None = None, tick_s=1.0, progress=False,
        render_every_s=0.0):
    """Run the scenario; returns a dict of per-robot error series and counters.
    ``render_every_s`` > 0: at that period every robot's frame is rendered through OpenCV
    (:mod:`sim.camera.room_render`) and detected (:mod:`host.localizer.room_detect`), and
    those detections replace the synthesised ones of that second."""
    p = params or WorldParams()
    world = World(p)
    ids = [r.rid for r in world.robots]
    team = TeamSmoother(TeamParams())
    ekf = {r.rid: PoseFilter(FilterParams()) for r in world.robots}
    start = {r.rid: r.truth.copy() for r in world.robots}
    for r in world.robots:
        ekf[r.rid].initialise(r.truth, START_SIGMA, 0)
        ekf[r.rid].odometry(0, r.odom)
        team.odometry(r.rid, 0, r.odom)
        team.add_robot(r.rid, r.truth, START_SIGMA, t_us=0)
    err = {k: {i: [] for i in ids} for k in ("odometry", "ekf", "team")}
    truth_log = {i: [] for i in ids}
    est_log = {k: {i: [] for i in ids} for k in ("odometry", "ekf", "team")}
    stats = {"board_seers_max": 0, "board_seers_max_before_cap": 0, "board_seers_mean": 0.0,
             "fixes": 0, "fixes_wrong_board": 0, "sightings": 0, "sightings_wrong_id": 0,
             "fix_failed": 0, "sighting_failed": 0, "ekf_rejected": 0,
             "ekf_rejected_wrong": 0, "fixes_per_robot": {i: 0 for i in ids}}
    steps_per_tick = int(round(tick_s / p.dt_s))
    n_ticks = int(round(minutes * 60.0 / tick_s))
    seers_sum = 0
    wall0 = time.perf_counter()
    for k in range(n_ticks):
        for _ in range(steps_per_tick):
            world.step()
            t_us = int(round(world.t * 1e6))
            for r in world.robots:
                ekf[r.rid].odometry(t_us, r.odom)
                team.odometry(r.rid, t_us, r.odom)
        t_us = int(round(world.t * 1e6))
        obs = world.observe()
        if render_every_s > 0 and k % int(round(render_every_s / tick_s)) == 0:
            _rendered(world, obs, stats)
        seers = len({f[0] for f in obs.fixes})
        seers_sum += seers
        stats["board_seers_max"] = max(stats["board_seers_max"], seers)
        stats["board_seers_max_before_cap"] = max(stats["board_seers_max_before_cap"],
                                                  obs.board_seers_before_cap)
        _feed(obs, t_us, team, ekf, stats)
        team.tick(t_us)
        for (kind, wrong), accepted in team.decisions:
            key = f"team_{'accepted' if accepted else 'rejected'}_{'wrong' if wrong else 'right'}_{kind}"
            stats[key] = stats.get(key, 0) + 1
        for r in world.robots:
            truth_log[r.rid].append(r.truth[:2].copy())
            dr = compose(start[r.rid], r.odom)
            e_team = team.estimate(r.rid)[0]
            for name, est in (("odometry", dr), ("ekf", ekf[r.rid].x), ("team", e_team)):
                err[name][r.rid].append(math.hypot(est[0] - r.truth[0], est[1] - r.truth[1]))
                est_log[name][r.rid].append(np.array(est[:2]))
        if progress and k % 60 == 59:
            print(f"  {world.t:.0f} s simulated, {time.perf_counter() - wall0:.1f} s wall",
                  file=sys.stderr)
    stats["board_seers_mean"] = seers_sum / max(n_ticks, 1)
    stats["team"] = vars(team.counters)
    stats["team_update_ms_mean"] = 1e3 * float(np.mean(team.update_s))
    stats["team_update_ms_max"] = 1e3 * float(np.max(team.update_s))
    stats["wall_s"] = time.perf_counter() - wall0
    rms = {name: {i: float(np.sqrt(np.mean(np.square(v)))) for i, v in d.items()}
           for name, d in err.items()}
    return {"rms": rms, "err": err, "stats": stats, "truth": truth_log, "est": est_log,
            "ids": ids, "minutes": minutes, "params": p}


def _rendered(world, obs, stats):
    """Replace this second's synthesised detections by those of rendered frames.  Board
    fixes are kept only for the robots the 30 % cap let see a board this second."""
    allowed = {rid: true_bid for rid, _, true_bid in obs.fixes}
    truth = {r.rid: r.truth for r in world.robots}
    obs.fixes = []
    obs.sightings = []
    for r in world.robots:
        others = {q.rid: q.truth for q in world.robots if q is not r}
        img = render_room(world.map, world.intr, world.camera, r.truth, others,
                          blur_sigma=0.7, noise_sigma=2.0, rng=world.rng)
        fo = observe_frame(img, world.map, world.intr, world.camera, world.p.sigma_px)
        stats["rendered_frames"] = stats.get("rendered_frames", 0) + 1
        stats["rendered_rejected_tags"] = stats.get("rendered_rejected_tags", 0) + len(fo.rejected)
        for fix in fo.fixes[:1]:
            if r.rid in allowed and r.rid not in world.p.blind:
                obs.fixes.append((r.rid, fix, fix.board_id))
                stats["rendered_fixes"] = stats.get("rendered_fixes", 0) + 1
        for sg in fo.sightings:
            # the true target: the robot whose true relative pose is nearest the sighting
            near = min(others, key=lambda q: np.hypot(*(relative(r.truth, truth[q]) - sg.rel)[:2]))
            obs.sightings.append((r.rid, sg, near))
            stats["rendered_sightings"] = stats.get("rendered_sightings", 0) + 1
            stats["rendered_sightings_wrong_id"] = (stats.get("rendered_sightings_wrong_id", 0)
                                                    + (near != sg.target_id))


def _feed(obs, t_us, team, ekf, stats):
    """Hand one second's observations to both estimators, counting what is right/wrong."""
    for rid, fix, true_bid in obs.fixes:
        if not fix.ok:
            stats["fix_failed"] += 1
            continue
        stats["fixes"] += 1
        stats["fixes_per_robot"][rid] += 1
        wrong = fix.board_id != true_bid
        stats["fixes_wrong_board"] += wrong
        rej0 = ekf[rid].camera_rejected
        ekf[rid].correct(t_us, fix.pose, fix.cov)
        if ekf[rid].camera_rejected > rej0:
            stats["ekf_rejected"] += 1
            stats["ekf_rejected_wrong"] += wrong
        team.board_fix(rid, t_us, fix.pose, fix.cov, fix.board_id, tag=("board", wrong))
    for observer, s, true_target in obs.sightings:
        if not s.ok:
            stats["sighting_failed"] += 1
            continue
        stats["sightings"] += 1
        stats["sightings_wrong_id"] += s.target_id != true_target
        team.sighting(observer, s.target_id, t_us, s.rel, s.cov,
                      tag=("sight", s.target_id != true_target))


def table(result) -> str:
    rms = result["rms"]
    lines = ["| robot | board fixes | odometry alone RMS m | per-robot EKF RMS m | team estimate RMS m |",
             "|---|---|---|---|---|"]
    for i in result["ids"]:
        lines.append(f"| {i} | {result['stats']['fixes_per_robot'][i]} | {rms['odometry'][i]:.3f} | "
                     f"{rms['ekf'][i]:.3f} | {rms['team'][i]:.3f} |")
    lines.append(f"| max | | {max(rms['odometry'].values()):.3f} | {max(rms['ekf'].values()):.3f} | "
                 f"{max(rms['team'].values()):.3f} |")
    return "\n".join(lines)


def plot(result, path):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(1, 3, figsize=(15, 4.2))
    t = np.arange(1, len(next(iter(result["err"]["team"].values()))) + 1) / 60.0
    for ax, name, title in zip(axes, ("odometry", "ekf", "team"),
                               ("odometry alone", "per-robot EKF", "team estimate (iSAM2)")):
        for i in result["ids"]:
            ax.plot(t, result["err"][name][i], lw=0.8, label=f"R{i}")
        ax.axhline(0.1, color="k", ls="--", lw=0.8)
        ax.set_title(title)
        ax.set_xlabel("simulated time [min]")
        ax.set_yscale("log")
        ax.set_ylim(1e-3, 20)
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("position error [m]")
    axes[2].legend(fontsize=7, ncol=2)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def summary(result) -> dict:
    s = dict(result["stats"])
    s["rms"] = result["rms"]
    s["minutes"] = result["minutes"]
    return json.loads(json.dumps(s, default=str))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m sim.camera.team_eval", description=__doc__.split("\n\n")[0])
    ap.add_argument("--minutes", type=float, default=10.0)
    ap.add_argument("--robots", type=int, default=10)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--out", default=None, help="folder for team_eval.{json,md,png}")
    ap.add_argument("--render-every", type=float, default=60.0, metavar="S",
                    help="render every robot's frame through OpenCV every S simulated seconds "
                         "and use its detections for that second (0: never; default 60)")
    a = ap.parse_args(argv)
    if not (a.minutes > 0 and math.isfinite(a.minutes)) or not 2 <= a.robots <= 21:
        ap.error("--minutes must be > 0 and --robots 2..21")
    if not (math.isfinite(a.render_every) and a.render_every >= 0):
        ap.error("--render-every must be a finite number >= 0")
    res = run(a.minutes, WorldParams(n_robots=a.robots, seed=a.seed), progress=True,
              render_every_s=a.render_every)
    md = table(res)
    print(md)
    st = res["stats"]
    print(f"board seers per second: mean {st['board_seers_mean']:.2f}, max {st['board_seers_max']} "
          f"(before the cap {st['board_seers_max_before_cap']}) of {a.robots}")
    if st.get("rendered_frames"):
        print(f"rendered frames {st['rendered_frames']}: {st.get('rendered_fixes', 0)} board fixes, "
              f"{st.get('rendered_sightings', 0)} sightings "
              f"({st.get('rendered_sightings_wrong_id', 0)} with a wrong id), "
              f"{st.get('rendered_rejected_tags', 0)} tags rejected")
    print(f"team: {st['team']}; update {st['team_update_ms_mean']:.2f} ms mean, "
          f"{st['team_update_ms_max']:.2f} ms max; wall {st['wall_s']:.0f} s")
    if a.out:
        out = Path(a.out)
        out.mkdir(parents=True, exist_ok=True)
        (out / "team_eval.md").write_text(md + "\n")
        (out / "team_eval.json").write_text(json.dumps(summary(res), indent=1))
        plot(res, out / "team_eval.png")
    return 0


if __name__ == "__main__":
    sys.exit(main())
