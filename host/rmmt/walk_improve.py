"""The coverage walk improved in passes, each scored by the scan's driving time and kept
only where it gains (:mod:`host.rmmt.walk_search`, :mod:`host.rmmt.walk_reorder`):

1. windows of ``walk_search.WINDOW`` states re-solved exactly along the walk;
2. the walk's sweeps re-ordered as a tour at the exact drives between them;
3. the ``WIDE_PER_TILE`` x targets windows of ``WIDE`` states furthest above their lower
   bound (by more than ``WIDE_WASTE`` moves' time) re-solved: a dead-end pocket entered,
   swept and left within one window;
4. the sweeps re-ordered again (the wide windows change where sweeps start and end).

A pass's walk is kept only if it drives less than the best so far, judged after the
planner's cut of needless turns (``cut``).

Every pass is a count of work (windows, tour moves), not a clock: the walk is the same
on any load, and never drives more than the input.
"""
from __future__ import annotations

from . import walk_reorder, walk_search

#: the passes run, in order (the benchmark compares ("windows",), the search before the
#: others, with them)
PASSES = ("windows", "reorder", "wide", "reorder")
WIDE = 40                  # states in a window of the third pass
WIDE_PER_TILE = 0.05       # its windows per target tile, at most
WIDE_WASTE = 8.0           # its windows: only those this far above their lower bound (moves)


def improve(floor, states, targets, turn_cost: float, windows: int | None = None,
            passes: tuple | None = None, cut=None):
    """The walk after the passes (default :data:`PASSES`); ``windows``: the first pass's
    windows (default ``walk_search.WINDOWS_PER_TILE`` x targets), the third's scaled
    with it. ``cut``: what the plan makes of a walk (the planner's cut of needless
    turns): a pass's walk is kept, and cut, only if it drives less after the cut."""
    n = int(targets.sum())
    if windows is None:
        windows = max(1, int(walk_search.WINDOWS_PER_TILE * n))
    cut = cut or list
    best = cut(states)
    cost = walk_search.walk_cost(best, turn_cost)
    ran = set()                                 # passes run on ``best`` as it is
    for name in PASSES if passes is None else passes:
        if name in ran:
            continue                            # the same walk again: the same result
        ran.add(name)
        if name == "windows":
            states = walk_search.improve(floor, best, targets, turn_cost, windows)
        elif name == "reorder":
            states = walk_reorder.reorder(floor, best, targets, turn_cost)
        elif name == "wide":
            wide = max(1, round(windows * WIDE_PER_TILE / walk_search.WINDOWS_PER_TILE))
            states = walk_search.improve_ranked(floor, best, targets, turn_cost, wide, WIDE,
                                                WIDE_WASTE)
        else:
            raise ValueError(f"unknown walk pass {name!r}")
        states = cut(states)
        c = walk_search.walk_cost(states, turn_cost)
        if c < cost - walk_search.EPS:
            best, cost, ran = states, c, {name}
    return best
