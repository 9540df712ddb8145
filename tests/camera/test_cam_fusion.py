"""Odometry + camera fusion over a 10-minute simulated run (memq://, FakeClock)."""
import math

import numpy as np
import pytest

from host.localizer.fusion import PoseFilter, Rig, compose, wrap

import cam_fusion_sim as fusion_sim


@pytest.fixture(scope="module")
def run():
    return fusion_sim.run()


def test_fused_error_bounded_while_odometry_drifts(run):
    s = fusion_sim.summary(run)
    assert s["odom_err_end_m"] > 1.5                     # raw odometry has drifted away
    assert s["fused_max_m"] < 0.2                        # fused stays bounded, incl. gaps
    assert s["fused_rms_cam_on_m"] < 0.03
    assert s["fused_heading_max_deg"] < 5.0
    # not growing: the last 100 s are no worse than twice the first 100 s
    assert s["fused_max_last_100s_m"] < 2 * s["fused_max_first_100s_m"] + 0.02


def test_gate_rejects_wrong_identifications_only(run):
    s = fusion_sim.summary(run)
    assert s["outliers_injected"] >= 15
    assert s["camera_rejected"] == s["outliers_injected"]
    assert s["camera_updates"] > 400


def test_rendered_frames_go_through_the_whole_pipeline(run):
    s = fusion_sim.summary(run)
    assert s["rendered"] >= 8
    assert s["rendered_ok"] == s["rendered"]
    m = run["last_fused"]
    assert m is not None and m.robot_id == 1 and m.camera_updates > 400
    P = np.array(m.covariance).reshape(3, 3)
    assert np.all(np.linalg.eigvalsh(P) > 0)


def test_rig_round_trip():
    rig = Rig()
    for pose in [(1.2, -0.3, 0.4), (-2.0, 1.0, -2.5), (0.0, 1.5, math.pi)]:
        R, C = rig.camera_pose(pose)
        back, herr, tilt = rig.robot_pose(R, C)
        assert np.allclose(back[:2], pose[:2], atol=1e-9)
        assert abs(wrap(back[2] - pose[2])) < 1e-9
        assert abs(herr) < 1e-9 and tilt < 1e-6


def test_latency_compensation_carries_fix_forward():
    f = PoseFilter()
    f.initialise((0.0, 0.0, 0.0), sigma=(0.5, 0.5, 0.3))
    odom = np.zeros(3)
    for k in range(1, 21):                                # 2 s straight at 0.5 m/s
        odom = compose(odom, (0.05, 0.0, 0.0))
        f.odometry(k * 100_000, odom)
    # a perfect fix of where the robot was at t = 1.0 s (x = 0.5)
    assert f.correct(1_000_000, (0.5, 0.0, 0.0), np.diag([1e-6, 1e-6, 1e-8]))
    assert f.x[0] == pytest.approx(1.0, abs=1e-3)        # carried to t = 2.0 s


def test_gate_rejects_far_fix_and_counts():
    f = PoseFilter()
    f.initialise((0.0, 0.0, 0.0), sigma=(0.05, 0.05, 0.05))
    f.odometry(0, (0, 0, 0))
    assert not f.correct(0, (3.0, 0.0, 0.0), np.diag([1e-4, 1e-4, 1e-4]))
    assert f.camera_rejected == 1 and f.x[0] == 0.0
