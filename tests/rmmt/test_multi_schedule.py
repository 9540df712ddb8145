"""Several scanners: the split of a room and the reservation schedule, checked by an
independent simulation of the schedule (the carts' bodies moved through each command
word at its scheduled time, in metres, as the daemon's manoeuvres move them), not by the
planner's own footprint numbers."""
from __future__ import annotations

import functools
import math
import re

import numpy as np
import pytest

from host.rmmt import coverage, reserve, rooms, split
from host.rmmt.footprint import Footprints, conflict
from host.rmmt.grid import Grid
from mrobot_common import layout as L
from sim.rmmt.procs import REPO

TILE, OFFSET, ROBOT_R, CART_R = 0.6096, 0.75, 0.3, 0.35   # cart: a disc over most of its square
SETTLE, TRIGGER = 1.5, 2.0
ACQUIRING = {"acquire", "forward", "backward"}


def _xy(rc):
    return np.array([rc[1] * TILE, -rc[0] * TILE])


class Body:
    """One cart + robot, moved by command words (its own kinematics)."""

    def __init__(self, rc, k):
        self.c = _xy(rc)           # cart centre
        self.th = math.radians(90 * k)
        self.cmds = []             # (t0, t1, word)

    def heading(self, th=None):
        th = self.th if th is None else th
        return np.array([math.cos(th), math.sin(th)])

    def at(self, word, f, c0, th0):
        """Cart centre and heading after fraction f of ``word`` started at (c0, th0)."""
        h0 = self.heading(th0)
        if word in ("forward", "move-forward"):
            return c0 + f * TILE * h0, th0
        if word in ("backward", "move-backward"):
            return c0 - f * TILE * h0, th0
        if word in ("turn-left", "turn-right"):
            th1 = th0 + (math.pi / 2 if word == "turn-left" else -math.pi / 2)
            if f < 1 / 3:                                   # robot backs up over the tile
                return c0 - 3 * f * OFFSET * h0, th0
            if f < 2 / 3:                                   # spins there, the cart swinging
                th = th0 + (3 * f - 1) * (th1 - th0)
                return c0 - OFFSET * self.heading(th), th
            return c0 - (3 - 3 * f) * OFFSET * self.heading(th1), th1
        return c0, th0

    def bodies(self, c, th):
        return c, c + OFFSET * self.heading(th)            # cart disc, robot disc centres


def _simulate(plans, sched, dt=0.2):
    """Every dt: both bodies of every cart; returns the smallest clearance between bodies of
    different carts and the tiles each cart acquired (cart centre on a tile at the end)."""
    carts = [Body(p.tiles[0], p.headings[0]) for p in plans]
    for w in sorted((w for w in sched.windows if w.kind == "cmd"), key=lambda w: w.t0):
        carts[w.cart].cmds.append((w.t0, w.t1, w.word))
    for b in carts:
        for (a0, a1, _), (b0, _, _) in zip(b.cmds, b.cmds[1:]):
            assert b0 >= a1 - 1e-9, "a scanner's commands overlap in time"
    state = [[0, b.c.copy(), b.th] for b in carts]        # next command, pose at its start
    acquired = [[] for _ in carts]
    clearance = math.inf
    for t in np.arange(0.0, sched.makespan_s + dt, dt):
        poses = []
        for b, s in zip(carts, state):
            while s[0] < len(b.cmds) and b.cmds[s[0]][1] <= t:       # finished commands
                word = b.cmds[s[0]][2]
                s[1], s[2] = b.at(word, 1.0, s[1], s[2])
                if word in ACQUIRING:
                    acquired[carts.index(b)].append(tuple(np.round(s[1] / TILE, 6)))
                s[0] += 1
            c, th = s[1], s[2]
            if s[0] < len(b.cmds) and b.cmds[s[0]][0] <= t:
                t0, t1, word = b.cmds[s[0]]
                c, th = b.at(word, (t - t0) / (t1 - t0), s[1], s[2])
            poses.append(b.bodies(c, th))
        for i in range(len(poses)):
            for j in range(i + 1, len(poses)):
                for pa, ra in zip(poses[i], (CART_R, ROBOT_R)):
                    for pb, rb in zip(poses[j], (CART_R, ROBOT_R)):
                        clearance = min(clearance, float(np.linalg.norm(pa - pb)) - ra - rb)
    for b, s in zip(carts, state):                         # the rest (ended at the makespan)
        while s[0] < len(b.cmds):
            s[1], s[2] = b.at(b.cmds[s[0]][2], 1.0, s[1], s[2])
            if b.cmds[s[0]][2] in ACQUIRING:
                acquired[carts.index(b)].append(tuple(np.round(s[1] / TILE, 6)))
            s[0] += 1
    return clearance, [[(int(round(-y)), int(round(x))) for x, y in a] for a in acquired]


