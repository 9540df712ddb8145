"""The native solver (_solve_kernel.c through solve_native) against the numpy reference
(solve_batch(native=False), which runs no C at all)."""
import dataclasses

import numpy as np
import pytest

from host.localizer import gn_native, p3p
from host.localizer import solve_native as sn
from host.localizer.intrinsics import THESIS_INTRINSICS
from host.localizer.refine import so3_exp
from host.localizer.solver import solve, solve_batch

from loc_synth import noisy_views

SKEWED = dataclasses.replace(THESIS_INTRINSICS, alpha_c=0.004,
                             kc=(-0.32, 0.14, 0.0021, -0.0017, -0.03))


@pytest.fixture(autouse=True)
def _native_allowed(monkeypatch):
    monkeypatch.delenv("MROBOT_NO_NATIVE", raising=False)
    assert gn_native.kernel() is not None


def _agree(a, b, pos_mm=1e-3):
    """Same decisions; values within what the numpy / C rounding differences (ulps,
    amplified near double roots of the quartic) allow."""
    for key in ("ok", "chosen", "selected_by", "global_start", "triple", "cand_valid"):
        assert np.array_equal(getattr(a, key), getattr(b, key)), key
    assert a.error == b.error
    ok = b.ok
    # positions: 1e-3 mm, or 1 % of the pose's own standard error where Gauss-Newton
    # stops at its step cap in a flat valley along the line of sight (there the rounding
    # differences move the stopping point)
    dpos = np.linalg.norm(a.position[ok] - b.position[ok], axis=1)
    sd = np.sqrt(np.trace(b.covariance[ok][:, :3, :3], axis1=1, axis2=2))
    assert np.all((dpos < pos_mm) | (dpos < 0.01 * sd))
    assert np.mean(dpos < pos_mm) > 0.99
    assert np.nanmax(np.abs(a.rotation[ok] - b.rotation[ok]), initial=0) < 1e-6
    assert np.array_equal(np.isnan(a.position), np.isnan(b.position))
    rp = np.abs(a.reprojection_px - b.reprojection_px)
    assert np.nanmax(rp, initial=0) < 1e-5
    assert np.array_equal(np.isnan(a.reprojection_px), np.isnan(b.reprojection_px))
    ru = np.abs(a.runner_up_px - b.runner_up_px)
    assert np.nanmax(ru, initial=0) < 1e-4
    scale = np.abs(b.covariance[ok]).max(axis=(1, 2))[:, None, None]
    assert np.all(np.abs(a.covariance[ok] - b.covariance[ok]) <= 1e-4 * scale)
    assert np.all(np.isnan(a.covariance[~ok])) and np.all(np.isnan(b.covariance[~ok]))
    v = b.cand_valid
    assert np.nanmax(np.abs(a.cand_position[v] - b.cand_position[v]), initial=0) < 1e-2
    assert np.nanmax(np.abs(a.cand_reprojection[v] - b.cand_reprojection[v]), initial=0) < 1e-4


@pytest.mark.parametrize("intr", [THESIS_INTRINSICS, SKEWED], ids=["thesis", "skewed"])
@pytest.mark.parametrize("k", [4, 5, 7])
def test_batch_matches_numpy(intr, k):
    W, P = noisy_views(intr, 300, k, 70 + k, 0.0, 0.0, sigma=0.5)[:2]
    a = solve_batch(intr, W, P, sigma_px=0.5)
    b = solve_batch(intr, W, P, sigma_px=0.5, native=False)
    _agree(a, b)
    assert a.ok.sum() >= 290
    if k == 4:                                      # the SQPnP retry path is exercised
        assert a.global_start.sum() >= 1


def test_batch_without_refinement_matches_numpy():
    W, P = noisy_views(THESIS_INTRINSICS, 200, 4, 5, 0.0, 0.0)[:2]
    a = solve_batch(THESIS_INTRINSICS, W, P, refine=False)
    b = solve_batch(THESIS_INTRINSICS, W, P, refine=False, native=False)
    _agree(a, b)


