"""The daemon template every process follows.

A daemon is one module with ``main(argv=None)`` that

1. builds its argument parser in a function (never at import),
2. turns argv + environment + config files into settings, exiting 2 with a
   message naming the field on a usage or config error,
3. opens its links from URLs and its LCM instance, exiting 1 on link or I/O error,
4. hands them, with a :class:`Clock`, to an injectable core that runs one
   :class:`Loop` (select over the LCM fd, the link fds and a signal wake-up pipe;
   periodic work on monotonic deadlines),
5. leaves the loop on SIGINT/SIGTERM, closes links cleanly and exits 0.

See ``docs/daemons.md`` for a worked example.
"""
from __future__ import annotations

import heapq
import logging
import math
import os
import select
import signal
import sys
import time
from typing import Callable

EXIT_OK = 0
EXIT_LINK = 1
EXIT_USAGE = 2

EXIT_CODES_HELP = ("exit codes: 0 clean shutdown, 1 link or I/O error, "
                   "2 usage or configuration error")


class ConfigError(Exception):
    """Bad configuration; the message names the file/field. Exit code 2."""


class LinkError(Exception):
    """A hardware link or I/O failure the daemon cannot recover from. Exit code 1."""


class Clock:
    """Injectable clock: ``monotonic()`` for deadlines, ``time()`` for stamps.

    ``rate`` is how many clock seconds pass per wall second (1 here; a
    :class:`mrobot_common.simtime.ScaledClock` runs faster): :class:`Loop` divides
    its select wait by it.
    """

    rate = 1.0

    def monotonic(self) -> float:
        return time.monotonic()

    def time(self) -> float:
        return time.time()

    def utime(self) -> int:
        return int(self.time() * 1e6)

    def wall_wait(self, dt: float) -> float:
        """Wall seconds a wait of ``dt`` clock seconds takes (at most: a bus clock's loop
        is woken through its slot)."""
        return max(0.0, dt) / self.rate

    def sleep(self, dt: float) -> None:
        """Block the calling thread ``dt`` clock seconds."""
        time.sleep(self.wall_wait(dt))

    def wait_until(self, mono: float, condition=None, poll_s: float = 0.05) -> bool:
        """Block until ``monotonic() >= mono`` or ``condition()`` holds (checked every
        ``poll_s`` clock seconds). True if the condition ended the wait."""
        while True:
            if condition is not None and condition():
                return True
            left = mono - self.monotonic()
            if left <= 0:
                return False
            self.sleep(min(left, poll_s) if condition is not None else left)

    def join_loop(self):
        """A slot through which a :class:`Loop` reports progress and is woken, or None
        (only :class:`mrobot_common.busclock.BusClock` has one)."""
        return None


class FakeClock(Clock):
    """Manually advanced clock for tests and replay."""

    def __init__(self, t0: float = 1_700_000_000.0):
        self._mono = 0.0
        self._wall = t0

    def monotonic(self):
        return self._mono

    def time(self):
        return self._wall

    def advance(self, dt: float):
        self._mono += dt
        self._wall += dt


