"""The autonomous scan: host.rmmt.executor feeding the coverage plan to the real
acquisition daemon (in-process rig: arcosd, the firmware simulator with the towed cart,
the simulated box and board, on simulated time), on the lab layout with tiles found
blocked during the scan."""
from __future__ import annotations

import sqlite3

import numpy as np

from host.console.commands import CommandPublisher
from host.rmmt.executor import S, ScanExecutor
from mrobot_common import channels
from mrobot_common.layout import tile_name
from sim.rmmt.rig import Rig


def _run(rig, ex, limit_s):
    rig.op_bus.subscribe(channels.channel("RMMT_STATUS", rig.robot_id), ex.on_status, S)
    t0 = last = rig.clock.monotonic()
    while not ex.finished and rig.clock.monotonic() - t0 < limit_s:
        rig.step()
        if rig.clock.monotonic() - last > 0.25:
            ex.tick()
            last = rig.clock.monotonic()
    return ex.result()


def test_the_lab_scanned_autonomously_around_two_obstacles(tmp_path):
    blocked = [(6, 3), (9, 5)]
    rig = Rig(tmp_path, layout="lab.layout", blocked=blocked)
    try:
        rig.wait_ready()
        pub = CommandPublisher(rig._bus(), rig.clock, sender="rmmt-scan@test")
        ex = ScanExecutor(pub, 0, rig.layout, rig.clock, name="lab-auto")
        res = _run(rig, ex, 3000.0)
        assert res["ok"], res["error"]
        free = set(rig.layout.free_tiles())
        assert res["targets"] == len(free) == 55
        assert sorted(map(tuple, res["obstacles"])) == sorted(blocked)
        assert res["obstacle_names"] == [tile_name(*t) for t in res["obstacles"]]
        assert res["skipped"] == [] and res["acquired"] == len(free) - 2
        assert res["replans"] == 2 and rig.status.obstacles == 2
        # move bound: 28 tiles not of the start's colour need 2 x 28 - 1 moves
        assert res["plan"]["tiles"] == 55 and res["plan"]["move_bound"] == 55
        # what the daemon registered: every reachable tile once, nothing on an obstacle,
        # each where IBM's software (from the pulses) and the ground truth put it
        db = sqlite3.connect(rig.dataset_path)
        rows = db.execute("SELECT tile_x, tile_y, box_scan, cmd_sender FROM samples").fetchall()
        tiles = [(x, y) for x, y, _, _ in rows]
        assert len(tiles) == len(set(tiles)) == 53 and set(tiles) == free - set(blocked)
        assert {s for *_, s in rows} == {"rmmt-scan@test"}
        reports = {r["scan"]: r for r in rig.world.reports}
        for x, y, scan, _ in rows:
            assert tuple(reports[scan]["tmapr_tile"]) == (x, y) == tuple(reports[scan]["true_tile"])
        assert db.execute("SELECT status FROM scans WHERE name = 'lab-auto'").fetchone() == ("stopped",)
        # the executed path: moves and turns as counted, through-moves never acquire
        ex_words = res["executed"]
        assert sum(w in ("forward", "backward") for w in ex_words) + ("acquire" in ex_words) == 53
        assert res["moves"] == sum(w.endswith("forward") or w.endswith("backward") for w in ex_words)
        assert res["turns"] == sum(w.startswith("turn") for w in ex_words)
        assert res["moves_through"] >= 1 and res["simulated_s"] > 53 * 5.0
    finally:
        rig.close()


def test_abort_stops_the_cart_and_closes_the_scan(tmp_path):
    rig = Rig(tmp_path, layout="lab.layout")
    try:
        rig.wait_ready()
        pub = CommandPublisher(rig._bus(), rig.clock, sender="rmmt-scan@test")
        ex = ScanExecutor(pub, 0, rig.layout, rig.clock, name="lab-abort")
        res = _run(rig, ex, 30.0)                     # a few tiles, then the operator's page goes
        assert not ex.finished and ex.acquired >= 1
        ex.abort("dead-man")
        rig.run_until(lambda: not rig.status.scan_open and rig.status.current_cmd_seq == -1, 30,
                      "the daemon stopped")
        res = ex.result()
        assert not res["ok"] and "dead-man" in res["error"]
        f = rig.sim.fleet
        rig.run(2.0)
        assert np.hypot(f.v_true[0], 0) < 1.0            # mm/s: at rest
        assert rig.status.queue_depth == 0 and rig.status.last_aborted_seq > 0
    finally:
        rig.close()


def test_a_wait_at_the_gate_longer_than_the_step_timeout_is_not_a_stuck_command(tmp_path):
    """A fleet's gate holds the next command back (another cart in the way) for longer than
    the step timeout; the timeout is for a command the daemon has and does not finish, so
    the scan goes on once the gate opens. (It used to count from the last command done,
    and failed the first command sent after such a wait at once.)"""
    rig = Rig(tmp_path, layout="lab.layout")
    try:
        rig.wait_ready()
        pub = CommandPublisher(rig._bus(), rig.clock, sender="rmmt-scan@test")
        held = {"from": None, "n": 0}

        def gate(ex, step):
            now = rig.clock.monotonic()
            if ex.acquired < 2:
                return True
            if held["from"] is None:
                held["from"] = now
            held["n"] += 1
            return now - held["from"] > 25.0            # closed 25 s, then open
        assigned = np.zeros_like(rig.layout.free_array())
        free = np.argwhere(rig.layout.free_array())
        for rc in free[:5]:
            assigned[tuple(rc)] = True
        ex = ScanExecutor(pub, 0, rig.layout, rig.clock, name="lab-gate", step_timeout_s=20.0,
                          assigned=assigned, gate=gate)
        res = _run(rig, ex, 400.0)
        assert held["n"] > 10                             # the gate did hold commands back
        assert res["ok"], res["error"]
        assert res["acquired"] == res["targets"] > 2
    finally:
        rig.close()
