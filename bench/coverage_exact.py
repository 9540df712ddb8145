"""Exact optima of coverage paths on small floors, for ``bench_coverage --exact``: is the
planner or the lower bound loose on a room kind?

:func:`optimum` is an exhaustive search over the states (visited tiles, tile, heading)
of every path from the start tile and heading (``f``/``b`` one tile along the heading,
``l``/``r`` a 90 deg turn, the planner's commands): the fewest moves, the fewest turns
and the least driving time (moves x 3.3 s + turns x 9.75 s) of any path that visits
every tile, each minimised on its own. It relaxes ``D[visited, tile, heading]`` (a
numpy array of 2^N x N x 4) until nothing changes, Bellman-Ford style, so it is
exact; 2^N limits it to about 20 tiles.

:func:`crops` cuts small floors out of the benchmark's generated rooms (a window of
the room, its component holding the window's first free tile), so each kind is
measured on pieces of itself, not on hand-drawn shapes.
"""
from __future__ import annotations

import numpy as np

STEPS = ((0, 1), (-1, 0), (0, -1), (1, 0))       # host.rmmt.grid's headings 0..3


def optimum(free: np.ndarray, start, k0: int, move_c: float, turn_c: float) -> float:
    """The least ``move_c x moves + turn_c x turns`` of a path from ``start`` facing
    ``k0`` that visits every free tile (exact; ``free`` connected, up to ~20 tiles)."""
    cells = [tuple(map(int, x)) for x in np.argwhere(free)]
    ix = {c: i for i, c in enumerate(cells)}
    n = len(cells)
    if n > 22:
        raise ValueError(f"{n} tiles: too many for the exhaustive search (2^n states)")
    masks = np.arange(1 << n)
    d = np.full((1 << n, n, 4), np.inf)
    s = ix[tuple(map(int, start))]
    d[1 << s, s, k0] = 0.0
    # moves: (tile, heading) -> neighbour tile along +-heading, heading kept
    moves = []
    for i, (r, c) in enumerate(cells):
        for k, (dr, dc) in enumerate(STEPS):
            for sg in (1, -1):
                j = ix.get((r + sg * dr, c + sg * dc))
                if j is not None:
                    moves.append((i, j, k))
    has = [(masks >> j) & 1 == 1 for j in range(n)]
    without = [masks[~h] for h in has]
    with_ = [masks[h] for h in has]
    changed = True
    while changed:
        changed = False
        for i, j, k in moves:
            for src, dst in ((without[j], without[j] | (1 << j)), (with_[j], with_[j])):
                cand = d[src, i, k] + move_c
                better = cand < d[dst, j, k]
                if better.any():
                    d[dst[better], j, k] = cand[better]
                    changed = True
        for k in range(4):
            for dk in (1, 3):
                cand = d[:, :, k] + turn_c
                k1 = (k + dk) % 4
                better = cand < d[:, :, k1]
                if better.any():
                    d[:, :, k1] = np.where(better, cand, d[:, :, k1])
                    changed = True
    return float(d[-1].min())


def optima(free, start, k0, move_s: float, turn_s: float) -> dict:
    """Fewest moves, fewest turns, least drive (s) of any covering path (each on its own)."""
    return {"moves": round(optimum(free, start, k0, 1.0, 0.0)),
            "turns": round(optimum(free, start, k0, 0.0, 1.0)),
            "drive_s": optimum(free, start, k0, move_s, turn_s)}


def _component(free, seed):
    seen = np.zeros_like(free)
    stack = [seed]
    seen[seed] = True
    while stack:
        r, c = stack.pop()
        for dr, dc in STEPS:
            q = (r + dr, c + dc)
            if 0 <= q[0] < free.shape[0] and 0 <= q[1] < free.shape[1] and free[q] and not seen[q]:
                seen[q] = True
                stack.append(q)
    return seen


def crops(free: np.ndarray, sizes=((4, 6), (4, 7)), tiles=(12, 18), count: int = 3, seed: int = 0):
    """Up to ``count`` floors cut out of ``free``: windows of seeded random height and
    width (``sizes``: (min, max) each) at seeded random places, the component of the
    window's first free tile, kept if it has ``tiles`` (min, max) tiles and is not the
    same as one kept before; the start is that first tile. [(free, start)]"""
    rng = np.random.default_rng(seed)
    rows, cols = free.shape
    out = []
    for _ in range(400):
        if len(out) == count:
            break
        h = min(int(rng.integers(sizes[0][0], sizes[0][1] + 1)), rows)
        w = min(int(rng.integers(sizes[1][0], sizes[1][1] + 1)), cols)
        r0, c0 = int(rng.integers(0, rows - h + 1)), int(rng.integers(0, cols - w + 1))
        win = free[r0:r0 + h, c0:c0 + w]
        if not win.any():
            continue
        first = tuple(map(int, np.argwhere(win)[0]))
        part = _component(win, first)
        if tiles[0] <= part.sum() <= tiles[1] and not any(
                p.shape == part.shape and (p == part).all() for p, _ in out):
            out.append((part, first))
    return out


def fewest_moves(free: np.ndarray, targets: np.ndarray, start) -> int:
    """The fewest moves of a walk from ``start`` over free tiles that visits every target
    (it may cross non-target tiles and end anywhere): a breadth-first search over
    (visited targets, tile), exact, up to about 16 targets. No shortest-path metric and
    no tour: a second way to the figure :mod:`host.rmmt.hk_bound` bounds."""
    cells = [tuple(map(int, x)) for x in np.argwhere(free)]
    ix = {c: i for i, c in enumerate(cells)}
    tgt = [c for c in cells if targets[c]]
    if len(tgt) > 16:
        raise ValueError(f"{len(tgt)} targets: too many for the breadth-first search")
    bit = np.zeros(len(cells), dtype=np.int64)
    for k, c in enumerate(tgt):
        bit[ix[c]] = 1 << k
    full = (1 << len(tgt)) - 1
    nb = [[ix[q] for dr, dc in STEPS if (q := (r + dr, c + dc)) in ix] for r, c in cells]
    s = ix[tuple(map(int, start))]
    seen = np.zeros((full + 1, len(cells)), bool)
    frontier = [(int(bit[s]), s)]
    seen[bit[s], s] = True
    moves = 0
    while frontier:
        if any(m == full for m, _ in frontier):
            return moves
        nxt = []
        for m, i in frontier:
            for j in nb[i]:
                m2 = m | int(bit[j])
                if not seen[m2, j]:
                    seen[m2, j] = True
                    nxt.append((m2, j))
        frontier, moves = nxt, moves + 1
    raise ValueError("a target tile cannot be reached from the start")
