"""Reservation of tiles in time among several scanners.

:class:`Reservations` is the online table the fleet executor keeps: every scanner holds
the footprint of where it stands and of the commands it has sent and not seen done
(:mod:`host.rmmt.footprint`); a scanner may send a command only when its footprint
conflicts with nothing another holds. Held tiles are released when the command is
done, so the rule is safe whatever the scanners' real speeds.

:func:`schedule` applies the same rule to the plans on the estimated command times
(``MOVE_S`` a tile, ``TURN_S`` a turn, settle + trigger an acquisition): the result is
a time window per command and per tile for each scanner, with the waits it inserted
where the plans would conflict. :func:`conflicts` checks any schedule pairwise: two
windows of different scanners that overlap in time must not have conflicting
footprints.
"""
from __future__ import annotations

import bisect
from dataclasses import dataclass, field

import numpy as np

from . import coverage
from .footprint import Footprints, conflict, dilate
from .grid import HEADINGS_DEG, STEPS, Grid


class Reservations:
    def __init__(self):
        self.held: dict[int, frozenset] = {}
        self.parked: dict[int, frozenset] = {}      # scanners that no longer move (dead)

    def hold(self, cart: int, tiles):
        self.held[cart] = frozenset(tiles)

    def park(self, cart: int, tiles):
        """``cart`` will not move again (its daemon is dead): its tiles stay held for good,
        with the same margin (where it really stopped is known only to a tile or so)."""
        self.held.pop(cart, None)
        self.parked[cart] = frozenset(tiles)

    def blocker(self, cart: int, tiles) -> int | None:
        """The first other scanner whose held or parked tiles ``tiles`` conflict with."""
        for other, h in self.held.items():
            if other != cart and conflict(tiles, h):
                return other
        for other, h in self.parked.items():
            if other != cart and conflict(tiles, h):
                return other
        return None


@dataclass
class Window:
    cart: int
    t0: float
    t1: float
    tiles: frozenset
    kind: str                  # "cmd", "wait" (standing, waiting for another) or "park"
    word: str = ""


@dataclass
class Schedule:
    windows: list = field(default_factory=list)
    finish_s: list = field(default_factory=list)      # per cart
    wait_s: list = field(default_factory=list)        # per cart, waiting for others
    makespan_s: float = 0.0
    detours: int = 0

    def tile_windows(self) -> dict:
        """(row, col) -> [(cart, t0, t1)]: when each scanner covers each tile."""
        out: dict = {}
        for w in self.windows:
            for t in w.tiles:
                out.setdefault(t, []).append((w.cart, w.t0, w.t1))
        return out


class ScheduleError(Exception):
    pass


def plan_steps(p: coverage.Plan) -> list[tuple]:
    """(rc0, k0, rc1, k1, command, acquire) per executed command of a plan (the start
    tile's acquisition is a command without motion)."""
    out = []
    if p.acquire and p.acquire[0]:
        out.append((p.tiles[0], p.headings[0], p.tiles[0], p.headings[0], None, True))
    for i, cmd in enumerate(p.commands):
        out.append((p.tiles[i], p.headings[i], p.tiles[i + 1], p.headings[i + 1], cmd,
                    bool(p.acquire[i + 1])))
    return out


def step_s(cmd, acquire: bool, dwell_s: float) -> float:
    base = 0.0 if cmd is None else coverage.TURN_S if cmd in "lr" else coverage.MOVE_S
    return base + (dwell_s if acquire else 0.0)


DETOUR_MARGIN = 1        # tiles kept from another scanner's in a detour (the gate keeps the rest)


def detour_avoid(tiles, margin: int = DETOUR_MARGIN) -> set:
    """The tiles a scanner giving way plans around: ``tiles`` grown by ``margin``."""
    out = set(tiles)
    for _ in range(margin):
        out = dilate(out)
    return out


RETREAT_DEPTH = 40       # commands a scanner giving way may drive


def retreat(free: np.ndarray, pose, fp: Footprints, other_holds, other_needs) -> list | None:
    """The fewest commands (no acquisition) from ``pose`` = ((row, col), k) to a pose whose
    footprint leaves ``other_needs`` (the other scanner's next command) free, every command
    clear of ``other_holds`` (what it holds now): a scanner giving way. None: no such way.
    The tiles the cart stands on at ``pose`` do not count against a command (the fleet's
    gate does the same): two carts that start too close can still move apart."""
    from collections import deque
    rows, cols = free.shape
    here = fp.standing(*pose)
    prev = {pose: None}
    q = deque([(pose, 0)])
    while q:
        (rc, k), d = q.popleft()
        if (rc, k) != pose and not conflict(fp.standing(rc, k), other_needs):
            out, s = [], (rc, k)
            while prev[s] is not None:
                p, cmd = prev[s]
                out.append((p[0], p[1], s[0], s[1], cmd, False))
                s = p
            return out[::-1]
        if d >= RETREAT_DEPTH:
            continue
        for rc1, k1, cmd in _neighbours(rc, k):
            if not (0 <= rc1[0] < rows and 0 <= rc1[1] < cols and free[rc1]) or (rc1, k1) in prev:
                continue
            if conflict(fp.command(rc, k, rc1, k1) - here, other_holds):
                continue
            prev[(rc1, k1)] = ((rc, k), cmd)
            q.append(((rc1, k1), d + 1))
    return None


