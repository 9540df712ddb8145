"""Coverage planner and its bounds on layouts: legal complete paths, bounds checked
against brute-force optima on small floors, the shipped rooms, replanning around
tiles found blocked."""
import heapq
import json
from pathlib import Path

import numpy as np
import pytest

from host.rmmt import bounds, cli, coverage
from host.rmmt.grid import STEPS, Grid, from_layout
from host.rmmt.rooms import rack_room
from mrobot_common import layout as L
from pictures import picture as from_text

REPO = Path(__file__).resolve().parents[2]


def rack_rows(**kw):
    return from_layout(rack_room(**kw))


def check_path(grid: Grid, p: coverage.Plan, targets=None):
    tg = grid.free if targets is None else targets
    assert p.tiles[0] == tuple(grid.start)
    k = p.headings[0]
    for i, cmd in enumerate(p.commands):
        (r0, c0), (r1, c1) = p.tiles[i], p.tiles[i + 1]
        k1 = p.headings[i + 1]
        assert grid.free[r1, c1]
        if cmd in "lr":
            assert (r0, c0) == (r1, c1) and k1 == (k + (1 if cmd == "l" else 3)) % 4
        else:
            d = STEPS[k] if cmd == "f" else tuple(-x for x in STEPS[k])
            assert (r1 - r0, c1 - c0) == d and k1 == k
        k = k1
    seen = {t for t in p.tiles}
    assert all(tuple(t) in seen for t in np.argwhere(tg))
    assert p.moves == sum(c in "fb" for c in p.commands)
    assert p.turns == sum(c in "lr" for c in p.commands)
    acquired = [t for t, a in zip(p.tiles, p.acquire) if a]
    assert len(acquired) == len(set(acquired)) == int(tg.sum())


def brute_force(free):
    """Fewest moves and fewest axis changes of any path from any tile covering all."""
    cells = [tuple(x) for x in np.argwhere(free)]
    ix = {c: i for i, c in enumerate(cells)}
    full = (1 << len(cells)) - 1
    nb = {c: [(c[0] + dr, c[1] + dc, 0 if dr == 0 else 1) for dr, dc in STEPS
              if (c[0] + dr, c[1] + dc) in ix] for c in cells}
    best_moves = best_turns = None
    # moves: BFS over (tile, visited)
    frontier = {(c, 1 << ix[c]) for c in cells}
    seen = set(frontier)
    m = 0
    while best_moves is None:
        if any(v == full for _, v in frontier):
            best_moves = m
            break
        nxt = set()
        for c, v in frontier:
            for r, cc, _ in nb[c]:
                s = ((r, cc), v | 1 << ix[(r, cc)])
                if s not in seen:
                    seen.add(s)
                    nxt.add(s)
        frontier, m = nxt, m + 1
    # turns: Dijkstra over (tile, axis, visited), one per axis change
    pq = [(0, c, -1, 1 << ix[c]) for c in cells]
    dist = {}
    while pq:
        d, c, ax, v = heapq.heappop(pq)
        if v == full:
            best_turns = d
            break
        if dist.get((c, ax, v), 1e9) <= d and (c, ax, v) in dist:
            continue
        dist[(c, ax, v)] = d
        for r, cc, a in nb[c]:
            heapq.heappush(pq, (d + (ax != -1 and a != ax), (r, cc), a, v | 1 << ix[(r, cc)]))
    return best_moves, best_turns


SMALL = ["S..\n...\n...", "S.#.\n....\n.#..", ".#.\nS..\n.#.", "S....\n.#.#.\n.....",
         "..#\nS..\n#..\n...", "S.\n..\n.#\n..", ".S.\n#.#\n..."]


@pytest.mark.parametrize("pic", SMALL)
def test_bounds_never_exceed_the_brute_force_optimum_and_plans_never_beat_it(pic):
    g = from_text(pic)
    moves_opt, turns_opt = brute_force(g.free)
    tb = bounds.turn_bound(g.free, g.free)
    mb = bounds.move_bound(g.free)
    assert mb <= moves_opt and tb["turns"] <= turns_opt
    p = coverage.plan(g)
    check_path(g, p)
    assert p.moves >= moves_opt
    axes = [p.tiles[i][0] != p.tiles[i + 1][0] for i, c in enumerate(p.commands) if c in "fb"]
    axis_changes = sum(a != b for a, b in zip(axes, axes[1:]))
    assert p.turns >= axis_changes >= turns_opt