#: room -> the ScheduleErrors of the split's candidates that :func:`_fleet` scored
REFUSED: dict = {}


@functools.lru_cache(maxsize=None)
def _fleet(room, k):
    free = ROOMS[room]().free_array()
    starts = split.fleet_starts(free, k)

    def score(parts):
        try:
            return reserve.schedule([p.plan for p in parts], SETTLE, TRIGGER, free=free).makespan_s
        except reserve.ScheduleError as e:
            REFUSED.setdefault(room, []).append(str(e))
            return None
    parts = split.split(free, starts, SETTLE, TRIGGER, score=score)
    return free, parts, reserve.schedule([p.plan for p in parts], SETTLE, TRIGGER, free=free)


ROOMS = {"southbury": lambda: L.load(REPO / "layouts" / "southbury.layout"),
         "lab": lambda: L.load(REPO / "layouts" / "lab.layout"),
         "rack room 10 x 14": lambda: rooms.rack_room(10, 14, top=2),
         "rack room 8 x 16": lambda: rooms.rack_room(8, 16, top=1)}


@pytest.mark.parametrize("room", list(ROOMS))
def test_two_scanners_never_touch_and_acquire_every_tile_once(room):
    free, parts, sched = _fleet(room, 2)
    assert reserve.conflicts(sched) == []
    clearance, acquired = _simulate([p.plan for p in parts], sched)
    assert clearance > 0.0, f"bodies of two carts {-clearance:.2f} m into each other"
    every = [t for a in acquired for t in a]
    want = {tuple(map(int, t)) for t in np.argwhere(free)}
    assert len(every) == len(set(every)) and set(every) == want
    for a in acquired:                                     # every acquisition on a free tile
        assert all(free[t] for t in a)


def test_scanners_giving_way_to_each_other_in_a_circle_are_refused_at_once():
    """Some of the lab's split candidates have the two scanners give way to each other in
    turn, back to where they stood: the schedule says so the first time a standstill comes
    again, not after its 200 detours (12 s of CPU each)."""
    _fleet("lab", 2)
    refused = REFUSED.get("lab", [])
    assert not [e for e in refused if "wait for each other" in e], refused
    circles = [int(re.search(r"again after (\d+) detours", e).group(1))
               for e in refused if "in a circle" in e]
    assert circles, f"no candidate of the lab goes round in a circle any more: {refused}"
    assert max(circles) < 20, circles


def test_the_split_balances_southbury_and_halves_the_time():
    free, parts, sched = _fleet("southbury", 2)
    a, b = (p.estimate_s for p in parts)
    assert max(a, b) / min(a, b) < 1.05
    assert not (parts[0].targets & parts[1].targets).any()
    assert ((parts[0].targets | parts[1].targets) == free).all()
    one = coverage.plan(Grid(free, split.fleet_starts(free, 1)[0][0], 0.0), with_bounds=False)
    single = split.estimate_s(one, SETTLE, TRIGGER)
    assert sched.makespan_s < 0.55 * single, (sched.makespan_s, single)
    assert max(sched.finish_s) - min(sched.finish_s) < 0.05 * sched.makespan_s


