"""A coverage walk as a tour over the target tiles, each visited in one of four headings,
the legs the cheapest driving time in the cart's (tile, heading) graph.

The line planner (:mod:`host.rmmt.line_tour`) sweeps straight lines; the short walks
that exist on rooms with columns, alcoves and pods are target orders (any order of the
targets, each leg along a shortest path), which lines cannot express. Here every target
other than the start is a node with four *ways*: the heading the cart has on it. The
cost from (tile a, heading ka) to (tile b, heading kb) is the least driving time between
those states (moves 1, turns ``TURN_S / MOVE_S``, driving backward free, no turn on
``no_turn`` tiles; Dijkstra over :class:`host.rmmt.coverage._Floor`, searched up to
:data:`REACH`, beyond that ``REACH`` + the Manhattan distance as an estimate).

This is :class:`host.rmmt.line_tour.Tour` with one-tile lines, its state indices mapped
so that way ``w`` of target ``i`` enters and leaves in heading ``w``: the column
(entry) index ``4 i + x`` is heading ``x``, the row (exit) index ``4 i + x`` heading
``x + 2`` (a way ``2 d + h`` exits at row ``4 i + 2 (1 - d) + h``). So the tour's pieces
are exactly what this walk needs: its *ways* dynamic programme is the best heading at
every target for the order fixed (exact: 4 x 4 per leg); its 2-opt reverses a stretch
with every heading turned by 180 deg (the same legs driven backward, the same cost); its
or-opt moves 1-3 targets (one in any heading). All scored at the true driving time.

The planner (:func:`host.rmmt.coverage.plan`) starts it from a plan's walk: the targets
in the order the walk first reaches them, the best heading at each (never worse than the
walk: each of its legs is at least the shortest one), then 2-opt and or-opt. The new
walk follows the order along shortest paths, so a leg may cross targets later in the
order: they are acquired then (the planner tours the new walk again, after its walk
search, in the order it first reaches the targets). Deterministic: no clock, no random
draw.
"""
from __future__ import annotations

import numpy as np
from scipy.sparse.csgraph import dijkstra

from . import line_tour

#: above this many targets the candidate is not built (its cost matrix is (4 n)^2 floats)
MAX_TILES = 800
#: rounds of the tour's local search (2-opt, or-opt, headings) at most: plan time
MAX_ROUNDS = 2
#: how far (in the graph's costs) the legs are searched; beyond, this + the Manhattan distance
REACH = 20.0


class Legs:
    """The (4 n + 1) x 4 n cost matrix of :class:`~host.rmmt.line_tour.Tour` over the
    targets ``cells`` (n x 2, the start excluded) and the start state, with the
    shortest-path predecessors to rebuild the legs.

    Turning every heading of a walk by 180 deg gives a walk of the same cost (forward
    moves become backward ones, a turn stays a turn), so the legs from headings 2 and 3
    are those from 0 and 1 turned round: Dijkstra runs from half the states."""

    def __init__(self, floor, cells: np.ndarray, start, k0: int):
        self.floor, self.cells = floor, np.asarray(cells, dtype=np.int64).reshape(-1, 2)
        n = self.n = len(self.cells)
        tiles = self.cells[:, 0] * floor.cols + self.cells[:, 1]
        self.phys = (tiles[:, None] * 4 + np.arange(4)).ravel()       # column 4 i + x: heading x
        self.start_state = floor.state(*start, k0)
        src = np.r_[(tiles[:, None] * 4 + np.arange(2)).ravel(), self.start_state]
        dist, self.pred = dijkstra(floor.g, indices=src, return_predecessors=True, limit=REACH)
        self.src_row = {int(s): r for r, s in enumerate(src)}         # state -> Dijkstra row
        cols = (self.phys, _turned(self.phys))
        cost = np.empty((4 * n + 1, 4 * n))
        for x in range(4):           # row 4 i + x leaves in heading x + 2 (module docstring)
            e = (x + 2) % 4
            cost[x:4 * n:4] = dist[:2 * n][e % 2::2][:, cols[e // 2]]
        cost[-1] = dist[-1, self.phys]
        far = ~np.isfinite(cost)
        if far.any():                                                   # beyond REACH: an estimate
            rc = np.r_[self.cells, [start]]
            man = np.abs(rc[:, None, 0] - rc[None, :-1, 0]) + np.abs(rc[:, None, 1] - rc[None, :-1, 1])
            man = np.repeat(np.repeat(man, 4, axis=1), [4] * n + [1], axis=0)
            cost[far] = REACH + man[far]
        self.cost = cost

    def state(self, i: int, heading: int) -> int:
        return int(self.phys[4 * i + heading])

    def path(self, a: int, b: int) -> list | None:
        """The states after ``a`` up to ``b`` of a shortest path (None: no path)."""
        turn = a not in self.src_row                   # from heading 2 or 3: turned round
        s0, goal = (_turned(a), _turned(b)) if turn else (a, b)
        row = self.src_row.get(s0)
        pred = self.pred[row] if row is not None else None
        if pred is None or (pred[goal] < 0 and goal != s0):           # beyond REACH: search it
            d, pred = dijkstra(self.floor.g, indices=s0, return_predecessors=True)
            if not np.isfinite(d[goal]):
                return None
        hop, s = [], goal
        while s != s0:
            hop.append(s)
            s = int(pred[s])
        hop.reverse()
        return [_turned(s) for s in hop] if turn else hop


def _turned(s):
    """A state (or array of them) with its heading turned by 180 deg."""
    return s - s % 4 + (s % 4 + 2) % 4


def walk(legs: Legs, order, ways) -> list | None:
    """The states of the walk from the start through ``order`` in headings ``ways``, each
    leg a shortest path (None if a leg cannot be driven)."""
    floor = legs.floor
    states = [floor.unstate(legs.start_state)]
    at = legs.start_state
    for i, w in zip(np.asarray(order).tolist(), np.asarray(ways).tolist()):
        goal = legs.state(i, w)
        if goal == at:
            continue
        hop = legs.path(at, goal)
        if hop is None:
            return None
        states.extend(floor.unstate(s) for s in hop)
        at = goal
    return states


def first_visits(legs: Legs, states) -> np.ndarray:
    """The targets in the order ``states`` first reaches them."""
    index = {(int(r), int(c)): i for i, (r, c) in enumerate(legs.cells)}
    order, seen = [], set()
    for r, c, _ in states:
        i = index.get((r, c))
        if i is not None and i not in seen:
            seen.add(i)
            order.append(i)
    return np.array(order, dtype=np.int64)


def improved(legs: Legs, states) -> list | None:
    """A walk from the walk ``states`` (a covering walk from the legs' start): the targets
    in the order it first reaches them, the best heading at each, then the tour's 2-opt
    and or-opt at the true driving time, the walk along shortest paths (module
    docstring); None if a leg cannot be driven or the order is unchanged."""
    tour = line_tour.Tour(legs.cost, legs.n)
    first = first_visits(legs, states)
    if len(first) != legs.n:
        return None
    order, ways, _ = tour.improve(first, MAX_ROUNDS)
    return walk(legs, order, ways)
