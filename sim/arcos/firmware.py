"""Per-robot ARCOS firmware: handshake, command dispatch, SIP schedule, watchdog.

The motion state itself lives in the shared :class:`sim.arcos.physics.Fleet`
(index ``self.i``); this class is the protocol side of one controller.

States: ``SYNC0`` -> ``SYNC1`` -> ``SYNC2`` (waiting for that SYNC number),
``SYNCED`` (handshake done, waiting for OPEN) and ``OPEN`` (servers running,
SIPs streaming). A wrong SYNC number restarts at SYNC0; CLOSE returns to SYNC0
and stops the robot. A client that goes away without CLOSE leaves the
controller OPEN and streaming, as on a real robot.
"""
from __future__ import annotations

import logging
import math
import struct

from sim.arcos import sipgen
from sim.arcos.mobilesim import SIM_SET_POSE, MobileSimDevices
from sim.arcos.physics import DEG, MODE_POS, wrap_pi
from sim.arcos.reports import config_values, sip_fields
from sim.arcos.wire import WireError, check_args, int_arg, two_bytes

log = logging.getLogger(__name__)

SYNC0, SYNC1, SYNC2, SYNCED, OPEN = "SYNC0", "SYNC1", "SYNC2", "SYNCED", "OPEN"

# command numbers (protocol notes §4)
PULSE, OPEN_CMD, CLOSE = 0, 1, 2
ENABLE, SETA, SETV, SETO, MOVE, ROTATE, SETRV, VEL, HEAD, DHEAD = 4, 5, 6, 7, 8, 9, 10, 11, 12, 13
SAY, CONFIG, ENCODER, RVEL, DCHEAD, SETRA, SONAR, STOP, VEL2 = 15, 18, 19, 21, 22, 23, 28, 29, 32
BUMPSTALL, HOSTBAUD, ESTOP, BATTERYINFO = 44, 50, 55, 62
ROTKP, ROTKV, ROTKI, TRANSKP, TRANSKV, TRANSKI = 82, 83, 84, 85, 86, 87
REVCOUNT, DRIFTFACTOR, TICKSMM = 88, 89, 93
# MobileSim's simulator commands (SIM_SET_POSE, the laser, SIMSTAT): sim.arcos.mobilesim
MOTION_CMDS = {MOVE, ROTATE, VEL, HEAD, DHEAD, RVEL, DCHEAD, VEL2}

FRONT_BUMP_BITS = 0x3E00    # bits 9-13: five front bumper segments
REAR_BUMP_BITS = 0x003E     # bits 1-5
STALL_BITS = 0x0101         # left and right wheel stall


