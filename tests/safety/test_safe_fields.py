"""Every field of every arcosd command checked where it acts: NaN, +-inf, 1e308 (and
negative limits, unknown modes, calibration values the firmware cannot take) in validly
signed commands to the real arcosd core driving a simulated P3-DX (sim.arcos over TCP).
Ground truth shows no motion and every rejection is counted by reason on
R<id>_ARCOS_CMD_CHECK; a valid command afterwards still drives the robot."""
from __future__ import annotations

import math
import struct
import time

import pytest

import lcmtypes
from field_rig import ArcosRig, SimArcos, own_udpm_url
from mrobot_common import cmdcheck
from team_rig import make_key

MC = lcmtypes.motion_cmd_t
BAD = (math.nan, math.inf, -math.inf, 1e308)
V_REST, W_REST = 0.02, 0.05          # |v| m/s, |omega| rad/s: "no motion"

#: field -> (mode that uses it, the other fields that would make that mode move)
USES = {
    "v_mps": (MC.MODE_VELOCITY, {}),
    "omega_radps": (MC.MODE_VELOCITY, {}),
    "accel_mps2": (MC.MODE_ACCEL, {}),
    "alpha_radps2": (MC.MODE_ACCEL, {}),
    "left_mps": (MC.MODE_WHEEL, {"right_mps": 0.2}),
    "right_mps": (MC.MODE_WHEEL, {"left_mps": 0.2}),
    "max_v_mps": (MC.MODE_ACCEL, {"accel_mps2": 0.5}),
    "max_omega_radps": (MC.MODE_ACCEL, {"alpha_radps2": 1.0}),
    "valid_for_s": (MC.MODE_VELOCITY, {"v_mps": 0.3}),
}


