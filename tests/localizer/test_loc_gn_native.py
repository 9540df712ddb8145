"""Native (C) Gauss-Newton kernel against the numpy implementation, and its fallback."""
import dataclasses
import logging
import subprocess
import sys
import threading

import numpy as np
import pytest

from host.localizer import gn_native
from host.localizer.gauss_newton import refine_gn, reprojection_cost
from host.localizer.intrinsics import THESIS_INTRINSICS

from loc_synth import noisy_views

# Strong distortion (all five coefficients) and a skewed pixel grid.
SKEWED = dataclasses.replace(THESIS_INTRINSICS, alpha_c=0.004,
                             kc=(-0.32, 0.14, 0.0021, -0.0017, -0.03))


def _views(intr, n, k, seed, off_mm, off_deg, sigma=0.5):
    return noisy_views(intr, n, k, seed, off_mm, off_deg, sigma, drop_nonfinite=True)[:4]


def _agree(intr, W, P, R0, C0, **kw):
    a = refine_gn(intr, W, P, R0, C0, **kw)
    b = refine_gn(intr, W, P, R0, C0, native=False, **kw)
    ok = np.isfinite(b[2])
    assert np.array_equal(np.isfinite(a[2]), ok)
    # 1e-9 px (relative to the residual for the few poses left hundreds of px off: there
    # the rounding of many ill-conditioned steps accumulates, ~1e-11 relative)
    rms_a = np.sqrt(a[2][ok] / W.shape[1])
    rms_b = np.sqrt(b[2][ok] / W.shape[1])
    assert np.all(np.abs(rms_a - rms_b) < 1e-9 * np.maximum(1.0, rms_b))
    with np.errstate(invalid="ignore"):
        rms_r = np.sqrt(reprojection_cost(intr, W, P, a[0], a[1])[ok] / W.shape[1])
    assert np.all(np.abs(rms_r - rms_a) < 1e-9 * np.maximum(1.0, rms_b))
    for x, y, tol in ((a[1], b[1], 1e-6), (a[0], b[0], 1e-9)):      # mm; rotation
        assert np.array_equal(np.isnan(x), np.isnan(y))
        assert np.nanmax(np.abs(x - y)) < tol
    assert np.allclose(a[3], b[3], rtol=1e-7, atol=1e-9 * np.abs(b[3]).max())
    assert np.array_equal(a[3][~ok], b[3][~ok])
    return a, b


@pytest.fixture(autouse=True)
def _native_allowed(monkeypatch):
    monkeypatch.delenv("MROBOT_NO_NATIVE", raising=False)


def test_kernel_builds_and_loads():
    assert not gn_native.disabled()
    assert gn_native.kernel() is not None
    assert gn_native.library_path().exists()


@pytest.mark.parametrize("intr", [THESIS_INTRINSICS, SKEWED], ids=["thesis", "skewed"])
@pytest.mark.parametrize("k", [3, 4, 7])
def test_native_matches_numpy(intr, k):
    assert gn_native.kernel() is not None
    W, P, R0, C0 = _views(intr, 120, k, 10 + k, off_mm=30.0, off_deg=1.0)
    _agree(intr, W, P, R0, C0)
    # the other termination rules: only common steps, and a long tail
    _agree(intr, W, P, R0, C0, iterations=1, max_iterations=1)
    _agree(intr, W, P, R0, C0, iterations=0, max_iterations=25, step_px2=1e-12)


def test_native_matches_numpy_with_damping():
    """Starts far off: many first steps raise the cost and are rejected (damped)."""
    W, P, R0, C0 = _views(SKEWED, 200, 4, 3, off_mm=900.0, off_deg=25.0)
    c0 = reprojection_cost(SKEWED, W, P, R0, C0)
    _, _, c1, _ = refine_gn(SKEWED, W, P, R0, C0, iterations=1, max_iterations=1, native=False)
    rejected = np.isfinite(c0) & (c1 == c0)
    assert rejected.sum() >= 5                         # the damping path is exercised
    a, b = _agree(SKEWED, W, P, R0, C0, max_iterations=30)
    assert np.all(a[2][rejected] < c0[rejected])       # and later damped steps succeed