def test_bounds_on_shapes_with_known_answers():
    # a rectangle: N - 1 moves, 2 min(rows, cols) - 2 turns (boustrophedon is optimal)
    for rows, cols in [(3, 7), (6, 4), (1, 5), (5, 5)]:
        free = np.ones((rows, cols), bool)
        assert bounds.move_bound(free) == rows * cols - 1
        assert bounds.turn_bound(free, free)["turns"] == 2 * min(rows, cols) - 2
    # a plus sign: 1 centre tile, 4 arm tiles of the other colour: 2 * 4 - 2 = 6 moves
    plus = from_text("#S#\n...\n#.#")
    assert bounds.move_bound(plus.free) == 6 == brute_force(plus.free)[0]
    assert bounds.turn_bound(plus.free, plus.free)["turns"] == 1


def test_rack_rows_meet_the_goals_and_every_tile_is_visited():
    for kw in [{}, {"end_aisle": 3}, {"end_aisle": 4}, {"rack_depth": 2}]:
        g = rack_rows(**kw)
        p = coverage.plan(g)
        check_path(g, p)
        r = p.report()
        assert r["move_ratio"] <= 1.05 and r["turn_ratio"] <= 1.3, (kw, r)
        assert r["turn_bound_exact"]


def test_unreachable_tiles_are_reported_not_planned():
    g = from_text("S..#..\n...#..\n...#..")
    p = coverage.plan(g)
    assert sorted(p.unreachable) == [(r, c) for r in range(3) for c in (4, 5)]
    reach = coverage.reachable(g.free, g.start)
    check_path(g, p, reach)


def test_heading_must_be_a_right_angle():
    with pytest.raises(ValueError):
        Grid(np.ones((2, 2), bool), (0, 0), 45.0)
    with pytest.raises(ValueError):
        Grid(np.array([[0, 1]], bool), (0, 0))


def test_scan_replans_around_discovered_obstacles_and_reports_what_it_skipped():
    # the tile (2, 5) is the only way into the pocket on the right
    pic = ("S....#...\n"
           ".....#...\n"
           "........#\n"
           ".....#...\n"
           ".....####")
    g = from_text(pic)
    pocket = {(r, c) for r in range(4) for c in range(6, 9) if g.free[r, c]}
    rep = coverage.scan(g, [(2, 5), (1, 1)])
    assert set(rep.discovered) <= {(2, 5), (1, 1)} and rep.replans == len(rep.discovered)
    expected = {tuple(t) for t in np.argwhere(g.free)} - pocket - {(2, 5), (1, 1)}
    assert set(rep.visited) == expected
    assert len(rep.visited) == len(set(rep.visited))
    if (2, 5) in rep.discovered:
        assert set(rep.skipped) == pocket
    # on the true floor (obstacles known in advance) the same tiles are covered
    truth = g.blocked_copy([(2, 5), (1, 1)])
    p = coverage.plan(truth)
    assert set(p.unreachable) == pocket


def test_scan_without_surprises_follows_the_plan():
    g = rack_rows(rows=10, cols=12)
    rep = coverage.scan(g, [])
    p = coverage.plan(g)
    assert rep.replans == 0 and rep.skipped == []
    assert (rep.moves, rep.turns) == (p.moves, p.turns)
    assert len(rep.visited) == int(g.free.sum())


