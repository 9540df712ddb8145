"""``python -m host.replay export LOG --out DIR [--format csv|parquet|mcap]
[--channels REGEX] [--start S] [--end S]``: decoded messages for other tools.

- ``csv`` and ``parquet``: one table per channel (``DIR/<CHANNEL>.csv|.parquet``), one
  row per message, columns flattened from the registry type (:mod:`host.replay.schema`):
  ``log_time_s`` (seconds after the log's first record), ``log_utime_us`` (the recorder's
  timestamp), then the message fields with their units in their names (``utime_us``,
  ``x_m``, ``covariance_0`` ...). Parquet is written with pyarrow in row groups, typed by
  the LCM field types, so pandas, polars and DuckDB open it directly. CSV holds the same
  values: floats with every digit, booleans ``true``/``false``, byte arrays in hex,
  variable-size arrays as JSON lists.
- ``mcap``: one ``DIR/<log name>.mcap`` (:mod:`host.replay.mcapx`): every channel as JSON
  with its JSON Schema, plus Foxglove's well-known schemas (poses, the team scene, camera
  images, frame transforms), so the run opens in Foxglove with a 3-D view and plots.

``--start``/``--end`` are seconds after the log's first record (the reader seeks; it does
not read what comes before). Unknown channels and undecodable messages are skipped and
counted. Memory stays bounded on any log size (tables are flushed in row groups).
"""
from __future__ import annotations

import csv
import json
import os
import sys
import time
from pathlib import Path

from mrobot_common import channels, cliargs
from host.replay import logread, schema
from host.replay.errors import UsageError

LEAD = (schema.Column("log_time_s", "float", "double"),
        schema.Column("log_utime_us", "int", "int64_t"))
ROW_GROUP = 8192                 # rows per Parquet row group and channel (at most)
GROUP_BYTES = 4 << 20            # ... and at most about this much memory (camera frames)
BUFFER_BYTES = 32 << 20          # held across channels before everything is flushed


class Progress:
    """One stderr line every few seconds on long work."""

    def __init__(self, total_bytes: int, label: str, every_s: float = 2.0, stream=None):
        self.total, self.label, self.every = max(total_bytes, 1), label, every_s
        self.stream = stream or sys.stderr
        self.t0 = self.last = time.monotonic()

    def update(self, position: int):
        now = time.monotonic()
        if now - self.last >= self.every:
            self.last = now
            print(f"{self.label}: {100.0 * position / self.total:5.1f} % "
                  f"({position / 1e6:.0f} of {self.total / 1e6:.0f} MB, {now - self.t0:.0f} s)",
                  file=self.stream, flush=True)


def _csv_value(v, kind):
    if kind == "bool":
        return "true" if v else "false"
    if kind == "float":
        return repr(float(v))
    if kind == "bytes":
        return bytes(v).hex()
    if kind == "list":
        return json.dumps([schema.to_json(x) for x in v])
    return v


class CsvTables:
    def __init__(self, out: Path):
        self.out, self.files = out, {}

    def add(self, channel, cols, row):
        w = self.files.get(channel)
        if w is None:
            f = open(self.out / f"{channel}.csv", "w", newline="")
            w = self.files[channel] = (f, csv.writer(f), [c.kind for c in cols])
            w[1].writerow([c.name for c in cols])
        w[1].writerow([_csv_value(v, k) for v, k in zip(row, w[2])])

    def close(self) -> list[Path]:
        for f, _, _ in self.files.values():
            f.close()
        return [self.out / f"{ch}.csv" for ch in self.files]


_ARROW_INT = {"int8_t": "int8", "int16_t": "int16", "int32_t": "int32", "int64_t": "int64",
              "byte": "uint8"}


def arrow_type(col: schema.Column):
    import pyarrow as pa
    item = {"float": pa.float32(), "double": pa.float64(), "boolean": pa.bool_(),
            "string": pa.string()}.get(col.typename)
    if item is None and col.typename in _ARROW_INT:
        item = getattr(pa, _ARROW_INT[col.typename])()
    if col.kind == "bytes":
        return pa.binary()
    if col.kind == "list":
        return pa.list_(item)
    if col.kind == "json":
        return pa.string()
    return item


def _row_bytes(row) -> int:
    """What a buffered row costs as Python objects (a number ~32 bytes with its slot)."""
    n = 0
    for v in row:
        if isinstance(v, (bytes, str)):
            n += 50 + len(v)
        elif isinstance(v, (tuple, list)):
            n += 64 + 32 * len(v)
        else:
            n += 32
    return n


