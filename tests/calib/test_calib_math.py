"""Correction formulas on known inputs: runs synthesised from a robot with known true
wheel scales and track, the odometry integrated by the project's EncoderOdometry."""
import math

import pytest
from hypothesis import given, settings, strategies as st

from onboard import calib_math as cm
from onboard.odometry import Calibration, EncoderOdometry


class Robot:
    """True wheel ticks per mm (left, right) and track; working values (T, DF, RC)."""

    def __init__(self, tpm_l, tpm_r, track, T=128, DF=0, RC=16570):
        self.tpm_l, self.tpm_r, self.track = tpm_l, tpm_r, track
        self.T, self.DF, self.RC = T, DF, RC

    def run(self, corr_left, corr_right, steps=400):
        """The firmware drives drift-corrected counts ``corr_left``/``corr_right`` (what it
        servos); returns (odometry Delta, true Delta) of the run."""
        s = 1 + self.DF / 8192
        odo = EncoderOdometry(Calibration(self.T, self.RC, self.DF))
        odo.update(0, 0)
        x = y = th = odo_th = 0.0
        for k in range(1, steps + 1):
            dl, dr = corr_left / steps, corr_right / s / steps
            odo_th += odo.update(round(corr_left * k / steps), round(corr_right / s * k / steps))[1]
            lt, rt = dl / self.tpm_l, dr / self.tpm_r          # true wheel travel (mm)
            dth = (rt - lt) / self.track
            ds = (lt + rt) / 2
            x += ds * math.cos(th + dth / 2)
            y += ds * math.sin(th + dth / 2)
            th += dth
        return cm.Delta(odo.x_mm, odo.y_mm, odo_th), cm.Delta(x, y, th)   # headings unwrapped

    def straight(self, mm=1000.0):
        return self.run(mm * self.T, mm * self.T)

    def turn(self, deg=180.0):
        half = math.pi * 8 * self.RC * deg / 180.0 / (2 * math.pi)  # corrected ticks per wheel
        return self.run(-half, half)


# a robot 3 % off in ticks, left wheel 1 % bigger, track 2 % wider than the working values imply
TRUE_TPM = 128 * 1.03
BOT = dict(tpm_l=TRUE_TPM / 1.005, tpm_r=TRUE_TPM / 0.995, track=cm.track_mm(128, 16570) * 1.02)


def test_drift_factor_formula_recovers_the_wheel_ratio():
    r = Robot(**BOT)
    odo, true = r.straight()
    assert true.heading() < -0.02            # bigger left wheel: drifts right
    ideal = 8192 * (r.tpm_l / r.tpm_r - 1)   # -81.5
    exact = cm.drift_factor_exact(0, odo, true, r.track)
    assert exact == pytest.approx(ideal, abs=0.3)
    # with the track the working values imply (2 % off) the estimate is 2 % off the correction
    est = cm.drift_factor_exact(0, odo, true, cm.track_mm(128, 16570))
    assert est == pytest.approx(ideal, rel=0.03)
    # the thesis's direction: drifts right -> reduce DriftFactor
    assert est < 0


def test_drift_corrected_robot_runs_straight():
    r = Robot(**BOT)
    odo, true = r.straight()
    r.DF = cm.to_int("drift_factor", cm.drift_factor_exact(0, odo, true, r.track))
    odo, true = r.straight()
    e = cm.straight_errors(odo, true)
    assert abs(e.drift_mm_per_3m) < 1.0


def test_ticks_mm_formula_gives_true_ticks_per_mm():
    r = Robot(**BOT)
    r.DF = round(8192 * (r.tpm_l / r.tpm_r - 1))
    odo, true = r.straight()
    assert true.path_mm() < odo.path_mm()            # falls short of what the odometry says
    exact = cm.ticks_mm_exact(128, odo, true)
    # the left wheel is the reference of the convention (DriftFactor scales the right one)
    assert exact == pytest.approx(r.tpm_l, rel=2e-4)


def test_falls_short_needs_larger_ticks_mm_contrary_to_the_thesis_text():
    """Thesis Ch. 2.2: 'If the actual distance is less than meter, then we should decrease
    value of Ticksmm'. TicksMM is ticks per mm: a robot that falls short needs more."""
    odo = cm.Delta(1000.0, 0.0, 0.0)
    short = cm.Delta(980.0, 0.0, 0.0)
    assert cm.ticks_mm_exact(128, odo, short) > 128
    far = cm.Delta(1020.0, 0.0, 0.0)
    assert cm.ticks_mm_exact(128, odo, far) < 128
    # and the physics: with the corrected value the odometry reads the true distance
    r = Robot(tpm_l=131.0, tpm_r=131.0, track=330.0, T=128)
    odo, true = r.straight()
    r.T = cm.ticks_mm_exact(128, odo, true)
    odo, true = r.straight()
    assert odo.path_mm() == pytest.approx(true.path_mm(), rel=1e-4)


