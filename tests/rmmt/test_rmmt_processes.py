"""The real processes: sim.arcos, sim.rmmt, onboard.arcosd and onboard.rmmt_daq on one
clock, the data board through python-can's slcan driver on a pty. The acquisition daemon
is killed with SIGKILL at 20 random moments of a scan; the scan resumes each time and
loses or repeats nothing. It runs on the simulated clock of ``sim.clock`` (every process
in lock-step with the slowest, so the outcome does not depend on the machine's load), and
waits in simulated seconds. (The demo's runs of the same processes:
tests/rmmt/test_rmmt_demo.py.)"""
from __future__ import annotations

import json
import random
import sqlite3
import subprocess
import sys
import threading
from pathlib import Path

from mrobot_common import layout as L
from mrobot_common.lcmbus import Bus, open_lcm
from mrobot_common.rmmt_commands import C
from onboard.rmmt_daq.send import CommandFailed, Operator
from sim.rmmt.procs import Stack
from sim.rmmt.script import serpentine

from stackstop import stop_together

REPO = Path(__file__).resolve().parents[2]
LAB = REPO / "layouts" / "lab.layout"
BUS_SCALE = 40.0        # at most x40; the clock master goes only as fast as every process keeps up


def _operator(stack):
    clock = stack.clock("test@proc")
    return Operator(Bus(open_lcm(None), clock.monotonic, clock.utime), 0, clock, "test@proc",
                    timeout_s=300.0, retry_errors=5, signer=stack.signer("test@proc", clock)), clock


def test_kill_9_at_20_random_moments_loses_nothing_and_the_scan_resumes(tmp_path, udpm_url):
    lay = L.load(LAB)
    cmds, tiles = serpentine(lay, (2, 2, 0), 8, 2, first_turn="left")
    stack = Stack(tmp_path, lay, LAB, (2, 2, 0), scale=BUS_SCALE, seed=3, time_source="bus")
    rnd = random.Random(20)
    result = {}
    try:
        stack.start_all()
        op, clock = _operator(stack)

        def scan():
            try:
                op.wait_status(600.0)
                op.run(C.CMD_START, argument="crash")
                for code, fields in cmds:
                    op.run(code, **fields)
                result["ok"] = True
            except (CommandFailed, Exception) as e:                 # reported below
                result["error"] = repr(e)

        th = threading.Thread(target=scan, daemon=True)
        th.start()
        kills, killed = 0, []
        while kills < 20 and th.is_alive():                        # waits in simulated seconds
            st = op.status
            if st is None or not st.ready or not stack.children["rmmt_daq"].alive():
                clock.sleep(0.4)
                continue
            clock.sleep(rnd.uniform(0.8, 9.6))                      # a random moment of the scan
            if not th.is_alive():
                break
            killed.append(stack.children["rmmt_daq"].proc.pid)
            stack.children["rmmt_daq"].kill9()
            kills += 1
            op.status = None                                        # wait for the new daemon
            clock.sleep(rnd.uniform(0.0, 2.4))
            # time stands still while the new daemon starts (its python start-up and
            # imports, wall time; Stack.start_daq holds it through sim.clockhold): the
            # scan goes on where it stopped, not some 40 simulated seconds of the others later
            stack.start_daq()
        th.join(400)
        assert not th.is_alive(), "scan did not finish"
    finally:
        codes, = stop_together([stack])
    assert result.get("ok"), result.get("error")
    assert kills == 20, f"only {kills} kills before the scan ended"
    # no time lost to a start-up: only what the master granted before the hold's first
    # ack reached it (its lookahead and slack, more on a loaded machine: 0.12 s beside two
    # CPU hogs), against 11-32 s a restart without the hold
    assert len(stack.held_s) == 20 and max(stack.held_s) <= 1.0, stack.held_s
    assert codes["rmmt_daq"] == 0
    db = sqlite3.connect(stack.dataset)
    assert db.execute("PRAGMA integrity_check").fetchone()[0] == "ok"
    rows = db.execute("SELECT box_scan, tile_x, tile_y, heading_deg, counts_left, counts_right, "
                      "generated_left, generated_right FROM samples ORDER BY id").fetchall()
    assert [(x, y) for _, x, y, *_ in rows] == tiles                # every tile once, in order
    per = db.execute("SELECT COUNT(*) FROM readings GROUP BY sample_id").fetchall()
    assert set(per) == {(72,)}
    reports = {r["scan"]: r for r in map(json.loads, (tmp_path / "sim_report.jsonl").read_text().splitlines())}
    for box_scan, x, y, h, cl, cr, gl, gr in rows:
        rep = reports[box_scan]
        assert tuple(rep["tmapr_tile"]) == (x, y) and rep["tmapr_heading_deg"] == h
        assert rep["true_tile"] == [x, y]
        assert (cl, cr) == tuple(rep["counts"]) == (gl, gr)
    summary = json.loads((tmp_path / "sim_summary.json").read_text())
    assert summary["decoder"]["left"]["illegal"] == summary["decoder"]["right"]["illegal"] == 0
    assert op.resumes >= 1 and stack.daq_starts == 21
    clk = json.loads((tmp_path / "sim_clock_summary.json").read_text())
    assert clk["max_lag_s"] <= clk["lookahead_s"] and clk["sim_s"] > 100, clk
    # every killed daemon was dropped, and none held time after: its pid gone (or, on a
    # starved machine, its silence noticed first, before it was killed)
    last_drop = {int(d["name"].rsplit("[", 1)[1].rstrip("]")): d["why"] for d in clk["dropped"]}
    for pid in killed:
        why = last_drop.get(pid, "")
        assert why == "process gone" or why.startswith("silent"), (pid, clk["dropped"])
    res = subprocess.run([sys.executable, "-m", "onboard.rmmt_daq", "info", str(stack.dataset), "--json"],
                         capture_output=True, text=True, env=stack.env)
    info = json.loads(res.stdout)
    assert info["samples"] == len(tiles) and info["pending"] is None and info["integrity"] == "ok"
