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

See docs/arcos.md.
"""
from __future__ import annotations

import argparse
import logging
import math
import sys
from dataclasses import dataclass

import lcmtypes
from mrobot_common import auth, channels, cliargs, cmdcheck
from mrobot_common.daemon import (EXIT_CODES_HELP, Clock, ConfigError, LinkError, Loop,
                           run_main, setup_logging)
from mrobot_common.lcmbus import Bus, add_lcm_args, open_lcm
from mrobot_common.simtime import add_time_args, clock_from_args
from onboard.drivers import arcos_commands as cmds
from onboard.drivers.arcos_link import (CLOSING, OPENING, SYNCING, ArcosLink, LinkDown,
                                        check_url, open_serial)
from onboard.drivers.arcos_params import UnknownRobotError, params_for
from onboard.arcos_messages import config_key, config_message, state_message
from onboard.arcos_sources import CalibrationSources, PoseSelector
from onboard.calibration_store import Reapplier
from onboard.calibration_store import default_dir as default_calib_dir
from onboard.odometry import Calibration, EncoderOdometry, SipPoseUnwrapper

log = logging.getLogger("arcosd")

LS = lcmtypes.link_status_t
MC = lcmtypes.motion_cmd_t
RS = lcmtypes.robot_state_t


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
    """Injectable daemon core: a Bus, a link opener (url -> transport) and a Clock."""

    def __init__(self, bus: Bus, robot_id: int, url: str, *, opener=None, clock: Clock | None = None,
                 settings: Settings | None = None, loop: Loop | None = None,
                 verifier: auth.Verifier | None = None):
        self.bus = bus
        self.robot_id = channels.check_robot_id(robot_id)
        self.url = url
        self.opener = opener or (lambda u: open_serial(u, self.settings.baud))
        self.clock = clock or Clock()
        self.settings = settings or Settings()
        self.loop = loop or Loop(self.clock)
        self.auth = verifier or auth.Verifier(None, insecure=True, clock=self.clock.monotonic,
                                              window_s=self.settings.cmd_freshness_s,
                                              name="arcosd")
        self.ch_auth = channels.channel("ARCOS_AUTH", robot_id)
        self.checks = cmdcheck.Counts("arcosd")         # field checks, by reason
        self.ch_check = channels.channel("ARCOS_CMD_CHECK", robot_id)
        self.ch_state = channels.channel("STATE", robot_id)
        self.ch_config = channels.channel("FW_CONFIG", robot_id)
        self.ch_link = channels.channel("LINK", robot_id)
        self.ch_cmd = channels.channel("MOTION_CMD", robot_id)
        self.ch_calib = channels.channel("CALIB_WRITE", robot_id)
        self.ch_calib_status = channels.channel("CALIB_STATUS", robot_id)
        self.ch_motors = channels.channel("MOTOR_ENABLE", robot_id)
        self.ch_odo_calib = channels.channel("ODO_CALIB", robot_id)
        self.reapplier = (Reapplier(self.settings.calib_dir, robot_id)
                          if self.settings.calib_dir else None)
        self.transport = None
        self.link: ArcosLink | None = None
        self.odo = EncoderOdometry()
        self._odo_fraction = None        # saved fractional TicksMM in use, or None
        self._odo_resolved = None        # the CalibrationSources result it belongs to
        self.fw_pose = SipPoseUnwrapper()
        self.calib_sources = CalibrationSources(log)
        self.pose = PoseSelector(log, self.settings.encoder_timeout_s, self.settings.encoder_timeout_s)
        self._said_motors = False
        self.fatal: Exception | None = None
        self.last_error = ""
        self.connects = 0
        self.consecutive_failures = 0
        self._reconnect_tid = None
        self._totals = {"ok": 0, "bad": 0, "skipped": 0}
        self._last_link_state = None
        self._last_fw_config = None
        self._last_sip = None
        self._last_encoder = (0, 0)
        # motion state
        self.mode = None                 # None (idle) or an MC.MODE_* value
        self.sp_v = 0.0                  # mm/s
        self.sp_w = 0.0                  # deg/s
        self.accel = (0.0, 0.0, 0.0, 0.0)  # mm/s^2, deg/s^2, max mm/s, max deg/s
        self.wheels = (0.0, 0.0)         # mm/s
        self.cmd_expires = None
        self.cmd_received_at = None
        self.watchdog_at = None
        self._watchdog_tid = None
        self._last_integrate = None
        self._stop_key = None            # which stop is being re-sent, since when, done
        self._stop_since = 0.0
        self._stop_done = False
        self.counters = dict(cmd_accepted=0, cmd_rejected=0,
                             cmd_wrong_robot=0, cmd_bad_mode=0, cmd_bad_field=0, watchdog_stops=0,
                             watchdog_after_stop=0, stop_resends=0,
                             calib_writes=0, calib_rejected=0, calib_reads=0, states=0,
                             standing_commands=0, motor_requests=0, motor_rejected=0)

    # -- lifecycle ---------------------------------------------------------
    def start(self):
        self.bus.subscribe(self.ch_cmd, self._guard(self._on_motion_cmd), MC)
        self.bus.subscribe(self.ch_calib, self._guard(self._on_calib_write),
                           lcmtypes.calibration_write_t)
        self.bus.subscribe(self.ch_motors, self._guard(self._on_motor_enable),
                           lcmtypes.motor_enable_t)
        self.loop.add_reader(self.bus.fileno(), lambda: self.bus.drain(0))
        self.loop.call_every(self.settings.cycle_s, self._guard(self._on_cycle))
        self.loop.call_every(self.settings.link_publish_s, self._guard(self._publish_link))
        self.loop.call_every(self.settings.link_publish_s, self._guard(self._publish_auth))
        self._connect()

    def run(self):
        self.start()
        self.loop.run()

    def shutdown(self):
        """Stop the robot and end the session cleanly."""
        if self.link is not None and self.transport is not None:
            try:
                if self.link.up:
                    self.link.send(cmds.stop())
                self.link.close()
            except LinkDown:
                pass
        self._close_transport()
        self._set_state(LS.STATE_DOWN)
        self.auth.save_state(force=True)

    def _guard(self, fn):
        def wrapped(*a):
            try:
                fn(*a)
            except Exception as e:  # a daemon callback must never take the loop down
                log.exception("internal error in %s: %s", fn.__name__, e)
        wrapped.__name__ = fn.__name__
        return wrapped

    def _fail(self, exc: Exception):
        self.fatal = exc
        self.loop.stop(str(exc))

    # -- link management ---------------------------------------------------
    def _connect(self):
        self._reconnect_tid = None
        if self.loop.stopping:
            return
        s = self.settings
        try:
            self.transport = self.opener(self.url)
        except LinkDown as e:
            self._link_failed(str(e))
            return
        self.link = ArcosLink(self._write, self.clock, sync_timeout=s.sync_timeout_s,
                              max_sync_attempts=s.max_sync_attempts, sip_timeout=s.sip_timeout_s,
                              config_timeout=s.config_timeout_s,
                              encoder_timeout=s.encoder_timeout_s, pulse_s=s.pulse_s, model=s.model)
        self.loop.add_reader(self.transport.fileno(), self._guard(self._on_serial))
        self._set_state(LS.STATE_CONNECTING)
        try:
            self.link.start()
        except LinkDown as e:
            self._drop(str(e))

    def _write(self, data: bytes):
        if self.transport is None:
            raise LinkDown("link not open")
        self.transport.write(data)

    def _close_transport(self):
        if self.transport is not None:
            try:
                self.loop.remove_reader(self.transport.fileno())
            except Exception:
                pass
            self.transport.close()
            self.transport = None
        if self.link is not None:
            r = self.link.reader
            self._totals["ok"] += r.packets_ok
            self._totals["bad"] += r.packets_bad + self.link.undecodable
            self._totals["skipped"] += r.bytes_skipped
            self.link = None

    def _link_failed(self, reason: str):
        self.consecutive_failures += 1
        self.last_error = reason
        log.warning("link %s: %s", self.url, reason)
        self._set_state(LS.STATE_ERROR)
        n = self.settings.max_connect_failures
        if n and self.consecutive_failures >= n:
            self._fail(LinkError(f"{reason} ({self.consecutive_failures} consecutive failures)"))
            return
        if self._reconnect_tid is None:
            self._reconnect_tid = self.loop.call_later(self.settings.reconnect_delay_s,
                                                       self._guard(self._connect))

    def _drop(self, reason: str):
        was_up = self.link is not None and self.link.up
        self._close_transport()
        self._stop_motion_state()
        self.odo.reseed()
        self.fw_pose.reseed()
        if was_up:
            log.warning("link lost: %s", reason)
        self._link_failed(reason)

    def _on_serial(self):
        if self.transport is None or self.link is None:
            return
        try:
            data = self.transport.read()
            events = self.link.feed(data)
        except LinkDown as e:
            self._drop(str(e))
            return
        except UnknownRobotError as e:
            self._fail(ConfigError(str(e)))
            return
        self._handle_events(events)

    def _handle_events(self, events):
        for kind, value in events:
            if kind == "sip":
                self._on_sip(value)
            elif kind == "encoder":
                self._on_encoder(value)
            elif kind == "config":
                self._on_config(value)
            elif kind == "up":
                self._on_up(value)
            elif kind == "config_missing":
                log.warning("no CONFIGpac after %d requests", value)
                self._on_config(None)
            elif kind == "encoder_missing":
                log.warning("no ENCODERpac after %d ENCODER requests: not asking again "
                            "this session", value)

    def _on_up(self, identity):
        self.connects += 1
        self.consecutive_failures = 0
        self.last_error = ""
        p = self.link.params
        self.fw_pose.dist_conv = p.dist_conv
        self.fw_pose.angle_conv = p.angle_conv
        if self.calib_sources.last is None:      # until a CONFIGpac: the model's values
            self.odo.calib = self.calib_sources.resolve(None, p, provisional=True).calibration
        self.pose.link_up(self.clock.monotonic())
        log.info("connected to %s (%s %s) on %s", identity.name, identity.robot_class,
                 identity.subclass, self.url)
        if self.link.motors_enabled_at_open and not self._said_motors:
            self._said_motors = True
            log.info("motors were already enabled at OPEN, before ENABLE 1 (MobileSim and "
                     "AMRISim do this; ARCOS starts with them disabled)")
        if self.settings.standing_command and self.link.enable_motors:
            self._send_standing_command()
        if self.reapplier is not None:
            self._publish_calib_status(self.reapplier.on_connect(self.connects))
        self._set_state(LS.STATE_UP)

    def _send_standing_command(self):
        """Thesis Ch. 2.6: an empty motion command right after ENABLE lets the
        controller's start-up response delay run out before the first real command."""
        self.link.send(cmds.vel(0) + cmds.rvel(0))
        self.counters["standing_commands"] += 1

    def _publish_calib_status(self, status):
        if status is not None:
            status.utime = self.clock.utime()
            self.bus.publish(self.ch_calib_status, status)

    def _link_state(self) -> int:
        if self.link is None:
            return LS.STATE_ERROR if self.last_error else LS.STATE_DOWN
        if self.link.up:
            return LS.STATE_UP
        if self.link.phase in (SYNCING, CLOSING, OPENING):
            return LS.STATE_CONNECTING
        return LS.STATE_DOWN

    def _set_state(self, state: int):
        if state != self._last_link_state:
            self._last_link_state = state
            self._publish_link()

    def link_counters(self) -> dict:
        ok, bad, skipped = self._totals["ok"], self._totals["bad"], self._totals["skipped"]
        if self.link is not None:
            r = self.link.reader
            ok += r.packets_ok
            bad += r.packets_bad + self.link.undecodable
            skipped += r.bytes_skipped
        return {"packets_ok": ok, "packets_bad": bad, "bytes_skipped": skipped}

    def _publish_link(self):
        m = LS()
        m.utime = self.clock.utime()
        m.robot_id = self.robot_id
        m.link_name = "arcos"
        m.url = self.url
        m.state = self._link_state()
        m.connects = self.connects
        c = self.link_counters()
        m.packets_ok, m.packets_bad, m.bytes_skipped = c["packets_ok"], c["packets_bad"], c["bytes_skipped"]
        last_rx = self.link.last_rx if self.link is not None else None
        m.last_packet_age_s = (self.clock.monotonic() - last_rx) if last_rx is not None else -1.0
        m.last_error = self.last_error
        self._last_link_state = m.state
        self.bus.publish(self.ch_link, m)

    def _publish_auth(self):
        self.bus.publish(self.ch_auth, self.auth.status(self.robot_id, self.clock.utime()))
        self.bus.publish(self.ch_check, self.checks.status(self.robot_id, self.clock.utime()))
        self.auth.save_state()

    def _bad_fields(self, msg, ch) -> bool:
        """Check every field of an authenticated command; a bad one is counted by reason
        and the command rejected whole (the robot keeps its state until its watchdog)."""
        p = self.checks.check(msg, ch)
        if p is None:
            return False
        n = self.checks.by_reason[p.key]
        if n in (1, 10, 100) or n % 1000 == 0:
            log.warning("command rejected on %s from %r: %s (%d so far)", ch, msg.auth.sender_id,
                        p, n)
        return True

    # -- packets -------------------------------------------------------------
    def _on_encoder(self, lr):
        self._last_encoder = lr
        now = self.clock.monotonic()
        was_live = self.pose.encoder_live(now)
        if self.odo.update(*lr) is not None:
            if not was_live and self.pose.source == RS.POSE_FIRMWARE:
                # encoder odometry takes over from the firmware pose: start it there
                self.odo.reset(*self.fw_pose.pose)
            self.pose.encoder_step(now)

    def _on_config(self, c):
        """A CONFIGpac (None: none came after the bounded re-requests)."""
        res = self.calib_sources.resolve(c, self.link.params)
        m = config_message(self.robot_id, c, self.link.identity if self.link else None, res)
        key = config_key(m)
        if c is not None and self.reapplier is not None and self.link is not None:
            out, status = self.reapplier.on_config(c)
            if out:
                self.link.send(out)
            if out or self.reapplier.awaiting_readback:
                self.link.request_config()
            self._publish_calib_status(status)
        odo_changed = self._set_odometry_calibration(res, c)
        if key != self._last_fw_config or odo_changed:
            self._last_fw_config = key
            self._publish_odometry_calibration()
            m.utime = self.clock.utime()
            self.bus.publish(self.ch_config, m)

    def _set_odometry_calibration(self, res, c) -> bool:
        """The odometry integrates with the calibration in use, but with the saved
        calibration's fractional TicksMM while the firmware works with its integer (the
        firmware takes only integers; docs/calibration.md). True when it changed."""
        calib = res.calibration
        fraction = None
        if calib is not None and c is not None and self.reapplier is not None:
            fraction = self.reapplier.odometry_ticks_mm(c)
        if fraction is not None:
            calib = Calibration(fraction, calib.rev_count, calib.drift_factor).validate()
        changed = calib != self.odo.calib or fraction != self._odo_fraction
        if changed and (fraction is not None or self._odo_fraction is not None):
            log.info("odometry TicksMM %s", f"{fraction:.4f} (saved calibration; the firmware "
                     f"works with {res.values['ticks_mm']})" if fraction is not None
                     else f"{res.values['ticks_mm']} (the firmware's; no saved fraction for it)")
        self.odo.calib = calib
        self._odo_fraction = fraction
        self._odo_resolved = res
        return changed

    def _publish_odometry_calibration(self):
        m = lcmtypes.odometry_calibration_t()
        m.utime, m.robot_id = self.clock.utime(), self.robot_id
        res, cal = self._odo_resolved, self.odo.calib
        m.ticks_mm = float(cal.ticks_mm) if cal is not None else 0.0
        m.drift_factor = int(cal.drift_factor) if cal is not None else 0
        m.rev_count = int(cal.rev_count) if cal is not None else 0
        m.firmware_ticks_mm = int(res.values["ticks_mm"]) if res is not None else 0
        OC = lcmtypes.odometry_calibration_t
        m.ticks_mm_source = (OC.SOURCE_NONE if cal is None else OC.SOURCE_SAVED_FRACTION
                             if self._odo_fraction is not None else OC.SOURCE_INTEGER)
        m.saved_file = str(self.reapplier.path) if self._odo_fraction is not None else ""
        self.bus.publish(self.ch_odo_calib, m)

    def _on_sip(self, sip):
        self._last_sip = sip
        now = self.clock.monotonic()
        fw = self.fw_pose.update(sip.xpos, sip.ypos, sip.thpos)
        src = self.pose.update(now, self.odo.calib is not None, self.link.encoder_given_up)
        odo = None
        if self.odo.calib is not None and self.pose.encoder_live(now):
            odo = (self.odo.x_mm, self.odo.y_mm, self.odo.theta)
        m = state_message(self.robot_id, self.clock.utime(), sip, self.link.params, fw, odo, src,
                          (self.odo.left_ticks, self.odo.right_ticks))
        self.counters["states"] += 1
        self.bus.publish(self.ch_state, m)

    # -- commands ------------------------------------------------------------
    def _on_motion_cmd(self, ch, msg):
        c = self.counters
        if msg.robot_id != self.robot_id:
            c["cmd_wrong_robot"] += 1
            return
        if self.auth.check(msg, ch) is not None:     # forged, altered, replayed, stale...
            c["cmd_rejected"] += 1
            return
        if self._bad_fields(msg, ch):                  # NaN, inf, out of range, unknown mode
            c["cmd_bad_mode" if msg.mode not in cmdcheck.MOTION_MODES else "cmd_bad_field"] += 1
            return
        c["cmd_accepted"] += 1
        now = self.clock.monotonic()
        valid = self.settings.cmd_watchdog_s
        if msg.valid_for_s > 0:
            valid = min(valid, msg.valid_for_s)
        self.cmd_expires = now + valid
        self.cmd_received_at = now
        if self._watchdog_tid is not None:
            self.loop.cancel(self._watchdog_tid)
        self._watchdog_tid = self.loop.call_at(self.cmd_expires, self._guard(self._check_watchdog))
        prev = self.mode
        self.mode = msg.mode
        if msg.mode == MC.MODE_VELOCITY:
            self.sp_v = msg.v_mps * 1000.0
            self.sp_w = math.degrees(msg.omega_radps)
        elif msg.mode == MC.MODE_ACCEL:
            s = self.settings
            max_v = (msg.max_v_mps or s.default_max_v_mps) * 1000.0
            max_w = math.degrees(msg.max_omega_radps or s.default_max_omega_radps)
            self.accel = (msg.accel_mps2 * 1000.0, math.degrees(msg.alpha_radps2), max_v, max_w)
            if prev != MC.MODE_ACCEL:
                if prev == MC.MODE_VELOCITY:
                    pass                                  # continue from the set-point
                elif self._last_sip is not None and self.link is not None and self.link.params:
                    pv = self.link.params.vel_conv
                    sp = self._last_sip
                    self.sp_v = (sp.l_vel + sp.r_vel) * pv / 2.0
                    self.sp_w = (sp.rotvel / 10.0) if sp.rotvel is not None else 0.0
                else:
                    self.sp_v = self.sp_w = 0.0
                self._last_integrate = now
        elif msg.mode == MC.MODE_WHEEL:
            self.wheels = (msg.left_mps * 1000.0, msg.right_mps * 1000.0)
        self._send_motion(once=True)

    def _stop_motion_state(self):
        self.mode = None
        self.sp_v = self.sp_w = 0.0
        self.cmd_expires = None

    def _send_motion(self, once: bool = False):
        if self.link is None or not self.link.up:
            return
        p = self.link.params
        if self.mode == MC.MODE_STOP:
            if once:
                self.link.send(cmds.stop())
            return
        if self.mode == MC.MODE_ESTOP:
            if once:
                self.link.send(cmds.estop())
            return
        try:
            if self.mode in (MC.MODE_VELOCITY, MC.MODE_ACCEL):
                v = cmdcheck.finite_clamp(self.sp_v, -p.max_vel_mm_s, p.max_vel_mm_s)
                w = cmdcheck.finite_clamp(self.sp_w, -p.max_rvel_deg_s, p.max_rvel_deg_s)
                self.link.send(cmds.vel(v) + cmds.rvel(w))
            elif self.mode == MC.MODE_WHEEL:
                lim = p.max_vel_mm_s
                left = cmdcheck.finite_clamp(self.wheels[0], -lim, lim)
                right = cmdcheck.finite_clamp(self.wheels[1], -lim, lim)
                self.link.send(cmds.vel2(left, right, p.vel2_divisor))
        except ValueError as e:
            self._nonfinite_stop(str(e))

    def _nonfinite_stop(self, why: str):
        """A set-point that is not finite where it acts (it never comes from an accepted
        command): stop as the watchdog does instead of sending a bound."""
        self.checks.internal_stop(why)
        log.error("%s: stopping", why)
        self._stop_motion_state()
        self.mode = MC.MODE_ESTOP if self.settings.watchdog_action == "estop" else MC.MODE_STOP
        self._send_motion(once=True)

    def _on_cycle(self):
        if self.link is not None:
            try:
                self._handle_events(self.link.tick())
            except LinkDown as e:
                self._drop(str(e))
                return
        now = self.clock.monotonic()
        if self.mode in (MC.MODE_VELOCITY, MC.MODE_ACCEL, MC.MODE_WHEEL):
            if self._check_watchdog():
                return
            if self.mode == MC.MODE_ACCEL:
                dt = now - (self._last_integrate if self._last_integrate is not None else now)
                self._last_integrate = now
                a, alpha, max_v, max_w = self.accel
                try:
                    self.sp_v = cmdcheck.finite_clamp(self.sp_v + a * dt, -max_v, max_v)
                    self.sp_w = cmdcheck.finite_clamp(self.sp_w + alpha * dt, -max_w, max_w)
                except ValueError as e:
                    self._nonfinite_stop(str(e))
                    return
            self._send_motion()
        elif self.mode in (MC.MODE_STOP, MC.MODE_ESTOP):
            self._resend_stop(now)

    def _resend_stop(self, now: float):
        """STOP / ESTOP go out again every cycle until a SIP shows both wheels at rest
        (at most ``stop_resend_s``): one lost packet must not leave the last velocity
        running, since PULSE keeps the firmware's own watchdog fed."""
        key = (self.mode, self.cmd_received_at, self.watchdog_at)
        if key != self._stop_key:
            self._stop_key, self._stop_since, self._stop_done = key, now, False
        if self._stop_done:
            return
        sip = self._last_sip
        settled = now - self._stop_since >= self.settings.cycle_s * 1.5   # a SIP after it
        if settled and sip is not None and sip.l_vel == 0 and sip.r_vel == 0:
            self._stop_done = True
            return
        if now - self._stop_since > self.settings.stop_resend_s:
            self._stop_done = True
            log.warning("the robot still reports wheel speeds %d / %d %.0f s after %s; no "
                        "longer re-sending it", sip.l_vel if sip else 0, sip.r_vel if sip else 0,
                        self.settings.stop_resend_s,
                        "ESTOP" if key[0] == MC.MODE_ESTOP else "STOP")
            return
        self.counters["stop_resends"] += 1
        self._send_motion(once=True)

    def _check_watchdog(self) -> bool:
        """Stop the robot if the current motion command has expired. Runs from a
        one-shot timer at the exact deadline and from every cycle as a backstop."""
        if self.mode not in (MC.MODE_VELOCITY, MC.MODE_ACCEL, MC.MODE_WHEEL):
            return False
        now = self.clock.monotonic()
        if self.cmd_expires is None or now < self.cmd_expires:
            return False
        self.counters["watchdog_stops"] += 1
        self.watchdog_at = now
        # a commander that asked for a stop (zero velocities) and then went quiet: the robot
        # is already decelerating at the configured rate; STOP keeps that rate (an ESTOP
        # would brake harder than the stop that was asked for)
        stopping = ((self.mode == MC.MODE_VELOCITY and self.sp_v == 0 and self.sp_w == 0)
                    or (self.mode == MC.MODE_WHEEL and self.wheels == (0.0, 0.0)))
        self._stop_motion_state()
        if stopping:
            self.counters["watchdog_after_stop"] += 1
            self.mode = MC.MODE_STOP
            log.info("no fresh motion command for %.2f s after a commanded stop: STOP (the "
                     "configured deceleration)", self.settings.cmd_watchdog_s)
        else:
            self.mode = MC.MODE_ESTOP if self.settings.watchdog_action == "estop" else MC.MODE_STOP
            log.warning("no fresh motion command for %.2f s: %s", self.settings.cmd_watchdog_s,
                        self.settings.watchdog_action.upper())
        self._send_motion(once=True)
        return True

    def _on_calib_write(self, ch, msg):
        c = self.counters
        if (msg.robot_id != self.robot_id or self.auth.check(msg, ch) is not None
                or self._bad_fields(msg, ch)):        # a value outside the firmware's range
            c["calib_rejected"] += 1
            return
        if self.link is None or not self.link.up:
            c["calib_rejected"] += 1
            log.warning("calibration write rejected: link not up")
            return
        out = b""
        if msg.set_ticks_mm:
            out += cmds.ticksmm(msg.ticks_mm)
        if msg.set_drift_factor:
            out += cmds.driftfactor(msg.drift_factor)
        if msg.set_rev_count:
            out += cmds.revcount(msg.rev_count)
        if not out:                  # nothing to write: a read-back request; the next
            c["calib_reads"] += 1    # CONFIGpac is published even if unchanged
            self._last_fw_config = None
            self.link.request_config()
            return
        c["calib_writes"] += 1
        try:
            self.link.send(out)
            self.link.request_config()
        except LinkDown as e:
            self._drop(str(e))

    def _on_motor_enable(self, ch, msg):
        c = self.counters
        if (msg.robot_id != self.robot_id or self.auth.check(msg, ch) is not None
                or self._bad_fields(msg, ch) or self.link is None or not self.link.up):
            c["motor_rejected"] += 1
            return
        c["motor_requests"] += 1
        self._stop_motion_state()
        try:
            self.link.send(cmds.enable(bool(msg.enable)))
            if msg.enable and msg.standing_command:
                self._send_standing_command()
        except LinkDown as e:
            self._drop(str(e))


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
