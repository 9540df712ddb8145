"""Two scanners of one fleet (host.rmmt.fleet with its real executors, plans and
reservations) against two tile-level scanner daemons written from the rmmt_cmd_t /
rmmt_status_t contract (tile_cart.py): a command queue, each motion taking its time, the status every
0.5 s and on each change. On the simulated clock of the test, on memq://. The carts start
at opposite ends of the same column, so their paths cross. Checked from the carts' own
tiles: never two carts on one tile (each holds its tile and the one its robot stands on,
both ends of a move while it runs), every free tile acquired exactly once, and the fleet
finishes in bounded time (two carts meeting head-on used to dance, or wait for ever)."""
from __future__ import annotations

import lcm
import pytest

import lcmtypes
from host.console.commands import CommandPublisher
from host.rmmt.fleet import Fleet
from mrobot_common import channels
from mrobot_common.daemon import FakeClock
from mrobot_common.layout import parse
from mrobot_common.lcmbus import Bus
from tile_cart import STEP, TileCart, drive

S = lcmtypes.rmmt_status_t
ROOM = """name = "crossing"
tile_ft = 2.0

[start]
tile = "A1"
heading_deg = 90
---
.......
..:::..
..^^^..
.......
.......
..vvv..
..:::..
.......
"""
def _starts(seed: int, n: int):
    """``n`` seeded start pairs on free floor, the carts at least 4 tiles apart and clear of
    each other."""
    import random
    lay, rnd, out = parse(ROOM), random.Random(seed), []
    free = sorted(lay.free_tiles())
    while len(out) < n:
        (a, b), ha, hb = rnd.sample(free, 2), rnd.choice(list(STEP)), rnd.choice(list(STEP))
        occ = [_occupies(a, ha), _occupies(b, hb)]
        if (abs(a[0] - b[0]) + abs(a[1] - b[1]) >= 4 and occ[0].isdisjoint(occ[1])
                and all(lay.is_free(*t) for t in occ[0] | occ[1] if lay.in_bounds(*t))):
            out.append((a, ha, b, hb))
    return out


def _occupies(tile, heading):
    dx, dy = STEP[heading]
    return {tile, (tile[0] + dx, tile[1] + dy)}


def _run(starts):
    lay = parse(ROOM)
    clock = FakeClock(1_700_000_000.0)
    lc = lcm.LCM("memq://")
    bus = Bus(lc, clock.monotonic, clock.utime)
    fleet = Fleet(CommandPublisher(bus, clock, sender="fleet@test"), lay, clock, [0, 1],
                  settle_s=1.5, trigger_s=2.0, detour_s=20.0)
    for r in (0, 1):
        bus.subscribe(channels.channel("RMMT_STATUS", r), fleet.on_status, S)
    (a, ha), (b, hb) = starts
    carts = [TileCart(lc, clock, 0, a, ha), TileCart(lc, clock, 1, b, hb)]
    meets, took = drive(fleet, carts, lc, clock)
    res = fleet.result()
    print(f"{starts}: {took:.0f} s, gate waits {res['gate_waits']}, give-ways {res['detours']}")
    assert fleet.finished, f"not finished after {took:.0f} s: {res['detours']}"
    assert meets == 0
    got = carts[0].acquired + carts[1].acquired
    assert sorted(got) == sorted(lay.free_tiles()) and len(got) == len(set(got))
    assert not res["out_of_reach"] and res["ok"]


def test_two_carts_whose_paths_cross_finish_without_meeting_every_tile_once():
    _run((((0, 0), 90), ((0, 7), 270)))         # head-on in column A


STARTS = _starts(1, 6)


@pytest.mark.parametrize("a,ha,b,hb", STARTS, ids=[f"{a}@{ha}-{b}@{hb}" for a, ha, b, hb in STARTS])
def test_carts_from_seeded_starts_finish_without_meeting_every_tile_once(a, ha, b, hb):
    _run(((a, ha), (b, hb)))