def _neighbours(rc, k):
    dr, dc = STEPS[k]
    return [((rc[0] + dr, rc[1] + dc), k, "f"), ((rc[0] - dr, rc[1] - dc), k, "b"),
            (rc, (k + 1) % 4, "l"), (rc, (k + 3) % 4, "r")]


def cover_clear(free: np.ndarray, pose, fp: Footprints, targets, allowed) -> tuple[list, set]:
    """Steps acquiring ``targets`` (tiles) from ``pose`` = ((row, col), k), every command's
    footprint passing ``allowed(tiles)``: nearest target first, over (tile, heading) states
    (so the robot's side of the footprint counts, unlike the tile planner's). Entering a
    target tile by a move acquires it. Returns the steps and the targets it cannot reach."""
    from collections import deque
    rows, cols = free.shape
    todo, out, cur = set(targets), [], pose
    while todo:
        prev, q, goal = {cur: None}, deque([cur]), None
        while q and goal is None:
            rc, k = q.popleft()
            for rc1, k1, cmd in _neighbours(rc, k):
                if (rc1, k1) in prev or not (0 <= rc1[0] < rows and 0 <= rc1[1] < cols
                                             and free[rc1]):
                    continue
                if not allowed(fp.command(rc, k, rc1, k1)):
                    continue
                prev[(rc1, k1)] = ((rc, k), cmd)
                if cmd in "fb" and rc1 in todo:
                    goal = (rc1, k1)
                    break
                q.append((rc1, k1))
        if goal is None:
            break
        path, s = [], goal
        while prev[s] is not None:
            p, cmd = prev[s]
            path.append((p[0], p[1], s[0], s[1], cmd))
            s = p
        for rc0, k0, rc1, k1, cmd in reversed(path):
            acq = cmd in "fb" and rc1 in todo
            if acq:
                todo.discard(rc1)
            out.append((rc0, k0, rc1, k1, cmd, acq))
        cur = goal
    return out, todo


class _Cart:
    """One scanner in :func:`schedule`: its steps, where it stands, what it still acquires."""

    def __init__(self, c, p: coverage.Plan, fp):
        self.c, self.fp = c, fp
        self.steps = plan_steps(p)
        self.i, self.busy, self.since = 0, None, 0.0
        self.pose = (p.tiles[0], p.headings[0])
        self.todo = {s[2] for s in self.steps if s[5]}        # tiles still to acquire
        self.deferred = False

    def next_tiles(self):
        rc0, k0, rc1, k1, _, _ = self.steps[self.i]
        return self.fp.command(rc0, k0, rc1, k1)

    def replan(self, free, avoid=()):
        """Steps from where it stands over what it still acquires, around ``avoid``."""
        f = free.copy()
        for r, c in avoid:
            if 0 <= r < f.shape[0] and 0 <= c < f.shape[1] and (r, c) != self.pose[0]:
                f[r, c] = False
        tg = np.zeros_like(f)
        for rc in self.todo:
            tg[rc] = f[rc]
        p = coverage.plan(Grid(f, self.pose[0], HEADINGS_DEG[self.pose[1]]), tg, with_bounds=False)
        self.steps, self.i = plan_steps(p), 0
        self.deferred = bool(avoid) and len({s[2] for s in self.steps if s[5]}) < len(self.todo)


def schedule(plans: list, settle_s: float, trigger_s: float, fp: Footprints | None = None,
             free: np.ndarray | None = None, max_detours: int = 200) -> Schedule:
    """Run the plans (one per scanner, priority in list order) under the reservation rule
    on the estimated times; a scanner whose next command conflicts waits where it stands.
    When all that can move wait for each other (or for one that has finished), the highest
    waiting one plans around the tiles of the one it waits for (``free``: the floor), as
    the fleet does; what that holds back is planned when the rest is done."""
    fp = fp or Footprints()
    dwell = settle_s + trigger_s
    carts = [_Cart(c, p, fp) for c, p in enumerate(plans)]
    res, out = Reservations(), Schedule(finish_s=[0.0] * len(carts), wait_s=[0.0] * len(carts))
    for a in carts:
        res.hold(a.c, fp.standing(*a.pose))
    t, detours, standstills = 0.0, 0, set()
    while True:
        for a in carts:                                   # start what may start, in priority order
            if a.busy is None and a.i == len(a.steps) and a.deferred:
                a.replan(free)                            # what a detour held back
            if a.busy is None and a.i < len(a.steps) and res.blocker(a.c, a.next_tiles()) is None:
                _start(a, t, dwell, res, out)
        running = [a.busy for a in carts if a.busy is not None]
        if not running:
            stuck = [a for a in carts if a.i < len(a.steps) or a.deferred]
            if not stuck:
                break
            if free is None or detours >= max_detours:
                raise ScheduleError(f"deadlock at {t:.1f} s: scanner(s) {[a.c for a in stuck]} "
                                    f"wait for each other or for a parked scanner")
            if (here := _standstill(carts)) in standstills:
                raise ScheduleError(f"deadlock at {t:.1f} s: scanner(s) {[a.c for a in stuck]} "
                                    f"give way to each other in a circle (the same standstill "
                                    f"again after {detours} detours)")
            standstills.add(here)
            if not any(_detour(a, carts, free, res) for a in reversed(stuck)):
                raise ScheduleError(f"deadlock at {t:.1f} s: scanner(s) {[a.c for a in stuck]} "
                                    f"cannot plan around each other")
            detours += 1
            continue
        t = min(running)
        for a in carts:
            if a.busy is not None and a.busy <= t:
                _, _, rc1, k1, _, acq = a.steps[a.i]
                a.pose, a.i, a.busy, a.since = (rc1, k1), a.i + 1, None, t
                if acq:
                    a.todo.discard(rc1)
                res.hold(a.c, fp.standing(*a.pose))
                if a.i == len(a.steps):
                    out.finish_s[a.c] = t
    out.makespan_s = max(out.finish_s) if carts else 0.0
    out.detours = detours
    for a in carts:                                       # parked at the end until all are done
        out.windows.append(Window(a.c, out.finish_s[a.c], out.makespan_s, fp.standing(*a.pose), "park"))
    return out


