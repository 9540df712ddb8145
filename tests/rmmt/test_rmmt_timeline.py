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


def _scan(tmp_path):
    """Run CMDS; return the rig's dataset, the trigger rises and the true speeds."""
    r = Rig(tmp_path)
    rises, truth = [], []
    node = r.world.node
    on_trigger = node.on_trigger

    def trigger(level, t):
        if level:
            rises.append(t)
        on_trigger(level, t)
    node.on_trigger = trigger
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
        if "stopped" in at:                                # a move: settled from its stop
            assert at["trigger"] - at["stopped"] >= 1.5 - 1e-6
            assert at["reached"] < at["stopped"]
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
