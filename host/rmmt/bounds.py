"""Lower bounds on any coverage path of a tile grid (moves and turns).

A path visits tiles ``t_0 .. t_M`` (M moves, each to a 4-neighbour) and every
target tile at least once. Its moves split into *groups*: maximal runs of moves
along one axis (a reversal along the line, driving backward, stays in the group;
changing axis is one 90 deg turn). ``turns = groups - 1``.

Moves. The path has M + 1 positions; every visited tile is one of them, so
``M >= N - 1`` (``M >= N`` if the start is not a target: ``t_0`` holds none). Tiles
alternate colours on a checkerboard, so at most ``ceil((M + 1) / 2)`` positions have
one colour; visiting all ``max(B, W)`` tiles of the larger class needs
``M >= 2 max(B, W) - 2``. From a known start the colours are fixed: the positions of
the start's colour are ``t_0, t_2, ...``, ``floor(M / 2) + 1`` of them, ``t_0`` the
start itself, and those of the other colour ``t_1, t_3, ...``, ``ceil(M / 2)``. So
the S target tiles of the start's colour other than the start need
``S <= floor(M / 2)``, ``M >= 2 S``, and the O of the other colour
``O <= ceil(M / 2)``, ``M >= 2 O - 1`` (one move more than the colour-blind bound
when the other colour is the larger class). Dead ends: a *dead-end
chain* is a run of L tiles from a target tile with one free neighbour, through tiles
with two, up to a junction. Unless the path starts or ends in it, it enters the chain
from the junction, reaches the dead end and comes back the same way: the L positions
after the dead end (the chain's other tiles, then the junction) repeat earlier ones.
So ``M >= N - 1 + sum(L) - max(L)`` over the chains without the start (the path may
end in one of them). Corridor networks: :func:`postman_bound` (a path through 1-wide
corridors that meet at junctions of three must walk some corridors twice).

Turns. A group lies on one straight line of free tiles, inside one *maximal
segment* (a maximal horizontal or vertical run of free tiles, of length >= 2:
a group has at least one move). The segments holding the path's groups cover
every target tile, so with h horizontal and v vertical segments among them
the path has at least h horizontal and v vertical groups, and consecutive
groups alternate axes, so ``groups >= max(h + v, 2 h - 1, 2 v - 1)``. Hence

    turns >= min over segment covers C of max(h + v, 2h - 1, 2v - 1) - 1

(a cover: every target tile lies on a chosen segment). Start heading: the cart
faces along x (say) at the start; a first group along y costs a turn before it, so
either the groups start along x (then ``groups >= 2v``: each vertical group follows
a horizontal one) or ``turns >= groups``; both give ``turns >= max(h + v, 2h - 1, 2v)
- 1``. If the start tile has no free neighbour along x (its horizontal segment is the
tile alone) the first group cannot be along x: it is along y, after a turn, so
``turns >= groups`` and ``groups >= 2h`` (each horizontal group follows a vertical
one): ``turns >= max(h + v, 2h, 2v - 1)`` (the mirror along y). For ``h + v`` alone the
minimum is the minimum vertex cover of the bipartite graph (horizontal
segments, vertical segments, one edge per tile), equal to its maximum
matching (Konig), computed exactly; the balanced minimum is a small integer
programme solved with HiGHS (``scipy.optimize.milp``); if HiGHS stops early its
proven dual bound is used, so the figure is always a bound. HiGHS stops at
``NODE_LIMIT`` branch-and-bound nodes (a count of work, so the figure and the cover do
not depend on the machine's load); its wall-clock limit is only a safety stop far
beyond what the rooms need (which of the two stopped it is reported).
"""
from __future__ import annotations

import math

import numpy as np
from scipy import sparse
from scipy.sparse.csgraph import maximum_bipartite_matching

#: branch-and-bound nodes HiGHS may explore in the bounds' integer programmes (the
#: benchmark's rooms, up to 1237 tiles, solve at the root: 0-1 nodes)
NODE_LIMIT = 5000
#: the wall-clock safety stop (s) of those programmes when the caller gives none
SAFETY_TIME_S = 120.0


