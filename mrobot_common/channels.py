"""The channel registry: every LCM channel, its type, nominal rate and whether it is logged.

Per-robot channels are written with a ``{id}`` placeholder (``R{id}_STATE``); use
:func:`channel` to build a concrete name and :func:`lookup` to go back from a name
to its entry. Daemons, the replay tools and the docs all read this table; a test
checks it against ``lcmtypes/*.lcm`` and the 63-character limit.
"""
from __future__ import annotations

import re
from dataclasses import dataclass

MAX_CHANNEL_LEN = 63
MAX_ROBOT_ID = 999_999
_NAME_RE = re.compile(r"^[A-Z][A-Z0-9_]*$")


@dataclass(frozen=True)
class Channel:
    pattern: str        # "R{id}_STATE" or "SIM_GROUND_TRUTH"
    type_name: str      # LCM struct name in lcmtypes/
    rate_hz: float      # nominal rate; 0 = on event
    logged: bool        # recorded by the log recorder by default
    publisher: str      # process that owns it
    doc: str

    @property
    def per_robot(self) -> bool:
        return "{id}" in self.pattern

    def name(self, robot_id: int | None = None) -> str:
        if self.per_robot:
            if robot_id is None:
                raise ValueError(f"channel {self.pattern} needs a robot id")
            return self.pattern.format(id=check_robot_id(robot_id))
        if robot_id is not None:
            raise ValueError(f"channel {self.pattern} is not per robot")
        return self.pattern

    def regex(self) -> str:
        """LCM subscription regex matching every instance of this channel."""
        return "^" + self.pattern.replace("{id}", "[0-9]+") + "$"

    @property
    def type(self):
        import lcmtypes
        return lcmtypes.by_name(self.type_name)


def check_robot_id(robot_id) -> int:
    if isinstance(robot_id, bool) or not isinstance(robot_id, int) or not 0 <= robot_id <= MAX_ROBOT_ID:
        raise ValueError(f"robot id must be an integer in 0..{MAX_ROBOT_ID}, got {robot_id!r}")
    return robot_id


