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

**Output.** :mod:`onboard.rmmt_daq.pulses` hands each movement's cycles to the data
board as one command; the board places the edges by its own clock
(:mod:`onboard.drivers.dio_board`).
"""
from __future__ import annotations

import math


TILE_MM = 609.6
CYCLES_PER_TILE = 582
CYCLES_PER_QUARTER_TURN = 810
K_CYCLES_PER_MM = CYCLES_PER_TILE / TILE_MM                      # 0.95472
TRACK_MM = CYCLES_PER_QUARTER_TURN / (K_CYCLES_PER_MM * math.pi / 2)   # 540.1

MOVE, TURN_LEFT, TURN_RIGHT = "move", "turn_left", "turn_right"
KINDS = (MOVE, TURN_LEFT, TURN_RIGHT)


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

    ``sent`` are the integer cycles already handed to the board; :meth:`due`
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
