"""The order in which a coverage plan sweeps its lines: a travelling-salesman tour over
the lines' ends and headings, with the driving time between them as the cost.

A *line* is a straight run of tiles (its first and last target tile on one maximal
segment). It is swept end to end in one of four ways: from either end, facing along
the sweep (driving forward) or against it (driving backward). Each way enters at one
``(tile, heading)`` state and leaves at another; the cost of going from one line to the
next is the driving time of the shortest path between those states (Dijkstra over
the cart's (tile, heading) graph: a move 3.3 s, a turn 9.75 s), so the tour's cost plus
the sweeps (the same for every order) is the plan's driving time.

The tour starts from a given order (a greedy chain's), then local search:

* **ways**: for the order fixed, the best way of sweeping every line, exactly (a
  shortest path through four choices per line, dynamic programming);
* **2-opt**: reverse a stretch of the tour; the cart keeps its headings and sweeps each
  line of the stretch the other way round (forward becomes backward: no turn);
* **or-opt**: move a stretch of one to three lines elsewhere, as it is or reversed (a
  single line in any of its four ways);

until no move gains or ``MAX_ROUNDS`` rounds: deterministic, no clock involved.
"""
from __future__ import annotations

import numpy as np

MAX_ROUNDS = 30
EPS = 1e-9


class Tour:
    """Lines ``i`` with ways ``w`` (0..3): ``entry[i, w]`` / ``exit[i, w]`` are state
    indices 0..4L-1 into ``cost`` (row ``4L``: the start state)."""

    def __init__(self, cost: np.ndarray, n_lines: int):
        self.cost = cost
        self.n = n_lines
        # state index of line i: 4 i + 2 end + h (end 0: first tile, h 0: along the axis)
        w = np.arange(4)
        d, h = w // 2, w % 2                          # way: d = entering end, h = heading
        i = np.arange(n_lines)[:, None]
        self.entry = 4 * i + 2 * d + h
        self.exit = 4 * i + 2 * (1 - d) + h
        self.start = 4 * n_lines

    # -- evaluation ----------------------------------------------------------------------
    def length(self, order, ways) -> float:
        ent = self.entry[order, ways]
        ext = self.exit[order, ways]
        prev = np.concatenate(([self.start], ext[:-1]))
        return float(self.cost[prev, ent].sum())

    def best_ways(self, order) -> tuple[np.ndarray, float]:
        """The best way for every line of ``order`` (dynamic programming)."""
        c = self.cost
        acc = c[self.start, self.entry[order[0]]]            # [4]
        back = []
        for a, b in zip(order[:-1], order[1:]):
            step = acc[:, None] + c[self.exit[a]][:, self.entry[b]]   # [4 from, 4 to]
            k = np.argmin(step, axis=0)
            back.append(k)
            acc = step[k, np.arange(4)]
        w = int(np.argmin(acc))
        total = float(acc[w])
        ways = [w]
        for k in reversed(back):
            w = int(k[w])
            ways.append(w)
        return np.array(ways[::-1]), total

    # -- local search ---------------------------------------------------------------------
    def improve(self, order, max_rounds: int = MAX_ROUNDS):
        order = np.asarray(order, dtype=np.int64)
        ways, best = self.best_ways(order)
        for _ in range(max_rounds):
            start = best
            for _ in range(4 * len(order)):
                o, w = self._two_opt(order, ways)
                if o is None:
                    break
                order, ways = o, w
            order, ways = self._or_opt(order, ways)
            ways, best = self.best_ways(order)
            if best > start - EPS:
                break
        return order, ways, best

    def _edges(self, order, ways):
        ent = self.entry[order, ways]
        ext = self.exit[order, ways]
        prev = np.concatenate(([self.start], ext[:-1]))
        return ent, ext, self.cost[prev, ent]

    def _two_opt(self, order, ways):
        """The best reversal of a stretch ``i..j`` (flipped ways), or ``(None, None)``."""
        n = len(order)
        if n < 2:
            return None, None
        c = self.cost
        ent, ext, e = self._edges(order, ways)
        prev_exit = np.concatenate(([self.start], ext[:-1]))  # before position i
        # r[k]: from flipped line k+1 (it leaves at ent[k+1]) to flipped line k (enters at ext[k])
        r = c[ent[1:], ext[:-1]]
        R = np.concatenate(([0.0], np.cumsum(r)))                      # R[j] - R[i] = sum r[i..j-1]
        E = np.concatenate(([0.0], np.cumsum(e)))                      # E[j+1] - E[i] = sum e[i..j]
        i, j = np.triu_indices(n)
        old = E[j + 1] - E[i]
        new = c[prev_exit[i], ext[j]] + R[j] - R[i]
        tail = j + 1 < n
        jj = np.minimum(j + 1, n - 1)
        old = old + np.where(tail, e[jj], 0.0)
        new = new + np.where(tail, c[ent[i], ent[jj]], 0.0)
        gain = old - new
        k = int(np.argmax(gain))
        if gain[k] <= EPS:
            return None, None
        a, b = int(i[k]), int(j[k])
        o = order.copy()
        w = ways.copy()
        o[a:b + 1] = order[a:b + 1][::-1]
        w[a:b + 1] = (ways[a:b + 1][::-1] + 2) % 4           # d flips, h stays
        return o, w

    def _or_opt(self, order, ways):
        """Moves of stretches of 1-3 lines to a better place, as they are or reversed (a
        single line in any of its ways), each taken as soon as it is found."""
        c = self.cost
        cat = np.concatenate
        for s in (1, 2, 3):
            a = 0
            ent, ext, e = self._edges(order, ways)
            base = float(e.sum())
            while a + s <= len(order) and s < len(order):
                seg_o, seg_w = order[a:a + s], ways[a:a + s]
                r_ent, r_ext = cat((ent[:a], ent[a + s:])), cat((ext[:a], ext[a + s:]))
                prev_exit = cat(([self.start], r_ext))        # before insertion slot p
                r_e = c[prev_exit[:-1], r_ent]                # the edges without the stretch
                rest_len = float(r_e.sum())
                old_e = cat((r_e, [0.0]))                     # the edge the insertion breaks
                if s == 1:
                    variants = [(np.array([w]), seg_o) for w in range(4)]
                else:
                    variants = [(seg_w, seg_o), ((seg_w[::-1] + 2) % 4, seg_o[::-1])]
                best = (EPS, None)
                for vw, vo in variants:
                    se, sx = self.entry[vo, vw], self.exit[vo, vw]
                    inner = float(c[sx[:-1], se[1:]].sum()) if len(vo) > 1 else 0.0
                    # after slot p the next line's entry (the last slot: none)
                    ins = c[prev_exit, se[0]] + inner + cat((c[sx[-1], r_ent], [0.0])) - old_e
                    p = int(np.argmin(ins))
                    gain = base - (rest_len + float(ins[p]))
                    if gain > best[0]:
                        best = (gain, (p, vw, vo))
                if best[1] is None:
                    a += 1
                    continue
                p, vw, vo = best[1]
                rest_o, rest_w = cat((order[:a], order[a + s:])), cat((ways[:a], ways[a + s:]))
                order = cat((rest_o[:p], vo, rest_o[p:]))
                ways = cat((rest_w[:p], vw, rest_w[p:]))
                ent, ext, e = self._edges(order, ways)
                base = float(e.sum())
        return order, ways
