"""Benchmarks for the ARCOS driver and arcosd.

1. Codec rates: command encoding and SIP-stream decoding (PacketReader +
   decode_sip) against a naive byte-by-byte pure-Python implementation
   measured in the same run (the baseline).
2. SIP arrival -> R<id>_STATE publish latency (p50/p99) through a real pty
   and the daemon core (goal: p99 <= 2 ms).
3. Motion command publish -> VEL bytes readable on the serial side.

Usage: python -m bench.bench_arcos [--quick]
"""
from __future__ import annotations

import argparse
import os
import select
import sys
import threading
import time
import tty

import lcm

import lcmtypes
from mrobot_common.lcmbus import Bus
from onboard.arcosd import ArcosDaemon, Settings
from onboard.drivers import arcos_commands as C
from onboard.drivers.arcos_packet import PacketReader, command, frame, parse_command
from onboard.drivers.arcos_sip import Sip, build_sip, build_sync2, decode_sip


# -- naive baseline ----------------------------------------------------------

def naive_checksum(payload):
    c = 0
    i = 0
    n = len(payload)
    while i + 1 < n:
        c += (payload[i] << 8) | payload[i + 1]
        c &= 0xFFFF
        i += 2
    if n & 1:
        c ^= payload[n - 1]
    return c


def naive_command(cmd, arg):
    body = [cmd]
    if arg < 0:
        body += [0x1B, (-arg) & 0xFF, ((-arg) >> 8) & 0xFF]
    else:
        body += [0x3B, arg & 0xFF, (arg >> 8) & 0xFF]
    c = naive_checksum(body)
    out = [0xFA, 0xFB, len(body) + 2] + body + [c >> 8, c & 0xFF]
    return bytes(out)


class NaiveReader:
    """Byte-at-a-time state machine, as a straightforward port of the C clients."""

    def __init__(self):
        self.state = 0
        self.buf = []
        self.count = 0

    def feed(self, data):
        out = []
        for b in data:
            if self.state == 0:
                if b == 0xFA:
                    self.state = 1
            elif self.state == 1:
                self.state = 2 if b == 0xFB else (1 if b == 0xFA else 0)
            elif self.state == 2:
                if 3 <= b <= 255:
                    self.count, self.buf, self.state = b, [], 3
                else:
                    self.state = 0
            else:
                self.buf.append(b)
                if len(self.buf) == self.count:
                    p = self.buf[:-2]
                    if naive_checksum(p) == (self.buf[-2] << 8 | self.buf[-1]):
                        out.append(bytes(p))
                    self.state = 0
        return out


def naive_decode_sip(p):
    def u16(i):
        return p[i] | (p[i + 1] << 8)

    def s16(i):
        v = u16(i)
        return v - 65536 if v > 32767 else v
    head = (u16(1) & 0x7FFF, u16(3) & 0x7FFF, s16(5), s16(7), s16(9), p[11], u16(12),
            s16(14), u16(16), p[18], [(p[20 + 3 * k], u16(21 + 3 * k)) for k in range(p[19])])
    e = 20 + 3 * p[19]
    tail = ()
    if len(p) >= e + 12:
        tail = (p[e], p[e + 1], p[e + 2], p[e + 3], p[e + 4], u16(e + 5), p[e + 7], s16(e + 8),
                u16(e + 10))
    return head + tail


def rates(fns, n, rounds=5):
    """Rates of several candidates, measured in alternating rounds (best round of
    each), so a disturbance on the shared machine hits all of them alike instead
    of one candidate's whole measurement."""
    best = [float("inf")] * len(fns)
    for _ in range(rounds):
        for i, fn in enumerate(fns):
            t0 = time.perf_counter()
            fn(n)
            best[i] = min(best[i], time.perf_counter() - t0)
    return [n / b for b in best]


def sample_sip(i=0):
    return Sip(moving=True, xpos=i & 0x7FFF, ypos=2, thpos=-3, l_vel=200, r_vel=210, battery_dv=125,
               stall_bumpers=0, control=0, flags=1, compass=0,
               sonars=[(k, 1000 + k) for k in range(8)], grip_state=0, anport=0, analog=0,
               digin=255, digout=255, battery_x10=1250, charge_state=0, rotvel=5, fault_flags=0)


def bench_codec(quick):
    n = 20_000 if quick else 200_000
    enc, encb, enc0 = rates([lambda k: [command(11, i % 1000 - 500) for i in range(k)],
                             lambda k: [C.vel(i % 1000 - 500) for i in range(k)],
                             lambda k: [naive_command(11, i % 1000 - 500) for i in range(k)]], n)
    pkt = frame(build_sip(sample_sip()))
    m = 2_000 if quick else 20_000
    stream = pkt * m

    def fast(k):
        r = PacketReader()
        for i in range(0, len(stream), 512):
            for p in r.feed(stream[i:i + 512]):
                decode_sip(p)

    def naive(k):
        r = NaiveReader()
        for i in range(0, len(stream), 512):
            for p in r.feed(stream[i:i + 512]):
                naive_decode_sip(p)
    dec, dec0 = rates([fast, naive], m)
    print(f"codec: int command encode {enc:,.0f}/s vs naive {enc0:,.0f}/s (x{enc / enc0:.2f}); "
          f"typed builder vel() with clamping {encb:,.0f}/s (x{encb / enc0:.2f})")
    print(f"codec: SIP stream read+decode ({len(pkt)} B SIPs, full 21-field decode) "
          f"{dec:,.0f}/s vs naive byte-by-byte reader + decode {dec0:,.0f}/s "
          f"(x{dec / dec0:.2f}); {dec * len(pkt) / 1e6:.1f} MB/s")


