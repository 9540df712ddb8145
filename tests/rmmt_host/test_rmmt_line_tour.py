"""The line tour of the coverage planner (host.rmmt.line_tour) against exhaustive
search on small cost matrices, and the planner that uses it on every generated room
kind: legal, complete plans, each tile acquired once."""
import itertools

import numpy as np
import pytest

from host.rmmt import coverage, line_tour
from host.rmmt.grid import from_layout
from host.rmmt.rooms import KINDS, random_room
from mrobot_common import layout as L
from test_rmmt_coverage import REPO, check_path


def random_tour(seed, n):
    rng = np.random.default_rng(seed)
    cost = rng.integers(0, 20, size=(4 * n + 1, 4 * n)).astype(float)
    return line_tour.Tour(cost, n)


def exhaustive(tour, orders):
    """The shortest (order, ways) by enumeration."""
    best = (np.inf, None, None)
    for o in orders:
        for w in itertools.product(range(4), repeat=len(o)):
            length = tour.length(np.array(o), np.array(w))
            if length < best[0]:
                best = (length, o, w)
    return best


@pytest.mark.parametrize("seed", range(6))
def test_best_ways_are_the_exhaustive_optimum_for_the_order(seed):
    tour = random_tour(seed, 4)
    order = np.random.default_rng(seed).permutation(4)
    ways, length = tour.best_ways(order)
    assert length == tour.length(order, ways)
    assert length == exhaustive(tour, [order])[0]


@pytest.mark.parametrize("seed", range(6))
def test_local_search_never_lengthens_and_never_beats_the_optimum(seed):
    n = 5
    tour = random_tour(100 + seed, n)
    start = np.arange(n)
    _, start_len = tour.best_ways(start)
    order, ways, length = tour.improve(start)
    assert sorted(order.tolist()) == list(range(n))
    assert length == pytest.approx(tour.length(order, ways))
    assert length <= start_len
    opt = exhaustive(tour, itertools.permutations(range(n)))[0]
    assert length >= opt
    # the moves have something to do on these matrices: the start is not already optimal
    assert start_len > opt or seed % 2


def test_reversing_a_stretch_keeps_the_headings_and_swaps_the_ends():
    tour = random_tour(7, 3)
    # way 2d + h: entry end d, heading h; its flip enters where it used to leave
    for w in range(4):
        f = (w + 2) % 4
        assert tour.entry[1, f] == tour.exit[1, w] and tour.exit[1, f] == tour.entry[1, w]
        assert w % 2 == f % 2


@pytest.mark.parametrize("kind", list(KINDS))
def test_plans_on_every_room_kind_are_legal_and_complete(kind):
    for seed in (5,):                                         # the benchmark has 0-2
        g = from_layout(random_room(kind, seed))
        p = coverage.plan(g)
        check_path(g, p, g.free & coverage.reachable(g.free, g.start))
        r = p.report()
        assert r["moves"] >= r["move_bound"] and r["turns"] >= r["turn_bound"]


def test_southbury_plan_drives_less_than_the_greedy_chains_with_fewer_turns():
    g = from_layout(L.load(REPO / "layouts" / "southbury.layout"))
    p = coverage.plan(g)
    check_path(g, p)
    floor = coverage._Floor(g.free, coverage.TURN_S / coverage.MOVE_S)
    greedy = []
    for axes in ("h", "v", "hv"):
        states, left, _ = coverage._chain(floor, g.free, coverage._lines(g.free, g.free, axes),
                                          g.start, 1)
        assert not left.any()
        q = coverage._plan_from_states(states, g.free)
        greedy.append(q.moves * coverage.MOVE_S + q.turns * coverage.TURN_S)
    drive = p.moves * coverage.MOVE_S + p.turns * coverage.TURN_S
    assert drive < min(greedy), (drive, greedy)
    assert p.turns <= 45                                      # the earlier planner: 53


def test_turn_weights_give_the_quickest_plan_and_it_stays_legal():
    """A scattered-columns room where a dearer turn in the tour's costs finds a quicker
    plan (at the true times): the weighted plan is legal, complete, never slower than
    the plan at the true turn cost alone, and here quicker (the tours alone, without the
    walk search); with the walk search both are at least as quick, and the weighted one
    no slower."""
    g = from_layout(random_room("scattered columns", 1))
    drive = {}
    for weights in ((1.0,), coverage.TURN_WEIGHTS):
        for windows in (0, None):
            p = coverage.plan(g, turn_weights=weights, walk_windows=windows)
            check_path(g, p, g.free & coverage.reachable(g.free, g.start))
            drive[weights, windows] = p.moves * coverage.MOVE_S + p.turns * coverage.TURN_S
    w = coverage.TURN_WEIGHTS
    assert drive[w, 0] < drive[(1.0,), 0], drive
    assert drive[w, None] <= drive[w, 0] and drive[(1.0,), None] <= drive[(1.0,), 0], drive
    assert drive[w, None] <= drive[(1.0,), None], drive
