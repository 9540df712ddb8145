"""Process replay of the RMMT acquisition controller: a scan recorded on the in-process
rig (tests/data/replay/rmmt_scan.lcmlog) through RmmtDaemon in lockstep, the simulated
box and board driven from the log's ground truth (host/replay/rmmt_spec.py). The
reference check itself is test_replay_process.py's (spec ``rmmt_daq``)."""
from __future__ import annotations

import logging
import math
import sqlite3

import numpy as np
import pytest

import lcmtypes
from host.replay import logread, procreplay, rmmt_spec, specs
from onboard.rmmt_daq import mimicker

T = lcmtypes.tile_sample_t
S = lcmtypes.rmmt_status_t


@pytest.fixture(scope="module")
def replay(tmp_path_factory):
    """The replay once, its dataset kept: (outputs, dataset path, log records)."""
    work = tmp_path_factory.mktemp("rmmt-replay")
    built = []
    logger = logging.getLogger("host.replay.rmmt")
    seen = []
    handler = logging.Handler()
    handler.emit = seen.append
    logger.addHandler(handler)
    try:
        out = procreplay.run(rmmt_spec.rmmt_daq(workdir=work, harnesses=built), rmmt_spec.INPUT_LOG)
    finally:
        logger.removeHandler(handler)
    assert len(built) == 1
    return out, built[0].dataset_path, seen


def _decoded(outputs, channel, cls):
    return [cls.decode(o.data) for o in outputs if o.channel == channel]


def test_replay_reproduces_the_recorded_scan(replay):
    """The recorded run's own tile samples: the same tiles, headings and cart poses; times
    within 21 ms and temperatures within 0.05 degC (the replay starts the daemon at the
    first record, 20 ms after the rig booted it, and its pty reads land up to a ms
    apart; the sensors lag the air by 2.6 s)."""
    out, _, warnings = replay
    assert warnings == []                   # no pty byte ever went missing
    mine = _decoded(out, "R0_TILE_SAMPLE", T)
    rec = [ev.msg for ev in logread.events(rmmt_spec.INPUT_LOG, only={"TILE_SAMPLE"})]
    assert len(rec) == 8 and len(mine) == len(rec)
    assert [(m.tile_id, m.tile_col, m.tile_row, m.heading_rad) for m in mine] == \
        [(m.tile_id, m.tile_col, m.tile_row, m.heading_rad) for m in rec]
    for a, b in zip(mine, rec):
        assert (a.x_m, a.y_m) == pytest.approx((b.x_m, b.y_m), abs=1e-9)
        assert abs(a.utime - b.utime) < 21_000
        ta, tb = np.array(a.temperature_c), np.array(b.temperature_c)
        assert np.all(np.isfinite(ta)) and np.max(np.abs(ta - tb)) < 0.05
        assert (a.valid_mask_lo, a.valid_mask_mid, a.valid_mask_hi) == \
            (b.valid_mask_lo, b.valid_mask_mid, b.valid_mask_hi)
    last = _decoded(out, "R0_RMMT_STATUS", S)[-1]
    rec_last = [ev.msg for ev in logread.events(rmmt_spec.INPUT_LOG, only={"RMMT_STATUS"})][-1]
    for f in ("tiles_registered", "samples_recorded", "cmds_accepted", "cmds_rejected",
              "last_done_seq", "tile_x", "tile_y", "heading_deg", "box_cycles_left",
              "box_cycles_right", "pulse_mismatches", "scan_open", "errors"):
        assert getattr(last, f) == getattr(rec_last, f), f
    assert last.tiles_registered == 6 and last.pulse_mismatches == 0 and not last.scan_open


def test_replays_dataset_holds_what_it_published(replay):
    out, dataset, _ = replay
    mine = _decoded(out, "R0_TILE_SAMPLE", T)
    db = sqlite3.connect(dataset)
    rows = db.execute("SELECT id, tile_x, tile_y, heading_deg, utime, n_valid FROM samples "
                      "ORDER BY id").fetchall()
    assert [(x, y, h, u) for _, x, y, h, u, _ in rows] == \
        [(m.tile_col, m.tile_row, round(math.degrees(m.heading_rad)) % 360, m.utime) for m in mine]
    for (sid, *_), m in zip(rows, mine):
        vals = [v for (v,) in db.execute("SELECT temperature_c FROM readings WHERE sample_id = ? "
                                         "ORDER BY sensor", (sid,))]
        assert np.array_equal(np.float32(vals), np.float32(m.temperature_c))
    assert db.execute("PRAGMA integrity_check").fetchone()[0] == "ok"


def _changed(**kw):
    spec = rmmt_spec.rmmt_daq(**kw)
    ref = procreplay.read_log(specs.reference_log("rmmt_daq"))
    return procreplay.compare(spec, procreplay.run(spec, rmmt_spec.INPUT_LOG), ref)


def test_changed_table_5_1_cycles_are_caught(monkeypatch):
    """One tile = 583 cycles instead of Table 5.1's 582: the mimicker's snapped counts."""
    monkeypatch.setattr(mimicker, "CYCLES_PER_TILE", 583)
    rep = _changed()
    assert not rep.ok
    cols = {(d.channel, d.column) for d in rep.differences}
    assert ("R0_RMMT_STATUS", "box_cycles_left") in cols, rep.summary()
    assert ("R0_QUAD_CYCLES", "cycles_left") in cols, rep.summary()
    text = rep.summary()
    assert "outputs DIFFER" in text and "R0_QUAD_CYCLES #" in text and "!= reference" in text
    # 582 -> 583 at the first snapped tile move, nowhere before it
    first = min(d.t_s for d in rep.differences if d.channel == "R0_RMMT_STATUS")
    assert first > 5.0


def test_changed_settle_time_is_caught():
    rep = _changed(scan_overrides={"settle_s": 2.5})
    assert not rep.ok
    cols = {(d.channel, d.column) for d in rep.differences}
    assert ("R0_TILE_SAMPLE", "utime_us") in cols and ("R0_RMMT_STATUS", "last_settle_s") in cols
    d = next(d for d in rep.differences if (d.channel, d.column) == ("R0_TILE_SAMPLE", "utime_us"))
    assert d.index == 0 and 0.4e6 < d.reference - d.replay < 0.6e6      # triggered 0.5 s sooner
    assert str(d).startswith("R0_TILE_SAMPLE #0 at +") and "!= reference" in str(d)
