"""The dataset: durable transactions, history and current values, the journal the
daemon resumes from, the CSV export."""
from __future__ import annotations

import csv
import os
import signal
import sqlite3
import subprocess
import sys
import time

import pytest

from mrobot_common.rmmt_dataset import Dataset, DatasetError, Sample
from onboard.rmmt_daq.export import COLUMNS


def sample(tile=(1, 2), temp=20.0, open_=(), seq=1, utime=1_000_000):
    status = ["open" if i in open_ else "ok" for i in range(72)]
    values = [None if i in open_ else temp + i / 100 for i in range(72)]
    return Sample(tile=tile, tile_id="B3", heading_deg=90, utime=utime, cart_pose=(0.9, 1.5, 1.57),
                  box_scan=seq, counts=(4 * 582 * seq, -4 * 582 * seq), generated=(4 * 582 * seq, 0),
                  settle_s=3.0, premature=False, values=values, status=status, cmd_sender="t",
                  cmd_seq=seq)


def test_wal_and_full_sync(tmp_path):
    ds = Dataset(tmp_path / "d.sqlite")
    assert ds.db.execute("PRAGMA journal_mode").fetchone()[0] == "wal"
    assert ds.db.execute("PRAGMA synchronous").fetchone()[0] == 2          # FULL
    ds.close()


def test_rescans_keep_history_and_a_clear_current_value(tmp_path):
    ds = Dataset(tmp_path / "d.sqlite")
    scan = ds.open_scan("s", 1)
    ds.add_sample(scan["id"], sample((1, 2), 20.0, seq=1), {"seq": 1, "pose": [1, 2, 90]})
    ds.add_sample(scan["id"], sample((2, 2), 21.0, seq=2), {"seq": 2, "pose": [2, 2, 90]})
    ds.add_sample(scan["id"], sample((1, 2), 25.0, seq=3), {"seq": 3, "pose": [1, 2, 90]})
    assert ds.counts()["samples"] == 3 and ds.counts()["tiles"] == 2
    cur = {(r["tile_x"], r["tile_y"]): r["cmd_seq"] for r in ds.samples(current_only=True)}
    assert cur == {(1, 2): 3, (2, 2): 2}
    assert len(ds.samples(current_only=False)) == 3
    assert ds.state().last_done_seq == 3
    ds.close()


def test_an_open_thermocouple_cannot_be_stored_as_a_number(tmp_path):
    ds = Dataset(tmp_path / "d.sqlite")
    scan = ds.open_scan("s", 1)
    sid = ds.add_sample(scan["id"], sample(open_=(5, 6)), {"seq": 1})
    rows = {s: (t, st) for s, t, st in ds.readings(sid)}
    assert rows[5] == (None, "open") and rows[7][1] == "ok"
    ds.db.execute("DELETE FROM readings WHERE sample_id = ? AND sensor = 70", (sid,))
    with pytest.raises(sqlite3.IntegrityError, match="CHECK"):
        ds.db.execute("INSERT INTO readings VALUES (?, 70, 21.5, 'open')", (sid,))
    with pytest.raises(sqlite3.IntegrityError, match="CHECK"):
        ds.db.execute("INSERT INTO readings VALUES (?, 70, NULL, 'ok')", (sid,))
    bad = sample()
    bad.status[3] = "open"                       # a value where the status says open
    ds.add_sample(scan["id"], bad, {"seq": 2})   # the dataset stores NULL, not the value
    assert ds.db.execute("SELECT temperature_c FROM readings WHERE sensor = 3 AND sample_id = "
                         "(SELECT MAX(id) FROM samples)").fetchone()[0] is None
    ds.close()


def test_journal_gives_the_pending_command_and_the_pose(tmp_path):
    ds = Dataset(tmp_path / "d.sqlite")
    ds.journal("anchor", {"odo": [0, 0, 0], "floor": [1, 1, 0], "pose": [1, 1, 0], "base": [0, 0],
                          "state_seq": 7}, 1)
    scan = ds.open_scan("s", 1)
    ds.journal("intent", {"seq": 5, "sender": "op", "cmd": 1, "from": [1, 1, 0], "to": [2, 1, 0]}, 2)
    st = ds.state()
    assert st.pending["seq"] == 5 and st.pose == (1, 1, 0) and st.sender_seqs == {"op": 5}
    assert st.scan == {"id": scan["id"], "name": "s"}
    ds.add_sample(scan["id"], sample((2, 1), seq=5), {"seq": 5, "pose": [2, 1, 0], "base": [582, 582],
                                                       "state_seq": 90})
    st = ds.state()
    assert st.pending is None and st.pose == (2, 1, 0) and st.base == (582, 582) and st.state_seq == 90
    ds.journal("intent", {"seq": 6, "sender": "op", "cmd": 3, "from": [2, 1, 0], "to": [2, 1, 90]}, 3)
    ds.journal("aborted", {"seq": 6, "reason": "stop"}, 4)
    assert ds.state().pending is None and ds.state().pose == (2, 1, 0)
    ds.stop_scan(scan["id"], 5)
    assert ds.state().scan is None
    ds.close()


