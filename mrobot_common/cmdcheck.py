"""Field checks of every command type, shared by the receivers and the senders.

A receiver checks a command's fields after its signature and before it has any effect;
a sender checks what it is about to sign. ``check(msg)`` returns None (every field is
usable) or the first :class:`Problem`: its ``key`` (``"motion_cmd_t.v_mps: not finite"``)
is what is counted, its ``value`` says what came. A bad command is rejected whole.

``max(-m, min(m, nan))`` is ``m``: every double is checked for finiteness first, then for
its range, whatever the mode (an unused field is 0 from any correct sender). The ranges
are the envelope of every supported robot model (P3-DX: 2.2 m/s, 500 deg/s); the
receiver still clamps an accepted value to its own robot's limits.

:class:`Counts` keeps the totals by reason and builds the receiver's
``cmd_check_status_t``; a sender keeps one too and refuses with :class:`CommandRefused`.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import lcmtypes

MC = lcmtypes.motion_cmd_t
RC = lcmtypes.rmmt_cmd_t

V_MAX_MPS = 2.5               # translational and wheel speed
OMEGA_MAX_RADPS = 10.0        # 573 deg/s
ACCEL_MAX_MPS2 = 5.0
ALPHA_MAX_RADPS2 = 30.0
VALID_FOR_MAX_S = 10.0        # 0 = the receiver's default; it caps it at its watchdog anyway
NUDGE_MAX_M = 0.5             # 0 = the daemon's default
NUDGE_MAX_DEG = 45.0
TILE_MAX = 100_000            # |tile_x|, |tile_y|
ARGUMENT_MAX_LEN = 64
INT16 = (-32768, 32767)

MOTION_MODES = frozenset({MC.MODE_STOP, MC.MODE_VELOCITY, MC.MODE_ACCEL, MC.MODE_WHEEL,
                          MC.MODE_ESTOP})
RMMT_COMMANDS = frozenset(getattr(RC, n) for n in dir(RC) if n.startswith("CMD_"))
HEADINGS = frozenset({0, 90, 180, 270})

#: motion_cmd_t doubles: field -> (lo, hi)
MOTION_FIELDS = {
    "v_mps": (-V_MAX_MPS, V_MAX_MPS),
    "omega_radps": (-OMEGA_MAX_RADPS, OMEGA_MAX_RADPS),
    "accel_mps2": (-ACCEL_MAX_MPS2, ACCEL_MAX_MPS2),
    "alpha_radps2": (-ALPHA_MAX_RADPS2, ALPHA_MAX_RADPS2),
    "left_mps": (-V_MAX_MPS, V_MAX_MPS),
    "right_mps": (-V_MAX_MPS, V_MAX_MPS),
    "max_v_mps": (0.0, V_MAX_MPS),
    "max_omega_radps": (0.0, OMEGA_MAX_RADPS),
    "valid_for_s": (0.0, VALID_FOR_MAX_S),
}
#: calibration_write_t: (flag, field, lo, hi), the firmware's ranges (TICKSMM, DRIFTFACTOR, REVCOUNT)
CALIB_FIELDS = (("set_ticks_mm", "ticks_mm", 1, 32767),
                ("set_drift_factor", "drift_factor", -32768, 32767),
                ("set_rev_count", "rev_count", 1, 32767))
RMMT_FIELDS = {"nudge_m": (0.0, NUDGE_MAX_M), "nudge_deg": (0.0, NUDGE_MAX_DEG)}


@dataclass(frozen=True)
class Problem:
    key: str          # "motion_cmd_t.v_mps: not finite": what is counted
    value: str        # repr of what came

    def __str__(self):
        return f"{self.key} ({self.value})"


class CommandRefused(ValueError):
    """A sender refuses to sign a command with an unusable field."""

    def __init__(self, problem: Problem):
        super().__init__(f"refusing to send: {problem}")
        self.problem = problem


def _real(tname: str, field: str, x, lo: float, hi: float) -> Problem | None:
    try:
        v = float(x)
    except (TypeError, ValueError):
        return Problem(f"{tname}.{field}: not a number", repr(x))
    if not math.isfinite(v):
        return Problem(f"{tname}.{field}: not finite", repr(v))
    if not lo <= v <= hi:
        return Problem(f"{tname}.{field}: out of range {lo:g}..{hi:g}", repr(v))
    return None


def _integer(tname: str, field: str, x, lo: int, hi: int) -> Problem | None:
    if isinstance(x, bool) or not isinstance(x, int):
        return Problem(f"{tname}.{field}: not an integer", repr(x))
    if not lo <= x <= hi:
        return Problem(f"{tname}.{field}: out of range {lo}..{hi}", repr(x))
    return None


def _flag(tname: str, field: str, x) -> Problem | None:
    if not isinstance(x, bool):
        return Problem(f"{tname}.{field}: not a boolean", repr(x))
    return None


def check_motion(m) -> Problem | None:
    if m.mode not in MOTION_MODES:
        return Problem("motion_cmd_t.mode: unknown", repr(m.mode))
    for field, (lo, hi) in MOTION_FIELDS.items():
        p = _real("motion_cmd_t", field, getattr(m, field), lo, hi)
        if p is not None:
            return p
    return None


def check_calibration(m) -> Problem | None:
    for flag, field, lo, hi in CALIB_FIELDS:
        p = _flag("calibration_write_t", flag, getattr(m, flag))
        if p is None and getattr(m, flag):
            p = _integer("calibration_write_t", field, getattr(m, field), lo, hi)
        if p is not None:
            return p
    return None


def check_motor_enable(m) -> Problem | None:
    return (_flag("motor_enable_t", "enable", m.enable)
            or _flag("motor_enable_t", "standing_command", m.standing_command))


def check_rmmt(m) -> Problem | None:
    t = "rmmt_cmd_t"
    if m.command not in RMMT_COMMANDS:
        return Problem(f"{t}.command: unknown", repr(m.command))
    for field in ("tile_x", "tile_y"):
        p = _integer(t, field, getattr(m, field), -TILE_MAX, TILE_MAX)
        if p is not None:
            return p
    if m.heading_deg not in HEADINGS:
        return Problem(f"{t}.heading_deg: not 0, 90, 180 or 270", repr(m.heading_deg))
    for field, (lo, hi) in RMMT_FIELDS.items():
        p = _real(t, field, getattr(m, field), lo, hi)
        if p is not None:
            return p
    a = m.argument
    if not isinstance(a, str) or len(a) > ARGUMENT_MAX_LEN or not a.isprintable():
        return Problem(f"{t}.argument: not a printable name of at most {ARGUMENT_MAX_LEN} "
                       "characters", repr(a)[:80])
    return None


_CHECKS = {MC: check_motion, lcmtypes.calibration_write_t: check_calibration,
           lcmtypes.motor_enable_t: check_motor_enable, RC: check_rmmt}


def check(msg) -> Problem | None:
    """The first unusable field of a command message, or None."""
    fn = _CHECKS.get(type(msg))
    if fn is None:
        raise TypeError(f"no field checks for {type(msg).__name__}")
    return fn(msg)


def finite_clamp(x: float, lo: float, hi: float) -> float:
    """``x`` clamped to lo..hi; a non-finite ``x`` (or bound) raises ValueError instead of
    becoming a bound, as ``max(lo, min(hi, nan))`` would."""
    if not (math.isfinite(x) and math.isfinite(lo) and math.isfinite(hi)):
        raise ValueError(f"non-finite set-point {x!r} (limits {lo!r}..{hi!r})")
    return max(lo, min(hi, x))


class Counts:
    """Field-check totals of one receiver or sender, by reason."""

    def __init__(self, name: str):
        self.name = name
        self.checked = 0
        self.rejected = 0
        self.by_reason: dict[str, int] = {}
        self.internal_stops = 0
        self.last_rejection = ""

    def check(self, msg, channel: str = "") -> Problem | None:
        """Check ``msg``; a problem is counted under its key and remembered."""
        self.checked += 1
        p = check(msg)
        if p is not None:
            self.rejected += 1
            self.by_reason[p.key] = self.by_reason.get(p.key, 0) + 1
            sender = getattr(getattr(msg, "auth", None), "sender_id", "")
            self.last_rejection = f"{p} on {channel or '?'} from {sender or '?'}"
        return p

    def require(self, msg, channel: str = "") -> None:
        """For a sender: raise CommandRefused (counted) if ``msg`` has an unusable field."""
        p = self.check(msg, channel)
        if p is not None:
            raise CommandRefused(p)

    def internal_stop(self, why: str) -> None:
        self.internal_stops += 1
        self.last_rejection = f"stopped: {why}"

    def status(self, robot_id: int, utime: int):
        m = lcmtypes.cmd_check_status_t()
        m.utime, m.robot_id, m.receiver = utime, robot_id, self.name
        m.checked, m.rejected = self.checked, self.rejected
        keys = sorted(self.by_reason)
        m.n_reasons = len(keys)
        m.reasons = keys
        m.counts = [self.by_reason[k] for k in keys]
        m.internal_stops = self.internal_stops
        m.last_rejection = self.last_rejection
        return m
