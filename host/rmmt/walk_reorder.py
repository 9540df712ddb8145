"""The order of a coverage walk's sweeps, re-solved as a travelling-salesman tour at the
exact driving time between them.

A walk is its sweeps and the drives between them: a *sweep* is a maximal stretch of
first visits of targets (one after the other, only turns between them; it may bend
where the walk turned), a *drive* the states from one sweep's last state to the next
one's first, which acquire nothing. Any order of the sweeps, each driven as it is or
reversed (the same states backwards: a forward move becomes a backward one, a turn the
opposite turn, on the same tiles: legal, no ``no_turn`` tile newly turned on, the same
cost), joined by shortest paths in the cart's (tile, heading) graph (Dijkstra, exact,
no reach limit), covers every target: every first visit is in a sweep. The first sweep
(from the start) stays first; the end is free. The order is improved by
:class:`host.rmmt.line_tour.Tour` (2-opt, or-opt of 1-3 sweeps) with the drives' exact
costs; a sweep's two unused ways are priced out. The result replaces the walk only if
it drives less: deterministic, no clock.
"""
from __future__ import annotations

import numpy as np
from scipy.sparse.csgraph import dijkstra

from .line_tour import Tour
from .walk_search import EPS, walk_cost

PRICED_OUT = 1e6           # the cost of a drive that does not exist


def sweeps(states, targets):
    """(first index, last index) of each sweep of the walk, in order."""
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
    return [tuple(x) for x in out]


def _straight(states, sw):
    """The sweeps cut at their turns: straight pieces (a piece after a turn starts on the
    turn's tile, with the heading turned to)."""
    out = []
    for a, b in sw:
        i = a
        for j in range(a, b):
            if states[j][:2] == states[j + 1][:2]:
                if j > i or j == a:
                    out.append((i, j))
                i = j + 1
        out.append((i, b))
    return [p for n, p in enumerate(out) if n == 0 or p[1] > p[0] or states[p[0]][:2] not in
            {states[out[n - 1][1]][:2]}]


def _flip(s, h):
    return (s[0], s[1], (s[2] + 2 * h) % 4)


def reorder(floor, states, targets, turn_cost: float, straight: bool = False):
    """The walk with its sweeps (``straight``: cut at their turns) in a better order and
    way, if that drives less."""
    sw = sweeps(states, targets)
    if straight:
        sw = _straight(states, sw)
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
    out = list(states[:sw[0][1] + 1])
    at_row = 4 * m
    for i, w in zip(order.tolist(), ways.tolist()):
        a, b = sw[1 + i]
        d, h = divmod(w, 2)
        piece = [_flip(x, h) for x in (states[a:b + 1] if d == 0 else states[a:b + 1][::-1])]
        goal = 4 * i + 2 * d + h
        if not cost[at_row, goal] < PRICED_OUT:
            return list(states)
        _append_path(out, floor, pred[at_row], floor.state(*out[-1]), int(ends[goal]))
        out.extend(piece[1:])
        at_row = 4 * i + 2 * (1 - d) + h
    if walk_cost(out, turn_cost) < old - EPS:
        return out
    return list(states)


def _append_path(out, floor, pred, a, b):
    hop, s = [], b
    while s != a:
        hop.append(s)
        s = int(pred[s])
        if s < 0:
            raise ValueError("no path")
    out.extend(floor.unstate(x) for x in reversed(hop))
