"""The order of a coverage walk's sweeps, re-solved as a travelling-salesman tour at the
exact driving time between them.

A walk is its sweeps and the drives between them: a *sweep* is a maximal stretch of
first visits of targets (one after the other, only turns between them; it may bend
where the walk turned), a *drive* the states from one sweep's last state to the next
one's first, which acquire nothing. Any order of the sweeps, each driven in one of four
ways (as it is or reversed: the same states backwards, a forward move becoming a
backward one, a turn the opposite turn; and either with every heading turned by 180 deg:
forward for backward), joined by shortest paths in the cart's (tile, heading) graph
(Dijkstra, exact, no reach limit; no turn on a ``no_turn`` tile), covers every target:
every first visit is in a sweep, and a sweep turns only where the walk turned, for the
same cost. The first sweep (from the start) stays first; the end is free. The order and
ways are improved by :class:`host.rmmt.line_tour.Tour` (best ways, 2-opt, or-opt of 1-3
sweeps) from the walk's own order, with the drives' exact costs. The result replaces the
walk only if it drives less: deterministic, no clock.
"""
from __future__ import annotations

import numpy as np
from scipy.sparse.csgraph import dijkstra

from .line_tour import Tour
from .walk_search import EPS, walk_cost

PRICED_OUT = 1e6           # the cost of a drive that does not exist (no path)


def sweeps(states, targets):
    """(first index, last index) of each sweep of the walk, in order; a sweep but the
    first starts after the turns on its first tile (they belong to the drive into it)."""
    seen, out = set(), []
    moves, last = 0, None
    for i, s in enumerate(states):
        if i and states[i - 1][:2] != s[:2]:
            moves += 1
        t = s[:2]
        if t in seen or not targets[t]:
            continue
        seen.add(t)
        if out and last == moves - 1:
            out[-1][1] = i
        else:
            out.append([i, i])
        last = moves
    if out and out[0][0] != 0:                 # the start tile is no target: a sweep of its own
        out.insert(0, [0, 0])
    for x in out[1:]:                          # turns on a sweep's first tile: its drive's
        while x[0] + 1 < len(states) and states[x[0] + 1][:2] == states[x[0]][:2]:
            x[0] += 1
        x[1] = max(x)
    return [tuple(x) for x in out]


def _flip(s, h):
    return (s[0], s[1], (s[2] + 2 * h) % 4)


def reorder(floor, states, targets, turn_cost: float):
    """The walk with its sweeps in a better order and way, if that drives less."""
    sw = sweeps(states, targets)
    m = len(sw) - 1                            # the first sweep is fixed
    if m < 2:
        return list(states)
    # Tour's state 4 i + 2 e + h: e 0 the sweep's first state, 1 its last; h 1 turned 180 deg
    ends = np.array([[floor.state(*_flip(states[x], h)) for x in (a, b) for h in (0, 1)]
                     for a, b in sw[1:]]).ravel()
    src = np.concatenate((ends, [floor.state(*states[sw[0][1]])]))
    dist, pred = dijkstra(floor.g, indices=src, return_predecessors=True)
    cost = dist[:, ends]
    cost = np.where(np.isfinite(cost), cost, PRICED_OUT)
    tour = Tour(cost, m)
    order, ways, _ = tour.improve(np.arange(m))
    old = walk_cost(states[:sw[-1][1] + 1], turn_cost)
    out = _walk(floor, states, sw, order.tolist(), ways.tolist(), ends, dist, pred)
    if out is not None and walk_cost(out, turn_cost) < old - EPS:
        return out
    return list(states)


def _walk(floor, states, sw, order, ways, ends, dist, pred):
    """The walk of the tour: the sweeps in ``order`` and ``ways`` joined by shortest
    paths (``dist``, ``pred``: Dijkstra from ``ends`` and the first sweep's last state).
    A one-state sweep (one tile) is visited in the heading that makes its two drives
    least; its drive out is the shortest path from the next sweep back to it, reversed
    (the graph is symmetric: a move's reverse is a move, a turn's the opposite turn)."""
    m = len(order)
    out = list(states[:sw[0][1] + 1])
    at_row, at = 4 * m, None                        # the tree to leave by; None: reversed
    for n, (i, w) in enumerate(zip(order, ways)):
        a, b = sw[1 + i]
        d, h = divmod(w, 2)
        col = 4 * i + 2 * d + h
        goal = int(ends[col])
        if a == b and at is None:                   # d(s, next entry) = d(next entry, s)
            nxt = 4 * order[n + 1] + ways[n + 1] if n + 1 < m else None
            goal = min((floor.state(*states[a][:2], k) for k in range(4)), key=lambda s: (
                dist[at_row, s] + (dist[nxt, s] if nxt is not None else 0.0)))
        if not _join(out, floor, pred, at_row, at, goal, col):
            return None
        if a == b:
            at_row, at = None, goal
            continue
        piece = [_flip(x, h) for x in (states[a:b + 1] if d == 0 else states[a:b + 1][::-1])]
        out.extend(piece[1:])
        at_row, at = 4 * i + 2 * (1 - d) + h, None
    return out


def _join(out, floor, pred, at_row, at, goal, col):
    """Append the shortest path from ``out[-1]`` to state ``goal``: from the tree of
    source ``at_row``, or (``at_row`` None) the tree of ``col`` (the goal's own source)
    walked from ``at`` up to its root. False if there is none."""
    if at_row is not None:
        hop, s, cur = [], goal, floor.state(*out[-1])
        while s != cur:
            hop.append(s)
            s = int(pred[at_row, s])
            if s < 0:
                return False
        out.extend(floor.unstate(x) for x in reversed(hop))
        return True
    s = at
    while s != goal:
        s = int(pred[col, s])
        if s < 0:
            return False
        out.append(floor.unstate(s))
    return True