@pytest.mark.parametrize("intr", [THESIS_INTRINSICS, SKEWED], ids=["thesis", "skewed"])
def test_native_reprojection_cost_matches_numpy(intr):
    W, P, R0, C0 = _views(intr, 150, 5, 31, off_mm=200.0, off_deg=5.0)
    C0[4] = -C0[4]                                     # behind the camera -> NaN
    C0[9, 0] = np.nan
    with np.errstate(invalid="ignore"):
        a = reprojection_cost(intr, W, P, R0, C0)
        b = reprojection_cost(intr, W, P, R0, C0, native=False)
    assert np.array_equal(np.isnan(a), np.isnan(b)) and np.isnan(a[4]) and np.isnan(a[9])
    assert np.nanmax(np.abs(a - b) / b) < 1e-12
    assert np.sum(np.isfinite(a)) == 148


def test_bad_starts_give_nan_cost_and_zero_information():
    W, P, R0, C0 = _views(THESIS_INTRINSICS, 20, 4, 5, off_mm=20.0, off_deg=0.5)
    C0[3] = -C0[3]                                     # board behind the camera
    C0[7, 1] = np.nan
    P[11, 2, 0] = np.inf
    a, b = _agree(THESIS_INTRINSICS, W, P, R0, C0)
    for i in (3, 7, 11):
        assert np.isnan(a[2][i]) and np.all(a[3][i] == 0.0)
        assert np.array_equal(a[0][i], R0[i])
    assert np.all(np.isfinite(np.delete(a[2], [3, 7, 11])))


def test_env_forces_numpy_fallback(monkeypatch):
    W, P, R0, C0 = _views(SKEWED, 30, 5, 21, off_mm=30.0, off_deg=1.0)
    monkeypatch.setenv("MROBOT_NO_NATIVE", "1")
    assert gn_native.kernel() is None
    a = refine_gn(SKEWED, W, P, R0, C0)
    b = refine_gn(SKEWED, W, P, R0, C0, native=False)
    for x, y in zip(a, b):
        assert np.array_equal(x, y)


@pytest.mark.parametrize("cc", ["/nonexistent/bin/cc", "false"])
def test_bad_compiler_falls_back_with_a_warning(monkeypatch, tmp_path, caplog, cc):
    with pytest.raises(OSError):
        gn_native.load(build_dir=tmp_path, cc=cc)
    assert not gn_native.library_path(tmp_path).exists()
    assert list(tmp_path.iterdir()) == []              # no temporary left behind
    monkeypatch.setenv("MROBOT_NATIVE_DIR", str(tmp_path))
    monkeypatch.setattr(gn_native.LIB, "_state", {})
    monkeypatch.setenv("CC", cc)
    with caplog.at_level(logging.WARNING, logger="mrobot_common.native"):
        assert gn_native.kernel() is None
    assert any("using numpy" in r.getMessage() for r in caplog.records)
    W, P, R0, C0 = _views(THESIS_INTRINSICS, 10, 4, 2, off_mm=30.0, off_deg=1.0)
    a = refine_gn(THESIS_INTRINSICS, W, P, R0, C0)
    b = refine_gn(THESIS_INTRINSICS, W, P, R0, C0, native=False)
    for x, y in zip(a, b):
        assert np.array_equal(x, y)


def test_concurrent_builds_into_one_folder(tmp_path):
    errors, fns = [], []

    def build():
        try:
            fns.append(gn_native.load(build_dir=tmp_path))
        except Exception as e:                         # noqa: BLE001 - reported below
            errors.append(e)
    threads = [threading.Thread(target=build) for _ in range(3)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert not errors and len(fns) == 3
    assert [p.name for p in tmp_path.iterdir()] == [gn_native.library_path(tmp_path).name]


def test_build_cli():
    res = subprocess.run([sys.executable, "-m", "host.localizer.gn_native", "--build"],
                         capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    assert str(gn_native.library_path()) in res.stdout


def test_solve_batch_same_with_either_path(monkeypatch):
    from host.localizer.solver import solve_batch
    W, P, _, _ = _views(THESIS_INTRINSICS, 150, 4, 41, off_mm=0.0, off_deg=0.0)
    a = solve_batch(THESIS_INTRINSICS, W, P, sigma_px=0.5)
    monkeypatch.setenv("MROBOT_NO_NATIVE", "1")
    b = solve_batch(THESIS_INTRINSICS, W, P, sigma_px=0.5)
    assert np.array_equal(a.ok, b.ok) and a.ok.sum() >= 140
    assert np.array_equal(a.chosen, b.chosen) and np.array_equal(a.global_start, b.global_start)
    assert np.nanmax(np.abs(a.position - b.position)) < 1e-6
    assert np.nanmax(np.abs(a.reprojection_px - b.reprojection_px)) < 1e-9
    assert np.allclose(a.covariance[a.ok], b.covariance[b.ok], rtol=1e-6, atol=0)
