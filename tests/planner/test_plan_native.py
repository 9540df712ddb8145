"""The native step kernel (dense and spatial candidate search) gives the numpy
reference's results: edges, forces, flags, depths, accelerations, integration."""
import itertools
import math

import numpy as np
import pytest

from host.planner import native, neighbours
from host.planner.controller import control, step_accelerations
from host.planner.dynamics import State, integrate
from host.planner.params import P3DX, Params
from host.planner.placement import hex_pack, place

pytestmark = pytest.mark.skipif(not native.available(), reason="no C compiler")

TOL = dict(rtol=1e-9, atol=1e-12)


def team(n, seed, spacing=1.2, speed=0.3):
    rng = np.random.default_rng(seed)
    m = int(math.ceil(math.sqrt(n)))
    g = np.array([(i % m, i // m) for i in range(n)], dtype=float) * spacing
    g += rng.uniform(-0.45, 0.45, g.shape) * spacing
    st = State.at_rest(g[:, 0], g[:, 1], rng.uniform(-math.pi, math.pi, n))
    st.vx[:] = rng.uniform(-speed, speed, n)
    st.vy[:] = rng.uniform(-speed, speed, n)
    st.om[:] = rng.uniform(-0.08, 0.08, n)
    return st


def edge_set(src, dst):
    return set(zip(src.tolist(), dst.tolist()))


def compare_controls(a, b):
    assert edge_set(a.src, a.dst) == edge_set(b.src, b.dst)
    assert len(a.src) == len(b.src)
    for k in ("fx", "fy", "ft"):
        np.testing.assert_allclose(getattr(a, k), getattr(b, k), **TOL, err_msg=k)
    for k in ("alert", "released", "depth"):
        np.testing.assert_array_equal(getattr(a, k), getattr(b, k), err_msg=k)
    if a.sense_pairs is None:
        assert b.sense_pairs is None
    else:
        assert edge_set(*a.sense_pairs) == edge_set(*b.sense_pairs)
    assert a.dropped == b.dropped


CONFIGS = list(itertools.product(["4.7", "4.8"], ["gabriel", "range"],
                                 ["none", "slowdown", "layered"],
                                 ["holonomic", "nonholonomic"]))


@pytest.mark.parametrize("law,nb,av,robot", CONFIGS)
def test_native_control_and_step_match_numpy(law, nb, av, robot):
    p = Params(law=law, neighbourhood=nb, avoidance=av, robot=robot, desired_distance_m=1.3)
    for seed, n in ((1, 7), (2, 40), (3, 90)):
        st = team(n, seed)
        r = np.full(n, 0.3)
        r[::3] = 0.1                                   # mixed P3-DX / AmigoBot sizes
        m = np.where(r > 0.2, 12.0, 3.0)
        inertia = 0.5 * m * r * r
        rel = np.random.default_rng(seed).random(n) < 0.3
        ref = control(st, p, r, released=rel, path="numpy")
        for path in ("dense", "spatial"):
            c = control(st, p, r, released=rel, path=path)
            compare_controls(ref, c)
            a_ref = step_accelerations(st, ref, m, inertia, p, path="numpy")
            a_nat = step_accelerations(st, c, m, inertia, p, path=path)
            for u, v in zip(a_ref, a_nat):
                np.testing.assert_allclose(u, v, **TOL)
            np.testing.assert_array_equal(ref.guard, c.guard)


@pytest.mark.parametrize("robot", ["holonomic", "nonholonomic"])
@pytest.mark.parametrize("rule,latch", [("distance", True), ("released", True),
                                        ("distance", False)])
def test_stepper_follows_numpy_for_many_steps(robot, rule, latch):
    """Whole cycles (control + guard + integration) from a dense start agree with the
    numpy reference step for step, including the guard's braking set."""
    p = Params(law="4.7", avoidance="layered", robot=robot, release_rule=rule,
               release_latch=latch)
    pl = hex_pack(30, 0.3, gap=0.01, rng=np.random.default_rng(4))
    st = State.at_rest(pl.x, pl.y, pl.theta)
    r, m, inertia = np.full(30, 0.3), np.full(30, 12.0), np.full(30, P3DX.inertia_kgm2)
    s = native.Stepper(st.x, st.y, st.th, st.vx, st.vy, st.om, r, m, inertia, p)
    released = None
    guarded = 0
    for k in range(60):
        c = control(st, p, r, released=released, depth_needed=(k == 0), path="numpy")
        released = c.released
        ax, ay, al, at = step_accelerations(st, c, m, inertia, p, path="numpy")
        integrate(st, ax, ay, al, at, p)
        s.step(depth_needed=(k == 0))
        np.testing.assert_array_equal(s.released.view(bool), c.released)
        np.testing.assert_array_equal(s.guard.view(bool), c.guard)
        guarded += int(c.guard.sum())
        for name in ("x", "y", "th", "vx", "vy", "om"):
            np.testing.assert_allclose(getattr(s, name), getattr(st, name), rtol=1e-9,
                                       atol=1e-10, err_msg=f"step {k} {name}")
    assert guarded > 0                     # the dense start exercises the guard


def test_batches_with_groups_and_invalid_robots():
    p = Params(law="4.8", avoidance="layered", robot="nonholonomic")
    sts = [team(25, s, spacing=2.0) for s in range(4)]
    st = State(*(np.concatenate([getattr(t, k) for t in sts]) for k in
                 ("x", "y", "th", "vx", "vy", "om")))
    group = np.repeat(np.arange(4), 25)
    valid = np.ones(100, dtype=bool)
    valid[[3, 40, 77]] = False
    st.x[55] = np.nan
    r = np.full(100, 0.3)
    ref = control(st, p, r, group=group, valid=valid, path="numpy")
    for path in ("dense", "spatial"):
        c = control(st, p, r, group=group, valid=valid, path=path)
        compare_controls(ref, c)
        assert c.dropped == 4
        assert not np.isin([3, 40, 55, 77], c.src).any()
        assert (group[c.src] == group[c.dst]).all()


def test_gabriel_against_brute_force_on_random_and_lattice_points():
    rng = np.random.default_rng(9)
    sets = [rng.uniform(0, 10, (60, 2)), rng.uniform(0, 3, (200, 2))]
    sq = np.array([(i, j) for i in range(8) for j in range(8)], dtype=float)   # cocircular
    sets.append(sq)
    hx = hex_pack(50, 0.3, gap=0.01, rng=rng)
    sets.append(np.column_stack([hx.x, hx.y]))
    p = Params(neighbourhood="gabriel", desired_distance_m=100.0)
    for pts in sets:
        brute = neighbours.gabriel_brute_force(pts)
        st = State.at_rest(pts[:, 0], pts[:, 1], np.zeros(len(pts)))
        for path in ("dense", "spatial"):
            c = control(st, p, np.full(len(pts), 0.01), path=path)
            got = {(a, b) for a, b in zip(c.src.tolist(), c.dst.tolist()) if a < b}
            assert got == brute, path


def test_spatial_grid_is_exact_at_the_range_boundary():
    """Pairs just inside / outside the range, and a batch of far-apart teams."""
    R = 2.6
    x = np.array([0.0, R - 1e-9, R + 1e-9, 0.0, 0.0])
    y = np.array([0.0, 0.0, 0.3, R * 0.999999, -R * 1.000001])
    st = State.at_rest(x, y, np.zeros(5))
    p = Params(neighbourhood="range", desired_distance_m=1.3)
    ref = control(st, p, np.full(5, 0.1), path="numpy")
    for path in ("dense", "spatial"):
        compare_controls(ref, control(st, p, np.full(5, 0.1), path=path))


def test_random_placement_teams_of_several_sizes():
    p = Params(law="4.7", avoidance="slowdown", robot="nonholonomic")
    rng = np.random.default_rng(5)
    for n, side in ((50, 5.0), (300, 12.0)):
        pl = place(n, 0.3, side, rng)
        st = State.at_rest(pl.x, pl.y, pl.theta)
        st.vx[:] = rng.uniform(-0.3, 0.3, n)
        r = np.full(n, 0.3)
        ref = control(st, p, r, path="numpy")
        for path in ("dense", "spatial"):
            compare_controls(ref, control(st, p, r, path=path))


@pytest.mark.parametrize("av", ["none", "slowdown", "layered"])
def test_batch_simulation_native_matches_numpy_path(av):
    from host.planner.sim import run_batch
    p = Params(law="4.8", avoidance=av, robot="nonholonomic", desired_distance_m=1.3)
    rng = np.random.default_rng(2)
    pls = [place(12, 0.3, 2.6, rng) for _ in range(3)]
    args = ([q.x for q in pls], [q.y for q in pls], [q.theta for q in pls], 0.3, 12.0,
            P3DX.inertia_kgm2, 40)
    a = run_batch(p, *args, path="numpy")
    b = run_batch(p, *args, path="auto")
    for k in ("x", "y", "theta"):
        np.testing.assert_allclose(getattr(a, k), getattr(b, k), rtol=1e-8, atol=1e-9)
    for k in ("contacts", "contact_events", "alerted", "released", "depth0", "depth_final"):
        np.testing.assert_array_equal(getattr(a, k), getattr(b, k), err_msg=k)
    np.testing.assert_allclose(a.avg_dist, b.avg_dist, rtol=1e-9)
    np.testing.assert_allclose(a.min_gap, b.min_gap, rtol=1e-9, atol=1e-12)