def _crossing():
    """Two scanners whose lines cross in the middle of an open 9 x 9 floor."""
    free = np.ones((9, 9), bool)
    row = np.zeros_like(free)
    row[4, :] = True
    col = np.zeros_like(free)
    col[:, 4] = True
    col[4, 4] = False
    pa = coverage.plan(Grid(free, (4, 0), 0.0), row, with_bounds=False)
    pb = coverage.plan(Grid(free, (0, 4), 270.0), col, with_bounds=False)
    return free, [pa, pb]


def test_waits_are_inserted_where_the_plans_would_collide():
    free, plans = _crossing()
    sched = reserve.schedule(plans, SETTLE, TRIGGER, free=free)
    assert sum(sched.wait_s) > 0
    assert reserve.conflicts(sched) == []
    clearance, acquired = _simulate(plans, sched)
    assert clearance > 0.0
    assert sorted(acquired[0] + acquired[1]) == sorted(
        [(4, c) for c in range(9)] + [(r, 4) for r in range(9) if r != 4])
    # each plan alone on its own clock (no reservation): the independent simulation and
    # the checker both see the carts run into each other
    free_run = reserve.Schedule(windows=[], finish_s=[0.0, 0.0], wait_s=[0.0, 0.0])
    for c, p in enumerate(plans):
        alone = reserve.schedule([p], SETTLE, TRIGGER)
        for w in alone.windows:
            if w.kind == "cmd":
                free_run.windows.append(reserve.Window(c, w.t0, w.t1, w.tiles, w.kind, w.word))
        free_run.finish_s[c] = alone.makespan_s
    free_run.makespan_s = max(free_run.finish_s)
    assert reserve.conflicts(free_run)
    assert _simulate(plans, free_run)[0] < 0.0


def test_time_windows_per_tile_never_overlap_between_scanners_on_conflicting_tiles():
    free, plans = _crossing()
    sched = reserve.schedule(plans, SETTLE, TRIGGER, free=free)
    tw = sched.tile_windows()
    for (r, c), ws in tw.items():
        near = [(r + i, c + j) for i in (-1, 0, 1) for j in (-1, 0, 1)]
        for cart, t0, t1 in ws:
            for q in near:
                for other, u0, u1 in tw.get(q, ()):
                    if other != cart:
                        assert not (t0 < u1 and u0 < t1), ((r, c), q, cart, other, t0, t1, u0, u1)


def test_a_parked_cart_is_scanned_around_by_heading_aware_steps():
    """Near a parked cart (a dead scanner) the tile planner cannot tell which way the
    robot overhangs; cover_clear reaches every tile it can with no command's footprint
    on or next to the parked one's, and names the rest."""
    free = np.ones((6, 8), bool)
    fp = Footprints()
    parked = fp.standing((2, 3), 0)                          # cart on (2, 3) facing east
    todo = {(r, c) for r in range(6) for c in range(8)} - set(parked)
    near = {(r + i, c + j) for r, c in parked for i in (-1, 0, 1) for j in (-1, 0, 1)}
    steps, left = reserve.cover_clear(free, ((5, 0), 0), fp, todo,
                                      lambda t: not conflict(t, parked))
    assert left == near - set(parked)                     # only the tiles next to it
    got = [s[2] for s in steps if s[5]]
    assert sorted(got) == sorted(todo - left) and len(got) == len(set(got))
    for rc0, k0, rc1, k1, cmd, _ in steps:
        assert not set(fp.command(rc0, k0, rc1, k1)) & near
        assert (rc0 == rc1) == (cmd in "lr")
    # a tile boxed in by the parked cart and the walls cannot be reached
    free2 = free.copy()
    free2[1, :] = False
    free2[3, :] = False
    free2[2, 7] = True
    _, left2 = reserve.cover_clear(free2, ((5, 0), 0), fp, {(2, 7)},
                                   lambda t: not conflict(t, parked))
    assert left2 == {(2, 7)}
