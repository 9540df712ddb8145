"""The walk search (host.rmmt.walk_search): windows of a coverage walk re-solved exactly
over runs, kept only where they drive less."""
from __future__ import annotations

import heapq
import itertools

import numpy as np
import pytest
from scipy.sparse.csgraph import dijkstra

from host.rmmt import coverage, walk_search
from host.rmmt.grid import Grid, from_layout
from host.rmmt.rooms import KINDS, random_room
from test_rmmt_coverage import check_path

TC = coverage.TURN_S / coverage.MOVE_S


def _legs(floor, s_from, runs):
    ends = sorted({floor.state(int(r), int(c), k) for cells, _ in runs
                   for r, c in (cells[0], cells[-1]) for k in range(4)} - {s_from})
    src = [s_from] + ends
    d, p = dijkstra(floor.g, indices=src, return_predecessors=True)
    return {s: n for n, s in enumerate(src)}, d, p


def _by_enumeration(floor, s_from, s_to, runs):
    """Every order of the runs and every way of each, legs by Dijkstra: the least cost."""
    dist = {}

    def d(a, b):
        if a not in dist:
            dist[a] = dijkstra(floor.g, indices=a)
        return dist[a][b]
    best = np.inf
    ways = [walk_search._ways(floor, cells, ax) for cells, ax in runs]
    for order in itertools.permutations(range(len(runs))):
        for choice in itertools.product(range(4), repeat=len(runs)):
            at, c = s_from, 0.0
            for i, w in zip(order, choice):
                e, x, s = ways[i][w]
                c += d(at, e) + s
                at = x
            best = min(best, c + d(at, s_to))
    return best


def _walk_ok(free, states, targets):
    """Legal steps (one tile along +-heading, or a 90 deg turn in place), every target on it."""
    for (r0, c0, k0), (r1, c1, k1) in zip(states[:-1], states[1:]):
        assert free[r1, c1]
        if (r0, c0) == (r1, c1):
            assert (k1 - k0) % 4 in (1, 3)
        else:
            assert k0 == k1 and abs(r1 - r0) + abs(c1 - c0) == 1
            assert (r1 - r0, c1 - c0) in ((0, 1), (0, -1), (1, 0), (-1, 0))
            dr, dc = ((0, 1), (-1, 0), (0, -1), (1, 0))[k0]
            assert (r1 - r0, c1 - c0) in ((dr, dc), (-dr, -dc))
    seen = {s[:2] for s in states}
    assert all(tuple(t) in seen for t in np.argwhere(targets))


@pytest.mark.parametrize("seed", range(6))
def test_window_solution_is_the_best_order_and_ways_of_its_runs(seed):
    """The Held-Karp programme gives exactly the least cost over every order and way of
    the runs (found by enumeration), and the sub-walk it returns costs that and is legal."""
    rng = np.random.default_rng(seed)
    free = rng.random((6, 7)) > 0.2
    free = coverage.reachable(free, tuple(np.argwhere(free)[0]))
    floor = coverage._Floor(free, TC)
    band = np.zeros_like(free)
    if seed % 2:
        band[2:4, :] = True                     # two rows: runs along them
    else:
        band[:, 2:4] = True                     # two columns
    own = {tuple(map(int, t)) for t in np.argwhere(free & band)}
    rest = [tuple(map(int, t)) for t in np.argwhere(free & ~band)]
    a, b = rest[0], rest[-1]
    runs = walk_search._runs(own, "h" if seed % 2 else "v", None)
    assert 1 <= len(runs) <= walk_search.MAX_RUNS and any(len(c) > 1 for c, _ in runs)
    s_from, s_to = floor.state(*a, seed % 4), floor.state(*b, (seed + 1) % 4)
    cost, sub = walk_search.solve_window(floor, s_from, s_to, runs, _legs(floor, s_from, runs))
    assert cost == pytest.approx(_by_enumeration(floor, s_from, s_to, runs))
    assert sub[0] == floor.unstate(s_from) and sub[-1] == floor.unstate(s_to)
    assert walk_search.walk_cost(sub, TC) == pytest.approx(cost)
    target = np.zeros_like(free)
    for t in own:
        target[t] = True
    _walk_ok(free, sub, target)


