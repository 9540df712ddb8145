"""``python -m onboard.rmmt_daq``: the RMMT acquisition daemon (thesis Ch. 5.2.2).

Owns the interface-box link (pyserial URL), the data board (CAN I/O node or NI board)
and the dataset (SQLite). Subscribes ``R<id>_STATE`` (pose from onboard.arcosd) and
``R<id>_RMMT_CMD`` (operator commands); publishes ``R<id>_MOTION_CMD`` (to arcosd),
``R<id>_TILE_SAMPLE`` (after each registered tile), ``R<id>_RMMT_STATUS`` and
``R<id>_DAQ_STATUS`` (2 Hz), ``R<id>_RMMT_LINK`` (box and board, 1 Hz),
``R<id>_DAQ_AUTH`` (command verification, 1 Hz) and ``R<id>_QUAD_CYCLES`` (pulse
mimicker). Operator commands are verified, motion commands to arcosd signed, with one key
file (docs/safety.md). See docs/rmmt.md.
"""
from __future__ import annotations

import argparse
import logging
from dataclasses import dataclass

import lcmtypes
from mrobot_common import auth, channels, cliargs
from mrobot_common import layout as layout_mod
from mrobot_common.daemon import (EXIT_CODES_HELP, ConfigError, LinkError, Loop, run_main,
                                  setup_logging)
from mrobot_common.lcmbus import COMMAND_QUEUE, Bus, add_lcm_args, open_lcm
from mrobot_common.robot_pose import robot_pose
from mrobot_common.simtime import add_time_args, clock_from_args
from onboard.drivers import dio_board
from onboard.drivers.dio_board import DioError
from onboard.drivers.mmt_box import BoxError, ScpiBox, open_box_link
from onboard.rmmt_daq import commands as cm
from mrobot_common.rmmt_dataset import Dataset, DatasetError
from onboard.rmmt_daq.floor import Geometry
from onboard.rmmt_daq.motion import MotionController, MotionLimits
from onboard.rmmt_daq.motion_out import MotionSender
from onboard.rmmt_daq.pulses import PulseOutput, odometry_increment
from onboard.rmmt_daq.scanner import Scanner, ScanSettings
from onboard.rmmt_daq.status import StatusPublisher
from onboard.rmmt_daq.tasks import Runner

log = logging.getLogger("rmmt_daq")
LS = lcmtypes.link_status_t


@dataclass
class Robot:
    x: float
    y: float
    th: float
    v: float
    w: float
    seq: int
    t: float


@dataclass
class Settings:
    robot_id: int
    box_url: str
    dio_url: str
    dataset: str
    layout: object = None
    start_tile: tuple | None = None
    offset_m: float = -0.75
    box_baud: int = 115200
    box_timeout_s: float = 1.0
    box_retries: int = 3
    cmd_freshness_s: float = 5.0     # freshness window of the default (insecure) verifier
    reconnect_s: float = 2.0
    robot_timeout_s: float = 1.0      # no R<id>_STATE for this long: stop and wait
    robot_lost_s: float = 15.0        # ... for this long: the running command fails
    pulse_rate_hz: float | None = None  # cycles/s on the lines (None: the board's limit)


