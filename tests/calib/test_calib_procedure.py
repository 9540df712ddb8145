"""The Ch. 2.2 procedure against miscalibrated simulated robots (real arcosd core, real
pty link, fake clock): from ground truth, from scripted operator answers and from
camera fixes; afterwards the robot is checked over 3 m and 180 deg against the
simulator's truth, independently of the tool's own figures."""
import math

import numpy as np
import pytest

import lcmtypes
from calib_rig import SimRig
from onboard import calib_math as cm
from onboard import calibration_store as store
from onboard.calib_reference import CameraReference, OperatorQuit, OperatorReference, TruthReference
from onboard.calibrate import Calibrator, Options, saved_record, take_fraction
from sim.arcos import build_config

THESIS_CASE = {"tick_scale_error": 0.03, "wheel_imbalance": 0.01, "track_error": 0.02}


def true_pose(rig):
    f = rig.fleet
    return float(f.x[0]) * 1000, float(f.y[0]) * 1000, float(f.th[0])


def check_against_truth(rig, distance_mm=3000.0):
    """Drive 3 m and turn 180 deg with the calibrated values: odometry vs truth."""
    c = rig.client
    a = 0.5 * c.config.trans_decel_mmps2
    start, t0 = c.wait_at_rest(), true_pose(rig)
    c.drive_straight(distance_mm, 300.0, a)
    end, t1 = c.wait_at_rest(), true_pose(rig)
    odo = cm.relative((start.x_m * 1000, start.y_m * 1000, start.theta_rad),
                      (end.x_m * 1000, end.y_m * 1000, end.theta_rad))
    true = cm.relative(t0, t1)
    linear = math.hypot(odo.x_mm - true.x_mm, odo.y_mm - true.y_mm) * 3000 / odo.path_mm()
    c.turn(math.pi, math.radians(30), math.radians(50))
    c.wait_at_rest()
    odo_turn = c.turned_rad
    true_turn = odo_turn + math.remainder(true_pose(rig)[2] - t1[2] - odo_turn, 2 * math.pi)
    rot = abs(math.degrees(true_turn - odo_turn)) * math.pi / abs(odo_turn)
    return linear, rot, odo, true


def calibrate(rig, ref, **opts):
    cal = Calibrator(rig.client, ref, Options(**opts), say=lambda text: None)
    return cal, cal.run()


def test_thesis_case_from_ground_truth(tmp_path):
    """TicksMM off 3 %, 1 % wheel-size imbalance, RevCount off 2 % (true track 2 % wide)."""
    rig = SimRig(THESIS_CASE)
    try:
        assert rig.up()
        cal, res = calibrate(rig, TruthReference(rig.client, 0))
        f = rig.fleet
        assert res.within_bounds, res.reason
        assert res.start_values == {"ticks_mm": 128, "drift_factor": 0, "rev_count": 16570}
        # against the simulator's hidden truth: TicksMM = left wheel's ticks per mm,
        # DriftFactor = 8192 (tpm_L / tpm_R - 1), RevCount = pi tpm_L B / 8
        assert res.values["ticks_mm"] == round(float(f.tpm_left[0]))            # 131
        assert abs(res.values["drift_factor"] - 8192 * (f.tpm_left[0] / f.tpm_right[0] - 1)) < 3
        rc_true = math.pi * f.tpm_left[0] * f.track_true[0] / 8
        assert abs(res.values["rev_count"] - rc_true) / rc_true < 0.002
        assert res.residual["linear_mm_per_3m"] < 10 and abs(res.residual["rotation_deg_per_180"]) < 0.9
        # the firmware runs with them, and so does arcosd's odometry
        assert (int(f.ticks_mm[0]), int(f.drift[0]), int(f.rev_count[0])) == tuple(
            res.values[k] for k in ("ticks_mm", "drift_factor", "rev_count"))
        linear, rot, odo, true = check_against_truth(rig)
        print(f"after calibration: 3 m straight, odometry vs truth {linear:.1f} mm; "
              f"180 deg turn {rot:.3f} deg; values {res.values}")
        assert linear < 10.0 and rot < 0.9
        # saved with date, values, residuals and reference
        p = store.save(tmp_path, saved_record(rig.client, "truth", res, rig.clock))
        c = store.load(p, 0)
        assert c.values == res.values and c.reference == "truth" and c.within_bounds
        assert c.residual["linear_mm_per_3m"] == pytest.approx(res.residual["linear_mm_per_3m"])
        assert c.start == res.start_values and len(c.runs) == 4 * res.iterations
        assert c.saved_at.year >= 2023
    finally:
        rig.close()


