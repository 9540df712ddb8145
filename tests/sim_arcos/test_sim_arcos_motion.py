"""Motion behaviour: watchdog, acceleration limits, VEL2, position modes, delay, calibration."""
from __future__ import annotations

import math

import pytest

from onboard.drivers.arcos_packet import pack_bytes
from onboard.drivers.arcos_sip import decode_config, decode_encoder, decode_sip

from sim_arcos_helpers import (CLOSE, CONFIG, DHEAD, DRIFTFACTOR, ENABLE, ENCODER, ESTOP, HEAD,
                               MOVE, PULSE, REVCOUNT, RVEL, SETA, STOP, TICKSMM, VEL,
                               VEL2, FakeRig)


def sips(rig):
    return [(t, decode_sip(p)) for t, p in rig.take() if p[0] in (0x32, 0x33)]


def config(rig):
    rig.send(CONFIG, 1)
    rig.run(0.05)
    return decode_config([p for _, p in rig.take() if p[0] == 0x20][-1])


@pytest.fixture
def rig():
    r = FakeRig(n=1)
    r.handshake()
    yield r
    r.close()


def test_watchdog_stops_after_2s_and_accepts_commands_again(rig):
    rig.send(VEL, 300)
    rig.pulse_run(2.0)
    assert rig.sim.truth(0)["v_mps"] > 0.25
    rig.send(PULSE)
    rig.run(1.9)                                        # silence, below the watchdog
    assert rig.sim.firmwares[0].watchdog_trips == 0
    assert rig.sim.truth(0)["v_mps"] > 0.25
    rig.run(0.3)                                        # 2.2 s of silence
    assert rig.sim.firmwares[0].watchdog_trips == 1
    rig.run(2.0)
    assert abs(rig.sim.truth(0)["v_mps"]) < 1e-3        # really stopped
    rig.pulse_run(1.0)                                  # communication resumes ...
    assert abs(rig.sim.truth(0)["v_mps"]) < 1e-3        # ... the old setpoint is not resumed
    rig.send(VEL, 200)
    rig.pulse_run(2.0)
    assert rig.sim.truth(0)["v_mps"] > 0.15             # new commands are accepted
    assert rig.sim.firmwares[0].state == "OPEN"


def test_acceleration_and_deceleration_limits(rig):
    rig.send(SETA, 100)
    rig.send(SETA, -200)
    rig.send(VEL, 500)
    rig.pulse_run(6.0)
    s = sips(rig)
    v = [x.l_vel for _, x in s]
    dv = [b - a for a, b in zip(v, v[1:])]
    assert max(dv) <= 10 + 1                           # 100 mm/s^2 * 0.1 s, rounding
    assert v[-1] == 500
    t_half = next(t for t, x in s if x.l_vel >= 250)
    assert 2.4 < t_half - s[0][0] < 3.0                # 250 mm/s at 100 mm/s^2 + lag
    rig.send(VEL, 0)
    rig.pulse_run(4.0)
    v = [x.l_vel for _, x in sips(rig)]
    dv = [b - a for a, b in zip(v, v[1:])]
    assert min(dv) >= -20 - 1
    assert v[-1] == 0


def test_vel2_mode_and_switch_back(rig):
    rig.send(VEL2, pack_bytes(5, 10))                  # left 100 mm/s, right 200 mm/s
    rig.pulse_run(3.0)
    s = sips(rig)[-1][1]
    assert abs(s.l_vel - 100) <= 1 and abs(s.r_vel - 200) <= 1
    assert rig.sim.firmwares[0].vel2_mode
    rig.send(VEL2, pack_bytes(-5, 5))                  # spin in place (negative byte)
    rig.pulse_run(3.0)
    s = sips(rig)[-1][1]
    assert abs(s.l_vel + 100) <= 1 and abs(s.r_vel - 100) <= 1
    assert abs(rig.sim.truth(0)["v_mps"]) < 0.005
    rig.send(VEL, 150)                                 # VEL switches modes
    rig.pulse_run(3.0)
    s = sips(rig)[-1][1]
    assert not rig.sim.firmwares[0].vel2_mode
    assert abs(s.l_vel - 150) <= 1 and abs(s.r_vel - 150) <= 1


