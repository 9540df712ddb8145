"""arcosd: the onboard motor-controller daemon for one Pioneer-family robot.

Owns the ARCOS link (serial, pty or TCP, opened from a pyserial URL), keeps
its own wheel-encoder odometry from the ENCODERpac stream (or, with a peer that
sends none, such as MobileSim or AMRISim, publishes the firmware's SIP pose and
says so in ``robot_state_t.pose_source``), and bridges LCM:

* publishes ``R<id>_STATE`` (robot_state_t) on every SIP, ``R<id>_FW_CONFIG``
  (firmware_config_t) when the CONFIGpac changes, ``R<id>_LINK``
  (link_status_t) on every link change and once a second;
* executes ``R<id>_MOTION_CMD`` (motion_cmd_t): velocity -> VEL/RVEL,
  acceleration -> integrated velocity set-points re-sent every cycle
  (thesis Ch. 2.7), wheel speeds -> VEL2, stop -> STOP, e-stop -> ESTOP;
  latest command wins; every command is verified (mrobot_common.auth: signature,
  replay, freshness on this machine's clock) and rejections are counted and
  published on ``R<id>_ARCOS_AUTH``; then every field is checked (finite, in range,
  known mode: mrobot_common.cmdcheck) and a bad command is rejected whole and counted
  by reason on ``R<id>_ARCOS_CMD_CHECK``; a command watchdog stops the robot when no
  fresh command arrives in time;
* writes calibration from ``R<id>_CALIB_WRITE`` (TICKSMM/DRIFTFACTOR/REVCOUNT)
  and re-reads the CONFIGpac;
* re-applies the saved calibration of ``onboard.calibrate`` on every connect and
  reports it on ``R<id>_CALIB_STATUS`` (onboard/calibration_store.py);
* sends the empty standing command (VEL 0, RVEL 0) right after enabling the
  motors (thesis Ch. 2.6), and switches the motors on ``R<id>_MOTOR_ENABLE``.

Usage::

    python -m onboard.arcosd --robot-id 1 --port /dev/ttyS0
    python -m onboard.arcosd --robot-id 2 --port socket://127.0.0.1:8102 --lcm-url memq://

The daemon is composed of parts with one job each: the link and its packet intake
(onboard/arcosd_link.py), the pose and ``R<id>_STATE`` (arcosd_pose.py), the command
gate (arcosd_gate.py), the motion command path (arcosd_motion.py), calibration
(arcosd_calib.py) and the status messages (arcosd_status.py). See docs/arcos.md.
"""
from __future__ import annotations

import argparse
import logging
import sys
from dataclasses import dataclass

import lcmtypes
from mrobot_common import auth, channels, cliargs
from mrobot_common.daemon import (EXIT_CODES_HELP, Clock, ConfigError, Loop, run_main,
                                  setup_logging)
from mrobot_common.lcmbus import COMMAND_QUEUE, Bus, add_lcm_args, open_lcm
from mrobot_common.simtime import add_time_args, clock_from_args
from onboard.arcosd_calib import CalibrationKeeper
from onboard.arcosd_gate import CommandGate
from onboard.arcosd_guard import guard
from onboard.arcosd_link import ArcosConnection
from onboard.arcosd_motion import MotionControl
from onboard.arcosd_pose import PoseKeeper
from onboard.arcosd_status import StatusPublisher
from onboard.drivers.arcos_link import ArcosLink, check_url
from onboard.drivers.arcos_params import UnknownRobotError, params_for
from onboard.calibration_store import default_dir as default_calib_dir
from onboard.odometry import EncoderOdometry

log = logging.getLogger("arcosd")

LS = lcmtypes.link_status_t
MC = lcmtypes.motion_cmd_t


