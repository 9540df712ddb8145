"""Which stop brakes how hard, measured from the simulator's ground truth (arcosd and the
firmware simulator on one FakeClock over the simulator's real pty; docs/arcos.md "Stops").

* a commanded stop, velocity 0 (VEL 0 / RVEL 0 every cycle) or MODE_STOP (STOP), follows
  the configured deceleration (the CONFIGpac's TransDecel), also when the commander goes
  quiet right after asking for it;
* the command watchdog, when the commander goes quiet while moving, sends ESTOP (default):
  the e-stop's rate; with ``watchdog_action="stop"`` STOP: the configured deceleration;
* an e-stop (MODE_ESTOP): the firmware brakes the wheels, their speed decaying with the
  simulator's stated 20 ms time constant (sim/arcos/physics.py ESTOP_TAU_S).
"""
from __future__ import annotations

import math

import pytest

import lcmtypes
from lockstep import Lockstep
from mrobot_common.daemon import FakeClock
from sim.arcos import Simulator, build_config
from sim.arcos.physics import ESTOP_TAU_S

MC = lcmtypes.motion_cmd_t
RS = lcmtypes.robot_state_t


def make_rig(**settings):
    clock = FakeClock()
    sim = Simulator(build_config(n_robots=1, tcp_base=None, truth_errors=False,
                                 defaults={"startup_delay_s": 0.0}), clock=clock)
    ep = sim.start()[0]

    def pump():
        sim.poll(0.0)
        sim.tick()

    r = Lockstep(ep["pty"], pump, clock, cycle_s=0.1, cmd_watchdog_s=0.5, **settings)
    r.sim = sim
    assert r.run_until(lambda: r.states and r.states[-1].pose_source == RS.POSE_ENCODER, 5)
    return r


@pytest.fixture
def rig():
    r = make_rig()
    yield r
    r.close()
    r.sim.close()


def cruise(rig, v_mps, seconds=3.0):
    """Commanded at 10 Hz until the robot runs at v_mps."""
    for _ in range(int(seconds * 10)):
        rig.command(MC.MODE_VELOCITY, v_mps=v_mps, omega_radps=0.0)
        rig.run(0.1)
    assert rig.sim.truth(0)["v_mps"] == pytest.approx(v_mps, abs=0.005)


def trace(rig, seconds, each_cycle=None):
    """Ground-truth speed (m/s) per 10 ms step; ``each_cycle`` is called every 0.1 s."""
    out, t0 = [], rig.clock.monotonic()
    for k in range(int(round(seconds / rig.dt))):
        if each_cycle is not None and k % 10 == 0:
            each_cycle()
        rig.step()
        out.append((rig.clock.monotonic() - t0, rig.sim.truth(0)["v_mps"]))
    return out


def crossing(tr, v):
    return next(t for t, s in tr if s <= v)


def ramp_decel(tr, v0):
    """Mean deceleration (mm/s^2) between 80 % and 20 % of v0: the constant part of the
    ramp, without the motor lag at either end."""
    return 0.6 * v0 * 1000.0 / (crossing(tr, 0.2 * v0) - crossing(tr, 0.8 * v0))


