"""Large-neighbourhood search on a coverage walk, scored by the scan's driving time.

A walk is the plan's states ``(row, col, heading)``, start first. A *window* is a stretch
``i..j`` of it; its *own* tiles are the target tiles the walk visits inside the window
(states ``i+1..j-1``) and nowhere else. Any sub-walk from state ``i`` to state ``j`` (the
same tile and heading at both ends: heading continuity) that visits the own tiles keeps
the whole walk covering: every other tile is visited outside the window, or is no
target. The sub-walk is re-solved exactly over *runs*: the own tiles grouped into
straight runs (maximal along rows, along columns, or as the walk itself swept them:
three run sets, each solved), each run swept end to end in one of its ways (from either
end, facing along the sweep or against it; a single tile in any of four headings), the
runs in any order, joined by shortest paths in the cart's (tile, heading) graph
(Dijkstra, moves 1, turns ``TURN_S / MOVE_S``; turns barred on ``no_turn`` tiles), the
order and ways by a Held-Karp dynamic programme over subsets of runs (at most
``MAX_RUNS``). A solution replaces the window if it drives less.

Windows are ``WINDOW`` states long, laid along the walk with a stride of half that, then
at offsets from a seeded generator, ``WINDOWS_PER_TILE`` x targets windows in all: the
work is a count, not a clock, so the result is deterministic, and never worse than the
input (only gains are kept). :func:`improve_ranked` solves only the windows furthest
above their lower bound (the wide windows of :mod:`host.rmmt.walk_improve`).
"""
from __future__ import annotations

from collections import Counter

import numpy as np
from scipy.sparse.csgraph import dijkstra

from .grid import STEPS

WINDOW = 16                # states in a window
MARGIN = 2                 # tiles round the window's box that its legs may use
MAX_RUNS = 6               # runs the dynamic programme takes (2^6 subsets)
WINDOWS_PER_TILE = 0.1     # windows solved per target tile
SEED = 21
EPS = 1e-6


class _Local:
    """The cart's graph cut to a box of tiles (the window's, ``MARGIN`` tiles more each
    way): legs stay in it (a restriction: every sub-walk found is legal)."""

    def __init__(self, floor, window):
        rr = [s[0] for s in window]
        cc = [s[1] for s in window]
        rows, cols = floor.free.shape
        r0, r1 = max(0, min(rr) - MARGIN), min(rows, max(rr) + MARGIN + 1)
        c0, c1 = max(0, min(cc) - MARGIN), min(cols, max(cc) + MARGIN + 1)
        self.g = floor.box(r0, r1, c0, c1).g
        self.r0, self.c0, self.w = r0, c0, c1 - c0

    def state(self, r, c, k):
        return ((r - self.r0) * self.w + c - self.c0) * 4 + k

    def unstate(self, s):
        cell, k = divmod(int(s), 4)
        r, c = divmod(cell, self.w)
        return (r + self.r0, c + self.c0, k)


def walk_cost(states, turn_cost: float) -> float:
    """Moves + turns x ``turn_cost`` of a walk (a state repeated costs nothing)."""
    c = 0.0
    for a, b in zip(states[:-1], states[1:]):
        if a[:2] != b[:2]:
            c += 1.0
        elif a[2] != b[2]:
            c += turn_cost * (1 if (a[2] - b[2]) % 2 else 2)
    return c


def _runs(tiles, axis_of, order_runs):
    """The own tiles as straight runs: ``axis_of`` "h" (maximal along rows), "v" (along
    columns) or "walk" (``order_runs``, the walk's own sweeps). [(cells [L, 2], axis)]"""
    if axis_of == "walk":
        return order_runs
    ts = set(tiles)
    out, seen = [], set()
    dr, dc, ax = (0, 1, 0) if axis_of == "h" else (1, 0, 3)
    for t in sorted(tiles):
        if t in seen:
            continue
        r, c = t
        while (r - dr, c - dc) in ts:
            r, c = r - dr, c - dc
        run = []
        while (r, c) in ts:
            run.append((r, c))
            seen.add((r, c))
            r, c = r + dr, c + dc
        out.append((np.array(run), ax))
    return out


def _walk_runs(window, own):
    """The own tiles in the window grouped as the walk sweeps them: consecutive own
    tiles along one straight stretch of moves."""
    out, cur, ax, done = [], [], None, set()
    for a, b in zip(window[:-1], window[1:]):
        if a[:2] == b[:2]:
            continue
        t = b[:2]
        if t not in own or t in done or t in cur:
            if cur:
                out.append((np.array(cur), ax))
                done.update(cur)
            cur = []
            continue
        step = (b[0] - a[0], b[1] - a[1])
        k = STEPS.index(step)
        axis = 0 if k in (0, 2) else 3
        if cur and (axis != ax or (cur[-1][0] + step[0], cur[-1][1] + step[1]) != t):
            out.append((np.array(cur), ax))
            done.update(cur)
            cur = []
        if not cur:
            ax = axis
        cur.append(t)
    if cur:
        out.append((np.array(cur), ax))
    # orient each run along its axis (increasing row / column)
    fixed = []
    for cells, a in out:
        if len(cells) > 1:
            key = cells[:, 1] if a == 0 else cells[:, 0]
            cells = cells[np.argsort(key)]
        fixed.append((cells, a))
    return fixed