@dataclass
class Settings:
    cycle_s: float = 0.1             # control cycle: set-point re-send, watchdog
    cmd_watchdog_s: float = 0.5      # stop when no fresh command for this long
    cmd_freshness_s: float = 1.0     # freshness window of the command verifier (auth)
    watchdog_action: str = "estop"   # "estop" (fastest stop) or "stop" (decelerate)
    sync_timeout_s: float = 1.0
    max_sync_attempts: int = 10
    sip_timeout_s: float = 2.0
    config_timeout_s: float = 1.0    # first CONFIG re-request; then doubling, 5 requests
    encoder_timeout_s: float = 1.5   # first ENCODER re-request; the pose source is chosen then
    pulse_s: float = 0.5
    reconnect_delay_s: float = 0.5
    max_connect_failures: int = 0    # consecutive failed connects before exit 1 (0 = never)
    link_publish_s: float = 1.0
    baud: int = 9600
    model: str | None = None         # force a parameter table instead of the SYNC2 subclass
    default_max_v_mps: float = 0.5   # ACCEL mode limit when the command gives none
    default_max_omega_radps: float = 1.0
    calib_dir: str | None = None     # saved calibration re-applied on connect (None: off)
    standing_command: bool = True    # VEL 0 + RVEL 0 right after ENABLE 1 (Ch. 2.6)
    stop_resend_s: float = 10.0      # re-send STOP/ESTOP each cycle until at rest, this long

class ArcosDaemon:
    """Injectable daemon core: a Bus, a link opener (url -> transport) and a Clock.

    It wires the parts together: the link's events go to the pose, the calibration and
    the session start-up; the command channels go to the motion and calibration parts."""

    def __init__(self, bus: Bus, robot_id: int, url: str, *, opener=None, clock: Clock | None = None,
                 settings: Settings | None = None, loop: Loop | None = None,
                 verifier: auth.Verifier | None = None):
        self.bus = bus
        self.robot_id = channels.check_robot_id(robot_id)
        self.clock = clock or Clock()
        self.settings = s = settings or Settings()
        self.loop = loop or Loop(self.clock)
        self.gate = CommandGate(self.robot_id, verifier or auth.Verifier(
            None, insecure=True, clock=self.clock.monotonic, window_s=s.cmd_freshness_s,
            name="arcosd"))
        self.auth, self.checks = self.gate.auth, self.gate.checks
        self.fatal: Exception | None = None
        self.counters = dict(cmd_accepted=0, cmd_rejected=0,
                             cmd_wrong_robot=0, cmd_bad_mode=0, cmd_bad_field=0, watchdog_stops=0,
                             watchdog_after_stop=0, stop_resends=0,
                             calib_writes=0, calib_rejected=0, calib_reads=0, states=0,
                             standing_commands=0, motor_requests=0, motor_rejected=0)
        self.odo = EncoderOdometry()
        self.conn = ArcosConnection(url, opener, self.clock, self.loop, s,
                                    on_events=self._on_events, on_lost=self._on_lost,
                                    on_state=self._set_state, on_fatal=self._fail)
        self.status = StatusPublisher(bus, self.clock, self.robot_id, self.conn, self.gate)
        self.pose = PoseKeeper(bus, self.clock, self.robot_id, self.conn, self.odo, s,
                               self.counters)
        self.calib = CalibrationKeeper(bus, self.clock, self.robot_id, self.conn, self.odo,
                                       self.gate, s, self.counters)
        self.reapplier = self.calib.reapplier
        self.motion = MotionControl(self.conn, self.clock, self.loop, s, self.gate,
                                    self.counters, lambda: self.pose.last_sip)

    @property
    def link(self) -> ArcosLink | None:
        """The current session's ArcosLink (None between sessions)."""
        return self.conn.link

    @property
    def connects(self) -> int:
        return self.conn.connects

    @property
    def url(self) -> str:
        """Where the link is opened; a new value is used from the next connect on."""
        return self.conn.url

    @url.setter
    def url(self, value: str):
        self.conn.url = value

    # -- lifecycle ---------------------------------------------------------
    def start(self):
        r = self.robot_id
        self.bus.subscribe(channels.channel("MOTION_CMD", r), guard(self.motion.on_motion_cmd), MC,
                           queue_capacity=COMMAND_QUEUE)
        self.bus.subscribe(channels.channel("CALIB_WRITE", r), guard(self.calib.on_calib_write),
                           lcmtypes.calibration_write_t)
        self.bus.subscribe(channels.channel("MOTOR_ENABLE", r), guard(self.motion.on_motor_enable),
                           lcmtypes.motor_enable_t)
        self.loop.add_reader(self.bus.fileno(), lambda: self.bus.drain(0))
        self.loop.call_every(self.settings.cycle_s, guard(self._on_cycle))
        self.loop.call_every(self.settings.link_publish_s, guard(self.status.publish_link))
        self.loop.call_every(self.settings.link_publish_s, guard(self.status.publish_auth))
        self.conn.connect()

    def run(self):
        self.start()
        self.loop.run()

    def shutdown(self):
        """Stop the robot and end the session cleanly."""
        self.conn.close()
        self._set_state(LS.STATE_DOWN)
        self.auth.save_state(force=True)

    def _fail(self, exc: Exception):
        self.fatal = exc
        self.loop.stop(str(exc))

    # -- wiring --------------------------------------------------------------
    def _set_state(self, state: int):
        self.status.set_state(state)

    def _on_cycle(self):
        if self.conn.tick():
            self.motion.cycle()

    def _on_lost(self):
        self.motion.stop_state()
        self.pose.reseed()

    def _on_events(self, events):
        for kind, value in events:
            if kind == "sip":
                self.pose.on_sip(value)
            elif kind == "encoder":
                self.pose.on_encoder(value)
            elif kind == "config":
                self.calib.on_config(value)
            elif kind == "up":
                self._on_up(value)
            elif kind == "config_missing":
                log.warning("no CONFIGpac after %d requests", value)
                self.calib.on_config(None)
            elif kind == "encoder_missing":
                log.warning("no ENCODERpac after %d ENCODER requests: not asking again "
                            "this session", value)

    def _on_up(self, identity):
        """A session is up: the model's conversions and calibration until a CONFIGpac,
        the standing command, the saved calibration, then ``R<id>_LINK`` says UP."""
        self.conn.mark_up(identity)
        p = self.link.params
        self.pose.link_up(p)
        self.calib.link_up(p)
        if self.settings.standing_command and self.link.enable_motors:
            self.motion.send_standing_command()
        self.calib.on_connect()
        self._set_state(LS.STATE_UP)


