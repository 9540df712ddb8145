"""The scan dataset on disk (written by the acquisition daemon, read by the host's maps and
reports and the replay tools, so it lives in mrobot_common): SQLite in WAL mode, one
transaction per registered tile.

Durability: ``journal_mode=WAL`` and ``synchronous=FULL`` (every commit is on disk when
it returns), so a crash or a power cut loses at most the tile in progress and never
corrupts what was committed. A sample, its 72 readings and the journal record that
completes its command are one transaction: a tile is registered exactly once or not
at all.

Tables (docs/rmmt.md, "Dataset"):

* ``meta(key, value)``: format version, robot id, layout, tile size.
* ``scans(id, name, started_utime, ended_utime, status)``: ``open``, ``stopped``.
* ``samples``: one row per registration (re-scans are new rows: history is kept):
  tile, heading, time, cart pose, the box's scan number and latched encoder counts
  (x4) and cycles (counts / 4, CW positive as Table 5.1 names them), the cycles the
  mimicker generated, the settle time, the command that caused it.
* ``readings(sample_id, sensor, temperature_c, status)``: 72 per sample; a
  CHECK makes ``temperature_c`` NULL unless ``status = 'ok'``: an open thermocouple
  can never be stored as a number.
* ``current_samples`` (view): the latest sample of each tile, the current value.
* ``journal(id, utime, kind, data)``: the floor anchor, command intents, completions,
  aborts, declared poses (JSON), so the daemon resumes where it stopped.
"""
from __future__ import annotations

import json
import sqlite3
from dataclasses import dataclass, field
from pathlib import Path

FORMAT = "mrobot-rmmt-dataset/1"
N_SENSORS = 72

SCHEMA = """
CREATE TABLE IF NOT EXISTS meta(key TEXT PRIMARY KEY, value TEXT NOT NULL);
CREATE TABLE IF NOT EXISTS scans(
    id INTEGER PRIMARY KEY,
    name TEXT NOT NULL UNIQUE,
    started_utime INTEGER NOT NULL,
    ended_utime INTEGER,
    status TEXT NOT NULL CHECK (status IN ('open', 'stopped')));
CREATE TABLE IF NOT EXISTS samples(
    id INTEGER PRIMARY KEY,
    scan_id INTEGER NOT NULL REFERENCES scans(id),
    tile_x INTEGER NOT NULL,
    tile_y INTEGER NOT NULL,
    tile_id TEXT NOT NULL,
    heading_deg INTEGER NOT NULL CHECK (heading_deg IN (0, 90, 180, 270)),
    utime INTEGER NOT NULL,
    cart_x_m REAL NOT NULL,
    cart_y_m REAL NOT NULL,
    cart_theta_rad REAL NOT NULL,
    box_scan INTEGER NOT NULL,
    counts_left INTEGER NOT NULL,
    counts_right INTEGER NOT NULL,
    cycles_left REAL NOT NULL,
    cycles_right REAL NOT NULL,
    generated_left INTEGER NOT NULL,
    generated_right INTEGER NOT NULL,
    settle_s REAL NOT NULL,
    premature INTEGER NOT NULL CHECK (premature IN (0, 1)),
    n_valid INTEGER NOT NULL CHECK (n_valid BETWEEN 0 AND 72),
    cmd_sender TEXT NOT NULL,
    cmd_seq INTEGER NOT NULL);
CREATE INDEX IF NOT EXISTS samples_by_tile ON samples(tile_x, tile_y, id);
CREATE TABLE IF NOT EXISTS readings(
    sample_id INTEGER NOT NULL REFERENCES samples(id),
    sensor INTEGER NOT NULL CHECK (sensor BETWEEN 0 AND 71),
    temperature_c REAL,
    status TEXT NOT NULL CHECK (status IN ('ok', 'open', 'over', 'under', 'implausible')),
    CHECK ((status = 'ok') = (temperature_c IS NOT NULL)),
    PRIMARY KEY (sample_id, sensor)) WITHOUT ROWID;
CREATE VIEW IF NOT EXISTS current_samples AS
    SELECT s.* FROM samples s
    WHERE s.id = (SELECT MAX(t.id) FROM samples t WHERE t.tile_x = s.tile_x AND t.tile_y = s.tile_y);
CREATE TABLE IF NOT EXISTS journal(
    id INTEGER PRIMARY KEY,
    utime INTEGER NOT NULL,
    kind TEXT NOT NULL CHECK (kind IN ('anchor', 'intent', 'done', 'aborted', 'pose', 'scan')),
    data TEXT NOT NULL);
"""


class DatasetError(Exception):
    """The dataset cannot be opened or is not one of ours."""


