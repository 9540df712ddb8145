"""Thermal scan data on the floor grid, and the per-level maps (Fig. 5.17).

The room comes from a data-centre layout (:mod:`mrobot_common.layout`) and the
readings from the acquisition daemon's dataset (:mod:`mrobot_common.rmmt_dataset`,
read through its own reader):

- a :class:`Room` (:meth:`Room.from_layout`): the tile grid (``free``) and the racks,
  grouped in the layout's rack rows (named A, B, ... from the top of the picture;
  racks A01, A02, ... along the row), each with the heading its front (air inlet)
  faces;
- a :class:`Scan` (:func:`load_scan`): per tile, the current sample's 72
  temperatures in degrees C as ``[8, 3, 3]`` (sensor ``i = 9 level + 3 row + col``,
  level 0 = 0.5 ft ... level 7 = 7.5 ft above the floor) with a validity mask (an
  open or out-of-range thermocouple is stored as NULL and is never a number here).

The value of a tile at a level is the mean of that level's valid sensors; a tile
with no reading, or no valid sensor at that level, is *missing* and shown as
such, never interpolated.
"""
from __future__ import annotations

import csv
import string
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from mrobot_common.layout import tile_name

from . import settle
from .grid import HEADINGS_DEG, STEPS

LEVELS = 8
LEVELS_FT = tuple(0.5 + i for i in range(LEVELS))


@dataclass
class Rack:
    name: str
    tiles: list                  # (row, col), in order along the rack row
    front_deg: float             # heading the front (inlet) faces
    row_name: str = ""


@dataclass
class Room:
    free: np.ndarray             # bool [rows, cols]
    racks: list = field(default_factory=list)
    layout: object = None        # the Layout it was built from (tile names)

    @classmethod
    def from_layout(cls, lay) -> "Room":
        """Racks of the layout in its rack rows: rows named A, B, ... top to bottom of
        the picture (then left to right), racks numbered along the row."""
        rows = sorted(lay.rack_rows(), key=lambda rw: (-max(r.y for r in rw.racks),
                                                      min(r.x for r in rw.racks)))
        racks = []
        for n, rw in enumerate(rows):
            row_name = _row_name(n)
            along = sorted(rw.racks, key=lambda r: (r.x, -r.y))
            for i, r in enumerate(along):
                racks.append(Rack(f"{row_name}{i + 1:02d}", [lay.row_col(r.x, r.y)],
                                  r.face_deg, row_name))
        return cls(lay.free_array(), racks, lay)

    def rc(self, x: int, y: int) -> tuple[int, int]:
        return self.free.shape[0] - 1 - y, x

    def xy(self, rc) -> list[int]:
        """Layout tile [x, y] of picture tile (row, col)."""
        return [int(rc[1]), int(self.free.shape[0] - 1 - rc[0])]

    def name(self, rc) -> str:
        """Layout tile name of picture tile (row, col)."""
        r, c = rc
        y = self.free.shape[0] - 1 - r
        return tile_name(c, y) if c >= 0 and y >= 0 else f"({c},{y})"

    def rack_mask(self) -> np.ndarray:
        m = np.zeros(self.free.shape, bool)
        for rk in self.racks:
            for r, c in rk.tiles:
                m[r, c] = True
        return m


