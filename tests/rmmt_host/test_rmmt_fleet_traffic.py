"""Two scanners of one fleet (host.rmmt.fleet with its real executors, plans and
reservations) against two tile-level scanner daemons written here from the rmmt_cmd_t /
rmmt_status_t contract: a command queue, each motion taking its time, the status every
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

C, S = lcmtypes.rmmt_cmd_t, lcmtypes.rmmt_status_t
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
STEP = {0: (1, 0), 90: (0, 1), 180: (-1, 0), 270: (0, -1)}
TAKES = {C.CMD_FORWARD: 5.0, C.CMD_BACKWARD: 5.0, C.CMD_ACQUIRE: 4.0, C.CMD_MOVE_FORWARD: 2.0,
         C.CMD_MOVE_BACKWARD: 2.0, C.CMD_TURN_LEFT: 9.0, C.CMD_TURN_RIGHT: 9.0}


class TileCart:
    """A scanner daemon at the level of tiles: takes each command once (by seq), runs them
    in order, acquires on the tile a command ends on when it says so."""

    def __init__(self, lc, clock, rid, tile, heading):
        self.lc, self.clock, self.rid = lc, clock, rid
        self.tile, self.heading = tile, heading
        self.queue, self.seen = [], set()
        self.current = None                     # (msg, ends at)
        self.last_done = self.last_accepted = -1
        self.scan_open = False
        self.acquired: list[tuple[int, int]] = []
        self.next_status = 0.0
        lc.subscribe(channels.channel("RMMT_CMD", rid), self._on_cmd)

    def _on_cmd(self, ch, data):
        m = C.decode(data)
        if m.seq in self.seen:
            return
        self.seen.add(m.seq)
        self.last_accepted = max(self.last_accepted, m.seq)
        if m.command in (C.CMD_START, C.CMD_STOP):
            self.scan_open = m.command == C.CMD_START
            self.last_done = max(self.last_done, m.seq)
        else:
            self.queue.append(m)
        self.publish()

    def occupied(self) -> set:
        """The cart's tile and the robot's (one tile ahead); both ends of a move."""
        dx, dy = STEP[self.heading]
        out = {self.tile, (self.tile[0] + dx, self.tile[1] + dy)}
        if self.current is not None and self.current[0].command in TAKES:
            out |= self._after(self.current[0])[2]
        return out

    def _after(self, m):
        (x, y), h = self.tile, self.heading
        dx, dy = STEP[h]
        if m.command in (C.CMD_FORWARD, C.CMD_MOVE_FORWARD):
            x, y = x + dx, y + dy
        elif m.command in (C.CMD_BACKWARD, C.CMD_MOVE_BACKWARD):
            x, y = x - dx, y - dy
        elif m.command == C.CMD_TURN_LEFT:
            h = (h + 90) % 360
        elif m.command == C.CMD_TURN_RIGHT:
            h = (h - 90) % 360
        ex, ey = STEP[h]
        return (x, y), h, {(x, y), (x + ex, y + ey)}

    def step(self):
        now = self.clock.monotonic()
        if self.current is not None and now >= self.current[1]:
            m = self.current[0]
            self.tile, self.heading, _ = self._after(m)
            if m.command in (C.CMD_FORWARD, C.CMD_BACKWARD, C.CMD_ACQUIRE):
                self.acquired.append(self.tile)
            self.last_done, self.current = m.seq, None
            self.publish()
        if self.current is None and self.queue:
            m = self.queue.pop(0)
            self.current = (m, now + TAKES[m.command])
            self.publish()
        if now >= self.next_status:
            self.publish()

    def publish(self):
        st = S()
        st.utime, st.robot_id = self.clock.utime(), self.rid
        st.state = S.STATE_READY if self.current is None else (
            S.STATE_TURNING if self.current[0].command in (C.CMD_TURN_LEFT, C.CMD_TURN_RIGHT)
            else S.STATE_MOVING)
        st.ready = st.pose_known = True
        st.scan_open = self.scan_open
        st.tile_x, st.tile_y = self.tile
        st.heading_deg = self.heading
        st.queue_depth = len(self.queue)
        st.current_cmd = 0 if self.current is None else self.current[0].command
        st.current_cmd_seq = -1 if self.current is None else self.current[0].seq
        st.last_done_seq, st.last_accepted_seq = self.last_done, self.last_accepted
        st.last_aborted_seq = st.blocked_seq = st.last_reject_seq = -1
        self.lc.publish(channels.channel("RMMT_STATUS", self.rid), st.encode())
        self.next_status = self.clock.monotonic() + 0.5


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
    meets, t0 = 0, clock.monotonic()
    while not fleet.finished and clock.monotonic() < t0 + 3600:
        clock.advance(0.1)
        for c in carts:
            c.step()
        while lc.handle_timeout(0) > 0:
            pass
        fleet.tick()
        meets += bool(carts[0].occupied() & carts[1].occupied())
    res = fleet.result()
    took = clock.monotonic() - t0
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