class Firmware:
    def __init__(self, i: int, spec, fleet, emit, *, sip_cycle_s=0.1, watchdog_s=2.0,
                 serial=None, draw_delay=None, watchdog_resume=False):
        self.i = i
        self.spec = spec
        self.model = spec.model
        self.fleet = fleet
        self.emit = emit                  # emit(framed_bytes)
        self.name = spec.name or f"robot{i}"
        self.sip_cycle_s = float(sip_cycle_s)
        self.watchdog_s = float(watchdog_s)
        self.mobilesim = bool(getattr(spec, "mobilesim", True))
        if serial is None:
            serial = spec.serial
        if serial is None:
            # ARIA takes a peer with serial "SIM" for MobileSim (and then expects its
            # simulated laser); only claim it when we emulate MobileSim
            serial = "SIM" if self.mobilesim else f"ARCOS-SIM-{i}"
        self.serial = serial
        self.sim_devices = MobileSimDevices()   # laser and SIMSTAT (MobileSim's extensions)
        self.draw_delay = draw_delay      # callable -> start-up delay for an enable
        self.state = SYNC0
        self.last_rx = -math.inf
        self.watchdog_tripped = False
        self.watchdog_trips = 0
        self.watchdog_resume = bool(watchdog_resume)   # AROS-style: resume old setpoint
        self._saved_setpoint = None
        self.next_sip = math.inf
        self.encoder_mode = 0             # 0 off, 1 one packet, 2 stream
        self.sonar_on = True
        self.sonar_next = 0
        self.bumpstall = 0
        self.host_baud = 0
        self.pids = {"rot_kp": 40, "rot_kv": 20, "rot_ki": 0,
                     "trans_kp": 40, "trans_kv": 30, "trans_ki": 0}
        self.vel2_mode = False
        self.counts = {"sips": 0, "configs": 0, "encoders": 0, "commands": 0,
                       "ignored": 0, "bad_args": 0, "says": 0, "sessions": 0}
        self.history: list = []           # (t, cmd, value) of the last commands
        self._restore_flash()

    # ------------------------------------------------------------------
    def _restore_flash(self):
        """Working values back to the FLASH defaults (at start and on CLOSE)."""
        f, i, m = self.fleet, self.i, self.model
        f.ticks_mm[i] = m.ticks_mm
        f.drift[i] = m.drift_factor
        f.rev_count[i] = m.rev_count
        f.vmax[i], f.rvmax[i] = m.trans_vel_max, m.rot_vel_max
        f.acc[i], f.dec[i] = m.trans_accel, m.trans_decel
        f.racc[i], f.rdec[i] = m.rot_accel, m.rot_decel
        self.bumpstall = 0
        self.sonar_on = True

    @property
    def is_open(self) -> bool:
        return self.state == OPEN

    def reset_session(self, reason=""):
        """New session (new TCP connection) or CLOSE: stop, back to SYNC0."""
        if self.state == OPEN:
            log.info("robot %d: session closed (%s)", self.i, reason or "CLOSE")
        self.fleet.enable(self.i, False)
        self.state = SYNC0
        self.next_sip = math.inf
        self.encoder_mode = 0
        self.watchdog_tripped = False
        self._saved_setpoint = None
        self.sim_devices.reset()
        self._restore_flash()

    # ------------------------------------------------------------------
    def handle(self, payload: bytes, now: float):
        """One valid client packet (checksum already verified)."""
        if payload[:1] == bytes((SIM_SET_POSE,)) and self.state == OPEN:
            self.last_rx = now
            if self.watchdog_tripped:
                self._clear_watchdog()
            if len(payload) >= 14:
                x, y, th = struct.unpack_from("<iii", payload, 2)
                self.fleet.x[self.i], self.fleet.y[self.i] = x / 1000.0, y / 1000.0
                self.fleet.th[self.i] = wrap_pi(th * DEG)
                self.counts["commands"] += 1
            else:
                self.counts["bad_args"] += 1
            return
        cmd = payload[0]
        try:
            check_args(payload)
            intval = int_arg(payload)
        except WireError:
            self.counts["bad_args"] += 1
            return
        self.last_rx = now
        if self.watchdog_tripped:
            self._clear_watchdog()
        if len(self.history) > 64:
            del self.history[:32]
        self.history.append((now, cmd, intval))
        if self.state != OPEN:
            self._handle_sync(cmd, now)
            return
        self.counts["commands"] += 1
        if self.mobilesim and self.sim_devices.command(self, cmd, intval):
            return
        self._dispatch(cmd, intval, now)

    def _handle_sync(self, cmd, now):
        st = self.state
        if st == SYNCED:
            if cmd == OPEN_CMD:
                self.state = OPEN
                self.counts["sessions"] += 1
                self.next_sip = now + self.sip_cycle_s
                self.fleet.enable(self.i, False)
                log.info("robot %d: OPEN", self.i)
            elif cmd == 0:
                self.emit(sipgen.sync_reply(0))
                self.state = SYNC1
            elif cmd == CLOSE:
                self.state = SYNC0
            return
        want = {SYNC0: 0, SYNC1: 1, SYNC2: 2}[st]
        if cmd == want:
            if cmd == 2:
                self.emit(sipgen.sync_reply(2, self.name, self.model.robot_class,
                                            self.model.subclass))
                self.state = SYNCED
            else:
                self.emit(sipgen.sync_reply(cmd))
                self.state = SYNC1 if cmd == 0 else SYNC2
        elif cmd == 0:
            self.emit(sipgen.sync_reply(0))     # a fresh SYNC0 restarts the handshake
            self.state = SYNC1
        else:
            self.state = SYNC0                  # wrong SYNC: restart, no reply
            self.counts["ignored"] += 1

    def _dispatch(self, cmd, iv, now):
        f, i = self.fleet, self.i
        if cmd in MOTION_CMDS:
            if iv is None:
                self.counts["bad_args"] += 1
                return
            if not f.enabled[i]:
                self.counts["ignored"] += 1      # motors disabled: drive commands ignored
                return
            self._motion(cmd, iv)
            return
        if cmd == PULSE or cmd == OPEN_CMD or cmd == BATTERYINFO:
            return
        if cmd == CLOSE:
            self.reset_session("CLOSE")
            return
        if cmd == ENABLE:
            on = bool(iv)
            delay = self.draw_delay() if (on and self.draw_delay) else None
            f.enable(i, on, delay)
            return
        if cmd == CONFIG:
            self.emit(sipgen.config_packet(config_values(self)))
            self.counts["configs"] += 1
            return
        if cmd == ENCODER:
            self.encoder_mode = 0 if not iv else (1 if iv == 1 else 2)
            return
        if iv is None and cmd not in (SETO, STOP, ESTOP, SAY):
            self.counts["ignored"] += 1
            return
        if cmd == SETA:
            if iv > 0:
                f.acc[i] = min(iv, self.model.trans_accel_top)
            elif iv < 0:
                f.dec[i] = min(-iv, self.model.trans_accel_top)
        elif cmd == SETRA:
            if iv > 0:
                f.racc[i] = min(iv, self.model.rot_accel_top)
            elif iv < 0:
                f.rdec[i] = min(-iv, self.model.rot_accel_top)
        elif cmd == SETV:
            f.vmax[i] = max(0, min(iv, self.model.trans_vel_top))
        elif cmd == SETRV:
            f.rvmax[i] = max(0, min(iv, self.model.rot_vel_top))
        elif cmd == SETO:
            f.reset_odometry(i)
        elif cmd == STOP:
            f.stop(i)
        elif cmd == ESTOP:
            f.estop(i)
        elif cmd == SONAR:
            self.sonar_on = bool(iv)
        elif cmd == BUMPSTALL:
            self.bumpstall = max(0, min(3, iv))
        elif cmd == HOSTBAUD:
            self.host_baud = max(0, min(4, iv))
        elif cmd == SAY:
            self.counts["says"] += 1
        elif cmd == TICKSMM:
            if iv > 0:
                f.ticks_mm[i] = iv
            else:
                self.counts["bad_args"] += 1
        elif cmd == DRIFTFACTOR:
            f.drift[i] = iv
        elif cmd == REVCOUNT:
            rc = iv & 0xFFFF
            if rc > 0:
                f.rev_count[i] = rc
            else:
                self.counts["bad_args"] += 1
        elif ROTKP <= cmd <= TRANSKI:
            key = ("rot_kp", "rot_kv", "rot_ki", "trans_kp", "trans_kv", "trans_ki")[cmd - ROTKP]
            self.pids[key] = iv & 0xFFFF
        else:
            self.counts["ignored"] += 1

    def _motion(self, cmd, iv):
        f, i = self.fleet, self.i
        if cmd == VEL2:
            left, right = two_bytes(iv)
            vl, vr = left * self.model.vel2_divisor, right * self.model.vel2_divisor
            track = f.fw_track_mm()[i]
            f.set_vel(i, (vl + vr) / 2.0, (vr - vl) / track / DEG)
            self.vel2_mode = True
            return
        leaving_vel2, self.vel2_mode = self.vel2_mode, False
        if cmd == VEL:
            f.set_vel(i, v=float(iv), w=0.0 if leaving_vel2 else None)
        elif cmd in (RVEL, ROTATE):
            f.set_vel(i, v=0.0 if leaving_vel2 else None, w=float(iv))
        elif cmd == MOVE:
            f.move(i, float(iv))
        elif cmd == HEAD:
            f.head(i, iv * DEG)
        elif cmd == DHEAD:
            f.head(i, f.odo_th[i] + iv * DEG)
        elif cmd == DCHEAD:
            base = f.head_goal[i] if f.rmode[i] == MODE_POS else f.odo_th[i]
            f.head(i, base + iv * DEG)

    # ------------------------------------------------------------------
    def _clear_watchdog(self):
        self.watchdog_tripped = False
        saved, self._saved_setpoint = self._saved_setpoint, None
        if saved is not None and self.state == OPEN and self.fleet.enabled[self.i]:
            f, i = self.fleet, self.i
            f.tmode[i], f.rmode[i], f.v_sp[i], f.w_sp[i], f.move_goal[i], f.head_goal[i] = saved
            log.info("robot %d: watchdog cleared, resuming the previous setpoint", i)
        else:
            log.info("robot %d: watchdog cleared", self.i)

    def check_watchdog(self, now: float):
        if (self.state == OPEN and not self.watchdog_tripped and self.watchdog_s > 0
                and now - self.last_rx > self.watchdog_s):
            self.watchdog_tripped = True
            self.watchdog_trips += 1
            if self.watchdog_resume:
                f, i = self.fleet, self.i
                self._saved_setpoint = (f.tmode[i], f.rmode[i], f.v_sp[i], f.w_sp[i],
                                        f.move_goal[i], f.head_goal[i])
            self.fleet.stop(self.i)
            log.info("robot %d: watchdog: no client packet for %.1f s, stopping",
                     self.i, now - self.last_rx)

    def sip_due(self, now: float) -> bool:
        return self.state == OPEN and now >= self.next_sip

    def sonar_batch(self) -> list[int]:
        """Sonar numbers fired for the next SIP (round robin)."""
        ns = len(self.model.sonars)
        if not self.sonar_on or ns == 0:
            return []
        k = min(ns, self.model.sonars_per_sip)
        out = [(self.sonar_next + j) % ns for j in range(k)]
        self.sonar_next = (self.sonar_next + k) % ns
        return out

    def build_sip(self, now: float, sonar_readings) -> bytes:
        """Framed SIP (+ ENCODERpac if requested) and advance the schedule."""
        f, i = self.fleet, self.i
        self.next_sip += self.sip_cycle_s
        if self.next_sip <= now:
            self.next_sip = now + self.sip_cycle_s
        stall = 0
        if f.stalled[i]:
            stall = STALL_BITS | (FRONT_BUMP_BITS if f.v_prof[i] >= 0 else REAR_BUMP_BITS)
            if ((self.bumpstall & 1 and f.v_prof[i] > 0)
                    or (self.bumpstall & 2 and f.v_prof[i] < 0)):
                f.estop(i)
        out = sipgen.sip_packet(sip_fields(f, i, self.model, stall, self.sonar_on, sonar_readings))
        self.counts["sips"] += 1
        if self.encoder_mode:
            out += sipgen.encoder_packet(int(f.q_l[i]), int(f.q_r[i]))
            self.counts["encoders"] += 1
            if self.encoder_mode == 1:
                self.encoder_mode = 0
        return out