def _row_name(n: int) -> str:
    letters = string.ascii_uppercase
    return letters[n] if n < 26 else letters[n // 26 - 1] + letters[n % 26]


def front_tile(tile, front_deg, sign=1):
    dr, dc = STEPS[HEADINGS_DEG.index(int(front_deg) % 360)]
    return tile[0] + sign * dr, tile[1] + sign * dc


@dataclass
class Scan:
    temps: dict = field(default_factory=dict)    # (row, col) -> float [8, 3, 3]
    valid: dict = field(default_factory=dict)    # (row, col) -> bool [8, 3, 3]

    def add(self, tile, temps, valid=None):
        t = np.asarray(temps, float).reshape(LEVELS, 3, 3)
        v = np.isfinite(t) if valid is None else (np.asarray(valid, bool).reshape(LEVELS, 3, 3)
                                                   & np.isfinite(t))
        self.temps[tuple(tile)] = np.where(v, t, np.nan)
        self.valid[tuple(tile)] = v

    def level_value(self, tile, level) -> float:
        """Mean of the valid sensors of one level at one tile (NaN = missing)."""
        t = self.temps.get(tuple(tile))
        if t is None:
            return float("nan")
        v = self.valid[tuple(tile)][level]
        return float(t[level][v].mean()) if v.any() else float("nan")

    def level_grid(self, shape, level) -> np.ndarray:
        g = np.full(shape, np.nan)
        for tile in self.temps:
            if 0 <= tile[0] < shape[0] and 0 <= tile[1] < shape[1]:
                g[tile] = self.level_value(tile, level)
        return g


class ScanError(Exception):
    """The dataset cannot be read or does not belong to the layout."""


def load_scan(path, room: Room, estimate: bool = True) -> tuple[Scan, dict]:
    """The current sample of every tile of an acquisition dataset, on ``room``'s grid.
    ``estimate``: each reading replaced by the settled value estimated from the
    sensors' first-order response (:mod:`host.rmmt.settle`); else the raw readings.

    Returns the scan and what was read: samples, tiles, tiles off the layout's free
    floor (skipped and listed), the dataset's layout name and scan names."""
    from mrobot_common.rmmt_dataset import Dataset, DatasetError
    try:
        ds = Dataset(path, create=False)
    except DatasetError as e:
        raise ScanError(str(e)) from None
    try:
        lay_name = ds.meta.get("layout", "")
        want = getattr(room.layout, "name", "")
        if lay_name and want and lay_name != want:
            raise ScanError(f"{path}: recorded on layout {lay_name!r}, not {want!r}")
        values = sample_values(ds, estimate)
        scan = Scan()
        off = []
        for s in ds.samples(current_only=True):
            r, c = room.rc(s["tile_x"], s["tile_y"])
            if not (0 <= r < room.free.shape[0] and 0 <= c < room.free.shape[1]) \
                    or not room.free[r, c]:
                off.append([s["tile_x"], s["tile_y"]])
                continue
            t = values[s["id"]]
            scan.add((r, c), t, np.isfinite(t))
        info = {"dataset": str(path), "layout": lay_name, "samples": ds.counts()["samples"],
                "tiles": len(scan.temps), "off_layout": off, "settled_estimate": estimate,
                "scans": [n for (n,) in ds.db.execute("SELECT name FROM scans ORDER BY id")]}
    finally:
        ds.close()
    return scan, info


def sample_values(ds, estimate: bool = True) -> dict:
    """sample id -> its 72 readings (NaN where not ``ok``), every sample of the dataset;
    ``estimate``: the settled values (:func:`host.rmmt.settle.settled`, per scan, in the
    order taken)."""
    from mrobot_common.rmmt_dataset import N_SENSORS
    rows = ds.samples(current_only=False)
    vals = np.full((len(rows), N_SENSORS), np.nan)
    for i, s in enumerate(rows):
        for sensor, temp, status in ds.readings(s["id"]):
            if status == "ok" and temp is not None:
                vals[i, sensor] = temp
    if estimate and rows:
        scan_ids = np.array([s["scan_id"] for s in rows])
        for sid in np.unique(scan_ids):
            k = np.nonzero(scan_ids == sid)[0]
            vals[k] = settle.settled([rows[i]["utime"] / 1e6 for i in k],
                                     [rows[i]["settle_s"] for i in k], vals[k],
                                     poses=[(rows[i]["tile_x"], rows[i]["tile_y"], rows[i]["heading_deg"])
                                            for i in k])
    return {s["id"]: vals[i] for i, s in enumerate(rows)}


def colour_range(scan: Scan, shape) -> tuple[float, float]:
    vals = np.concatenate([scan.level_grid(shape, k).ravel() for k in range(LEVELS)])
    vals = vals[np.isfinite(vals)]
    if len(vals) == 0:
        return 15.0, 35.0
    return float(np.floor(vals.min())), float(np.ceil(vals.max()))


def write_level_csv(path: Path, room: Room, grid: np.ndarray) -> None:
    """One level as the layout's picture: a row per tile row y (top first), a column per
    x; degrees C with 2 decimals, ``rack``/``blocked``, empty = missing."""
    racks = room.rack_mask()
    ny = grid.shape[0]
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["y\\x"] + list(range(grid.shape[1])))
        for r in range(grid.shape[0]):
            cells = []
            for c in range(grid.shape[1]):
                if racks[r, c]:
                    cells.append("rack")
                elif not room.free[r, c]:
                    cells.append("blocked")
                else:
                    cells.append("" if not np.isfinite(grid[r, c]) else f"{grid[r, c]:.2f}")
            w.writerow([ny - 1 - r] + cells)