def _ways(floor, cells, ax):
    """(entry state, exit state, sweep cost) of each way of sweeping a run."""
    if len(cells) == 1:
        r, c = map(int, cells[0])
        return [(floor.state(r, c, k), floor.state(r, c, k), 0.0) for k in range(4)]
    out = []
    for d in (0, 1):
        a, b = (cells[0], cells[-1]) if d == 0 else (cells[-1], cells[0])
        for h in (0, 1):
            k = (ax + 2 * h) % 4
            out.append((floor.state(int(a[0]), int(a[1]), k), floor.state(int(b[0]), int(b[1]), k),
                        float(len(cells) - 1)))
    return out


def solve_window(floor, s_from, s_to, runs, legs):
    """The cheapest sub-walk from state ``s_from`` to ``s_to`` sweeping every run (exact
    over the runs' orders and ways, the legs shortest paths): (cost, states) or None.
    ``legs``: (row of each source state, dist, pred) of a Dijkstra from ``s_from`` and
    every state of the runs' tiles."""
    n = len(runs)
    row_of, dist_all, pred_all = legs
    ways = [_ways(floor, cells, ax) for cells, ax in runs]
    W = 4
    ent = np.array([[w[0] for w in ws] for ws in ways], dtype=np.int64)      # [n, 4]
    ext = np.array([[w[1] for w in ws] for ws in ways], dtype=np.int64)
    swp = np.array([[w[2] for w in ws] for ws in ways])
    rows = np.concatenate(([row_of[s_from]], [row_of[int(x)] for x in ext.ravel()]))
    dist, pred = dist_all[rows], pred_all[rows]
    c0 = dist[0, ent] + swp                                                  # [n, 4]
    cx = dist[1:][:, ent.ravel()].reshape(n, W, n, W) + swp[None, None]      # exit(a,w) -> sweep b,w'
    cend = dist[1:, s_to].reshape(n, W)
    full = (1 << n) - 1
    D = np.full((1 << n, n, W), np.inf)
    B = np.full((1 << n, n, W), -1, dtype=np.int64)        # argmin a * W + w before b
    bits = 1 << np.arange(n)
    D[bits, np.arange(n)] = c0
    masks = np.arange(1 << n)
    pop = np.array([bin(m).count("1") for m in masks])
    into = cx.reshape(n * W, n, W).transpose(1, 0, 2)     # [b, a W + w, w']
    for p in range(2, n + 1):
        dst = masks[pop == p]                              # pull: D[dst, b] from D[dst - b]
        prev = dst[:, None] ^ bits[None]                   # [M, n]
        tot = D[prev].reshape(len(dst), n, n * W)[:, :, :, None] + into[None]   # [M, b, aW+w, w']
        arg = np.argmin(tot, axis=2)
        val = np.take_along_axis(tot, arg[:, :, None, :], axis=2)[:, :, 0]
        has = (dst[:, None] & bits[None]) != 0
        D[dst] = np.where(has[:, :, None], val, np.inf)
        B[dst] = np.where(has[:, :, None], arg, -1)
    tot = D[full] + cend
    b, w = np.unravel_index(int(np.argmin(tot)), tot.shape)
    best = float(tot[b, w])
    if not np.isfinite(best):
        return None
    seq, m = [], full
    while True:
        seq.append((int(b), int(w)))
        aw = int(B[m, b, w])
        m &= ~(1 << int(b))
        if m == 0:
            break
        b, w = divmod(aw, W)
    seq.reverse()
    states = [floor.unstate(s_from)]
    row, at = 0, s_from
    for b, w in seq:
        _path(states, pred[row], at, int(ent[b, w]), floor)
        cells = runs[b][0]
        k = floor.unstate(ent[b, w])[2]
        seq_cells = cells if w // 2 == 0 or len(cells) == 1 else cells[::-1]
        states.extend((int(r), int(c), k) for r, c in seq_cells[1:])
        row, at = 1 + b * W + w, int(ext[b, w])
    _path(states, pred[row], at, s_to, floor)
    return best, states


def _path(states, pred, a, b, floor):
    hop, s = [], b
    while s != a:
        hop.append(s)
        s = int(pred[s])
        if s < 0:
            raise ValueError("no path")
    states.extend(floor.unstate(x) for x in reversed(hop))


