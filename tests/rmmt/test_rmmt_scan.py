"""The acquisition daemon with the real arcosd, the firmware simulator and the simulated
box and board, in one process on simulated time (sim.rmmt.rig)."""
from __future__ import annotations

import math
import sqlite3

import numpy as np
import pytest

import lcmtypes
from mrobot_common import auth, channels
from mrobot_common import rmmt_commands as cm
from onboard.rmmt_daq.scanner import ScanSettings
from sim.rmmt.rig import Rig
from sim.rmmt.script import serpentine

C = lcmtypes.rmmt_cmd_t
S = lcmtypes.rmmt_status_t
TILE4 = 4 * 582                       # x4 counts of one tile
TURN4 = 4 * 810


@pytest.fixture
def rig(tmp_path):
    r = Rig(tmp_path)
    r.world.decoder.left.keep_phases = r.world.decoder.right.keep_phases = True
    r.wait_ready()
    r.do(C.CMD_START, argument="test", timeout=5)
    yield r
    r.close()


def samples(r):
    db = sqlite3.connect(r.dataset_path)
    return db.execute("SELECT box_scan, tile_x, tile_y, heading_deg, counts_left, counts_right, "
                      "generated_left, generated_right, cmd_seq, settle_s, premature, id FROM samples "
                      "ORDER BY id").fetchall()


def test_serpentine_every_tile_once_and_the_box_agrees_with_every_sample(rig):
    cmds, tiles = serpentine(rig.layout, rig.start, 5, 2, first_turn="left")
    for code, fields in cmds:
        rig.do(code, **fields)
    rig.do(C.CMD_TURN_RIGHT)                          # facing +y on (2, 3) ...
    rig.do(C.CMD_BACKWARD)                            # ... back onto (2, 2): a re-scan
    rows = samples(rig)
    reg = [(x, y) for _, x, y, *_ in rows]
    assert reg == tiles + [(2, 2)]
    assert sorted(set(reg)) == sorted(tiles)          # every commanded tile, once (plus the re-scan)
    reports = {r["scan"]: r for r in rig.world.reports}
    for box_scan, x, y, h, cl, cr, gl, gr, *_ in rows:
        rep = reports[box_scan]
        assert tuple(rep["tmapr_tile"]) == (x, y) and rep["tmapr_heading_deg"] == h
        assert rep["true_tile"] == [x, y]
        assert (cl, cr) == (gl, gr) == tuple(rep["counts"])
    assert rig.status.pulse_mismatches == 0 and rig.status.tiles_registered == len(tiles)
    assert rig.status.samples_recorded == len(tiles) + 1
    dec = rig.world.decoder
    assert dec.left.illegal == dec.right.illegal == 0
    phases = dec.left.phase_errors + dec.right.phase_errors
    assert len(phases) > 10_000                       # measured from edge timestamps
    assert max(phases) < 45.0
    assert rig.world.node.underruns == 0
    # the published samples carry the same tiles, with NaN nowhere (all sensors valid)
    assert [(m.tile_col, m.tile_row) for m in rig.samples] == reg
    assert all(not any(math.isnan(v) for v in m.temperature_c) for m in rig.samples)


def _drained(r):
    r.run_until(lambda: r.daq.pulses.drained(r.clock.monotonic()), 20, "pulses played out")
    r.run(0.1)
    return np.array(r.world.decoder.counts)


@pytest.mark.parametrize("code,want", [(C.CMD_FORWARD, (TILE4, -TILE4)), (C.CMD_BACKWARD, (-TILE4, TILE4)),
                                       (C.CMD_TURN_LEFT, (0, -TURN4)), (C.CMD_TURN_RIGHT, (TURN4, 0))])
def test_table_5_1_exactly_at_the_box_for_each_movement(tmp_path, code, want):
    r = Rig(tmp_path, start=(4, 2, 0))              # room for two tiles either way
    try:
        r.wait_ready()
        r.do(C.CMD_START, argument="table", timeout=5)
        r.do(C.CMD_ACQUIRE)
        before = _drained(r)
        r.do(code)
        assert tuple(_drained(r) - before) == want
        r.do(code)                                    # and once more from where it ended
        assert tuple(_drained(r) - before) == tuple(2 * np.array(want))
    finally:
        r.close()


