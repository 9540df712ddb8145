"""A cart's samples from its dataset, for a console that starts (or restarts) in the
middle of a scan: the localisation window then shows every tile registered, not only
those heard since.

The dataset is the acquisition daemon's SQLite file (``rmmt_status_t.dataset_path``,
tables in docs/rmmt.md): readable here when the daemon runs on this machine (the
simulation, or a robot laptop that also runs the console). It is opened read-only
(``mode=ro``); the daemon keeps writing it (WAL).
"""
from __future__ import annotations

import math
import sqlite3
from pathlib import Path

N_LEVELS = 8
PER_LEVEL = 9


def levels_of(temps) -> list:
    """The 8 level means of 72 readings (NaN/None = not valid), as the page draws them."""
    out = []
    for k in range(N_LEVELS):
        vals = [v for v in temps[PER_LEVEL * k:PER_LEVEL * k + PER_LEVEL]
                if v is not None and math.isfinite(v)]
        out.append(round(sum(vals) / len(vals), 2) if vals else None)
    return out


def load_samples(path: str) -> list[dict]:
    """Every sample of the dataset at ``path`` in registration order, as the console's
    sample dicts (``tile``, ``tile_id``, ``heading_deg``, ``levels``, ``valid``, ``utime``).
    Raises OSError or sqlite3.Error when it cannot be read."""
    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"{path}: no such file on this machine")
    db = sqlite3.connect(f"{p.resolve().as_uri()}?mode=ro", uri=True, timeout=1.0)
    try:
        rows = db.execute("SELECT id, tile_x, tile_y, tile_id, heading_deg, utime, n_valid "
                          "FROM samples ORDER BY id").fetchall()
        temps: dict[int, list] = {}
        for sid, sensor, t in db.execute("SELECT sample_id, sensor, temperature_c FROM readings"):
            temps.setdefault(sid, [None] * (N_LEVELS * PER_LEVEL))[sensor] = t
    finally:
        db.close()
    return [{"n": i, "tile": [x, y], "tile_id": tid, "heading_deg": int(h) % 360,
             "levels": levels_of(temps.get(sid, [])), "valid": int(nv), "utime": int(ut)}
            for i, (sid, x, y, tid, h, ut, nv) in enumerate(rows)]
