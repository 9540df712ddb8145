"""The spin and the tile move against a robot that answers late, as the real stack does:
the firmware reports its state every 100 ms SIP cycle, the state reaches the acquisition
daemon a few tens of ms later, its set-point reaches the firmware later still, and the
firmware's servo changes speed no faster than its acceleration limits (100 deg/s^2 and
0.3 m/s^2, ARCOS's defaults). With too little latency allowed for, a 90 deg spin
overshoots and hunts round its goal for seconds: on the process stack (sim.arcos, arcosd
and rmmt_daq on the simulated clock) the controller's old 0.12 s made 4-5 s spins that
overshot by 4 deg, as this robot with 50 ms + 100 ms does (5.05 s, 3.99 deg); with 0.16 s
they take 2.5 s."""
import math

import pytest

from onboard.rmmt_daq.motion import MotionController

SIP_S, TICK_S = 0.1, 0.005


class LateRobot:
    """A heading (or a position) with an acceleration-limited velocity servo; a set-point
    acts ``cmd_delay`` after it was sent; a state is delivered ``state_delay`` after the
    SIP that measured it."""

    def __init__(self, acc, state_delay=0.05, cmd_delay=0.10):
        self.acc, self.state_delay, self.cmd_delay = acc, state_delay, cmd_delay
        self.p = self.v = self.sp = 0.0
        self.t = 0.0
        self.pending = []                    # (time it acts, set-point)

    def command(self, v):
        self.pending.append((self.t + self.cmd_delay, v))

    def run_until(self, t_end):
        while self.t < t_end - 1e-12:
            while self.pending and self.pending[0][0] <= self.t:
                self.sp = self.pending.pop(0)[1]
            dv = max(-self.acc * TICK_S, min(self.acc * TICK_S, self.sp - self.v))
            self.v += dv
            self.p += self.v * TICK_S
            self.t += TICK_S


def run(kind, goal, limit_s=15.0):
    """Drive ``kind`` ("spin": goal in rad, "straight": in m) to the end; (time the goal
    was done, the largest overshoot past the goal)."""
    rob = LateRobot(math.radians(100) if kind == "spin" else 0.3)
    spin = kind == "spin"
    mc = MotionController(lambda v, w: rob.command(w if spin else v), lambda: rob.command(0.0))
    mc.on_state(0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    g = mc.spin(goal, 0.0) if spin else mc.straight(goal, 0.0, 0.0, 0.0)
    over, t_sip = 0.0, 0.0
    while mc.active and t_sip < limit_s:
        rob.run_until(t_sip)
        p, v = rob.p, rob.v                            # what this SIP measures
        rob.run_until(t_sip + rob.state_delay)         # ... delivered this much later
        if spin:
            mc.on_state(0.0, 0.0, p, 0.0, v, rob.t)
        else:
            mc.on_state(p, 0.0, 0.0, v, 0.0, rob.t)
        over = max(over, (p - goal) * math.copysign(1.0, goal))
        t_sip += SIP_S
    assert g.done and not g.failed, g.failed
    return rob.t, over


@pytest.mark.parametrize("deg", [90.0, -90.0])
def test_a_quarter_spin_answered_late_neither_overshoots_nor_hunts(deg):
    t, over = run("spin", math.radians(deg))
    # the firmware's floor for 90 deg at 100 deg/s^2 is 1.9 s; the controller's own
    # limits (60 deg/s, 80 deg/s^2) and the late answers make it about 2.4 s
    assert t < 3.0, f"spin took {t:.2f} s"
    assert math.degrees(over) < 2.0, f"overshot by {math.degrees(over):.2f} deg"


def test_a_tile_move_answered_late_neither_overshoots_nor_hunts():
    t, over = run("straight", 0.6096)
    assert t < 3.4, f"move took {t:.2f} s"          # the floor at 0.3 m/s^2: 2.85 s
    assert over < 0.010, f"overshot by {over * 1000:.1f} mm"
