"""mrobot_common.cmdcheck itself: a default message of every command type is valid (every
sender leaves unused fields 0), each bad value is named by its field, and finite_clamp
never turns a NaN into a bound."""
from __future__ import annotations

import math

import pytest

import lcmtypes
from mrobot_common import cmdcheck

TYPES = (lcmtypes.motion_cmd_t, lcmtypes.calibration_write_t, lcmtypes.motor_enable_t,
         lcmtypes.rmmt_cmd_t)


@pytest.mark.parametrize("cls", TYPES, ids=lambda c: c.__name__)
def test_a_default_command_is_valid_and_survives_the_wire(cls):
    m = cls()
    assert cmdcheck.check(m) is None
    assert cmdcheck.check(cls.decode(m.encode())) is None


@pytest.mark.parametrize("field", sorted(cmdcheck.MOTION_FIELDS))
@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf, 1e308, -1e308])
def test_every_motion_field_is_named(field, bad):
    m = lcmtypes.motion_cmd_t()
    setattr(m, field, bad)
    p = cmdcheck.check(lcmtypes.motion_cmd_t.decode(m.encode()))
    assert p is not None and p.key.startswith(f"motion_cmd_t.{field}: ")
    assert ("not finite" in p.key) == (not math.isfinite(bad))


def test_finite_clamp_refuses_what_max_min_would_turn_into_a_bound():
    assert max(-5.0, min(5.0, math.nan)) == 5.0          # the bug this guards against
    assert cmdcheck.finite_clamp(7.0, -5.0, 5.0) == 5.0
    for bad in (math.nan, math.inf, -math.inf):
        with pytest.raises(ValueError):
            cmdcheck.finite_clamp(bad, -5.0, 5.0)
    with pytest.raises(ValueError):
        cmdcheck.finite_clamp(1.0, -math.nan, math.nan)


def test_counts_by_reason_and_status_message():
    c = cmdcheck.Counts("arcosd")
    m = lcmtypes.motion_cmd_t()
    m.v_mps = math.nan
    m.auth.sender_id = "planner@base"
    c.check(m, "R1_MOTION_CMD")
    c.check(m, "R1_MOTION_CMD")
    c.check(lcmtypes.motion_cmd_t(), "R1_MOTION_CMD")
    s = lcmtypes.cmd_check_status_t.decode(c.status(1, 5).encode())
    assert (s.checked, s.rejected, list(s.reasons), list(s.counts)) == \
        (3, 2, ["motion_cmd_t.v_mps: not finite"], [2])
    assert s.last_rejection == "motion_cmd_t.v_mps: not finite (nan) on R1_MOTION_CMD from planner@base"
    with pytest.raises(cmdcheck.CommandRefused, match="refusing to send: motion_cmd_t.v_mps"):
        c.require(m)
    with pytest.raises(TypeError):
        cmdcheck.check(lcmtypes.robot_state_t())
