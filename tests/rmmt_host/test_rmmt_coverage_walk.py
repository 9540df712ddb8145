"""The walk search (host.rmmt.walk_search): windows of a coverage walk re-solved exactly
over runs, kept only where they drive less."""
from __future__ import annotations

import heapq
import itertools

import numpy as np
import pytest
from scipy.sparse.csgraph import dijkstra

from host.rmmt import coverage, walk_improve, walk_reorder, walk_search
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


def _leftover_walk():
    """3 x 12 floor; targets rows 0 and 2 and one leftover L = (1, 10), row 1 otherwise
    a free lane. The walk sweeps row 0 east, drives down past L at (1, 11), sweeps row 2
    west, then goes back along row 1 for L: a detour of 11 moves and 2 turns."""
    free = np.ones((3, 12), bool)
    targets = free.copy()
    targets[1] = False
    targets[1, 10] = True
    states = [(0, c, 0) for c in range(12)] + [(0, 11, 3), (1, 11, 3), (2, 11, 3), (2, 11, 2)]
    states += [(2, c, 2) for c in range(10, -1, -1)] + [(2, 0, 1), (1, 0, 1), (1, 0, 0)]
    states += [(1, c, 0) for c in range(1, 11)]
    _walk_ok(free, states, targets)
    return free, targets, states


def test_a_leftover_fetched_in_a_detour_is_swept_where_the_walk_passes_it():
    """The sweep re-order moves the leftover's one-tile sweep between the two rows, where
    the walk drives past it: the detour goes; the windows alone (fixed ends) cannot."""
    free, targets, states = _leftover_walk()
    floor = coverage._Floor(free, TC)
    before = walk_search.walk_cost(states, TC)
    assert before == 35 + 4 * TC
    windows_only = walk_search.improve(floor, states, targets, TC)
    out = walk_reorder.reorder(floor, states, targets, TC)
    assert walk_search.walk_cost(windows_only, TC) > before - 5      # the detour stays
    assert walk_search.walk_cost(out, TC) == pytest.approx(26 + 2 * TC)  # rows, L on the way down
    assert out[0] == states[0]
    _walk_ok(free, out, targets)
    assert out == walk_reorder.reorder(floor, states, targets, TC)   # deterministic
    seen = [s[:2] for s in out]
    assert seen.index((1, 10)) < seen.index((2, 5))                  # swept on the way past


def test_sweeps_in_a_bad_order_are_reordered():
    """A corridor from its middle: east part, back west for the west part, back east for
    the rest (39 moves); re-ordered: east to the end, then west (28, the optimum)."""
    free = np.ones((1, 20), bool)
    cols = list(range(10, 16)) + list(range(14, -1, -1)) + list(range(1, 20))
    states = [(0, c, 0) for c in cols]
    assert walk_search.walk_cost(states, TC) == 39
    out = walk_reorder.reorder(coverage._Floor(free, TC), states, free, TC)
    assert walk_search.walk_cost(out, TC) == 28
    assert walk_search.walk_cost(walk_search.improve(coverage._Floor(free, TC), states, free, TC), TC) > 28
    _walk_ok(free, out, free)


def test_the_reorder_never_turns_on_no_turn_tiles():
    """The leftover walk with turning barred on the lane's east end (1, 11) and on L: the
    re-ordered walk drives less and turns on neither (its sweeps keep their turns, the
    drives are found in the graph without those turns)."""
    free, targets, states = _leftover_walk()
    mask = np.zeros_like(free)
    mask[1, 10:] = True
    floor = coverage._Floor(free, TC, mask)
    out = walk_reorder.reorder(floor, states, targets, TC)
    assert walk_search.walk_cost(out, TC) < walk_search.walk_cost(states, TC)
    _walk_ok(free, out, targets)
    for a, b in zip(out[:-1], out[1:]):
        if a[:2] == b[:2]:
            assert not mask[a[:2]], a


def test_wide_windows_gain_on_u_pods():
    """U-shaped pods #0: the 40-state windows where the walk is furthest above its bound
    (a pod's pocket swept and left in one window) drive less than the first two passes;
    the walk stays legal and complete; the same twice."""
    g = from_layout(random_room("U-shaped pods", 0))
    tg = g.free & coverage.reachable(g.free, g.start)
    p = coverage.plan(g, tg, with_bounds=False, turn_weights=(1.0,), walk_windows=0)
    floor = coverage._Floor(g.free, TC)
    states = [(r, c, k) for (r, c), k in zip(p.tiles, p.headings)]
    two = walk_improve.improve(floor, states, tg, TC, passes=("windows", "reorder"))
    three = walk_improve.improve(floor, states, tg, TC)
    assert walk_search.walk_cost(three, TC) < walk_search.walk_cost(two, TC) - 1
    _walk_ok(g.free, three, tg)
    assert three == walk_improve.improve(floor, states, tg, TC)