def test_three_landmarks_with_priors_match_numpy():
    W, P, _, _, Rt, Ct = noisy_views(THESIS_INTRINSICS, 300, 3, 9, 0.0, 0.0)
    rng = np.random.default_rng(1)
    pos = Ct + 150.0 * rng.normal(size=Ct.shape) / np.sqrt(3)
    rot = Rt @ so3_exp(np.deg2rad(3.0) * rng.normal(size=(len(Rt), 3)) / np.sqrt(3))
    for priors in ({"position": pos, "rotation": rot},
                   {"position": pos, "sigma_mm": 50.0},
                   [None if i % 3 == 0 else {"rotation": rot[i], "sigma_deg": 2.0}
                    for i in range(len(W))]):
        a = solve_batch(THESIS_INTRINSICS, W, P, priors=priors, sigma_px=0.5)
        b = solve_batch(THESIS_INTRINSICS, W, P, priors=priors, sigma_px=0.5, native=False)
        _agree(a, b)
        assert (a.selected_by == 2).sum() > 100
        no_prior = np.array([isinstance(priors, list) and priors[i] is None
                             for i in range(len(W))])
        assert np.array_equal(a.selected_by == 3, no_prior & (a.n_candidates > 1))
    # no prior: every multi-root pose is ambiguous, with its candidates reported
    a = solve_batch(THESIS_INTRINSICS, W, P)
    b = solve_batch(THESIS_INTRINSICS, W, P, native=False)
    _agree(a, b)
    assert (a.selected_by == 3).sum() > 200 and "ambiguous: 2 candidate" in " ".join(a.error)


def test_bad_inputs_match_numpy():
    W, P = noisy_views(THESIS_INTRINSICS, 12, 4, 3, 0.0, 0.0)[:2]
    W, P = W.copy(), P.copy()
    W[0, 1, 2] = np.nan                               # world not finite
    P[1, 0, 0] = np.inf                               # pixels not finite
    P[2, 3] = [1e5, -1e5]                             # cannot be undistorted
    W[3] = [[0, 0, 0], [100, 0, 0], [200, 0, 0], [300, 0, 0]]   # collinear
    W[4, 1] = W[4, 0]                                 # coincident
    P[5] = P[5, [0, 0, 0, 0]] + [[0, 0], [5, 0], [0, 5], [5, 5]]   # no consistent pose
    a = solve_batch(THESIS_INTRINSICS, W, P)
    b = solve_batch(THESIS_INTRINSICS, W, P, native=False)
    _agree(a, b)
    assert not a.ok[:4].any() and a.ok[6:].all()
    assert a.error[0].startswith("world") and a.error[1].startswith("pixels")
    assert "undistorted" in a.error[2] and "collinear" in a.error[3]


@pytest.mark.parametrize("seed", [1, 2])
def test_per_frame_solve_matches_numpy(seed):
    W, P, _, _, Rt, Ct = noisy_views(SKEWED, 60, 4, seed, 0.0, 0.0)
    n_global = 0
    for i in range(len(W)):
        prior = {"position": Ct[i] + 30.0, "rotation": Rt[i]} if i % 2 else None
        a = solve(SKEWED, W[i], P[i], prior=prior, sigma_px=0.5)
        b = solve(SKEWED, W[i], P[i], prior=prior, sigma_px=0.5, native=False)
        assert (a.ok, a.selected_by, a.chosen, a.triple, a.error, a.global_start) == \
               (b.ok, b.selected_by, b.chosen, b.triple, b.error, b.global_start)
        assert len(a.candidates) == len(b.candidates)
        assert np.abs(a.position - b.position).max() < 1e-3
        assert np.abs(a.covariance - b.covariance).max() <= 1e-4 * np.abs(b.covariance).max()
        for ca, cb in zip(a.candidates, b.candidates):
            assert np.abs(ca.position - cb.position).max() < 1e-2
        n_global += a.global_start
    da = solve(SKEWED, W[0], P[0]).to_dict()
    assert set(da) == set(solve(SKEWED, W[0], P[0], native=False).to_dict())