def _standstill(carts) -> tuple:
    """Everything the schedule's next decisions depend on when no scanner moves: where
    each stands, the steps it has left and what it still acquires (the reservations are
    where they stand). The schedule is deterministic, so a standstill seen before is a
    circle of detours that would only end at ``max_detours``."""
    return tuple((a.pose, tuple(a.steps[a.i:]), frozenset(a.todo), a.deferred) for a in carts)


def _detour(a: _Cart, carts, free, res) -> bool:
    """``a`` gives way to the scanner it waits for: drives clear of that one's next command
    (:func:`retreat`), or, when that one has finished, plans around it; the rest of ``a``'s
    tiles are planned again afterwards. Kept only if ``a``'s next command may start."""
    if a.i == len(a.steps):
        return False
    b = carts[res.blocker(a.c, a.next_tiles())]
    was = (a.steps, a.i, a.deferred)
    if b.i < len(b.steps):
        way = retreat(free, a.pose, a.fp, res.held[b.c], b.next_tiles())
        if way:
            a.steps, a.i, a.deferred = way, 0, True
    elif not b.deferred and _finished_gives_way(b, a, free, res):
        return True
    else:
        a.replan(free, detour_avoid(res.held[b.c]))
    if a.i < len(a.steps) and res.blocker(a.c, a.next_tiles()) is None:
        return True
    a.steps, a.i, a.deferred = was
    return False


def _finished_gives_way(b: _Cart, a: _Cart, free, res) -> bool:
    """``b``, done with its tiles, drives out of the way of ``a``'s next command (it has
    nothing left to lose; the fleet does the same first, ``fleet_traffic``); False when it
    cannot."""
    way = retreat(free, b.pose, b.fp, res.held[a.c], a.next_tiles())
    if not way:
        return False
    b.steps, b.i = way, 0
    return True


def _start(a: _Cart, t, dwell, res, out):
    rc0, k0, rc1, k1, cmd, acq = a.steps[a.i]
    tiles = a.next_tiles()
    if t > a.since:
        out.windows.append(Window(a.c, a.since, t, a.fp.standing(*a.pose), "wait"))
        out.wait_s[a.c] += t - a.since
    dur = step_s(cmd, acq, dwell)
    word = coverage.DAEMON_WORDS[(cmd, acq if cmd in (None, "f", "b") else False)]
    out.windows.append(Window(a.c, t, t + dur, tiles, "cmd", word))
    res.hold(a.c, tiles)
    a.busy = t + dur


def conflicts(sched: Schedule, limit: int = 10) -> list[tuple]:
    """Pairs of windows of different scanners, overlapping in time, with conflicting
    footprints (at most ``limit``)."""
    by_cart: dict = {}
    for w in sched.windows:
        by_cart.setdefault(w.cart, []).append(w)
    carts = sorted(by_cart)
    for c in carts:
        by_cart[c].sort(key=lambda w: w.t0)
    found = []
    for i, a in enumerate(carts):
        for b in carts[i + 1:]:
            wb = by_cart[b]
            t0s = [w.t0 for w in wb]
            t1s = [w.t1 for w in wb]                       # a scanner's windows follow each other
            for w in by_cart[a]:
                i0 = bisect.bisect_right(t1s, w.t0)        # windows of b ending after w starts ...
                j = bisect.bisect_left(t0s, w.t1)          # ... and starting before it ends
                for v in wb[i0:j]:
                    if v.t1 > w.t0 and v.t1 > v.t0 and w.t1 > w.t0 and conflict(w.tiles, v.tiles):
                        found.append((w, v))
                        if len(found) >= limit:
                            return found
    return found
