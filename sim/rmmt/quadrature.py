"""Independent quadrature decoder: what the interface box does with the encoder lines.

Each wheel has two lines, A and B, 90 electrical degrees apart. Read as the 2-bit
value ``(A << 1) | B``, one direction runs 0 -> 2 -> 3 -> 1 -> 0 (A rises first:
counted +1 per edge, "x4" decoding, and called CW as in Table 5.1), the other runs
backwards (-1 per edge). A change of both lines at once is not a legal quadrature
transition: it is counted as an error and not counted as motion (the direction is
unknowable).

Edge timing: for every full cycle at running speed (four edges in one direction,
from one rising edge of A to the next) the decoder measures the four edge-to-edge
separations ``q1..q4`` and the period ``P``; the cycle's phase error is
``max |360 * q_i / P - 90|`` degrees (0 for a perfect waveform; the thesis requires
less than 45). A cycle with a separation longer than ``stop_s`` contains a stop and
is not a running cycle (counted apart); so is a cycle with a change of direction.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

# (prev << 2) | next  ->  count step; ILLEGAL where both lines changed
ILLEGAL = 99
_STEP = np.zeros(16, dtype=np.int64)
for a, b in ((0, 2), (2, 3), (3, 1), (1, 0)):
    _STEP[(a << 2) | b] = 1
    _STEP[(b << 2) | a] = -1
for a, b in ((0, 3), (3, 0), (1, 2), (2, 1)):
    _STEP[(a << 2) | b] = ILLEGAL


@dataclass
class WheelDecoder:
    stop_s: float = 0.02
    count: int = 0                       # x4 counts, CW positive
    state: int = 0                       # (A << 1) | B
    illegal: int = 0
    edges: int = 0
    cycles_measured: int = 0
    cycles_stopped: int = 0
    cycles_reversed: int = 0
    max_phase_error_deg: float = 0.0
    phase_errors: list = field(default_factory=list)   # per running cycle (kept if keep_phases)
    keep_phases: bool = False
    illegal_at: list = field(default_factory=list)      # times of the first illegal transitions
    _hist: tuple = field(default_factory=lambda: (np.zeros(0), np.zeros(0, np.int64),
                                                  np.zeros(0, bool)))   # edges from the last A rise

    def feed(self, ab: np.ndarray, t: np.ndarray):
        """Line values ``(A << 1) | B`` sampled at times ``t`` (seconds)."""
        ab = np.asarray(ab, dtype=np.int64)
        t = np.asarray(t, dtype=float)
        prev = np.concatenate(([self.state], ab[:-1]))
        changed = np.nonzero(prev != ab)[0]
        self.state = int(ab[-1]) if len(ab) else self.state
        if not len(changed):
            return
        steps = _STEP[(prev[changed] << 2) | ab[changed]]
        bad = steps == ILLEGAL
        if bad.any():
            self.illegal += int(bad.sum())
            if len(self.illegal_at) < 20:
                self.illegal_at += [round(float(v), 4) for v in t[changed][bad][:20]]
        legal = ~bad
        self.count += int(steps[legal].sum())
        self.edges += int(legal.sum())
        # edges since the last rising edge of A, then this batch; an illegal transition
        # breaks the sequence (no cycle may span it)
        arise = ((prev[changed] & 2) == 0) & ((ab[changed] & 2) != 0) & legal
        breaks = np.cumsum(bad)
        h = self._hist
        et = np.concatenate((h[0], t[changed][legal]))
        es = np.concatenate((h[1], steps[legal]))
        ea = np.concatenate((h[2], arise[legal]))
        eb = np.concatenate((np.zeros(len(h[0]), np.int64), breaks[legal]))
        self._cycles(et, es, ea, eb)

    def _cycles(self, et, es, ea, eb):
        a = np.nonzero(ea)[0]
        if len(a) >= 2:
            i, j = a[:-1], a[1:]
            whole = (j - i == 4) & (eb[i] == eb[j])
            self.cycles_reversed += int((~whole).sum())
            i = i[whole]
            if len(i):
                idx = i[:, None] + np.arange(5)[None, :]
                times = et[idx]
                seps = np.diff(times, axis=1)
                same = np.all(es[idx[:, 1:]] == es[idx[:, 1:2]], axis=1)
                self.cycles_reversed += int((~same).sum())
                stopped = same & (seps.max(axis=1) > self.stop_s)
                self.cycles_stopped += int(stopped.sum())
                run = same & ~stopped
                if run.any():
                    period = times[run, 4] - times[run, 0]
                    err = np.max(np.abs(360.0 * seps[run] / period[:, None] - 90.0), axis=1)
                    self.cycles_measured += int(run.sum())
                    self.max_phase_error_deg = max(self.max_phase_error_deg, float(err.max()))
                    if self.keep_phases:
                        self.phase_errors.extend(err.tolist())
        keep = a[-1] if len(a) else len(et)
        if len(a) and eb[keep] != eb[-1]:
            keep = len(et)
        self._hist = (et[keep:], es[keep:], ea[keep:])


class QuadratureDecoder:
    """The box's decoder for the two cart wheels on one 4-bit line word:
    bit0 A_left, bit1 B_left, bit2 A_right, bit3 B_right."""

    def __init__(self, stop_s: float = 0.02, keep_phases: bool = False):
        self.left = WheelDecoder(stop_s=stop_s, keep_phases=keep_phases)
        self.right = WheelDecoder(stop_s=stop_s, keep_phases=keep_phases)

    def feed(self, nibbles, t):
        n = np.asarray(nibbles, dtype=np.int64)
        t = np.asarray(t, dtype=float)
        # the wire order is A in bit0, B in bit1: (A << 1) | B for the decoder
        self.left.feed(((n & 1) << 1) | ((n >> 1) & 1), t)
        self.right.feed((((n >> 2) & 1) << 1) | ((n >> 3) & 1), t)

    @property
    def counts(self) -> tuple[int, int]:
        return self.left.count, self.right.count

    def stats(self) -> dict:
        return {w: {"count": d.count, "edges": d.edges, "illegal": d.illegal, "illegal_at": d.illegal_at,
                    "cycles_measured": d.cycles_measured, "cycles_stopped": d.cycles_stopped,
                    "cycles_reversed": d.cycles_reversed,
                    "max_phase_error_deg": round(d.max_phase_error_deg, 3)}
                for w, d in (("left", self.left), ("right", self.right))}
