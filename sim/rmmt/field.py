"""A steady data-centre thermal field built from a layout (thesis Ch. 5.1, 5.4).

Air temperature ``T(x, y, z)`` in the floor frame (metres; ``z`` above the raised floor):

* **Under-floor plenum**: the CRAC units supply air at ``supply_c``; it warms by
  ``plenum_gradient_cpm`` per metre away from the nearest CRAC tile.
* **Room-level gradient**: the left edge of the room (x = 0) is ``left_right_c``
  warmer than the right edge, as the thesis's Southbury maps show (Fig. 5.17).
* **Perforated tiles and cold aisles** (free tiles in front of a rack inlet): plenum
  air near the floor, warming towards the top of the racks by ``recirculation_c``
  (hot exhaust recirculating over the racks) with a quadratic vertical profile;
  perforated tiles away from racks blend into room air above 3 ft.
* **Hot aisles** (free tiles behind a rack exhaust): the inlet temperature of the
  rack at that height plus ``rack_rise_c`` up to the rack top, mixing into the
  stratified room air above.
* **Elsewhere**: stratified room air ``room_c + stratification_cpft * (z_ft - 4)``.
* **Hotspots** from the layout's ``[[hotspot]]`` tables: Gaussian bumps of
  ``delta_c`` (``radius_tiles`` wide, 1.5 ft tall) centred on a tile and height.

Tile values per height plane (every 0.5 ft from 0 to the ceiling) are upsampled to
``up`` x ``up`` cells per tile and smoothed with a Gaussian of ``smooth_tiles`` (so
the field varies continuously inside a tile and across aisle boundaries), then
sampled trilinearly. The figures are a plausible model, not measurements (docs/rmmt.md).
"""
from __future__ import annotations

import numpy as np
from scipy import ndimage

from mrobot_common import layout as L

FT = L.FT_M

DEFAULTS = {
    "supply_c": 16.0,
    "plenum_gradient_cpm": 0.15,
    "left_right_c": 3.0,
    "rack_rise_c": 10.0,
    "recirculation_c": 5.0,
    "room_c": 23.0,
    "stratification_cpft": 0.6,
    "ceiling_ft": 10.0,
    "rack_height_ft": 7.0,
}


