"""The fewest moves of a covering path for each number of turns (the moves-turns front),
exact, on floors of up to about 60 tiles: can a plan meet both ratio goals at once?

A path's moves fall into *groups*, maximal runs along one axis (driving backward is free,
so a group may reverse inside itself). Consecutive groups alternate axes, and each change
of axis is one 90 deg turn (a 180 deg turn is never needed: ``b`` drives backward); a
first group across the start heading costs one turn more. A group from tile ``i`` of a
straight segment that ends at ``e`` covers a contiguous stretch of it, and the fewest
moves that cover a stretch ``[lo, hi]`` from ``i`` ending at ``e`` go to one end, then to
the other, then to ``e``: at most two reversals. So every covering path is matched, at no
more moves and turns, by a sequence of groups ``i -> x -> y -> e`` (each of ``x``, ``y``,
``e`` any tile of the segment), and a depth-first search over those sequences is exact.

:func:`feasible` asks: is there a path of at most ``M`` moves and ``T`` turns that
visits every tile? It prunes a branch when
- its moves plus the tiles still unvisited exceed ``M`` (each new tile takes a move);
- the unvisited tiles need more groups than the turns left allow: every group covers tiles
  of one straight segment, so the groups left are at least the minimum vertex cover of
  the bipartite graph of the unvisited tiles' row and column segments (Konig: a maximum
  matching);
- a state (tile, next axis, visited tiles) was reached before with no more moves and
  turns (dominance).
It stops at ``node_limit`` nodes (a count: the answer is the same on any load) and then
answers ``None``: unknown. :func:`front` runs it for each turn budget. Checked against
:func:`bench.coverage_exact.optimum` (an exhaustive search over every command sequence)
on small floors in ``tests/rmmt_host/test_rmmt_coverage_front.py``.
"""
from __future__ import annotations

import numpy as np

STEPS = ((0, 1), (-1, 0), (0, -1), (1, 0))       # host.rmmt.grid's headings 0..3
AXIS_STEP = ((0, 1), (1, 0))                     # axis 0: along a row, 1: along a column
NODE_LIMIT = 3_000_000


class GroupFloor:
    """The free tiles, their straight segments and every group from every tile."""

    def __init__(self, free: np.ndarray):
        self.cells = [tuple(map(int, x)) for x in np.argwhere(free)]
        self.ix = {c: i for i, c in enumerate(self.cells)}
        self.n = len(self.cells)
        self.full = (1 << self.n) - 1
        self.seg_of = [[None, None] for _ in self.cells]     # [axis] -> (segment id, position)
        self.segments = []
        for axis in (0, 1):
            dr, dc = AXIS_STEP[axis]
            for i, (r, c) in enumerate(self.cells):
                if (r - dr, c - dc) in self.ix:
                    continue                                 # not the first tile of its segment
                seg, q = [], (r, c)
                while q in self.ix:
                    seg.append(self.ix[q])
                    q = (q[0] + dr, q[1] + dc)
                sid = len(self.segments)
                self.segments.append(seg)
                for pos, j in enumerate(seg):
                    self.seg_of[j][axis] = (sid, pos)
        self._groups = {}

    def groups(self, i: int, axis: int):
        """[(end tile, moves, mask of the tiles covered)] of every group from tile ``i``
        along ``axis``, the fewest moves for each (end, stretch)."""
        key = (i, axis)
        if key not in self._groups:
            sid, p = self.seg_of[i][axis]
            seg = self.segments[sid]
            best = {}
            n = len(seg)
            for x in range(n):
                for y in range(n):
                    for e in range(n):
                        m = abs(p - x) + abs(x - y) + abs(y - e)
                        if m == 0:
                            continue
                        lo, hi = min(p, x, y, e), max(p, x, y, e)
                        mask = 0
                        for j in seg[lo:hi + 1]:
                            mask |= 1 << j
                        k = (seg[e], mask)
                        if best.get(k, m + 1) > m:
                            best[k] = m
            self._groups[key] = sorted(((e, m, mask) for (e, mask), m in best.items()),
                                       key=lambda g: (-bin(g[2]).count("1"), g[1]))
        return self._groups[key]

    def cover(self, visited: int) -> int:
        """Minimum vertex cover of the unvisited tiles' (row segment, column segment) graph."""
        adj = {}
        for j in range(self.n):
            if not visited >> j & 1:
                adj.setdefault(self.seg_of[j][0][0], []).append(self.seg_of[j][1][0])
        match = {}

        def augment(u, seen):
            for v in adj[u]:
                if v not in seen:
                    seen.add(v)
                    if v not in match or augment(match[v], seen):
                        match[v] = u
                        return True
            return False
        return sum(augment(u, set()) for u in adj)


def feasible(floor: GroupFloor, start, k0: int, max_moves: int, max_turns: int,
             node_limit: int = NODE_LIMIT):
    """(answer, groups, nodes): is there a path from ``start`` facing ``k0`` that visits
    every free tile in at most ``max_moves`` moves and ``max_turns`` turns? ``answer``:
    True (``groups``: one (axis, end tile index, moves, mask of the tiles covered) per
    group, :func:`commands` makes them a command string), False (no such path exists), or
    None (the node limit was reached first: unknown)."""
    s = floor.ix[tuple(map(int, start))]
    seen = _Seen(node_limit)
    found = []

    def dfs(i, axis, visited, moves, turns, path):
        if seen.dominated((i, axis, visited), moves, turns):
            return False
        for e, gm, mask in floor.groups(i, axis):
            v2, m2 = visited | mask, moves + gm
            if m2 + floor.n - bin(v2).count("1") > max_moves:
                continue
            step = path + [(axis, e, gm, mask)]
            if v2 == floor.full:
                found.append((m2, turns, step))
                return True
            if turns + 1 > max_turns or floor.cover(v2) > max_turns - turns:
                continue
            if dfs(e, 1 - axis, v2, m2, turns + 1, step):
                return True
        return False

    along = k0 % 2                      # heading 0/2: along a row (axis 0); 1/3: a column
    try:
        if floor.n == 1:
            return True, [], 0
        ok = dfs(s, along, 1 << s, 0, 0, []) or (
            max_turns >= 1 and dfs(s, 1 - along, 1 << s, 0, 1, []))
    except _Limit:
        return None, None, seen.nodes
    return ok, (found[0][2] if ok else None), seen.nodes


