"""A Held-Karp (1-tree, Lagrangian) lower bound on the moves of a covering walk.

The walk starts on a fixed tile ``s`` and must visit every target tile; it may end
anywhere and may cross free tiles that are not targets. Order the targets by the
move at which the walk first reaches them: between two consecutive first visits it
makes at least the shortest-path distance ``d`` of the free grid (breadth-first, one
move per step), so its moves are at least the cost of a Hamiltonian path from ``s``
over the targets in the metric ``d``; a walk along the shortest paths of the best
such path attains it. So the fewest moves ARE the shortest Hamiltonian path.

A path with a free end becomes a tour with a dummy node ``z``: the tour ``z, s, ...,
e, z`` with ``d(z, s) = d(z, e) = 0``, the edge ``z-s`` forced. Any node penalties
``pi`` (``pi_z = 0``) change every tour's cost by exactly ``2 sum pi`` (each node has
two tour edges), and a tour less its two ``z`` edges is a spanning tree of the other
nodes, so

    L(pi) = MST over the nodes with costs d(i, j) + pi_i + pi_j
            + pi_s + min_{j != s} pi_j                  (the two z edges: z-s forced)
            - 2 sum pi

is at most the cost of every tour, for every ``pi``: a lower bound, whichever ``pi``
the ascent reaches. The subgradient of ``L`` at ``pi`` is ``deg_i - 2`` (the node
degrees of that 1-tree); the ascent steps ``pi += t (deg - 2)`` with the Polyak /
Held-Wolfe-Crowder step ``t = lam (U - L) / |deg - 2|^2``, ``U`` an upper bound (the
nearest-neighbour path in ``d``, or a given walk), ``lam`` from 2 halved after
:data:`PATIENCE` steps without a gain, the ascent over below :data:`LAM_MIN`. The
best ``L`` seen is the bound; moves are integers, so ``ceil(L - EPS)`` is one too. A
1-tree with every degree 2 is a tour: then ``L`` is the optimum and the ascent stops. Effort is a count of iterations
(:data:`ITERATIONS`), not a time: the figure is the same on any load.

Its maximum over ``pi`` is the subtour LP's value: it sees distances and degrees, not
parity, so on 1-wide corridor networks the postman term of :mod:`host.rmmt.bounds`
can be higher (the benchmark takes the larger). Used by the benchmark only
(``bench/bench_coverage.py``); the planner does not compute it.
"""
from __future__ import annotations

import math

import numpy as np
from scipy import sparse
from scipy.sparse.csgraph import shortest_path

#: subgradient steps of the ascent (a count of work)
ITERATIONS = 300
#: steps without a better bound before the step factor is halved
PATIENCE = 10
#: the ascent stops once the step factor is below this (a count too: PATIENCE steps a halving)
LAM_MIN = 1e-3
#: the rounding margin: float sums of integer costs and float penalties
EPS = 1e-6


def distances(free: np.ndarray, targets: np.ndarray, start) -> np.ndarray:
    """Shortest-path moves over the free 4-neighbour grid between the nodes: the start
    (node 0) and every target other than the start, in row-major order. Raises
    ``ValueError`` if a target cannot be reached from the start."""
    free = np.asarray(free, bool)
    idx = np.arange(free.size).reshape(free.shape)
    hr, hc = np.nonzero(free[:, :-1] & free[:, 1:])           # (r, c) - (r, c + 1)
    vr, vc = np.nonzero(free[:-1, :] & free[1:, :])           # (r, c) - (r + 1, c)
    a = np.r_[idx[hr, hc], idx[vr, vc]]
    b = np.r_[idx[hr, hc + 1], idx[vr + 1, vc]]
    g = sparse.csr_matrix((np.ones(len(a)), (a, b)), shape=(free.size, free.size))
    sr, sc = map(int, start)
    tg = np.asarray(targets, bool) & free
    tg[sr, sc] = False
    nodes = np.r_[idx[sr, sc], idx[tg]]
    d = shortest_path(g, directed=False, unweighted=True, indices=nodes)[:, nodes]
    if not np.isfinite(d).all():
        raise ValueError("a target tile cannot be reached from the start")
    return d


def nearest_path(d: np.ndarray) -> float:
    """The cost of the nearest-neighbour Hamiltonian path from node 0 (an upper bound)."""
    n = len(d)
    left = np.ones(n, bool)
    left[0] = False
    cur, cost = 0, 0.0
    for _ in range(n - 1):
        row = np.where(left, d[cur], np.inf)
        nxt = int(np.argmin(row))
        cost += row[nxt]
        left[nxt] = False
        cur = nxt
    return cost


def one_tree(d: np.ndarray, pi: np.ndarray) -> tuple[float, np.ndarray]:
    """``L(pi)`` (module docstring) and the node degrees of its 1-tree (dense Prim)."""
    n = len(d)
    deg = np.zeros(n, dtype=np.int64)
    cost = 0.0
    if n > 1:
        key = d[0] + pi + pi[0]
        parent = np.zeros(n, dtype=np.int64)
        done = np.zeros(n, bool)
        done[0] = True
        key[0] = np.inf
        for _ in range(n - 1):
            u = int(np.argmin(key))
            cost += key[u]
            deg[u] += 1
            deg[parent[u]] += 1
            done[u] = True
            key[u] = np.inf
            cu = d[u] + pi + pi[u]
            better = (cu < key) & ~done
            key[better] = cu[better]
            parent[better] = u
        j = 1 + int(np.argmin(pi[1:]))
        cost += pi[0] + pi[j]                        # z-s (forced) and z-j, d = 0
        deg[0] += 1
        deg[j] += 1
    return cost - 2.0 * float(pi.sum()), deg


def move_bound(free: np.ndarray, targets: np.ndarray, start, iterations: int = ITERATIONS,
               upper: float | None = None) -> dict:
    """The Held-Karp bound on the moves of a walk from ``start`` visiting every target.
    ``upper``: the moves of a known covering walk (sharpens the step; default the
    nearest-neighbour path). Returns ``moves`` (the integer bound), ``value`` (the best
    ``L``), ``iterations`` done, ``upper`` used and ``optimal`` (the 1-tree was a
    path, or the bound met ``upper``)."""
    d = distances(free, targets, start)
    n = len(d)
    if n <= 1:
        return {"moves": 0, "value": 0.0, "iterations": 0, "upper": 0.0, "optimal": True}
    ub = nearest_path(d)
    ub = min(ub, float(upper)) if upper is not None else ub
    pi = np.zeros(n)
    best, lam, since, k, optimal = -np.inf, 2.0, 0, 0, False
    for k in range(1, iterations + 1):
        val, deg = one_tree(d, pi)
        if val > best + EPS:
            best, since = val, 0
        else:
            since += 1
            if since >= PATIENCE:
                lam, since = lam / 2.0, 0
        g = (deg - 2).astype(float)
        norm = float(g @ g)
        if norm == 0.0 or math.ceil(best - EPS) >= ub:
            optimal = True
            break
        if lam < LAM_MIN:
            break
        pi += lam * max(ub - val, 1.0) / norm * g
    return {"moves": int(math.ceil(best - EPS)), "value": float(best), "iterations": k,
            "upper": ub, "optimal": optimal}