def segments(free: np.ndarray):
    """Maximal runs: ``hseg``/``vseg`` [rows, cols] segment ids (-1 blocked), lengths."""
    rows, cols = free.shape
    hseg = np.full(free.shape, -1, dtype=np.int64)
    vseg = np.full(free.shape, -1, dtype=np.int64)
    hlen, vlen = [], []
    for r in range(rows):
        c = 0
        while c < cols:
            if free[r, c]:
                c1 = c
                while c1 < cols and free[r, c1]:
                    c1 += 1
                hseg[r, c:c1] = len(hlen)
                hlen.append(c1 - c)
                c = c1
            else:
                c += 1
    for c in range(cols):
        r = 0
        while r < rows:
            if free[r, c]:
                r1 = r
                while r1 < rows and free[r1, c]:
                    r1 += 1
                vseg[r:r1, c] = len(vlen)
                vlen.append(r1 - r)
                r = r1
            else:
                r += 1
    return hseg, vseg, np.array(hlen), np.array(vlen)


def dead_end_chains(free: np.ndarray, targets: np.ndarray, start=None) -> list[int]:
    """Lengths of the dead-end chains: from a target tile with one free neighbour, the
    tiles of one free neighbour or two up to the first tile with more (or the start);
    a chain holding the start, or a whole corridor (both ends dead), is left out."""
    rows, cols = free.shape
    pad = np.pad(free, 1)
    deg = (pad[:-2, 1:-1].astype(int) + pad[2:, 1:-1] + pad[1:-1, :-2] + pad[1:-1, 2:]) * free
    start = tuple(start) if start is not None else None
    out = []
    for r, c in zip(*np.nonzero(targets & (deg == 1))):
        prev, cur, n = None, (int(r), int(c)), 0
        ok = True
        while True:
            if cur == start:
                ok = False
                break
            nb = [(cur[0] + dr, cur[1] + dc) for dr, dc in ((0, 1), (1, 0), (0, -1), (-1, 0))
                  if 0 <= cur[0] + dr < rows and 0 <= cur[1] + dc < cols and free[cur[0] + dr, cur[1] + dc]]
            if deg[cur] > 2 or (n > 0 and deg[cur] == 1):
                ok = deg[cur] > 2                       # reached a junction (or the other dead end)
                break
            n += 1
            nxt = [q for q in nb if q != prev]
            if not nxt:
                ok = False
                break
            prev, cur = cur, nxt[0]
        if ok:
            out.append(n)
    return out


def move_bound(targets: np.ndarray, free: np.ndarray | None = None, start=None) -> int:
    """``max(N - 1 + sum(L) - max(L), colour, postman)``, L the dead-end chain lengths
    (:func:`dead_end_chains`; needs ``free``): a path leaves a dead-end chain of L tiles
    the way it came, L positions repeated, except in the chain where it ends; the
    checkerboard term :func:`colour_bound` (sharper from a known ``start``); the
    postman term :func:`postman_bound` (needs ``free`` and ``start``, every reachable
    tile a target)."""
    n = int(targets.sum())
    if n <= 1:
        return colour_bound(targets, start) if start is not None else 0
    chains = dead_end_chains(free, targets, start) if free is not None else []
    extra = sum(chains) - max(chains) if chains else 0
    postman = 0
    if free is not None and start is not None and np.array_equal(targets, _reach(free, start)):
        postman = postman_bound(free, start)
    return max(n - 1 + extra, colour_bound(targets, start), postman)


def colour_bound(targets: np.ndarray, start=None) -> int:
    """The checkerboard term of :func:`move_bound` (proof in the module's docstring):
    ``2 max(B, W) - 2`` without a start; from ``start`` ``max(2 S, 2 O - 1)``, S the
    target tiles of the start's colour other than the start, O those of the other
    colour; and ``N - 1`` (``N`` when the start is not a target)."""
    rr, cc = np.nonzero(targets)
    n = len(rr)
    if n == 0:
        return 0
    if start is None:
        black = int(((rr + cc) % 2 == 0).sum())
        return max(0, 2 * max(black, n - black) - 2, n - 1)
    sr, sc = map(int, start)
    own = int(((rr + cc) % 2 == (sr + sc) % 2).sum())
    at_start = bool(targets[sr, sc])
    s_other = own - at_start                   # start's colour, the start left out
    return max(2 * s_other, 2 * (n - own) - 1, n - at_start)