_TABLE = [
    # per robot, onboard.arcosd
    Channel("R{id}_STATE", "robot_state_t", 10.0, True, "onboard.arcosd",
            "pose (own encoder odometry and firmware), velocities, battery, stall, bumpers, sonar"),
    Channel("R{id}_FW_CONFIG", "firmware_config_t", 0.0, True, "onboard.arcosd",
            "firmware configuration incl. TicksMM, DriftFactor, RevCount, on change"),
    Channel("R{id}_LINK", "link_status_t", 1.0, True, "onboard.arcosd",
            "motor-controller link state and packet counters"),
    Channel("R{id}_MOTION_CMD", "motion_cmd_t", 5.0, True, "host.planner",
            "motion command: velocity, acceleration, wheel-speed mode or stop"),
    Channel("R{id}_CALIB_WRITE", "calibration_write_t", 0.0, True, "host",
            "write working calibration values"),
    Channel("R{id}_CALIB_STATUS", "calibration_status_t", 0.0, True, "onboard.arcosd",
            "saved calibration re-applied on connect: values, file, read-back state"),
    Channel("R{id}_ODO_CALIB", "odometry_calibration_t", 0.0, True, "onboard.arcosd",
            "calibration the encoder odometry uses, TicksMM with its fraction, on change"),
    Channel("R{id}_MOTOR_ENABLE", "motor_enable_t", 0.0, True, "host",
            "motor power on/off, optionally with the empty standing command (Ch. 2.6)"),
    Channel("R{id}_ARCOS_AUTH", "auth_status_t", 1.0, True, "onboard.arcosd",
            "command authentication counters of arcosd (accepted, forged, replayed, ...)"),
    Channel("R{id}_ARCOS_CMD_CHECK", "cmd_check_status_t", 1.0, True, "onboard.arcosd",
            "commands arcosd rejected for a field (not finite, out of range, unknown mode), by reason"),
    # per robot, camera and localisation
    Channel("R{id}_CAMERA_FRAME", "camera_frame_t", 10.0, False, "onboard.camerad",
            "compressed camera frame (not logged by default: large)"),
    Channel("R{id}_LANDMARKS", "landmark_obs_t", 10.0, True, "host.localizer",
            "identified landmarks in one frame"),
    Channel("R{id}_CAMERA_POSE", "camera_pose_t", 10.0, True, "host.localizer",
            "camera pose with covariance from one frame"),
    Channel("R{id}_FUSED_POSE", "fused_pose_t", 10.0, True, "host.localizer",
            "odometry + camera fused planar pose"),
    Channel("R{id}_BOARD_FIX", "board_fix_t", 10.0, True, "host.localizer",
            "robot pose in the room frame from one board of the landmark map"),
    Channel("R{id}_SIGHTING", "robot_sighting_t", 10.0, True, "host.localizer",
            "another robot seen by robot <id>: its pose in <id>'s frame with covariance"),
    Channel("R{id}_TEAM_POSE", "team_pose_t", 1.0, True, "host.localizer.teamd",
            "pose from the team estimate (iSAM2 over every robot) with its covariance"),
    # per robot, planner
    Channel("R{id}_LAYER_DEPTH", "layer_depth_t", 1.0, True, "host.planner",
            "layer depth and release state (collision avoidance II), on change and at 1 Hz"),
    # per robot, RMMT
    Channel("R{id}_DAQ_STATUS", "daq_status_t", 2.0, True, "onboard.rmmt_daq",
            "RMMT acquisition status"),
    Channel("R{id}_TILE_SAMPLE", "tile_sample_t", 0.0, True, "onboard.rmmt_daq",
            "72 temperatures at one tile and heading"),
    Channel("R{id}_OPERATOR_CMD", "operator_cmd_t", 0.0, True, "host.console",
            "generic operator command (the RMMT scanner takes R{id}_RMMT_CMD)"),
    Channel("R{id}_ENCODER_PULSES", "encoder_pulse_t", 10.0, True, "onboard.rmmt_daq",
            "single pulse count (not published: one count cannot express Table 5.1; "
            "see R{id}_QUAD_CYCLES)"),
    Channel("R{id}_RMMT_CMD", "rmmt_cmd_t", 0.0, True, "host.console",
            "RMMT scanner command: f/b/acquire, l/r, nudges, start/pause/resume/stop, set tile"),
    Channel("R{id}_RMMT_STATUS", "rmmt_status_t", 2.0, True, "onboard.rmmt_daq",
            "RMMT scanner status: state, mode, tile, progress, last sample, links, pulses"),
    Channel("R{id}_RMMT_LINK", "link_status_t", 1.0, True, "onboard.rmmt_daq",
            "RMMT links: interface box (link_name mmt) and data board (dio)"),
    Channel("R{id}_QUAD_CYCLES", "quad_cycles_t", 10.0, True, "onboard.rmmt_daq",
            "pulse mimicker: signed quadrature cycles per cart wheel (Table 5.1)"),
    Channel("R{id}_DAQ_AUTH", "auth_status_t", 1.0, True, "onboard.rmmt_daq",
            "command authentication counters of the acquisition daemon"),
    Channel("R{id}_DAQ_CMD_CHECK", "cmd_check_status_t", 1.0, True, "onboard.rmmt_daq",
            "operator commands the acquisition daemon rejected for a field, by reason"),
    # global
    Channel("SIM_GROUND_TRUTH", "sim_ground_truth_t", 10.0, True, "sim",
            "true poses of every simulated robot"),
    Channel("PROCESS_STATUS", "process_status_t", 1.0, True, "launch",
            "state of every supervised process"),
    Channel("SIM_CLOCK", "sim_clock_t", 0.0, False, "sim.clock",
            "simulated time every bus-clock process follows (sim only; hundreds a second)"),
    Channel("SIM_CLOCK_ACK", "sim_clock_ack_t", 0.0, False, "bus-clock participants",
            "simulated time a participant has processed up to (sim only)"),
]

REGISTRY: dict[str, Channel] = {c.pattern: c for c in _TABLE}
_KEYS = {c.pattern.replace("R{id}_", ""): c for c in _TABLE}


def get(key: str) -> Channel:
    """Entry by pattern ("R{id}_STATE") or short key ("STATE", "SIM_GROUND_TRUTH")."""
    c = REGISTRY.get(key) or _KEYS.get(key)
    if c is None:
        raise KeyError(f"unknown channel {key!r}; known: {', '.join(sorted(_KEYS))}")
    return c


def channel(key: str, robot_id: int | None = None) -> str:
    """Concrete channel name: ``channel("STATE", 3) == "R3_STATE"``."""
    return get(key).name(robot_id)


_ROBOT_RE = re.compile(r"^R([0-9]+)_(.+)$")


def lookup(name: str) -> tuple[Channel, int | None] | None:
    """Registry entry and robot id of a concrete channel name, or None if unknown."""
    m = _ROBOT_RE.match(name)
    if m:
        c = REGISTRY.get("R{id}_" + m.group(2))
        if c is not None:
            return c, int(m.group(1))
    c = REGISTRY.get(name)
    if c is not None and not c.per_robot:
        return c, None
    return None


def valid_name(name: str) -> bool:
    return len(name) <= MAX_CHANNEL_LEN and bool(_NAME_RE.match(name))


def logged_regex() -> str:
    """One regex matching every channel that is logged by default."""
    return "|".join(c.regex() for c in _TABLE if c.logged)


def all_channels() -> list[Channel]:
    return list(_TABLE)
