"""The tile-move controller when robot states stop coming (a starved process, a busy
link): the robot is stopped and the goal waits; the time held must not count against
the goal's timeout, nor as lack of progress."""
from onboard.rmmt_daq.motion import MotionController


def drive(mc, x, t, until, dt=0.1, v=0.3):
    """Feed states of a robot moving along +x at v up to ``until`` (or the goal's end)."""
    while mc.active and x < until:
        mc.on_state(x, 0.0, 0.0, v, 0.0, t)
        x, t = x + v * dt, t + dt
    return x, t


def test_time_held_does_not_time_out_the_goal():
    sent, stops = [], []
    mc = MotionController(lambda v, w: sent.append((v, w)), lambda: stops.append(1))
    mc.on_state(0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    g = mc.straight(2.0, 0.0, 0.0, 0.0)
    x, t = drive(mc, 0.0, 0.0, until=0.9)
    assert mc.active and sent
    mc.hold()                                   # states stop coming half-way
    assert g.held and stops and mc.holds == 1
    t += g.timeout_s + 10.0                     # for longer than the goal's whole timeout
    mc.on_state(x, 0.0, 0.0, 0.0, 0.0, t)       # states are back, robot at rest
    assert mc.active, g.failed
    x, t = drive(mc, x, t, until=g.x)
    for _ in range(3):                          # at the goal, at rest
        mc.on_state(g.x, 0.0, 0.0, 0.0, 0.0, t)
        t += 0.1
    assert g.done and not g.failed and not g.blocked


def test_a_goal_not_held_still_times_out():
    mc = MotionController(lambda v, w: None, lambda: None)
    mc.on_state(0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    g = mc.straight(0.6096, 0.0, 0.0, 0.0)
    t = 0.0
    while mc.active and t < g.timeout_s + 5.0:
        # creeping just enough to count as progress, never arriving
        mc.on_state(0.011 * t / 2.4, 0.0, 0.0, 0.005, 0.0, t)
        t += 0.1
    assert g.done and "not done after" in g.failed
