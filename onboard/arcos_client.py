"""The LCM side of ``onboard.arcosd`` for tools that drive one robot (calibration,
motion tests): the latest state and firmware configuration, commands, and the
motion primitives the Ch. 2 procedures need.

Every command goes out through one small function per message type
(:func:`publish_motion_cmd`, :func:`publish_calib_write`, :func:`publish_motor_enable`,
all through :func:`publish_command`): the one place a signer applies (``signer=`` of
:class:`ArcosClient`), after the fields are checked (:mod:`mrobot_common.cmdcheck`: a
command with a field that is not finite or out of range is never signed; it raises
:class:`~mrobot_common.cmdcheck.CommandRefused`, counted in ``ArcosClient.refusals``,
after a motion command a stop goes out instead). The auth block carries the sender and a
strictly increasing counter.

Waiting is done by :meth:`ArcosClient.pump`: by default a select on the LCM fd; a test
injects its own (e.g. one that also steps a simulator on a fake clock). A tool started from
its command line (:func:`client_from_args`) runs on the clock of its ``--time-source``/
``--time-scale`` options and pumps through a :class:`mrobot_common.daemon.Loop`: on the
simulated clock (``--time-source bus``) it is a participant like any daemon, so time waits
for the tool's reaction to each state however loaded the machine is. Motion is
commanded as continuous velocity set-points, one per SIP (thesis Ch. 2.7), so a tool
that stops hearing ``R<id>_STATE`` stops commanding and arcosd's command watchdog
stops the robot.
"""
from __future__ import annotations

import logging
import math
import select
from collections import deque

import lcmtypes
from mrobot_common import auth, channels, cliargs, cmdcheck
from mrobot_common.daemon import Clock, LinkError, Loop
from mrobot_common.lcmbus import Bus, add_lcm_args, open_lcm
from mrobot_common.robot_pose import robot_pose
from mrobot_common.simtime import add_time_args, clock_from_args

log = logging.getLogger(__name__)

MC = lcmtypes.motion_cmd_t
#: how long the robot keeps moving after a set-point change (SIP period + motor lag):
#: the run primitives stop this much early so they end close to the goal
LAG_S = 0.2


def publish_command(bus, channel: str, msg, signer=None, checks: cmdcheck.Counts | None = None) -> None:
    """Check, sequence, authenticate and publish one command. A field that is not finite or
    out of range raises CommandRefused (counted in ``checks``) before anything is signed.
    ``signer`` (a callable setting ``auth.key_id`` and ``auth.mac``) signs the message as it
    goes on the wire; without one it goes out unsigned (``key_id`` 0)."""
    (checks or cmdcheck.Counts("onboard tool")).require(msg, channel)
    msg.seq = bus.next_seq(channel)
    if signer is not None:
        signer(msg)
    bus.publish(channel, msg, stamp=False)


def publish_motion_cmd(bus, channel: str, msg, signer=None, checks=None) -> None:
    publish_command(bus, channel, msg, signer, checks)


def publish_calib_write(bus, channel: str, msg, signer=None, checks=None) -> None:
    publish_command(bus, channel, msg, signer, checks)


def publish_motor_enable(bus, channel: str, msg, signer=None, checks=None) -> None:
    publish_command(bus, channel, msg, signer, checks)


def add_client_args(p) -> None:
    """The options of a tool that drives one robot through arcosd, after its own (and its
    ``--robot-id``): ``--connect-timeout``, the LCM bus, command signing."""
    p.add_argument("--connect-timeout", type=cliargs.positive_float, default=10.0, metavar="S",
                   help="wait this long for arcosd's R<id>_STATE and R<id>_FW_CONFIG "
                        "(default %(default)s)")
    add_lcm_args(p)
    auth.add_auth_args(p)
    add_time_args(p)


