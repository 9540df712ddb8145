"""Team localisation from ground truth: board fixes and sightings with their covariance,
the iSAM2 team smoother, outlier rejection, a robot that never sees a board."""
from __future__ import annotations

import math

import numpy as np
import pytest

from host.localizer.fusion import relative, wrap
from host.localizer.room_obs import board_fix, predict_tag_pixels, sighting_from_corners
from host.localizer.solver import solve
from host.localizer.team_smoother import TeamSmoother
from sim.camera.team_eval import run
from sim.camera.team_world import FORWARD_INTRINSICS as INTR, FORWARD_RIG as CAM, WorldParams, room_map

MAP = room_map()


def _facing_side(rel):
    return int(round(wrap(math.atan2(-rel[1], -rel[0]) - rel[2]) / (math.pi / 2))) % 4


def _board_pixels(pose, board_id, ids=None):
    rig = MAP.rig(board_id, CAM)
    R, C = rig.camera_pose(pose)
    ids = MAP.board.marker_ids() if ids is None else ids
    return ids, INTR.project((MAP.board.world(ids) - C) @ R.T)


def test_sighting_covariance_matches_its_errors():
    rng = np.random.default_rng(3)
    z = []
    for _ in range(300):
        x = rng.uniform(1.0, 5.0)                    # inside the field of view (+-22 deg)
        rel = np.array([x, x * rng.uniform(-0.3, 0.3), rng.uniform(-math.pi, math.pi)])
        side = _facing_side(rel)
        px = predict_tag_pixels(MAP, INTR, CAM, side, rel)
        s = sighting_from_corners(MAP, INTR, CAM, MAP.robots.tag_id(4, side),
                                  px + rng.normal(0, 0.5, px.shape), sigma_px=0.5)
        assert s.ok and s.target_id == 4 and s.side == side, s.error
        e = s.rel - rel
        e[2] = wrap(e[2])
        z.append(e / np.sqrt(np.diag(s.cov)))
    rms = np.sqrt(np.mean(np.square(z), axis=0))
    assert np.all((rms > 0.7) & (rms < 1.5)), rms


def test_board_fix_in_room_frame_and_unknown_board():
    pose = np.array([9.0, 5.3, 0.1])                 # 3 m in front of board 1 (x = 12 wall)
    ids, px = _board_pixels(pose, 1)
    f = board_fix(MAP, 1, INTR, CAM, ids, px, sigma_px=0.5)
    assert f.ok and np.allclose(f.pose, pose, atol=1e-6), (f.pose, f.error)
    g = board_fix(MAP, 9, INTR, CAM, ids, px)
    assert not g.ok and "not in the map" in g.error


def _smoother_with(poses):
    ts = TeamSmoother()
    for rid, p in poses.items():
        ts.odometry(rid, 0, np.zeros(3))
        ts.add_robot(rid, p, (0.05, 0.05, math.radians(2)), t_us=0)
    ts.tick(0)
    return ts


def _still(ts, poses, t_us):
    for rid in poses:
        ts.odometry(rid, t_us, np.zeros(3))


def test_wrong_robot_id_is_rejected():
    poses = {1: np.array([3.0, 5.0, 0.0]), 2: np.array([6.0, 5.5, 2.5]), 3: np.array([6.0, 3.8, 1.0])}
    ts = _smoother_with(poses)
    rng = np.random.default_rng(5)
    rel = relative(poses[1], poses[2])
    side = _facing_side(rel)
    px = predict_tag_pixels(MAP, INTR, CAM, side, rel) + rng.normal(0, 0.5, (4, 2))
    right = sighting_from_corners(MAP, INTR, CAM, MAP.robots.tag_id(2, side), px)
    wrong = sighting_from_corners(MAP, INTR, CAM, MAP.robots.tag_id(3, side), px)   # misread id
    assert right.ok and wrong.ok and wrong.target_id == 3
    _still(ts, poses, 1_000_000)
    ts.sighting(1, right.target_id, 1_000_000, right.rel, right.cov, tag="right")
    ts.sighting(1, wrong.target_id, 1_000_000, wrong.rel, wrong.cov, tag="wrong")
    ts.tick(1_000_000)
    assert dict(ts.decisions) == {"right": True, "wrong": False}
    assert ts.counters.sighting_rejected == 1 and ts.counters.sighting_accepted == 1


