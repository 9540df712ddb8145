"""The one-robot physics step (sim/arcos/physics_one.py) gives the vectorised step's
floats exactly: two fleets of one robot get the same random commands (velocities, moves,
headings, stops, ESTOPs, disables, calibration changes) in a walled room with a cart
obstacle to run into, one stepped in Python floats and one on the arrays, and every state
array is compared with ``==`` after every step."""
from __future__ import annotations

import math
import random

import numpy as np
import pytest

from sim.arcos import physics, physics_one
from sim.arcos.models import RobotSpec, get_model
from sim.arcos.world import World

#: walls of a 2.4 m x 2 m room around the start, so that every run meets one
ROOM = [[1.0, -1.0, 1.0, 1.0], [-1.4, -1.0, -1.4, 1.0], [-1.4, 1.0, 1.0, 1.0], [-1.4, -1.0, 1.0, -1.0]]
STATE = ("x", "y", "th", "v_true", "w_true", "v_prof", "w_prof", "rate_l", "rate_r", "enc_l",
         "enc_r", "q_l", "q_r", "odo_x", "odo_y", "odo_th", "odo_dist", "stalled")


def _fleet(model: str, tau: float):
    spec = RobotSpec(get_model(model), start=(0.5, 0.2, 10.0), startup_delay_s=(0.3, 0.3),
                     motor_tau_s=tau, wheel_imbalance=0.004, tick_scale_error=-0.01,
                     track_error=0.02)
    f = physics.Fleet([spec])
    f.world = World(ROOM, [[-1.1, -0.4, -0.8, 0.4]])
    f.tow_offset[:] = -0.75
    f.tow_radius[:] = 0.3
    return f


def _command(f, rnd: random.Random) -> None:
    op = rnd.choice(["vel", "vel", "rvel", "move", "head", "stop", "estop", "enable", "drift"])
    if op == "vel":
        f.set_vel(0, v=rnd.uniform(-900, 900))
    elif op == "rvel":
        f.set_vel(0, w=rnd.uniform(-200, 200))
    elif op == "move":
        f.move(0, rnd.uniform(-1500, 1500))
    elif op == "head":
        f.head(0, rnd.uniform(-4, 4))
    elif op == "stop":
        f.stop(0)
    elif op == "estop":
        f.estop(0)
    elif op == "enable":
        f.enable(0, rnd.random() < 0.8, delay_s=rnd.choice([None, 0.0, 0.2]))
    else:
        f.drift[0] = rnd.uniform(-300, 300)
        f.ticks_mm[0] = rnd.uniform(120, 140)


@pytest.mark.parametrize("model,tau,seed", [("p3dx", 0.08, 1), ("patrolbot", 0.05, 2),
                                            ("p3dx", 0.001, 3)])
def test_one_robot_step_gives_the_vectorised_floats(model, tau, seed):
    a, b = _fleet(model, tau), _fleet(model, tau)
    a.enable(0, True)
    b.enable(0, True)
    rnd_a, rnd_b = random.Random(seed), random.Random(seed)
    dt, stalls, moved = 0.02, 0, 0.0
    assert physics_one.applies(a)
    for k in range(1500):
        if k % 25 == 0:
            _command(a, rnd_a)
            _command(b, rnd_b)
        a.step(dt)                              # the one-robot step
        b.t += dt
        b._step_arrays(dt)                      # the vectorised step
        for name in STATE:
            va, vb = getattr(a, name), getattr(b, name)
            assert va.dtype == vb.dtype and va.shape == vb.shape, (name, k)
            assert np.array_equal(va, vb), (k, name, va, vb)
        stalls += int(a.stalled[0])
        moved = max(moved, abs(float(a.odo_dist[0])))
    assert stalls > 0 and moved > 200.0         # the run went somewhere and hit things
    assert math.isfinite(float(a.x[0]))


def test_constants_agree_with_the_vectorised_step():
    assert physics_one.ESTOP_TAU_S == physics.ESTOP_TAU_S
    assert physics_one.MODE_POS == physics.MODE_POS
    assert physics_one.DEG == physics.DEG


def test_slip_noise_and_fleets_of_several_stay_on_the_arrays():
    spec = RobotSpec(get_model("p3dx"))
    assert not physics_one.applies(physics.Fleet([spec, spec]))
    noisy = RobotSpec(get_model("p3dx"), slip_noise=0.01)
    assert not physics_one.applies(physics.Fleet([noisy]))