def test_uncalibrated_robot_is_outside_the_bounds():
    """The same robot before calibration: the check above fails (the test can fail)."""
    rig = SimRig(THESIS_CASE)
    try:
        assert rig.up()
        linear, rot, _, _ = check_against_truth(rig)
        assert linear > 50 and rot > 5
    finally:
        rig.close()


SEEDS = range(1, 7)


def save_and_take_fraction(rig, res, calib_dir):
    """Save as the CLI does and let arcosd take the fractional TicksMM at once."""
    store.save(calib_dir, saved_record(rig.client, "truth", res, rig.clock))
    said = take_fraction(rig.client, res.odometry_ticks_mm)
    assert "now uses" in said, said
    oc = rig.client.odo_calib
    assert oc.ticks_mm_source == lcmtypes.odometry_calibration_t.SOURCE_SAVED_FRACTION
    assert oc.firmware_ticks_mm == res.values["ticks_mm"] == int(rig.fleet.ticks_mm[0])


@pytest.mark.parametrize("seed", SEEDS)
def test_seeded_robots_from_ground_truth(seed, tmp_path):
    """Robots with the simulator's seeded true errors (sigma 0.3 % imbalance, 1 % tick scale,
    1 % track). The firmware gets the nearest integer TicksMM; arcosd's odometry the
    fraction, so every robot reaches the bounds, also those whose integer floor
    (ticks_mm_floor of the true ticks/mm: seed 5, 10.9 mm) is above them."""
    spec = build_config(n_robots=1, seed=seed).robots[0]
    errors = {k: getattr(spec, k) for k in THESIS_CASE}
    rig = SimRig(errors, seed=seed, calib_dir=tmp_path)
    try:
        assert rig.up()
        _, res = calibrate(rig, TruthReference(rig.client, 0))
        f = rig.fleet
        floor = cm.ticks_mm_floor(float(f.tpm_left[0]))
        save_and_take_fraction(rig, res, tmp_path)
        linear, rot, _, _ = check_against_truth(rig)
        print(f"seed {seed}: {errors} -> {res.values}, odometry TicksMM "
              f"{res.odometry_ticks_mm:.3f} (true {f.tpm_left[0]:.3f}), {res.iterations} "
              f"iterations, integer floor {floor:.1f} mm, check {linear:.1f} mm / {rot:.3f} deg")
        assert res.within_bounds, res.reason
        assert linear < 10.0 and rot < 0.9
        best = min((math.floor(f.tpm_left[0]), math.ceil(f.tpm_left[0])),
                   key=lambda n: abs(1 - f.tpm_left[0] / n))
        assert res.values["ticks_mm"] == best
        # corrected while the distance error exceeds the margin (5 mm per 3 m)
        assert abs(1 - res.odometry_ticks_mm / float(f.tpm_left[0])) * 3000 < 5.0
    finally:
        rig.close()


def fractional_robot(true_ticks_mm, imbalance=0.003, track_error=0.01):
    """True errors that give the left wheel ``true_ticks_mm`` ticks per mm (the wheel
    TicksMM calibrates; a bigger left wheel has fewer)."""
    return {"tick_scale_error": true_ticks_mm * (1 + imbalance / 2) / 128 - 1,
            "wheel_imbalance": imbalance, "track_error": track_error}


@pytest.mark.parametrize("true_ticks_mm", [128.5, 128.46, 131.55])
def test_fractional_ticks_mm_within_the_bound_after_calibration(true_ticks_mm, tmp_path):
    """A robot whose true TicksMM lies between two integers: no integer reaches 1 cm per 3 m
    (its floor is 10.2-11.6 mm). After calibration the firmware has the nearest integer and
    arcosd's odometry the fraction: checked from ground truth over 3 m, in the same session
    and after an arcosd restart that re-applies the saved file."""
    floor = cm.ticks_mm_floor(true_ticks_mm)
    assert floor > 10.0                      # the integer alone cannot meet the bound
    rig = SimRig(fractional_robot(true_ticks_mm), calib_dir=tmp_path)
    try:
        assert rig.up()
        assert float(rig.fleet.tpm_left[0]) == pytest.approx(true_ticks_mm, abs=1e-9)
        _, res = calibrate(rig, TruthReference(rig.client, 0))
        assert res.within_bounds, res.reason
        assert res.values["ticks_mm"] == round(res.odometry_ticks_mm)
        assert res.odometry_ticks_mm == pytest.approx(true_ticks_mm, abs=0.02)
        # this session, before arcosd has the fraction: the integer's floor
        before, _, _, _ = check_against_truth(rig)
        assert before == pytest.approx(floor, abs=1.5) and before > 10.0
        save_and_take_fraction(rig, res, tmp_path)
        after, rot, _, _ = check_against_truth(rig)
        # a restart: arcosd writes the integer to the firmware, its odometry takes the fraction
        rig.stop_daemon()
        rig.start_daemon()
        rig.client.odo_calib = None
        saved = store.load(store.path_for(tmp_path, 0), 0).odometry_ticks_mm
        assert saved == pytest.approx(res.odometry_ticks_mm, abs=1e-6)
        assert rig.run_until(lambda: rig.client.odo_calib is not None and
                             rig.client.odo_calib.ticks_mm == saved, 5)
        assert rig.daemon.odo.calib.ticks_mm == saved
        restarted, rot2, _, _ = check_against_truth(rig)
        print(f"true TicksMM {true_ticks_mm}: firmware {res.values['ticks_mm']}, odometry "
              f"{res.odometry_ticks_mm:.3f}; 3 m check: integer {before:.1f} mm, fraction "
              f"{after:.1f} mm, after an arcosd restart {restarted:.1f} mm (floor {floor:.1f})")
        assert after < 10.0 and restarted < 10.0 and rot < 0.9 and rot2 < 0.9
    finally:
        rig.close()


