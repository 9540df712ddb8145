"""Shared helpers for the sim.arcos tests: rigs over real ptys / TCP sockets."""
from __future__ import annotations

import socket
import time

import serial

from mrobot_common.daemon import FakeClock
from onboard.drivers.arcos_packet import PacketReader, command
from sim.arcos import Simulator, build_config

SYNC0, SYNC1, SYNC2 = 0, 1, 2
OPEN, CLOSE, PULSE = 1, 2, 0
ENABLE, SETA, SETV, SETO, MOVE, SETRV, VEL, HEAD, DHEAD = 4, 5, 6, 7, 8, 10, 11, 12, 13
CONFIG, ENCODER, RVEL, SETRA, SONAR, STOP, VEL2 = 18, 19, 21, 23, 28, 29, 32
BUMPSTALL, HOSTBAUD, ESTOP, BATTERYINFO, SAY = 44, 50, 55, 62, 15
REVCOUNT, DRIFTFACTOR, TICKSMM = 88, 89, 93


def make_config(n=1, **kw):
    kw.setdefault("tcp_base", 0)
    kw.setdefault("truth_errors", False)
    defaults = kw.pop("defaults", {})
    defaults.setdefault("startup_delay_s", (0.0, 0.0))
    return build_config(n_robots=n, defaults=defaults, **kw)


class FakeRig:
    """Simulator on a FakeClock; the client is pyserial on robot i's real pty.

    ``run(seconds)`` advances simulated time step by step and collects every
    packet the client reads, stamped with simulated time.
    """

    def __init__(self, n=1, robot=0, via="pty", **cfg):
        self.clock = FakeClock()
        self.sim = Simulator(make_config(n, **cfg), clock=self.clock)
        self.eps = self.sim.start()
        self.robot = robot
        self.reader = PacketReader()
        self.packets: list = []          # (sim_t, payload)
        self.port = None
        self.sock = None
        self.connect(via)

    def connect(self, via="pty"):
        ep = self.eps[self.robot]
        if via == "pty":
            self.port = serial.serial_for_url(ep["pty"], timeout=0)
        else:
            self.sock = socket.create_connection(("127.0.0.1", ep["tcp_port"]))
            self.sock.setblocking(False)
        self.reader = PacketReader()

    def disconnect(self):
        if self.port is not None:
            self.port.close()
            self.port = None
        if self.sock is not None:
            self.sock.close()
            self.sock = None

    def write(self, data: bytes):
        if self.port is not None:
            self.port.write(data)
        else:
            self.sock.sendall(data)

    def send(self, cmd, arg=None, **kw):
        self.write(command(cmd, arg, **kw))

    def _read_raw(self) -> bytes:
        if self.port is not None:
            return self.port.read(65536)
        if self.sock is None:
            return b""
        try:
            return self.sock.recv(65536)
        except BlockingIOError:
            return b""

    def collect(self):
        data = self._read_raw()
        if data:
            for p in self.reader.feed(data):
                self.packets.append((self.sim.t, p))

    def run(self, seconds: float):
        """Advance simulated time, delivering client bytes and collecting replies."""
        steps = int(round(seconds / self.sim.dt))
        for _ in range(steps):
            self.sim.poll(0.0)
            self.clock.advance(self.sim.dt)
            self.sim.tick()
            self.collect()
        self.sim.poll(0.0)
        self.collect()

    def take(self, types=None):
        out = [(t, p) for t, p in self.packets if types is None or p[0] in types]
        self.packets = []
        return out

    def handshake(self, open_=True, enable=True):
        for n in (SYNC0, SYNC1, SYNC2):
            self.send(n)
            self.run(0.02)
        got = self.take()
        if open_:
            self.send(OPEN)
            if enable:
                self.send(ENABLE, 1)
            self.run(0.02)
        return got

    def pulse_run(self, seconds, period=0.5):
        """Run while sending PULSE every ``period`` s (keeps the watchdog quiet)."""
        t = 0.0
        while t < seconds - 1e-9:
            self.send(PULSE)
            step = min(period, seconds - t)
            self.run(step)
            t += step

    def close(self):
        self.disconnect()
        self.sim.close()


class LiveClient:
    """Blocking client on a pty path or socket:// URL against a running simulator."""

    def __init__(self, url, timeout=0.05):
        self.ser = serial.serial_for_url(url, timeout=timeout)
        self.reader = PacketReader()

    def send(self, cmd, arg=None, **kw):
        self.ser.write(command(cmd, arg, **kw))

    def read_for(self, seconds):
        out = []
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            data = self.ser.read(4096)
            if data:
                now = time.monotonic()
                out += [(now, p) for p in self.reader.feed(data)]
        return out

    def wait_for(self, pred, timeout=3.0):
        end = time.monotonic() + timeout
        seen = []
        while time.monotonic() < end:
            data = self.ser.read(4096)
            for p in self.reader.feed(data):
                seen.append(p)
                if pred(p):
                    return p, seen
        return None, seen

    def close(self):
        self.ser.close()
