"""The native blob refinement of detect_markers (_detect_kernel.c) against the
numpy / OpenCV reference (native=False), on rendered frames and on images made to hit
every rejection rule."""
import cv2
import numpy as np
import pytest

from host.localizer import gn_native, thesis_data
from host.localizer.detect import DetectParams, detect_markers
from host.localizer.intrinsics import THESIS_INTRINSICS as I
from sim.camera.render import board_target, pose_from_axis, render

TARGET = board_target()


@pytest.fixture(autouse=True)
def _native_allowed(monkeypatch):
    monkeypatch.delenv("MROBOT_NO_NATIVE", raising=False)
    assert gn_native.kernel() is not None


def _same(img, params=None):
    a = detect_markers(img, params)
    b = detect_markers(img, params, native=False)
    assert len(a) == len(b) and a.n_rejected_shape == b.n_rejected_shape
    assert a.n_components == b.n_components
    for key in ("centres", "areas", "axes", "angles", "contrast"):
        x, y = getattr(a, key), getattr(b, key)
        assert x.shape == y.shape
        assert np.all(np.abs(x - y) <= 1e-9 * np.maximum(1.0, np.abs(y))), key
    return a


def _pose(d, g):
    _, pos, ax = thesis_data.POSES[d][g - 1]
    return pose_from_axis(pos, ax)


@pytest.mark.parametrize("d", thesis_data.DISTANCES)
def test_rendered_frames_match(d):
    for g, blur, noise in ((1, 0.0, 0.0), (5, 0.7, 2.0), (9, 1.2, 5.0)):
        img = render(TARGET, I, _pose(d, g), blur_sigma=blur, noise_sigma=noise, rng=g)
        assert len(_same(img)) >= 36
        _same(img, DetectParams(threshold="otsu"))


def test_every_rejection_rule_matches():
    rng = np.random.default_rng(3)
    img = np.full((240, 320), 200, np.uint8)
    cv2.circle(img, (40, 40), 9, 30, -1)                          # a disc: accepted
    cv2.rectangle(img, (80, 37), (112, 43), 30, -1)                # a cross: ellipse test
    cv2.rectangle(img, (93, 24), (99, 56), 30, -1)
    cv2.fillPoly(img, [np.array([[20, 200], [50, 200], [20, 230]])], 30)   # a triangle
    cv2.circle(img, (150, 40), 9, 182, -1)                          # faint: contrast
    cv2.circle(img, (200, 40), 12, 30, -1)                          # two merged discs
    cv2.circle(img, (218, 40), 12, 30, -1)
    cv2.circle(img, (2, 120), 6, 30, -1)                            # touches the border
    cv2.ellipse(img, (60, 150), (14, 6), 30, 0, 360, 40, -1)        # an ellipse
    cv2.circle(img, (120, 150), 3, 30, -1)                          # small: no shape test
    img[100:230, 240:318] = 40                                      # big dark area
    cv2.circle(img, (279, 165), 8, 210, -1)                         # light blob in it
    img = np.clip(img + rng.normal(0, 3, img.shape), 0, 255).astype(np.uint8)
    a = _same(img)
    assert a.n_rejected_shape >= 3 and len(a) >= 3
    for blk in (5, 15, 41):
        _same(img, DetectParams(block_px=blk, min_contrast=10.0, shape_test_min_area=30))


def test_colour_and_strided_images_match():
    img = render(TARGET, I, _pose(3.0, 2), blur_sigma=0.7, noise_sigma=2.0, rng=4)
    bgr = cv2.cvtColor(img, cv2.COLOR_GRAY2BGR)
    assert np.array_equal(_same(bgr).centres, detect_markers(img).centres)
    big = np.zeros((img.shape[0], img.shape[1] + 37), np.uint8)
    big[:, 5:5 + img.shape[1]] = img
    view = big[:, 5:5 + img.shape[1]]                              # not contiguous
    assert np.allclose(_same(view).centres, detect_markers(img).centres, atol=1e-12)


def test_env_forces_the_reference(monkeypatch):
    img = render(TARGET, I, _pose(2.5, 3), blur_sigma=0.7, noise_sigma=2.0, rng=1)
    monkeypatch.setenv("MROBOT_NO_NATIVE", "1")
    a = detect_markers(img)
    b = detect_markers(img, native=False)
    assert np.array_equal(a.centres, b.centres)
