import numpy as np
import pytest

from host.localizer.board import THESIS_BOARD as B
from host.localizer.error_analysis import true_pose
from host.localizer.intrinsics import THESIS_INTRINSICS as I
from host.localizer.refine import cramer_rao, project_world, rotation_angle
from host.localizer.solver import solve, solve_batch

from loc_synth import board_view, visible_markers


def _case(rng, n):
    while True:
        R, C = board_view(rng)
        vis = visible_markers(R, C)
        if len(vis) >= n:
            ids = list(rng.choice(vis, n, replace=False))
            W = B.world(ids)
            return R, C, W, project_world(I, W, R, C)


def _multi_root_cases(seed, n_landmarks, count, noise=0.0, margin_px=0.0):
    """Cases whose P3P triple has 2+ real roots, with at least one far from the truth.

    margin_px: with 4+ landmarks, keep only cases where the best wrong root, refined on
    noise-free pixels, still misses by this RMS (the extra landmark can decide).
    """
    rng = np.random.default_rng(seed)
    out = []
    while len(out) < count:
        R, C, W, px = _case(rng, n_landmarks)
        s = solve(I, W, px, refine=False)
        far = [np.linalg.norm(c.position - C) > 100 for c in s.candidates]
        if len(s.candidates) < 2 or not any(far):
            continue
        if margin_px and not solve(I, W, px).runner_up_px > margin_px:
            continue
        out.append((R, C, W, px + rng.normal(scale=noise, size=px.shape), s))
    return out


@pytest.mark.parametrize("dist", [2.0, 3.0, 4.0])
def test_known_thesis_pose_exact(dist):
    R, C = true_pose(dist)
    W = B.world(B.group(3, 1, 4))
    px = project_world(I, W, R, C)
    s = solve(I, W, px)
    assert s.ok, s.error
    assert np.linalg.norm(s.position - C) < 1e-6
    assert np.abs(s.rotation - R).max() < 1e-9
    assert np.abs(s.axis - R[2]).max() < 1e-9
    assert s.reprojection_px < 1e-6
    assert s.n_landmarks == 4 and s.covariance.shape == (6, 6)


def test_fourth_landmark_selects_true_root():
    cases = _multi_root_cases(11, 4, 40)
    nonfirst = 0
    for R, C, W, px, _ in cases:
        s = solve(I, W, px)
        assert s.ok and s.selected_by == "landmarks"
        assert np.linalg.norm(s.position - C) < 1e-3
        errs = [np.linalg.norm(c.position - C) for c in s.candidates]
        assert np.argmin(errs) == s.chosen
        nonfirst += s.chosen != 0
    # a selection that ignored the 4th landmark (e.g. always the first root) would fail
    assert nonfirst >= 5


def test_fourth_landmark_selects_true_root_with_noise():
    cases = _multi_root_cases(12, 4, 40, noise=0.5, margin_px=3.0)
    for R, C, W, px, _ in cases:
        s = solve(I, W, px, sigma_px=0.5)
        assert s.ok
        bound = np.sqrt(np.trace(s.covariance[:3, :3]))
        assert np.linalg.norm(s.position - C) < 6 * bound + 1.0


def test_prior_selects_true_root_with_three_landmarks():
    rng = np.random.default_rng(13)
    cases = _multi_root_cases(14, 3, 40)
    nonfirst = 0
    for R, C, W, px, s0 in cases:
        assert not s0.ok and s0.selected_by == "ambiguous" and "ambiguous" in s0.error
        off = rng.normal(size=3)
        prior_R = R @ _small_rotation(rng, np.deg2rad(3.0))
        prior = {"position": C + 150.0 * off / np.linalg.norm(off), "rotation": prior_R}
        s = solve(I, W, px, prior=prior)
        assert s.ok and s.selected_by == "prior"
        assert np.linalg.norm(s.position - C) < 1e-3
        nonfirst += s.chosen != 0
    assert nonfirst >= 5


def test_prior_really_drives_the_choice():
    R, C, W, px, s0 = _multi_root_cases(15, 3, 1)[0]
    wrong = max(s0.candidates, key=lambda c: np.linalg.norm(c.position - C))
    s = solve(I, W, px, prior={"position": wrong.position})
    assert s.ok and np.allclose(s.position, wrong.position)
    s = solve(I, W, px, prior={"rotation": R})           # rotation-only prior
    assert s.ok and np.linalg.norm(s.position - C) < 1e-3


def _small_rotation(rng, angle):
    from host.localizer.refine import so3_exp
    a = rng.normal(size=3)
    return so3_exp(angle * a / np.linalg.norm(a))


def test_camera_behind_landmark_plane_mirror_case():
    # camera on the -Z side of the board plane: the trilateration branch flips
    rng = np.random.default_rng(3)
    from host.localizer.error_analysis import look_rotation
    for _ in range(10):
        C = np.array([rng.uniform(-500, 500), rng.uniform(-500, 500), -rng.uniform(1500, 3000)])
        R = look_rotation(-C + rng.normal(size=3) * 20)
        W = B.world(B.group(2, 1, 4))
        s = solve(I, W, project_world(I, W, R, C))
        assert s.ok and np.linalg.norm(s.position - C) < 1e-4


