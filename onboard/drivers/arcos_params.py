"""Robot parameter tables per model (subclass) for the ARCOS driver.

Values follow ARIA's built-in robot types / ``params/*.p`` as mirrored in
Player's ``robot_params.cc`` (protocol notes §7). ``UNCONFIRMED`` lists, per
model, the fields that are our choice rather than a value found in two
sources; docs/arcos.md explains each choice.

Lookup is strict: an unknown subclass raises :class:`UnknownRobotError`
naming it (a silently wrong DistConvFactor corrupts odometry, pain point P-7).
Laser variants ``p3dx-sh-lms*`` map to ``p3dx-sh``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

ANGLE_CONV = 2 * math.pi / 4096     # 0.001534 rad per THPOS unit

P3DX_SONARS = (
    (69, 136, 90), (114, 119, 50), (148, 78, 30), (166, 27, 10),
    (166, -27, -10), (148, -78, -30), (114, -119, -50), (69, -136, -90),
    (-157, -136, -90), (-203, -119, -130), (-237, -78, -150), (-255, -27, -170),
    (-255, 27, 170), (-237, 78, 150), (-203, 119, 130), (-157, 136, 90),
)
AMIGO_SONARS = (
    (76, 100, 90), (125, 75, 41), (150, 30, 15), (150, -30, -15),
    (125, -75, -41), (76, -100, -90), (-140, -58, -145), (-140, 58, 145),
)
AMIGO_SH_SONARS = (
    (70, 100, 90), (125, 75, 41), (144, 30, 15), (144, -30, -15),
    (120, -75, -41), (70, -100, -90), (-146, -58, -145), (-146, 58, 145),
)
PATROLBOT_SONARS = (
    (83, 229, 90), (169, 202, 55), (232, 134, 30), (263, 46, 10),
    (263, -46, -10), (232, -134, -30), (169, -202, -55), (83, -229, -90),
    (-83, -229, -90), (-169, -202, -125), (-232, -134, -150), (-263, -46, -170),
    (-263, 46, 170), (-232, 134, 150), (-169, 202, 125), (-83, 229, 90),
)


class UnknownRobotError(LookupError):
    """The firmware reported a robot subclass we have no parameters for."""


@dataclass(frozen=True)
class RobotParams:
    subclass: str
    robot_class: str = "Pioneer"
    dist_conv: float = 1.0          # mm per XPOS/YPOS unit
    angle_conv: float = ANGLE_CONV  # rad per THPOS unit
    vel_conv: float = 1.0           # mm/s per wheel-velocity unit
    range_conv: float = 1.0         # mm per sonar range unit
    diff_conv: float = 0.0056       # ARIA: rot vel (rad/s) = (R - L) / 2 * DiffConvFactor
    vel2_divisor: float = 20.0      # mm/s per VEL2 unit
    radius_mm: float = 250.0
    width_mm: float = 425.0
    length_mm: float = 511.0
    track_mm: float = 330.0         # distance between the drive wheels
    max_vel_mm_s: float = 2200.0
    max_rvel_deg_s: float = 500.0
    sonars: tuple = P3DX_SONARS     # (x mm, y mm, heading deg)
    ticks_mm: int | None = 128      # factory TicksMM if known
    rev_count: int | None = 16570   # factory RevCount if known
    drift_factor: int | None = 0
    unconfirmed: tuple = field(default=())


_P3DX_UNCONFIRMED = ("track_mm", "ticks_mm", "rev_count", "drift_factor")

MODELS: dict[str, RobotParams] = {
    "p3dx": RobotParams("p3dx", dist_conv=0.485, unconfirmed=_P3DX_UNCONFIRMED),
    "p3dx-sh": RobotParams("p3dx-sh", dist_conv=1.0, unconfirmed=_P3DX_UNCONFIRMED),
    "amigo": RobotParams(
        "amigo", dist_conv=0.5083, vel_conv=0.6154, diff_conv=0.011,
        radius_mm=180, width_mm=279, length_mm=330, track_mm=280,
        max_vel_mm_s=1000, max_rvel_deg_s=300, sonars=AMIGO_SONARS,
        ticks_mm=None, rev_count=None, drift_factor=None,
        unconfirmed=("track_mm",)),
    "amigo-sh": RobotParams(
        "amigo-sh", dist_conv=1.0, vel_conv=1.0, diff_conv=0.011,
        radius_mm=180, width_mm=279, length_mm=330, track_mm=280,
        max_vel_mm_s=1000, max_rvel_deg_s=300, sonars=AMIGO_SH_SONARS,
        ticks_mm=None, rev_count=None, drift_factor=None,
        unconfirmed=("track_mm",)),
    "patrolbot-sh": RobotParams(
        "patrolbot-sh", dist_conv=1.0, radius_mm=250, width_mm=425, length_mm=510,
        track_mm=425, sonars=PATROLBOT_SONARS,
        ticks_mm=None, rev_count=None, drift_factor=None,
        unconfirmed=("track_mm",)),
}
# No separate "patrolbot" table exists in the sources read; the name is mapped
# to the SH values (UNCONFIRMED, see docs/arcos.md).
MODELS["patrolbot"] = RobotParams(**{**MODELS["patrolbot-sh"].__dict__,
                                     "subclass": "patrolbot",
                                     "unconfirmed": ("track_mm", "all: aliased to patrolbot-sh")})

_PREFIX_ALIASES = (("p3dx-sh-lms", "p3dx-sh"),)


def params_for(subclass: str, robot_class: str | None = None) -> RobotParams:
    """Parameters for a firmware-reported subclass (case-insensitive).

    Raises :class:`UnknownRobotError` naming the subclass (and class) if unknown.
    """
    key = (subclass or "").strip().lower()
    if key in MODELS:
        return MODELS[key]
    for prefix, target in _PREFIX_ALIASES:
        if key.startswith(prefix):
            return MODELS[target]
    where = f" (class {robot_class!r})" if robot_class else ""
    raise UnknownRobotError(f"unknown robot subclass {subclass!r}{where}; known: "
                            f"{', '.join(sorted(MODELS))}, p3dx-sh-lms*")