class RmmtDaemon:
    """Injectable core: a Bus, link openers, a Clock, a Loop."""

    def __init__(self, bus: Bus, settings: Settings, scan: ScanSettings, limits: MotionLimits,
                 clock, loop: Loop | None = None, box_opener=None, dio_opener=None, verifier=None,
                 signer: auth.Signer | None = None):
        self.bus = bus
        self.cfg = settings
        self.robot_id = channels.check_robot_id(settings.robot_id)
        self.clock = clock
        self.loop = loop or Loop(clock)
        # the motion commands to arcosd are signed (mrobot_common.auth); None: unsigned
        self.signer = signer or auth.Signer(f"rmmt_daq@robot{self.robot_id}", None,
                                            wall=clock.time, mono=clock.monotonic)
        self.box_opener = box_opener or (lambda url: open_box_link(url, settings.box_baud))
        self.dio_opener = dio_opener or (lambda url: dio_board.open_dio(url, clock))
        lay = settings.layout
        self.geo = Geometry(tile_m=lay.tile_m if lay else 0.6096, offset_m=settings.offset_m)
        self.dataset = Dataset(settings.dataset, robot_id=self.robot_id,
                               layout=lay.name if lay else "", tile_m=self.geo.tile_m)
        self.box = ScpiBox(settings.box_timeout_s, settings.box_retries)
        self.box_link = None
        self.box_up = False
        self.box_state = LS.STATE_DOWN
        self.box_connects = 0
        self.board = None
        self.dio_state = LS.STATE_DOWN
        self.dio_connects = 0
        self.dio_error = ""
        self.box_error = ""
        self.pulses: PulseOutput | None = None
        self.runner = Runner(self.loop, lambda: self.box_link)
        # operator commands are verified (mrobot_common.auth); None: unsigned ones accepted
        self.verifier = verifier or auth.Verifier(None, insecure=True, clock=clock.monotonic,
                                                  window_s=settings.cmd_freshness_s, name="rmmt_daq")
        self.acceptance = cm.Acceptance(self.robot_id, self.verifier,
                                        channels.channel("RMMT_CMD", self.robot_id))
        limits = limits or MotionLimits()
        self.motion_out = MotionSender(bus, self.signer, channels.channel("MOTION_CMD", self.robot_id),
                                       self.robot_id, clock, limits)
        self.motion = MotionController(self.motion_out.velocity, self.motion_out.stop, limits)
        self.scanner = Scanner(self, self.geo, scan, lay)
        self.status = StatusPublisher(self)
        self.robot: Robot | None = None
        self._prev_odo = None
        self.states_without_pose = 0
        self.ready = False
        self._startup = None
        self._journal_state = self.dataset.state()
        self.acceptance.seed(self._journal_state.sender_seqs)
        ch = lambda key: channels.channel(key, self.robot_id)  # noqa: E731
        self.ch = {k: ch(k) for k in ("STATE", "RMMT_CMD", "MOTION_CMD", "TILE_SAMPLE", "RMMT_STATUS",
                                       "DAQ_STATUS", "RMMT_LINK", "QUAD_CYCLES", "DAQ_AUTH",
                                       "DAQ_CMD_CHECK")}

    # -- lifecycle ------------------------------------------------------------
    def start(self):
        self.bus.subscribe(self.ch["STATE"], self._guard(self._on_state), lcmtypes.robot_state_t)
        self.bus.subscribe(self.ch["RMMT_CMD"], self._guard(self.accept_command), lcmtypes.rmmt_cmd_t,
                           queue_capacity=COMMAND_QUEUE)
        self.loop.add_reader(self.bus.fileno(), self._guard(self._on_lcm))
        self.loop.call_every(0.05, self._guard(self._tick))
        self.loop.call_every(0.5, self._guard(self.status.publish_status))
        self.loop.call_every(1.0, self._guard(self._links))
        self.loop.call_every(1.0, self._guard(self._publish_auth))
        self.loop.call_every(0.1, self._guard(self.status.publish_cycles))
        self._links()

    def _publish_auth(self):
        self.bus.publish(self.ch["DAQ_AUTH"], self.verifier.status(self.robot_id, self.clock.utime()))
        self.bus.publish(self.ch["DAQ_CMD_CHECK"],
                         self.acceptance.fields.status(self.robot_id, self.clock.utime()))
        self.verifier.save_state()

    def shutdown(self):
        self.verifier.save_state(force=True)
        self.runner.cancel_all()
        self.motion.abort("shutdown")
        if self.board is not None:
            try:
                self.board.set_trigger(False)
            except DioError:
                pass
            self.board.close()
        if self.box_link is not None:
            self.box_link.close()
        self.dataset.close()

    def _guard(self, fn):
        def wrapped(*a):
            try:
                fn(*a)
            except Exception as e:  # a callback must never take the loop down
                log.exception("internal error in %s: %s", getattr(fn, "__name__", fn), e)
        return wrapped

    # -- inputs -------------------------------------------------------------------
    def _on_lcm(self):
        self.bus.drain(0)
        self.runner.kick()

    def _on_state(self, ch, m):
        pose = robot_pose(m)                    # the pose the message says is the robot's
        if pose is None:
            self.states_without_pose += 1
            return
        now = self.clock.monotonic()
        cur = pose[:3]
        if self._prev_odo is not None and self.pulses is not None:
            self.pulses.feed(*odometry_increment(self._prev_odo, cur), now)
        self._prev_odo = cur
        self.robot = Robot(*cur, m.v_mps, m.omega_radps, m.seq, now)
        if self.ready:
            p = self.scanner.robot_floor()
            if p is not None:
                self.motion.on_state(*p, m.v_mps, m.omega_radps, now,
                                     stalled=bool(m.stall_left or m.stall_right))
        elif self._startup is None and self.box_up and self.pulses is not None:
            self._startup = self.runner.start(self._start_session(), "startup",
                                              lambda r, e: self._started(e))
        self.runner.kick()

    def robot_fresh(self) -> bool:
        return self.robot is not None and self.clock.monotonic() - self.robot.t < self.cfg.robot_timeout_s

    def accept_command(self, ch, msg):
        """The one acceptance function: every operator command passes here."""
        v = self.acceptance.check(msg)
        if not v.ok:
            if not v.duplicate:
                log.warning("command %s (seq %d from %r) rejected: %s", cm.name(msg.command), msg.seq,
                            msg.auth.sender_id, v.reason)
                self.status.publish_status()
            return
        if not self.ready and msg.command != lcmtypes.rmmt_cmd_t.CMD_NOP:
            self.acceptance.reject_state("starting up: links or robot state not ready", msg.seq)
            self.status.publish_status()
            return
        why = self.scanner.intake.submit(msg)
        if why:
            self.acceptance.reject_state(why, msg.seq)
            log.warning("command %s (seq %d) refused: %s", cm.name(msg.command), msg.seq, why)
        else:
            self.acceptance.consume(msg)
            if msg.command in cm.SESSION:
                self.scanner.intake.complete(msg.seq)
        self.status.publish_status()

    # -- start-up and resume --------------------------------------------------------
    def _start_session(self):
        counts = yield from self.box.live_counts()
        st = self._journal_state
        self.pulses.start(counts, st.base, self.clock.monotonic())
        self.scanner.restore(st, self.robot.seq)
        sc = self.scanner
        if sc.anchor is None and sc.state != lcmtypes.rmmt_status_t.STATE_ERROR:
            start = self.cfg.start_tile or (self.cfg.layout.start if self.cfg.layout else None)
            if start is not None:
                sc.set_anchor((self.robot.x, self.robot.y, self.robot.th), *start, self.robot.seq)
        return True

    def _started(self, exc):
        self._startup = None
        if exc is not None:
            log.warning("start-up failed: %s (retrying)", exc)
            self.box_up = False
            return
        self.ready = True
        log.info("ready: tile %s, scan %s, %s", self.scanner.pose,
                 (self.scanner.scan or {}).get("name"),
                 "interrupted command pending" if self.scanner.intake.pending else "nothing pending")
        self.scanner.intake.next()

    # -- links -----------------------------------------------------------------
    def _links(self):
        if self.board is None:
            self._open_board()
        if self.box_link is None or (not self.box_up and not self.runner.tasks):
            self._open_box()
        self.status.publish_links()

    def _open_board(self):
        try:
            self.board = self.dio_opener(self.cfg.dio_url)
        except DioError as e:
            self.dio_error = str(e)
            self.dio_state = LS.STATE_ERROR
            log.warning("data board %s: %s", self.cfg.dio_url, e)
            return
        self.dio_connects += 1
        self.dio_state = LS.STATE_UP
        self.dio_error = ""
        self.pulses = PulseOutput(self.board, self.cfg.pulse_rate_hz)
        fd = self.board.fileno()
        if fd is not None:
            self.loop.add_reader(fd, self._guard(self._poll_board))
        else:
            self.loop.call_every(0.02, self._guard(self._poll_board))

    def _poll_board(self):
        if self.board is None:
            return
        try:
            self.board.poll()
        except DioError as e:
            self._board_failed(str(e))
        self.runner.kick()

    def _board_failed(self, why: str):
        log.warning("data board: %s", why)
        self.dio_error = why
        self.dio_state = LS.STATE_ERROR
        self.scanner.intake.stop(f"data board failed: {why}")
        fd = self.board.fileno() if self.board else None
        if fd is not None:
            self.loop.remove_reader(fd)
        try:
            self.board.close()
        except Exception:
            pass
        self.board = None
        self.pulses = None
        self.ready = False

    def _open_box(self):
        if self.box_link is not None:
            self.loop.remove_reader(self.box_link.fileno())
            self.box_link.close()
            self.box_link = None
        try:
            self.box_link = self.box_opener(self.cfg.box_url)
        except BoxError as e:
            self.box_error = str(e)
            self.box_state = LS.STATE_ERROR
            log.warning("%s", e)
            return
        self.loop.add_reader(self.box_link.fileno(), self._guard(self._on_box))
        self.box_state = LS.STATE_CONNECTING
        self.runner.start(self._box_hello(), "box hello", lambda r, e: self._box_result(e))

    def _box_hello(self):
        yield from self.box.identify()
        yield from self.box.configure()

    def _box_result(self, exc):
        if exc is None:
            self.box_up = True
            self.box_connects += 1
            self.box_state = LS.STATE_UP
            self.box_error = ""
            log.info("interface box: %s", self.box.ident)
        else:
            self.box_up = False
            self.box_state = LS.STATE_ERROR
            self.box_error = str(exc)
            log.warning("interface box: %s", exc)

    def _on_box(self):
        try:
            self.box_link.feed()
        except OSError as e:
            self.box_up = False
            self.box_state = LS.STATE_ERROR
            self.box_error = f"read failed: {e}"
            self.loop.remove_reader(self.box_link.fileno())
            return
        self.runner.kick()

    # -- periodic ------------------------------------------------------------------
    def _tick(self):
        now = self.clock.monotonic()
        if self.pulses is not None:
            try:
                self.pulses.tick(now)
            except DioError as e:
                self._board_failed(str(e))
        if self.motion.active and not self.robot_fresh():
            if self.motion.goal is not None and not self.motion.goal.held:
                log.info("no robot state for %.1f s: holding the robot", now - self.robot.t)
            self.motion.hold()
            if self.robot is None or now - self.robot.t > self.cfg.robot_lost_s:
                self.motion.abort(f"no robot state from onboard.arcosd for {self.cfg.robot_lost_s:g} s")
        self.runner.kick()


