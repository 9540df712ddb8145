"""A test firmware that behaves as AMRISim (MobileSim's open-source successor) does.

Written for these tests from the facts of AMRISim's ``EmulatePioneer.cc``
(``handleCommand``, ``SIPGenerator::getPacket``, the CONFIG reply) and checked
against what ARIA's ``ArRobot::processMotorPacket`` and
``ArRobotConfigPacketReader::packetHandler`` read; it shares no code with the
project (not the driver's codec, not the simulator's): its own framing,
checksum and field packing. What it does as AMRISim does:

* TCP, one client; every connection is a new session. SYNC0/1/2 are echoed and
  an out-of-sequence SYNC jumps to the client's number (AMRISim's default, not
  ARCOS's restart at SYNC0). SYNC2 answers name "AMRISim", class, subclass.
* OPEN starts a SIP every 100 ms, always type 0x32; the motors are enabled
  from the start (``motors_enabled_at_open``, the "motors already enabled" case).
* SIP: XPOS/YPOS a 16-bit accumulator of mm / DistConvFactor, THPOS from degrees
  / AngleConvFactor, wheel speeds ``v -/+ rad(w) / DiffConvFactor``, BATTERY and
  BATTERYX10 both volts x 10, STALL bits 0 and 8, CONTROL 0, FLAGS bit 0 motors,
  no sonar, then GRIP_STATE, ANPORT, ANALOG, DIGIN, DIGOUT, BATTERYX10,
  CHARGESTATE, ROTVEL (0.1 deg/s), FAULTFLAGS, LATVEL, TEMPERATURE (-127 = none),
  STATE OF CHARGE.
* CONFIG answers serial "SIM", name "AMRISim", RevCount 0, DriftFactor 0,
  TicksMM 0, autobaud 2, through PowerbotChargeThreshold.
* ENCODER is accepted and ignored: no ENCODERpac, ever. The watchdog only warns.

Driven in lock step with the test (``pump``), on the clock the test gives it.
"""
from __future__ import annotations

import math
import select
import socket
import struct

DIST_CONV = 1.0            # p3dx-sh
ANGLE_CONV = 0.001534      # rad per unit
DIFF_CONV = 0.0056


def _ck(body: bytes) -> int:
    total = sum(int.from_bytes(body[i:i + 2], "big") for i in range(0, len(body) - 1, 2))
    total &= 0xFFFF
    if len(body) % 2:
        total ^= body[-1]
    return total


def packet(body: bytes) -> bytes:
    return b"\xfa\xfb" + struct.pack("B", len(body) + 2) + body + struct.pack(">H", _ck(body))


def _cstr(s: str) -> bytes:
    return s.encode() + b"\x00"