def _check_layout_plan(lay: L.Layout, plan: dict):
    """A plan JSON against its layout: every move onto free floor, headings consistent,
    every free tile acquired exactly once, the daemon's words in order."""
    steps = plan["steps"]
    dirs = {0: (1, 0), 90: (0, 1), 180: (-1, 0), 270: (0, -1)}
    assert tuple(steps[0]["tile"]) == lay.start[:2] and steps[0]["heading_deg"] == lay.start[2]
    for a, b in zip(steps, steps[1:]):
        (x0, y0), (x1, y1) = a["tile"], b["tile"]
        assert lay.is_free(x1, y1), b
        assert b["tile_id"] == L.tile_name(x1, y1)
        if b["command"] in ("l", "r"):
            assert (x0, y0) == (x1, y1)
            assert (b["heading_deg"] - a["heading_deg"]) % 360 == (90 if b["command"] == "l" else 270)
            assert b["daemon"] == ("turn-left" if b["command"] == "l" else "turn-right")
        else:
            dx, dy = dirs[a["heading_deg"]]
            k = 1 if b["command"] == "f" else -1
            assert (x1 - x0, y1 - y0) == (k * dx, k * dy) and a["heading_deg"] == b["heading_deg"]
            word = {"f": "forward", "b": "backward"}[b["command"]]
            assert b["daemon"] == (word if b["acquire"] else f"move-{word}")
    acquired = [tuple(s["tile"]) for s in steps if s["acquire"]]
    assert len(acquired) == len(set(acquired)) == len(lay.free_tiles())
    assert set(acquired) == set(lay.free_tiles())
    assert plan["commands"] == [s["daemon"] for s in steps if s["daemon"]]


@pytest.mark.parametrize("name", ["lab", "southbury"])
def test_plan_cli_on_the_shipped_layouts(tmp_path, name, capsys):
    path = REPO / "layouts" / f"{name}.layout"
    out = tmp_path / "plan.json"
    assert cli.main(["plan", str(path), "--json", str(out)]) == 0
    plan = json.loads(out.read_text())
    lay = L.load(path)
    _check_layout_plan(lay, plan)
    assert plan["layout"] == name and plan["free_tiles"] == len(lay.free_tiles())
    g = from_layout(lay)
    assert plan["move_bound"] == bounds.move_bound(g.free, g.free, g.start) >= \
        bounds.move_bound(lay.free_array())
    assert plan["moves"] >= plan["move_bound"] and plan["turns"] >= plan["turn_bound"]
    assert plan["unreachable"] == []
    assert f"{len(lay.free_tiles())} tiles" in capsys.readouterr().out


def test_plan_from_another_start_and_bad_starts(tmp_path, capsys):
    path = REPO / "layouts" / "lab.layout"
    out = tmp_path / "p.json"
    assert cli.main(["plan", str(path), "--json", str(out), "--start", "J7,180"]) == 0
    plan = json.loads(out.read_text())
    assert plan["start"] == {"tile": [9, 6], "tile_id": "J7", "heading_deg": 180}
    assert cli.main(["plan", str(path), "--json", str(out), "--start", "D5,0"]) == 2   # a rack
    assert "not free floor" in capsys.readouterr().err


def test_no_turn_tiles_are_never_turned_on():
    g = rack_rows(rows=10, cols=12)
    mask = np.zeros(g.free.shape, bool)
    mask[0:3, 0:6] = True
    mask[g.start] = False
    p = coverage.plan(g, no_turn=mask)
    check_path(g, p)
    for i, c in enumerate(p.commands):
        if c in "lr":
            assert not mask[p.tiles[i]], (i, p.tiles[i])
    # a corridor whose only way on is a turn on a forbidden tile: the rest is unreachable
    g2 = from_text("S..\n##.\n##.")
    m2 = np.zeros(g2.free.shape, bool)
    m2[0, 2] = True
    p2 = coverage.plan(g2, no_turn=m2)
    assert sorted(p2.unreachable) == [(1, 2), (2, 2)]


def brute_force_from(free, start, k0):
    """Fewest moves and fewest turn commands (l/r; driving backward needs none) of any
    path from ``start`` facing ``k0`` that visits every free tile."""
    cells = [tuple(x) for x in np.argwhere(free)]
    ix = {c: i for i, c in enumerate(cells)}
    full = (1 << len(cells)) - 1
    start = tuple(start)
    frontier, seen, moves = {(start, 1 << ix[start])}, set(), 0
    while not any(v == full for _, v in frontier):
        seen |= frontier
        frontier = {((r, c), v | 1 << ix[(r, c)]) for (t, v) in frontier for dr, dc in STEPS
                    for r, c in [(t[0] + dr, t[1] + dc)] if (r, c) in ix} - seen
        moves += 1
    pq, done = [(0, start, k0, 1 << ix[start])], set()
    while pq:
        d, t, k, v = heapq.heappop(pq)
        if v == full:
            return moves, d
        if (t, k, v) in done:
            continue
        done.add((t, k, v))
        for k1 in ((k + 1) % 4, (k + 3) % 4):
            heapq.heappush(pq, (d + 1, t, k1, v))
        for sgn in (1, -1):
            q = (t[0] + sgn * STEPS[k][0], t[1] + sgn * STEPS[k][1])
            if q in ix:
                heapq.heappush(pq, (d, q, k, v | 1 << ix[q]))
    raise AssertionError("no covering path")


