"""The mimicker's output side: cycle account -> waveform -> data board, on time.

:class:`PulseOutput` owns a :class:`~onboard.rmmt_daq.mimicker.CycleAccount` (what
should have been emitted) and a :class:`~onboard.rmmt_daq.mimicker.WaveGenerator`
(line states). The board buffers ``lead_s`` of waveform ahead of its playback (so a
host that stalls for less than that never lets it run dry), and the waveform at
board time ``t`` follows the cycle targets the odometry gave at ``t - delay_s``
(``delay_s`` = lead + 0.2 s), interpolated linearly between odometry updates: the
wheels' pulses run continuously while the cart moves and end on whole cycles when
it stops. A stream starts when a wheel has cycles to play and ends (END flag) when
both rest at their final targets.
"""
from __future__ import annotations

import bisect
import collections
import math

import numpy as np

from onboard.rmmt_daq.mimicker import K_CYCLES_PER_MM, CycleAccount, WaveGenerator, WaveLimits


class TargetTrack:
    """Cycle targets (CW quarters) over host time, read back delayed and interpolated.

    A target held for a while is a constant run (its end time kept up to date by every
    repeat), so a change ramps over the interval between two odometry updates, never
    over a long idle time."""

    def __init__(self, value=(0.0, 0.0), t: float = 0.0):
        self.t = collections.deque([t])
        self.v = collections.deque([tuple(value)])

    def push(self, t: float, value):
        value = tuple(value)
        if value == self.v[-1]:
            if len(self.v) >= 2 and self.v[-2] == value:
                self.t[-1] = max(self.t[-1], t)          # extend the constant run
            elif t > self.t[-1]:
                self.t.append(t)
                self.v.append(value)
            return
        self.t.append(max(t, self.t[-1] + 1e-6))
        self.v.append(value)

    def at(self, q: float):
        t = self.t
        if q >= t[-1]:
            return self.v[-1]
        if q <= t[0]:
            return self.v[0]
        i = bisect.bisect_right(t, q)          # t[i-1] <= q < t[i]
        a, b = t[i - 1], t[i]
        f = (q - a) / (b - a) if b > a else 1.0
        va, vb = self.v[i - 1], self.v[i]
        return (va[0] + f * (vb[0] - va[0]), va[1] + f * (vb[1] - va[1]))

    def departs(self, value) -> float | None:
        """Host time at which the target last started to leave ``value`` (None: it is
        there now, or it never was)."""
        value = tuple(value)
        for j in range(len(self.v) - 1, -1, -1):
            if self.v[j] == value:
                return None if j == len(self.v) - 1 else self.t[j]
        return None

    def prune(self, before: float):
        while len(self.t) > 2 and self.t[1] <= before:
            self.t.popleft()
            self.v.popleft()

    @property
    def final(self):
        return self.v[-1]


