"""arcosd against a peer that behaves as AMRISim: CONFIGpac with TicksMM = RevCount
= 0, no ENCODERpac, motors already enabled at OPEN, out-of-sequence SYNC accepted."""
from __future__ import annotations

import logging
import math

import pytest

import lcmtypes
from amrisim_peer import AmrisimPeer
from lockstep import Lockstep
from mrobot_common.daemon import FakeClock

FC = lcmtypes.firmware_config_t
RS = lcmtypes.robot_state_t
CONFIG, ENCODER = 18, 19


@pytest.fixture
def rig(caplog):
    caplog.set_level(logging.INFO, logger="arcosd")
    clock = FakeClock()
    peer = AmrisimPeer(clock)
    r = Lockstep(peer.url, peer.pump, clock, cycle_s=0.05)
    r.peer = peer
    yield r
    r.close()
    peer.close()


def test_fw_config_from_model_defaults_with_sources(rig):
    assert rig.run_until(lambda: rig.configs, 10), "no R1_FW_CONFIG from an AMRISim peer"
    c = rig.configs[-1]
    # what the CONFIGpac said, unchanged ...
    assert c.configpac_received and c.serial_number == "SIM" and c.robot_name == "AMRISim"
    assert (c.ticks_mm, c.rev_count, c.drift_factor) == (0, 0, 0)
    assert (c.trans_vel_max_mmps, c.rot_vel_max_degps) == (3000, 150)
    # ... and what the daemon uses instead, with the source marked
    assert (c.used_ticks_mm, c.used_rev_count, c.used_drift_factor) == (128, 16570, 0)
    assert (c.ticks_mm_source, c.rev_count_source, c.drift_factor_source) == (FC.SOURCE_MODEL,) * 3


def test_rerequests_are_bounded_and_backed_off(rig, caplog):
    rig.run(120.0)
    got = rig.peer.received
    configs = [t for t, c, _ in got if c == CONFIG]
    encoders = [t for t, c, _ in got if c == ENCODER]
    print(f"in 120 s: {len(configs)} CONFIG requests at {[round(t, 2) for t in configs]}, "
          f"{len(encoders)} ENCODER requests at {[round(t, 2) for t in encoders]}")
    assert 1 <= len(configs) <= 3                    # the first + two re-asks of a zero answer
    assert 1 <= len(encoders) <= 4
    gaps = [b - a for a, b in zip(encoders, encoders[1:])]
    assert all(g2 > g1 * 1.5 for g1, g2 in zip(gaps, gaps[1:])), gaps   # backed off
    assert encoders[-1] < 30.0                       # and then no more
    assert rig.d.link.up and len(rig.states) > 1000  # the link stays up meanwhile
    text = caplog.text
    assert text.count("calibration in use") == 1     # said once
    assert text.count("pose source") == 1
    assert "TicksMM 128 (model p3dx-sh: the CONFIGpac reports 0)" in text
    assert "motors were already enabled at OPEN" in text
    assert "re-requesting" not in text


def test_pose_follows_the_sip_pose_with_its_source_stated(rig):
    assert rig.run_until(lambda: rig.states, 5)
    first = rig.states[0]
    # before the daemon knows whether ENCODERpacs come: no pose, not a zero pose
    assert first.pose_source == RS.POSE_NONE and math.isnan(first.x_m)
    rig.run(2.0)
    assert rig.states[-1].pose_source == RS.POSE_FIRMWARE
    rig.drive(3.0, v_mps=0.3)
    rig.drive(2.0, v_mps=0.0, omega_radps=math.radians(30))
    rig.command(lcmtypes.motion_cmd_t.MODE_STOP)
    rig.run(0.5)
    s, p = rig.states[-1], rig.peer
    print(f"peer pose ({p.x:.0f}, {p.y:.0f}) mm {p.th:.1f} deg; published "
          f"({s.fw_x_m * 1000:.0f}, {s.fw_y_m * 1000:.0f}) mm {math.degrees(s.fw_theta_rad):.1f} deg")
    assert p.x > 800                                 # the daemon's commands moved it
    assert s.pose_source == RS.POSE_FIRMWARE
    assert s.fw_x_m * 1000 == pytest.approx(p.x, abs=2.0)
    assert s.fw_y_m * 1000 == pytest.approx(p.y, abs=2.0)
    assert math.degrees(s.fw_theta_rad) == pytest.approx(p.th, abs=0.2)
    # never a pose that is not one: no ENCODERpac ever came, so no encoder odometry
    assert all(math.isnan(m.x_m) for m in rig.states)
    assert all(m.pose_source in (RS.POSE_NONE, RS.POSE_FIRMWARE) for m in rig.states)
    # units as ARIA reads them: BATTERYX10 130 = 13.0 V; ROTVEL 0.1 deg/s
    assert s.battery_v == pytest.approx(13.0)
    assert s.motors_enabled


def test_pose_selector_prefers_encoder_odometry_when_it_starts_later():
    """FIRMWARE -> ENCODER starts the encoder odometry at the firmware pose."""
    from onboard.arcos_sources import PoseSelector
    sel = PoseSelector(logging.getLogger("t"), decide_s=1.5, live_s=1.5)
    sel.link_up(0.0)
    assert sel.update(1.0, True) == RS.POSE_NONE
    assert sel.update(1.6, True) == RS.POSE_FIRMWARE
    sel.encoder_step(5.0)
    assert sel.update(5.05, True) == RS.POSE_ENCODER
    assert sel.update(6.4, True) == RS.POSE_ENCODER
    assert sel.update(6.6, True) == RS.POSE_NONE          # stream stopped: stale, no pose
    sel.encoder_step(7.0)
    assert sel.update(7.0, True) == RS.POSE_ENCODER
    assert sel.update(7.1, False) == RS.POSE_NONE          # calibration lost
