"""sim.clock's master in-process (a fake wall clock): held back by its rate limit it
steps to where the participants let it go (a deadline plus the slack, or the lookahead
past the slowest), once the rate allows, not in whole ``--step`` steps short of there:
one published time per deadline, timers at most the slack late, never faster than the
scale."""
import pytest

from mrobot_common import clockwire
from sim.clock import ClockMaster


class Wall:
    def __init__(self):
        self.t = 100.0

    def __call__(self):
        return self.t


class Bus:
    """Stands in for the clock's LCM: keeps every published time."""

    def __init__(self):
        self.times = []

    def publish(self, channel, data):
        self.times.append(clockwire.decode_clock(data).sim_us)


def _ack(sim_us, next_us, seq):
    return clockwire.encode_ack(0, seq, sim_us, next_us, 1, clockwire.ack_name_part("p1"),
                                1, False)


def _run(period_us, phase_us, wall_s, scale=20.0):
    """One participant with a timer every ``period_us`` (``None``: none) that acknowledges
    every new time at once; returns (master, published times, wall seconds run)."""
    wall, bus = Wall(), Bus()
    m = ClockMaster(bus, scale=scale, step_s=0.01, lookahead_s=0.05, slack_s=0.01,
                    wall=wall, alive=lambda pid: True)

    def nxt(t):
        if period_us is None:
            return -1
        return phase_us + ((t - phase_us) // period_us + 1) * period_us

    seq = 1
    m.on_ack("", _ack(0, nxt(0), seq))
    seen, t0 = 0, wall.t
    while wall.t - t0 < wall_s:
        wait = m.tick()
        if len(bus.times) > seen:                          # its ack wakes the master
            seen = len(bus.times)
            seq += 1
            m.on_ack("", _ack(m.sim_us, nxt(m.sim_us), seq))
            wait = 0.0
        wall.t += max(wait, 1e-5)
    return m, bus.times, wall.t - t0


def test_rate_limited_steps_go_from_deadline_to_deadline():
    period, phase = 20_000, 7_000
    m, times, wall_s = _run(period, phase, wall_s=0.5)
    steps = sorted(set(times))
    sim_s = m.sim_us / 1e6
    assert sim_s <= 20.0 * wall_s + 1e-6                  # never faster than the scale
    assert sim_s >= 0.9 * 20.0 * wall_s                   # and not held back otherwise
    # every step is a deadline plus the slack: the timer due there runs at most 10 ms late
    late = [(t - phase) % period for t in steps[1:]]
    assert set(late) == {10_000}, sorted(set(late))[:5]
    # one time per deadline (whole 10 ms steps made two per 20 ms period)
    assert len(steps) <= sim_s / (period / 1e6) + 2, (len(steps), sim_s)


@pytest.mark.parametrize("scale", [5.0, 40.0])
def test_rate_limited_without_deadlines_steps_by_the_lookahead(scale):
    m, times, wall_s = _run(None, 0, wall_s=0.5, scale=scale)
    steps = sorted(set(times))
    gaps = {b - a for a, b in zip(steps, steps[1:])}
    assert gaps == {m.lookahead_us}, sorted(gaps)[:5]
    assert scale * wall_s * 0.9 <= m.sim_us / 1e6 <= scale * wall_s + 1e-6