def test_move_head_dhead(rig):
    rig.send(MOVE, 500)
    rig.pulse_run(6.0)
    f = rig.sim.fleet
    assert abs(f.odo_dist[0] - 500) < 3
    assert abs(f.v_true[0]) < 1.0
    rig.send(HEAD, 90)
    rig.pulse_run(5.0)
    assert abs(math.degrees(f.odo_th[0]) - 90) < 0.5
    rig.send(DHEAD, -45)
    rig.pulse_run(4.0)
    assert abs(math.degrees(f.odo_th[0]) - 45) < 0.5
    assert abs(math.degrees(rig.sim.truth(0)["theta_rad"]) - 45) < 0.5   # ideal robot


def test_stop_and_estop(rig):
    rig.send(VEL, 400)
    rig.pulse_run(3.0)
    rig.send(STOP)
    rig.pulse_run(0.5)
    assert rig.sim.truth(0)["v_mps"] > 0.2              # STOP decelerates at 300 mm/s^2
    rig.pulse_run(1.5)
    assert abs(rig.sim.truth(0)["v_mps"]) < 1e-3
    rig.send(VEL, 400)
    rig.pulse_run(3.0)
    rig.send(ESTOP)
    rig.pulse_run(0.5)
    assert abs(rig.sim.truth(0)["v_mps"]) < 0.01        # ESTOP overrides deceleration
    assert rig.sim.fleet.enabled[0]


def test_motors_disabled_until_enable():
    r = FakeRig(n=1)
    try:
        r.handshake(enable=False)
        r.send(VEL, 300)
        r.pulse_run(1.5)
        assert r.sim.truth(0)["v_mps"] == 0.0
        assert not (sips(r)[-1][1].flags & 1)
        r.send(ENABLE, 1)
        r.send(VEL, 300)
        r.pulse_run(1.5)
        assert r.sim.truth(0)["v_mps"] > 0.2
        r.send(ENABLE, 0)
        r.pulse_run(1.0)
        assert abs(r.sim.truth(0)["v_mps"]) < 0.005
    finally:
        r.close()


def test_startup_response_delay_and_empty_standing_command():
    r = FakeRig(n=1, defaults={"startup_delay_s": (1.0, 1.0)})
    try:
        r.handshake()
        r.send(VEL, 300)
        r.pulse_run(0.9)
        assert r.sim.truth(0)["v_mps"] == 0.0            # still in the start-up delay
        r.pulse_run(0.6)
        assert r.sim.truth(0)["v_mps"] > 0.05
        # after re-enable, an empty standing command lets the delay pass unseen
        r.send(ENABLE, 0)
        r.pulse_run(1.0)
        r.send(ENABLE, 1)
        r.send(VEL, 0)
        r.pulse_run(1.2)
        r.send(VEL, 300)
        r.pulse_run(0.2)
        assert r.sim.truth(0)["v_mps"] > 0.02
    finally:
        r.close()


def test_startup_delay_range_is_drawn_per_enable():
    r = FakeRig(n=1, defaults={"startup_delay_s": (0.48, 2.1)})
    try:
        draws = set()
        r.handshake()
        for _ in range(4):
            r.send(ENABLE, 0)
            r.send(ENABLE, 1)
            r.run(0.05)
            draws.add(round(float(r.sim.fleet.delay_s[0]), 6))
        assert len(draws) == 4 and all(0.48 <= d <= 2.1 for d in draws)
    finally:
        r.close()


def tick_rate(rig, seconds=1.0):
    rig.send(ENCODER, 2)
    rig.run(0.15)
    rig.take()
    rig.pulse_run(seconds)
    enc = [decode_encoder(p) for _, p in rig.take() if p[0] == 0x90]
    return (enc[-1][0] - enc[0][0]) / ((len(enc) - 1) * 0.1)


