"""The simulated thermal field (built from a layout) and the cart's thermocouples."""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from mrobot_common import layout as L
from sim.rmmt import cart
from sim.rmmt.field import ThermalField

REPO = Path(__file__).resolve().parents[2]
SOUTHBURY = L.load(REPO / "layouts" / "southbury.layout")


@pytest.fixture(scope="module")
def field():
    return ThermalField(SOUTHBURY)


def _mean_profile(f, tiles):
    return np.mean([f.tile_profile(x, y) for x, y in tiles], axis=0)


def test_cold_aisles_are_cooler_than_hot_aisles_at_rack_heights(field):
    cold = _mean_profile(field, SOUTHBURY.cold_aisle_tiles())
    hot = _mean_profile(field, SOUTHBURY.hot_aisle_tiles())
    rise = SOUTHBURY.thermal["rack_rise_c"]
    assert np.all(hot[:6] - cold[:6] > 0.6 * rise)         # 0.5 .. 5.5 ft
    assert np.all(np.diff(cold) > 0)                         # recirculation: warmer upwards


def test_supply_air_at_the_floor_of_the_cold_aisle(field):
    cold = _mean_profile(field, SOUTHBURY.cold_aisle_tiles())
    room = _mean_profile(field, [t for t in SOUTHBURY.free_tiles()
                                 if t not in SOUTHBURY.cold_aisle_tiles() | SOUTHBURY.hot_aisle_tiles()])
    assert cold[0] < room[0] - 2.0
    assert SOUTHBURY.thermal["supply_c"] < cold[0] < SOUTHBURY.thermal["supply_c"] + 6


def test_left_side_warmer_than_the_right_as_in_fig_5_17(field):
    """The thesis's maps: the left of the Southbury room runs warmer than the right."""
    left = [t for t in SOUTHBURY.free_tiles() if t[0] <= 6]
    right = [t for t in SOUTHBURY.free_tiles() if t[0] >= 19]
    for level in (0, 4):                                     # 0.5 ft and 4.5 ft (Fig. 5.17)
        assert _mean_profile(field, left)[level] > _mean_profile(field, right)[level] + 1.0


def test_a_hotspot_from_the_layout_shows_where_it_was_put():
    text = (REPO / "layouts" / "lab.layout").read_text().replace(
        "---", "[[hotspot]]\ntile = [9, 5]\nheight_ft = 4.5\ndelta_c = 8.0\n---")
    hot = ThermalField(L.parse(text, "hot.layout"))
    base = ThermalField(L.load(REPO / "layouts" / "lab.layout"))
    d = hot.tile_profile(9, 5) - base.tile_profile(9, 5)
    assert d[4] > 5.0 and d[4] == max(d)                      # at 4.5 ft
    assert np.all(np.abs(hot.tile_profile(1, 1) - base.tile_profile(1, 1)) < 0.5)


def test_field_is_continuous_inside_a_tile(field):
    x, y = SOUTHBURY.tile_center(10, 16)
    xs = x + np.linspace(-0.3, 0.3, 31)
    t = field.temperature(xs, np.full_like(xs, y), np.full_like(xs, 0.5 * 0.3048))
    assert np.max(np.abs(np.diff(t))) < 0.5


def test_sensor_geometry_and_order():
    px, py, pz = cart.sensor_positions(1.0, 2.0, 0.0)
    assert px[0] == pytest.approx(1.0 + 8 * 0.0254)           # row 0 = front
    assert py[0] == pytest.approx(2.0 + 8 * 0.0254)           # col 0 = left
    assert px[8] == pytest.approx(1.0 - 8 * 0.0254) and py[8] == pytest.approx(2.0 - 8 * 0.0254)
    assert pz[0] == pytest.approx(0.5 * 0.3048) and pz[71] == pytest.approx(7.5 * 0.3048)
    i = 9 * 4 + 3 * 1 + 2                                      # level 4, middle row, right
    assert (cart.LEVEL[i], cart.ROW[i], cart.COL[i]) == (4, 1, 2)
    qx, qy, _ = cart.sensor_positions(1.0, 2.0, math.pi / 2)  # facing +y: front is +y
    assert qy[0] == pytest.approx(2.0 + 8 * 0.0254) and qx[0] == pytest.approx(1.0 - 8 * 0.0254)


def test_first_order_lag_bias_and_noise(field):
    rng = np.random.default_rng(3)
    s = cart.CartSensors(field, rng, tau_s=2.6, bias_c=2.2, noise_c=0.0)
    assert np.all(np.abs(s.bias) <= 2.2) and np.std(s.bias) > 0.5
    a = (*SOUTHBURY.tile_center(10, 16), 0.0)                 # cold aisle
    b = (*SOUTHBURY.tile_center(10, 13), 0.0)                 # hot aisle
    s.set_pose(a, 0.0)
    s.set_pose(b, 10.0)                                        # moves at t = 10 s
    start, end = s.air(a), s.air(b)
    got = s.read(10.0 + 2.6) - s.bias
    frac = (got - start) / (end - start)
    assert frac == pytest.approx(np.full(72, 1 - math.exp(-1)), abs=1e-6)   # 63 % after tau
    late = s.read(10.0 + 30.0) - s.bias
    assert late == pytest.approx(end, abs=1e-3)
    n = cart.CartSensors(field, np.random.default_rng(4), noise_c=0.1, bias_c=0.0)
    n.set_pose(a, 0.0)
    r = np.array([n.read(1.0 + k) for k in range(50)])
    assert np.std(r - n.air(a)) == pytest.approx(0.1, rel=0.2)


def test_the_air_of_the_last_pose_is_kept_and_made_again_for_another(field):
    s = cart.CartSensors(field, np.random.default_rng(0))
    a, b = (2.0, 2.0, 0.3), (2.5, 1.0, -1.0)
    first = s.air(a)
    assert s.air(a) is first and not first.flags.writeable       # kept, and read-only
    assert np.array_equal(first, field.temperature(*cart.sensor_positions(*a)))
    other = s.air(b)
    assert other is not first
    assert np.array_equal(other, field.temperature(*cart.sensor_positions(*b)))
    assert np.array_equal(s.air(a), first)                        # made again for a
