"""A small rack-row room (a layout file) and a thermal field with hot spots placed on
purpose, written as an acquisition dataset in the daemon's own format
(mrobot_common.rmmt_dataset), for the map and report tests."""
from pathlib import Path

import numpy as np

from mrobot_common import layout as L
from mrobot_common.rmmt_dataset import Dataset, Sample

# picture rows 0-1 aisle (row 1: the cold aisle of row A, whose fronts face north),
# 2 rack row A, 3-4 hot aisle, 5 rack row B (fronts face south, row 6 its cold aisle),
# 6-7 aisle. Layout y = 7 - picture row.
ROWS, COLS = 8, 12
RACK_COLS = range(2, 10)
LAYOUT_TEXT = """\
name = "hotspots"
description = "two rack rows around a hot aisle"
[start]
heading_deg = 0
---
@...........
..::::::::..
..^^^^^^^^..
............
............
..vvvvvvvv..
..::::::::..
............
"""


def layout(tmp_path: Path) -> tuple[L.Layout, Path]:
    p = tmp_path / "hotspots.layout"
    p.write_text(LAYOUT_TEXT)
    return L.load(p), p


def base_temp(r, c, k):
    """Cold aisles ~19-24 C rising with height, hot aisle ~33-38 C, left warmer."""
    left = 1.5 * (COLS - 1 - c) / (COLS - 1)
    if r in (3, 4):
        return 33.0 + 0.6 * k + left
    return 19.0 + 0.5 * k + left


# (rack row, rack index, level) -> inlet temperature
HOT = {("A", 2, 5): 28.5, ("A", 2, 6): 30.0, ("A", 3, 6): 29.0,      # spot 1: A03/A04, 5.5-6.5 ft
       ("B", 6, 7): 33.5}                                              # spot 2: B07 at 7.5 ft
COLD = {("B", 0, 0): 16.5}                                             # over-cooled, not hot


def field(missing=(), open_tc=()):
    """{(row, col): (72 values or None, 72 statuses)} in the dataset's sensor order
    (sensor i = 9 level + 3 row + col)."""
    rng = np.random.default_rng(5)
    out = {}
    for r in range(ROWS):
        for c in range(COLS):
            if (r in (2, 5) and c in RACK_COLS) or (r, c) in missing:
                continue
            t = np.array([[[base_temp(r, c, k) for _ in range(3)] for _ in range(3)]
                          for k in range(8)]) + rng.normal(0, 0.05, (8, 3, 3))
            for (row, i, k), v in {**HOT, **COLD}.items():
                inlet_r = 1 if row == "A" else 6
                if (r, c) == (inlet_r, RACK_COLS[i]):
                    t[k] = v + rng.normal(0, 0.05, (3, 3))
            status = np.full((8, 3, 3), "ok", dtype=object)
            for tile, k, sr, sc in open_tc:
                if tile == (r, c):
                    status[k, sr, sc] = "open"
            vals = [float(v) if s == "ok" else None for v, s in zip(t.ravel(), status.ravel())]
            out[(r, c)] = (vals, list(status.ravel()))
    return out


def lagged(settled_values, times, settle_s, tau_s=2.6, trigger_s=2.0, latch_s=0.05):
    """What first-order sensors (``tau_s``) read, sample after sample, where the settled
    values are ``settled_values`` [samples, sensors] (NaN: no reading): the air changes as
    a step at the middle of each movement (last registration to this rest)."""
    a = np.asarray(settled_values, float)
    out = a.copy()
    for k in range(1, len(a)):
        latch0, latch1 = times[k - 1] - trigger_s + latch_s, times[k] - trigger_s + latch_s
        t_mid = 0.5 * (times[k - 1] + latch1 - latch_s - settle_s)
        e, g = np.exp(-(latch1 - latch0) / tau_s), np.exp(-(latch1 - t_mid) / tau_s)
        s = a[k] + (out[k - 1] - a[k - 1]) * e + (a[k - 1] - a[k]) * g
        out[k] = np.where(np.isfinite(s), s, a[k])
    return out


def write_dataset(path: Path, lay: L.Layout, missing=(), open_tc=(), rescans=()) -> Path:
    """The field as the daemon records it: one sample per tile (plus, for ``rescans``, an
    earlier sample 10 C off, so only the current value may be used), read by sensors of
    2.6 s time constant 3 s after each stop (:func:`lagged`)."""
    ds = Dataset(path, robot_id=0, layout=lay.name, tile_m=lay.tile_m)
    scan = ds.open_scan("hotspots", 1_000_000)
    rows = []
    for (r, c), (vals, status) in sorted(field(missing, open_tc).items()):
        versions = [[None if v is None else v + 10.0 for v in vals], vals] \
            if (r, c) in rescans else [vals]
        rows += [((r, c), v, status) for v in versions]
    times = [1.0 + (i + 1) * 8.0 for i in range(len(rows))]
    read = lagged([[np.nan if v is None else v for v in vals] for _, vals, _ in rows], times, 3.0)
    for seq, ((r, c), vals, status) in enumerate(rows, 1):
        x, y = lay.xy(r, c)
        v = [None if u is None else float(w) for u, w in zip(vals, read[seq - 1])]
        s = Sample(tile=(x, y), tile_id=L.tile_name(x, y), heading_deg=0,
                   utime=round(times[seq - 1] * 1e6), cart_pose=(*lay.tile_center(x, y), 0.0),
                   box_scan=seq, counts=(0, 0), generated=(0, 0), settle_s=3.0,
                   premature=False, values=v, status=status, cmd_sender="test", cmd_seq=seq)
        ds.add_sample(scan["id"], s, {"seq": seq, "sender": "test", "cmd": 1,
                                      "pose": [x, y, 0]})
    ds.close()
    return path