def test_a_detour_is_cut_out():
    """A walk along a corridor that goes back and forth: the search drives it straight."""
    free = np.ones((1, 9), bool)
    cols = list(range(0, 6)) + list(range(4, 1, -1)) + list(range(3, 9))
    states = [(0, c, 0) for c in cols]
    assert walk_search.walk_cost(states, TC) == 14
    out = walk_search.improve(coverage._Floor(free, TC), states, free, TC)
    assert out[0] == states[0] and walk_search.walk_cost(out, TC) == 8
    _walk_ok(free, out, free)


def test_needless_turns_are_cut_out_and_the_end_state_is_kept():
    """A 3 x 5 floor swept row by row with an extra turn round trip at a corner: the
    search removes it; the walk's last state is unchanged (a window's ends are fixed)."""
    free = np.ones((3, 5), bool)
    states = [(0, c, 0) for c in range(5)] + [(0, 4, 1), (0, 4, 2), (0, 4, 3), (1, 4, 3)]
    states += [(1, 4, 2)] + [(1, c, 2) for c in range(3, -1, -1)] + [(1, 0, 3), (2, 0, 3), (2, 0, 0)]
    states += [(2, c, 0) for c in range(1, 5)]
    before = walk_search.walk_cost(states, TC)
    out = walk_search.improve(coverage._Floor(free, TC), states, free, TC)
    assert walk_search.walk_cost(out, TC) < before
    assert out[-1] == states[-1] and out[0] == states[0]
    _walk_ok(free, out, free)


@pytest.mark.parametrize("kind", list(KINDS)[:4])
def test_walk_search_never_drives_more_keeps_plans_legal_and_is_deterministic(kind):
    g = from_layout(random_room(kind, 0))
    tg = g.free & coverage.reachable(g.free, g.start)
    p0 = coverage.plan(g, tg, with_bounds=False, turn_weights=(1.0,), walk_windows=0)
    p1 = coverage.plan(g, tg, with_bounds=False, turn_weights=(1.0,))
    p2 = coverage.plan(g, tg, with_bounds=False, turn_weights=(1.0,))
    check_path(g, p1, tg)
    assert p1.commands == p2.commands
    d0 = p0.moves * coverage.MOVE_S + p0.turns * coverage.TURN_S
    d1 = p1.moves * coverage.MOVE_S + p1.turns * coverage.TURN_S
    assert d1 <= d0


def test_walk_search_gains_on_a_room_and_keeps_no_turn_tiles():
    """On U-shaped pods #2 the search drives less than the tours alone; with no-turn
    tiles it never turns on them."""
    g = from_layout(random_room("U-shaped pods", 2))
    p0 = coverage.plan(g, turn_weights=(1.0,), walk_windows=0)
    p1 = coverage.plan(g, turn_weights=(1.0,))
    assert p1.moves * 3.3 + p1.turns * 9.75 < p0.moves * 3.3 + p0.turns * 9.75
    assert "walk search" in p1.variant
    mask = np.zeros(g.free.shape, bool)
    mask[:, : g.free.shape[1] // 2] = True
    mask[g.start] = False
    p = coverage.plan(Grid(g.free, g.start, g.heading_deg), no_turn=mask, turn_weights=(1.0,))
    tg = g.free & coverage.reachable_states(g.free, g.start, 0, mask)
    check_path(g, p, tg)
    for i, c in enumerate(p.commands):
        if c in "lr":
            assert not mask[p.tiles[i]], (i, p.tiles[i])


def test_near_ties_go_to_the_plan_nearer_the_ratio_goals():
    """Of two plans within 0.5 % of the quickest time, the one nearer both goals wins; a
    plan 1 % slower does not."""
    mk = lambda m, t: coverage.Plan([], [], [], [], m, t)
    fast, near = mk(100, 20), mk(103, 19)                      # 525.0 s, 525.15 s
    assert coverage._drive(near) <= coverage._drive(fast) * 1.005
    assert coverage._choose([fast, near], 100, 15) is near
    assert coverage._choose([fast, near], None, 15) is fast
    far = mk(112, 17)                                         # 535.35 s
    assert coverage._drive(far) > coverage._drive(fast) * 1.005
    assert coverage._choose([fast, far], 100, 15) is fast