def turn_bound(free: np.ndarray, targets: np.ndarray, time_limit_s: float = SAFETY_TIME_S,
               start_heading: int | None = None, node_limit: int = NODE_LIMIT,
               start=None) -> dict:
    """Lower bounds on turns; also returns the balanced cover found (for the planner).
    ``start_heading`` (index 0..3): the first group along the other axis costs a turn
    more, so ``z >= 2v`` (``2h``) instead of ``2v - 1`` when the cart starts along x (y).
    ``start`` (the start tile, with ``start_heading``): if the cart cannot move along its
    heading's axis there, the first group is across it, after a turn: ``turns >= z``
    with ``z >= 2h`` (``2v``) and ``z >= 2v - 1`` (``2h - 1``) (module docstring).
    HiGHS stops at ``node_limit`` nodes or, as a safety stop, ``time_limit_s`` wall
    seconds; ``stop`` says which ("optimal", "node limit", "time limit")."""
    hseg, vseg, hlen, vlen = segments(free)
    rr, cc = np.nonzero(targets)
    n = len(rr)
    if n <= 1:
        return {"turns": 0, "line_cover": 0, "balanced": 0, "exact": True,
                "cover_h": [], "cover_v": [], "stop": "optimal"}
    hs, vs = hseg[rr, cc], vseg[rr, cc]
    hok, vok = hlen[hs] >= 2, vlen[vs] >= 2
    if not np.all(hok | vok):
        raise ValueError("a target tile has no free neighbour: no path can visit it and move on")
    nh, nv = len(hlen), len(vlen)
    # Konig: minimum line cover = maximum matching of usable (H, V) pairs; a tile
    # with only one usable segment forces that segment
    forced_h = set(hs[~vok].tolist())
    forced_v = set(vs[~hok].tolist())
    keep = hok & vok & ~np.isin(hs, list(forced_h)) & ~np.isin(vs, list(forced_v))
    g = sparse.csr_matrix((np.ones(int(keep.sum())), (hs[keep], vs[keep])), shape=(nh, nv))
    matching = maximum_bipartite_matching(g, perm_type="column")
    line_cover = len(forced_h) + len(forced_v) + int((matching >= 0).sum())
    # balanced: min z, z >= h + v, z >= 2h - 1, z >= 2v - 1, cover every target tile
    nx = nh + nv
    # secondary objective, below 1 in all: the shortest lines among the balanced covers
    # (least overlap: fewer tiles swept twice), for the planner; z stays the minimum
    cvec = np.r_[hlen, vlen, 0.0] / (hlen.sum() + vlen.sum() + 1.0)
    cvec[-1] = 1.0
    rows_, cols_, vals = [], [], []
    for i in range(n):
        if hok[i]:
            rows_.append(i), cols_.append(hs[i]), vals.append(1.0)
        if vok[i]:
            rows_.append(i), cols_.append(nh + vs[i]), vals.append(1.0)
    cover = sparse.csr_matrix((vals, (rows_, cols_)), shape=(n, nx + 1))
    hmask = np.r_[np.ones(nh), np.zeros(nv)]
    vmask = np.r_[np.zeros(nh), np.ones(nv)]
    zcol = np.r_[np.zeros(nx), 1.0]
    a = np.vstack([np.r_[hmask + vmask, 0.0] - zcol,       # h + v - z <= 0
                   np.r_[2 * hmask, 0.0] - zcol,           # 2h - z <= 1
                   np.r_[2 * vmask, 0.0] - zcol])          # 2v - z <= 1
    # starting along x: z >= 2v (sh = 0, sv = 1 makes 2v - z <= 0); along y the mirror
    sh = sv = 0.0
    across = start_heading is not None and start is not None and _stuck(free, start, start_heading)
    if start_heading is not None:
        sv, sh = (1.0, 0.0) if start_heading % 2 == 0 else (0.0, 1.0)
        if across:                             # the first group is across the heading
            sv, sh = sh, sv
    ub = np.ones(nx + 1)
    ub[:nh][hlen < 2] = 0.0
    ub[nh:nx][vlen < 2] = 0.0
    ub[-1] = np.inf
    from scipy.optimize import Bounds, LinearConstraint, milp   # 0.4 s: at the first bound, not at import
    res = milp(cvec, integrality=np.r_[np.ones(nx), 1.0],
               bounds=Bounds(np.zeros(nx + 1), ub),
               constraints=[LinearConstraint(cover, lb=1.0),
                            LinearConstraint(a, ub=[0.0, 1.0 - sh, 1.0 - sv])],
               options={"time_limit": time_limit_s, "node_limit": int(node_limit)})
    exact = res.status == 0
    if res.x is not None:
        dual = getattr(res, "mip_dual_bound", None)
        # z* > (dual bound of z + secondary) - 1, z* integer
        balanced = round(res.x[-1]) if exact else math.floor(dual if dual is not None else 0)
        x = res.x[:nx] > 0.5
        cover_h = np.nonzero(x[:nh])[0].tolist()
        cover_v = np.nonzero(x[nh:])[0].tolist()
    else:
        balanced, cover_h, cover_v = line_cover, [], []
    turns = max(line_cover, balanced) - (0 if across else 1)
    return {"turns": int(turns), "line_cover": line_cover, "balanced": int(balanced),
            "exact": exact, "cover_h": cover_h, "cover_v": cover_v,
            "stop": _stop(res, node_limit)}