def _settle_error(tmp_path, settle):
    """Mean |reading - air| (bias removed, no noise) over moves between the open floor
    and a hot aisle; the board plays a tile's pulses in 0.29 s (2000 cycles/s) so the
    trigger can come early."""
    r = Rig(tmp_path / f"s{settle}", start=(4, 2, 90), scan=ScanSettings(settle_s=settle),
            sim_kw={"noise_c": 0.0}, dio_query="fd=1&rate=2000")
    try:
        r.wait_ready()
        r.do(C.CMD_START, argument="settle", timeout=5)
        for code in (C.CMD_ACQUIRE, C.CMD_FORWARD, C.CMD_BACKWARD, C.CMD_FORWARD):
            r.do(code)
        rows = samples(r)
        db = sqlite3.connect(r.dataset_path)
        reports = {rep["scan"]: rep for rep in r.world.reports}
        errs = []
        for box_scan, *_, sid in rows[1:]:
            vals = np.array([v for _, v in db.execute(
                "SELECT sensor, temperature_c FROM readings WHERE sample_id = ? ORDER BY sensor", (sid,))])
            errs.append(np.mean(np.abs(vals - r.world.sensors.bias - np.array(reports[box_scan]["air_c"]))))
        return float(np.mean(errs)), [bool(row[10]) for row in rows], [row[9] for row in rows]
    finally:
        r.close()


def test_a_reading_before_the_settle_time_is_flagged_and_measurably_off(tmp_path):
    early, flags_early, settle_early = _settle_error(tmp_path, 0.3)
    thesis, flags_thesis, settle_thesis = _settle_error(tmp_path, 3.0)
    long, _, _ = _settle_error(tmp_path, 10.0)
    assert all(flags_early) and not any(flags_thesis)
    assert 0.3 <= min(settle_early) and max(settle_early) < 1.5 and min(settle_thesis) >= 3.0
    # tau = 2.6 s: the lag leaves exp(-settle / tau) of the last change: 0.3 s -> ~90 %,
    # 3 s -> ~30 %, 10 s -> ~2 %
    assert early > 2 * thesis > 0
    assert thesis > 5 * long
    assert early > 0.5                                # degrees C: measurably wrong


def test_open_thermocouples_are_invalid_and_never_numbers(tmp_path):
    r = Rig(tmp_path, sim_kw={})
    r.world.box.open_sensors = {13, 50}
    r.world.box.open_prob = 0.05
    try:
        r.wait_ready()
        r.do(C.CMD_START, argument="open", timeout=5)
        for code in (C.CMD_ACQUIRE, C.CMD_FORWARD, C.CMD_FORWARD):
            r.do(code)
        db = sqlite3.connect(r.dataset_path)
        rows = db.execute("SELECT sensor, temperature_c, status FROM readings").fetchall()
        assert all(t is None for s, t, st in rows if s in (13, 50))
        assert all((st == "ok") == (t is not None) for s, t, st in rows)
        opened = {(rep["scan"], i) for rep in r.world.reports for i in rep["open"]}
        stored_open = {(bs, s) for bs, s in db.execute(
            "SELECT box_scan, sensor FROM readings JOIN samples ON samples.id = sample_id "
            "WHERE status = 'open'")}
        assert stored_open == opened and len(opened) > 6       # the intermittent ones too
        m = r.samples[-1]
        mask = (m.valid_mask_lo & 0xFFFFFFFF) | ((m.valid_mask_mid & 0xFFFFFFFF) << 32) | \
            ((m.valid_mask_hi & 0xFF) << 64)
        for i in range(72):
            assert bool(mask >> i & 1) == (not math.isnan(m.temperature_c[i]))
        assert math.isnan(m.temperature_c[13]) and not mask >> 13 & 1
    finally:
        r.close()


def test_malformed_box_replies_are_counted_retried_never_registered(tmp_path):
    r = Rig(tmp_path)
    r.world.box.garble_prob = 0.25
    try:
        r.wait_ready()
        r.do(C.CMD_START, argument="garble", timeout=5)
        for code in (C.CMD_ACQUIRE, C.CMD_FORWARD, C.CMD_FORWARD, C.CMD_FORWARD):
            r.do(code, timeout=120)
        assert r.world.box.garbled > 0
        assert r.status.box_replies_bad + r.daq.box.counters.timeouts >= 1
        assert r.status.box_retries >= 1
        db = sqlite3.connect(r.dataset_path)
        scans = {s["number"]: s["values"] for s in r.world.box.scans}
        for sid, box_scan in db.execute("SELECT id, box_scan FROM samples"):
            stored = [t for _, t in db.execute("SELECT sensor, temperature_c FROM readings WHERE "
                                               "sample_id = ? ORDER BY sensor", (sid,))]
            assert [f"{v:+.8E}" for v in stored] == scans[box_scan]   # exactly what the box scanned
        assert len(samples(r)) == 4
    finally:
        r.close()


