"""Simulated time held while a test harness restarts a process on a running clock.

A process started after time 0 (a restart after kill -9) takes wall seconds to start (the
interpreter, its imports, opening its links) before its loop joins the clock; meanwhile
the other participants ran the clock on without it, as fast as the machine let them: the
simulated length of the outage followed the machine's load, and the whole stack spent
CPU on simulated time nobody needed. :func:`held_while_starting` does for a test harness
what the launcher does for a child it restarts (``mrobot_launch/simclock.py``): the
calling process holds time (:class:`mrobot_common.timehold.TimeHold`, a participant whose
next deadline is now) and leaves once the new process has sent its first
``SIM_CLOCK_ACK``, has exited, or after :data:`HOLD_TIMEOUT_S` wall seconds.
Start-up then costs wall time only, on any machine.
"""
from __future__ import annotations

import time

from mrobot_common import channels, clockwire
from mrobot_common.busclock import BusClock, clock_urls
from mrobot_common.timehold import TimeHold
from mrobot_common.udpm import ChannelReader

#: wall seconds a started process may take to join before time goes on without it
HOLD_TIMEOUT_S = 30.0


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
    try:
        with TimeHold(follower, "harness-hold", ack_at) as hold:
            proc = start()
            end = time.monotonic() + timeout_s
            while time.monotonic() < end and proc.pid not in seen and proc.poll() is None:
                acks.wait(0.05)
            held_s = hold.held_s
        return proc, held_s
    finally:
        acks.close()
        follower.close()