def test_wrong_board_id_and_wrong_root_are_rejected():
    pose = np.array([8.5, 4.6, -0.15])
    poses = {1: pose}
    ts = _smoother_with(poses)
    rng = np.random.default_rng(2)
    ids, px = _board_pixels(pose, 1)
    px = px + rng.normal(0, 0.5, px.shape)
    right = board_fix(MAP, 1, INTR, CAM, ids, px)
    wrong = board_fix(MAP, 2, INTR, CAM, ids, px)              # the tag misread as board 2
    assert right.ok and wrong.ok and np.hypot(*(wrong.pose - pose)[:2]) > 1.0
    # a wrong P3P root: three landmarks, the candidate that is not the truth
    three = [101, 105, 109]
    ids3, px3 = _board_pixels(pose, 1, three)
    sol = solve(INTR, MAP.board.world(ids3), px3, sigma_px=0.5)
    rig = MAP.rig(1, CAM)
    roots = [rig.robot_pose(c.rotation, c.position)[0] for c in sol.candidates]
    bad = max(roots, key=lambda z: np.hypot(*(z - pose)[:2]))
    assert len(roots) >= 2 and np.hypot(*(bad - pose)[:2]) > 0.3
    _still(ts, poses, 1_000_000)
    ts.board_fix(1, 1_000_000, right.pose, right.cov, 1, tag="right")
    ts.board_fix(1, 1_000_000, wrong.pose, wrong.cov, 2, tag="wrong board")
    ts.board_fix(1, 1_000_000, bad, right.cov, 1, tag="wrong root")
    ts.tick(1_000_000)
    assert dict(ts.decisions) == {"right": True, "wrong board": False, "wrong root": False}
    est, cov, _ = ts.estimate(1)
    assert np.hypot(*(est - pose)[:2]) < 0.02 and cov[0, 0] < 0.02 ** 2


def test_robot_that_never_sees_a_board_is_localised_through_the_others():
    p = WorldParams(n_robots=5, size_m=(9.0, 8.0), blind=(1,), heading_drift=0.01,
                    scale_err=0.05, seed=4)
    res = run(minutes=3.0, params=p)
    st, rms = res["stats"], res["rms"]
    assert st["fixes_per_robot"][1] == 0                     # robot 1 never had a board fix
    assert sum(st["fixes_per_robot"].values()) > 20          # the others did
    assert rms["odometry"][1] > 0.15 and rms["ekf"][1] > 0.15, rms   # alone it drifts
    assert rms["team"][1] < 0.1, rms                         # the team keeps it
    assert max(rms["team"].values()) < 0.15, rms             # (3x the evaluation's drift)
    assert st["team_rejected_wrong_sight"] + st["team_rejected_wrong_board"] >= 1


def test_fixed_lag_smoother_keeps_a_bounded_window_and_the_accuracy():
    from host.localizer.team_smoother import TeamParams
    from sim.camera.team_world import World
    world = World(WorldParams(n_robots=4, size_m=(8.0, 7.0), seed=2))
    full, lag = TeamSmoother(), TeamSmoother(TeamParams(lag_s=10.0))
    for ts in (full, lag):
        for r in world.robots:
            ts.odometry(r.rid, 0, r.odom)
            ts.add_robot(r.rid, r.truth, t_us=0)
    errs = {"full": [], "lag": []}
    for _ in range(60):
        for _ in range(10):
            world.step()
            t_us = int(round(world.t * 1e6))
            for r in world.robots:
                full.odometry(r.rid, t_us, r.odom)
                lag.odometry(r.rid, t_us, r.odom)
        obs = world.observe()
        for ts in (full, lag):
            for rid, f, _ in obs.fixes:
                if f.ok:
                    ts.board_fix(rid, t_us, f.pose, f.cov, f.board_id)
            for o, s, _ in obs.sightings:
                if s.ok:
                    ts.sighting(o, s.target_id, t_us, s.rel, s.cov)
            ts.tick(t_us)
        for r in world.robots:
            errs["full"].append(np.hypot(*(full.estimate(r.rid)[0] - r.truth)[:2]))
            errs["lag"].append(np.hypot(*(lag.estimate(r.rid)[0] - r.truth)[:2]))
    assert full.isam.calculateEstimate().size() == 4 * 60          # one node per robot per tick
    assert lag.isam.calculateEstimate().size() <= 4 * 13          # 10 s of nodes (+ margin)
    rms = {k: float(np.sqrt(np.mean(np.square(v)))) for k, v in errs.items()}
    assert rms["lag"] < 0.1 and abs(rms["lag"] - rms["full"]) < 0.02, rms
    with pytest.raises(ValueError, match="lag_s"):
        TeamSmoother(TeamParams(lag_s=float("nan")))
