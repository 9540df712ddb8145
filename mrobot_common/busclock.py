"""A clock that follows simulated time published on LCM (``SIM_CLOCK``).

:class:`BusClock` is the participant side of the lock-step simulated clock whose master
is ``python -m sim.clock``. A receiver thread keeps the last published time; every
process of one simulation reads the same sequence of times, whatever the machine's load.

* ``time()`` = the master's ``utime`` / 1e6 (epoch seconds of simulated time);
* ``monotonic()`` = :data:`MONO_BASE` + simulated seconds since the master started;
* ``rate`` = simulated seconds per wall second measured over the last half second
  (at least 1): code that still waits in wall time (an ``lc.handle_timeout``) divides by
  it so that it polls about once per simulated wait.

Progress (back-pressure): each :class:`mrobot_common.daemon.Loop` on this clock takes a
:class:`LoopSlot`. Before it waits, the loop tells the slot the time it has processed up
to, when to wake it (its earliest timer, or the end of its ``max_wait``) and its next
deadline (its earliest timer). While the loop is idle in ``select`` and that wake-up has
not come, a new time is acknowledged on ``SIM_CLOCK_ACK`` at once (by the loop itself,
which reads the clock's socket, or by the receiver thread) when the ack can let the master
go further (:meth:`BusClock._ack_news`); when the wake-up comes the loop runs its timers
and acknowledges once it waits again. Every ack carries the next deadline: the master stops time there until the loop has acknowledged
it, so timers run at their simulated deadline (a ``max_wait`` is a poll, not a deadline), and it
never runs time more than its lookahead past the slowest acknowledgement (a loop busy with
input), so a process busy for 200 ms of wall time holds the whole simulation. A process with no Loop
(a test driving commands, a command-line tool) acknowledges nothing: it follows time
without holding it.
"""
from __future__ import annotations

import atexit
import itertools
import logging
import math
import os
import re
import threading
import time

from mrobot_common import channels
from mrobot_common.daemon import Clock, LinkError
from mrobot_common.udpm import ChannelReader

log = logging.getLogger(__name__)

ENV_CLOCK_URL = "MROBOT_CLOCK_URL"
#: Port offset of the clock's own udpm bus from the process's.
CLOCK_PORT_OFFSET = 1000
#: monotonic() at simulated time 0 (not 0, so "never" stamps of 0.0 stay in the past).
MONO_BASE = 1000.0
#: Longest wall wait of a loop on this clock when nothing wakes it (a fallback only).
MAX_WALL_WAIT_S = 0.1
#: Longest wall time between two acks of a participant whose acks change nothing (well
#: inside the master's default 10 s silence rule).
ACK_KEEPALIVE_S = 1.0
_instances = itertools.count(1)


def _sim_us_ceil(mono: float) -> int:
    """The first whole simulated microsecond at which a timer due at ``mono`` runs."""
    return math.ceil((mono - MONO_BASE) * 1e6)


def _port_plus(url: str, offset: int) -> str:
    m = re.fullmatch(r"(udpm://[0-9.]+):(\d+)(\?.*)?", url or "")
    if not m:
        return url
    return f"{m.group(1)}:{int(m.group(2)) + offset}{m.group(3) or ''}"


def clock_urls(url: str, env=None) -> tuple[str, str]:
    """The LCM URLs of ``SIM_CLOCK`` and of ``SIM_CLOCK_ACK`` beside the process bus ``url``:
    ``$MROBOT_CLOCK_URL`` (else the same udpm group on port + 1000) and that port + 1000.
    Two ports of their own: the hundreds of clock messages a second never wake the daemons'
    own LCM instances, and no participant is woken by the others' acks (an LCM instance
    that only publishes receives nothing). Other URLs are used as they are."""
    env = os.environ if env is None else env
    base = env.get(ENV_CLOCK_URL) or _port_plus(url, CLOCK_PORT_OFFSET)
    return base, _port_plus(base, CLOCK_PORT_OFFSET)