def _draw_room(ax, room: Room):
    from matplotlib.patches import Rectangle
    rows, cols = room.free.shape
    racks = room.rack_mask()
    for r in range(rows):
        for c in range(cols):
            if not room.free[r, c] and not racks[r, c]:
                ax.add_patch(Rectangle((c - 0.5, r - 0.5), 1, 1, color="#424242"))
    for rk in room.racks:
        for t in rk.tiles:
            ax.add_patch(Rectangle((t[1] - 0.5, t[0] - 0.5), 1, 1, facecolor="#9e9e9e",
                                   edgecolor="#212121", lw=0.6))
            fr, fc = front_tile(t, rk.front_deg)
            mx, my = (t[1] + fc) / 2, (t[0] + fr) / 2          # the front face's edge
            if fr == t[0]:
                ax.plot([mx, mx], [t[0] - 0.5, t[0] + 0.5], color="#1565c0", lw=2)
            else:
                ax.plot([t[1] - 0.5, t[1] + 0.5], [my, my], color="#1565c0", lw=2)
        if rk.tiles:
            r0, c0 = rk.tiles[0]
            ax.text(c0, r0, rk.name, ha="center", va="center", fontsize=5, color="#000")


def _tile_axes(ax, room: Room):
    """Axes in layout tile coordinates: x to the right, y up (row 0 of the picture on top)."""
    rows, cols = room.free.shape
    ax.set_xlim(-0.5, cols - 0.5)
    ax.set_ylim(rows - 0.5, -0.5)
    step = max(1, cols // 12)
    ax.set_xticks(range(0, cols, step))
    ys = list(range(rows - 1, -1, -max(1, rows // 10)))
    ax.set_yticks(ys)
    ax.set_yticklabels([str(rows - 1 - r) for r in ys])
    ax.set_xlabel("tile x (2 ft)")
    ax.set_ylabel("tile y (2 ft)")


def level_maps(room: Room, scan: Scan, out: Path, levels=range(LEVELS), vrange=None,
               dpi: int = 110, progress=None) -> list[Path]:
    """One PNG and one CSV per level, all on one colour scale (``vrange`` = (vmin, vmax),
    default: the scan's range); returns the PNGs."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Patch
    out.mkdir(parents=True, exist_ok=True)
    vmin, vmax = vrange or colour_range(scan, room.free.shape)
    cmap = plt.get_cmap("jet").with_extremes(bad=(0.0, 0.0, 0.0, 0.0))
    written = []
    for k in levels:
        g = scan.level_grid(room.free.shape, k)
        write_level_csv(out / f"level_{k}_{LEVELS_FT[k]:.1f}ft.csv", room, g)
        fig, ax = plt.subplots(figsize=(8, 6.5), dpi=dpi)
        missing = room.free & ~np.isfinite(g)
        ax.imshow(np.where(missing, 1.0, np.nan), cmap="Greys", vmin=0, vmax=4,
                  interpolation="nearest")
        rr, cc = np.nonzero(missing)
        ax.scatter(cc, rr, marker="x", s=12, color="#757575", lw=0.8)
        im = ax.imshow(np.where(room.free, g, np.nan), cmap=cmap, vmin=vmin, vmax=vmax,
                       interpolation="nearest")
        _draw_room(ax, room)
        _tile_axes(ax, room)
        where = f"{room.layout.name}: " if room.layout is not None else ""
        ax.set_title(f"{where}temperature at {LEVELS_FT[k]:.1f} ft above the floor")
        fig.colorbar(im, ax=ax, label="temperature [deg C]", shrink=0.8)
        ax.legend(handles=[Patch(facecolor="#9e9e9e", edgecolor="#212121", label="rack"),
                           Patch(facecolor="#1565c0", label="rack front (inlet)"),
                           Patch(facecolor="#eeeeee", edgecolor="#757575", label="missing (x)")],
                  loc="upper right", fontsize=7, framealpha=0.9)
        p = out / f"level_{k}_{LEVELS_FT[k]:.1f}ft.png"
        fig.tight_layout()
        fig.savefig(p)
        plt.close(fig)
        written.append(p)
        if progress:
            progress(p)
    return written


def inlet_face(room: Room, scan: Scan, row_name: str) -> tuple[list, np.ndarray]:
    """Racks of one row and their inlet temperatures [racks, levels] (NaN = missing)."""
    racks = [rk for rk in room.racks if rk.row_name == row_name]
    if not racks:
        raise ValueError(f"no rack row {row_name!r}; rows: "
                         f"{sorted({rk.row_name for rk in room.racks})}")
    vals = np.full((sum(len(rk.tiles) for rk in racks), LEVELS), np.nan)
    names = []
    i = 0
    for rk in racks:
        for t in rk.tiles:
            ft = front_tile(t, rk.front_deg)
            for k in range(LEVELS):
                vals[i, k] = scan.level_value(ft, k)
            names.append(rk.name)
            i += 1
    return names, vals


def inlet_face_3d(room: Room, scan: Scan, row_name: str, path: Path, vrange=None,
                  dpi: int = 110) -> Path:
    """A 3-D view of one rack row's inlet faces: position along the row x height,
    coloured by the inlet temperature on the maps' colour scale; missing = grey."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib import cm, colors
    names, vals = inlet_face(room, scan, row_name)
    vmin, vmax = vrange or colour_range(scan, room.free.shape)
    norm = colors.Normalize(vmin, vmax)
    n = len(names)
    X, Z = np.meshgrid(np.arange(n + 1), np.arange(LEVELS + 1))
    Y = np.zeros_like(X, dtype=float)
    fc = cm.jet(norm(np.nan_to_num(vals.T, nan=vmin)))
    fc[~np.isfinite(vals.T)] = (0.75, 0.75, 0.75, 1.0)
    fig = plt.figure(figsize=(9, 5), dpi=dpi)
    ax = fig.add_subplot(projection="3d")
    ax.plot_surface(X, Y, Z, facecolors=fc, shade=False, rstride=1, cstride=1,
                    edgecolor="#333", linewidth=0.3)
    ax.bar3d(np.arange(n), np.full(n, 0.02), np.zeros(n), 0.95, 1.5, LEVELS,
             color="#9e9e9e", alpha=0.15, shade=False)
    step = max(1, n // 12)
    ax.set_xticks(np.arange(0, n, step) + 0.5)
    ax.set_xticklabels(names[::step], fontsize=6)
    ax.set_xlabel("rack along the row")
    ax.set_zlabel("height [ft]")
    ax.set_zticks(range(LEVELS + 1))
    ax.set_zticklabels([f"{z:g}" for z in range(LEVELS + 1)])
    ax.set_yticks([])
    ax.view_init(elev=18, azim=-65)
    ax.set_title(f"Inlet faces of rack row {row_name}")
    fig.colorbar(cm.ScalarMappable(norm=norm, cmap="jet"), ax=ax, shrink=0.6,
                 label="inlet temperature [deg C]")
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)
    plt.close(fig)
    return path