def test_not_a_dataset(tmp_path):
    p = tmp_path / "x.sqlite"
    p.write_bytes(b"not sqlite at all" * 100)
    with pytest.raises(DatasetError):
        Dataset(p)
    with pytest.raises(DatasetError, match="no such dataset"):
        Dataset(tmp_path / "none.sqlite", create=False)


def _export(path, out, *extra):
    return subprocess.run([sys.executable, "-m", "onboard.rmmt_daq", "export", str(path), "--csv",
                           str(out), *extra], capture_output=True, text=True)


def test_csv_export_one_row_per_tile_and_sensor(tmp_path):
    ds = Dataset(tmp_path / "d.sqlite")
    scan = ds.open_scan("s", 1)
    ds.add_sample(scan["id"], sample((1, 2), 20.0, open_=(13,), seq=1), {"seq": 1})
    ds.add_sample(scan["id"], sample((2, 2), 21.0, seq=2), {"seq": 2})
    ds.add_sample(scan["id"], sample((1, 2), 30.0, seq=3), {"seq": 3})
    ds.close()
    res = _export(tmp_path / "d.sqlite", tmp_path / "o.csv")
    assert res.returncode == 0, res.stderr
    rows = list(csv.DictReader(open(tmp_path / "o.csv")))
    assert list(rows[0]) == COLUMNS
    assert COLUMNS[:10] == ["tile_x", "tile_y", "heading_deg", "level", "row", "col", "temperature_c",
                            "utime", "cycles_left", "cycles_right"]
    assert len(rows) == 2 * 72                                  # current values only
    r = [x for x in rows if x["tile_x"] == "1" and x["sensor"] == "40"][0]
    assert (r["level"], r["row"], r["col"]) == ("4", "1", "1")
    assert float(r["temperature_c"]) == pytest.approx(30.40)   # the re-scan is current
    assert (r["cycles_left"], r["cycles_right"]) == ("1746", "-1746")
    res = _export(tmp_path / "d.sqlite", tmp_path / "h.csv", "--history")
    hist = list(csv.DictReader(open(tmp_path / "h.csv")))
    assert len(hist) == 3 * 72
    opened = [x for x in hist if x["sensor"] == "13" and x["sample_id"] == "1"][0]
    assert opened["temperature_c"] == "" and opened["status"] == "open" and opened["current"] == "0"


def test_export_and_info_errors(tmp_path):
    res = _export(tmp_path / "none.sqlite", tmp_path / "o.csv")
    assert res.returncode == 1 and "no such dataset" in res.stderr and "Traceback" not in res.stderr
    res = subprocess.run([sys.executable, "-m", "onboard.rmmt_daq", "export", "x.sqlite"],
                         capture_output=True, text=True)
    assert res.returncode == 2 and "--csv" in res.stderr


WRITER = r"""
import sys, time
from mrobot_common.rmmt_dataset import Dataset, Sample
ds = Dataset(sys.argv[1])
scan = ds.open_scan("crash", 1)
n = ds.counts()["samples"]
while True:
    n += 1
    s = Sample(tile=(n % 30, n // 30), tile_id="X", heading_deg=0, utime=n, cart_pose=(0, 0, 0),
               box_scan=n, counts=(n, -n), generated=(n, -n), settle_s=3.0, premature=False,
               values=[20.0 + n] * 72, status=["ok"] * 72, cmd_sender="w", cmd_seq=n)
    ds.add_sample(scan["id"], s, {"seq": n, "pose": [n % 30, n // 30, 0]})
    print(n, flush=True)
"""


def test_kill_9_while_writing_never_corrupts_or_half_writes(tmp_path, py_env):
    """A writer killed at random moments: every committed sample has all 72 readings,
    the journal agrees with the samples, the file passes the integrity check."""
    path = tmp_path / "crash.sqlite"
    import random
    rnd = random.Random(5)
    acked = 0
    for _ in range(6):
        p = subprocess.Popen([sys.executable, "-c", WRITER, str(path)], stdout=subprocess.PIPE, text=True,
                             env=py_env)
        line = p.stdout.readline()                # wait until it writes
        assert line
        time.sleep(rnd.uniform(0.05, 0.4))
        os.kill(p.pid, signal.SIGKILL)
        p.wait()
        rest = p.stdout.read().split()
        last = int(rest[-1]) if rest else int(line)
        acked = max(acked, last)
    ds = Dataset(path)
    assert ds.integrity() == "ok"
    c = ds.counts()
    assert c["samples"] >= acked                         # every acknowledged commit is there
    per = ds.db.execute("SELECT COUNT(*) FROM readings GROUP BY sample_id").fetchall()
    assert set(per) == {(72,)}
    assert ds.state().last_done_seq == c["samples"]
    ds.close()