# ---------------------------------------------------------------------------
# command line
# ---------------------------------------------------------------------------

def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python -m onboard.arcosd",
        description="ARCOS motor-controller daemon: link, encoder odometry, LCM bridge.",
        epilog=EXIT_CODES_HELP + ". Example: python -m onboard.arcosd --robot-id 1 "
               "--port socket://127.0.0.1:8101")
    p.add_argument("--robot-id", type=cliargs.int_range(0, channels.MAX_ROBOT_ID), required=True,
                   help="robot id (channel prefix R<id>_)")
    p.add_argument("--port", required=True,
                   help="device path or pyserial URL: /dev/ttyS0, /dev/pts/3, socket://127.0.0.1:8101")
    p.add_argument("--baud", type=cliargs.int_range(300, 4_000_000), default=9600,
                   help="serial baud (default %(default)s)")
    p.add_argument("--model", default=None,
                   help="force the parameter table (p3dx, p3dx-sh, amigo, amigo-sh, patrolbot, "
                        "patrolbot-sh) instead of the subclass the firmware reports")
    d = Settings()
    p.add_argument("--cmd-watchdog", type=cliargs.float_range(0.0, 60.0, lo_open=True),
                   default=d.cmd_watchdog_s, metavar="S",
                   help="stop when no fresh motion command for S seconds (default %(default)s; "
                        "the firmware's own watchdog is 2 s)")
    p.add_argument("--watchdog-action", choices=("estop", "stop"), default=d.watchdog_action,
                   help="what the command watchdog sends when the commander goes quiet while "
                        "the robot moves: ESTOP (the firmware's e-stop, default) or STOP "
                        "(decelerate at the working deceleration); after a commanded stop "
                        "(velocity 0) it sends STOP either way")
    p.add_argument("--sip-timeout", type=cliargs.float_range(0.0, 600.0, lo_open=True),
                   default=d.sip_timeout_s, metavar="S",
                   help="reconnect when no SIP arrives for S seconds (default %(default)s)")
    p.add_argument("--sync-timeout", type=cliargs.float_range(0.0, 600.0, lo_open=True),
                   default=d.sync_timeout_s, metavar="S",
                   help="wait per SYNC step (default %(default)s)")
    p.add_argument("--reconnect-delay", type=cliargs.float_range(0.0, 3600.0, lo_open=True),
                   default=d.reconnect_delay_s, metavar="S",
                   help="pause before reconnecting (default %(default)s)")
    p.add_argument("--max-connect-failures", type=cliargs.nonneg_int, default=0, metavar="N",
                   help="exit 1 after N consecutive failed connects (default 0 = retry forever)")
    p.add_argument("--calib-dir", default=None, metavar="DIR",
                   help="saved calibrations (robot<ID>.toml of python -m onboard.calibrate), "
                        "re-applied on every connect (default $MROBOT_CALIB_DIR, else "
                        "~/.local/state/mrobot/calibration)")
    p.add_argument("--no-saved-calibration", action="store_true",
                   help="do not re-apply the saved calibration")
    p.add_argument("--no-standing-command", action="store_true",
                   help="do not send the empty standing command (VEL 0, RVEL 0) after enabling "
                        "the motors (thesis Ch. 2.6; only to reproduce the start-up delay)")
    add_lcm_args(p)
    add_time_args(p)
    auth.add_auth_args(p, receiver=True)
    p.add_argument("-v", "--verbose", action="count", default=0)
    return p