def test_ticksmm_write_in_configpac_and_encoder_ticks(rig):
    rig.send(VEL, 200)
    rig.pulse_run(2.0)
    rate128 = tick_rate(rig)
    assert abs(rate128 - 200 * 128) < 200
    rig.send(TICKSMM, 64)
    rig.pulse_run(1.0)
    rate64 = tick_rate(rig)
    assert abs(rate64 / rate128 - 0.5) < 0.01
    assert config(rig).ticks_mm == 64
    assert abs(rig.sim.truth(0)["v_mps"] - 0.1) < 0.003   # true speed halves too
    # working values revert to FLASH on CLOSE
    rig.send(CLOSE)
    rig.run(0.05)
    rig.handshake()
    assert config(rig).ticks_mm == 128


def straight_run_heading(rig, drift=None):
    if drift is not None:
        rig.send(DRIFTFACTOR, drift)
    rig.send(VEL, 300)
    rig.pulse_run(4.0)
    rig.send(VEL, 0)
    rig.pulse_run(1.5)
    return rig.sim.truth(0)["theta_rad"]


def test_driftfactor_compensates_wheel_imbalance():
    drifts = {}
    for df in (None, -82):
        r = FakeRig(n=1, world={"robot": [{"wheel_imbalance": 0.01}]})
        try:
            r.handshake()
            drifts[df] = straight_run_heading(r, df)
            if df is not None:
                assert config(r).drift_factor == df
        finally:
            r.close()
    assert drifts[None] < -0.02                          # bigger left wheel drifts right
    assert abs(drifts[-82]) < abs(drifts[None]) / 10


def test_revcount_compensates_true_track():
    out = {}
    for rc in (None, round(16570 * 1.05)):
        r = FakeRig(n=1, world={"robot": [{"track_error": 0.05}]})
        try:
            r.handshake()
            if rc:
                r.send(REVCOUNT, rc)
            r.send(HEAD, 180 - 1)
            r.pulse_run(6.0)
            out[rc] = math.degrees(r.sim.truth(0)["theta_rad"])
            assert abs(math.degrees(r.sim.fleet.odo_th[0]) - 179) < 0.5
            if rc:
                assert config(r).rev_count == rc
        finally:
            r.close()
    assert abs(out[None] - 179 / 1.05) < 1.0             # odometry says 179, truth less
    assert abs(out[round(16570 * 1.05)] - 179) < 1.0


def test_ticksmm_compensates_tick_scale_error():
    out = {}
    for tm in (None, 131):
        r = FakeRig(n=1, world={"robot": [{"tick_scale_error": 0.02}]})
        try:
            r.handshake()
            if tm:
                r.send(TICKSMM, tm)
            r.send(MOVE, 1000)
            r.pulse_run(7.0)
            out[tm] = r.sim.truth(0)["x_m"] * 1000
        finally:
            r.close()
    assert abs(out[None] - 1000 / 1.02) < 3
    assert abs(out[131] - 1000 * 131 / (128 * 1.02)) < 3


def test_rvel_turns_ccw(rig):
    rig.send(RVEL, 45)
    rig.pulse_run(3.0)
    assert rig.sim.truth(0)["omega_radps"] > math.radians(40)


def test_sim_set_pose_moves_truth_not_odometry(rig):
    import struct
    from onboard.drivers.arcos_packet import frame
    rig.write(frame(bytes((224, 0x3B)) + struct.pack("<iii", 1500, -250, 90)))
    rig.run(0.05)
    t = rig.sim.truth(0)
    assert (t["x_m"], t["y_m"]) == (1.5, -0.25)
    assert abs(math.degrees(t["theta_rad"]) - 90) < 1e-9
    assert rig.sim.fleet.odo_x[0] == 0.0


def test_watchdog_resume_option_restores_previous_setpoint():
    r = FakeRig(n=1, watchdog_resume=True)
    try:
        r.handshake()
        r.send(VEL, 300)
        r.pulse_run(2.0)
        r.send(PULSE)
        r.run(4.0)
        assert r.sim.firmwares[0].watchdog_trips == 1
        assert abs(r.sim.truth(0)["v_mps"]) < 1e-3
        r.pulse_run(2.0)                                  # a PULSE alone revives the motion
        assert r.sim.truth(0)["v_mps"] > 0.25
    finally:
        r.close()