@dataclass
class Sample:
    tile: tuple[int, int]
    tile_id: str
    heading_deg: int
    utime: int
    cart_pose: tuple[float, float, float]
    box_scan: int
    counts: tuple[int, int]              # x4, CW positive, latched by the box
    generated: tuple[int, int]           # x4 the mimicker had produced
    settle_s: float
    premature: bool
    values: list                         # 72 floats or None
    status: list                         # 72 status strings
    cmd_sender: str = ""
    cmd_seq: int = 0

    @property
    def n_valid(self) -> int:
        return sum(1 for s in self.status if s == "ok")


@dataclass
class SessionState:
    """What the journal says about where the scan stands."""
    anchor: dict | None = None
    pose: tuple[int, int, int] | None = None    # tile x, tile y, heading deg
    base: tuple[float, float] | None = None     # mimicker base (forward space) at that pose
    state_seq: int | None = None                # arcosd R<id>_STATE seq at the last record
    pending: dict | None = None                 # an intent that neither completed nor aborted
    last_done_seq: int = -1
    sender_seqs: dict = field(default_factory=dict)
    scan: dict | None = None                    # the open scan (id, name) or None


class Dataset:
    def __init__(self, path, robot_id: int = 0, layout: str = "", tile_m: float = 0.6096,
                 create: bool = True):
        self.path = Path(path)
        if not create and not self.path.exists():
            raise DatasetError(f"{self.path}: no such dataset")
        try:
            if create:
                self.path.parent.mkdir(parents=True, exist_ok=True)
            self.db = sqlite3.connect(str(self.path), isolation_level=None, timeout=10.0)
            self.db.execute("PRAGMA journal_mode=WAL")
            self.db.execute("PRAGMA synchronous=FULL")
            self.db.execute("PRAGMA foreign_keys=ON")
            if create:
                self.db.executescript(SCHEMA)
            self._check_format(robot_id, layout, tile_m, create)
        except sqlite3.DatabaseError as e:
            raise DatasetError(f"{self.path}: not a usable dataset: {e}") from None

    def _check_format(self, robot_id, layout, tile_m, create):
        rows = dict(self.db.execute("SELECT key, value FROM meta").fetchall()) if self._has_meta() else {}
        if not rows:
            if not create:
                raise DatasetError(f"{self.path}: not an RMMT dataset (no meta table)")
            rows = {"format": FORMAT, "robot_id": str(robot_id), "layout": layout,
                    "tile_m": repr(tile_m)}
            with self.tx():
                self.db.executemany("INSERT INTO meta(key, value) VALUES (?, ?)", rows.items())
            self.meta = rows
            return
        if rows.get("format") != FORMAT:
            raise DatasetError(f"{self.path}: format {rows.get('format')!r}, expected {FORMAT!r}")
        self.meta = rows

    def _has_meta(self) -> bool:
        return bool(self.db.execute(
            "SELECT 1 FROM sqlite_master WHERE type='table' AND name='meta'").fetchone())

    def tx(self):
        return _Tx(self.db)

    def close(self):
        try:
            self.db.close()
        except sqlite3.Error:
            pass

    # -- journal ----------------------------------------------------------
    def journal(self, kind: str, data: dict, utime: int):
        with self.tx():
            self._journal(kind, data, utime)

    def _journal(self, kind, data, utime):
        self.db.execute("INSERT INTO journal(utime, kind, data) VALUES (?, ?, ?)",
                        (int(utime), kind, json.dumps(data)))

    def open_scan(self, name: str, utime: int) -> dict:
        with self.tx():
            row = self.db.execute("SELECT id, status FROM scans WHERE name = ?", (name,)).fetchone()
            if row is None:
                cur = self.db.execute("INSERT INTO scans(name, started_utime, status) VALUES (?, ?, 'open')",
                                      (name, int(utime)))
                sid = cur.lastrowid
            else:
                sid = row[0]
                self.db.execute("UPDATE scans SET status = 'open', ended_utime = NULL WHERE id = ?", (sid,))
            self.db.execute("UPDATE scans SET status = 'stopped', ended_utime = ? "
                            "WHERE status = 'open' AND id != ?", (int(utime), sid))
            self._journal("scan", {"id": sid, "name": name, "open": True}, utime)
        return {"id": sid, "name": name}

    def stop_scan(self, scan_id: int, utime: int):
        with self.tx():
            self.db.execute("UPDATE scans SET status = 'stopped', ended_utime = ? WHERE id = ?",
                            (int(utime), scan_id))
            self._journal("scan", {"id": scan_id, "open": False}, utime)

    # -- samples ---------------------------------------------------------------
    def add_sample(self, scan_id: int, s: Sample, done: dict) -> int:
        """Register one tile and complete its command, in one transaction."""
        if len(s.values) != N_SENSORS or len(s.status) != N_SENSORS:
            raise ValueError(f"a sample needs {N_SENSORS} readings")
        with self.tx():
            cur = self.db.execute(
                "INSERT INTO samples(scan_id, tile_x, tile_y, tile_id, heading_deg, utime, cart_x_m, "
                "cart_y_m, cart_theta_rad, box_scan, counts_left, counts_right, cycles_left, "
                "cycles_right, generated_left, generated_right, settle_s, premature, n_valid, "
                "cmd_sender, cmd_seq) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
                (scan_id, s.tile[0], s.tile[1], s.tile_id, s.heading_deg, int(s.utime), *map(float, s.cart_pose),
                 s.box_scan, s.counts[0], s.counts[1], s.counts[0] / 4.0, s.counts[1] / 4.0,
                 s.generated[0], s.generated[1], float(s.settle_s), int(s.premature), s.n_valid,
                 s.cmd_sender, int(s.cmd_seq)))
            sid = cur.lastrowid
            self.db.executemany(
                "INSERT INTO readings(sample_id, sensor, temperature_c, status) VALUES (?, ?, ?, ?)",
                [(sid, i, (float(v) if st == "ok" else None), st)
                 for i, (v, st) in enumerate(zip(s.values, s.status))])
            self._journal("done", dict(done, sample_id=sid), s.utime)
        return sid

    # -- reading back -------------------------------------------------------
    def state(self) -> SessionState:
        st = SessionState()
        for kind, text in self.db.execute("SELECT kind, data FROM journal ORDER BY id"):
            d = json.loads(text)
            if kind == "anchor":
                st.anchor = d
                st.pose = tuple(d["pose"])
                st.base = tuple(d["base"]) if d.get("base") is not None else None
                st.state_seq = d.get("state_seq")
                st.pending = None
            elif kind == "intent":
                st.pending = d
                sender = d.get("sender", "")
                st.sender_seqs[sender] = max(st.sender_seqs.get(sender, -1), d["seq"])
            elif kind in ("done", "aborted", "pose"):
                if "pose" in d:
                    st.pose = tuple(d["pose"])
                if d.get("base") is not None:
                    st.base = tuple(d["base"])
                if d.get("state_seq") is not None:
                    st.state_seq = d["state_seq"]
                if kind == "done":
                    st.last_done_seq = d.get("seq", st.last_done_seq)
                if st.pending is not None and d.get("seq") == st.pending.get("seq"):
                    st.pending = None
            elif kind == "scan":
                st.scan = {"id": d["id"], "name": d.get("name", "")} if d.get("open") else None
        if st.scan is not None:
            row = self.db.execute("SELECT name FROM scans WHERE id = ?", (st.scan["id"],)).fetchone()
            st.scan["name"] = row[0] if row else st.scan["name"]
        return st

    def counts(self) -> dict:
        q = self.db.execute
        return {"samples": q("SELECT COUNT(*) FROM samples").fetchone()[0],
                "tiles": q("SELECT COUNT(*) FROM (SELECT DISTINCT tile_x, tile_y FROM samples)").fetchone()[0],
                "scans": q("SELECT COUNT(*) FROM scans").fetchone()[0],
                "readings_valid": q("SELECT COUNT(*) FROM readings WHERE status = 'ok'").fetchone()[0],
                "readings_invalid": q("SELECT COUNT(*) FROM readings WHERE status != 'ok'").fetchone()[0]}

    def integrity(self) -> str:
        return self.db.execute("PRAGMA integrity_check").fetchone()[0]

    def samples(self, current_only: bool = True) -> list[sqlite3.Row]:
        self.db.row_factory = sqlite3.Row
        try:
            table = "current_samples" if current_only else "samples"
            return self.db.execute(f"SELECT * FROM {table} ORDER BY id").fetchall()
        finally:
            self.db.row_factory = None

    def readings(self, sample_id: int) -> list[tuple]:
        return self.db.execute("SELECT sensor, temperature_c, status FROM readings WHERE sample_id = ? "
                               "ORDER BY sensor", (sample_id,)).fetchall()


class _Tx:
    def __init__(self, db):
        self.db = db

    def __enter__(self):
        self.db.execute("BEGIN IMMEDIATE")
        return self.db

    def __exit__(self, et, ev, tb):
        if et is None:
            self.db.execute("COMMIT")
        else:
            self.db.execute("ROLLBACK")
        return False
