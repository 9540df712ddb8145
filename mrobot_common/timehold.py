"""Simulated time held while a process that follows the bus clock is busy.

A process with no Loop on a :class:`~mrobot_common.busclock.BusClock` (a command-line
tool, the host's scan) follows time without holding it. When it computes for wall
seconds (a coverage plan) or waits for another process to start, the participants run
the clock on meanwhile, as fast as the machine lets them: the simulated length of that
pause followed the machine's load, and the whole simulation spent CPU on time nobody
used. :class:`TimeHold` joins the master as a participant of its own whose next deadline
is the present, so time stops there (``sim.clock``'s deadline rule), repeats that ack every
:data:`REPEAT_S` wall seconds (the master's silence rule is 10 s) and leaves at the end.
The pause then costs wall time only, on any machine. :func:`holding` is a hold on a bus
clock and nothing on any other clock (real or scaled time runs on by itself).
"""
from __future__ import annotations

import itertools
import os
import threading
from contextlib import nullcontext

from mrobot_common import clockwire
from mrobot_common.busclock import BusClock
from mrobot_common.lcmbus import open_lcm

#: the hold's ack is repeated this often (wall seconds)
REPEAT_S = 0.5
_instances = itertools.count(1_000_001)         # apart from the BusClock instances (1, 2 ...)


class TimeHold:
    """``with TimeHold(clock, name):`` simulated time stands still at the present (acks
    on ``ack_url``, by default the clock's own ack bus)."""

    def __init__(self, clock: BusClock, name: str = "hold", ack_url: str | None = None):
        self.clock = clock
        self.ack_url = ack_url or clock.ack_url
        self.name = name
        self._name_part = clockwire.ack_name_part(name)
        self._instance, self._pid = next(_instances), os.getpid()
        self._seq = itertools.count(1)
        self._stop = threading.Event()
        self._lc = self._thread = None
        self.at_us = 0

    @property
    def held_s(self) -> float:
        """Simulated seconds that passed since the hold's first ack (its lookahead and
        slack at most when the hold works)."""
        return (self.clock.sim_us - self.at_us) / 1e6

    def _send(self, leaving: bool) -> None:
        try:
            self._lc.publish(self.clock.ack_channel, clockwire.encode_ack(
                self.clock.utime_us, next(self._seq), self.at_us, self.at_us, self._pid,
                self._name_part, self._instance, leaving))
        except OSError:                         # like a lost datagram: the next one follows
            pass

    def _repeat(self) -> None:
        while not self._stop.wait(REPEAT_S):
            self._send(False)

    def __enter__(self) -> "TimeHold":
        self._lc = open_lcm(self.ack_url)
        self.at_us = self.clock.sim_us
        self._send(False)
        self._thread = threading.Thread(target=self._repeat, name=f"timehold-{self.name}",
                                        daemon=True)
        self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self._stop.set()
        self._thread.join()
        self._send(True)
        self._lc = None


def holding(clock, name: str = "hold"):
    """A :class:`TimeHold` on a bus clock; on any other clock a context that does nothing."""
    return TimeHold(clock, name) if isinstance(clock, BusClock) else nullcontext()
