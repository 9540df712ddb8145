"""The console ages the robots' data on the simulation's clock when it follows the
simulated clock (``--time-source bus``): a status is as old as the simulated seconds since
it came, whatever the wall clock did meanwhile; a silent clock master makes everything
age in wall seconds; the console's own dead-man stays on the wall clock. Over a real
memq:// bus; the bus clock is a stand-in with BusClock's readings (time, count of
clock messages), the wall a FakeClock."""
import math

import lcm

import lcmtypes
from host.console.core import ConsoleCore, Settings
from host.console.dataclock import SILENCE_GRACE_S, SimDataClock, data_clock
from mrobot_common.busclock import MONO_BASE
from mrobot_common.daemon import Clock, FakeClock
from mrobot_common.lcmbus import Bus


class SimTime:
    """What the console reads of a BusClock: monotonic(), time(), received."""

    def __init__(self):
        self.sim_s = 0.0
        self.received = 0

    def tick(self, dt: float) -> None:
        self.sim_s += dt
        self.received += 1

    def hold(self) -> None:            # the master repeating a held time
        self.received += 1

    def monotonic(self) -> float:
        return MONO_BASE + self.sim_s

    def time(self) -> float:
        return 1.7e9 + self.sim_s

    def utime(self) -> int:
        return int(self.time() * 1e6)


def status(rid=0):
    m = lcmtypes.rmmt_status_t()
    m.robot_id, m.ready, m.state = rid, True, m.STATE_READY
    m.last_sample_mean_c = m.last_sample_min_c = m.last_sample_max_c = math.nan
    return m


def rig():
    wall, sim = FakeClock(), SimTime()
    dc = SimDataClock(sim, wall=wall.monotonic)
    lc = lcm.LCM("memq://")
    bus = Bus(lc, wall.monotonic, sim.utime)
    core = ConsoleCore(bus, wall, Settings(heartbeat_timeout_s=1.0, stale_s=1.0), scanners=[0],
                       data_clock=dc)
    return core, bus, wall, sim, dc


def age(core, rid=0):
    return core.snapshot()["scanner"][str(rid)]["age"]


def test_a_status_ages_in_simulated_seconds_not_wall_seconds():
    core, bus, wall, sim, dc = rig()
    bus.publish("R0_RMMT_STATUS", status())
    bus.drain(0.0)
    # a loaded machine: 3 wall seconds while the simulation ran 0.4 s (ticks every 50 ms)
    for _ in range(60):
        wall.advance(0.05)
        sim.tick(0.4 / 60)
    assert age(core) == 0.4                    # fresh in the simulation's time
    # an idle machine: the simulation 6 times faster than the wall
    for _ in range(20):
        wall.advance(0.05)
        sim.tick(0.3)
    assert age(core) == 6.4                    # stale: 6 simulated seconds without a status


def test_a_held_clock_keeps_ages_a_silent_master_ages_everything_in_wall_time():
    core, bus, wall, sim, dc = rig()
    bus.publish("R0_RMMT_STATUS", status())
    bus.drain(0.0)
    sim.tick(0.2)
    for _ in range(40):                        # held 2 wall s, the master still repeating
        wall.advance(0.05)
        sim.hold()
    assert age(core) == 0.2
    wall.advance(3.0)                          # the master gone: no clock message for 3 s
    assert age(core) == round(0.2 + 3.0 - SILENCE_GRACE_S, 2)
    before = dc.monotonic()
    sim.tick(0.1)                              # it comes back: the data clock never goes back
    assert dc.monotonic() >= before
    assert age(core) >= 2.9


def test_the_dead_man_stays_on_the_wall_clock_whatever_the_simulation_does():
    core, bus, wall, sim, dc = rig()
    cid = core.new_client("page", may_control=True)
    assert core.on_client_message(cid, {"type": "take", "resource": "scanner:R0"})["ok"]
    sim.tick(100.0)                            # the simulation runs far ahead: no effect
    core.arbiter.check()
    assert core.arbiter.holder("scanner:R0") == cid
    wall.advance(1.5)                          # the page silent 1.5 wall seconds
    core.arbiter.check()
    assert core.arbiter.holder("scanner:R0") is None


def test_on_the_wall_clock_the_data_clock_is_the_wall_clock():
    assert type(data_clock(Clock())) is Clock
