"""The mimicker's output side: cycle account -> one board command per movement.

:class:`PulseOutput` owns a :class:`~onboard.rmmt_daq.mimicker.CycleAccount` (what
should have been emitted). Odometry increments of the running movement go into the
account; nothing reaches the lines while the cart moves. When a movement ends (a snap
to Table 5.1's figures, an undo, the end of a nudge) the cycles due are handed to the
board as one movement: quarter edges per wheel and a duration at the board's rate
(``rate_hz``, both wheels over the same time), which the board plays by its own clock
(:mod:`onboard.drivers.dio_board`). The whole movement is on the board before its
first edge, so no host stall can starve it: a movement cannot underrun. The box
counts the cycles while the sensors settle (582 cycles at 400 cycles/s: 1.46 s of the
3 s settle); the scanner triggers only once the box's counts equal
:meth:`PulseOutput.expected_counts`.
"""
from __future__ import annotations

import math

from onboard.drivers.dio_board import MAX_SEGMENT_QUARTERS
from onboard.rmmt_daq.mimicker import K_CYCLES_PER_MM, CycleAccount

STATUS_EVERY_S = 0.5            # ask a busy board how far it is (a lost report is not fatal)


class PulseOutput:
    def __init__(self, board, rate_hz: float | None = None):
        self.board = board
        rate = float(rate_hz or board.max_rate_hz)
        if not (math.isfinite(rate) and 0 < rate <= board.max_rate_hz):
            raise ValueError(f"pulse rate {rate!r} cycles/s outside 0..{board.max_rate_hz:g} "
                             f"(the {board.kind} board's limit)")
        self.rate_hz = rate
        self.account = CycleAccount()
        self.sent_q = (0, 0)            # CW quarters (x4 counts) handed to the board
        self.movements = 0
        self.last_move = (0, 0, 0.0)    # the last movement: left, right quarters, seconds
        self._asked = None
        self.started = False            # nothing is sent before start() knows the counts

    def start(self, counts_cw, base_fwd=None, now: float = 0.0):
        """Begin from the box's live x4 counts (what the lines have produced so far);
        ``base_fwd``: the forward-space base of the last snap, when resuming."""
        lq, rq = int(counts_cw[0]), int(counts_cw[1])
        sent_fwd = CycleAccount.from_cw(lq / 4.0, rq / 4.0)
        kind = self.account.kind
        if base_fwd is None:
            self.account = CycleAccount(*sent_fwd)
            self.account.sent = [int(round(v)) for v in sent_fwd]
        else:
            self.account = CycleAccount(*base_fwd)
            self.account.kind = kind
            self.account.resync(int(round(sent_fwd[0])), int(round(sent_fwd[1])))
        self.sent_q = (lq, rq)
        self.started = True
        self._emit(now)

    def begin(self, kind: str):
        self.account.begin(kind)

    def feed(self, ds_mm: float, dtheta: float, now: float):
        if self.started:
            self.account.feed(ds_mm, dtheta)

    def snap(self, now: float, tiles: int = 0, quarters: int = 0):
        self.account.snap(tiles, quarters)
        self._emit(now)

    def undo(self, now: float):
        """The running movement was driven back: net zero cycles since the last snap."""
        self.account.undo()
        self._emit(now)

    def end(self, now: float):
        """A movement that does not snap (a nudge) has ended: its cycles go out."""
        self._emit(now)
        self.account.kind = None

    def _emit(self, now: float):
        if not self.started:
            return
        self.account.due()
        left, right = CycleAccount.to_cw(*self.account.sent)
        dl, dr = 4 * left - self.sent_q[0], 4 * right - self.sent_q[1]
        if dl == 0 and dr == 0:
            return
        n = max(abs(dl), abs(dr))
        sep = 1.0 / (4.0 * self.rate_hz)             # quarter-edge separation at the rate
        parts = -(-n // MAX_SEGMENT_QUARTERS)
        total_s = 0.0
        for i in range(parts):                       # equal rate in every part: no seams
            a = (dl * (i + 1)) // parts - (dl * i) // parts
            b = (dr * (i + 1)) // parts - (dr * i) // parts
            dur = max(abs(a), abs(b)) * sep
            self.board.move(a, b, max(dur, 0.001), more=i < parts - 1)
            total_s += dur
        self.sent_q = (4 * left, 4 * right)
        self.movements += 1
        self.last_move = (dl, dr, total_s)

    def tick(self, now: float):
        """While the board plays, ask for its status now and then (a report may be lost)."""
        if self.board.busy and (self._asked is None or now - self._asked >= STATUS_EVERY_S):
            self._asked = now
            self.board.request_status()

    def drained(self, now: float) -> bool:
        """The board reports every movement sent played out."""
        return not self.board.busy

    def expected_counts(self) -> tuple[int, int]:
        """x4 counts the box should show once drained (CW positive)."""
        left, right = CycleAccount.to_cw(*self.account.sent)
        return 4 * left, 4 * right

    def status(self) -> dict:
        cl, cr = self.account.carry()
        sl, sr = CycleAccount.to_cw(*self.account.sent)
        busy = self.board.busy
        dl, dr, dur = self.last_move
        rates = (dl / 4 / dur, dr / 4 / dur) if busy and dur > 0 else (0.0, 0.0)
        played = ((self.sent_q[0] - (dl if busy else 0)) / 4.0, (self.sent_q[1] - (dr if busy else 0)) / 4.0)
        return {"cycles": (sl, sr), "played": played,
                "carry_mm": (cl / K_CYCLES_PER_MM, cr / K_CYCLES_PER_MM),
                "rates_hz": rates, "max_phase_error_deg": self.board.max_phase_error_deg,
                "states_sent": self.board.edges_sent, "underruns": self.board.underruns,
                "movements": self.movements, "base": tuple(self.account.base)}


def odometry_increment(prev, cur) -> tuple[float, float]:
    """(ds mm along the heading, dtheta rad) between two odometry poses (m, m, rad)."""
    (x0, y0, t0), (x1, y1, t1) = prev, cur
    dth = math.remainder(t1 - t0, 2 * math.pi)
    mid = t0 + dth / 2.0
    ds = (x1 - x0) * math.cos(mid) + (y1 - y0) * math.sin(mid)
    return ds * 1000.0, dth
