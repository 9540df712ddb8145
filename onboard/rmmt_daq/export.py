"""``python -m onboard.rmmt_daq export DATASET --csv OUT.csv`` and ``info DATASET``.

CSV: one row per tile and sensor, the current value of each tile (``--history``: every
sample, re-scans included, with ``current`` 1 on the latest). Columns::

    tile_x, tile_y, heading_deg, level, row, col, temperature_c, utime,
    cycles_left, cycles_right, tile_id, sensor, height_ft, status, settle_s,
    premature, sample_id, current

``temperature_c`` is empty where the sensor was not valid (``status`` says why: open,
over, under, implausible). ``cycles_left``/``cycles_right`` are the cumulative cycles
the box had counted at that tile's trigger (x4 counts / 4, CW positive as Table 5.1
names them). ``level`` 0..7 is 0.5..7.5 ft; ``row`` 0..2 front to back, ``col`` 0..2
left to right, facing ``heading_deg``. The file is written to a temporary name and
renamed, so a reader never sees half a file.
"""
from __future__ import annotations

import argparse
import csv
import json
import os
import sys

from mrobot_common.rmmt_dataset import Dataset, DatasetError

COLUMNS = ["tile_x", "tile_y", "heading_deg", "level", "row", "col", "temperature_c", "utime",
           "cycles_left", "cycles_right", "tile_id", "sensor", "height_ft", "status", "settle_s",
           "premature", "sample_id", "current"]


def _cycles(v: float) -> str:
    return str(int(v)) if float(v).is_integer() else f"{v:.2f}"


def rows(ds: Dataset, history: bool = False):
    current = {r["id"] for r in ds.samples(current_only=True)}
    for s in ds.samples(current_only=not history):
        for sensor, temp, status in ds.readings(s["id"]):
            level, row, col = sensor // 9, (sensor // 3) % 3, sensor % 3
            yield [s["tile_x"], s["tile_y"], s["heading_deg"], level, row, col,
                   "" if temp is None else f"{temp:.4f}", s["utime"], _cycles(s["cycles_left"]),
                   _cycles(s["cycles_right"]), s["tile_id"], sensor, level + 0.5, status,
                   f"{s['settle_s']:.3f}", s["premature"], s["id"], int(s["id"] in current)]


def write_csv(ds: Dataset, out: str, history: bool = False) -> int:
    tmp = f"{out}.tmp{os.getpid()}"
    n = 0
    with open(tmp, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(COLUMNS)
        for r in rows(ds, history):
            w.writerow(r)
            n += 1
    os.replace(tmp, out)
    return n


def _dataset_parser(command: str, description: str, epilog: str) -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog=f"python -m onboard.rmmt_daq {command}",
                                description=description, epilog=epilog)
    p.add_argument("dataset", metavar="DATASET.sqlite")
    return p


def _open_dataset(path: str) -> Dataset | None:
    """The existing dataset at ``path``, or None (the error printed) if it cannot be read."""
    try:
        return Dataset(path, create=False)
    except DatasetError as e:
        print(f"error: {e}", file=sys.stderr)
        return None


def build_parser() -> argparse.ArgumentParser:
    p = _dataset_parser("export", "Export an RMMT dataset: one CSV row per tile and sensor.",
                        "columns: " + ", ".join(COLUMNS) + ". exit codes: 0 done, "
                        "1 the dataset cannot be read or the file written, 2 usage")
    p.add_argument("--csv", required=True, metavar="OUT.csv")
    p.add_argument("--history", action="store_true",
                   help="every sample (re-scans too), not only each tile's current value")
    return p


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    ds = _open_dataset(args.dataset)
    if ds is None:
        return 1
    try:
        n = write_csv(ds, args.csv, args.history)
    except OSError as e:
        print(f"error: {args.csv}: {e}", file=sys.stderr)
        return 1
    finally:
        ds.close()
    print(f"{args.csv}: {n} rows ({n // 72} samples)")
    return 0


def info_parser() -> argparse.ArgumentParser:
    p = _dataset_parser("info", "What an RMMT dataset holds: scans, tiles, samples, "
                                "invalid readings, the command pending if any.",
                        "exit codes: 0, 1 unreadable dataset, 2 usage")
    p.add_argument("--json", action="store_true")
    return p


def info_main(argv=None) -> int:
    args = info_parser().parse_args(argv)
    ds = _open_dataset(args.dataset)
    if ds is None:
        return 1
    try:
        st = ds.state()
        out = dict(ds.counts(), integrity=ds.integrity(), meta=ds.meta, pose=st.pose,
                   scan=st.scan, pending=st.pending, last_done_seq=st.last_done_seq)
        scans = ds.db.execute("SELECT name, status, started_utime, ended_utime FROM scans").fetchall()
        out["scan_list"] = [dict(zip(("name", "status", "started_utime", "ended_utime"), s)) for s in scans]
    finally:
        ds.close()
    if args.json:
        print(json.dumps(out))
    else:
        print(f"{args.dataset}: {out['samples']} samples of {out['tiles']} tiles in {out['scans']} "
              f"scan(s); readings {out['readings_valid']} valid, {out['readings_invalid']} invalid; "
              f"integrity {out['integrity']}; cart at {out['pose']}; "
              f"pending {out['pending']['cmd'] if out['pending'] else 'nothing'}")
    return 0