class ParquetTables:
    def __init__(self, out: Path):
        self.out, self.tables, self.buffered = out, {}, 0

    def add(self, channel, cols, row):
        t = self.tables.get(channel)
        if t is None:
            import pyarrow as pa
            sch = pa.schema([pa.field(c.name, arrow_type(c)) for c in cols])
            t = self.tables[channel] = {"schema": sch, "rows": [[] for _ in cols],
                                        "n": 0, "bytes": 0, "writer": None}
        for buf, v in zip(t["rows"], row):
            buf.append(v)
        t["n"] += 1
        size = _row_bytes(row)
        t["bytes"] += size
        self.buffered += size
        if t["n"] >= ROW_GROUP or t["bytes"] >= GROUP_BYTES:
            self._flush(channel, t)
        elif self.buffered >= BUFFER_BYTES:
            for ch, tt in self.tables.items():
                self._flush(ch, tt)

    def _flush(self, channel, t):
        if not t["n"]:
            return
        import pyarrow as pa
        import pyarrow.parquet as pq
        arrays = [pa.array(v, type=f.type) for v, f in zip(t["rows"], t["schema"])]
        batch = pa.Table.from_arrays(arrays, schema=t["schema"])
        if t["writer"] is None:
            t["writer"] = pq.ParquetWriter(self.out / f"{channel}.parquet", t["schema"],
                                           compression="zstd")
        t["writer"].write_table(batch)
        self.buffered -= t["bytes"]
        t["rows"] = [[] for _ in t["rows"]]
        t["n"] = t["bytes"] = 0

    def close(self) -> list[Path]:
        for ch, t in self.tables.items():
            self._flush(ch, t)
            t["writer"].close()
        return [self.out / f"{ch}.parquet" for ch in self.tables]


def export_tables(path, out, fmt="csv", channel_regex=None, start_s=None, end_s=None,
                  progress=True) -> dict:
    """Write one table per channel; returns a summary (files, rows per channel, skips)."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = logread.first_timestamp(path) or 0
    stats = logread.ReadStats()
    tables = CsvTables(out) if fmt == "csv" else ParquetTables(out)
    plans: dict[str, tuple] = {}
    rows: dict[str, int] = {}
    prog = Progress(os.path.getsize(path), f"export {fmt}") if progress else None
    start_us = None if start_s is None else t0 + round(start_s * 1e6)
    end_us = None if end_s is None else t0 + round(end_s * 1e6)
    skipped_unknown = 0
    try:
        for ev in logread.events(path, stats, channel_regex=channel_regex, start_us=start_us,
                                 end_us=end_us):
            if ev.msg is None:
                skipped_unknown += channels.lookup(ev.channel) is None
                continue
            plan = plans.get(ev.channel)
            if plan is None:
                cls = type(ev.msg)
                plan = plans[ev.channel] = (LEAD + schema.columns(cls), schema.flattener(cls))
            tables.add(ev.channel, plan[0], ((ev.utime - t0) / 1e6, ev.utime) + plan[1](ev.msg))
            rows[ev.channel] = rows.get(ev.channel, 0) + 1
            if prog is not None:
                prog.update(stats.position)
    finally:
        files = tables.close()
    return {"format": fmt, "files": [str(f) for f in files], "rows": rows,
            "undecodable": stats.decode_errors, "unknown_channel_events": skipped_unknown,
            "resyncs": stats.resyncs, "truncated": stats.truncated}


def check_regex(option: str, text: str) -> None:
    """UsageError naming ``option`` when ``text`` is not a regular expression."""
    import re
    try:
        re.compile(text)
    except re.error as e:
        raise UsageError(f"{option} {text!r}: not a regular expression ({e})") from None


def time_window(args):
    if args.start is not None and args.end is not None and args.end <= args.start:
        raise UsageError(f"--end {args.end:g} must be after --start {args.start:g}")
    if args.channels:
        check_regex("--channels", args.channels)
    return args.start, args.end


def register(sub):
    p = sub.add_parser("export", help="decoded messages to CSV, Parquet or MCAP",
                       description=__doc__.split("\n\n")[0] + "\n\n" + "\n\n".join(
                           __doc__.split("\n\n")[1:3]),
                       formatter_class=__import__("argparse").RawDescriptionHelpFormatter,
                       epilog="exit codes: 0 ok, 1 log unreadable or output not writable, "
                              "2 usage error")
    p.add_argument("log", help="LCM log file")
    p.add_argument("--out", required=True, metavar="DIR", help="output folder (created)")
    p.add_argument("--format", choices=("csv", "parquet", "mcap"), default="csv")
    add_window_args(p)
    p.add_argument("--quiet", action="store_true", help="no progress on stderr")
    p.set_defaults(func=run)


def add_window_args(p):
    p.add_argument("--channels", metavar="REGEX", default=None,
                   help="only channels this regex finds (re.search), e.g. '_STATE$|GROUND'")
    p.add_argument("--start", type=cliargs.nonneg_float, default=None, metavar="S",
                   help="from S seconds after the log's first record")
    p.add_argument("--end", type=cliargs.nonneg_float, default=None, metavar="S",
                   help="up to S seconds after the log's first record")


def run(args) -> int:
    start, end = time_window(args)
    if args.format == "mcap":
        from host.replay import mcapx
        res = mcapx.export_mcap(args.log, args.out, args.channels, start, end,
                                progress=not args.quiet)
    else:
        res = export_tables(args.log, args.out, args.format, args.channels, start, end,
                            progress=not args.quiet)
    n = sum(res["rows"].values())
    print(f"exported {n} messages of {len(res['rows'])} channel(s) to {args.out} "
          f"({args.format}: {len(res['files'])} file(s))")
    if res["undecodable"] or res["unknown_channel_events"]:
        print(f"skipped: {res['undecodable']} undecodable message(s), "
              f"{res['unknown_channel_events']} on channels without a registry type")
    return 0
