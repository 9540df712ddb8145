"""The pulse mimicker: cart motion -> quadrature cycles on the data board (Table 5.1).

IBM's software localises the MMT cart only from its wheel-encoder pulses, so the
robot's odometry is turned into the pulses the cart's encoders would give.

**Conversion** (derived from Table 5.1, docs/rmmt.md):

* one tile (609.6 mm) = 582 cycles on each wheel -> ``K = 582 / 609.6 = 0.95472``
  cycles per mm of wheel travel;
* a 90-degree turn in the tile = 810 cycles on one wheel, the other still: a pivot
  about the still wheel, whose partner travels ``T * pi / 2`` -> ``T = 810 / (K * pi / 2)
  = 540.1 mm``, the cart's effective wheel track;
* so a straight run of ``ds`` mm is ``K * ds`` cycles on both wheels, a heading change
  of ``dtheta`` rad is ``K * T * |dtheta|`` cycles on one wheel: the right wheel for
  a left (CCW) turn, the left wheel for a right (CW) turn, forwards; the reverse
  movements are the mirror images (wheel backwards).

Cycles are counted **CW positive per wheel**, as Table 5.1 names them: forward is
left CW / right CCW, so one tile forward is ``(+582, -582)``, a left turn
``(0, -810)``, a right turn ``(+810, 0)``, one tile back ``(-582, +582)``.

**Movements and snapping.** Each command opens a *movement* (``MOVE`` for f/b and
the forward/back nudges, ``TURN_LEFT`` / ``TURN_RIGHT`` for l/r and the turning
nudges); between movements (after a snap, while the sensors settle and the box is
triggered) odometry increments are not emitted. While it runs, odometry increments are converted as they come: a ``MOVE``
emits the along-track travel on both wheels and heading wobble on the right wheel
(either sign, so it cancels); a turn emits only the rotation, on its wheel (the
turn manoeuvre's back-and-forth and the cart's sideways swing cannot be expressed
by the cart's encoders, so they are not emitted). When the daemon snaps the cart to
a tile and heading, :meth:`CycleAccount.snap` sets the cycles since the previous
snap to the exact Table 5.1 figures (so an f gives exactly 582/582 whatever the
robot's stop error) and makes that the new base.

**Carry-over.** The account keeps the exact (fractional) cycle targets; what is sent
is always ``round(target) - already_sent``, so rounding never accumulates: after any
number of increments the cycles sent are within half a cycle of the exact total.

**Waveform.** :class:`WaveGenerator` turns the cycle targets into line states on
the board's fixed output step (250 us on the CAN board): each wheel's quarter-cycle
position follows its target with a rate limit (at least 2.5 steps per quarter, so a
quantised edge is never more than 36 degrees off its ideal place), an acceleration
limit and a minimum running rate; the state of each wheel is its position's Gray code
(A leads B for CW), so every edge changes one line: a legal quadrature transition.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

TILE_MM = 609.6
CYCLES_PER_TILE = 582
CYCLES_PER_QUARTER_TURN = 810
K_CYCLES_PER_MM = CYCLES_PER_TILE / TILE_MM                      # 0.95472
TRACK_MM = CYCLES_PER_QUARTER_TURN / (K_CYCLES_PER_MM * math.pi / 2)   # 540.1

MOVE, TURN_LEFT, TURN_RIGHT = "move", "turn_left", "turn_right"
KINDS = (MOVE, TURN_LEFT, TURN_RIGHT)

#: Gray sequence of one wheel's (A, B) lines by quarter position mod 4: increasing
#: position = A leads B = CW.
GRAY_AB = ((0, 0), (1, 0), (1, 1), (0, 1))


def table_cycles(tiles: int = 0, quarters: int = 0) -> tuple[int, int]:
    """CW-positive (left, right) cycles of Table 5.1 for a movement.

    ``tiles`` along the heading (+ forward), ``quarters`` of a turn (+ = left/CCW).
    A movement is either a run of tiles or a turn, as in the table.
    """
    if tiles and quarters:
        raise ValueError("Table 5.1 movements are a run of tiles or a turn, not both")
    if tiles:
        return (CYCLES_PER_TILE * tiles, -CYCLES_PER_TILE * tiles)
    if quarters > 0:
        return (0, -CYCLES_PER_QUARTER_TURN * quarters)
    return (CYCLES_PER_QUARTER_TURN * -quarters, 0)


class CycleAccount:
    """Exact cycle targets per wheel in forward space (+ = the wheel's forward).

    ``sent`` are the integer cycles already handed to the waveform; :meth:`due`
    gives what to send next. ``to_cw`` converts to the box's CW-positive counts.
    """

    def __init__(self, base_left: float = 0.0, base_right: float = 0.0):
        self.base = [float(base_left), float(base_right)]
        self.win_trans = 0.0
        self.win_rot = [0.0, 0.0]          # rotation cycles on the left / right wheel
        self.sent = [int(round(base_left)), int(round(base_right))]
        self.kind = None                     # None: no movement running, increments ignored

    @staticmethod
    def to_cw(left_fwd, right_fwd):
        return left_fwd, -right_fwd

    @staticmethod
    def from_cw(left_cw, right_cw):
        return left_cw, -right_cw

    def begin(self, kind: str):
        if kind not in KINDS:
            raise ValueError(f"unknown movement {kind!r}")
        self.kind = kind

    def feed(self, ds_mm: float, dtheta_rad: float):
        """One odometry increment of the running movement."""
        if self.kind == MOVE:
            self.win_trans += K_CYCLES_PER_MM * ds_mm
        rot = K_CYCLES_PER_MM * TRACK_MM * dtheta_rad        # + = CCW
        if self.kind == TURN_RIGHT:
            self.win_rot[0] -= rot                           # CW on the left wheel, forwards
        else:
            self.win_rot[1] += rot                           # CCW on the right wheel, forwards

    def target(self) -> tuple[float, float]:
        return (self.base[0] + self.win_trans + self.win_rot[0],
                self.base[1] + self.win_trans + self.win_rot[1])

    def due(self) -> tuple[int, int]:
        """Integer cycles to send now (forward space); marks them sent."""
        t = self.target()
        out = []
        for k in (0, 1):
            n = int(round(t[k])) - self.sent[k]
            self.sent[k] += n
            out.append(n)
        return out[0], out[1]

    def carry(self) -> tuple[float, float]:
        t = self.target()
        return (t[0] - self.sent[0], t[1] - self.sent[1])

    def snap(self, tiles: int = 0, quarters: int = 0):
        """The movement ended on a snapped tile/heading: cycles since the last snap
        become exactly Table 5.1's (``tiles`` run, ``quarters`` of a turn, or 0/0 for
        staying on the tile), and that is the new base."""
        self.win_trans = CYCLES_PER_TILE * tiles
        if quarters > 0:
            self.win_rot[1] = self.win_rot[0] + CYCLES_PER_QUARTER_TURN * quarters
        elif quarters < 0:
            self.win_rot[0] = self.win_rot[1] - CYCLES_PER_QUARTER_TURN * quarters
        else:
            self.win_rot[1] = self.win_rot[0]
        t = self.target()
        self.base = [t[0], t[1]]
        self.win_trans = 0.0
        self.win_rot = [0.0, 0.0]
        self.kind = None                     # the cart stands on its snapped tile

    def undo(self):
        """The movement was undone (a blocked move driven back): the cycles since the
        last snap are exactly zero; the base stays."""
        self.win_trans = 0.0
        self.win_rot = [0.0, 0.0]
        self.kind = None

    def resync(self, sent_left: int, sent_right: int):
        """After a restart: what the box has counted is what was sent; keep the base."""
        self.sent = [int(sent_left), int(sent_right)]
        d = (sent_left - self.base[0], sent_right - self.base[1])
        if self.kind == TURN_RIGHT:
            self.win_trans, self.win_rot = d[1], [d[0] - d[1], 0.0]
        else:
            self.win_trans, self.win_rot = d[0], [0.0, d[1] - d[0]]


# ---------------------------------------------------------------------------
# waveform
# ---------------------------------------------------------------------------

@dataclass
class WaveLimits:
    step_s: float = 250e-6              # the board's output step
    min_steps_per_quarter: float = 2.5  # rate cap: edge quantisation <= 36 degrees
    min_rate_hz: float = 50.0           # cycles/s: a running wheel never crawls
    accel_hz_s: float = 600.0           # cycles/s^2
    min_rest_s: float = 0.03            # a wheel that stopped stays stopped this long

    @property
    def max_rate_hz(self) -> float:
        return 1.0 / (4.0 * self.min_steps_per_quarter * self.step_s)


class _Follower:
    """One wheel's quarter position following an integer quarter target."""

    def __init__(self, lim: WaveLimits, p0: int = 0):
        self.lim = lim
        self.p = float(p0)
        self.r = 0.0                    # quarters per second, signed
        self.target = int(p0)
        self.rest_s = math.inf          # time since the wheel last stopped

    @property
    def idle(self) -> bool:
        return self.r == 0.0 and self.p == self.target

    def block(self, n: int) -> np.ndarray:
        """Quarter positions (int) at the end of each of the next ``n`` steps."""
        lim = self.lim
        dt = lim.step_s
        e = self.target - self.p
        if self.r == 0.0 and (e == 0.0 or self.rest_s < lim.min_rest_s):
            self.rest_s += n * dt          # at rest (a short stop is made a real stop)
            return np.full(n, math.floor(self.p + 1e-9), dtype=np.int64)
        qmax = 4.0 * lim.max_rate_hz
        qmin = 4.0 * lim.min_rate_hz
        acc = 4.0 * lim.accel_hz_s
        want = math.copysign(min(qmax, max(qmin, math.sqrt(2.0 * acc * abs(e)))), e)
        limit = acc * dt * n
        if self.r == 0.0:
            r = math.copysign(qmin, e)                  # start at the running minimum
        elif (self.r > 0) == (want > 0):
            r = max(self.r - limit, min(self.r + limit, want))
            r = math.copysign(max(abs(r), qmin), r)
        elif abs(self.r) > qmin:                        # target behind: slow down first
            r = math.copysign(max(qmin, abs(self.r) - limit), self.r)
        else:
            r = math.copysign(qmin, e)                  # reverse at the running minimum
        ps = self.p + r * dt * np.arange(1, n + 1)
        reaches = (r > 0 and self.p <= self.target <= ps[-1]) or (r < 0 and self.p >= self.target >= ps[-1])
        if reaches:                                     # arrives in this block: stop on the target
            ps = np.minimum(ps, self.target) if r > 0 else np.maximum(ps, self.target)
            self.p, self.r = float(self.target), 0.0
            self.rest_s = 0.0
        else:
            self.p, self.r = float(ps[-1]), r
        return np.floor(ps + 1e-9).astype(np.int64)