def settings_from_args(args) -> Settings:
    for name in ("cmd_watchdog", "cmd_freshness", "sip_timeout", "sync_timeout", "reconnect_delay"):
        if not getattr(args, name) > 0:
            raise ConfigError(f"--{name.replace('_', '-')} must be > 0, got {getattr(args, name)}")
    if args.max_connect_failures < 0:
        raise ConfigError("--max-connect-failures must be >= 0")
    if args.model:
        try:
            params_for(args.model)
        except UnknownRobotError as e:
            raise ConfigError(f"--model: {e}") from None
    try:
        channels.check_robot_id(args.robot_id)
        check_url(args.port)
    except ValueError as e:
        raise ConfigError(str(e)) from None
    return Settings(cmd_watchdog_s=args.cmd_watchdog, cmd_freshness_s=args.cmd_freshness,
                    sip_timeout_s=args.sip_timeout, sync_timeout_s=args.sync_timeout,
                    reconnect_delay_s=args.reconnect_delay,
                    max_connect_failures=args.max_connect_failures, baud=args.baud,
                    watchdog_action=args.watchdog_action,
                    model=args.model,
                    calib_dir=None if args.no_saved_calibration else
                    str(args.calib_dir or default_calib_dir()),
                    standing_command=not args.no_standing_command)


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)

    def body():
        setup_logging(args.verbose, "arcosd")
        settings = settings_from_args(args)
        lc = open_lcm(args.lcm_url, args.lcm_recv_buf)
        clock = clock_from_args(args)
        bus = Bus(lc, clock.monotonic, clock.utime)
        verifier = auth.verifier_from_args(args, clock.monotonic, name="arcosd")
        daemon = ArcosDaemon(bus, args.robot_id, args.port, clock=clock, settings=settings,
                             verifier=verifier)
        daemon.loop.install_signal_handlers()
        try:
            daemon.run()
        finally:
            daemon.shutdown()
            daemon.loop.close()
        if daemon.fatal is not None:
            raise daemon.fatal
        return 0

    return run_main(body)


if __name__ == "__main__":
    sys.exit(main())
