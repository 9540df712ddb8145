"""sim.clock's master in-process (memq://, a fake wall clock): a participant that joins
with an ack behind the present (its first ack read a time already gone: a restarted
daemon, or a harness holding time while one starts) counts from the present. Its
deadline still holds time; the time before it joined is not lag behind it."""
import lcm

from mrobot_common import clockwire
from sim.clock import ClockMaster


class Wall:
    def __init__(self):
        self.t = 100.0

    def __call__(self):
        return self.t


def _ack(pid, sim_us, next_us, seq=1):
    return clockwire.encode_ack(0, seq, sim_us, next_us, pid, clockwire.ack_name_part(f"p{pid}"),
                                1, False)


def _run(master, wall, wall_s):
    for _ in range(int(wall_s / 0.001)):
        wall.t += 0.001
        master.tick()


def test_a_participant_joining_behind_the_present_holds_time_at_its_deadline_without_lag():
    wall = Wall()
    m = ClockMaster(lcm.LCM("memq://"), scale=10.0, step_s=0.01, lookahead_s=0.05,
                    wall=wall, alive=lambda pid: True)
    m.on_ack("", _ack(1, 0, 10**9))                    # one participant, deadline far away
    t = 0
    for k in range(50):                                 # it keeps up: time runs to ~0.5 s
        _run(m, wall, 0.005)
        t = m.sim_us
        m.on_ack("", _ack(1, t, 10**9, seq=k + 2))
    assert t >= 400_000
    late = t - 80_000                                   # a newcomer's ack, 80 ms behind
    m.on_ack("", _ack(2, late, late))                   # ... with its deadline there
    _run(m, wall, 0.5)
    m.on_ack("", _ack(1, m.sim_us, 10**9, seq=99))
    _run(m, wall, 0.5)
    assert m.sim_us == t                                # held: its deadline has come
    assert m.max_lag_us <= m.lookahead_us, m.max_lag_us  # and no lag counted for the join
    m.on_ack("", _ack(2, t, t + 100_000, seq=2))        # it acknowledges: time goes on
    _run(m, wall, 0.5)
    assert m.sim_us > t
    assert m.max_lag_us <= m.lookahead_us