# -- latency over a pty ------------------------------------------------------

class PtyFirmware(threading.Thread):
    """Answers the handshake on a pty master; then writes SIPs on request and
    timestamps VEL commands it reads."""

    def __init__(self):
        super().__init__(daemon=True)
        self.master, self.slave = os.openpty()
        tty.setraw(self.slave)
        self.path = os.ttyname(self.slave)
        self.reader = PacketReader()
        self.opened = threading.Event()
        self.vel_times = []
        self.stop_flag = False

    def run(self):
        while not self.stop_flag:
            r, _, _ = select.select([self.master], [], [], 0.05)
            if not r:
                continue
            try:
                data = os.read(self.master, 4096)
            except OSError:
                return
            t = time.perf_counter()
            for p in self.reader.feed(data):
                cmd, _, _ = parse_command(p)
                if not self.opened.is_set():
                    if cmd in (0, 1) and len(p) == 1:
                        os.write(self.master, frame(bytes((cmd,))))
                    elif cmd == 2 and len(p) == 1:
                        os.write(self.master, frame(build_sync2("bench", "Pioneer", "p3dx-sh")))
                    elif cmd == C.OPEN:
                        self.opened.set()
                        os.write(self.master, frame(build_sip(sample_sip())))
                elif cmd == C.VEL:
                    self.vel_times.append(t)

    def send_sip(self, i):
        os.write(self.master, frame(build_sip(sample_sip(i))))


class TimedBus(Bus):
    def __init__(self, lc):
        super().__init__(lc)
        self.state_times = []

    def publish(self, channel, msg, stamp=True):
        super().publish(channel, msg, stamp)
        if channel == "R1_STATE":
            self.state_times.append(time.perf_counter())


def pct(xs, q):
    xs = sorted(xs)
    return xs[min(len(xs) - 1, int(q * len(xs)))]


def bench_latency(quick):
    fw = PtyFirmware()
    fw.start()
    lc = lcm.LCM("memq://")
    bus = TimedBus(lc)
    d = ArcosDaemon(bus, 1, fw.path, settings=Settings(cycle_s=0.1, sip_timeout_s=5.0,
                                                        cmd_freshness_s=5.0))
    d.start()
    end = time.monotonic() + 5
    while not (d.link and d.link.up) and time.monotonic() < end:
        d.loop.run_once(0.01)
    if not (d.link and d.link.up):
        raise SystemExit("bench: daemon did not connect over the pty")
    n = 300 if quick else 3000
    lat = []
    for i in range(n):
        k = len(bus.state_times)
        t0 = time.perf_counter()
        fw.send_sip(i)
        while len(bus.state_times) == k and time.perf_counter() - t0 < 1.0:
            d.loop.run_once(0.05)
        if len(bus.state_times) > k:
            lat.append(bus.state_times[k] - t0)
        if i % 50 == 0:
            d.loop.run_once(0)        # let timers (pulse, LINK) run now and then
    print(f"latency: SIP written to pty -> R1_STATE published: p50 {pct(lat, .5) * 1e3:.3f} ms, "
          f"p99 {pct(lat, .99) * 1e3:.3f} ms, max {max(lat) * 1e3:.3f} ms over {len(lat)} SIPs "
          f"(goal p99 <= 2 ms)")
    # command -> serial bytes
    m = 100 if quick else 1000
    cl = []
    for i in range(m):
        msg = lcmtypes.motion_cmd_t()
        msg.seq, msg.utime, msg.robot_id = i + 1, int(time.time() * 1e6), 1
        msg.mode, msg.v_mps = lcmtypes.motion_cmd_t.MODE_VELOCITY, 0.1 + (i % 10) / 100
        k = len(fw.vel_times)
        t0 = time.perf_counter()
        lc.publish("R1_MOTION_CMD", msg.encode())
        while len(fw.vel_times) == k and time.perf_counter() - t0 < 1.0:
            d.loop.run_once(0.002)
        if len(fw.vel_times) > k:
            cl.append(fw.vel_times[k] - t0)
        d.loop.run_once(0)
    print(f"latency: MOTION_CMD published -> VEL bytes read on the pty: p50 "
          f"{pct(cl, .5) * 1e3:.3f} ms, p99 {pct(cl, .99) * 1e3:.3f} ms over {len(cl)} commands")
    fw.stop_flag = True
    d.shutdown()
    d.loop.close()
    return pct(lat, .99)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m bench.bench_arcos", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--quick", action="store_true", help="short run")
    args = p.parse_args(argv)
    bench_codec(args.quick)
    bench_latency(args.quick)
    return 0


if __name__ == "__main__":
    sys.exit(main())
