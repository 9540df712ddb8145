"""Calibration from rendered checkerboards with known intrinsics."""
import json
import subprocess
import sys

import cv2
import numpy as np
import pytest

from host.localizer import intrinsics as im
from host.localizer.calibrate import calibrate, find_corners
from sim.camera.render import checkerboard_target, checker_corners, look_at, project_world, render

TRUE = im.Intrinsics(fc=(820.0, 815.0), cc=(328.0, 236.0), kc=(-0.28, 0.12, 0.0008, -0.0011, 0.0),
                     width=640, height=480, id="truth")
TARGET = checkerboard_target((9, 7), 30.0)
CENTRE = np.array([150.0, 120.0, 0.0])


def views(n=14, seed=5):
    rng = np.random.default_rng(seed)
    out = []
    for k in range(n):
        tilt = np.deg2rad(rng.uniform(10, 40))
        az = rng.uniform(0, 2 * np.pi)
        dist = rng.uniform(500, 640)
        pos = CENTRE + dist * np.array([np.sin(tilt) * np.cos(az), np.sin(tilt) * np.sin(az), np.cos(tilt)])
        aim = CENTRE + np.r_[rng.uniform(-20, 20, 2), 0.0]
        out.append(look_at(pos, aim, roll_deg=rng.uniform(-25, 25)))
    return out


@pytest.fixture(scope="module")
def images():
    return [render(TARGET, TRUE, p, blur_sigma=0.6, noise_sigma=1.5, rng=i) for i, p in enumerate(views())]


def test_corners_subpixel(images):
    p = views()[0]
    c = find_corners(images[0], (8, 6))
    assert c is not None
    t = project_world(TRUE, p, checker_corners(TARGET))
    d = np.linalg.norm(c[:, None] - t[None], axis=2).min(axis=1)
    assert np.sqrt(np.mean(d ** 2)) < 0.1


def test_recovers_known_intrinsics(images):
    res = calibrate(images, (8, 6), 30.0, intr_id="cam0")
    i = res.intrinsics
    assert len(res.used) >= 11
    assert res.rms_px < 0.2
    assert np.allclose(i.fc, TRUE.fc, rtol=0.005)
    assert np.allclose(i.cc, TRUE.cc, atol=3.0)
    assert abs(i.kc[0] - TRUE.kc[0]) < 0.02 and abs(i.kc[1] - TRUE.kc[1]) < 0.08
    assert np.all(np.abs(np.array(i.kc[2:4]) - TRUE.kc[2:4]) < 0.002)
    assert i.kc[4] == 0.0
    # reported uncertainties are positive and cover the actual errors
    assert all(e > 0 for e in i.fc_error + i.cc_error)
    assert np.all(np.abs(np.array(i.fc) - TRUE.fc) < np.array(i.fc_error) + 1.0)


def test_cli_writes_intrinsics_file(images, tmp_path, py_env, repo_root):
    for k, img in enumerate(images[:8]):
        cv2.imwrite(str(tmp_path / f"c{k:02d}.png"), img)
    cv2.imwrite(str(tmp_path / "blank.png"), np.full((480, 640), 200, np.uint8))
    out = tmp_path / "cam.json"
    r = subprocess.run([sys.executable, "-m", "host.localizer", "calibrate", "--squares", "9x7",
                        "--square-mm", "30", "--id", "cam0", "--out", str(out), str(tmp_path / "*.png")],
                       capture_output=True, text=True, env=py_env, cwd=repo_root, timeout=120)
    assert r.returncode == 0, r.stderr
    assert "skipped" in r.stdout and "blank.png" in r.stdout
    d = json.loads(out.read_text())
    for k in ("fc", "cc", "alpha_c", "kc", "fc_error", "cc_error", "kc_error"):
        assert k in d
    i = im.load(out)
    assert i.id == "cam0" and abs(i.fc[0] - TRUE.fc[0]) < 0.02 * TRUE.fc[0]


def test_too_few_views_is_an_error():
    blank = np.full((480, 640), 200, np.uint8)
    with pytest.raises(ValueError, match="at least 3"):
        calibrate([blank, blank, None], (8, 6), 30.0)
