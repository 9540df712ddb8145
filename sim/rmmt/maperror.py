"""The thermal map's error against the simulator's true field, at the rack inlets.

The map is what ``python -m host.rmmt maps`` draws (``host.rmmt.thermal.load_scan``:
per tile and level, the mean of that level's valid sensors, as settled values
estimated from the sensors' first-order response, or the raw readings); the truth is
the simulated air (``sim.rmmt.field.ThermalField`` of the layout) averaged over the
same nine sensor positions of a cart standing on the tile centre (the 3 x 3 grid is
the same whichever way the cart faces). With ``bias`` (the simulated sensors' fixed
biases) also the error against what settled sensors read (air + bias): the part the
settle time and the estimate change.
"""
from __future__ import annotations

import numpy as np

from host.rmmt.thermal import LEVELS, Room, load_scan
from sim.rmmt.cart import FT, N_SENSORS, SPACING_M
from sim.rmmt.field import ThermalField

_OFF = np.array([-SPACING_M, 0.0, SPACING_M])


def truth(field: ThermalField, layout, x: int, y: int, bias=None) -> np.ndarray:
    """[8 levels]: the air (plus the level's mean bias) over the cart's sensor grid."""
    cx, cy = layout.tile_center(x, y)
    px, py = np.meshgrid(cx + _OFF, cy + _OFF)
    out = np.array([field.temperature(px, py, np.full(px.shape, (lv + 0.5) * FT)).mean()
                    for lv in range(LEVELS)])
    if bias is not None:
        out = out + np.asarray(bias, float).reshape(LEVELS, 9).mean(axis=1)
    return out


def inlet_tiles(layout) -> list[tuple[int, int]]:
    return sorted({r.front for r in layout.racks() if layout.is_free(*r.front)})


def map_error(dataset, layout, field_params=None, bias=None, estimate: bool = True,
              open_sensors=()) -> dict:
    """RMS and worst |map - truth| per level over the scanned rack-inlet tiles.
    ``open_sensors``: dead sensors (left out of the truth's bias mean as of the map's)."""
    room = Room.from_layout(layout)
    scan, _ = load_scan(dataset, room, estimate=estimate)
    field = ThermalField(layout, field_params)
    b = None
    if bias is not None:
        b = np.array(bias, float)
        b[list(open_sensors)] = np.nan
        b = np.where(np.isnan(b), np.nanmean(b.reshape(LEVELS, 9), axis=1).repeat(9), b)
    err = []
    for x, y in inlet_tiles(layout):
        rc = room.rc(x, y)
        if rc not in scan.temps:
            continue
        m = np.array([scan.level_value(rc, lv) for lv in range(LEVELS)])
        err.append(m - truth(field, layout, x, y, b))
    if not err:
        return {"tiles": 0, "levels": [], "rms_c": None, "worst_c": None}
    e = np.array(err)                                  # [tiles, levels]
    levels = []
    for lv in range(LEVELS):
        v = e[:, lv][np.isfinite(e[:, lv])]
        levels.append({"level_ft": lv + 0.5, "rms_c": round(float(np.sqrt(np.mean(v ** 2))), 3),
                       "worst_c": round(float(np.max(np.abs(v))), 3)})
    v = e[np.isfinite(e)]
    return {"tiles": len(err), "levels": levels, "rms_c": round(float(np.sqrt(np.mean(v ** 2))), 3),
            "worst_c": round(float(np.max(np.abs(v))), 3)}


def sim_bias(seed: int, bias_c: float = 2.2) -> np.ndarray:
    """The fixed sensor biases ``sim.rmmt`` draws for ``seed`` (sim.rmmt.world, cart.py)."""
    return np.random.default_rng([seed, 1]).uniform(-bias_c, bias_c, N_SENSORS)


def summary(dataset, layout, seed: int = 0, field_params=None, open_sensors=()) -> dict:
    """The demo's map-error figures: against the air, and against air + bias, for the
    estimated settled values and for the raw readings."""
    b = sim_bias(seed)
    out = {}
    for name, est in (("estimated", True), ("raw", False)):
        air = map_error(dataset, layout, field_params, None, est)
        settled = map_error(dataset, layout, field_params, b, est, open_sensors)
        out[name] = {"vs_air": air, "vs_settled_sensors": {k: settled[k] for k in ("rms_c", "worst_c")}}
    return out
