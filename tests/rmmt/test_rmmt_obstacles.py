"""Moving through without acquiring, and obstacles: a blocked tile in the firmware
simulator's world (the towed cart meets it; the robot's wheels stall), found by the
acquisition daemon, which drives the cart back and reports the tile (in-process rig,
simulated time)."""
from __future__ import annotations

import json
import math
import sqlite3

import lcmtypes
from sim.rmmt.rig import Rig

C = lcmtypes.rmmt_cmd_t
TILE4 = 4 * 582


def _rig(tmp_path, **kw):
    r = Rig(tmp_path, **kw)
    r.wait_ready()
    r.do(C.CMD_START, argument="obstacles", timeout=5)
    return r


def _true_cart_tile(r):
    f = r.sim.fleet
    x, y, th = float(f.x[0]), float(f.y[0]), float(f.th[0])
    return r.layout.tile_at(x - 0.75 * math.cos(th), y - 0.75 * math.sin(th)), math.degrees(th)


def _samples(r):
    db = sqlite3.connect(r.dataset_path)
    return db.execute("SELECT tile_x, tile_y, counts_left, counts_right, box_scan FROM samples "
                      "ORDER BY id").fetchall()


def _journal(r, kind):
    db = sqlite3.connect(r.dataset_path)
    return [json.loads(d) for (d,) in db.execute("SELECT data FROM journal WHERE kind = ? ORDER BY id",
                                                 (kind,))]


def test_moving_through_gives_table_5_1_counts_and_no_sample(tmp_path):
    r = _rig(tmp_path, start=(2, 2, 0))
    try:
        r.do(C.CMD_ACQUIRE)
        r.do(C.CMD_MOVE_FORWARD)
        r.do(C.CMD_MOVE_FORWARD)
        assert (r.status.tile_x, r.status.tile_y) == (4, 2) and r.status.samples_recorded == 1
        r.do(C.CMD_ACQUIRE)
        r.do(C.CMD_MOVE_BACKWARD)
        r.do(C.CMD_BACKWARD)                       # (2, 2) again: a re-scan, acquired
        rows = _samples(r)
        assert [(x, y) for x, y, *_ in rows] == [(2, 2), (4, 2), (2, 2)]
        (_, _, l0, r0, _), (_, _, l1, r1, _), (_, _, l2, r2, _) = rows
        assert (l1 - l0, r1 - r0) == (2 * TILE4, -2 * TILE4)         # two tiles forward
        assert (l2 - l1, r2 - r1) == (-2 * TILE4, 2 * TILE4)         # two back
        reports = {rep["scan"]: rep for rep in r.world.reports}
        assert all(tuple(rep["tmapr_tile"]) == tuple(rep["true_tile"]) for rep in reports.values())
        assert r.status.tiles_registered == 2
    finally:
        r.close()


def test_a_blocked_tile_stops_the_move_the_cart_goes_back_and_the_queue_is_dropped(tmp_path):
    r = _rig(tmp_path, start=(2, 2, 0), blocked=[(5, 2)])
    try:
        r.do(C.CMD_ACQUIRE)
        r.do(C.CMD_FORWARD)
        r.do(C.CMD_MOVE_FORWARD)                   # on (4, 2), facing the obstacle on (5, 2)
        s1 = r.send(C.CMD_FORWARD)
        s2 = r.send(C.CMD_FORWARD)
        r.run_until(lambda: r.status.blocked_seq == s1 and r.status.current_cmd_seq == -1, 120,
                    "the move reported blocked")
        st = r.status
        assert (st.blocked_tile_x, st.blocked_tile_y) == (5, 2) and st.obstacles == 1
        assert "stalled" in st.blocked_reason
        assert st.last_aborted_seq >= s2 and st.queue_depth == 0      # the queued f dropped
        assert (st.tile_x, st.tile_y, st.heading_deg) == (4, 2, 0) and st.state == st.STATE_READY
        assert r.sim.world.cart_contacts > 0
        assert _true_cart_tile(r)[0] == (4, 2)                      # truly back on (4, 2)
        aborted = _journal(r, "aborted")[-1]
        assert aborted["reason"] == "blocked" and aborted["blocked_tile"] == [5, 2]
        assert aborted["pose"] == [4, 2, 0] and aborted["dropped"] == [s2]
        # the pulses of the move and of its undoing cancel exactly: the next tile's counts
        # are one turn away from the start's, and IBM's software puts it where it is
        r.do(C.CMD_TURN_LEFT)
        r.do(C.CMD_FORWARD)                                         # (4, 3)
        rows = _samples(r)
        assert [(x, y) for x, y, *_ in rows] == [(2, 2), (3, 2), (4, 3)]
        (_, _, la, ra, _), (_, _, lb, rb, _) = rows[1], rows[2]
        assert (lb - la, rb - ra) == (2 * TILE4, -TILE4 - 4 * 810 - TILE4)   # mf, l, f
        assert all(tuple(rep["tmapr_tile"]) == tuple(rep["true_tile"]) for rep in r.world.reports)
        assert r.world.decoder.left.illegal == r.world.decoder.right.illegal == 0
    finally:
        r.close()


def test_a_turn_that_swings_the_cart_into_an_obstacle_is_undone(tmp_path):
    # turning left on (4, 2) facing +x swings the cart (behind the robot) from (3, 2)
    # across the south-west corner (3, 1) to (4, 1)
    r = _rig(tmp_path, start=(4, 2, 0), blocked=[(3, 1)])
    try:
        r.do(C.CMD_ACQUIRE)
        s1 = r.send(C.CMD_TURN_LEFT)
        r.run_until(lambda: r.status.blocked_seq == s1 and r.status.current_cmd_seq == -1, 120,
                    "the turn reported blocked")
        st = r.status
        assert (st.blocked_tile_x, st.blocked_tile_y) == (3, 1)
        assert (st.tile_x, st.tile_y, st.heading_deg) == (4, 2, 0)
        tile, heading = _true_cart_tile(r)
        assert tile == (4, 2) and abs(heading) < 3.0
        r.do(C.CMD_TURN_RIGHT)                     # the other way is clear
        r.do(C.CMD_FORWARD)
        assert [(x, y) for x, y, *_ in _samples(r)] == [(4, 2), (4, 1)]
        assert all(tuple(rep["tmapr_tile"]) == tuple(rep["true_tile"]) for rep in r.world.reports)
    finally:
        r.close()


def test_queued_commands_are_checked_from_where_the_cart_will_be(tmp_path):
    # on (1, 3) facing +x with the wall at (0, 3) behind: l then b ends on (1, 2); checked
    # in the wrong order (b first, along +x) the b would run into the wall and be refused
    r = _rig(tmp_path, start=(1, 3, 0))
    try:
        r.do(C.CMD_ACQUIRE)
        r.send(C.CMD_TURN_LEFT)
        s2 = r.send(C.CMD_BACKWARD)
        s3 = r.send(C.CMD_MOVE_FORWARD)                # back onto (1, 3), moving through
        r.run_until(lambda: r.status.last_done_seq >= s3, 200, "l, b, mf done")
        st = r.status
        assert st.cmds_rejected == 0, st.last_reject_reason
        assert (st.tile_x, st.tile_y, st.heading_deg) == (1, 3, 90)
        assert [(x, y) for x, y, *_ in _samples(r)] == [(1, 3), (1, 2)] and s2 < s3
    finally:
        r.close()