def _random_floor(rng, rows, cols, fill):
    while True:
        free = rng.random((rows, cols)) < fill
        if free.sum() < 3 or free.sum() > 11:
            continue
        start = tuple(np.argwhere(free)[rng.integers(free.sum())])
        if coverage.reachable(free, start).sum() == free.sum():
            return free, start


@pytest.mark.parametrize("seed", range(24))
def test_tightened_bounds_never_exceed_the_optimum_from_the_start_and_heading(seed):
    """Dead ends and the start heading in the bounds, against brute-force optima of
    random small floors (many with dead ends) from their start tile and heading."""
    rng = np.random.default_rng(seed)
    free, start = _random_floor(rng, int(rng.integers(2, 5)), int(rng.integers(3, 5)), 0.75)
    k0 = int(rng.integers(4))
    moves_opt, turns_opt = brute_force_from(free, start, k0)
    assert bounds.move_bound(free, free, start) <= moves_opt
    assert bounds.turn_bound(free, free, start_heading=k0)["turns"] <= turns_opt
    assert bounds.turn_bound(free, free, start_heading=k0, start=start)["turns"] <= turns_opt
    g = Grid(free, start, 90.0 * k0)
    p = coverage.plan(g)
    check_path(g, p)
    assert p.moves >= moves_opt and p.turns >= turns_opt


def test_dead_ends_and_start_heading_tighten_the_bounds():
    # a corridor with five one-tile alcoves: each but the last is left through its only
    # neighbour, one move more each (the checkerboard alone gives 10)
    g = from_text("#.##.##\nS......\n##.##.#")
    assert bounds.move_bound(g.free) == 10
    assert bounds.move_bound(g.free, g.free, g.start) == 11 - 1 + 4 == \
        brute_force_from(g.free, g.start, 0)[0]
    # a vertical corridor entered facing +x needs a turn; facing +y none
    v = from_text("...\n.#.\nS#.")
    assert bounds.turn_bound(v.free, v.free, start_heading=0)["turns"] >= \
        bounds.turn_bound(v.free, v.free)["turns"]
    col = np.ones((4, 1), bool)
    assert bounds.turn_bound(col, col, start_heading=0)["turns"] == 1 == \
        brute_force_from(col, (3, 0), 0)[1]
    assert bounds.turn_bound(col, col, start_heading=1)["turns"] == 0


def test_a_start_without_a_move_along_its_heading_tightens_the_turn_bound():
    # a 2-wide corridor with a stub above (the start, facing +x: no move along x) and one
    # below, a piece of "corridors with alcoves": the first group is vertical, after a
    # turn, and each of the two rows follows a vertical group: 4 turns, the optimum
    g = from_text("##S###\n......\n......\n##.###\n##.###")
    without = bounds.turn_bound(g.free, g.free, start_heading=0)["turns"]
    tb = bounds.turn_bound(g.free, g.free, start_heading=0, start=g.start)["turns"]
    assert (without, tb) == (2, 4) and tb == brute_force_from(g.free, g.start, 0)[1]
    # facing +y the cart can move at once: no change
    assert bounds.turn_bound(g.free, g.free, start_heading=1, start=g.start)["turns"] == \
        bounds.turn_bound(g.free, g.free, start_heading=1)["turns"]
    assert coverage.plan(Grid(g.free, g.start, 0.0)).report()["turn_bound"] == 4


def test_postman_bound_on_corridor_ladders_is_the_optimum():
    # a ladder of 1-wide corridors: its three rungs end at junctions of three corridors,
    # so a covering path must walk some corridor twice (13 moves, N - 1 = 12)
    g = from_text("S....\n.#.#.\n.....")
    assert bounds.postman_bound(g.free, g.start) == 13 == brute_force_from(g.free, g.start, 0)[0]
    assert bounds.move_bound(g.free, g.free, g.start) == 13
    # a corridor with the start in the middle: both dead ends, one of them left again
    line = from_text("..S..")
    assert bounds.postman_bound(line.free, line.start) <= brute_force_from(line.free, line.start, 0)[0] == 6