def first_motion_after_enable(r, limit_s=2.0):
    """Simulated seconds from ENABLE 1 + VEL 300 to the robot's true speed above 2 cm/s."""
    r.handshake()
    t0 = r.clock.monotonic()
    r.send(VEL, 300)
    while r.clock.monotonic() - t0 < limit_s:
        r.run(0.01)
        if r.sim.truth(0)["v_mps"] > 0.02:
            return r.clock.monotonic() - t0
    return None


@pytest.mark.parametrize("mobilesim, model, expect_s", [
    (True, "p3dx-sh", 0.0), (False, "p3dx-sh", 0.5), (False, "p3dx", 0.5)])
def test_startup_delay_default_per_mode(mobilesim, model, expect_s):
    """No delay given: a robot emulating MobileSim starts at once, as MobileSim and AMRISim
    do; without the emulation the model's start-up delay (thesis Ch. 2.6, 0.5 s) holds
    the first motion after the enable."""
    r = FakeRig(n=1, defaults={"startup_delay_s": None},
                world={"robot": [{"mobilesim": mobilesim, "model": model}]})
    try:
        assert tuple(r.sim.fleet.specs[0].startup_delay_s) == (expect_s, expect_s)
        took = first_motion_after_enable(r)
        assert took is not None
        # 2 cm/s takes ~0.12 s of 300 mm/s^2 ramp and motor lag after the hold
        assert expect_s + 0.08 < took < expect_s + 0.18, took
    finally:
        r.close()


def test_startup_delay_given_overrides_the_mode_default():
    r = FakeRig(n=1, defaults={"startup_delay_s": (0.8, 0.8)},
                world={"robot": [{"mobilesim": True}]})
    try:
        took = first_motion_after_enable(r)
        assert took is not None and 0.88 < took < 0.98, took
    finally:
        r.close()


def test_cli_startup_delay_defaults_and_help(tmp_path):
    """The command line: no delay by default (MobileSim emulation on), the model's 0.5 s for
    a world-file robot with mobilesim = false, --startup-delay for both; --help says which
    real firmware shows it."""
    from sim.arcos.cli import build_parser, config_from_args
    world = tmp_path / "w.toml"
    world.write_text("[[robot]]\nmobilesim = true\n\n[[robot]]\nmobilesim = false\n")
    p = build_parser()
    cfg = config_from_args(p.parse_args(["--robots", "2", "--world", str(world), "--no-pty"]))
    assert [s.startup_delay_s for s in cfg.robots] == [(0.0, 0.0), (0.5, 0.5)]
    cfg = config_from_args(p.parse_args(["--robots", "2", "--world", str(world), "--no-pty",
                                         "--startup-delay", "1.2"]))
    assert [s.startup_delay_s for s in cfg.robots] == [(1.2, 1.2), (1.2, 1.2)]
    text = " ".join(p.format_help().split())
    assert "Pioneer 3-DX" in text and "MobileSim and AMRISim show none" in text


@pytest.mark.parametrize("mobilesim, lo, hi", [(True, 870.0, 905.0), (False, 735.0, 765.0)])
def test_aria_client_3_s_move_per_mode(mobilesim, lo, hi):
    """An ARIA client's first move (ENABLE, VEL 300 re-sent every 100 ms for 3 s, then VEL 0
    as ArRobot::stop() sends) with the default delay: on a MobileSim-mode robot it goes the
    profile's full 900 mm (AMRISim: 870-898 mm measured); on an ARCOS-mode robot the 0.5 s
    delay takes 150 mm off (750 mm)."""
    r = FakeRig(n=1, defaults={"startup_delay_s": None},
                world={"robot": [{"mobilesim": mobilesim}]})
    try:
        r.handshake()
        x0 = r.sim.truth(0)["x_m"]
        for _ in range(30):
            r.send(VEL, 300)
            r.run(0.1)
        for _ in range(20):
            r.send(VEL, 0)
            r.run(0.1)
        assert abs(r.sim.truth(0)["v_mps"]) < 0.001
        dist = (r.sim.truth(0)["x_m"] - x0) * 1000.0
        print(f"mobilesim={mobilesim}: ARIA-style 3 s move {dist:.0f} mm")
        assert lo <= dist <= hi
    finally:
        r.close()
