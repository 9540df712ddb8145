"""Pulse timing through the real daemon on the in-process rig: never a trigger before the
movement's pulses are out, a lost cycle stops the scan with a clear error instead of a
wrong count, and the board's underruns reach the daemon."""
from __future__ import annotations

import sqlite3

import lcmtypes
from onboard.rmmt_daq.scanner import ScanSettings
from sim.rmmt.rig import Rig

C = lcmtypes.rmmt_cmd_t
S = lcmtypes.rmmt_status_t


def _watch(r):
    """Record every edge the node plays and every rise of the trigger line."""
    edges, rises = [], []
    node = r.world.node
    on_words, on_trigger = node.on_words, node.on_trigger

    def words(w, t):
        edges.extend(t.tolist())
        on_words(w, t)

    def trigger(level, t):
        if level:
            rises.append(t)
        on_trigger(level, t)
    node.on_words, node.on_trigger = words, trigger
    return edges, rises


def test_the_trigger_never_comes_before_the_pulses_are_out(tmp_path):
    """No settle time: the trigger would come the moment the robot stops, 1.5 s before
    the tile's 582 cycles are out; the daemon waits for the box's counts instead."""
    r = Rig(tmp_path, scan=ScanSettings(settle_s=0.0, premature_below_s=0.0))
    try:
        edges, rises = _watch(r)
        r.wait_ready()
        r.do(C.CMD_START, argument="timing", timeout=5)
        for code in (C.CMD_ACQUIRE, C.CMD_FORWARD, C.CMD_TURN_LEFT, C.CMD_FORWARD, C.CMD_BACKWARD):
            r.do(code)
        assert len(rises) == 4 and len(edges) > 3 * 2 * 2328
        for t in rises:
            assert all(e < t for e in edges if e < t + 5.0), "an edge came after the trigger"
        db = sqlite3.connect(r.dataset_path)
        rows = db.execute("SELECT counts_left, counts_right, generated_left, generated_right "
                          "FROM samples").fetchall()
        assert all((cl, cr) == (gl, gr) for cl, cr, gl, gr in rows)
        assert [rep["counts"] for rep in r.world.reports][1:] == [
            [2328, -2328], [4656, -7896], [2328, -5568]]
        assert r.status.pulse_mismatches == 0 and r.world.broken == []
    finally:
        r.close()


def test_a_lost_cycle_stops_the_scan_before_the_trigger_with_a_clear_error(tmp_path):
    r = Rig(tmp_path)
    try:
        edges, rises = _watch(r)
        r.wait_ready()
        r.do(C.CMD_START, argument="lost", timeout=5)
        r.do(C.CMD_ACQUIRE)
        node = r.world.node
        handle = node.handle

        def lossy(cid, data, now):                # the node loses one cycle of the next move
            if cid == 0x310 and int.from_bytes(data[1:3], "little", signed=True) > 4:
                n = int.from_bytes(data[1:3], "little", signed=True) - 4
                data = data[:1] + n.to_bytes(2, "little", signed=True) + data[3:]
                node.handle = handle
            handle(cid, data, now)
        node.handle = lossy
        scans = len(r.world.reports)
        r.send(C.CMD_FORWARD)
        r.run_until(lambda: r.status is not None and r.status.state == S.STATE_ERROR, 60.0, "error")
        err = r.status.last_error
        assert "not triggering" in err and "2324,-2328" in err and "2328,-2328" in err
        assert len(r.world.reports) == scans and len(rises) == 1      # no trigger after the move
        assert r.status.pulse_mismatches == 1
    finally:
        r.close()