class LoopSlot:
    """One Loop's state on a :class:`BusClock` (used by ``Loop`` only)."""

    def __init__(self, clock: "BusClock"):
        self.clock = clock
        self._r, self._w = os.pipe()
        os.set_blocking(self._r, False)
        os.set_blocking(self._w, False)
        self.idle = False
        self.processed_us = clock.sim_us
        self.wake_us = math.inf         # wake the loop then (its timer, or the end of its wait)
        self.deadline_us = math.inf     # its next timer: the master stops time there
        self.woken = False
        self.owner = False              # this loop reads the clock's LCM itself

    def fileno(self) -> int:
        return self.clock._input.fileno() if self.owner else self._r

    @staticmethod
    def wall_timeout(dt: float) -> float:
        """The select timeout of a loop that waits ``dt`` simulated seconds: none when
        the wait is over, else :data:`MAX_WALL_WAIT_S` (a fallback). Time moves only
        with a clock message, and every one that can end the wait wakes the loop (the
        owner reads the clock's socket; another loop's pipe is written when its wake-up
        time comes), so a timeout of ``dt / rate`` only woke the loop early, again and
        again while the master held time (some thirteen rounds of the loop per clock
        message)."""
        return MAX_WALL_WAIT_S if dt > 0 else 0.0

    def drain(self) -> None:
        if self.owner:
            self.clock._handle_pending()
            return
        try:
            while os.read(self._r, 512):
                pass
        except (BlockingIOError, OSError):
            pass

    def enter_idle(self, processed_mono: float, wake_mono: float, deadline_mono: float) -> None:
        """Every timer due up to ``processed_mono`` has run; wake me at ``wake_mono``; my
        next timer is due at ``deadline_mono`` (``inf``: none)."""
        self.clock._slot_idle(self, processed_mono, wake_mono, deadline_mono)

    def leave_idle(self) -> None:
        with self.clock._lock:
            self.idle = False

    def _wake(self) -> None:
        if not self.woken:
            self.woken = True
            try:
                os.write(self._w, b"\0")
            except OSError:
                pass

    def close(self) -> None:
        self.clock._drop_slot(self)
        for fd in (self._r, self._w):
            try:
                os.close(fd)
            except OSError:
                pass