# ---------------------------------------------------------------------------
# command line
# ---------------------------------------------------------------------------

EPILOG = f"""\
subcommands (instead of the daemon):
  python -m onboard.rmmt_daq export DATASET --csv OUT.csv   one row per tile and sensor
  python -m onboard.rmmt_daq send --robot-id ID CMD ...     send operator commands
  python -m onboard.rmmt_daq info DATASET                   what a dataset holds

data board URLs: slcan:/dev/ttyACM0[?fd=1&node=16], virtual:NAME, socketcan:can0,
  nidaq:Dev1/port0.  Example:
  python -m onboard.rmmt_daq --robot-id 0 --box /dev/ttyUSB1 --dio slcan:/dev/ttyACM0 \\
      --dataset scans/southbury.sqlite --layout layouts/southbury.layout

{EXIT_CODES_HELP}. See docs/rmmt.md."""


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python -m onboard.rmmt_daq", epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
        description="RMMT acquisition daemon: interface box, data board, pulse mimicker, "
                    "tile-by-tile acquisition into a durable dataset (thesis Ch. 5).")
    p.add_argument("--robot-id", type=cliargs.int_range(0, channels.MAX_ROBOT_ID), required=True)
    p.add_argument("--box", required=True, metavar="URL",
                   help="interface box: device path or pyserial URL (/dev/ttyUSB1, socket://...)")
    p.add_argument("--box-baud", type=cliargs.positive_int, default=115200)
    p.add_argument("--dio", required=True, metavar="URL", help="data board (see below)")
    p.add_argument("--dataset", required=True, metavar="FILE.sqlite",
                   help="dataset file (created if missing; an existing one is resumed)")
    p.add_argument("--layout", default=None, metavar="FILE.layout",
                   help="data-centre layout: refuses moves onto racks, counts free tiles")
    p.add_argument("--start-tile", type=layout_mod.tile_heading_arg, default=None,
                   metavar="X,Y,HEADING",
                   help="the cart's tile and heading when the daemon starts (default: the "
                        "layout's start; else send CMD_SET_TILE)")
    p.add_argument("--cart-offset", type=cliargs.float_range(-3.0, 3.0), default=-0.75, metavar="M",
                   help="cart centre along the robot's heading from the robot centre, m "
                        "(negative: behind; default %(default)s)")
    s, m = ScanSettings(), MotionLimits()
    p.add_argument("--settle", type=cliargs.nonneg_float, default=s.settle_s, metavar="S",
                   help="wait after the robot stops before triggering (default %(default)s s)")
    p.add_argument("--trigger", type=cliargs.float_range(0.05, 60.0), default=s.trigger_s, metavar="S",
                   help="trigger line high time (default %(default)s s)")
    p.add_argument("--speed", type=cliargs.float_range(0.01, 2.0), default=m.max_speed_mps,
                   metavar="MPS", help="top speed of a tile move (default %(default)s)")
    p.add_argument("--accel", type=cliargs.float_range(0.01, 2.0), default=m.accel_mps2,
                   metavar="MPS2", help="braking profile (default %(default)s)")
    p.add_argument("--turn-rate", type=cliargs.float_range(1.0, 300.0), default=m.max_turn_degps,
                   metavar="DEGPS", help="top turn rate (default %(default)s)")
    p.add_argument("--turn-accel", type=cliargs.float_range(1.0, 1000.0), default=m.turn_accel_degps2,
                   metavar="DEGPS2", help="turn braking profile (default %(default)s)")
    p.add_argument("--nudge-distance", type=cliargs.float_range(0.001, 0.3), default=s.nudge_m,
                   metavar="M", help="forward/back nudge (default %(default)s)")
    p.add_argument("--nudge-angle", type=cliargs.float_range(0.1, 30.0), default=s.nudge_deg,
                   metavar="DEG", help="left/right nudge (default %(default)s)")
    p.add_argument("--queue", type=cliargs.int_range(1, 1000), default=s.queue_len, metavar="N",
                   help="commands waiting at most (default %(default)s)")
    p.add_argument("--box-timeout", type=cliargs.positive_float, default=1.0, metavar="S")
    p.add_argument("--box-retries", type=cliargs.int_range(0, 20), default=3, metavar="N",
                   help="re-asks of a malformed or missing reply (default %(default)s)")
    p.add_argument("--auto-resume", action="store_true",
                   help="finish an interrupted command at start-up without waiting for CMD_RESUME")
    add_time_args(p)
    add_lcm_args(p)
    # one key file: operator commands are verified, the motion commands to arcosd signed
    auth.add_auth_args(p, receiver=True)
    p.set_defaults(cmd_freshness=Settings.cmd_freshness_s)
    p.add_argument("-v", "--verbose", action="count", default=0)
    return p


