"""A scanner daemon at the level of tiles, written from the rmmt_cmd_t / rmmt_status_t
contract (not from the daemon or the host's packet builders): a command queue, each
motion taking its time, the status every 0.5 s and on each change; optionally it writes
each tile it acquires to a dataset in the daemon's format (``mrobot_common.rmmt_dataset``)
and goes silent (a killed daemon) right after its ``die_after``-th tile is written, before
its status says so. The fleet tests (tests/rmmt_host/test_rmmt_fleet_*.py) drive it on a
fake clock over memq://."""
from __future__ import annotations

import lcmtypes
from mrobot_common import channels
from mrobot_common.layout import tile_name
from mrobot_common.rmmt_dataset import N_SENSORS, Dataset, Sample

C, S = lcmtypes.rmmt_cmd_t, lcmtypes.rmmt_status_t

STEP = {0: (1, 0), 90: (0, 1), 180: (-1, 0), 270: (0, -1)}
TAKES = {C.CMD_FORWARD: 5.0, C.CMD_BACKWARD: 5.0, C.CMD_ACQUIRE: 4.0, C.CMD_MOVE_FORWARD: 2.0,
         C.CMD_MOVE_BACKWARD: 2.0, C.CMD_TURN_LEFT: 9.0, C.CMD_TURN_RIGHT: 9.0}


class TileCart:
    """A scanner daemon at the level of tiles: takes each command once (by seq), runs them
    in order, acquires on the tile a command ends on when it says so."""

    def __init__(self, lc, clock, rid, tile, heading, dataset=None, die_after=None, layout=""):
        self.lc, self.clock, self.rid = lc, clock, rid
        self.ds = None if dataset is None else Dataset(dataset, robot_id=rid, layout=layout)
        self.scan_id = None
        self.die_after, self.dead = die_after, False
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
        if self.dead or m.seq in self.seen:
            return
        self.seen.add(m.seq)
        self.last_accepted = max(self.last_accepted, m.seq)
        if m.command in (C.CMD_START, C.CMD_STOP):
            self.scan_open = m.command == C.CMD_START
            if self.ds is not None and m.command == C.CMD_START:
                self.scan_id = self.ds.open_scan(m.argument or "scan", self.clock.utime())["id"]
            elif self.ds is not None and self.scan_id is not None:
                self.ds.stop_scan(self.scan_id, self.clock.utime())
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
        if self.dead:
            return
        now = self.clock.monotonic()
        if self.current is not None and now >= self.current[1]:
            m = self.current[0]
            self.tile, self.heading, _ = self._after(m)
            if m.command in (C.CMD_FORWARD, C.CMD_BACKWARD, C.CMD_ACQUIRE):
                self._acquire(m)
                if self.die_after is not None and len(self.acquired) >= self.die_after:
                    self.dead, self.current = True, None    # written, never reported done
                    return
            self.last_done, self.current = m.seq, None
            self.publish()
        if self.current is None and self.queue:
            m = self.queue.pop(0)
            self.current = (m, now + TAKES[m.command])
            self.publish()
        if now >= self.next_status:
            self.publish()

    def _acquire(self, m):
        self.acquired.append(self.tile)
        if self.ds is None:
            return
        n, (x, y) = len(self.acquired), self.tile
        vals = [20.0 + 0.01 * k + self.rid for k in range(N_SENSORS)]
        s = Sample(self.tile, tile_name(x, y), self.heading, self.clock.utime(),
                   (x * 0.6096, y * 0.6096, 0.0), n, (0, 0), (0, 0), 1.5, False, vals,
                   ["ok"] * N_SENSORS, m.auth.sender_id, m.seq)
        self.ds.add_sample(self.scan_id, s, {"seq": m.seq, "pose": [x, y, self.heading]})

    def close(self):
        if self.ds is not None:
            self.ds.close()

    def publish(self):
        if self.dead:
            return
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


def drive(fleet, carts, lc, clock, limit_s: float = 3600.0) -> tuple[int, float]:
    """Step the carts, the bus and the fleet 0.1 s at a time until the fleet finishes (at
    most ``limit_s`` simulated seconds): (ticks on which two carts stood on one tile,
    simulated seconds taken)."""
    meets, t0 = 0, clock.monotonic()
    while not fleet.finished and clock.monotonic() < t0 + limit_s:
        clock.advance(0.1)
        for c in carts:
            c.step()
        while lc.handle_timeout(0) > 0:
            pass
        fleet.tick()
        meets += any(a.occupied() & b.occupied() for i, a in enumerate(carts) for b in carts[i + 1:])
    return meets, clock.monotonic() - t0