class BusClock(Clock):
    """Simulated time from ``SIM_CLOCK``; see the module docstring."""

    def __init__(self, url: str | None = None, name: str = "", wait_s: float = 10.0,
                 channel: str | None = None, ack_channel: str | None = None):
        """``url``: the process's LCM URL (the clock uses :func:`clock_urls` of it)."""
        from mrobot_common import clockwire          # (lcmtypes: not at import)
        from mrobot_common.lcmbus import open_lcm, resolve_url
        self._wire = clockwire
        self.name = name or "process"
        self._name_part = clockwire.ack_name_part(self.name)
        self.pid = os.getpid()
        self.instance = next(_instances)
        self.channel = channel or channels.channel("SIM_CLOCK")
        self.ack_channel = ack_channel or channels.channel("SIM_CLOCK_ACK")
        clock_at, ack_at = clock_urls(resolve_url(url))
        self.ack_url = ack_at               # (mrobot_common.timehold acks there too)
        self._input = ChannelReader(clock_at, self.channel, self._on_clock)
        self._ack_lc = (open_lcm(ack_at) if ack_at != clock_at or self._input.lc is None
                        else self._input.lc)                                  # publishes only
        self._lock = threading.Lock()
        self._tick = threading.Condition(self._lock)
        self._waiters = 0               # threads waiting on _tick (none: no notify per message)
        self._slots: list[LoopSlot] = []
        self._send_lock = threading.Lock()
        self._left = False
        self.sim_us = -1
        self.utime_us = 0
        self.scale = 1.0
        self.received = 0
        self.decode_errors = 0
        self.acks_sent = 0
        self.acks_saved = 0
        self._ack_seq = 0
        self._acked: tuple[int, int, float] | None = None   # (sim_us, next_us, wall) last sent
        self._repeat = False            # the last time was the master's repeat: time is held
        self._step_us = 0               # the master's last step
        self._lookahead_us = 0
        self._rate = 1.0
        self._rate_mark = None
        self._closed = False
        self._owner: LoopSlot | None = None
        self._in_owner = False
        self._closing = False
        self._thread = None
        self._start_receiver()
        with self._tick:
            if not self._wait_tick(lambda: self.sim_us >= 0, wait_s):
                self._closed = True
                raise LinkError(f"no simulated time on {self.channel} within {wait_s:g} s "
                                "(start the clock master: python -m sim.clock)")
        atexit.register(self.close)

    # -- the clock ----------------------------------------------------------
    def monotonic(self) -> float:
        return MONO_BASE + self.sim_us / 1e6

    def time(self) -> float:
        return self.utime_us / 1e6

    def utime(self) -> int:
        return self.utime_us

    @property
    def rate(self) -> float:
        return self._rate

    def wall_wait(self, dt: float) -> float:
        if dt <= 0:
            return 0.0
        return min(dt / self._rate, MAX_WALL_WAIT_S)

    def sleep(self, dt: float) -> None:
        """Block until ``dt`` simulated seconds have passed."""
        self.wait_until(self.monotonic() + dt)

    def wait_until(self, mono: float, condition=None, poll_s: float = 0.05) -> bool:
        """Block until ``monotonic() >= mono`` or ``condition()`` is true (checked at least
        every ``poll_s`` simulated seconds). True if the condition ended the wait."""
        target_us = (mono - MONO_BASE) * 1e6
        while True:
            if condition is not None and condition():
                return True
            with self._tick:
                if self.sim_us >= target_us:
                    return False
                step_us = self.sim_us + poll_s * 1e6 if condition is not None else target_us
                self._wait_tick(lambda: self.sim_us >= min(step_us, target_us) or self._closed,
                                MAX_WALL_WAIT_S)
                if self._closed:
                    return False

    def _wait_tick(self, predicate, timeout: float) -> bool:
        """``_tick.wait_for`` (lock held), counted so that a clock message wakes only when
        a thread waits."""
        self._waiters += 1
        try:
            return self._tick.wait_for(predicate, timeout=timeout)
        finally:
            self._waiters -= 1

    def join_loop(self) -> LoopSlot:
        """A slot for the calling thread's Loop. The first loop takes over reading the
        clock's LCM from the receiver thread (one wake-up per clock message instead of
        two; while it runs a callback, time stands still in this process too, within the
        lookahead); other threads' waits keep being woken."""
        slot = LoopSlot(self)
        take = False
        with self._lock:
            self._slots.append(slot)
            if self._owner is None:
                self._owner, take = slot, True
        with self._send_lock:
            self._left = False
            self._acked = None                  # (re)joining: the first ack always goes
        if take:
            self._stop_receiver()
            slot.owner = True
        return slot

    # -- receiving ----------------------------------------------------------
    def _start_receiver(self) -> None:
        self._thread_stop = False
        self._thread = threading.Thread(target=self._receive, name=f"busclock-{self.name}",
                                        daemon=True)
        self._thread.start()

    def _stop_receiver(self) -> None:
        self._thread_stop = True
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join()
        self._thread = None

    def _receive(self) -> None:
        rx = self._input.rx
        try:
            if rx is not None:                  # a blocking read: one recv per clock message
                rx.set_wait(0.05)
            while not (self._closed or self._thread_stop):
                if rx is None:
                    self._input.wait(0.05)
                else:
                    rx.dispatch_one(self.channel, self._on_clock)
        except OSError as e:                    # the bus went away: stop following it
            if not self._closed:
                log.warning("%s: clock receive failed: %s", self.name, e)
        finally:
            if rx is not None and not self._closed:
                try:
                    rx.set_wait(0)              # the owning loop reads without blocking
                except OSError:
                    pass

    def _handle_pending(self, most: int = 1000) -> None:
        """The owning loop's reader: every clock message waiting, without blocking."""
        self._in_owner = True
        try:
            self._input.handle_pending(most)
        finally:
            self._in_owner = False

    def _on_clock(self, channel, data) -> None:
        try:
            m = self._wire.decode_clock(data)
        except Exception:                       # foreign or corrupt: counted, dropped
            self.decode_errors += 1
            return
        with self._tick:
            self.received += 1
            if m.sim_us < self.sim_us:          # a stale repeat: time never goes back
                return
            self._repeat = m.sim_us == self.sim_us
            if not self._repeat and self.sim_us >= 0:
                self._step_us = m.sim_us - self.sim_us
            self._lookahead_us = m.lookahead_us
            self.sim_us, self.utime_us = m.sim_us, m.utime
            self.scale = m.scale_milli / 1000 if m.scale_milli > 0 else 1.0
            self._measure_rate()
            if self._waiters:
                self._tick.notify_all()
            ack = None if self._in_owner else self._ack_value()   # the owner acks when idle
        if ack is not None:
            self._send_ack(*ack)

    def _measure_rate(self) -> None:
        now = time.monotonic()
        if self._rate_mark is None:
            self._rate_mark = (now, self.sim_us)
            return
        w0, s0 = self._rate_mark
        if now - w0 >= 0.5:
            self._rate = max(1.0, min(self.scale, (self.sim_us - s0) / 1e6 / (now - w0)))
            self._rate_mark = (now, self.sim_us)

    def _ack_value(self):
        """(time every slot has processed, earliest deadline of the slots) with the lock
        held; None without a slot. An idle slot whose deadline has come is woken."""
        if not self._slots:
            return None
        now = self.sim_us
        done, nxt = now, math.inf
        for s in self._slots:
            if not (s.idle and now < s.wake_us):   # busy, or a timer fell due: it runs first
                if s.idle and not s.owner:      # (the owner is woken by the clock's fd)
                    s._wake()
                if s.processed_us < done:
                    done = s.processed_us
            if s.deadline_us < nxt:
                nxt = s.deadline_us
        return done, (int(nxt) if nxt != math.inf else -1)

    def _slot_idle(self, slot: LoopSlot, processed_mono: float, wake_mono: float,
                   deadline_mono: float) -> None:
        """The loop has run every timer due up to ``processed_mono``: its wake-up and its
        next timer are later, so at least a microsecond later. A timer one float step
        above a whole microsecond (3201.2400000000002 against the clock's 3201.24) rounds
        up to the present, which the master takes for a deadline that has come: it held
        time there while the loop waited for a time after it (a scan stood still for
        good 36.7 simulated minutes in)."""
        with self._lock:
            slot.processed_us = int(round((processed_mono - MONO_BASE) * 1e6))
            after = slot.processed_us + 1
            slot.wake_us = max(_sim_us_ceil(wake_mono), after)
            slot.deadline_us = max(_sim_us_ceil(deadline_mono), after) \
                if math.isfinite(deadline_mono) else math.inf
            slot.woken = False
            slot.idle = True
            ack = self._ack_value()
        if ack is not None:
            self._send_ack(*ack)

    def _drop_slot(self, slot: LoopSlot) -> None:
        with self._lock:
            if slot in self._slots:
                self._slots.remove(slot)
            last = not self._slots
            if slot is self._owner:
                self._owner = None
                slot.owner = False
                if not self._closing:
                    self._start_receiver()
        if last and self.acks_sent:
            self._send_ack(self.sim_us, -1, leaving=True)

    def _ack_news(self, sim_us: int, next_us: int) -> bool:
        """Whether an ack of (``sim_us``, ``next_us``) can let the master go further than
        the last one sent (send lock held). The master lets time go to the smaller of
        this process's next deadline (plus its slack) and its acknowledged time plus the
        lookahead: a new deadline changes that; a later time moves the second, and is sent
        once it is within two of the master's last steps of it (earlier, and the master
        would stop there for the ack: one more step that wakes every participant, where
        an ack wakes only the master); a repeated time (the master holds time, perhaps for
        this process) or :data:`ACK_KEEPALIVE_S` of wall time without an ack (the master's
        silence rule) are answered too."""
        last = self._acked
        if last is None or next_us != last[1] or self._repeat:
            return True
        if sim_us > last[0] and last[0] + self._lookahead_us - sim_us <= 2 * self._step_us:
            return True
        return time.monotonic() - last[2] >= ACK_KEEPALIVE_S

    def _send_ack(self, sim_us: int, next_us: int, leaving: bool = False) -> None:
        with self._send_lock:                   # one sender at a time; nothing after leaving
            if self._left:
                return
            if not leaving and not self._ack_news(sim_us, next_us):
                self.acks_saved += 1
                return
            self._left = leaving
            self._ack_seq += 1
            data = self._wire.encode_ack(self.utime_us, self._ack_seq, int(sim_us), next_us,
                                         self.pid, self._name_part, self.instance, leaving)
            try:
                self._ack_lc.publish(self.ack_channel, data)
            except OSError as e:                # like a lost datagram: the next one follows
                log.debug("%s: ack refused: %s", self.name, e)
                return
            self.acks_sent += 1
            self._acked = (int(sim_us), next_us, time.monotonic())

    def close(self) -> None:
        if self._closed:
            return
        with self._lock:
            slots = list(self._slots)
            self._closing = True
        for s in slots:
            self._drop_slot(s)
        with self._tick:
            self._closed = True
            self._tick.notify_all()
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(1.0)
        self._input.close()

    def __repr__(self):
        return f"BusClock({self.name}, t={self.sim_us / 1e6:.3f} s)"