def decay_tau(tr):
    """Time constant (s) of an exponential decay: median over the steps above 1 cm/s."""
    taus = sorted((t1 - t0) / math.log(a / b)
                  for (t0, a), (t1, b) in zip(tr, tr[1:]) if b > 0.01 and a > b)
    assert taus
    return taus[len(taus) // 2]


def configured_decel(rig):
    return rig.configs[-1].trans_decel_mmps2


@pytest.mark.parametrize("decel", [300, 600])
def test_velocity_zero_decelerates_at_the_configured_rate(rig, decel):
    if decel != 300:                      # the firmware's working TransDecel, as SETA -600 sets it
        rig.sim.fleet.dec[0] = float(decel)
        rig.d.link.request_config()
        assert rig.run_until(lambda: configured_decel(rig) == decel, 2)
    assert configured_decel(rig) == decel
    cruise(rig, 0.6)
    tr = trace(rig, 3.0, lambda: rig.command(MC.MODE_VELOCITY, v_mps=0.0, omega_radps=0.0))
    got = ramp_decel(tr, 0.6)
    print(f"VEL 0 every cycle: {got:.0f} mm/s^2, configured {decel}")
    assert got == pytest.approx(decel, rel=0.03)
    assert not rig.sim.fleet.braking[0] and rig.d.counters["watchdog_stops"] == 0


def test_mode_stop_decelerates_at_the_configured_rate(rig):
    cruise(rig, 0.6)
    rig.command(MC.MODE_STOP)
    tr = trace(rig, 3.0)
    got = ramp_decel(tr, 0.6)
    print(f"MODE_STOP (STOP once): {got:.0f} mm/s^2, configured {configured_decel(rig)}")
    assert got == pytest.approx(configured_decel(rig), rel=0.03)
    assert not rig.sim.fleet.braking[0]


def test_commanded_stop_then_silence_keeps_the_configured_rate(rig):
    """Velocity 0 once, then nothing: the watchdog fires 0.5 s into the 2 s stop and sends
    STOP, so the whole stop keeps the configured rate (an ESTOP would cut it short)."""
    cruise(rig, 0.6)
    rig.command(MC.MODE_VELOCITY, v_mps=0.0, omega_radps=0.0)
    tr = trace(rig, 3.0)
    got = ramp_decel(tr, 0.6)
    at_rest = crossing(tr, 0.01)
    print(f"velocity 0 then silence: {got:.0f} mm/s^2 (configured {configured_decel(rig)}), "
          f"at rest after {at_rest:.2f} s; watchdog after "
          f"{rig.d.motion.watchdog_at - rig.d.motion.cmd_received_at:.2f} s")
    assert crossing(tr, 0.2 * 0.6) > 0.5             # the watchdog fired in the middle
    assert at_rest > 1.9 and not rig.sim.fleet.braking[0]
    assert got == pytest.approx(configured_decel(rig), rel=0.03)
    assert rig.d.counters["watchdog_stops"] == 1 and rig.d.counters["watchdog_after_stop"] == 1


def test_watchdog_while_moving_is_an_estop(rig):
    cruise(rig, 0.6)
    t0 = rig.clock.monotonic()
    tr = trace(rig, 1.5)                            # the commander goes quiet
    fired = rig.d.motion.watchdog_at - t0
    assert rig.d.motion.watchdog_at - rig.d.motion.cmd_received_at == pytest.approx(0.5, abs=0.011)
    after = [(t, v) for t, v in tr if t >= fired]
    tau = decay_tau(after)
    at_rest = crossing(tr, 0.01) - fired
    print(f"watchdog ESTOP: decay time constant {tau * 1000:.1f} ms (stated "
          f"{ESTOP_TAU_S * 1000:.0f} ms), at rest {at_rest * 1000:.0f} ms after it fired, "
          f"{0.6 / at_rest:.1f} m/s^2 on average")
    assert rig.d.counters["watchdog_stops"] == 1 and rig.d.counters["watchdog_after_stop"] == 0
    assert rig.sim.fleet.braking[0]
    assert tau == pytest.approx(ESTOP_TAU_S, rel=0.1)
    assert at_rest < 0.15                            # 20 ms * ln(60) = 82 ms, plus the link


def test_watchdog_action_stop_while_moving_decelerates_at_the_configured_rate():
    rig = make_rig(watchdog_action="stop")
    try:
        cruise(rig, 0.6)
        tr = trace(rig, 3.0)
        got = ramp_decel(tr, 0.6)
        print(f"watchdog STOP: {got:.0f} mm/s^2, configured {configured_decel(rig)}")
        assert rig.d.counters["watchdog_stops"] == 1 and rig.d.counters["watchdog_after_stop"] == 0
        assert got == pytest.approx(configured_decel(rig), rel=0.03)
        assert not rig.sim.fleet.braking[0]
    finally:
        rig.close()
        rig.sim.close()


def test_estop_brakes_with_the_stated_time_constant(rig):
    cruise(rig, 0.6)
    rig.command(MC.MODE_ESTOP)
    tr = trace(rig, 0.5)
    tau = decay_tau(tr)
    at_rest = crossing(tr, 0.01)
    print(f"MODE_ESTOP: decay time constant {tau * 1000:.1f} ms, at rest {at_rest * 1000:.0f} ms")
    assert rig.sim.fleet.braking[0]
    assert tau == pytest.approx(ESTOP_TAU_S, rel=0.1)
    assert at_rest < 0.15
    # far harder than the configured deceleration: 0.6 m/s at 300 mm/s^2 takes 2 s
    assert 0.6 / at_rest > 10 * configured_decel(rig) / 1000.0


def test_a_lost_stop_is_sent_again_until_the_robot_is_at_rest(rig):
    """The link drops for 0.15 s just as MODE_STOP goes out, so that STOP never arrives;
    PULSE keeps the firmware's watchdog fed afterwards. arcosd sends STOP again every cycle
    until the SIP shows the wheels at rest, so the robot stops at the configured rate."""
    cruise(rig, 0.4)
    rig.sim.drop_link(0, duration=0.15)
    rig.command(MC.MODE_STOP)
    tr = trace(rig, 3.0)
    print(f"lost STOP: re-sent {rig.d.counters.get('stop_resends')} times; final speed "
          f"{tr[-1][1]:.3f} m/s, below 1 cm/s after "
          f"{next((t for t, v in tr if v < 0.01), None)} s")
    assert abs(tr[-1][1]) < 0.001                     # stopped (before: still at 0.4 m/s)
    assert ramp_decel(tr, 0.4) == pytest.approx(configured_decel(rig), rel=0.05)
    sent = rig.d.counters["stop_resends"]
    assert 1 <= sent <= 30
    rig.run(1.0)
    assert rig.d.counters["stop_resends"] == sent     # none once at rest