def _stuck(free: np.ndarray, start, heading: int) -> bool:
    """No free neighbour of ``start`` along the axis of ``heading`` (0..3): the cart must
    turn before its first move."""
    r, c = map(int, start)
    steps = ((0, 1), (0, -1)) if heading % 2 == 0 else ((1, 0), (-1, 0))
    return not any(0 <= r + dr < free.shape[0] and 0 <= c + dc < free.shape[1] and free[r + dr, c + dc]
                   for dr, dc in steps)


def _stop(res, node_limit: int) -> str:
    """Why HiGHS stopped: "optimal", "node limit", "time limit" (or its message)."""
    if res.status == 0:
        return "optimal"
    if (getattr(res, "mip_node_count", None) or 0) >= node_limit:
        return "node limit"
    return "time limit" if res.status == 1 else str(res.message)


def postman_bound(free: np.ndarray, start, time_limit_s: float = SAFETY_TIME_S,
                  node_limit: int = NODE_LIMIT) -> int:
    """A Chinese-postman bound on the moves of a path from ``start`` visiting every tile
    it can reach (proof in the module's docs: docs/rmmt_host.md, "Move bound").

    *Nodes*: the start and every tile without exactly two free neighbours; *chains*: the
    runs of two-neighbour tiles between nodes (L tiles, L + 1 steps). A path's moves are
    the steps it takes, counted with repetition; at a chain tile the steps taken on both
    sides have one parity (every tile but the path's ends is entered as often as left).
    Odd: every step of the chain taken, at least L + 1 moves, and the chain makes both
    its nodes' counts odd. Even: the chain's tiles are reached from its ends and left
    the same way, at least 2 L moves (2 (L + 1) if one end is a dead end, which must be
    visited too). Every node but the path's ends has an even count, so the odd chains
    join the start to the end: a T-join. Cheapest: all chains as cheap as they can be,
    then the parity put right along shortest paths (a minimum perfect matching, HiGHS,
    its dual bound if it stops at ``node_limit`` nodes or, a safety stop, ``time_limit_s``
    wall seconds), the end free (a dummy node matched at no cost),
    less one move (the end inside a chain saves one)."""
    reach = _reach(free, start)
    rows, cols = free.shape
    pad = np.pad(reach, 1)
    deg = (pad[:-2, 1:-1].astype(int) + pad[2:, 1:-1] + pad[1:-1, :-2] + pad[1:-1, 2:]) * reach
    if reach.sum() <= 1:
        return 0
    start = tuple(map(int, start))
    node = reach & (deg != 2)
    node[start] = True
    ids = -np.ones(free.shape, dtype=np.int64)
    ids[node] = np.arange(int(node.sum()))
    chains = _chains(reach, node, ids)
    if not chains:                              # a ring without nodes cannot happen: start is one
        return 0
    dead = (deg == 1) & node
    dead[start] = False
    total, odd_count, edges = 0, np.zeros(int(node.sum()), dtype=np.int64), {}
    for a, b, length, ta, tb in chains:
        base = 2 * length + (2 if dead[ta] or dead[tb] else 0)
        delta = (length + 1) - base
        total += base + min(delta, 0)
        if a == b:
            continue
        if delta < 0:
            odd_count[a] += 1
            odd_count[b] += 1
        key = (min(a, b), max(a, b))
        edges[key] = min(edges.get(key, abs(delta)), abs(delta))
    odd = set(np.nonzero(odd_count % 2)[0].tolist()) ^ {int(ids[start])}
    return max(0, total + _matching(sorted(odd), edges, len(odd_count), time_limit_s,
                                    node_limit) - 1)