def test_per_frame_results_are_independent_arrays():
    W, P = noisy_views(THESIS_INTRINSICS, 2, 4, 4, 0.0, 0.0)[:2]
    a = solve(THESIS_INTRINSICS, W[0], P[0])
    pos = a.position.copy()
    solve(THESIS_INTRINSICS, W[1], P[1])
    assert np.array_equal(a.position, pos)


def test_quartic_matches_numpy_and_flags_the_companion_cases():
    fn = gn_native.kernel()
    rng = np.random.default_rng(0)
    n = 20000
    roots = rng.normal(size=(n // 2, 4)) * 10 ** rng.uniform(-3, 3, (n // 2, 4))
    coef = np.concatenate([np.stack([np.poly(r) for r in roots]),
                           rng.normal(size=(n // 2, 5)) * 10 ** rng.uniform(-8, 8, (n // 2, 5))])
    coef = np.ascontiguousarray(coef)
    v, nf, st = np.empty((n, 4)), np.empty((n, 4)), np.empty(n)
    fn.quartic(n, coef.ctypes.data, v.ctypes.data, nf.ctypes.data, st.ctypes.data)
    # numpy's own test: which quartics does it hand to the companion matrix?
    scale = np.max(np.abs(coef), axis=-1, keepdims=True)
    c = coef / scale
    x = p3p._quartic_ferrari(c)
    val = np.abs((((c[:, :1] * x + c[:, 1:2]) * x + c[:, 2:3]) * x + c[:, 3:4]) * x + c[:, 4:])
    ax = np.abs(x)
    size = ((((np.abs(c[:, :1]) * ax + np.abs(c[:, 1:2])) * ax + np.abs(c[:, 2:3])) * ax
             + np.abs(c[:, 3:4])) * ax + np.abs(c[:, 4:]))
    bad = (np.abs(c[:, 0]) > 1e-12) & ~np.all(val <= 1e-8 * size, axis=-1)
    assert bad.sum() > 100
    # the two checks agree except on a few quartics right at the 1e-8 threshold
    assert np.mean((st != 0) == bad) > 0.999
    re, near = p3p.quartic_roots(coef)
    good = (st == 0) & ~bad
    assert np.mean(np.all((nf[good] != 0) == near[good], axis=1)) > 0.999
    both = good[:, None] & near & (nf != 0)
    assert np.all(np.abs(v - re)[both] <= 1e-6 * (1 + np.abs(re[both])))


def test_numpy_fallback_rows_round_trip():
    """Poses flagged for the numpy path are solved by it and spliced into the rows."""
    fn = gn_native.kernel()
    W, P = noisy_views(THESIS_INTRINSICS, 20, 4, 8, 0.0, 0.0)[:2]
    W, P = np.ascontiguousarray(W), np.ascontiguousarray(P)
    out = sn.solve_rows(fn, sn.cam_row(THESIS_INTRINSICS), W, P, None, 0.5)
    out[[3, 11], sn.O_FALLBACK] = 1
    out[[3, 11], sn.O_C:sn.O_C + 3] = 0.0            # spoil them: they must be redone
    sn.finish_fallbacks(out, W, P, lambda i: THESIS_INTRINSICS, None, 0.5, True, 1.5)
    a = sn.batch_from_rows(out, 4)
    b = solve_batch(THESIS_INTRINSICS, W, P, sigma_px=0.5, native=False)
    _agree(a, b)


def test_env_forces_numpy_path(monkeypatch):
    W, P = noisy_views(THESIS_INTRINSICS, 30, 4, 6, 0.0, 0.0)[:2]
    monkeypatch.setenv("MROBOT_NO_NATIVE", "1")
    a = solve_batch(THESIS_INTRINSICS, W, P)
    b = solve_batch(THESIS_INTRINSICS, W, P, native=False)
    assert np.array_equal(a.position, b.position, equal_nan=True)
    assert np.array_equal(a.covariance, b.covariance, equal_nan=True)
