"""A minimal ARCOS firmware peer for daemon tests.

Speaks the real wire format over a real pty master fd or a TCP socket: answers
SYNC0/1/2, streams SIPs after OPEN (and ENCODERpacs after ENCODER 2), answers
CONFIG, and records every command it receives with its arrival time. Motion is
a trivial kinematic model (set-points reached instantly) so encoder counts and
wheel velocities follow the commands.

Two ways to run it: :meth:`FwPeer.start` runs it in a thread on the wall clock (for a
daemon in another process); with ``clock=`` (a ``FakeClock`` the daemon shares) nothing
runs by itself: the test calls :meth:`FwPeer.pump` after each step of the clock (it
reads what has arrived, answers, and sends the SIPs that have fallen due), so the
daemon's timing is checked in exact simulated time.
"""
from __future__ import annotations

import math
import os
import select
import socket
import threading
import time

from onboard.drivers import arcos_commands as C
from onboard.drivers.arcos_packet import PacketReader, frame, parse_command, split_bytes
from onboard.drivers.arcos_sip import ConfigPac, Sip, build_config, build_encoder, build_sip, build_sync2


def default_config(**kw):
    c = ConfigPac()
    vals = dict(robot_class="Pioneer", subclass="p3dx-sh", serial_number="PEER", four_mots=0,
                rot_vel_top=500, trans_vel_top=2200, rot_accel_top=1000, trans_accel_top=2000,
                pwm_max=1000, name="peer", sip_cycle_ms=50, host_baud=0, aux1_baud=0,
                has_gripper=0, front_sonar=1, rear_sonar=1, low_battery=110, rev_count=16570,
                watchdog_ms=2000, normal_mpacs=0, stall_val=300, stall_count=100, joy_vel=300,
                joy_rot_vel=50, rot_vel_max=300, trans_vel_max=1200, rot_accel=100, rot_decel=100,
                rot_kp=40, rot_kv=20, rot_ki=0, trans_accel=300, trans_decel=300, trans_kp=40,
                trans_kv=20, trans_ki=0, front_bumps=5, rear_bumps=5, has_charger=0,
                sonar_cycle=40, reset_baud=0, has_gyro=0, drift_factor=0, aux2_baud=0,
                aux3_baud=0, ticks_mm=128, shutdown_voltage=100, firmware_version="T.1")
    vals.update(kw)
    for k, v in vals.items():
        setattr(c, k, v)
    return c


