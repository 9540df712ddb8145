"""Simulated time held while a process starts (a test's helper).

A restarted daemon spends its Python start-up and imports in wall time; meanwhile a
``sim.clock`` master runs time on for the other participants (at x40, one second of
start-up is 40 simulated seconds of the others' work, for nothing the test looks at).
:func:`held_while` joins the master as one more participant whose next deadline is always
the present (so time stands still: ``sim.clock``'s rule "it stops at each participant's
next deadline until that participant has acknowledged it"), runs ``start()`` and leaves
once the started process has acknowledged the clock itself (an ack with its pid on
``SIM_CLOCK_ACK``): from then on that process holds time as every participant does.
Written from the clock's wire messages (``sim_clock_t``, ``sim_clock_ack_t``), not from
the participants' code.
"""
from __future__ import annotations

import os
import time

import lcm

import lcmtypes
from mrobot_common import channels
from mrobot_common.busclock import clock_urls
from mrobot_common.lcmbus import resolve_url

#: (pid, instance) is a participant's key at the master: clear of BusClock's small counts
INSTANCE = 1 << 40
AHEAD_US = 3600 * 10**6


class _Hold:
    def __init__(self, url: str, env: dict, name: str):
        clock_at, ack_at = clock_urls(resolve_url(url), env)
        self.rx_clock, self.rx_ack, self.tx = lcm.LCM(clock_at), lcm.LCM(ack_at), lcm.LCM(ack_at)
        self.sim_us, self.acked_pids, self.seq, self.name = -1, set(), 0, name
        self.holding = False
        self.rx_clock.subscribe(channels.channel("SIM_CLOCK"), self._on_clock)
        self.rx_ack.subscribe(channels.channel("SIM_CLOCK_ACK"), self._on_ack)

    def _on_clock(self, _ch, data):
        self.sim_us = max(self.sim_us, lcmtypes.sim_clock_t.decode(data).sim_us)
        if self.holding:            # at once, as a participant does: a late ack is a lag
            self.ack()

    def _on_ack(self, _ch, data):
        m = lcmtypes.sim_clock_ack_t.decode(data)
        if not m.leaving:
            self.acked_pids.add(m.pid)

    def pump(self, wall_s: float) -> None:
        end = time.monotonic() + wall_s
        while time.monotonic() < end:
            for lc in (self.rx_clock, self.rx_ack):
                lc.handle_timeout(5)

    def ack(self, leaving: bool = False) -> None:
        m = lcmtypes.sim_clock_ack_t()
        self.seq += 1
        m.seq, m.pid, m.name, m.instance, m.leaving = self.seq, os.getpid(), self.name, INSTANCE, leaving
        # due now; it has nothing to process, so it says it is an hour ahead: it is never
        # the slowest (an ack of the time it heard would be some steps behind the master
        # by the time it arrives, and counted as a lag)
        m.next_us, m.sim_us = self.sim_us, self.sim_us + AHEAD_US
        self.tx.publish(channels.channel("SIM_CLOCK_ACK"), m.encode())


def held_while(url: str, env: dict, start, pid_of, timeout_s: float = 60.0,
               name: str = "test-hold"):
    """Hold the simulated time of the master beside ``url`` while ``start()`` runs and until
    the process ``pid_of(started)`` has acknowledged the clock; returns ``start()``'s result
    and the simulated seconds that passed from the hold taking effect to that
    acknowledgement (0 when time stood still)."""
    hold = _Hold(url, env, name)
    end = time.monotonic() + timeout_s
    try:
        while hold.sim_us < 0:
            if time.monotonic() > end:
                raise TimeoutError(f"no simulated time beside {url} within {timeout_s} s")
            hold.pump(0.02)
        hold.holding = True                               # acks every time it hears
        hold.pump(0.1)                                    # the master has it: time stops
        t0 = hold.sim_us
        started = start()
        pid, end = pid_of(started), time.monotonic() + timeout_s
        while pid not in hold.acked_pids:                 # (held time is repeated every 50 ms)
            if time.monotonic() > end:
                raise TimeoutError(f"process {pid} did not join the clock within {timeout_s} s")
            hold.pump(0.05)
        return started, (hold.sim_us - t0) / 1e6
    finally:
        hold.holding = False
        hold.ack(leaving=True)
