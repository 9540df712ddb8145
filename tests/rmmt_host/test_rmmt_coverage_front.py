"""The exact moves-turns search of bench.coverage_front against an exhaustive search over
every command sequence (bench.coverage_exact.optimum), and the paths it returns replayed
command by command on the floor."""
from __future__ import annotations

import numpy as np
import pytest

from bench import coverage_exact, coverage_front as F
from host.rmmt import coverage
from host.rmmt.grid import from_layout
from host.rmmt.rooms import KINDS, random_room
from mrobot_common import layout as L

STEPS = ((0, 1), (-1, 0), (0, -1), (1, 0))      # heading 0: +column, 1: -row, ...


def _crops():
    out = []
    for kind in KINDS:
        free = from_layout(random_room(kind, 0)).free
        out += [(kind, part, first) for part, first in
                coverage_exact.crops(free, count=2, tiles=(9, 12), seed=1)]
    return out


CROPS = _crops()


def replay(free, start, k0, cmds):
    """(moves, turns, every free tile visited) of a command string, every move checked."""
    (r, c), k = start, k0
    seen, moves, turns = {(r, c)}, 0, 0
    for ch in cmds:
        if ch in "lr":
            k, turns = (k + (1 if ch == "l" else 3)) % 4, turns + 1
            continue
        s = 1 if ch == "f" else -1
        r, c = r + s * STEPS[k][0], c + s * STEPS[k][1]
        assert 0 <= r < free.shape[0] and 0 <= c < free.shape[1] and free[r, c], (ch, r, c)
        seen.add((r, c))
        moves += 1
    return moves, turns, len(seen) == int(free.sum())


def test_the_crops_cover_every_kind():
    assert {k for k, _, _ in CROPS} == set(KINDS) and len(CROPS) >= 2 * len(KINDS) - 2


@pytest.mark.parametrize("weights", [(1.0, 0.0), (0.0, 1.0), (coverage.MOVE_S, coverage.TURN_S),
                                     (1.0, 10.0), (10.0, 1.0)])
def test_the_front_gives_every_weighted_optimum_of_the_exhaustive_search(weights):
    """min over the front of a x moves + b x turns is the exhaustive optimum for each
    weight: a front point too high or too low (a pruning that cuts a path, a group
    missing) changes some of them."""
    a, b = weights
    for kind, free, start in CROPS:
        fr = F.front(free, start, 0, range(0, 14), 3 * int(free.sum()))
        assert all(proven for _, proven in fr.values())
        got = min(a * m + b * t for t, (m, _) in fr.items() if m is not None)
        assert got == pytest.approx(coverage_exact.optimum(free, start, 0, a, b)), (kind, fr)


def test_least_drive_is_the_exhaustive_optimum():
    for kind, free, start in CROPS:
        d, m, t, proven, _ = F.least_drive(free, start, 0, coverage.MOVE_S, coverage.TURN_S, 1e9)
        assert proven
        assert d == pytest.approx(coverage_exact.optimum(free, start, 0, coverage.MOVE_S,
                                                         coverage.TURN_S)), kind
        assert d == pytest.approx(m * coverage.MOVE_S + t * coverage.TURN_S)


def test_a_path_found_replays_on_the_floor_within_its_limits():
    for kind, free, start in CROPS:
        floor = F.GroupFloor(free)
        fr = F.front(free, start, 0, range(0, 14), 3 * int(free.sum()))
        for t, (m, _) in fr.items():
            if m is None:
                continue
            ok, groups, _ = F.feasible(floor, start, 0, m, t)
            assert ok
            moves, turns, covered = replay(free, start, 0, F.commands(floor, start, 0, groups))
            assert covered and moves <= m and turns <= t, (kind, t, m, moves, turns)
            ok, _, _ = F.feasible(floor, start, 0, m - 1, t)
            assert ok is False, (kind, t, m)


def test_the_node_limit_answers_unknown_not_no():
    lab = from_layout(L.load("layouts/lab.layout"))
    floor = F.GroupFloor(lab.free)
    ok, groups, nodes = F.feasible(floor, lab.start, 0, 57, 10, node_limit=500)
    assert ok is None and groups is None and nodes == 501


def test_the_lab_has_no_path_in_the_goal_box_and_its_plan_drives_least():
    """The lab's bounds are its optima (55 moves, 8 turns), but no covering path has at
    most 57 moves (1.05 x 55) and 10 turns (1.3 x 8): the two goals cannot both be met
    there. The planner's plan (61 moves, 8 turns, 279.3 s) is the least drive of any."""
    lab = from_layout(L.load("layouts/lab.layout"))
    p = coverage.plan(lab)
    assert (p.bounds["moves"], p.bounds["turns"]) == (55, 8)
    floor = F.GroupFloor(lab.free)
    ok, _, _ = F.feasible(floor, lab.start, 0, 57, 10)
    assert ok is False
    ok, groups, _ = F.feasible(floor, lab.start, 0, 58, 10)     # one move more: there is one
    assert ok and replay(lab.free, lab.start, 0, F.commands(floor, lab.start, 0, groups)) == (58, 10, True)
    drive = p.moves * coverage.MOVE_S + p.turns * coverage.TURN_S
    d, m, t, proven, _ = F.least_drive(lab.free, lab.start, 0, coverage.MOVE_S, coverage.TURN_S,
                                       drive + 1e-3)
    assert proven and d == pytest.approx(drive) and (m, t) == (61, 8)


def test_group_tables_hold_two_reversals():
    """A group that covers both sides of its start and ends in the middle needs two
    reversals; with one only the tile set of such a path is missing."""
    free = np.zeros((1, 5), bool)
    free[0, :] = True
    floor = F.GroupFloor(free)
    full = (1 << 5) - 1
    ends = {(e, m) for e, m, mask in floor.groups(floor.ix[(0, 1)], 0) if mask == full}
    assert (floor.ix[(0, 2)], 1 + 4 + 2) in ends            # 1 -> 0 -> 4 -> 2
