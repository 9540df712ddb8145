"""The Held-Karp move bound (host.rmmt.hk_bound) against exact optima: never above the
fewest moves of any covering walk on seeded small floors (obstacles, dead ends, some
free tiles not targets, the start inside or outside the targets), equal to it where it
must be, and above the older bounds (host.rmmt.bounds) where those are weak."""
from functools import lru_cache

import numpy as np
import pytest

from bench import coverage_exact
from host.rmmt import bounds, coverage, hk_bound, walk_upper_bound
from pictures import picture


def _floor(seed: int):
    """A seeded floor of 3-5 x 3-6 tiles, its component of a random start, about 80 % of
    its tiles targets (the start among them or not), at most 14 targets."""
    rng = np.random.default_rng(seed)
    while True:
        free = rng.random((int(rng.integers(3, 6)), int(rng.integers(3, 7)))) < 0.7
        if free.sum() < 3:
            continue
        cells = np.argwhere(free)
        start = tuple(map(int, cells[rng.integers(len(cells))]))
        free &= coverage.reachable(free, start)
        targets = free & (rng.random(free.shape) < 0.8)
        if 2 <= targets.sum() <= 14:
            return free, targets, start


def test_breadth_first_optimum_agrees_with_the_exhaustive_search():
    """The oracle of the tests below, against the other exact search (every tile a target)."""
    for seed in range(6):
        free, _, start = _floor(500 + seed)
        if free.sum() > 14:
            continue
        assert coverage_exact.fewest_moves(free, free, start) == round(
            coverage_exact.optimum(free, start, 0, 1.0, 0.0))


SEEDS = range(60)


@lru_cache(maxsize=None)
def _solved(seed: int):
    """(optimum, Held-Karp result, old bound) of floor ``seed``."""
    free, targets, start = _floor(seed)
    return (coverage_exact.fewest_moves(free, targets, start), hk_bound.move_bound(free, targets, start),
            bounds.move_bound(targets, free, start))


@pytest.mark.parametrize("seed", SEEDS)
def test_bound_never_exceeds_the_optimum(seed):
    opt, r, _ = _solved(seed)
    assert r["moves"] <= opt
    assert r["value"] <= opt + 1e-6
    assert r["upper"] >= opt                      # the nearest-neighbour walk is a walk


def test_bound_is_close_on_the_seeded_floors():
    """Summed over the floors, within 1 % of the optima (and well above the old bounds)."""
    opt = hk = old = 0
    for seed in SEEDS:
        o, r, b = _solved(seed)
        opt, hk, old = opt + o, hk + r["moves"], old + b
    assert opt >= hk >= 0.99 * opt
    assert hk > old


@pytest.mark.parametrize("n", [2, 5, 17])
def test_a_corridor_from_one_end_is_n_minus_1(n):
    g = picture("S" + "." * (n - 1))
    r = hk_bound.move_bound(g.free, g.free, g.start)
    assert r["moves"] == n - 1 and r["optimal"]


def test_a_corridor_from_inside_goes_back_the_shorter_way():
    """From the third of 10 tiles: 2 moves to the near end, 2 back, 7 to the far end."""
    g = picture("..S.......")
    r = hk_bound.move_bound(g.free, g.free, g.start)
    assert r["moves"] == coverage_exact.fewest_moves(g.free, g.free, g.start) == 2 * 2 + 7


def test_a_start_outside_the_targets_counts_the_way_to_them():
    g = picture("S....")
    targets = np.zeros_like(g.free)
    targets[0, 3:] = True                         # the last two tiles only
    assert hk_bound.move_bound(g.free, targets, g.start)["moves"] == 4


def test_above_the_old_bounds_where_targets_leave_free_tiles_out():
    """Two rows joined by one tile, the targets right of the start on the top row and the
    whole bottom row: the walk goes right, comes back and crosses (10 moves); the old
    bounds count tiles, colours and dead ends, not distances (6)."""
    g = picture(".S..\n"
                "#.##\n"
                "....")
    targets = np.zeros_like(g.free)
    targets[0, 2:] = True
    targets[2, :] = True
    opt = coverage_exact.fewest_moves(g.free, targets, g.start)
    old = bounds.move_bound(targets, g.free, g.start)
    hk = hk_bound.move_bound(g.free, targets, g.start)["moves"]
    assert old < hk <= opt
    assert hk == opt == 10


def test_unreachable_target_is_an_error():
    g = picture("S.#.")
    assert g.free[0, 3]
    with pytest.raises(ValueError, match="cannot be reached"):
        hk_bound.move_bound(g.free, g.free, g.start)


def test_the_walk_search_upper_bound_brackets_the_optimum():
    """walk_upper_bound: a walk's moves, so never below the optimum; on these small floors
    it finds the optimum on most."""
    hits = 0
    for seed in range(30):
        free, targets, start = _floor(seed)
        opt, r, _ = _solved(seed)
        up = walk_upper_bound.move_upper_bound(free, targets, start)
        assert r["moves"] <= opt <= up
        hits += up == opt
    assert hits >= 25


def test_the_walk_search_finds_the_corridor_walk():
    g = picture("..S.......")
    assert walk_upper_bound.move_upper_bound(g.free, g.free, g.start) == 11