@pytest.mark.parametrize("seed", range(40))
def test_postman_bound_never_exceeds_the_optimum_on_random_floors(seed):
    rng = np.random.default_rng(1000 + seed)
    free, start = _random_floor(rng, int(rng.integers(3, 6)), int(rng.integers(3, 6)), 0.6)
    moves_opt, _ = brute_force_from(free, start, int(rng.integers(4)))
    assert bounds.postman_bound(free, start) <= moves_opt
    assert bounds.move_bound(free, free, start) <= moves_opt


def test_start_colour_sharpens_the_move_bound():
    # from the centre of a plus the path alternates centre, arm, centre, ...: the four
    # arms (the other colour) need 7 moves; the colour-blind term says 2 * 4 - 2 = 6
    g = from_text("#.#\n.S.\n#.#")
    assert 2 * 4 - 2 == 6 == bounds.colour_bound(g.free)
    assert bounds.colour_bound(g.free, g.start) == 7 == brute_force_from(g.free, g.start, 0)[0]
    assert bounds.move_bound(g.free, g.free, g.start) == 7
    # the start not a target: its tile holds none of them
    line = from_text("S..")
    tg = line.free.copy()
    tg[line.start] = False
    assert bounds.colour_bound(tg, line.start) == 2 == bounds.move_bound(tg, line.free, line.start)


@pytest.mark.parametrize("seed", range(30))
def test_colour_bound_never_exceeds_the_optimum_from_the_start(seed):
    rng = np.random.default_rng(5000 + seed)
    free, start = _random_floor(rng, int(rng.integers(2, 5)), int(rng.integers(3, 5)), 0.8)
    moves_opt, _ = brute_force_from(free, start, 0)
    assert bounds.colour_bound(free, start) <= moves_opt
    assert bounds.colour_bound(free) <= bounds.colour_bound(free, start)


def test_turn_bound_stops_at_a_node_count_not_at_the_clock():
    from host.rmmt.rooms import random_room
    g = from_layout(random_room("scattered columns", 0))
    full = bounds.turn_bound(g.free, g.free, start_heading=0)
    assert full["stop"] == "optimal" and full["exact"]
    # no node allowed: HiGHS stops before the root's branch and bound, with its proven
    # dual bound, the same figure every time, whatever the load
    cut = [bounds.turn_bound(g.free, g.free, start_heading=0, node_limit=0) for _ in range(2)]
    assert cut[0]["stop"] == "node limit" and not cut[0]["exact"]
    assert cut[0]["turns"] == cut[1]["turns"] < full["turns"]
    assert cut[0]["cover_h"] == cut[1]["cover_h"] and cut[0]["cover_v"] == cut[1]["cover_v"]
    p = coverage.plan(g)
    assert p.report()["turn_bound_stop"] == "optimal" and p.bounds["turns"] == full["turns"]


def test_half_turns_on_a_tile_become_driving_the_other_way_round():
    # f, then l, l (a half turn), then f back: the same tiles driven backward, no turn
    free = np.ones((1, 3), bool)
    states = [(0, 0, 0), (0, 1, 0), (0, 1, 1), (0, 1, 2), (0, 0, 2), (0, 0, 3)]
    p = coverage._plan_from_states(states, free)
    assert p.commands == ["f", "b"] and p.turns == 0          # the last turn: not needed
    assert p.tiles == [(0, 0), (0, 1), (0, 0)] and p.headings == [0, 0, 0]
    # a net quarter turn stays one turn; after a half turn the turns keep their sense
    grid = Grid(np.ones((2, 2), bool), (0, 0), 0.0)
    states = [(0, 0, 0), (0, 0, 1), (0, 0, 2), (0, 0, 3), (1, 0, 3), (1, 0, 0), (1, 1, 0),
              (1, 1, 1), (1, 1, 2), (1, 0, 2), (1, 0, 1), (0, 0, 1)]
    tg = grid.free.copy()
    tg[0, 1] = False
    p = coverage._plan_from_states(states, tg)
    assert p.commands == ["r", "f", "l", "f", "b", "r", "b"] and p.turns == 3
    check_path(grid, p, tg)