def gray_states(left_q: np.ndarray, right_q: np.ndarray) -> np.ndarray:
    """Line-state nibbles from quarter positions: bit0 A_left, bit1 B_left,
    bit2 A_right, bit3 B_right."""
    lut = np.array([a | (b << 1) for a, b in GRAY_AB], dtype=np.uint8)
    return (lut[np.mod(left_q, 4)] | (lut[np.mod(right_q, 4)] << 2)).astype(np.uint8)


class WaveGenerator:
    """Both wheels' followers, producing line states block by block.

    Targets are CW-positive cycle counts; positions are quarter cycles (x4 counts).
    """

    BLOCK_STEPS = 40

    def __init__(self, limits: WaveLimits | None = None, start_counts=(0, 0)):
        self.lim = limits or WaveLimits()
        self.wheels = [_Follower(self.lim, 4 * int(c)) for c in start_counts]
        self.states_made = 0
        self._edges = [None, None]          # per wheel: last position, last edges (step, dir)
        self.max_phase_error_deg = 0.0

    def set_target_cycles(self, left_cw: int, right_cw: int):
        self.set_target_quarters(4 * int(left_cw), 4 * int(right_cw))

    def set_target_quarters(self, left_q: float, right_q: float):
        """Targets in quarter cycles (x4 counts); may be fractional while moving."""
        if not (math.isfinite(left_q) and math.isfinite(right_q)):
            raise ValueError(f"waveform target is not finite: {left_q!r}, {right_q!r}")
        self.wheels[0].target = left_q
        self.wheels[1].target = right_q

    @property
    def idle(self) -> bool:
        return all(w.idle for w in self.wheels)

    def positions_cycles(self) -> tuple[float, float]:
        return (self.wheels[0].p / 4.0, self.wheels[1].p / 4.0)

    def rates_hz(self) -> tuple[float, float]:
        return (self.wheels[0].r / 4.0, self.wheels[1].r / 4.0)

    def next_block(self) -> np.ndarray:
        return self.next_blocks(1)

    def next_blocks(self, count: int) -> np.ndarray:
        """Line states of up to ``count`` blocks (fewer when both wheels come to rest)."""
        n = self.BLOCK_STEPS
        ql, qr = [], []
        for _ in range(max(1, count)):
            ql.append(self.wheels[0].block(n))
            qr.append(self.wheels[1].block(n))
            if self.idle:
                break
        ql, qr = np.concatenate(ql), np.concatenate(qr)
        self._track_phase(0, ql)
        self._track_phase(1, qr)
        self.states_made += len(ql)
        return gray_states(ql, qr)

    def _track_phase(self, k: int, q: np.ndarray):
        """Worst edge-separation error of the generated waveform (90 degrees ideal),
        over every run of four edges in one direction without a stop."""
        last_q, et, ed = self._edges[k] if self._edges[k] else (q[0], np.zeros(0, np.int64), np.zeros(0, np.int64))
        full = np.concatenate(([last_q], q))
        d = np.diff(full)
        idx = np.nonzero(d)[0]
        t = np.concatenate((et, self.states_made + idx))
        dirs = np.concatenate((ed, np.sign(d[idx])))
        if len(t) >= 5:
            w = np.lib.stride_tricks.sliding_window_view(t, 5)
            wd = np.lib.stride_tricks.sliding_window_view(dirs, 5)
            seps = np.diff(w, axis=1)
            ok = np.all(wd[:, 1:] == wd[:, 1:2], axis=1) & (seps.max(axis=1) * self.lim.step_s < 0.02)
            if ok.any():
                per = seps[ok].sum(axis=1)
                err = np.abs(360.0 * seps[ok] / per[:, None] - 90.0).max()
                self.max_phase_error_deg = max(self.max_phase_error_deg, float(err))
        self._edges[k] = (int(full[-1]), t[-4:], dirs[-4:])