def client_from_args(args, sender: str) -> "ArcosClient":
    """The client of ``args.robot_id`` on the bus of :func:`add_client_args`'s options,
    on the clock of its time options (the wall clock by default), signing as ``sender``."""
    clock = clock_from_args(args, name=sender)
    bus = Bus(open_lcm(args.lcm_url, args.lcm_recv_buf), clock.monotonic, clock.utime)
    loop = Loop(clock)
    loop.add_reader(bus.fileno(), lambda: bus.drain(0))
    signer = auth.signer_from_args(args, sender, mono=clock.monotonic, wall=clock.time)
    return ArcosClient(bus, args.robot_id, clock, pump=lambda timeout: loop.run_once(timeout),
                       connect_timeout_s=args.connect_timeout, sender=sender, signer=signer.sign)


class RunAborted(Exception):
    """A motion run could not be completed (timeout); the robot has been told to stop."""


class ArcosClient:
    def __init__(self, bus, robot_id: int, clock: Clock | None = None, pump=None,
                 state_timeout_s: float = 1.5, connect_timeout_s: float = 10.0,
                 sender: str = "onboard.tool", signer=None):
        self.bus = bus
        self.robot_id = channels.check_robot_id(robot_id)
        self.clock = clock or Clock()
        self._pump = pump
        self.state_timeout_s = state_timeout_s
        self.connect_timeout_s = connect_timeout_s
        self.sender, self.signer = sender, signer
        self.refusals = cmdcheck.Counts(sender)      # commands refused before signing, by reason
        self._auth_counter = 0
        self.ch = {k: channels.channel(k, robot_id) for k in
                   ("STATE", "FW_CONFIG", "LINK", "CALIB_STATUS", "MOTION_CMD", "CALIB_WRITE",
                    "MOTOR_ENABLE", "ODO_CALIB")}
        self.state = None
        self.config = None
        self.link = None
        self.calib_status = None
        self.odo_calib = None            # odometry_calibration_t: what arcosd's odometry uses
        self._heading_prev = None
        self.turned_rad = 0.0
        self._queue: deque = deque(maxlen=200)
        self.states_received = 0
        bus.subscribe(self.ch["STATE"], self._on_state, lcmtypes.robot_state_t)
        bus.subscribe(self.ch["FW_CONFIG"], lambda c, m: setattr(self, "config", m),
                      lcmtypes.firmware_config_t)
        bus.subscribe(self.ch["LINK"], lambda c, m: setattr(self, "link", m), lcmtypes.link_status_t)
        bus.subscribe(self.ch["CALIB_STATUS"], lambda c, m: setattr(self, "calib_status", m),
                      lcmtypes.calibration_status_t)
        bus.subscribe(self.ch["ODO_CALIB"], lambda c, m: setattr(self, "odo_calib", m),
                      lcmtypes.odometry_calibration_t)

    # -- receiving -----------------------------------------------------------
    def _on_state(self, ch, m):
        self.state = m
        self.states_received += 1
        self._queue.append(m)

    def pump(self, timeout: float = 0.05):
        if self._pump is not None:
            self._pump(timeout)
            return
        ready, _, _ = select.select([self.bus.fileno()], [], [], max(0.0, timeout))
        if ready:
            self.bus.drain(0)

    def wait(self, cond, timeout: float) -> bool:
        """Pump until ``cond()``; False on the timeout."""
        end = self.clock.monotonic() + timeout
        while not cond():
            if self.clock.monotonic() >= end:
                return False
            self.pump(0.05)
        return True

    def wait_for(self, cond, timeout: float, what: str):
        if not self.wait(cond, timeout):
            raise LinkError(f"robot {self.robot_id}: no {what} within {timeout:g} s")

    def wait_connected(self, timeout: float | None = None, ask_every_s: float = 1.0):
        """Until arcosd publishes states and the firmware configuration. arcosd publishes
        ``R<id>_FW_CONFIG`` only when it changes, so a calibration read-back (a
        ``R<id>_CALIB_WRITE`` that sets nothing) is requested while it is missing."""
        timeout = self.connect_timeout_s if timeout is None else timeout
        end = self.clock.monotonic() + timeout
        ready = lambda: self.state is not None and self.config is not None  # noqa: E731
        while not self.wait(ready, min(ask_every_s, max(0.0, end - self.clock.monotonic()))):
            if self.clock.monotonic() >= end:
                raise LinkError(f"robot {self.robot_id}: no {self.ch['STATE']} and "
                                f"{self.ch['FW_CONFIG']} within {timeout:g} s (is onboard.arcosd "
                                f"running and connected to the robot?)")
            if self.state is not None:
                self.request_config()

    def request_config(self):
        """Ask arcosd for a CONFIGpac read-back (published on R<id>_FW_CONFIG)."""
        publish_calib_write(self.bus, self.ch["CALIB_WRITE"], self._stamp(lcmtypes.calibration_write_t()),
                            self.signer, self.refusals)

    def take_states(self) -> list:
        """States received since the last call; waits for at least one."""
        if not self._queue:
            self.wait_for(lambda: bool(self._queue), self.state_timeout_s,
                          f"{self.ch['STATE']} (link lost?)")
        out = list(self._queue)
        self._queue.clear()
        return out

    def discard_states(self):
        self._queue.clear()

    @staticmethod
    def pose_mm(st):
        """The robot's pose of a state as ``robot_state_t.pose_source`` names it (the
        encoder odometry, or the firmware's SIP pose when the peer sends no ENCODERpac),
        in mm, mm, rad; None when the state carries none."""
        p = robot_pose(st)
        return None if p is None else (p[0] * 1000.0, p[1] * 1000.0, p[2])

    def _pose_or_abort(self, st):
        p = self.pose_mm(st)
        if p is None:
            raise RunAborted(f"robot {self.robot_id}: {self.ch['STATE']} carries no pose "
                             f"(pose source none: no calibration or no encoder stream)")
        return p

    # -- commands --------------------------------------------------------------
    def _stamp(self, msg):
        msg.utime = self.clock.utime()
        msg.robot_id = self.robot_id
        # per-sender counter, strictly increasing across restarts (the wall clock in us)
        self._auth_counter = max(self._auth_counter + 1, msg.utime)
        msg.auth.sender_id, msg.auth.counter = self.sender, self._auth_counter
        return msg

    def velocity(self, v_mps: float, omega_radps: float):
        """A velocity set-point; one that is not finite or out of range is refused
        (CommandRefused) and a stop goes out instead."""
        m = self._stamp(MC())
        m.mode, m.v_mps, m.omega_radps = MC.MODE_VELOCITY, float(v_mps), float(omega_radps)
        try:
            publish_motion_cmd(self.bus, self.ch["MOTION_CMD"], m, self.signer, self.refusals)
        except cmdcheck.CommandRefused as e:
            log.error("robot %d: %s; stopping", self.robot_id, e)
            self.stop()
            raise

    def stop(self):
        m = self._stamp(MC())
        m.mode = MC.MODE_STOP
        publish_motion_cmd(self.bus, self.ch["MOTION_CMD"], m, self.signer, self.refusals)

    def calibration_values(self) -> dict:
        c = self.config
        return {"ticks_mm": c.ticks_mm, "drift_factor": c.drift_factor, "rev_count": c.rev_count}

    def write_calibration(self, values: dict, timeout: float = 6.0, tries: int = 3):
        """Write working values (only those given) and wait for the CONFIGpac read-back."""
        def confirmed():
            return self.config is not None and all(
                getattr(self.config, k) == v for k, v in values.items())
        if confirmed():
            return
        for attempt in range(tries):
            m = self._stamp(lcmtypes.calibration_write_t())
            for k, v in values.items():
                setattr(m, "set_" + k, True)
                setattr(m, k, int(v))
            publish_calib_write(self.bus, self.ch["CALIB_WRITE"], m, self.signer, self.refusals)
            try:
                self.wait_for(confirmed, timeout / tries, "CONFIGpac read-back of the calibration")
                return
            except LinkError:
                log.warning("calibration write %s not read back yet (try %d of %d)",
                            values, attempt + 1, tries)
        raise LinkError(f"robot {self.robot_id}: calibration {values} not confirmed by "
                        f"{self.ch['FW_CONFIG']} within {timeout:g} s")

    def set_motors(self, enable: bool, standing_command: bool, timeout: float = 4.0):
        """Switch the motors (ENABLE) through arcosd; wait for the SIP to show it."""
        m = self._stamp(lcmtypes.motor_enable_t())
        m.enable, m.standing_command = bool(enable), bool(standing_command)
        publish_motor_enable(self.bus, self.ch["MOTOR_ENABLE"], m, self.signer, self.refusals)
        self.discard_states()
        self.wait_for(lambda: bool(self._queue) and self._queue[-1].motors_enabled == bool(enable),
                      timeout, f"motors {'on' if enable else 'off'} in {self.ch['STATE']}")

    # -- motion primitives -------------------------------------------------------
    def wait_at_rest(self, timeout: float = 10.0, samples: int = 4, v_eps_mps: float = 0.0015,
                     w_eps_radps: float = math.radians(0.3)):
        """Until ``samples`` consecutive states show no motion; returns the last one."""
        end = self.clock.monotonic() + timeout
        quiet = 0
        while True:
            for st in self.take_states():
                self.track_heading(st)
                moving = abs(st.v_mps) > v_eps_mps or abs(st.omega_radps) > w_eps_radps
                quiet = 0 if moving else quiet + 1
                if quiet >= samples:
                    return st
            if self.clock.monotonic() > end:
                raise RunAborted(f"robot {self.robot_id} not at rest after {timeout:g} s")

    def servo(self, step, timeout: float):
        """Call ``step(state)`` on every state; it returns (v m/s, omega rad/s) to send,
        or None when done. Sends STOP at the end (or on a timeout / lost link)."""
        end = self.clock.monotonic() + timeout
        try:
            while True:
                for st in self.take_states():
                    cmd = step(st)
                    if cmd is None:
                        return st
                    self.velocity(*cmd)
                if self.clock.monotonic() > end:
                    raise RunAborted(f"robot {self.robot_id}: run not finished in {timeout:g} s")
        finally:
            self.stop()

    def drive_straight(self, distance_mm: float, speed_mmps: float, accel_mmps2: float,
                       min_speed_mmps: float = 10.0, timeout: float | None = None,
                       lag_s: float = LAG_S):
        """Drive forward ``distance_mm`` by the odometry (RVEL 0) and stop there;
        returns the last state."""
        start = None
        timeout = timeout or 10.0 + 3.0 * distance_mm / speed_mmps

        def step(st):
            nonlocal start
            p = self._pose_or_abort(st)
            if start is None:
                start = p
            c, s = math.cos(start[2]), math.sin(start[2])
            done = (p[0] - start[0]) * c + (p[1] - start[1]) * s
            rem = distance_mm - done - abs(st.v_mps) * 1000.0 * lag_s   # travel still to come
            if rem <= 1.0:
                return None
            v = max(min_speed_mmps, min(speed_mmps, math.sqrt(2.0 * accel_mmps2 * rem)))
            return v / 1000.0, 0.0
        return self.servo(step, timeout)

    def turn(self, angle_rad: float, speed_radps: float, accel_radps2: float,
             min_speed_radps: float = math.radians(3.0), timeout: float | None = None,
             lag_s: float = LAG_S):
        """Turn in place by ``angle_rad`` (+ CCW) by the odometry and stop there; returns
        the last state. ``self.turned_rad`` is the odometry's turn so far (unwrapped), kept
        up to date by :meth:`track_heading` afterwards."""
        self._heading_prev, self.turned_rad = None, 0.0
        sign = 1.0 if angle_rad >= 0 else -1.0
        timeout = timeout or 10.0 + 3.0 * abs(angle_rad) / speed_radps

        def step(st):
            self.track_heading(st)
            rem = abs(angle_rad) - sign * self.turned_rad - abs(st.omega_radps) * lag_s
            if rem <= math.radians(0.05):
                return None
            w = max(min_speed_radps, min(speed_radps, math.sqrt(2.0 * accel_radps2 * rem)))
            return 0.0, sign * w
        return self.servo(step, timeout)

    def track_heading(self, st):
        """Accumulate the odometry heading change of ``st`` into ``turned_rad``."""
        p = self.pose_mm(st)
        if p is None:
            return
        if self._heading_prev is not None:
            self.turned_rad += math.remainder(p[2] - self._heading_prev, 2 * math.pi)
        self._heading_prev = p[2]