@pytest.mark.parametrize("when", ["moving", "settling", "triggering", "turning"])
def test_crash_and_resume_in_process(tmp_path, when):
    """The daemon vanishes mid-command; a new one resumes it; one registration each."""
    r = Rig(tmp_path)
    try:
        r.wait_ready()
        r.do(C.CMD_START, argument="crash", timeout=5)
        r.do(C.CMD_ACQUIRE)
        code = C.CMD_TURN_LEFT if when == "turning" else C.CMD_FORWARD
        seq = r.send(code)
        state = {"moving": S.STATE_MOVING, "settling": S.STATE_SETTLING,
                 "triggering": S.STATE_TRIGGERING, "turning": S.STATE_TURNING}[when]
        r.run_until(lambda: r.status.state == state, 30, when)
        r.run(0.3)
        r.crash()
        r.run(1.5)
        r.status = None
        r.boot()
        r.wait_ready()
        assert r.status.resumable and r.status.state == S.STATE_PAUSED
        r.do(C.CMD_RESUME, timeout=60)
        r.run_until(lambda: r.status.last_done_seq >= seq and r.status.state == S.STATE_READY, 60, "resumed")
        r.do(C.CMD_FORWARD)
        rows = samples(r)
        want = [(2, 2), (3, 2), (4, 2)] if when != "turning" else [(2, 2), (2, 3)]
        assert [(x, y) for _, x, y, *_ in rows] == want
        reports = {rep["scan"]: rep for rep in r.world.reports}
        for box_scan, x, y, h, cl, cr, *_ in rows:
            assert tuple(reports[box_scan]["tmapr_tile"]) == (x, y) and reports[box_scan]["true_tile"] == [x, y]
            assert (cl, cr) == tuple(reports[box_scan]["counts"])
        assert r.world.decoder.left.illegal == r.world.decoder.right.illegal == 0
    finally:
        r.close()


def test_the_acceptance_function_refuses_and_counts(tmp_path):
    """Every operator command passes one acceptance function: the HMAC verifier of
    mrobot_common.auth (forged, altered, replayed, unknown-key, unsigned and late commands
    rejected and counted on R0_DAQ_AUTH), then robot id, command and the daemon's state."""
    key = tmp_path / "keys.toml"
    auth.write_keyring(key, auth.Keyring(key, {1: bytes(range(32)), 2: bytes(range(1, 33))}, 1))
    other = tmp_path / "other.toml"          # the same key ids, other secrets: a forger's file
    auth.write_keyring(other, auth.Keyring(other, {1: bytes(32)}, 1))
    stranger = tmp_path / "stranger.toml"    # a key id the daemon does not know
    auth.write_keyring(stranger, auth.Keyring(stranger, {7: bytes(range(2, 34))}, 7))
    r = Rig(tmp_path, key_file=key, start=(3, 3, 90))
    auth_status = []
    r.op_bus.subscribe(channels.channel("DAQ_AUTH", 0), lambda ch, m: auth_status.append(m),
                       lcmtypes.auth_status_t)
    forger, unknown = (auth.Signer("test", auth.KeySource(f, r.clock.monotonic), wall=r.clock.time,
                                   mono=r.clock.monotonic) for f in (other, stranger))
    try:
        r.wait_ready()
        ch = channels.channel("RMMT_CMD", 0)

        def build(code, seq, **kw):
            return cm.make(code, kw.pop("robot_id", 0), seq, sender="test", utime=r.clock.utime(), **kw)

        def publish(m):
            r.op_bus.publish(ch, m, stamp=False)
            r.run(0.2)
            return r.status

        def raw(code, seq, **kw):
            return publish(r.signer.sign(build(code, seq, **kw)))

        st = raw(C.CMD_ACQUIRE, 1)
        assert st.last_reject_seq == 1 and "no scan open" in st.last_reject_reason
        st = raw(C.CMD_START, 1, argument="acc")        # the refused seq may be sent again
        assert st.scan_open and st.cmds_accepted == 1
        assert raw(C.CMD_FORWARD, 2, robot_id=5).last_reject_reason.startswith("wrong robot")
        assert publish(build(C.CMD_FORWARD, 3)).last_reject_reason.startswith(
            "authentication: unsigned")
        assert publish(forger.sign(build(C.CMD_FORWARD, 3))).last_reject_reason.startswith(
            "authentication: bad_mac")                  # key id 1, but not our key 1
        altered = r.signer.sign(build(C.CMD_SET_TILE, 3, tile_x=3, tile_y=3, heading_deg=90))
        altered.tile_x = 2
        assert publish(altered).last_reject_reason.startswith("authentication: bad_mac")
        assert publish(unknown.sign(build(C.CMD_FORWARD, 3))).last_reject_reason.startswith(
            "authentication: unknown_key")
        held = r.signer.sign(build(C.CMD_TURN_LEFT, 3))     # signed now, delivered 5 s late
        r.run(5.0)
        raw(C.CMD_NOP, 3)
        assert publish(held).last_reject_reason.startswith("authentication: replayed")
        held = r.signer.sign(build(C.CMD_TURN_LEFT, 4))
        r.run(5.0)
        assert publish(held).last_reject_reason.startswith("authentication: stale")
        assert raw(99, 4).last_reject_reason.startswith("unknown command")
        st = raw(C.CMD_FORWARD, 6)                      # (3, 4) is a rack in the lab
        assert "rack" in st.last_reject_reason and st.last_reject_seq == 6
        assert raw(C.CMD_SET_TILE, 7, tile_x=3, tile_y=4, heading_deg=90).last_reject_reason.endswith(
            "not free floor in the layout")
        rejected = r.status.cmds_rejected
        assert rejected == 11 and r.daq.acceptance.by_reason["authentication"] == 6
        r.do(C.CMD_TURN_LEFT)                           # a duplicate of it is not run twice
        publish(r.signer.sign(build(C.CMD_TURN_LEFT, r.seq)))
        r.run(3.0)
        assert r.status.heading_deg == 180 and r.status.cmds_duplicate >= 1
        assert r.status.cmds_rejected == rejected
        r.run(1.1)
        a = auth_status[-1]
        assert a.receiver == "rmmt_daq" and a.mode == a.MODE_VERIFY and list(a.key_ids) == [1, 2]
        assert (a.bad_mac, a.unknown_key, a.replayed, a.stale, a.unsigned_rejected) == (2, 1, 1, 1, 1)
        assert a.accepted == r.daq.verifier.counters["accepted"] >= 8 and a.accepted_unsigned == 0
    finally:
        r.close()


