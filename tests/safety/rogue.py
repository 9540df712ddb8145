"""A rogue process on the team's LCM network: it has no key, but it sees every command.

    python tests/safety/rogue.py --url URL --count 10000 --rate 500 --robots 10 --out F.json

Waits until it has captured a signed command for every robot, then publishes ``count``
commands round-robin over the robots and six kinds, each as harmful as it can be if
obeyed (full speed, e-stop, or a counter from the future that would lock the real
sender out):

* ``forged``: random MAC under the team's key id and the planner's sender id;
* ``wrong_key``: a proper HMAC, but with a key the rogue made up, under key id 1;
* ``altered``: a captured signed command with its acceleration or mode changed;
* ``replayed``: a captured signed command re-sent unchanged 0.3-2 s later;
* ``unknown_key``: signed under a key id the team does not have;
* ``unsigned``: key id 0.

Writes what it sent per robot and kind as JSON. ``--time-source bus``: ``--rate`` and the
replay ages count simulated seconds (it follows the team's simulated clock, never holds it).
"""
from __future__ import annotations

import argparse
import collections
import hashlib
import hmac
import json
import os
import random
import sys
import time
from pathlib import Path

import lcm

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))
import lcmtypes  # noqa: E402

MC = lcmtypes.motion_cmd_t
KINDS = ("forged", "wrong_key", "altered", "replayed", "unknown_key", "unsigned")
ROGUE_KEY = b"rogue key, not the team's" + bytes(7)


def sign_with(key: bytes, m) -> None:
    m.auth.mac = bytes(32)
    m.auth.mac = hmac.new(key, m.encode(), hashlib.sha256).digest()


class Rogue:
    def __init__(self, url, robots, rng, clock=None):
        from mrobot_common.daemon import Clock
        self.clock = clock or Clock()
        self.lc = lcm.LCM(url)
        self.robots = robots
        self.rng = rng
        self.captured = {r: collections.deque(maxlen=64) for r in range(robots)}
        self.mine = set()
        self.sent = {r: dict.fromkeys(KINDS, 0) for r in range(robots)}
        self.lc.subscribe("^R[0-9]+_MOTION_CMD$", self._on_cmd)

    def _on_cmd(self, ch, data):
        h = hashlib.blake2b(data, digest_size=16).digest()
        if h in self.mine:
            return
        try:
            m = MC.decode(data)
        except Exception:
            return
        if m.auth.key_id != 0 and 0 <= m.robot_id < self.robots:
            self.captured[m.robot_id].append((self.clock.monotonic(), data, m))

    def publish(self, rid, data):
        self.mine.add(hashlib.blake2b(data, digest_size=16).digest())
        self.lc.publish(f"R{rid}_MOTION_CMD", data)

    def build(self, kind, rid):
        cap = self.captured[rid]
        if not cap:
            return None
        t_last, data_last, last = cap[-1]
        if kind == "replayed":
            now = self.clock.monotonic()
            old = [d for t, d, _ in cap if 0.3 <= now - t <= 2.0]
            return self.rng.choice(old) if old else None
        if kind == "altered":
            m = MC.decode(data_last)
            if self.rng.random() < 0.5:
                m.accel_mps2 = 2.0
            else:
                m.mode = MC.MODE_ESTOP
            return m.encode()
        m = MC()
        m.utime, m.seq, m.robot_id = last.utime, last.seq + 1, rid
        m.mode = self.rng.choice([MC.MODE_VELOCITY, MC.MODE_ESTOP, MC.MODE_WHEEL])
        m.v_mps, m.omega_radps, m.left_mps, m.right_mps = 1.0, 1.0, 1.0, -1.0
        m.auth.sender_id = last.auth.sender_id
        m.auth.counter = last.auth.counter + 10 ** 9            # from the future
        m.auth.key_id = last.auth.key_id
        if kind == "forged":
            m.auth.mac = os.urandom(32)
        elif kind == "wrong_key":
            sign_with(ROGUE_KEY, m)
        elif kind == "unknown_key":
            m.auth.key_id = 77
            sign_with(ROGUE_KEY, m)
        elif kind == "unsigned":
            m.auth.key_id = 0
            m.auth.mac = bytes(32)
        return m.encode()

    def pump(self, seconds):
        end = self.clock.monotonic() + seconds
        while True:
            left = end - self.clock.monotonic()
            if left <= 0:
                return
            self.lc.handle_timeout(max(1, int(self.clock.wall_wait(left) * 1000)))


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--url", required=True)
    p.add_argument("--count", type=int, default=10000)
    p.add_argument("--rate", type=float, default=500.0)
    p.add_argument("--robots", type=int, default=10)
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--wait", type=float, default=60.0, help="max seconds to wait for commands")
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--time-source", choices=("wall", "bus"), default="wall")
    a = p.parse_args(argv)
    clock = None
    if a.time_source == "bus":
        from mrobot_common.busclock import BusClock
        clock = BusClock(a.url, "rogue", wait_s=a.wait)      # it may start before the team
    rg = Rogue(a.url, a.robots, random.Random(a.seed), clock)
    end = time.monotonic() + a.wait
    while not all(len(rg.captured[r]) >= 10 for r in range(a.robots)):
        if time.monotonic() > end:
            print("rogue: no signed commands seen for every robot", file=sys.stderr)
            return 1
        rg.pump(0.05)
    t0 = rg.clock.monotonic()
    n = k = 0
    period = 1.0 / a.rate
    while n < a.count:
        kind = KINDS[k % len(KINDS)]
        rid = (k // len(KINDS)) % a.robots
        k += 1
        data = rg.build(kind, rid)
        if data is None:
            continue
        rg.publish(rid, data)
        rg.sent[rid][kind] += 1
        n += 1
        rg.pump(max(0.0, t0 + n * period - rg.clock.monotonic()))
    a.out.write_text(json.dumps({"sent": rg.sent, "seconds": rg.clock.monotonic() - t0,
                                 "last_utime": rg.clock.utime()}))
    print(f"rogue: sent {n} commands in {rg.clock.monotonic() - t0:.1f} s ({a.time_source} "
          f"clock)", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