class Loop:
    """One select loop: fd readers, timers on monotonic deadlines, signal wake-up."""

    def __init__(self, clock: Clock | None = None):
        self.clock = clock or Clock()
        self._readers: dict[int, Callable[[], None]] = {}
        self._timers: list = []
        self._tid = 0
        self.stopping = False
        self.stop_reason = ""
        self._wake_r, self._wake_w = os.pipe()
        os.set_blocking(self._wake_r, False)
        os.set_blocking(self._wake_w, False)
        self._old_handlers = {}
        self._old_wakeup = None
        self._slot = False          # the clock's LoopSlot once running (None: plain clock)

    # -- registration -----------------------------------------------------
    def add_reader(self, fd, callback: Callable[[], None]):
        fd = fd if isinstance(fd, int) else fd.fileno()
        self._readers[fd] = callback

    def remove_reader(self, fd):
        fd = fd if isinstance(fd, int) else fd.fileno()
        self._readers.pop(fd, None)

    def call_at(self, deadline: float, callback: Callable[[], None]) -> int:
        self._tid += 1
        heapq.heappush(self._timers, [deadline, self._tid, callback, None, True])
        return self._tid

    def call_later(self, delay: float, callback) -> int:
        return self.call_at(self.clock.monotonic() + delay, callback)

    def call_every(self, period: float, callback, first_delay: float | None = None) -> int:
        """Run ``callback`` every ``period`` s on fixed deadlines (no drift, no bursts)."""
        self._tid += 1
        t = self.clock.monotonic() + (period if first_delay is None else first_delay)
        heapq.heappush(self._timers, [t, self._tid, callback, period, True])
        return self._tid

    def cancel(self, tid: int):
        for entry in self._timers:
            if entry[1] == tid:
                entry[4] = False

    # -- signals ----------------------------------------------------------
    def install_signal_handlers(self, signals=(signal.SIGINT, signal.SIGTERM)):
        def handler(signum, frame):
            self.stop(f"signal {signal.Signals(signum).name}")
        for s in signals:
            self._old_handlers[s] = signal.signal(s, handler)
        self._old_wakeup = signal.set_wakeup_fd(self._wake_w)

    def restore_signal_handlers(self):
        for s, h in self._old_handlers.items():
            signal.signal(s, h)
        self._old_handlers.clear()
        if self._old_wakeup is not None:
            signal.set_wakeup_fd(self._old_wakeup)
            self._old_wakeup = None

    def stop(self, reason: str = "stop requested"):
        if not self.stopping:
            self.stopping = True
            self.stop_reason = reason
        try:
            os.write(self._wake_w, b"\0")
        except OSError:
            pass

    # -- running ----------------------------------------------------------
    def _run_due_timers(self) -> float:
        """Run every timer due at the clock's time now; returns that time."""
        now = self.clock.monotonic()
        while self._timers and self._timers[0][0] <= now:
            entry = heapq.heappop(self._timers)
            deadline, tid, cb, period, active = entry
            if not active:
                continue
            if period is not None:
                nxt = deadline + period
                if nxt <= now:  # we fell behind: skip missed ticks, keep the phase
                    nxt += period * (int((now - nxt) / period) + 1)
                entry[0] = nxt
                heapq.heappush(self._timers, entry)
            cb()
            if self.stopping:
                return now
        return now

    def _clock_slot(self):
        if self._slot is False:
            self._slot = self.clock.join_loop()
            if self._slot is not None:
                self.add_reader(self._slot.fileno(), self._slot.drain)
        return self._slot

    def run_once(self, max_wait: float = 1.0):
        """One round: due timers, one select (at most ``max_wait`` clock seconds), the
        ready readers, due timers again. On a bus clock the loop reports, before it
        waits, the time it has processed up to and is woken when its next deadline comes."""
        now = self._run_due_timers()
        if self.stopping:
            return
        wait, cur = max_wait, self.clock.monotonic()
        if self._timers:
            wait = max(0.0, min(wait, self._timers[0][0] - cur))
        slot = self._clock_slot()
        fds = list(self._readers) + [self._wake_r]
        if slot is not None:
            ready = self._wait_on_clock(slot, fds, now, cur + wait)
        else:
            try:
                ready, _, _ = select.select(fds, [], [], self.clock.wall_wait(wait))
            except InterruptedError:
                ready = []
        for fd in ready:
            if fd == self._wake_r:
                try:
                    while os.read(self._wake_r, 512):
                        pass
                except (BlockingIOError, OSError):
                    pass
                continue
            cb = self._readers.get(fd)
            if cb is not None:
                cb()
            if self.stopping:
                return
        self._run_due_timers()

    def _wait_on_clock(self, slot, fds, processed: float, wake: float) -> list:
        """The select of a loop on a bus clock: until a reader is ready, a timer falls due
        or simulated time reaches ``wake``. A clock message that brings none of these is
        handled here (the slot is told the new time and acknowledges it if that lets the
        master go on) without a round of the loop; returns the ready fds (none when time
        woke it: the clock's are drained)."""
        deadline = self._timers[0][0] if self._timers else math.inf
        due = min(wake, deadline)
        clock_fd = slot.fileno()
        while True:
            slot.enter_idle(processed, wake, deadline)
            try:
                ready, _, _ = select.select(fds, [], [], slot.wall_timeout(wake - processed))
            except InterruptedError:
                ready = []
            slot.leave_idle()
            if len(ready) != 1 or ready[0] != clock_fd:
                return ready
            slot.drain()
            processed = self.clock.monotonic()
            if processed >= due or self.stopping:
                return []

    def run(self, until: Callable[[], bool] | None = None, max_wait: float = 1.0):
        while not self.stopping and not (until and until()):
            self.run_once(max_wait)

    def close(self):
        self.restore_signal_handlers()
        if self._slot:
            self.remove_reader(self._slot.fileno())
            self._slot.close()
            self._slot = None
        for fd in (self._wake_r, self._wake_w):
            try:
                os.close(fd)
            except OSError:
                pass


def setup_logging(verbosity: int = 0, name: str | None = None):
    level = logging.WARNING - 10 * verbosity
    logging.basicConfig(level=max(logging.DEBUG, level), stream=sys.stderr,
                        format=f"%(asctime)s {name or '%(name)s'} %(levelname)s %(message)s")


def run_main(body: Callable[[], int | None]) -> int:
    """Run a daemon body mapping ConfigError -> 2, LinkError/OSError -> 1."""
    try:
        rc = body()
        return EXIT_OK if rc is None else rc
    except ConfigError as e:
        print(f"error: {e}", file=sys.stderr)
        return EXIT_USAGE
    except (LinkError, OSError) as e:
        print(f"error: {e}", file=sys.stderr)
        return EXIT_LINK
    except KeyboardInterrupt:
        return EXIT_OK
