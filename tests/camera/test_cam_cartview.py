"""The cart's camera view of a layout (sim.camera.cartview): what it shows depends on
where the cart stands and looks, as in the data centre."""
import math
from pathlib import Path

import numpy as np

from mrobot_common import layout as L
from sim.camera.cartview import COLOUR, CartView

LAB = Path(__file__).resolve().parents[2] / "layouts" / "lab.layout"


def _share(img, bgr, tol=45):
    """Share of pixels near a colour's hue (brightness varies with shading and fog)."""
    c = np.array(bgr, float)
    px = img.reshape(-1, 3).astype(float)
    n = np.linalg.norm(px, axis=1, keepdims=True) + 1e-9
    return float(np.mean(np.linalg.norm(px / n * np.linalg.norm(c) - c, axis=1) < tol))


def test_the_cold_aisle_shows_rack_fronts_the_open_floor_shows_tiles():
    lay = L.load(LAB)
    t = lay.tile_m
    view = CartView(lay)
    aisle = view.render((1.5 * t, 5.5 * t, 0.0))        # B6 looking +x along the cold aisle
    assert aisle.shape == (240, 320, 3) and aisle.std() > 25
    assert _share(aisle, COLOUR["front"]) > 0.15          # both rows' inlet faces
    backs = view.render((5.5 * t, 2.5 * t, math.pi / 2))  # F3 facing the backs of a row
    assert _share(backs, COLOUR["front"]) < 0.01          # a rack's back is not its front
    floor = view.render((2.5 * t, 2.5 * t, 0.0))          # C3 looking +x over open floor
    assert _share(floor, COLOUR["floor"], tol=20) > 0.15
    assert not np.array_equal(floor, aisle)


def test_the_view_turns_with_the_cart():
    lay = L.load(LAB)
    t = lay.tile_m
    view = CartView(lay)
    a = view.render((2.5 * t, 2.5 * t, 0.0))
    b = view.render((2.5 * t, 2.5 * t, math.pi))
    assert np.mean(np.abs(a.astype(int) - b.astype(int))) > 10
