"""The command timeline through the real daemon on the in-process rig: every done record
carries its marks, they agree with the simulator's ground truth (the trigger the I/O node
saw, the robot's true speed), the cart stands still through every trigger, and the scan's
breakdown adds up to the commands' durations."""
from __future__ import annotations

import json
import sqlite3

import lcmtypes
from sim.rmmt.demo import ROBOT_LIMITS
from sim.rmmt.rig import Rig
from sim.rmmt.timeline import PARTS, breakdown, main

C = lcmtypes.rmmt_cmd_t
CMDS = (C.CMD_ACQUIRE, C.CMD_FORWARD, C.CMD_TURN_LEFT, C.CMD_FORWARD, C.CMD_BACKWARD)


def _trigger_rises(r) -> list:
    """The simulated times the rig's board raises the trigger at (filled as it runs)."""
    rises, node = [], r.world.node
    on_trigger = node.on_trigger

    def trigger(level, t):
        if level:
            rises.append(t)
        on_trigger(level, t)
    node.on_trigger = trigger
    return rises


def _scan(tmp_path):
    """Run CMDS; return the rig's dataset, the trigger rises and the true speeds."""
    r = Rig(tmp_path)
    rises, truth = _trigger_rises(r), []
    step = r.step

    def logged_step(dt_max=0.005):
        step(dt_max)
        g = r.sim.truth(0)
        truth.append((r.clock.monotonic(), abs(g["v_mps"]), abs(g["omega_radps"])))
    r.step = logged_step
    try:
        r.wait_ready()
        r.do(C.CMD_START, argument="timeline", timeout=5)
        for code in CMDS:
            r.do(code)
    finally:
        r.close()
    return r.dataset_path, rises, truth


def _done(path):
    db = sqlite3.connect(path)
    rows = [json.loads(d) for (d,) in db.execute("SELECT data FROM journal WHERE kind = 'done' ORDER BY id")]
    db.close()
    return rows


def test_marks_agree_with_the_ground_truth_and_the_cart_stands_still_through_every_trigger(tmp_path):
    path, rises, truth = _scan(tmp_path)
    done = _done(path)
    assert [d["cmd"] for d in done] == list(CMDS)
    acq = [d for d in done if d["cmd"] != C.CMD_TURN_LEFT]
    assert len(rises) == len(acq) == 4
    for d, t_rise in zip(acq, rises):
        marks = d["timing"]
        names = [n for n, _ in marks]
        times = [s for _, s in marks]
        assert times == sorted(times) and names[-1] == "done"
        at = dict(marks)
        t0 = t_rise - at["trigger"]                     # the node saw the trigger at its mark
        assert at["read"] - at["trigger"] >= 2.0 - 1e-6
        if "stopped" in at:                                # a move: settled from its real stop
            assert at["reached"] < at["stopped"] <= at["still"]
            assert at["trigger"] - at["still"] >= 3.0 - 1e-6
            assert max(v for t, v, _ in truth if t0 + at["still"] <= t <= t0 + at["trigger"]) < 2e-3
            moving = [v for t, v, _ in truth if t0 + at["reached"] - 0.5 <= t <= t0 + at["reached"]]
            assert max(moving) > 0.01                   # the robot was arriving
        still = [(v, w) for t, v, w in truth if t0 + at["trigger"] <= t <= t0 + at["read"]]
        assert still and max(v for v, _ in still) < 1e-3 and max(w for _, w in still) < 1e-3
    turn = done[2]["timing"]
    assert [n for n, _ in turn if n.startswith("drive")] == [
        "drive turn: over the tile", "drive turn: spin", "drive turn: out again"]


def test_the_breakdown_adds_up_to_the_commands(tmp_path, capsys):
    path, _, _ = _scan(tmp_path)
    b = breakdown(path, ROBOT_LIMITS, 0.6096, -0.75, settle_s=3.0)
    assert b["commands"] == b["timed_commands"] == len(CMDS)
    total = sum(k["total_min"] for k in b["per_kind"].values())
    assert abs(b["total_min"] - total) < 0.02
    parts = b["parts_min"]
    assert set(parts) == set(PARTS) and parts["other"] < 0.01 and parts["idle"] < 0.01
    assert abs(parts["trigger"] - 4 * 2.0 / 60) < 0.005
    assert abs(parts["settle"] - 3 * 3.0 / 60 - 3.0 / 60) < 0.02    # three moves and the acquire
    # the floor of the drives: three tile moves, the turn's two offset runs and its spin
    floor_s = 3 * 2.851 + 2 * 3.162 + 1.899
    assert abs(parts["drive floor"] * 60 - floor_s) < 0.1
    assert main([path, "--settle", "3", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["commands"] == len(CMDS)


def test_a_drive_is_done_braking_but_the_trigger_waits_until_the_wheels_are_still(tmp_path):
    """The robot is pushed on (set-points to arcosd) through the end of the settle: the
    daemon raises the trigger only after the robot has truly stopped (ground truth)."""
    S = lcmtypes.rmmt_status_t
    r = Rig(tmp_path)
    rises, truth = _trigger_rises(r), []
    try:
        r.wait_ready()
        r.do(C.CMD_START, argument="push", timeout=5)
        r.do(C.CMD_ACQUIRE)
        r.send(C.CMD_FORWARD)
        r.run_until(lambda: r.status.state == S.STATE_SETTLING, 30.0, "settling")
        stopped = r.clock.monotonic()
        assert abs(r.sim.truth(0)["v_mps"]) < 0.02          # done while braking
        end, next_push = stopped + 3.4, stopped + 0.2        # past the end of the 3 s settle
        while r.clock.monotonic() < stopped + 12.0 and len(rises) < 2:
            t = r.clock.monotonic()
            if next_push <= t < end:
                r.daq.motion_out.velocity(0.05, 0.0)
                next_push = t + 0.1
            r.step()
            g = r.sim.truth(0)
            truth.append((r.clock.monotonic(), abs(g["v_mps"]) + abs(g["omega_radps"])))
        assert len(rises) == 2, "no trigger after the push"
        moving = [t for t, s in truth if s > 1e-3]
        assert max(s for _, s in truth) > 0.03                # it was pushed on
        assert rises[1] > max(moving), "triggered while the robot moved"
        assert rises[1] - stopped < 3.4 + 1.5                 # the push, then its stop
    finally:
        r.close()


def test_the_stop_rule_of_a_goal():
    """Reached: done once the reported speed is below the stop speed, not before; rest is
    the stricter rule the trigger waits for."""
    from onboard.rmmt_daq.motion import MotionController, MotionLimits
    lim = MotionLimits()
    mc = MotionController(lambda v, w: None, lambda: None, lim)
    mc.on_state(0.6, 0.0, 0.0, 0.0, 0.0, 0.0)
    g = mc.straight(0.6096, 0.0, 0.0, 0.0)
    mc.on_state(0.6093, 0.0, 0.0, 0.036, 0.0, 0.1)           # within tolerance, creeping
    assert g.reached and g.reached_t == 0.1 and not g.done
    mc.on_state(0.6095, 0.0, 0.0, lim.stop_mps * 1.2, 0.0, 0.2)
    assert not g.done
    mc.on_state(0.6096, 0.0, 0.0, lim.stop_mps * 0.8, 0.0, 0.3)
    assert g.done and not g.failed
    assert not mc.at_rest(lim.stop_mps * 0.8, 0.0) and mc.at_rest(lim.rest_mps / 2, 0.0)
    assert not mc.at_rest(0.0, 2 * lim.rest_degps * 3.14159 / 180)
