"""The state tour (host.rmmt.state_tour): the targets toured in (tile, heading) states at
the true driving time, a candidate of coverage.plan."""
from __future__ import annotations

import itertools

import numpy as np
import pytest
from scipy.sparse.csgraph import dijkstra

from host.rmmt import coverage, line_tour, state_tour, walk_search
from host.rmmt.grid import Grid, from_layout
from host.rmmt.rooms import random_room
from mrobot_common import layout as L
from test_rmmt_coverage import check_path, rack_rows
from test_rmmt_coverage_walk import _walk_ok

TC = coverage.TURN_S / coverage.MOVE_S
REPO = __import__("pathlib").Path(__file__).resolve().parents[2]


def _floor_and_legs(seed, rows=5, cols=6, targets=None):
    rng = np.random.default_rng(seed)
    while True:
        free = rng.random((rows, cols)) > 0.25
        start = tuple(int(x) for x in np.argwhere(free)[0])
        free = coverage.reachable(free, start)
        if free.sum() >= 8:
            break
    floor = coverage._Floor(free, TC)
    tg = free.copy() if targets is None else targets(free, rng)
    tg[start] = False
    return free, start, floor, state_tour.Legs(floor, np.argwhere(tg), start, 1)


def _drive(p):
    return p.moves * coverage.MOVE_S + p.turns * coverage.TURN_S


@pytest.mark.parametrize("seed", range(6))
def test_heading_programme_is_the_best_of_every_heading_choice(seed, monkeypatch):
    """For a fixed order the tour's ways programme gives exactly the least cost over all
    4^n headings (legs by a Dijkstra of our own from each physical state, not the Legs'
    matrix; every leg searched, no estimate beyond ``REACH``), and the walk it builds is
    legal, covers the order's tiles and costs that."""
    monkeypatch.setattr(state_tour, "REACH", np.inf)
    free, start, floor, legs = _floor_and_legs(seed)
    rng = np.random.default_rng(100 + seed)
    order = rng.permutation(legs.n)[:6]
    cells = [tuple(map(int, legs.cells[i])) for i in order]
    dist = {}

    def d(a, b):
        if a not in dist:
            dist[a] = dijkstra(floor.g, indices=a)
        return dist[a][b]
    s0 = floor.state(*start, 1)
    best = np.inf
    for hs in itertools.product(range(4), repeat=len(order)):
        at, c = s0, 0.0
        for (r, cc), h in zip(cells, hs):
            nxt = floor.state(r, cc, h)
            c += d(at, nxt)
            at = nxt
        best = min(best, c)
    tour = line_tour.Tour(legs.cost, legs.n)
    ways, cost = tour.best_ways(order)
    assert cost == pytest.approx(best)
    states = state_tour.walk(legs, order, ways)
    tg = np.zeros_like(free)
    for t in cells:
        tg[t] = True
    _walk_ok(free, states, tg)
    assert walk_search.walk_cost(states, TC) == pytest.approx(best)
    # heading 0 everywhere is no better (and on these floors worse: the programme chooses)
    assert tour.length(order, np.zeros(len(order), dtype=np.int64)) > cost + 1e-9


def test_legs_turned_round_are_shortest_paths():
    """Legs from headings 2 and 3 are built from those from 0 and 1 turned by 180 deg:
    every one is a legal path of the cart and as cheap as a Dijkstra from its own start."""
    free, start, floor, legs = _floor_and_legs(3, rows=6, cols=7)
    rng = np.random.default_rng(7)
    for _ in range(60):
        i, j = rng.integers(legs.n, size=2)
        a, b = legs.state(int(i), int(rng.integers(4))), legs.state(int(j), int(rng.integers(4)))
        if a == b:
            continue
        hop = legs.path(a, b)
        states = [floor.unstate(a)] + [floor.unstate(s) for s in hop]
        _walk_ok(free, states, np.zeros_like(free))
        assert states[-1] == floor.unstate(b)
        assert walk_search.walk_cost(states, TC) == pytest.approx(dijkstra(floor.g, indices=a)[b])


ROOMS = {
    "corridors with alcoves #1": lambda: from_layout(random_room("corridors with alcoves", 1)),
    "U-shaped pods #2": lambda: from_layout(random_room("U-shaped pods", 2)),
    "scattered columns #2": lambda: from_layout(random_room("scattered columns", 2)),
    "rows along y #1": lambda: from_layout(random_room("rows along y", 1)),
    "lab": lambda: from_layout(L.load(REPO / "layouts" / "lab.layout")),
}


