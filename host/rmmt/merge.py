"""Several scanners' datasets merged into one: one dataset, hence one map and one report.

Every source is a dataset of the acquisition daemon on the same layout (a dataset of
another layout is refused). Each source's scans become scans of the merged dataset named
``NAME@R<robot id>``, their samples copied in the order taken, with their 72 readings
(the settled-value estimate runs per scan in that order, so it sees each cart's own
sequence; two scans of one name and robot, a scan and its top-up in two files for
instance, stay two: the second is ``NAME@R<id>#2``). A tile with a current sample in
more than one source (a dead scanner's last tile, registered just before it died and not
seen done by the host, scanned again by the scanner that took its tiles over or by the
top-up) keeps **the latest sample** (by its time), as the daemon's own re-scans do: the
later one was taken by a cart at rest after its full settle, in the room as it is now,
and within one dataset the daemon's ``current_samples`` keeps the latest too, so a
re-scan counts the same whether it went to the first dataset or to a new one. The
earlier ones are left out of the merged dataset and listed in the result
(``duplicates``: the tile, and the robot, dataset, scan and time of the kept and of each
dropped sample). The same file given twice is refused. The merged dataset's ``meta``
names the robots and the sources.
"""
from __future__ import annotations

import json
from pathlib import Path

from mrobot_common.layout import tile_name
from mrobot_common.rmmt_dataset import Dataset, DatasetError, Sample

RULE = ("a tile in several datasets keeps its latest sample (by time: the re-scan, e.g. the "
        "top-up's); the others are dropped")


class MergeError(Exception):
    """A dataset cannot be read or the output written."""


class MergeConfigError(MergeError):
    """What was asked cannot be merged: a dataset of another layout, one given twice."""


def _open(path, layout_name):
    try:
        ds = Dataset(path, create=False)
    except DatasetError as e:
        raise MergeError(str(e)) from None
    if ds.meta.get("layout") and ds.meta["layout"] != layout_name:
        ds.close()
        raise MergeConfigError(f"{path}: recorded on layout {ds.meta['layout']!r}, not {layout_name!r}")
    return ds


def _winners(sources) -> tuple[set, list]:
    """(dropped (source index, sample id)), duplicates) over the sources' current samples."""
    best: dict = {}
    seen: dict = {}
    for i, ds in enumerate(sources):
        for s in ds.samples(current_only=True):
            t = (s["tile_x"], s["tile_y"])
            seen.setdefault(t, []).append((s["utime"], i, s["id"], s["scan_id"]))
    dropped, dups = set(), []
    for t, lst in sorted(seen.items()):
        lst.sort()
        best[t] = lst[-1]
        if len(lst) > 1:
            dropped |= {(i, sid) for _, i, sid, _ in lst[:-1]}
            u, i, _, scan = lst[-1]
            dups.append({"tile": list(t), "tile_id": tile_name(*t),
                         "kept": {"source": i, "utime": u, "scan_id": scan},
                         "dropped": [{"source": i, "utime": u, "scan_id": sc}
                                     for u, i, _, sc in lst[:-1]]})
    return dropped, dups


def _sample(ds, row) -> Sample:
    rd = ds.readings(row["id"])
    return Sample((row["tile_x"], row["tile_y"]), row["tile_id"], row["heading_deg"], row["utime"],
                  (row["cart_x_m"], row["cart_y_m"], row["cart_theta_rad"]), row["box_scan"],
                  (row["counts_left"], row["counts_right"]),
                  (row["generated_left"], row["generated_right"]), row["settle_s"],
                  bool(row["premature"]), [v for _, v, _ in rd], [st for _, _, st in rd],
                  row["cmd_sender"], row["cmd_seq"])


def merge(paths: list, out, layout) -> dict:
    """Merge the datasets ``paths`` (one per scanner) recorded on ``layout`` into ``out``
    (created; it must not exist). Returns what was merged (tiles, sources, duplicates,
    free tiles of the layout missing)."""
    out = Path(out)
    if out.exists():
        raise MergeError(f"{out}: exists already (the merged dataset is written new)")
    seen = {}
    for p in paths:
        key = Path(p).resolve()
        if key in seen:
            raise MergeConfigError(f"{p}: given twice (as {seen[key]}); each dataset once (its scans, "
                             "a top-up's too, are all merged)")
        seen[key] = p
    sources = [_open(p, layout.name) for p in paths]
    try:
        dropped, dups = _winners(sources)
        robots = [ds.meta.get("robot_id", "?") for ds in sources]
        m = Dataset(out, robot_id=0, layout=layout.name, tile_m=layout.tile_m)
        with m.tx():
            m.db.execute("UPDATE meta SET value = ? WHERE key = 'robot_id'", (",".join(robots),))
            m.db.execute("INSERT INTO meta(key, value) VALUES ('merged_from', ?)",
                         (json.dumps([{"robot_id": r, "dataset": str(p)} for r, p in zip(robots, paths)]),))
        info, names = [], {}
        for i, ds in enumerate(sources):
            n = _copy(ds, m, i, robots[i], dropped, names)
            info.append({"robot_id": robots[i], "dataset": str(paths[i]), "samples_copied": n})
        tiles = {(s["tile_x"], s["tile_y"]) for s in m.samples(current_only=True)}
        integrity = m.integrity()
        m.close()
    finally:
        for ds in sources:
            ds.close()
    for d in dups:
        for e in [d["kept"], *d["dropped"]]:
            i = e.pop("source")
            e.update(robot_id=robots[i], dataset=str(paths[i]), scan=names[(i, e.pop("scan_id"))])
    missing = [t for t in layout.free_tiles() if tuple(t) not in tiles]
    return {"dataset": str(out), "layout": layout.name, "sources": info, "tiles": len(tiles),
            "free_tiles": len(layout.free_tiles()), "missing": [list(t) for t in missing],
            "missing_names": [tile_name(*t) for t in missing], "duplicates": dups, "rule": RULE,
            "integrity": integrity}


def _copy(ds, m, i, robot, dropped, names) -> int:
    """Source ``i``'s samples not ``dropped`` into ``m``, scan by scan (a merged scan's
    name made unique); ``names`` gets each source scan's name by (source, scan id)."""
    n = 0
    scans = ds.db.execute("SELECT id, name, started_utime, ended_utime FROM scans ORDER BY id").fetchall()
    rows = ds.samples(current_only=False)
    for sid, name, t0, t1 in scans:
        names[(i, sid)] = name
        mine = [r for r in rows if r["scan_id"] == sid and (i, r["id"]) not in dropped]
        if not mine:
            continue
        new_name, k = f"{name}@R{robot}", 1
        while m.db.execute("SELECT 1 FROM scans WHERE name = ?", (new_name,)).fetchone():
            k += 1
            new_name = f"{name}@R{robot}#{k}"
        new = m.open_scan(new_name, t0)["id"]
        for r in mine:
            m.add_sample(new, _sample(ds, r), {"seq": r["cmd_seq"], "robot_id": robot,
                                                "pose": [r["tile_x"], r["tile_y"], r["heading_deg"]],
                                                "source_sample": r["id"]})
            n += 1
        m.stop_scan(new, t1 if t1 is not None else mine[-1]["utime"])
    return n
