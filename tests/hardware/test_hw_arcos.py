"""Hardware tier: onboard.arcosd against a real robot controller.

Deselected unless ``--hardware-port URL`` is given::

    make test PYTEST_ARGS="tests/hardware --hardware-port /dev/ttyUSB0"

The robot does not move: only zero-velocity commands and STOP are sent. The same
tests run against the simulator's pty in ``tests/foundation`` to keep them honest.
"""
import time

import lcm
import pytest

import lcmtypes
from mrobot_common.lcmbus import Bus
from onboard.arcosd import ArcosDaemon, Settings

pytestmark = pytest.mark.hardware
MC = lcmtypes.motion_cmd_t


@pytest.fixture
def daemon(hardware_port):
    lc = lcm.LCM("memq://")
    bus = Bus(lc)
    states, configs = [], []
    bus.subscribe("R0_STATE", lambda c, m: states.append((time.monotonic(), m)))
    bus.subscribe("R0_FW_CONFIG", lambda c, m: configs.append(m))
    d = ArcosDaemon(bus, 0, hardware_port, settings=Settings(reconnect_delay_s=0.5))
    d.start()

    def run(until, timeout):
        """Run the daemon until ``until()`` holds (True) or ``timeout`` s have passed (False)."""
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            d.loop.run_once(0.02)
            bus.drain(0)
            if until():
                return True
        return False
    yield d, run, states, configs, bus
    d.shutdown()
    d.loop.close()


def up(d) -> bool:
    return d.link is not None and d.link.up


def test_connects_reads_config_and_streams_state(daemon):
    d, run, states, configs, _ = daemon
    # 21 SIPs after the session and its CONFIGpac (a real controller: 2-4 s; 20 s at most)
    run(lambda: up(d) and configs and len(states) >= 21, 20.0)
    assert up(d), "no ARCOS session on the hardware port"
    assert configs, "no CONFIGpac read"
    c = configs[-1]
    assert c.robot_class and c.robot_subclass
    assert c.ticks_mm > 0 and c.rev_count > 0, "calibration values missing (P-2)"
    assert len(states) >= 20
    t = [s[0] for s in states[-20:]]
    period = (t[-1] - t[0]) / (len(t) - 1)
    assert 0.05 < period < 0.2, f"SIP period {period:.3f} s"
    assert states[-1][1].battery_v > 5.0


def test_zero_velocity_and_stop_are_accepted_without_motion(daemon):
    d, run, states, _, bus = daemon
    assert run(lambda: up(d) and states, 20.0), "no ARCOS session on the hardware port"
    for seq, mode in enumerate((MC.MODE_VELOCITY, MC.MODE_STOP), 1):
        m = MC()
        m.seq, m.robot_id, m.mode = seq, 0, mode
        m.utime = int(time.time() * 1e6)
        bus.publish("R0_MOTION_CMD", m, stamp=False)
        # accepted, then 5 SIPs (0.5 s at the firmware's 100 ms cycle) to show any motion
        assert run(lambda: d.counters["cmd_accepted"] >= seq, 5.0), f"command {seq} not accepted"
        n = len(states)
        assert run(lambda: len(states) >= n + 5, 5.0), "SIPs stopped after the command"
    assert d.counters["cmd_accepted"] == 2
    assert abs(states[-1][1].v_mps) < 0.02