def improve(floor, states, targets, turn_cost: float, windows: int | None = None,
            seed: int = SEED, window: int = WINDOW):
    """The walk with windows re-solved where that drives less (see the module's
    docstring); ``windows``: how many are solved (default ``WINDOWS_PER_TILE`` x
    targets; a window whose walk is at its lower bound is passed over, not counted)."""
    states = list(states)
    if windows is None:
        windows = max(1, int(WINDOWS_PER_TILE * int(targets.sum())))
    rng = np.random.default_rng(seed)
    stride = max(1, window // 2)
    starts = list(range(0, max(1, len(states) - 2), stride))
    visits = Counter(s[:2] for s in states)
    solved = looked = 0
    while solved < windows and looked < 8 * windows and len(states) >= 3:
        i = starts.pop(0) if starts else int(rng.integers(0, len(states) - 2))
        looked += 1
        j = min(len(states) - 1, i + window)
        if j - i < 2:
            continue
        res = _try_window(floor, states, i, j, targets, turn_cost, visits)
        if res is None:
            continue
        solved += 1
        if res is not True:
            states = res
            visits = Counter(s[:2] for s in states)
    return states


def improve_ranked(floor, states, targets, turn_cost: float, windows: int, window: int,
                   min_waste: float = 0.0):
    """The walk with the ``windows`` windows of ``window`` states (laid with a stride of
    half that) that are furthest above their lower bound (by more than ``min_waste``)
    re-solved where that drives less, from the walk's end back (a gain leaves the
    windows before it in place)."""
    states = list(states)
    visits = Counter(s[:2] for s in states)
    ranked = []
    for i in range(0, max(1, len(states) - 2), max(1, window // 2)):
        j = min(len(states) - 1, i + window)
        inner = Counter(s[:2] for s in states[i + 1:j])
        own = {t for t, n in inner.items() if n == visits[t] and targets[t]}
        waste = walk_cost(states[i:j + 1], turn_cost) - _min_cost(own, states[i], states[j], turn_cost)
        if j - i >= 2 and waste > min_waste + EPS:
            ranked.append((-waste, i))
    for i in sorted((i for _, i in sorted(ranked)[:windows]), reverse=True):
        j = min(len(states) - 1, i + window)
        res = _try_window(floor, states, i, j, targets, turn_cost, visits)
        if res is not None and res is not True:
            states = res
            visits = Counter(s[:2] for s in states)
    return states


def _min_cost(own, a, b, turn_cost):
    """A lower bound on a sub-walk from state ``a`` to ``b`` through the ``own`` tiles
    (neither end's tile among them): each own tile entered once, the end's tile once
    more, the heading turned from ``a``'s to ``b``'s."""
    moves = len(own) + 1 if own else (0 if a[:2] == b[:2] else 1)
    dk = (b[2] - a[2]) % 4
    return moves + turn_cost * (2 if dk == 2 else dk % 2)


def _try_window(floor, states, i, j, targets, turn_cost, visits):
    """The walk with window ``i..j`` re-solved if that gains; True if the window was
    solved without gain; None if it was passed over (at its lower bound, or too many
    runs)."""
    win = states[i:j + 1]
    inner = Counter(s[:2] for s in states[i + 1:j])
    own = {t for t, n in inner.items() if n == visits[t] and targets[t]}
    old = walk_cost(win, turn_cost)
    if old <= _min_cost(own, win[0], win[-1], turn_cost) + EPS:
        return None
    cands, keys = [], set()
    for k in ("walk", "h", "v"):
        runs = _runs(own, k, _walk_runs(win, own) if k == "walk" else None)
        key = frozenset((tuple(map(tuple, cells)), ax) for cells, ax in runs)
        if len(runs) <= MAX_RUNS and key not in keys:       # the same runs: solved once
            cands.append(runs)
            keys.add(key)
    if not cands:
        return None
    floor = _Local(floor, win)
    s_from, s_to = floor.state(*win[0]), floor.state(*win[-1])
    ends = sorted({floor.state(int(r), int(c), k) for runs in cands for cells, _ in runs
                   for r, c in (cells[0], cells[-1]) for k in range(4)} - {s_from})
    src = [s_from] + ends
    # a leg dearer than the window's walk cannot be in a gain
    dist, pred = dijkstra(floor.g, indices=src, return_predecessors=True, limit=old + EPS)
    legs = ({s: n for n, s in enumerate(src)}, dist, pred)
    best = None
    for runs in cands:
        if runs:
            res = solve_window(floor, s_from, s_to, runs, legs)
        elif np.isfinite(dist[0, s_to]):
            sub = [win[0]]
            _path(sub, pred[0], s_from, s_to, floor)
            res = (float(dist[0, s_to]), sub)
        else:
            res = None
        if res is not None and res[0] < old - EPS and (best is None or res[0] < best[0]):
            best = res
    if best is None or walk_cost(best[1], turn_cost) >= old - EPS:
        return True
    return states[:i] + best[1] + states[j + 1:]
