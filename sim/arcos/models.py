"""Robot models the firmware simulator can emulate.

Each model carries what the firmware reports (SYNC2 strings, CONFIGpac values,
SIP unit conventions) and the nominal geometry the physics uses. Values marked
UNCONFIRMED in docs/sim_arcos.md are choices, not measurements.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

# Sonar poses (x mm, y mm, heading deg) of ARIA's robot parameter files (protocol notes
# §7 for the P3-DX; ARIA's amigo and patrolbot-sh tables). The simulator keeps its own
# copy so that it shares nothing with the host driver.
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
PATROLBOT_SONARS = (
    (83, 229, 90), (169, 202, 55), (232, 134, 30), (263, 46, 10),
    (263, -46, -10), (232, -134, -30), (169, -202, -55), (83, -229, -90),
    (-83, -229, -90), (-169, -202, -125), (-232, -134, -150), (-263, -46, -170),
    (-263, 46, 170), (-232, 134, 150), (-169, 202, 125), (-83, 229, 90),
)


@dataclass(frozen=True)
class RobotModel:
    """Static description of one robot type."""

    key: str                       # CLI name: p3dx, p3dx-sh, amigo, patrolbot
    robot_class: str               # SYNC2 / CONFIGpac "class"
    subclass: str                  # SYNC2 / CONFIGpac "subtype"
    dist_conv: float               # mm per SIP position unit (DistConvFactor)
    vel_conv: float = 1.0          # mm/s per SIP wheel-velocity unit
    angle_conv: float = 2 * math.pi / 4096
    vel2_divisor: float = 20.0     # mm/s per VEL2 unit
    radius_m: float = 0.25         # collision disc
    track_mm: float = 330.0        # nominal wheel track (distance between wheels)
    # FLASH (factory) calibration values the firmware boots with
    ticks_mm: int = 128
    drift_factor: int = 0
    rev_count: int = 16570
    # motion limits: absolute tops and session defaults
    trans_vel_top: int = 2200      # mm/s
    rot_vel_top: int = 500         # deg/s
    trans_accel_top: int = 2000    # mm/s^2
    rot_accel_top: int = 1000      # deg/s^2
    trans_vel_max: int = 1200      # working default, mm/s
    rot_vel_max: int = 300         # deg/s
    trans_accel: int = 300         # mm/s^2
    trans_decel: int = 300
    rot_accel: int = 100           # deg/s^2
    rot_decel: int = 100
    sonars: tuple = P3DX_SONARS
    sonars_per_sip: int = 8        # readings carried by each SIP (round robin)
    sonar_max_mm: int = 5000
    front_sonar: int = 1
    rear_sonar: int = 1
    front_bumps: int = 5
    rear_bumps: int = 5
    battery_dv: int = 130          # volts x 10 (SIP BATTERY and BATTERYX10)
    firmware_version: str = "S.0"
    # simulated laser (MobileSim emulation): x offset of ARIA's default laser
    # (params/p3dx.p 18 mm, p3dx-sh.p 21 mm; UNCONFIRMED for the other models)
    laser_x_mm: float = 21.0
    laser_max_mm: int = 32000
    # start-up response delay (s) after a motor enable, started by the first motion
    # command: thesis Ch. 2.6 measured 0.48-2.1 s on its Pioneer 3-DX's controller;
    # 0.5 s is the first (shortest) of its three runs. UNCONFIRMED for AmigoBot and
    # PatrolBot (assumed the same). MobileSim and AMRISim have none: with MobileSim
    # emulation the default is 0 (sim/arcos/config.py).
    startup_delay_s: float = 0.5

    def with_(self, **kw) -> "RobotModel":
        return replace(self, **kw)


MODELS: dict[str, RobotModel] = {
    "p3dx": RobotModel(
        key="p3dx", robot_class="Pioneer", subclass="p3dx", dist_conv=0.485,
        radius_m=0.25, laser_x_mm=18.0),
    "p3dx-sh": RobotModel(
        key="p3dx-sh", robot_class="Pioneer", subclass="p3dx-sh", dist_conv=1.0,
        radius_m=0.3),
    # AmigoBot: smaller, slower; 8 sonars. Geometry/calibration UNCONFIRMED.
    "amigo": RobotModel(
        key="amigo", robot_class="Pioneer", subclass="amigo", dist_conv=0.5083,
        vel_conv=0.6154, radius_m=0.1, track_mm=280.0, ticks_mm=33, rev_count=3629,
        trans_vel_top=1000, rot_vel_top=360, trans_vel_max=750, rot_vel_max=200,
        sonars=AMIGO_SONARS, sonars_per_sip=4, sonar_max_mm=4000,
        front_bumps=0, rear_bumps=0, battery_dv=124, laser_x_mm=0.0),
    # PatrolBot: larger differential-drive base. Values UNCONFIRMED.
    "patrolbot": RobotModel(
        key="patrolbot", robot_class="Pioneer", subclass="patrolbot-sh", dist_conv=1.0,
        radius_m=0.3, track_mm=425.0, ticks_mm=152, rev_count=25368,
        trans_vel_top=2000, trans_vel_max=1500, battery_dv=250, sonars=PATROLBOT_SONARS),
}


def get_model(key: str) -> RobotModel:
    if not isinstance(key, str):
        raise KeyError(f"robot model must be a name, got {key!r} (known: {', '.join(MODELS)})")
    try:
        return MODELS[key.strip().lower()]
    except KeyError:
        raise KeyError(f"unknown robot model {key!r} (known: {', '.join(MODELS)})") from None


# Calibration model shared with the firmware (see docs/sim_arcos.md):
#   right-wheel count used by the firmware = raw right count * (1 + DriftFactor/DRIFT_SCALE)
#   heading change (rad)  = pi * (corrected R - L counts) / (REV_UNITS_PER_HALF_TURN * RevCount)
#   distance (mm)         = mean corrected count / TicksMM
DRIFT_SCALE = 8192.0
REV_UNITS = 8.0        # RevCount counts ticks in units of 8 for a 180-degree turn


def firmware_track_mm(ticks_mm: float, rev_count: float) -> float:
    """Wheel track the firmware assumes for given TicksMM/RevCount."""
    return REV_UNITS * rev_count / (math.pi * ticks_mm)


def rev_count_for(track_mm: float, ticks_mm: float) -> int:
    """RevCount that makes a given track exact at a given TicksMM."""
    return int(round(math.pi * track_mm * ticks_mm / REV_UNITS))


@dataclass
class RobotSpec:
    """One simulated robot: its model plus per-robot truth and options."""

    model: RobotModel
    name: str = ""
    serial: str | None = None           # CONFIGpac serial; None: "SIM" with MobileSim
                                        # emulation (ARIA's test), else "ARCOS-SIM-<i>"
    mobilesim: bool = True              # MobileSim commands and packets (laser, SIMSTAT)
    start: tuple = (0.0, 0.0, 0.0)      # x m, y m, theta deg
    radius_m: float | None = None
    # true physical errors (the calibration values must compensate them)
    wheel_imbalance: float = 0.0        # D_left/D_right - 1
    tick_scale_error: float = 0.0       # true ticks per mm / nominal - 1
    track_error: float = 0.0            # true track / nominal - 1
    startup_delay_s: tuple | None = None  # uniform range (lo, hi) drawn per motor enable;
                                        # None: the model's, 0 with MobileSim emulation
    motor_tau_s: float = 0.08           # first-order motor response
    slip_noise: float = 0.0             # relative wheel-speed noise (std-dev)
    faults: dict = field(default_factory=dict)

    def __post_init__(self):
        if self.startup_delay_s is None:
            d = 0.0 if self.mobilesim else float(self.model.startup_delay_s)
            self.startup_delay_s = (d, d)

    @property
    def radius(self) -> float:
        return self.model.radius_m if self.radius_m is None else self.radius_m
