"""An upper bound on the fewest moves of a covering walk: a short walk, by local search.

With :mod:`host.rmmt.hk_bound`'s reduction (the fewest moves of a walk from the start
that visits every target are the shortest Hamiltonian path from the start over the
targets in the free grid's shortest-path metric ``d``), any order of the targets is a
walk: its cost in ``d`` is a number of moves some walk makes (each leg along a
shortest path). So the cost of the best order found is an upper bound on the move
optimum, and beside the Held-Karp lower bound it brackets it.

The order: nearest neighbour from the start, improved by 2-opt (a stretch reversed;
the end stays free) and or-opt (a stretch of 1-3 targets moved, as it is or reversed)
until no move gains, then :data:`KICKS` seeded perturbations (a double bridge, then
the local search again; the better order kept). A count of work, no clock. It
minimises moves only: the planner minimises driving time (moves and turns), so a plan
above this figure may still be the quicker one. Used by the benchmark only.
"""
from __future__ import annotations

import numpy as np

from host.rmmt.hk_bound import distances

#: double-bridge perturbations after the first local optimum
KICKS = 20


def cost(d: np.ndarray, p: np.ndarray) -> float:
    return float(d[p[:-1], p[1:]].sum())


def _two_opt(d, p) -> bool:
    """One pass of best-per-position 2-opt on the path ``p`` (p[0] fixed, free end)."""
    n, gained = len(p), False
    for i in range(n - 2):
        a, b = p[i], p[i + 1]
        js = np.arange(i + 2, n)
        nxt = np.r_[p[i + 3:], -1][:len(js)]        # p[j + 1], -1 past the end
        end = nxt < 0
        nj = np.where(end, 0, nxt)
        delta = d[a, p[js]] - d[a, b] + np.where(end, 0.0, d[b, nj] - d[p[js], nj])
        k = int(np.argmin(delta))
        if delta[k] < -1e-9:
            j = js[k]
            p[i + 1:j + 1] = p[i + 1:j + 1][::-1].copy()
            gained = True
    return gained


def _or_opt(d, p) -> tuple[bool, np.ndarray]:
    """One pass of or-opt: every stretch of 1-3 nodes (not the start) moved to its best
    place, either way round, if that gains."""
    gained, i = False, 1
    while i < len(p):
        for ln in (1, 2, 3):
            if i + ln > len(p):
                break
            seg = p[i:i + ln]
            prev, after = p[i - 1], (p[i + ln] if i + ln < len(p) else -1)
            out = d[prev, seg[0]] + (d[seg[-1], after] - d[prev, after] if after >= 0 else 0.0)
            q = np.r_[p[:i], p[i + ln:]]
            a, b = q, np.r_[q[1:], -1]
            end = b < 0
            bb = np.where(end, 0, b)
            best = None
            for s0, s1, rev in ((seg[0], seg[-1], False), (seg[-1], seg[0], True)):
                add = d[a, s0] + np.where(end, 0.0, d[s1, bb] - d[a, bb])
                k = int(np.argmin(add))
                if best is None or add[k] < best[0]:
                    best = (add[k], k, rev)
            if best[0] < out - 1e-9:
                s = seg[::-1] if best[2] else seg
                k = best[1]
                p = np.r_[q[:k + 1], s, q[k + 1:]]
                gained = True
                break
        i += 1
    return gained, p


def _local(d, p) -> np.ndarray:
    while True:
        g2 = _two_opt(d, p)
        go, p = _or_opt(d, p)
        if not (g2 or go):
            return p


def move_upper_bound(free: np.ndarray, targets: np.ndarray, start, kicks: int = KICKS,
                     seed: int = 0) -> int:
    """The moves of the shortest walk found (module docstring) from ``start`` visiting
    every target: an upper bound on the fewest moves."""
    d = distances(free, targets, start)
    n = len(d)
    if n <= 1:
        return 0
    left = np.ones(n, bool)
    left[0] = False
    p = [0]
    for _ in range(n - 1):
        nxt = int(np.argmin(np.where(left, d[p[-1]], np.inf)))
        left[nxt] = False
        p.append(nxt)
    best = _local(d, np.array(p))
    rng = np.random.default_rng(seed)
    for _ in range(kicks if n >= 8 else 0):
        a, b, c = np.sort(rng.choice(np.arange(1, n), 3, replace=False))
        q = _local(d, np.r_[best[:a], best[b:c], best[a:b], best[c:]])
        if cost(d, q) < cost(d, best):
            best = q
    return int(round(cost(d, best)))