class PulseOutput:
    def __init__(self, board, lead_s: float = 1.5, margin_s: float = 0.2):
        self.board = board
        self.lead_s = lead_s
        self.delay_s = lead_s + margin_s
        lim = WaveLimits(step_s=board.step_s)
        if lim.min_rate_hz > lim.max_rate_hz / 4:        # a slow board (software-timed)
            lim.min_rate_hz = lim.max_rate_hz / 4
        self.limits = lim
        self.account = CycleAccount()
        self.gen = WaveGenerator(lim)
        self.track = TargetTrack((0.0, 0.0), 0.0)
        self.block_s = WaveGenerator.BLOCK_STEPS * lim.step_s
        self.t_next = None              # board time of the next block (None: no stream)
        self.stream_end_t = None        # board time the last stream finishes playing
        self._played = collections.deque()
        self.played = (0.0, 0.0)        # cycles (CW) played out by now
        self.late = 0                   # the board had run dry when the next block was made
        self.started = False            # nothing is generated before start() knows the lines

    def start(self, counts_cw, base_fwd=None, now: float = 0.0):
        """Begin from the box's live x4 counts (what the lines have produced so far);
        ``base_fwd``: the forward-space base of the last snap, when resuming."""
        lq, rq = int(counts_cw[0]), int(counts_cw[1])
        self.gen = WaveGenerator(self.limits)
        for w, q in zip(self.gen.wheels, (lq, rq)):
            w.p = w.target = float(q)
        sent_fwd = CycleAccount.from_cw(lq / 4.0, rq / 4.0)
        kind = self.account.kind
        if base_fwd is None:
            self.account = CycleAccount(*sent_fwd)
            self.account.sent = [int(round(v)) for v in sent_fwd]
        else:
            self.account = CycleAccount(*base_fwd)
            self.account.kind = kind
            self.account.resync(int(round(sent_fwd[0])), int(round(sent_fwd[1])))
        self.track = TargetTrack((float(lq), float(rq)), now)
        self.played = (lq / 4.0, rq / 4.0)
        self.started = True
        self._push(now)

    def begin(self, kind: str):
        self.account.begin(kind)

    def feed(self, ds_mm: float, dtheta: float, now: float):
        if not self.started:
            return
        self.account.feed(ds_mm, dtheta)
        self._push(now)

    def snap(self, now: float, tiles: int = 0, quarters: int = 0):
        self.account.snap(tiles, quarters)
        self._push(now)

    def undo(self, now: float):
        """The running movement was driven back: net zero cycles since the last snap."""
        self.account.undo()
        self._push(now)

    def _push(self, now: float):
        self.account.due()
        left, right = CycleAccount.to_cw(*self.account.sent)
        self.track.push(now, (4.0 * left, 4.0 * right))

    # -- timing ---------------------------------------------------------------
    def _busy(self) -> bool:
        return not self.gen.idle or tuple(w.target for w in self.gen.wheels) != self.track.final

    def tick(self, now: float):
        """Generate and send what the board should hold by ``now + lead_s``."""
        while self._played and self._played[0][0] <= now:
            self.played = self._played.popleft()[1]
        if not self.started:
            return
        if self.t_next is None:
            if not self._busy():
                return
            here = tuple(w.p for w in self.gen.wheels)
            leave = self.track.departs(here)
            begin = now if leave is None else leave + self.delay_s
            if begin > now + self.lead_s:
                return                             # not yet: the board would hold too long
            # the board plays from the moment the first frame arrives (or after the stream
            # still playing): hold the lines until the delayed target starts to move
            t0 = max(now, self.stream_end_t or now)
            hold = int((begin - t0) / self.limits.step_s)
            if hold > 0:
                self.board.write_hold(hold)
                for w in self.gen.wheels:
                    w.rest_s += hold * self.limits.step_s
            self.t_next = t0 + max(0, hold) * self.limits.step_s
        elif self.t_next < now:
            self.late += 1
            self.t_next = now
        out, end = [], False
        while self.t_next <= now + self.lead_s:
            self.gen.set_target_quarters(*self.track.at(self.t_next - self.delay_s))
            states = self.gen.next_blocks(1)
            out.append(states)
            self.t_next += len(states) * self.limits.step_s
            self._played.append((self.t_next, self.gen.positions_cycles()))
            end = not self._busy()
            if end:
                break
        if out:
            self.board.write_states(np.concatenate(out), end=end)
        if end:
            self.stream_end_t = self.t_next
            self.t_next = None
        self.track.prune(now - 2 * self.delay_s)

    def drained(self, now: float) -> bool:
        """Everything generated has played out on the lines."""
        return not self._busy() and self.t_next is None and (
            self.stream_end_t is None or now >= self.stream_end_t)

    def expected_counts(self) -> tuple[int, int]:
        """x4 counts the box should show once drained (CW positive)."""
        left, right = CycleAccount.to_cw(*self.account.sent)
        return 4 * left, 4 * right

    def status(self) -> dict:
        cl, cr = self.account.carry()
        rl, rr = self.gen.rates_hz()
        sl, sr = CycleAccount.to_cw(*self.account.sent)
        return {"cycles": (sl, sr), "played": self.played,
                "carry_mm": (cl / K_CYCLES_PER_MM, cr / K_CYCLES_PER_MM),
                "rates_hz": (rl, rr), "max_phase_error_deg": self.gen.max_phase_error_deg,
                "states_sent": self.board.states_sent, "underruns": self.board.underruns,
                "late": self.late, "base": tuple(self.account.base)}


def odometry_increment(prev, cur) -> tuple[float, float]:
    """(ds mm along the heading, dtheta rad) between two odometry poses (m, m, rad)."""
    (x0, y0, t0), (x1, y1, t1) = prev, cur
    dth = math.remainder(t1 - t0, 2 * math.pi)
    mid = t0 + dth / 2.0
    ds = (x1 - x0) * math.cos(mid) + (y1 - y0) * math.sin(mid)
    return ds * 1000.0, dth