def test_batch_matches_per_frame():
    rng = np.random.default_rng(4)
    cases = [_case(rng, 5) for _ in range(20)]
    W = np.stack([c[2] for c in cases])
    P = np.stack([c[3] for c in cases]) + rng.normal(scale=0.3, size=(20, 5, 2))
    b = solve_batch(I, W, P, sigma_px=0.3)
    for i in range(20):
        s = solve(I, W[i], P[i], sigma_px=0.3)
        assert s.ok == b.ok[i]
        assert np.allclose(s.position, b.position[i], atol=1e-9)
        assert np.allclose(s.covariance, b.covariance[i], rtol=1e-6, atol=1e-12)
        bound = cramer_rao(I, W[i], cases[i][0], cases[i][1], 0.3)[1]
        assert np.linalg.norm(b.position[i] - cases[i][1]) < 6 * bound


def test_covariance_matches_monte_carlo_spread():
    rng = np.random.default_rng(21)
    R, C = true_pose(3.0)
    W = B.world(B.group(2, 2, 4))
    px = project_world(I, W, R, C)
    sigma, n = 0.5, 1500
    P = px[None] + rng.normal(scale=sigma, size=(n,) + px.shape)
    b = solve_batch(I, W, P, sigma_px=sigma)
    assert b.ok.all()
    e = b.position - C
    emp = np.cov(e.T)
    pred = b.covariance[0, :3, :3]
    crb, pos_bound, _ = cramer_rao(I, W, R, C, sigma)
    # loose statistical checks (fixed seed): trace within 15 %, each axis std within 20 %
    assert 0.85 < np.trace(emp) / np.trace(pred) < 1.15
    assert np.all(np.abs(np.sqrt(np.diag(emp)) / np.sqrt(np.diag(crb[:3, :3])) - 1) < 0.2)
    assert abs(np.sqrt(np.mean(np.sum(e ** 2, 1))) / pos_bound - 1) < 0.1
    ang = rotation_angle(b.rotation, R)
    assert 0.8 < np.sqrt(np.mean(ang ** 2)) / np.sqrt(np.trace(crb[3:, 3:])) < 1.2


@pytest.mark.parametrize("world,pixels,match", [
    ([[0, 0, 0], [1, 0, 0]], [[1, 2], [3, 4]], "at least 3"),
    ([[0, 0, 0], [100, 0, 0], [200, 0, 0]], [[300, 200], [320, 200], [340, 200]], "collinear"),
    ([[0, 0, 0], [0, 0, 0], [0, 0, 0]], [[300, 200], [320, 200], [340, 210]], "collinear"),
    ([[0, 0, 0], [100, 0, 0], [0, 100, 0]], [[300, float("nan")], [320, 200], [340, 210]], "NaN"),
    ([[0, 0, float("inf")], [100, 0, 0], [0, 100, 0]], [[300, 1], [320, 200], [340, 210]], "NaN"),
    ([[0, 0, 0], [100, 0, 0], [0, 100, 0]], [[300, 1], [320, 200]], "points"),
    ([[0, 0], [100, 0], [0, 100]], [[300, 1], [320, 200], [1, 2]], "world"),
    ("abc", [[1, 2]], "bad input|world"),
    ([[0, 0, 0], [100, 0, 0], [0, 100, 0]], [[1e9, 1e9], [320, 200], [340, 210]], "undistort"),
    ([[0, 0, 0], [100, 0, 0], [0, 100, 0]], [[320, 200], [320, 200], [320, 200]], ""),
])
def test_degenerate_input_gives_error_not_exception(world, pixels, match):
    s = solve(I, world, pixels)
    assert s.ok is False
    assert s.error
    if match:
        import re
        assert re.search(match, s.error), s.error
    d = s.to_dict()
    assert d["ok"] is False and d["position"] is None


def test_batch_isolates_bad_poses():
    R, C = true_pose(2.5)
    W = B.world(B.group(1, 3, 4))
    px = project_world(I, W, R, C)
    P = np.stack([px, px, px])
    P[1, 2, 0] = np.nan
    b = solve_batch(I, W, P)
    assert list(b.ok) == [True, False, True]
    assert "NaN" in b.error[1] and b.error[0] == ""
    assert np.isnan(b.position[1]).all()


def test_global_start_fallback_path():
    """With sigma_px far below the real noise every pose looks suspicious and gets the
    SQPnP start; results must stay right and never get worse in reprojection."""
    rng = np.random.default_rng(31)
    cases = [_case(rng, 4) for _ in range(30)]
    W = np.stack([c[2] for c in cases])
    P = np.stack([c[3] for c in cases]) + rng.normal(scale=0.5, size=(30, 4, 2))
    normal = solve_batch(I, W, P, sigma_px=0.5)
    forced = solve_batch(I, W, P, sigma_px=1e-6)
    assert forced.global_start.any()
    assert np.all(forced.reprojection_px <= normal.reprojection_px + 1e-9)
    assert forced.ok.all() and np.all(forced.chosen >= 0)
    from host.localizer.solver import _sqpnp_starts
    clean = np.stack([c[3] for c in cases])
    R2, C2 = _sqpnp_starts(I, W, clean)
    assert np.abs(C2 - np.stack([c[1] for c in cases])).max() < 1e-3
