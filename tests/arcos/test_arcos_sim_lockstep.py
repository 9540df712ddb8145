"""arcosd and the firmware simulator on one FakeClock over the simulator's real pty:
timing claims checked in simulated time (the wall-clock figures are in
``python -m bench bench_arcos_watchdog``), and values end to end."""
from __future__ import annotations

import math

import pytest

import lcmtypes
from lockstep import Lockstep
from mrobot_common.daemon import FakeClock
from sim.arcos import Simulator, build_config

MC = lcmtypes.motion_cmd_t
RS = lcmtypes.robot_state_t


@pytest.fixture
def rig():
    clock = FakeClock()
    sim = Simulator(build_config(n_robots=1, tcp_base=None, truth_errors=False,
                                 defaults={"startup_delay_s": 0.0}), clock=clock)
    ep = sim.start()[0]

    def pump():
        sim.poll(0.0)
        sim.tick()

    r = Lockstep(ep["pty"], pump, clock, cycle_s=0.05, cmd_watchdog_s=0.5)
    r.sim = sim
    assert r.run_until(lambda: r.states and r.states[-1].pose_source == RS.POSE_ENCODER, 5)
    yield r
    r.close()
    sim.close()


def test_battery_reads_13_0_volts_end_to_end(rig):
    assert rig.sim.firmwares[0].model.battery_dv == 130          # a 13.0 V battery
    assert rig.states[-1].battery_v == pytest.approx(13.0)
    assert rig.configs and rig.configs[-1].used_ticks_mm == 128


def test_command_watchdog_stops_the_robot_within_0_6_s(rig):
    rig.drive(1.5, v_mps=0.2)
    assert rig.sim.truth(0)["v_mps"] > 0.15
    t_silent = rig.d.motion.cmd_received_at
    at_rest = None
    while rig.clock.monotonic() < t_silent + 1.5:
        rig.step()
        if at_rest is None and abs(rig.sim.truth(0)["v_mps"]) < 0.01:
            at_rest = rig.clock.monotonic() - t_silent
    fired = rig.d.motion.watchdog_at - t_silent
    print(f"simulated time: watchdog fired {fired * 1000:.0f} ms, robot at rest (< 1 cm/s) "
          f"{at_rest * 1000:.0f} ms after the last command")
    assert rig.d.counters["watchdog_stops"] == 1
    assert 0.5 <= fired <= 0.5 + rig.dt + 1e-9          # the one-shot timer, not a cycle later
    assert at_rest <= 0.6                                 # the goal
    assert rig.sim.fleet.braking[0]                       # it was an ESTOP


def test_odometry_and_firmware_pose_agree_with_truth(rig):
    rig.drive(2.0, v_mps=0.25)
    rig.drive(2.0, v_mps=0.0, omega_radps=math.radians(45))
    rig.command(MC.MODE_STOP)
    rig.run(1.0)
    s, t = rig.states[-1], rig.sim.truth(0)
    assert s.pose_source == RS.POSE_ENCODER
    for x, y, th in ((s.x_m, s.y_m, s.theta_rad), (s.fw_x_m, s.fw_y_m, s.fw_theta_rad)):
        assert math.hypot(x - t["x_m"], y - t["y_m"]) < 0.01
        assert abs(math.remainder(th - t["theta_rad"], 2 * math.pi)) < math.radians(1)