class ThermalField:
    def __init__(self, layout: L.Layout, params: dict | None = None, up: int = 4,
                 smooth_tiles: float = 0.45, dz_ft: float = 0.5):
        self.layout = layout
        p = dict(DEFAULTS)
        p.update(layout.thermal)
        p.update(params or {})
        self.params = p
        self.up = int(up)
        self.dz_ft = float(dz_ft)
        self.z_ft = np.arange(0.0, p["ceiling_ft"] + 1e-9, self.dz_ft)
        tiles = np.stack([self._tile_plane(z) for z in self.z_ft])          # (nz, ny, nx)
        fine = np.repeat(np.repeat(tiles, self.up, axis=1), self.up, axis=2)
        sigma = smooth_tiles * self.up
        self.planes = np.stack([ndimage.gaussian_filter(pl, sigma, mode="nearest") for pl in fine])
        self.cell_m = layout.tile_m / self.up

    # -- model per tile -----------------------------------------------------
    def _classes(self):
        lay = self.layout
        if not hasattr(self, "_cls"):
            cold = lay.cold_aisle_tiles()
            hot = lay.hot_aisle_tiles()
            inlet_of_back = {r.back: r.front for r in lay.racks()}
            self._cls = (cold, hot, inlet_of_back)
        return self._cls

    def _plenum(self) -> np.ndarray:
        """Under-floor supply temperature per tile, (ny, nx), gradients included."""
        if hasattr(self, "_plen"):
            return self._plen
        lay, p = self.layout, self.params
        ys, xs = np.mgrid[0:lay.ny, 0:lay.nx]
        cracs = lay.tiles(L.CRAC)
        if cracs:
            c = np.array(cracs, float)
            d = np.min(np.hypot(xs[..., None] - c[:, 0], ys[..., None] - c[:, 1]), axis=-1)
        else:
            d = np.full(xs.shape, max(lay.nx, lay.ny) / 2.0)
        plen = p["supply_c"] + p["plenum_gradient_cpm"] * d * lay.tile_m
        self._plen = plen + self._left_right()
        return self._plen

    def _left_right(self) -> np.ndarray:
        lay = self.layout
        xs = np.arange(lay.nx, dtype=float)
        frac = xs / max(1, lay.nx - 1)
        return np.broadcast_to(self.params["left_right_c"] * (1.0 - frac), (lay.ny, lay.nx))

    def _room(self, z_ft: float) -> np.ndarray:
        p = self.params
        return p["room_c"] + p["stratification_cpft"] * (z_ft - 4.0) + self._left_right()

    def _cold_aisle(self, plen, z_ft):
        p = self.params
        h = p["rack_height_ft"]
        zz = min(z_ft, h) / h
        above = max(0.0, z_ft - h)
        return plen + p["recirculation_c"] * zz * zz + above * 1.5

    def _tile_plane(self, z_ft: float) -> np.ndarray:
        lay, p = self.layout, self.params
        plen = self._plenum()
        room = self._room(z_ft)
        out = room.copy()
        cold, hot, inlet_of_back = self._classes()
        h = p["rack_height_ft"]
        for x, y in lay.tiles(L.PERFORATED):
            if (x, y) not in cold:                   # a lone perforated tile: cold plume
                w = np.exp(-z_ft / 3.0)
                out[y, x] = w * plen[y, x] + (1 - w) * room[y, x]
        for x, y in cold:
            out[y, x] = self._cold_aisle(plen[y, x], z_ft)
        for x, y in hot:
            fx, fy = inlet_of_back[(x, y)]
            inlet = self._cold_aisle(plen[fy, fx], z_ft) if lay.in_bounds(fx, fy) else room[y, x]
            if z_ft <= h:
                out[y, x] = inlet + p["rack_rise_c"]
            else:
                w = np.exp(-(z_ft - h) / 2.0)
                out[y, x] = w * (inlet + p["rack_rise_c"]) + (1 - w) * (room[y, x] + 0.5 * p["rack_rise_c"])
        for r in lay.racks():                          # inside a rack: between inlet and exhaust
            out[r.y, r.x] = (out[r.front[1], r.front[0]] if lay.in_bounds(*r.front) else room[r.y, r.x]) \
                + 0.5 * p["rack_rise_c"]
        for x, y in lay.tiles(L.CRAC):
            out[y, x] = room[y, x] + 2.0
        for s in lay.hotspots:
            ys, xs = np.mgrid[0:lay.ny, 0:lay.nx]
            d2 = (xs - s.x) ** 2 + (ys - s.y) ** 2
            out += s.delta_c * np.exp(-d2 / (2 * s.radius_tiles ** 2)) \
                * np.exp(-((z_ft - s.height_ft) ** 2) / (2 * 1.5 ** 2))
        return out

    # -- sampling -------------------------------------------------------------
    def temperature(self, x_m, y_m, z_m) -> np.ndarray:
        """Air temperature (degC) at floor-frame points; arrays broadcast."""
        x, y, z = np.broadcast_arrays(np.asarray(x_m, float), np.asarray(y_m, float),
                                      np.asarray(z_m, float))
        coords = np.stack([(z / FT) / self.dz_ft, y / self.cell_m - 0.5, x / self.cell_m - 0.5])
        flat = coords.reshape(3, -1)
        vals = ndimage.map_coordinates(self.planes, flat, order=1, mode="nearest")
        return vals.reshape(x.shape)

    def tile_profile(self, x: int, y: int, levels_ft=None) -> np.ndarray:
        """Temperatures at a tile's centre at the cart's 8 level heights (0.5..7.5 ft)."""
        cx, cy = self.layout.tile_center(x, y)
        lv = np.arange(0.5, 8.0, 1.0) if levels_ft is None else np.asarray(levels_ft, float)
        return self.temperature(np.full(lv.shape, cx), np.full(lv.shape, cy), lv * FT)