class ScriptedOperator:
    """Answers the prompts the way a careful operator with a tape measure would: from the
    simulator's true pose, to the millimetre and the tenth of a degree; with typing
    mistakes and one redo first."""

    def __init__(self, rig, mistakes=True):
        self.rig, self.mark = rig, None
        self.prompts, self.said = [], []
        self.pending = ["abc", "nan", "1e9", "r"] if mistakes else []
        self.redo_done = False

    def say(self, text):
        self.said.append(text)

    def ask(self, prompt):
        self.prompts.append(prompt)
        if "mark" in prompt:
            self.mark = true_pose(self.rig)
            return ""
        if self.pending:
            return self.pending.pop(0)
        d = cm.relative(self.mark, true_pose(self.rig))
        if "distance travelled" in prompt:
            return f"{d.x_mm:.0f}"
        if "sideways" in prompt:
            return f"{d.y_mm:.0f}".replace(".", ",")
        if "angle turned" in prompt:
            deg = math.degrees(d.th_rad)
            return f"{deg:.1f}"
        raise AssertionError(prompt)


def test_thesis_case_from_scripted_operator_answers():
    rig = SimRig(THESIS_CASE)
    try:
        assert rig.up()
        op = ScriptedOperator(rig)
        ref = OperatorReference(ask=op.ask, say=op.say)
        # a 180 deg turn reads +-180 either way: the operator types the angle turned
        cal, res = calibrate(rig, ref)
        assert res.within_bounds, res.reason
        linear, rot, _, _ = check_against_truth(rig)
        print(f"operator: {res.values} in {res.iterations} iterations; check {linear:.1f} mm, "
              f"{rot:.3f} deg")
        assert linear < 10.0 and rot < 0.9
        # the bad answers were refused with a message and the run was redone
        assert any("'abc' is not a number" in s for s in op.said)
        assert any("not a finite number" in s for s in op.said)
        assert any("not plausible" in s for s in op.said)
        assert sum("mark" in p for p in op.prompts) == 4 * res.iterations + 1   # one redo
    finally:
        rig.close()


def test_operator_quit_restores_the_starting_values():
    rig = SimRig(THESIS_CASE)
    try:
        assert rig.up()
        answers = iter(["", "1000", "-15", "", "q"])
        ref = OperatorReference(ask=lambda p: next(answers), say=lambda t: None)
        cal = Calibrator(rig.client, ref, Options(), say=lambda t: None)
        with pytest.raises(OperatorQuit):
            cal.run()
        assert cal.values["drift_factor"] != 0                 # run 1 wrote a DriftFactor
        cal.restore()
        rig.run_for(0.5)
        assert rig.client.calibration_values() == {"ticks_mm": 128, "drift_factor": 0,
                                                   "rev_count": 16570}
        assert int(rig.fleet.drift[0]) == 0
    finally:
        rig.close()


def test_end_of_operator_input_quits():
    ref = OperatorReference(ask=lambda p: (_ for _ in ()).throw(EOFError()), say=lambda t: None)
    with pytest.raises(OperatorQuit):
        ref.start("straight", "run 1", 0)