def test_nudges_pause_resume_and_stop(rig):
    rig.do(C.CMD_ACQUIRE)
    c0 = _drained(rig)
    for code in (C.CMD_NUDGE_FORWARD, C.CMD_NUDGE_LEFT, C.CMD_NUDGE_RIGHT, C.CMD_NUDGE_BACKWARD):
        rig.do(code)
        assert rig.status.mode == S.MODE_NONE and rig.status.samples_recorded == 1
    c1 = _drained(rig)
    assert np.any(c1 != c0)                           # the nudges made pulses ...
    tm = rig.world.tmapr                              # ... that keep IBM's software on the tile
    assert rig.layout.tile_at(tm.x / 1000, tm.y / 1000) == (2, 2)
    assert abs(math.degrees(tm.th)) < 1.0
    assert (rig.status.tile_x, rig.status.tile_y, rig.status.heading_deg) == (2, 2, 0)
    rig.do(C.CMD_PAUSE, timeout=5)
    seq = rig.send(C.CMD_FORWARD)
    rig.run(5.0)
    assert rig.status.queue_depth == 1 and rig.status.last_done_seq < seq
    rig.do(C.CMD_RESUME, timeout=60)
    rig.run_until(lambda: rig.status.last_done_seq >= seq, 30, "forward after resume")
    seq = rig.send(C.CMD_FORWARD)
    rig.run_until(lambda: rig.status.state == S.STATE_MOVING, 10, "moving")
    rig.run(0.8)
    rig.do(C.CMD_STOP, timeout=5)
    rig.run(2.0)
    assert rig.status.state == S.STATE_IDLE and not rig.status.scan_open
    assert abs(rig.world.cart and rig.sim.fleet.v_true[0]) < 1.0          # mm/s: standing
    assert len(samples(rig)) == 2 and rig.status.last_aborted_seq == seq
    refused = rig.send(C.CMD_FORWARD)
    rig.run(0.5)
    assert rig.status.last_reject_seq == refused and "START" in rig.status.last_reject_reason


def test_the_slcan_adapter_path_in_process(tmp_path):
    r = Rig(tmp_path, via="slcan")
    try:
        r.wait_ready()
        assert r.daq.board.bus.__class__.__name__ == "slcanBus"
        r.do(C.CMD_START, argument="slcan", timeout=5)
        r.do(C.CMD_ACQUIRE)
        r.do(C.CMD_FORWARD)
        rep = r.world.reports[-1]
        assert tuple(rep["counts"]) == (TILE4, -TILE4) and rep["tmapr_tile"] == [3, 2]
        assert r.world.adapter.errors == 0 and r.world.adapter.frames_to_bus > 5
    finally:
        r.close()
