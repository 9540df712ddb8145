"""Where a command queued while another runs is checked against the layout: from the
pose the running command ends on, counted once (in-process rig, simulated time; the
cart's tile from the firmware simulator's true pose)."""
from __future__ import annotations

import math

import pytest

import lcmtypes
from sim.rmmt.rig import Rig

C = lcmtypes.rmmt_cmd_t
S = lcmtypes.rmmt_status_t


def _rig(tmp_path, start):
    r = Rig(tmp_path, start=start)
    r.wait_ready()
    r.do(C.CMD_START, argument="queued", timeout=5)
    return r


def _true_cart(r):
    f = r.sim.fleet
    x, y, th = float(f.x[0]), float(f.y[0]), float(f.th[0])
    return r.layout.tile_at(x - 0.75 * math.cos(th), y - 0.75 * math.sin(th)), \
        round(math.degrees(th)) % 360


@pytest.mark.parametrize("phase", [S.STATE_TURNING, "spun"])
def test_a_move_queued_while_a_turn_runs_counts_the_turn_once(tmp_path, phase):
    # on (1, 3) facing -x, the wall (0, 3) in front: l then b ends on (1, 4); the turn
    # counted twice (facing +x) would put b onto the wall
    r = _rig(tmp_path, (1, 3, 180))
    try:
        s1 = r.send(C.CMD_TURN_LEFT)
        if phase == "spun":                        # the robot faces 270 and drives out again
            r.run_until(lambda: abs(math.degrees(float(r.sim.fleet.th[0])) % 360 - 270) < 5
                        and r.status.current_cmd_seq == s1, 60, "spun")
        else:
            r.run_until(lambda: r.status.state == phase, 30, "turning")
        s2 = r.send(C.CMD_BACKWARD)
        r.run_until(lambda: r.status.last_done_seq >= s2 or r.status.cmds_rejected, 120, "l, b done")
        st = r.status
        assert st.cmds_rejected == 0, st.last_reject_reason
        assert (st.tile_x, st.tile_y, st.heading_deg) == (1, 4, 270)
        assert _true_cart(r) == ((1, 4), 270)
    finally:
        r.close()


def test_a_move_queued_while_a_resumed_command_runs_counts_it_once(tmp_path):
    # f from (3, 3) facing -x reaches (2, 3), but the box misses the trigger: the daemon
    # stops in error with the cart's pose already (2, 3) and the f's intent pending.
    # RESUME runs that f again (from where the cart is: no motion, only the acquisition);
    # an f queued meanwhile goes to (1, 3); counted twice it would go onto the wall (0, 3)
    r = _rig(tmp_path, (3, 3, 180))
    box = r.world.box
    try:
        debounce = box.debounce_s
        box.debounce_s = 1e9                       # the trigger is never recognised
        s1 = r.send(C.CMD_FORWARD)
        r.run_until(lambda: r.status.state == S.STATE_ERROR, 120, "error")
        assert "no scan" in r.status.last_error
        assert (r.status.tile_x, r.status.tile_y) == (2, 3) and r.status.resumable
        box.debounce_s = debounce
        r.send(C.CMD_RESUME)
        r.run_until(lambda: r.status.current_cmd_seq == s1, 30, "f resumed")
        s2 = r.send(C.CMD_FORWARD)
        r.run_until(lambda: r.status.last_done_seq >= s2 or r.status.cmds_rejected, 120, "f, f done")
        st = r.status
        assert st.cmds_rejected == 0, st.last_reject_reason
        assert (st.tile_x, st.tile_y, st.heading_deg) == (1, 3, 180)
        assert _true_cart(r) == ((1, 3), 180)
        assert [tuple(rep["true_tile"]) for rep in r.world.reports] == [(2, 3), (1, 3)]
    finally:
        r.close()


def test_a_move_queued_behind_an_interrupted_turn_counts_the_turn(tmp_path):
    # on (1, 3) facing +x, the wall (0, 3) behind; the daemon dies while turning left and
    # comes back paused with the turn pending: it runs first on RESUME, so a b sent now
    # goes to (1, 2); checked from the pose before the turn it would go onto the wall
    r = _rig(tmp_path, (1, 3, 0))
    try:
        s1 = r.send(C.CMD_TURN_LEFT)
        r.run_until(lambda: r.status.state == S.STATE_TURNING, 30, "turning")
        r.run(0.3)
        r.crash()
        r.run(1.5)
        r.status = None
        r.boot()
        r.wait_ready()
        assert r.status.resumable and r.status.state == S.STATE_PAUSED
        s2 = r.send(C.CMD_BACKWARD)
        r.run(0.5)
        assert r.status.cmds_rejected == 0, r.status.last_reject_reason
        assert r.status.queue_depth == 1
        r.send(C.CMD_RESUME)
        r.run_until(lambda: r.status.current_cmd_seq == s1, 30, "turn resumed")
        s3 = r.send(C.CMD_MOVE_FORWARD)            # queued while the resumed turn runs: (1, 3)
        r.run_until(lambda: r.status.last_done_seq >= s3 or r.status.cmds_rejected, 120, "l, b, mf done")
        st = r.status
        assert st.cmds_rejected == 0, st.last_reject_reason
        assert (st.tile_x, st.tile_y, st.heading_deg) == (1, 3, 90) and s2 < s3
        assert _true_cart(r) == ((1, 3), 90)
        assert [tuple(rep["true_tile"]) for rep in r.world.reports] == [(1, 2)]
    finally:
        r.close()