def settings_from_args(args):
    try:
        dio_board.check_url(args.dio)
    except ValueError as e:
        raise ConfigError(f"--dio: {e}") from None
    lay = layout_mod.load(args.layout) if args.layout else None
    if args.start_tile and lay is not None and not lay.is_free(*args.start_tile[:2]):
        raise ConfigError(f"--start-tile {args.start_tile[:2]} is not free floor in {args.layout}")
    cfg = Settings(robot_id=args.robot_id, box_url=args.box, dio_url=args.dio, dataset=args.dataset,
                   layout=lay, start_tile=args.start_tile, offset_m=args.cart_offset,
                   box_baud=args.box_baud, box_timeout_s=args.box_timeout,
                   box_retries=args.box_retries)
    scan = ScanSettings(settle_s=args.settle, trigger_s=args.trigger, nudge_m=args.nudge_distance,
                        nudge_deg=args.nudge_angle, queue_len=args.queue, auto_resume=args.auto_resume)
    lim = MotionLimits(max_speed_mps=args.speed, accel_mps2=args.accel, max_turn_degps=args.turn_rate,
                       turn_accel_degps2=args.turn_accel)
    return cfg, scan, lim


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)

    def body():
        setup_logging(args.verbose, "rmmt_daq")
        cfg, scan, lim = settings_from_args(args)
        clock = clock_from_args(args)
        signer = auth.signer_from_args(args, f"rmmt_daq@robot{args.robot_id}",
                                       mono=clock.monotonic, wall=clock.time)
        verifier = auth.verifier_from_args(args, clock.monotonic, name="rmmt_daq")
        lc = open_lcm(args.lcm_url, args.lcm_recv_buf)
        bus = Bus(lc, clock.monotonic, clock.utime)
        try:
            d = RmmtDaemon(bus, cfg, scan, lim, clock, signer=signer, verifier=verifier)
        except DatasetError as e:
            raise LinkError(str(e)) from None
        d.loop.install_signal_handlers()
        try:
            d.start()
            d.loop.run()
        finally:
            d.shutdown()
            d.loop.close()
        return 0

    return run_main(body)