def _reach(free, start):
    seen = np.zeros_like(free, dtype=bool)
    stack = [tuple(map(int, start))]
    seen[stack[0]] = True
    while stack:
        r, c = stack.pop()
        for dr, dc in ((0, 1), (1, 0), (0, -1), (-1, 0)):
            q = (r + dr, c + dc)
            if 0 <= q[0] < free.shape[0] and 0 <= q[1] < free.shape[1] and free[q] and not seen[q]:
                seen[q] = True
                stack.append(q)
    return seen


def _chains(reach, node, ids):
    """(node a, node b, interior tiles L, tile a, tile b) for every chain, once."""
    rows, cols = reach.shape
    out, used = [], set()
    for r, c in zip(*np.nonzero(node)):
        for dr, dc in ((0, 1), (1, 0), (0, -1), (-1, 0)):
            q = (int(r) + dr, int(c) + dc)
            if not (0 <= q[0] < rows and 0 <= q[1] < cols and reach[q]) or ((int(r), int(c)), q) in used:
                continue
            prev, cur, n = (int(r), int(c)), q, 0
            while not node[cur]:
                n += 1
                nxt = [(cur[0] + a, cur[1] + b) for a, b in ((0, 1), (1, 0), (0, -1), (-1, 0))
                       if 0 <= cur[0] + a < rows and 0 <= cur[1] + b < cols and reach[cur[0] + a, cur[1] + b]
                       and (cur[0] + a, cur[1] + b) != prev]
                prev, cur = cur, nxt[0]
            used.add(((int(r), int(c)), q))
            used.add((cur, prev))
            out.append((int(ids[r, c]), int(ids[cur]), n, (int(r), int(c)), cur))
    return out


def _matching(odd: list, edges: dict, n_nodes: int, time_limit_s: float,
              node_limit: int = NODE_LIMIT) -> int:
    """Least cost of pairing the ``odd`` nodes (and a dummy, free to pair with any) along
    shortest paths over ``edges`` ((a, b) -> weight >= 0); a lower bound if HiGHS stops."""
    if len(odd) <= 1:
        return 0
    from scipy.sparse.csgraph import dijkstra
    a = np.array([k[0] for k in edges]), np.array([k[1] for k in edges])
    w = np.array(list(edges.values()), dtype=float) + 1e-9    # explicit zeros are no edge
    g = sparse.csr_matrix((w, a), shape=(n_nodes, n_nodes))
    d = dijkstra(g, directed=False, indices=odd)[:, odd]
    k = len(odd) + 1                                          # + the dummy (index k - 1)
    pairs = [(i, j) for i in range(k) for j in range(i + 1, k)
             if j == k - 1 or np.isfinite(d[i, j])]
    cost = np.array([0.0 if j == k - 1 else d[i, j] for i, j in pairs])
    rows_ = [v for p in pairs for v in p]
    cols_ = [m for m in range(len(pairs)) for _ in (0, 1)]
    inc = sparse.csr_matrix((np.ones(len(rows_)), (rows_, cols_)), shape=(k, len(pairs)))
    if k % 2:
        return 0                                              # cannot happen: the T-join has even size
    from scipy.optimize import Bounds, LinearConstraint, milp
    res = milp(cost, integrality=np.ones(len(pairs)), bounds=Bounds(0, 1),
               constraints=[LinearConstraint(inc, lb=1.0, ub=1.0)],
               options={"time_limit": time_limit_s, "node_limit": int(node_limit)})
    if res.status == 0:
        return int(round(res.fun))
    dual = getattr(res, "mip_dual_bound", None)
    return max(0, int(math.floor(dual + 1e-6))) if dual is not None else 0
