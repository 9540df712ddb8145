"""Simulated time held while a test harness restarts a process on a running clock.

A process started after time 0 (a restart after kill -9) takes wall seconds to start (the
interpreter, its imports, opening its links) before its loop joins the clock; meanwhile
the other participants ran the clock on without it, as fast as the machine let them: the
simulated length of the outage followed the machine's load, and the whole stack spent
CPU on simulated time nobody needed. :func:`held_while_starting` does for a test harness
what the launcher does for a child it restarts (``mrobot_launch/simclock.py``): the
calling process joins the master as a participant whose next deadline is now, so time
stops there (``sim.clock``'s deadline rule), and leaves once the new process has sent
its first ``SIM_CLOCK_ACK``, has exited, or after :data:`HOLD_TIMEOUT_S` wall seconds.
Start-up then costs wall time only, on any machine.
"""
from __future__ import annotations

import itertools
import os
import time

from mrobot_common import channels, clockwire
from mrobot_common.busclock import BusClock, clock_urls
from mrobot_common.lcmbus import open_lcm
from mrobot_common.udpm import ChannelReader

#: wall seconds a started process may take to join before time goes on without it
HOLD_TIMEOUT_S = 30.0
#: the hold's ack is repeated this often (wall seconds; the master's silence rule is 10 s)
REPEAT_S = 0.5
_instances = itertools.count(1_000_001)         # apart from the BusClock instances (1, 2 ...)


def held_while_starting(env: dict, start, timeout_s: float = HOLD_TIMEOUT_S):
    """``start()`` (returns a ``subprocess.Popen``-like object with ``pid`` and ``poll()``)
    with simulated time held until that process has joined the clock of ``env``
    (``$LCM_DEFAULT_URL``, ``$MROBOT_CLOCK_URL``); returns what ``start()`` returned and
    the simulated seconds that passed from the hold's first ack to the moment before it
    leaves (what the start-up cost the others: ~0 when the hold works)."""
    _, ack_at = clock_urls(env.get("LCM_DEFAULT_URL"), env)
    follower = BusClock(env.get("LCM_DEFAULT_URL"), "harness-hold")   # the time to hold at
    seen: set[int] = set()

    def on_ack(_channel, data):
        try:
            seen.add(clockwire.decode_ack(data).pid)
        except ValueError:                                  # foreign or corrupt: not an ack
            pass
    acks = ChannelReader(ack_at, channels.channel("SIM_CLOCK_ACK"), on_ack)
    lc = open_lcm(ack_at)
    name, instance, pid = clockwire.ack_name_part("harness-hold"), next(_instances), os.getpid()
    seq = itertools.count(1)

    def send(leaving: bool):
        at = follower.sim_us
        lc.publish(channels.channel("SIM_CLOCK_ACK"),
                   clockwire.encode_ack(follower.utime_us, next(seq), at, at, pid, name,
                                        instance, leaving))
    held_s = 0.0
    try:
        send(False)
        at0 = follower.sim_us
        proc = start()
        end, last = time.monotonic() + timeout_s, time.monotonic()
        while time.monotonic() < end and proc.pid not in seen and proc.poll() is None:
            acks.wait(0.05)
            if time.monotonic() - last >= REPEAT_S:
                send(False)
                last = time.monotonic()
        held_s = (follower.sim_us - at0) / 1e6
        return proc, held_s
    finally:
        send(True)
        acks.close()
        follower.close()
