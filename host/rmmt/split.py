"""The free tiles of a room split among k scanners so that they finish together.

A part's scan time is estimated from its own coverage plan (:func:`host.rmmt.coverage.plan`
from its cart's tile and heading): ``moves x MOVE_S + turns x TURN_S + tiles x (settle +
trigger)`` (the firmware's measured 3.3 s a tile, 9.75 s a turn). The tiles are ordered
along bands (row by row, or column by column, boustrophedon) and cut into k contiguous
pieces, piece i to the cart whose start lies i-th along the same axis; the cut sizes are
then re-balanced a few times in proportion to each part's seconds per tile, and of both
axes and every round the split with the smallest longest part wins.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import coverage
from .grid import HEADINGS_DEG, Grid

ROUNDS = 4
BALANCED = 1.03           # stop re-balancing an axis when the longest part is within 3 % of the shortest
TURN_WEIGHTS = (1.0,)        # the planner's tours at the true turn cost only (the same reason)
#: the parts' plans without the state tour (the same reason: Southbury's split 1.0 s CPU
#: without, 1.7 s with it, the same parts)
STATE_TOURS = False


@dataclass
class Part:
    cart: int
    targets: np.ndarray          # bool mask of the tiles this cart acquires
    plan: coverage.Plan
    estimate_s: float
    start: tuple                 # ((row, col), heading index)

    @property
    def tiles(self) -> int:
        return int(self.targets.sum())


def estimate_s(plan: coverage.Plan, settle_s: float, trigger_s: float) -> float:
    return (plan.moves * coverage.MOVE_S + plan.turns * coverage.TURN_S
            + int(sum(plan.acquire)) * (settle_s + trigger_s))


def band_order(mask: np.ndarray, axis: str) -> list[tuple[int, int]]:
    """The mask's tiles band by band (``rows``: row after row, ``cols``: column after
    column), alternating direction (a serpentine)."""
    rows, cols = mask.shape
    out = []
    if axis == "rows":
        for r in range(rows):
            cs = [c for c in range(cols) if mask[r, c]]
            out += [(r, c) for c in (cs if r % 2 == 0 else cs[::-1])]
    elif axis == "cols":
        for c in range(cols):
            rs = [r for r in range(rows) if mask[r, c]]
            out += [(r, c) for r in (rs if c % 2 == 0 else rs[::-1])]
    else:
        raise ValueError(f"axis must be 'rows' or 'cols', got {axis!r}")
    return out


def fleet_starts(free: np.ndarray, k: int, axis: str = "rows") -> list[tuple]:
    """k start poses ((row, col), heading index): the first tile of each of k equal band
    pieces, facing along the band (east for rows, south for columns)."""
    order = band_order(free, axis)
    if k < 1 or k > len(order):
        raise ValueError(f"{k} scanners for {len(order)} free tiles")
    cuts = [round(i * len(order) / k) for i in range(k)]
    return [(order[i], 0 if axis == "rows" else 3) for i in cuts]


def _parts(free, starts, order, sizes, settle_s, trigger_s, rank) -> list[Part]:
    out, pos = [], 0
    for slot, cart in enumerate(rank):
        mask = np.zeros_like(free)
        for rc in order[pos:pos + sizes[slot]]:
            mask[rc] = True
        pos += sizes[slot]
        rc, k = starts[cart]
        p = coverage.plan(Grid(free, rc, HEADINGS_DEG[k]), mask, with_bounds=False,
                          turn_weights=TURN_WEIGHTS, state_tours=STATE_TOURS)
        out.append(Part(cart, mask, p, estimate_s(p, settle_s, trigger_s), (rc, k)))
    return sorted(out, key=lambda p: p.cart)


def _balance(sizes, parts_by_slot, n) -> list[int]:
    rate = np.array([max(p.estimate_s, 1e-6) / max(s, 1) for p, s in zip(parts_by_slot, sizes)])
    want = (1.0 / rate) / (1.0 / rate).sum() * n
    new = np.maximum(1, np.floor(want).astype(int))
    while new.sum() < n:
        new[np.argmax(want - new)] += 1
    while new.sum() > n:
        new[np.argmax(new - want)] -= 1
    return new.tolist()


def split(free: np.ndarray, starts: list[tuple], settle_s: float, trigger_s: float,
          targets: np.ndarray | None = None, axes=("rows", "cols"), rounds: int = ROUNDS,
          score=None) -> list[Part]:
    """Parts (one per start, in the starts' order) of ``targets`` (default every free tile
    reachable from the first start), each with its plan and estimated scan time.
    ``score(parts)``: the candidates' ranking instead of their longest estimate (e.g. the
    makespan of their reservation schedule; None = not feasible, used only if none is)."""
    free = np.asarray(free, bool)
    if not starts:
        raise ValueError("no scanners to split among")
    tg = free & coverage.reachable(free, starts[0][0]) if targets is None else \
        np.asarray(targets, bool) & free
    k = len(starts)
    best, ranked = None, []
    for axis in axes:
        order = band_order(tg, axis)
        n = len(order)
        if n < k:
            raise ValueError(f"{n} tiles to scan for {k} scanners")
        key = (lambda s: (s[0][0], s[0][1])) if axis == "rows" else (lambda s: (s[0][1], s[0][0]))
        rank = sorted(range(k), key=lambda i: key(starts[i]))    # slot -> cart
        sizes = [n // k + (1 if i < n % k else 0) for i in range(k)]
        for _ in range(rounds):
            parts = _parts(free, starts, order, sizes, settle_s, trigger_s, rank)
            worst = max(p.estimate_s for p in parts)
            if best is None or worst < best[0]:
                best = (worst, parts)
            if score is not None and (v := score(parts)) is not None:
                ranked.append((v, worst, parts))
            if worst <= BALANCED * min(p.estimate_s for p in parts):
                break
            new = _balance(sizes, [parts[c] for c in rank], n)
            if new == sizes:
                break
            sizes = new
    if ranked:
        return min(ranked, key=lambda x: x[:2])[2]
    return best[1]