class AmrisimPeer:
    def __init__(self, clock, subclass="p3dx-sh", battery_v=13.0, motors_on_open=True):
        self.clock = clock
        self.subclass = subclass
        self.battery_v = battery_v
        self.motors_on_open = motors_on_open
        self.listener = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self.listener.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self.listener.bind(("127.0.0.1", 0))
        self.listener.listen(1)
        self.listener.setblocking(False)
        self.port = self.listener.getsockname()[1]
        self.url = f"socket://127.0.0.1:{self.port}"
        self.conn = None
        self.buf = b""
        self.received = []            # (t, cmd, int argument or None)
        self._new_session()

    def _new_session(self):
        self.sync = 0
        self.open = False
        self.motors = False
        self.next_sip = None
        self.x = self.y = 0.0         # mm, the simulated robot's odometry (and truth)
        self.th = 0.0                 # degrees
        self.v = 0.0                  # mm/s
        self.w = 0.0                  # deg/s
        self.last_step = None

    # -- io ----------------------------------------------------------------
    def close(self):
        for s in (self.conn, self.listener):
            if s is not None:
                s.close()

    def _send(self, data: bytes):
        if self.conn is not None:
            try:
                self.conn.sendall(data)
            except OSError:
                pass

    def pump(self):
        """Accept, read and answer what is pending; send what falls due now."""
        now = self.clock.monotonic()
        fds = [self.listener] + ([self.conn] if self.conn else [])
        ready, _, _ = select.select(fds, [], [], 0)
        if self.listener in ready:
            conn, _ = self.listener.accept()
            if self.conn is None:
                self.conn = conn
                self.buf = b""
                self._new_session()
            else:
                conn.close()
        if self.conn is not None and self.conn in ready:
            data = self.conn.recv(4096)
            if not data:
                self.conn.close()
                self.conn = None
                self._new_session()
            else:
                self.buf += data
                for body in self._packets():
                    self._command(body, now)
        self._step(now)
        if self.open and self.next_sip is not None and now >= self.next_sip:
            self.next_sip += 0.1
            self._send(packet(self.sip_body()))

    def _packets(self):
        out = []
        while True:
            i = self.buf.find(b"\xfa\xfb")
            if i < 0 or len(self.buf) < i + 3:
                return out
            n = self.buf[i + 2]
            if len(self.buf) < i + 3 + n:
                return out
            body = self.buf[i + 3:i + 1 + n]
            ck = int.from_bytes(self.buf[i + 1 + n:i + 3 + n], "big")
            self.buf = self.buf[i + 3 + n:] if _ck(body) == ck else self.buf[i + 1:]
            if _ck(body) == ck:
                out.append(body)

    # -- commands ----------------------------------------------------------
    @staticmethod
    def _int(body: bytes):
        if len(body) < 4 or body[1] not in (0x3B, 0x1B):
            return None
        mag = struct.unpack_from("<H", body, 2)[0]
        return -mag if body[1] == 0x1B else mag

    def _command(self, body: bytes, now: float):
        cmd, arg = body[0], self._int(body)
        self.received.append((now, cmd, arg))
        if not self.open:
            if self.sync == 3 and cmd == 1:            # OPEN after the handshake
                self.open = True
                self.motors = self.motors_on_open
                self.next_sip = now + 0.1
                self.last_step = now
            elif cmd == 2:
                self._send(packet(b"\x02" + _cstr("AMRISim") + _cstr("Pioneer")
                                  + _cstr(self.subclass)))
                self.sync = 3
            elif cmd in (0, 1):
                self._send(packet(bytes([cmd])))
                self.sync = cmd + 1                    # out of sequence: jump to the client's
            return
        if cmd == 2:                                   # CLOSE
            self._new_session()
        elif cmd == 4 and arg is not None:             # ENABLE
            self.motors = bool(arg)
        elif cmd == 11 and arg is not None:            # VEL
            self.v = float(arg)
        elif cmd == 21 and arg is not None:            # RVEL
            self.w = float(arg)
        elif cmd in (29, 55):                          # STOP, ESTOP
            self.v = self.w = 0.0
        elif cmd == 18:                                # CONFIG
            self._send(packet(self.config_body()))
        elif cmd == 7:                                 # SETO
            self.x = self.y = self.th = 0.0

    def _step(self, now: float):
        if not self.open or self.last_step is None:
            return
        dt = now - self.last_step
        self.last_step = now
        if not self.motors or dt <= 0:
            return
        mid = math.radians(self.th + self.w * dt / 2)
        self.x += self.v * dt * math.cos(mid)
        self.y += self.v * dt * math.sin(mid)
        self.th = math.remainder(self.th + self.w * dt, 360.0)

    # -- packets -----------------------------------------------------------
    def sip_body(self) -> bytes:
        xu = int(self.x / DIST_CONV) & 0xFFFF
        yu = int(self.y / DIST_CONV) & 0xFFFF
        th = int(math.radians(self.th) / ANGLE_CONV)
        rv = int(self.v + math.radians(self.w) / DIFF_CONV)
        lv = int(self.v - math.radians(self.w) / DIFF_CONV)
        dv = int(round(self.battery_v * 10))
        flags = 1 if self.motors else 0
        head = struct.pack("<BHHhhhBHhHBb", 0x32, xu, yu, th, lv, rv, dv, 0, 0, flags, 0, 0)
        tail = struct.pack("<bbbBBhBhhhbb", 0, 0, 0, 0xFF, 0xFF, dv, 0,
                           int(self.w * 10), 0, 0, -127, 0)
        return head + tail

    def config_body(self) -> bytes:
        b = bytearray(b"\x20")
        b += _cstr("Pioneer") + _cstr(self.subclass) + _cstr("SIM")
        b += struct.pack("<BHHHHH", 0, 9999, 9999, 9999, 9999, 400)
        b += _cstr("AMRISim")
        b += struct.pack("<BBBHHB", 100, 0, 0, 0, 1, 0)          # SipCycle .. RearSonar (byte)
        b += struct.pack("<HHHB", 0, 0, 2000, 0)                  # LowBattery, RevCount 0, Watchdog
        b += struct.pack("<HHHH", 0, 0, 0, 0)                     # StallVal .. JoyRotVel
        b += struct.pack("<HHHH", 150, 3000, 100, 100)            # RotVelMax, TransVelMax, RotAcc/Dec
        b += struct.pack("<HHH", 0, 0, 0)                         # rot kp kv ki
        b += struct.pack("<HH", 300, 300)                         # TransAccel, TransDecel
        b += struct.pack("<HHH", 0, 0, 0)                         # trans kp kv ki
        b += struct.pack("<BBBBBB", 0, 0, 0, 0, 2, 0)             # bumps, charger, sonar cycle,
        #                                                           autobaud 2, gyro
        b += struct.pack("<hBB", 0, 0, 0)                         # DriftFactor 0, AUX2/3 baud
        b += struct.pack("<HH", 0, 0)                             # TicksMM 0, ShutdownVoltage
        b += b"1.0\x00"                                           # firmware version
        b += struct.pack("<HHB", 0, 0, 0)                         # gyro CW/CCW, kinematics delay
        b += struct.pack("<HHHHHH", 0, 0, 0, 0, 0, 0)             # lat tops/max/acc/dec, charge thr.
        return bytes(b)