class _Limit(Exception):
    pass


class _Seen:
    """The node count and the dominance table of one search: a state (tile, next axis,
    visited tiles) reached before with no more moves and turns is not searched again."""

    def __init__(self, node_limit: int):
        self.table, self.nodes, self.limit = {}, 0, node_limit

    def dominated(self, key, moves: int, turns: int) -> bool:
        self.nodes += 1
        if self.nodes > self.limit:
            raise _Limit
        prev = self.table.setdefault(key, [])
        if any(pm <= moves and pt <= turns for pm, pt in prev):
            return True
        prev.append((moves, turns))
        return False


def commands(floor: GroupFloor, start, k0: int, groups) -> str:
    """The f/b/l/r commands of a group sequence from ``feasible`` (to be replayed on the
    floor by someone who does not trust this module)."""
    r, c = map(int, start)
    k, out = k0, []
    for axis, e, _moves, mask in groups:
        if axis != k % 2:
            # turn onto the axis: left or right, whichever heads towards the first tile
            k = (k + 1) % 4
            out.append("l")
        sid, _ = floor.seg_of[floor.ix[(r, c)]][axis]
        seg = floor.segments[sid]
        pos = seg.index(floor.ix[(r, c)])
        span = [q for q, j in enumerate(seg) if mask >> j & 1]
        lo, hi = span[0], span[-1]
        end = seg.index(e)
        # the fewest-move tour of [lo, hi] from pos ending at end: the nearer extreme first
        # unless end is that extreme
        first, second = (lo, hi) if abs(pos - lo) + abs(lo - hi) + abs(hi - end) <= \
            abs(pos - hi) + abs(hi - lo) + abs(lo - end) else (hi, lo)
        for target in (first, second, end):
            while pos != target:
                step = 1 if target > pos else -1
                dr, dc = AXIS_STEP[axis]
                dr, dc = dr * step, dc * step
                out.append("f" if STEPS[k] == (dr, dc) else "b")
                pos += step
        r, c = floor.cells[seg[pos]]
    return "".join(out)


def fewest_moves(floor: GroupFloor, start, k0: int, max_turns: int, upper: int,
                 node_limit: int = NODE_LIMIT):
    """(moves, proven): the fewest moves of a covering path with at most ``max_turns``
    turns, searched from ``upper`` down (None: no path of ``upper`` moves or fewer);
    ``proven`` False when a search reached the node limit (then ``moves`` is only the
    fewest found, an upper bound)."""
    best = None
    for m in range(upper, floor.n - 2, -1):
        ok, _, _ = feasible(floor, start, k0, m, max_turns, node_limit)
        if not ok:
            return best, ok is not None
        best = m
    return best, True


def front(free: np.ndarray, start, k0: int, turns, upper: int,
          node_limit: int = NODE_LIMIT) -> dict:
    """{turn budget: (fewest moves, proven)} for each budget in ``turns`` (ascending;
    see :func:`fewest_moves`)."""
    floor = GroupFloor(free)
    out = {}
    for t in turns:
        out[t] = fewest_moves(floor, start, k0, t, upper, node_limit)
        if out[t][0] is not None:
            upper = out[t][0]
    return out


def least_drive(free: np.ndarray, start, k0: int, move_s: float, turn_s: float,
                upper_s: float, node_limit: int = NODE_LIMIT):
    """(drive s, moves, turns, proven, nodes): the least ``move_s x moves + turn_s x
    turns`` of a covering path, by branch and bound below ``upper_s`` (a known plan's
    drive): a branch is cut when its drive, plus ``move_s`` for each unvisited tile and
    ``turn_s`` for each group the unvisited tiles still need (their segment cover), is
    not below the best so far. (None, ..., True, n) when nothing beats ``upper_s``;
    ``proven`` False when the node limit was reached first (then the figure is only the
    best found)."""
    floor = GroupFloor(free)
    s = floor.ix[tuple(map(int, start))]
    best = [upper_s - 1e-6, None, None]
    seen = _Seen(node_limit)

    def dfs(i, axis, visited, moves, turns):
        if seen.dominated((i, axis, visited), moves, turns):
            return
        for e, gm, mask in floor.groups(i, axis):
            v2, m2 = visited | mask, moves + gm
            left = floor.n - bin(v2).count("1")
            if v2 == floor.full:
                d = m2 * move_s + turns * turn_s
                if d < best[0]:
                    best[:] = [d - 1e-6, m2, turns]
                continue
            if (m2 + left) * move_s + (turns + floor.cover(v2)) * turn_s >= best[0]:
                continue
            dfs(e, 1 - axis, v2, m2, turns + 1)

    along = k0 % 2
    proven = True
    try:
        dfs(s, along, 1 << s, 0, 0)
        dfs(s, 1 - along, 1 << s, 0, 1)
    except _Limit:
        proven = False
    if best[1] is None:
        return None, None, None, proven, seen.nodes
    return best[1] * move_s + best[2] * turn_s, best[1], best[2], proven, seen.nodes