class FwPeer:
    def __init__(self, *, kind="pty", subclass="p3dx-sh", sip_period=0.05, start_open=False,
                 config_drop=0, config_zero=0, track_mm=330.0, tcp_port=0, config=None,
                 clock=None):
        self.kind = kind
        self.clock = clock
        self.now = clock.monotonic if clock is not None else time.monotonic
        self.subclass = subclass
        self.sip_period = sip_period
        self.config = config or default_config(subclass=subclass)
        self.config_drop = config_drop        # ignore the first N CONFIG requests
        self.config_zero = config_zero        # answer the first N with zero calibration
        self.track_mm = track_mm
        self.lock = threading.Lock()
        self.received = []                    # (t_monotonic, cmd, argtype, value, payload)
        self.opened = start_open
        self.encoder_stream = False
        self.v = 0.0                          # mm/s
        self.w = 0.0                          # deg/s
        self.vel2 = None
        self.ticks = [0.0, 0.0]
        self.sips_sent = 0
        self.closes = 0
        self.sync_state = 0
        self._next_sip = None
        self._stop = threading.Event()
        self._thread = None
        self.reader = PacketReader()
        self._conn = None
        self._listener = None
        self.master = self.slave = None
        self.path = None
        self.tcp_port = tcp_port
        if kind == "pty":
            import tty
            self.master, self.slave = os.openpty()
            tty.setraw(self.slave)
            self.path = os.ttyname(self.slave)
        else:
            self._listener = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
            self._listener.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            self._listener.bind(("127.0.0.1", tcp_port))
            self._listener.listen(1)
            self.tcp_port = self._listener.getsockname()[1]
            self.path = f"socket://127.0.0.1:{self.tcp_port}"

    # -- lifecycle ---------------------------------------------------------
    def start(self):
        """A thread on the wall clock; on a test's clock, nothing (see :meth:`pump`)."""
        if self.clock is None:
            self._thread = threading.Thread(target=self._run, daemon=True)
            self._thread.start()
        return self

    def stop(self):
        self._stop.set()
        if self._thread:
            self._thread.join(2)
        for fd in (self.master, self.slave):
            if fd is not None:
                try:
                    os.close(fd)
                except OSError:
                    pass
        self.master = self.slave = None
        for s in (self._conn, self._listener):
            if s is not None:
                try:
                    s.close()
                except OSError:
                    pass
        self._conn = self._listener = None

    # -- helpers for tests ---------------------------------------------------
    def commands(self, cmd=None):
        with self.lock:
            return [r for r in self.received if cmd is None or r[1] == cmd]

    def clear(self):
        with self.lock:
            self.received.clear()

    # -- io ----------------------------------------------------------------
    def _fd(self):
        if self.kind == "pty":
            return self.master
        return self._conn.fileno() if self._conn else self._listener.fileno()

    def _write(self, data):
        try:
            if self.kind == "pty":
                os.write(self.master, data)
            elif self._conn is not None:
                self._conn.sendall(data)
        except OSError:
            pass

    def _run(self):
        while not self._stop.is_set():
            if self._read(max(0.0, min(0.02, self._sip_due() - self.now()))) is None:
                return
            self._emit_due()

    def pump(self):
        """On a test's clock: everything that has arrived, then the SIP if one is due
        (nothing once stopped)."""
        while True:
            got = self._read(0.0)
            if got is None:
                return
            if not got:
                break
        self._emit_due()

    def _sip_due(self) -> float:
        if self._next_sip is None:
            self._next_sip = self.now() + self.sip_period
        return self._next_sip

    def _read(self, timeout):
        """One select of at most ``timeout`` s and what it brings: True if a connection
        or bytes came, False if none, None once the peer is closed."""
        if self.master is None and self._listener is None:
            return None
        try:
            r, _, _ = select.select([self._fd()], [], [], timeout)
        except (OSError, ValueError):
            return None
        if not r:
            return False
        if self.kind == "tcp" and self._conn is None:
            self._conn, _ = self._listener.accept()
            return True
        try:
            data = os.read(self.master, 4096) if self.kind == "pty" else self._conn.recv(4096)
        except OSError:
            data = b""
        if not data:
            if self.kind == "tcp":
                self._conn.close()
                self._conn = None
            return False
        for p in self.reader.feed(data):
            self._on_command(p)
        return True

    def _emit_due(self):
        if self.now() >= self._sip_due():
            dt = self.sip_period
            self._next_sip += dt
            if self.opened:
                self._step(dt)
                self._send_sip()

    def _on_command(self, payload):
        try:
            cmd, argtype, value = parse_command(payload)
        except ValueError:
            return
        with self.lock:
            self.received.append((self.now(), cmd, argtype, value, bytes(payload)))
        if not self.opened:
            if cmd in (0, 1, 2) and cmd == self.sync_state:
                if cmd == 2:
                    self._write(frame(build_sync2("peer", "Pioneer", self.subclass)))
                    self.sync_state = 3
                else:
                    self._write(frame(bytes((cmd,))))
                    self.sync_state = cmd + 1
            elif cmd == C.OPEN and self.sync_state == 3:
                self.opened = True
                self.sync_state = 0
            elif cmd in (0, 1, 2):
                self.sync_state = 0
            return
        if cmd == C.CLOSE:
            self.closes += 1
            self.opened = False
            self.encoder_stream = False
            self.v = self.w = 0.0
            self.sync_state = 0
        elif cmd == C.VEL:
            self.v, self.vel2 = float(value), None
        elif cmd == C.RVEL:
            self.w, self.vel2 = float(value), None
        elif cmd == C.VEL2:
            self.vel2 = split_bytes(value)
        elif cmd in (C.STOP, C.ESTOP):
            self.v = self.w = 0.0
            self.vel2 = None
        elif cmd == C.ENCODER:
            self.encoder_stream = value >= 2
        elif cmd == C.CONFIG:
            if self.config_drop > 0:
                self.config_drop -= 1
                return
            c = self.config
            if self.config_zero > 0:
                self.config_zero -= 1
                c = default_config(subclass=self.subclass, ticks_mm=0, rev_count=0)
            self._write(frame(build_config(c)))
        elif cmd == C.TICKSMM:
            self.config.ticks_mm = value
        elif cmd == C.REVCOUNT:
            self.config.rev_count = value & 0xFFFF
        elif cmd == C.DRIFTFACTOR:
            self.config.drift_factor = value

    def _wheels(self):
        if self.vel2 is not None:
            left, right = self.vel2
            return left * 20.0, right * 20.0
        half = math.radians(self.w) * self.track_mm / 2.0
        return self.v - half, self.v + half

    def _step(self, dt):
        left, right = self._wheels()
        tm = self.config.ticks_mm or 128
        self.ticks[0] += left * dt * tm
        self.ticks[1] += right * dt * tm

    def _send_sip(self):
        left, right = self._wheels()
        s = Sip(moving=bool(left or right), xpos=0, ypos=0, thpos=0, l_vel=int(left),
                r_vel=int(right), battery_dv=125, stall_bumpers=0x0201, control=0, flags=1,
                compass=0, sonars=[(3, 1500)], grip_state=0, anport=0, analog=0, digin=0xFF,
                digout=0xFF, battery_x10=125, charge_state=0,
                rotvel=int(round(math.degrees((right - left) / self.track_mm) * 10)),
                fault_flags=0)
        pkt = frame(build_sip(s))
        if self.encoder_stream:
            pkt += frame(build_encoder(int(self.ticks[0]), int(self.ticks[1])))
        self.sips_sent += 1
        self._write(pkt)
