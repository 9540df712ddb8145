"""The coverage planner and its bounds against exact optima on small floors cut out of
every kind of generated room (and the shipped layouts): no bound above the optimum, no
plan below it, every plan legal and within 5 % of the least driving time.

The optima come from an exhaustive search over (visited tiles, tile, heading)
(``bench.coverage_exact``), checked here first against the breadth-first search of
``test_rmmt_coverage.brute_force_from`` (a second, separate implementation)."""
import numpy as np
import pytest

from bench import coverage_exact
from host.rmmt import coverage
from host.rmmt.grid import Grid, from_layout
from host.rmmt.rooms import KINDS, rack_room, random_room
from mrobot_common import layout as L
from test_rmmt_coverage import REPO, _random_floor, brute_force_from, check_path


def _rooms():
    out = [("rack rows", from_layout(rack_room(end_aisle=4))),
           ("rack rows, cross-aisle gap", from_layout(rack_room(gap_at=12)))]
    out += [(kind, from_layout(random_room(kind, 0))) for kind in KINDS]
    out += [(n, from_layout(L.load(REPO / "layouts" / f"{n}.layout"))) for n in ("lab", "southbury")]
    return out


CROPS = [(name, i, free, start) for name, g in _rooms()
         for i, (free, start) in enumerate(coverage_exact.crops(g.free, tiles=(9, 12), count=2, seed=7))]


def test_every_room_gives_crops():
    names = {name for name, *_ in CROPS}
    assert len(names) == len(KINDS) + 4 and len(CROPS) >= 2 * len(names) - 2


@pytest.mark.parametrize("seed", range(6))
def test_exhaustive_search_agrees_with_the_breadth_first_search(seed):
    rng = np.random.default_rng(100 + seed)
    free, start = _random_floor(rng, int(rng.integers(2, 5)), int(rng.integers(3, 5)), 0.75)
    k0 = int(rng.integers(4))
    o = coverage_exact.optima(free, start, k0, coverage.MOVE_S, coverage.TURN_S)
    assert (o["moves"], o["turns"]) == brute_force_from(free, start, k0)
    # the least drive lies between the two optima's own figures and any path's
    assert o["moves"] * coverage.MOVE_S + o["turns"] * coverage.TURN_S <= o["drive_s"] + 1e-9


@pytest.mark.parametrize("name, i, free, start", CROPS, ids=[f"{n}-{i}" for n, i, *_ in CROPS])
def test_bounds_and_plans_against_the_exact_optima_on_crops(name, i, free, start):
    g = Grid(free, start, 0.0)
    p = coverage.plan(g)
    check_path(g, p)
    r = p.report()
    o = coverage_exact.optima(free, start, 0, coverage.MOVE_S, coverage.TURN_S)
    assert r["move_bound"] <= o["moves"] <= r["moves"]
    assert r["turn_bound"] <= o["turns"] <= r["turns"]
    drive = p.moves * coverage.MOVE_S + p.turns * coverage.TURN_S
    assert o["drive_s"] - 1e-6 <= drive <= 1.05 * o["drive_s"], (r, o)
