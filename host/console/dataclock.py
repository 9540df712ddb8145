"""The clock the console judges the robots' data by (ages, staleness, the daemons' verdicts).

On the wall clock (real robots, the scaled clock of a simulation) it is the wall clock:
the robots publish in real time. On the simulated clock (``--time-source bus``, a
lock-step simulation) the daemons publish in simulated time, which runs faster or slower
than the wall clock with the machine's load: a cart's 2 Hz status may come every 2 wall
seconds on a loaded machine and still be on time. So there the console counts ages in
simulated seconds, and adds the wall seconds the simulated clock itself has been silent
(its master repeats the time every 50 ms even while it holds it): a simulation whose
clock master is gone stops moving, and then everything it showed ages and greys, as data
from a silent robot does. The console's own timers for people (heartbeats, the dead-man,
snapshots) stay on the wall clock whatever the source.
"""
from __future__ import annotations

import time

from mrobot_common.daemon import Clock

#: Wall seconds without a clock message before the silence counts (the master repeats
#: a held time every 50 ms).
SILENCE_GRACE_S = 0.25


class SimDataClock(Clock):
    """Simulated seconds of a :class:`mrobot_common.busclock.BusClock`, plus the wall
    seconds its master has been silent; never goes back."""

    def __init__(self, bus_clock, wall=time.monotonic):
        self.bus = bus_clock
        self.wall = wall
        self.rate = 1.0
        self._received = bus_clock.received
        self._heard = wall()
        self._last = bus_clock.monotonic()

    def silent_s(self) -> float:
        """Wall seconds since the last clock message, beyond the grace (0 while it ticks)."""
        now = self.wall()
        if self.bus.received != self._received:
            self._received, self._heard = self.bus.received, now
        return max(0.0, now - self._heard - SILENCE_GRACE_S)

    def monotonic(self) -> float:
        self._last = max(self._last, self.bus.monotonic() + self.silent_s())
        return self._last

    def time(self) -> float:
        return self.bus.time()


def data_clock(stamps: Clock) -> Clock:
    """The data clock for a console whose message stamps come from ``stamps``."""
    from mrobot_common.busclock import BusClock
    return SimDataClock(stamps) if isinstance(stamps, BusClock) else Clock()