@pytest.fixture(scope="module")
def rig(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("fields")
    gt = own_udpm_url()
    sim = SimArcos(gt, tmp / "sim.log")
    r = ArcosRig(sim.url, gt, make_key(tmp / "team.key"))
    try:
        assert r.up(), "arcosd did not connect to the simulator"
        yield r
    finally:
        r.close()
        sim.stop()


def bad_motion_commands():
    """(fields, expected reason key) for every numeric field x NaN/+-inf/1e308, in the mode
    that uses the field, plus negative limits, a negative validity and unknown modes."""
    out = []
    for field, (mode, others) in USES.items():
        lo, hi = cmdcheck.MOTION_FIELDS[field]
        for bad in BAD:
            kind = "not finite" if not math.isfinite(bad) else f"out of range {lo:g}..{hi:g}"
            out.append((dict(others, mode=mode, **{field: bad}), f"motion_cmd_t.{field}: {kind}"))
    for field, others in (("max_v_mps", {"accel_mps2": 0.5}), ("max_omega_radps", {"alpha_radps2": 1.0}),
                          ("valid_for_s", {"v_mps": 0.3})):
        out.append((dict(others, mode=USES[field][0], **{field: -0.3}),
                    f"motion_cmd_t.{field}: out of range 0..{cmdcheck.MOTION_FIELDS[field][1]:g}"))
    for mode in (5, 127, -1, -128):
        out.append(({"mode": mode, "v_mps": 0.3}, "motion_cmd_t.mode: unknown"))
    return out


def counts(rig) -> dict:
    return dict(rig.d.checks.by_reason)


def published_counts(rig) -> dict:
    rig.publish_status_now()
    s = rig.check_status
    assert s is not None and s.receiver == "arcosd" and s.robot_id == 1
    assert s.rejected == sum(s.counts)
    return dict(zip(s.reasons, s.counts))


def test_nan_inf_huge_in_every_motion_field_move_nothing_and_are_counted(rig):
    assert rig.stop_and_rest()
    cases = bad_motion_commands()
    before = published_counts(rig)
    accepted0 = rig.d.auth.status(1).accepted
    t0 = time.monotonic()
    for fields, _ in cases:                       # one every 0.1 s: each the latest command
        rig.motion(**fields)
        rig.idle(0.1)
    rig.idle(0.6)
    v, w = rig.peak_since(t0)
    print(f"{len(cases)} bad commands: peak |v| {v:.4f} m/s, |omega| {w:.4f} rad/s")
    assert v < V_REST and w < W_REST, f"the robot moved: |v| {v:.3f} m/s, |omega| {w:.3f} rad/s"
    # every one was validly signed (accepted by the verifier) and then rejected for its field
    assert rig.d.auth.status(1).accepted - accepted0 == len(cases)
    after = published_counts(rig)
    expected = {}
    for _, key in cases:
        expected[key] = expected.get(key, 0) + 1
    got = {k: after.get(k, 0) - before.get(k, 0) for k in set(after) | set(expected)}
    assert {k: n for k, n in got.items() if n} == expected
    assert rig.d.checks.internal_stops == 0
    # a valid command afterwards still drives the robot
    t1 = time.monotonic()
    moving = False
    while not moving and time.monotonic() < t1 + 10:   # re-sent like a live sender's stream
        rig.motion(v_mps=0.2, valid_for_s=0.5)
        moving = rig.run_until(lambda: rig.truth[0] > t1 and rig.truth[4] > 0.1, 0.2)
    assert moving
    assert rig.stop_and_rest()


def test_a_bad_command_keeps_the_last_valid_one_until_the_watchdog(rig):
    """The robot keeps its safe state: a NaN after a valid 0.15 m/s does not speed it up,
    and the watchdog stops it 0.5 s after the last valid command."""
    assert rig.stop_and_rest()
    rig.motion(v_mps=0.15, valid_for_s=0.5)
    t_valid = time.monotonic()
    t0 = time.monotonic()
    while time.monotonic() < t0 + 1.2:
        rig.motion(v_mps=math.nan)
        rig.idle(0.1)
    v, w = rig.peak_since(t0)
    assert v < 0.15 + V_REST and w < W_REST
    assert rig.d.motion.watchdog_at is not None and rig.d.motion.watchdog_at >= t_valid + 0.5
    assert abs(rig.truth[4]) < V_REST
    assert rig.stop_and_rest()


CALIB_BAD = [("ticks_mm", 0), ("ticks_mm", -1), ("ticks_mm", 32768), ("ticks_mm", 2**31 - 1),
             ("ticks_mm", -2**31), ("drift_factor", 32768), ("drift_factor", -32769),
             ("drift_factor", 2**31 - 1), ("drift_factor", -2**31), ("rev_count", 0),
             ("rev_count", 2**31 - 1), ("rev_count", -2**31)]


def test_calibration_values_the_firmware_cannot_take_are_rejected_and_counted(rig):
    before = counts(rig)
    writes0 = rig.d.counters["calib_writes"]
    for field, value in CALIB_BAD:
        m = lcmtypes.calibration_write_t()
        setattr(m, "set_" + field, True)
        setattr(m, field, value)
        rig.send(m, "CALIB_WRITE")
        rig.idle(0.05)
    after = counts(rig)
    for field in ("ticks_mm", "drift_factor", "rev_count"):
        lo, hi = next((lo, hi) for _, f, lo, hi in cmdcheck.CALIB_FIELDS if f == field)
        key = f"calibration_write_t.{field}: out of range {lo}..{hi}"
        assert after.get(key, 0) - before.get(key, 0) == sum(1 for f, _ in CALIB_BAD if f == field)
    assert rig.d.counters["calib_writes"] == writes0
    # NaN and infinities cannot be carried: the three values are int32 on the wire
    m = lcmtypes.calibration_write_t()
    m.set_ticks_mm, m.ticks_mm = True, math.nan
    with pytest.raises(struct.error):
        m.encode()


def test_motor_enable_with_non_boolean_fields_is_refused_by_the_checker():
    """motor_enable_t carries two booleans (decoded as bool whatever the byte); the checker
    refuses anything else, so a sender's bug cannot reach the wire as a number."""
    m = lcmtypes.motor_enable_t()
    assert cmdcheck.check(m) is None
    for bad in (math.nan, 1e308, 2, "yes"):
        m.enable = bad
        assert cmdcheck.check(m).key == "motor_enable_t.enable: not a boolean"
