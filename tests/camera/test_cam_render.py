"""Renderer geometry and anti-aliasing; simulated camera publisher; rendered error analysis."""
import math

import cv2
import lcm
import numpy as np

import lcmtypes
from mrobot_common import channels
from mrobot_common.lcmbus import Bus
from host.localizer import error_analysis
from host.localizer.detect import detect_markers
from host.localizer.fusion import Rig
from host.localizer.intrinsics import THESIS_INTRINSICS as I
from sim.camera.error_provider import RenderedPixels
from sim.camera.publish import CameraSim
from sim.camera.render import Target, board_target, pose_from_axis, project_world, ray_map, render


def test_ray_map_inverts_the_distortion():
    xn, yn = ray_map(I, 640, 480)
    pts = np.stack([xn[::37, ::41].ravel(), yn[::37, ::41].ravel(), np.ones(xn[::37, ::41].size)], 1)
    px = I.project(pts)
    v, u = np.mgrid[0:480:37, 0:640:41]
    assert np.max(np.abs(px - np.stack([u.ravel(), v.ravel()], 1))) < 1e-6


def test_disc_coverage_is_analytic():
    """Summed darkness of a fronto-parallel disc equals its area in pixels x contrast."""
    f = 800.0
    intr = I.undistorted().__class__(fc=(f, f), cc=(320.0, 240.0), width=640, height=480)
    t = Target(paper=(-500, -500, 500, 500), discs=np.array([[3.3, -1.7]]), disc_radius_mm=20.0,
               white=200.0, black=40.0)
    img = render(t, intr, pose_from_axis((0, 0, 1000.0), (0, 0, -1))).astype(float)
    dark = (200.0 - img).sum() / 160.0
    r_px = 20.0 * f / 1000.0
    assert abs(dark - math.pi * r_px ** 2) / (math.pi * r_px ** 2) < 0.01
    # and the darkness centroid is the projected centre
    w = 200.0 - img
    v, u = np.mgrid[0:480, 0:640]
    c = np.array([(w * u).sum() / w.sum(), (w * v).sum() / w.sum()])
    truth = project_world(intr, pose_from_axis((0, 0, 1000.0), (0, 0, -1)), np.array([[3.3, -1.7, 0.0]]))[0]
    assert np.linalg.norm(c - truth) < 0.01


def test_behind_camera_and_noise_seed():
    pose = pose_from_axis((0, 0, 1500.0), (0, 0, 1.0))          # looking away from the board
    img = render(board_target(), I, pose)
    assert np.all(img == 110)
    pose = pose_from_axis((0, -1500, 1500.0), (0, 0.7, -0.7))
    a = render(board_target(), I, pose, noise_sigma=3, rng=5)
    b = render(board_target(), I, pose, noise_sigma=3, rng=5)
    c = render(board_target(), I, pose, noise_sigma=3, rng=6)
    assert np.array_equal(a, b) and not np.array_equal(a, c)


def test_camera_sim_follows_ground_truth():
    lc = lcm.LCM("memq://")
    bus = Bus(lc)
    cam = CameraSim(bus, 3, I, Rig(), fmt="png", seed=1)
    got = []
    bus.subscribe(channels.channel("CAMERA_FRAME", 3), lambda ch, m: got.append(m), lcmtypes.camera_frame_t)
    cam.tick()
    bus.drain(0.0)
    assert got == []                                             # no ground truth yet
    gt = lcmtypes.sim_ground_truth_t()
    gt.utime, gt.n = 1_700_000_000_000_000, 2
    gt.robot_id, gt.x_m, gt.y_m, gt.theta_rad = [2, 3], [0.0, 1.5], [0.0, 0.0], [0.0, math.pi / 2]
    gt.v_mps, gt.omega_radps, gt.radius_m = [0.0] * 2, [0.0] * 2, [0.2] * 2
    bus.publish(channels.channel("SIM_GROUND_TRUTH"), gt)
    bus.drain(0.0)
    cam.tick()
    bus.drain(0.0)
    assert len(got) == 1 and got[0].utime == gt.utime and got[0].robot_id == 3
    img = cv2.imdecode(np.frombuffer(got[0].data, np.uint8), cv2.IMREAD_GRAYSCALE)
    assert len(detect_markers(img)) >= 36


def test_rendered_error_analysis_beats_thesis_noise():
    prov = RenderedPixels(blur_sigma=0.7, noise_sigma=2.0, seed=3)
    res = error_analysis.run_analysis(sigma_px=0.05, trials=3, seed=1, provider=prov,
                                      distances=(2.0,), n_landmarks=(3,))
    assert prov.images == 3 and prov.failed == 0
    assert prov.detection_rms_px() < 0.1
    for c in (1, 2, 3):
        s = res.std(3, 2.0, c)
        assert np.all(np.isfinite(s)) and s[0] < 2.0 and s[2] < 2.0   # mm, vs 5-11 mm in the thesis