def _line_plan(g, **kw):
    """The planner's plan without the state tour and the walk search (its lines and tours:
    what the planner starts the state tour from)."""
    return coverage.plan(g, with_bounds=False, walk_windows=0, state_tours=False, **kw)


def _toured(g, seed, tg, no_turn=None):
    floor = coverage._Floor(g.free, TC, no_turn)
    legs = coverage._state_legs(floor, tg, g.start, coverage.heading_index(g.heading_deg))
    w = state_tour.improved(legs, [(r, c, k) for (r, c), k in zip(seed.tiles, seed.headings)])
    return [] if w is None else [w]


@pytest.mark.parametrize("name", list(ROOMS))
def test_state_tour_walks_are_legal_and_complete(name):
    """From the line planner's plan, every walk the state tour returns is legal and visits
    every target; on the rooms with columns, alcoves and pods the quickest of them drives
    less than the plan it started from."""
    g = ROOMS[name]()
    tg = g.free & coverage.reachable(g.free, g.start)
    k0 = coverage.heading_index(g.heading_deg)
    seed = _line_plan(g)
    walks = _toured(g, seed, tg)
    assert walks
    for w in walks:
        assert w[0] == (*g.start, k0)
        _walk_ok(g.free, w, tg)
        check_path(g, coverage._plan_from_states(w, tg), tg)
    if name != "lab" and name != "rows along y #1":
        assert min(_drive(coverage._plan_from_states(w, tg)) for w in walks) < _drive(seed) - 1


def test_plan_with_the_state_tour_beats_the_line_planner_and_is_reproducible():
    """Corridors with alcoves #1 (193 tiles): the plan with the state tour drives less than
    the line planner's (with its walk search); the same plan twice; legal and complete."""
    g = ROOMS["corridors with alcoves #1"]()
    p = coverage.plan(g)
    check_path(g, p)
    assert "state tour" in p.variant
    assert coverage.plan(g).commands == p.commands
    q = coverage.plan(g, state_tours=False)
    assert "state tour" not in q.variant
    assert _drive(p) < _drive(q) - 5.0, (p.moves, p.turns, q.moves, q.turns)


def test_the_heading_programme_is_what_gains(monkeypatch):
    """With every target's heading fixed to 0 (the programme replaced by "heading 0") the
    state tour no longer beats the line plan it starts from; with it, it does (scattered
    columns #2: 1766 s against 1826 s; heading 0: 2017 s)."""
    g = ROOMS["scattered columns #2"]()
    seed = _line_plan(g)
    real = min(_drive(coverage._plan_from_states(w, g.free)) for w in _toured(g, seed, g.free))

    def heading_zero(self, order):
        w = np.zeros(len(order), dtype=np.int64)
        return w, self.length(order, w)
    monkeypatch.setattr(line_tour.Tour, "best_ways", heading_zero)
    zero = min(_drive(coverage._plan_from_states(w, g.free)) for w in _toured(g, seed, g.free))
    assert real < _drive(seed) - 30.0 < zero - 30.0, (real, _drive(seed), zero)


def test_no_turn_tiles_are_never_turned_on_in_state_tours():
    """A block of no-turn tiles in a room of scattered columns: the state tour's walks
    (and the chosen plan) never turn there, and cover every reachable target."""
    g = ROOMS["scattered columns #2"]()
    mask = np.zeros(g.free.shape, bool)
    mask[8:12, 5:13] = True
    k0 = coverage.heading_index(g.heading_deg)
    tg = g.free & coverage.reachable_states(g.free, g.start, k0, mask)
    seed = _line_plan(g, no_turn=mask)
    plans = [coverage._plan_from_states(w, tg) for w in _toured(g, seed, tg, mask)]
    plans.append(coverage.plan(g, with_bounds=False, no_turn=mask))
    assert len(plans) >= 2
    for p in plans:
        check_path(g, p, tg)
        assert not any(mask[p.tiles[i]] for i, c in enumerate(p.commands) if c in "lr")


def test_rack_rows_keep_their_plans_legal_with_the_state_tour():
    g = rack_rows(rows=12, cols=14)
    p = coverage.plan(g)
    check_path(g, p)