def test_rev_count_formula_gives_the_true_half_turn():
    r = Robot(**BOT)
    r.DF = round(8192 * (r.tpm_l / r.tpm_r - 1))
    odo, true = r.turn(180)
    assert abs(true.th_rad) < abs(odo.th_rad)         # wider true track: turns short
    exact = cm.rev_count_exact(16570, odo.th_rad, true.th_rad)
    assert exact == pytest.approx(math.pi * r.tpm_l * r.track / 8, rel=1e-3)
    r.RC = cm.to_int("rev_count", exact)
    odo, true = r.turn(180)
    assert abs(cm.rotation_error_deg_per_180(odo.th_rad, true.th_rad)) < 0.05


def test_rev_count_does_not_depend_on_ticks_mm():
    a, b = Robot(**BOT, T=128), Robot(**BOT, T=133)
    for r in (a, b):
        r.DF = round(8192 * (r.tpm_l / r.tpm_r - 1))
    (oa, ta), (ob, tb) = a.turn(), b.turn()
    ea = cm.rev_count_exact(16570, oa.th_rad, ta.th_rad)
    eb = cm.rev_count_exact(16570, ob.th_rad, tb.th_rad)
    assert ea == pytest.approx(eb, rel=1e-4)


def test_operator_chord_heading_and_arc_length():
    # an arc of radius R through angle phi
    R, phi = 20000.0, 0.05
    x, y = R * math.sin(phi), R * (1 - math.cos(phi))
    d = cm.Delta(x, y, None)
    assert d.heading() == pytest.approx(phi, rel=1e-9)
    assert d.path_mm() == pytest.approx(R * phi, rel=1e-9)


def test_errors_scaled_to_three_metres():
    # odometry straight 1000 mm; truth 997 mm on an arc curving left
    R = 30000.0
    phi = 997.0 / R
    true = cm.Delta(R * math.sin(phi), R * (1 - math.cos(phi)), phi)
    e = cm.straight_errors(cm.Delta(1000.0, 0.0, 0.0), true)
    assert e.distance_mm_per_3m == pytest.approx(-3 * 3000 / 997, rel=1e-6)
    # lateral offset of an arc of radius R after 3 m
    assert e.drift_mm_per_3m == pytest.approx(R * (1 - math.cos(3000 / R)), rel=0.002)
    assert e.linear_mm_per_3m == pytest.approx(math.hypot(e.distance_mm_per_3m,
                                                          e.drift_mm_per_3m))
    assert cm.rotation_error_deg_per_180(math.pi, math.radians(178.2)) == pytest.approx(-1.8)


def test_ticks_mm_resolution_floor():
    assert cm.ticks_mm_floor(131.0) == 0.0
    assert cm.ticks_mm_floor(131.5) == pytest.approx(3000 * 0.5 / 132, rel=1e-6)
    # the thesis bound is reachable only within ~0.43 tick of an integer at 128 ticks/mm
    assert cm.ticks_mm_floor(128.42) < 10 < cm.ticks_mm_floor(128.45)


@pytest.mark.parametrize("name,value", [("ticks_mm", 0.4), ("ticks_mm", 40000),
                                        ("rev_count", -3), ("drift_factor", 1e6),
                                        ("drift_factor", float("nan"))])
def test_to_int_rejects_values_the_firmware_cannot_take(name, value):
    with pytest.raises(ValueError, match=name):
        cm.to_int(name, value)


def test_formulas_reject_runs_without_motion():
    with pytest.raises(ValueError):
        cm.ticks_mm_exact(128, cm.Delta(1000.0), cm.Delta(0.0))
    with pytest.raises(ValueError):
        cm.rev_count_exact(16570, math.pi, -math.pi / 2)
    with pytest.raises(ValueError):
        cm.drift_factor_exact(0, cm.Delta(1000.0, 0.0, 0.0), cm.Delta(100.0, 0.0, 3.0), 330.0)


@settings(max_examples=60, deadline=None)
@given(imb=st.floats(-0.02, 0.02), scale=st.floats(-0.05, 0.05), track=st.floats(-0.05, 0.05))
def test_one_pass_of_the_three_formulas_meets_the_bounds(imb, scale, track):
    """DriftFactor, then TicksMM, then RevCount from one run each, with the exact track:
    afterwards the runs are within the thesis's bounds up to TicksMM's integer step."""
    tpm = 128 * (1 + scale)
    r = Robot(tpm / (1 + imb / 2), tpm / (1 - imb / 2), cm.track_mm(128, 16570) * (1 + track))
    odo, true = r.straight()
    r.DF = cm.to_int("drift_factor", cm.drift_factor_exact(r.DF, odo, true, r.track))
    odo, true = r.straight()
    r.T = cm.to_int("ticks_mm", cm.ticks_mm_exact(r.T, odo, true))
    odo, true = r.turn()
    r.RC = cm.to_int("rev_count", cm.rev_count_exact(r.RC, odo.th_rad, true.th_rad))
    odo, true = r.straight()
    e = cm.straight_errors(odo, true)
    assert abs(e.drift_mm_per_3m) < 2.0
    assert abs(e.distance_mm_per_3m) < cm.ticks_mm_floor(r.tpm_l) + 0.5
    odo, true = r.turn()
    assert abs(cm.rotation_error_deg_per_180(odo.th_rad, true.th_rad)) < 0.1
