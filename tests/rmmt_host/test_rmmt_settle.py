"""The settled values estimated from the sensors' first-order response
(host.rmmt.settle), checked against the simulator's own sensor model (sim.rmmt.cart:
the lag integrated along the cart's motion), not against the estimator's equations."""
import math

import numpy as np
import pytest

from host.rmmt import settle
from sim.rmmt.cart import CartSensors

TILE = 0.6096


class StepField:
    """Air warming along x, with an 8 C step (a cold aisle's edge) at x = 3 m, smoothed
    over about a foot (the simulator's field is smoothed over 0.45 tiles)."""

    def __init__(self, step_c=8.0):
        self.step_c = step_c

    def temperature(self, x, y, z):
        x = np.asarray(x, float)
        return 20.0 + 0.8 * x - self.step_c / (1.0 + np.exp(-(x - 3.0) / 0.15)) + 0.3 * np.asarray(z)


def drive(settle_s, tiles=10, move_s=3.3, trigger_s=2.0, noise=0.0, seed=0, step_c=8.0):
    """The cart along x, one tile per move (a triangular speed profile), at rest
    ``settle_s`` before the trigger, registered ``trigger_s`` after it; -> times,
    settles, readings [tiles, 72], the air at each tile [tiles, 72]."""
    sens = CartSensors(StepField(step_c), np.random.default_rng(seed), tau_s=2.6, bias_c=0.0, noise_c=noise)
    t, x = 0.0, 0.5 * TILE
    sens.set_pose((x, 0.3, 0.0), t)
    times, reads, air = [], [], []
    for k in range(tiles):
        if k:
            x0 = x
            for i in range(1, 34):                     # the move, in 0.1 s steps
                u = i / 33
                frac = 2 * u * u if u < 0.5 else 1 - 2 * (1 - u) ** 2
                t += move_s / 33
                sens.set_pose((x0 + frac * TILE, 0.3, 0.0), t)
            x = x0 + TILE
        t += settle_s
        latch = t + settle.LATCH_S
        reads.append(sens.read(latch))
        air.append(sens.air())
        t += trigger_s
        times.append(t)
    return times, [settle_s] * tiles, np.array(reads), np.array(air)


@pytest.mark.parametrize("settle_s", [0.5, 1.0, 1.8])
def test_the_estimate_is_far_closer_to_the_air_than_the_raw_reading(settle_s):
    # a steady gradient: the air changes linearly along each move, the model is exact
    times, settles, reads, air = drive(settle_s, step_c=0.0)
    est = settle.settled(times, settles, reads)
    raw_err, est_err = np.abs(reads - air)[1:].max(), np.abs(est - air)[1:].max()
    assert raw_err > 0.1 and est_err < 0.05 * raw_err, (est_err, raw_err)
    # an 8 C step crossed during one move: the sensors do not follow it in time
    times, settles, reads, air = drive(settle_s)
    est = settle.settled(times, settles, reads)
    raw_err, est_err = np.abs(reads - air)[1:].max(), np.abs(est - air)[1:].max()
    assert raw_err > 1.0
    assert est_err < 0.35 * raw_err, (est_err, raw_err)


def test_noise_grows_only_by_about_one_over_one_minus_g():
    times, settles, reads, air = drive(1.8, tiles=30, noise=0.1, seed=3)
    est = settle.settled(times, settles, reads)
    # along the smooth part (away from the step) the error is the noise, amplified a little
    e = (est - air)[12:]
    assert 0.08 < e.std() < 0.25


def test_invalid_readings_restart_from_the_raw_value_and_gaps_start_afresh():
    times, settles, reads, air = drive(1.0, tiles=5)
    reads[2, 7] = np.nan
    est = settle.settled(times, settles, reads)
    assert math.isnan(est[2, 7]) and est[3, 7] == reads[3, 7]
    assert np.isfinite(est[3, 8]) and est[3, 8] != reads[3, 8]
    late = list(times)
    late[4] += settle.GAP_S
    assert np.array_equal(settle.settled(late, settles, reads)[4], reads[4])
    # the first sample is taken as settled; no estimate without a time constant
    assert np.array_equal(est[0], reads[0])
    assert np.array_equal(settle.settled(times, settles, reads, tau_s=0.0), reads, equal_nan=True)


def drive_path(path, settle_s=1.5, move_s=3.3, trigger_s=2.0):
    """The cart facing +x along a row of tiles, ``path`` = [(tile, acquire)], each step
    one tile forward or back (a triangular speed profile); -> times, settles, readings,
    air at the acquired tiles, and their poses (tile_x, 0, heading 0)."""
    sens = CartSensors(StepField(), np.random.default_rng(0), tau_s=2.6, bias_c=0.0, noise_c=0.0)
    t, x = 0.0, (path[0][0] + 0.5) * TILE
    sens.set_pose((x, 0.3, 0.0), t)
    times, reads, air, poses = [], [], [], []
    for k, (tile, acquire) in enumerate(path):
        if k:
            x0, x1 = x, (tile + 0.5) * TILE
            for i in range(1, 34):
                u = i / 33
                frac = 2 * u * u if u < 0.5 else 1 - 2 * (1 - u) ** 2
                t += move_s / 33
                sens.set_pose((x0 + frac * (x1 - x0), 0.3, 0.0), t)
            x = x1
        if not acquire:
            continue
        t += settle_s
        reads.append(sens.read(t + settle.LATCH_S))
        air.append(sens.air())
        t += trigger_s
        times.append(t)
        poses.append((tile, 0, 0))
    return times, [settle_s] * len(times), np.array(reads), np.array(air), poses


def test_a_sample_after_a_transit_is_estimated_from_the_tile_it_came_from():
    # tiles 5..8 scanned, back through 7, 6, 5 without acquiring, then tiles 4, 3, 2:
    # tile 4's last sample before it is tile 8, four tiles away; the cart came from 5,
    # across the 8 C step between tiles 4 and 5
    path = [(5, True), (6, True), (7, True), (8, True), (7, False), (6, False), (5, False),
            (4, True), (3, True), (2, True)]
    times, settles, reads, air, poses = drive_path(path)
    with_poses = settle.settled(times, settles, reads, poses=poses)
    without = settle.settled(times, settles, reads)
    k = 4                                               # tile 4
    raw_err = np.abs(reads[k] - air[k]).max()
    assert raw_err > 0.3
    assert np.abs(with_poses[k] - air[k]).max() < 0.2 * raw_err
    assert np.abs(with_poses[k] - air[k]).max() < 0.5 * np.abs(without[k] - air[k]).max()
    # the samples along the row are estimated as before
    assert np.allclose(with_poses[:4], without[:4])