class CameraPublisher:
    """The localiser's camera fixes of the simulated robot at 10 Hz, made from ground truth
    with the localiser's own rig model (camera mount, ceiling board) and noise."""

    def __init__(self, rig, cam_rig, sd_mm=1.0, sd_deg=0.05, seed=3):
        self.rig, self.cam_rig = rig, cam_rig
        self.rng = np.random.default_rng(seed)
        self.sd_mm, self.sd_rad = sd_mm, math.radians(sd_deg)
        self.next_t = 0.0
        self.sent = 0

    def __call__(self):
        if self.rig.clock.monotonic() < self.next_t:
            return
        self.next_t = self.rig.clock.monotonic() + 0.1
        x, y, th = true_pose(self.rig)
        pose = (x / 1000 + self.rng.normal(0, self.sd_mm / 1000),
                y / 1000 + self.rng.normal(0, self.sd_mm / 1000), th + self.rng.normal(0, self.sd_rad))
        R, C_mm = self.cam_rig.camera_pose(pose)
        m = lcmtypes.camera_pose_t()
        m.utime, m.robot_id, m.camera_id, m.ok = self.rig.clock.utime(), 0, "cam0", True
        m.position_m = (np.asarray(C_mm) / 1000.0).tolist()
        m.rotation = np.asarray(R).reshape(-1).tolist()
        m.axis, m.covariance, m.error = [0.0, 0.0, 1.0], [0.0] * 36, ""
        self.rig.lc.publish("R0_CAMERA_POSE", m.encode())
        self.sent += 1


def test_thesis_case_from_camera_fixes():
    from host.localizer.fusion import Rig
    cam_rig = Rig(mount_xyz_m=(0.05, 0.0, 0.7), mount_yaw_deg=90.0, mount_elevation_deg=45.0)
    rig = SimRig(THESIS_CASE)
    pub = CameraPublisher(rig, cam_rig)
    rig.hooks.append(pub)
    try:
        assert rig.up()
        ref = CameraReference(rig.client, cam_rig, "pose", fixes=20)
        _, res = calibrate(rig, ref)
        assert pub.sent > 100 and not ref.rejected
        linear, rot, _, _ = check_against_truth(rig)
        print(f"camera: {res.values} in {res.iterations} iterations; residual "
              f"{res.residual}; check {linear:.1f} mm, {rot:.3f} deg")
        assert res.within_bounds, res.reason
        assert linear < 10.0 and rot < 0.9
    finally:
        rig.close()


def test_camera_reference_without_fixes_is_a_link_error():
    from mrobot_common.daemon import LinkError
    rig = SimRig(truth_errors=False)
    try:
        assert rig.up()
        ref = CameraReference(rig.client, None, "pose", fixes=5, timeout_s=1.0)
        with pytest.raises(LinkError, match="camera fixes"):
            ref.pose(0)
    finally:
        rig.close()


def test_trial_values_rewritten_after_a_reconnect(tmp_path):
    """arcosd re-applies the saved calibration when the link comes back; the calibration in
    progress writes its trial values again before the next run."""
    store.save(tmp_path, store.SavedCalibration(
        robot_id=0, ticks_mm=129, drift_factor=5, rev_count=16600, reference="truth",
        saved_at=store._dt.datetime.now(store._dt.timezone.utc)))
    rig = SimRig(THESIS_CASE, calib_dir=tmp_path)
    try:
        assert rig.up() and rig.run_until(lambda: rig.client.config.ticks_mm == 129, 3)
        cal = Calibrator(rig.client, TruthReference(rig.client, 0), Options(), say=lambda t: None)
        cal.values = {"ticks_mm": 131, "drift_factor": -80, "rev_count": 17300}
        rig.client.write_calibration(cal.values)
        rig.stop_sim()
        rig.start_sim()
        assert rig.run_until(lambda: rig.daemon.reapplier.applied_count == 2
                             and rig.client.config.ticks_mm == 129, 10)
        cal._ensure_values()
        assert rig.client.calibration_values() == cal.values
        assert int(rig.fleet.ticks_mm[0]) == 131
    finally:
        rig.close()


def test_peer_without_calibration_is_a_configuration_error():
    """An AMRISim-like peer (tests/arcos/amrisim_peer.py, written from AMRISim's source,
    sharing no code with the project) reports TicksMM = RevCount = 0: nothing to calibrate."""
    import os
    import sys
    sys.path.insert(0, os.path.join(os.path.dirname(os.path.dirname(__file__)), "arcos"))
    from amrisim_peer import AmrisimPeer
    from lockstep import Lockstep
    from mrobot_common.daemon import ConfigError, FakeClock
    from mrobot_common.lcmbus import Bus
    from onboard.arcos_client import ArcosClient
    clock = FakeClock()
    peer = AmrisimPeer(clock)
    ls = Lockstep(peer.url, peer.pump, clock, robot_id=0, cycle_s=0.05)
    try:
        client = ArcosClient(Bus(ls.lc, clock.monotonic, clock.utime), 0, clock,
                             pump=lambda t: ls.step())
        cal = Calibrator(client, TruthReference(client, 0), Options(), say=lambda t: None)
        with pytest.raises(ConfigError, match="reports no calibration"):
            cal.run()
    finally:
        ls.close()
        peer.close()
