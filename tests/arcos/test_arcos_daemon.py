"""arcosd core against an in-test firmware peer over a real pty pair and TCP 127.0.0.1,
with a real LCM bus (memq://).

The daemon and the peer share one ``FakeClock``: each step of 10 ms the clock moves, the
peer reads, answers and sends what is due, and the daemon's loop runs on what arrived
(tests/arcos/lockstep.py's way), so the timeouts, the watchdog and the freshness window
are checked in exact simulated time and take no wall time. The daemon as a process
(the last test) runs against the peer in a thread, on the wall clock."""
from __future__ import annotations

import math
import os
import time

import lcm
import pytest

import lcmtypes
from arcos_fw_peer import FwPeer
from mrobot_common.daemon import ConfigError, FakeClock
from mrobot_common.lcmbus import Bus
from onboard import arcosd
from onboard.arcosd import ArcosDaemon, Settings
from onboard.drivers import arcos_commands as C
from onboard.drivers.arcos_packet import ARGINT, ARGNINT

MC = lcmtypes.motion_cmd_t
RS = lcmtypes.robot_state_t
LS = lcmtypes.link_status_t
DT = 0.01                 # simulated seconds per step


class Harness:
    """The daemon in this process and ``peer`` on the peer's clock; ``url``: the daemon's
    port (default the peer's). A test that replaces the peer sets ``h.peer``."""

    def __init__(self, peer, url=None, **kw):
        self.peer, self.clock = peer, peer.clock
        url = peer.path if url is None else url
        self.lc = lcm.LCM("memq://")
        self.bus = Bus(self.lc, self.clock.monotonic, self.clock.utime)
        # standing_command off: these tests check the first VEL on the wire (the
        # standing command after ENABLE is tested in tests/calib)
        opts = dict(cycle_s=0.05, sync_timeout_s=0.4, reconnect_delay_s=0.1, sip_timeout_s=0.6,
                    config_timeout_s=0.3, max_sync_attempts=50, standing_command=False)
        opts.update(kw)
        self.d = ArcosDaemon(self.bus, 1, url, clock=self.clock, settings=Settings(**opts))
        self.states, self.links, self.configs = [], [], []
        self.bus.subscribe("R1_STATE", lambda c, m: self.states.append(m), lcmtypes.robot_state_t)
        self.bus.subscribe("R1_LINK", lambda c, m: self.links.append(m), LS)
        self.bus.subscribe("R1_FW_CONFIG", lambda c, m: self.configs.append(m),
                           lcmtypes.firmware_config_t)
        self.d.start()
        self.seq = 0

    def step(self):
        self.clock.advance(DT)
        self.peer.pump()
        for _ in range(3):                     # bytes the peer just wrote, and replies
            self.d.loop.run_once(0)
            self.peer.pump()

    def run_until(self, cond, timeout=5.0):
        """Step until ``cond()`` or ``timeout`` simulated seconds have passed."""
        for _ in range(int(round(timeout / DT))):
            self.step()
            if cond():
                return True
        return False

    def run_for(self, seconds):
        self.run_until(lambda: False, seconds)

    def up(self, timeout=5.0):
        return self.run_until(lambda: self.d.link is not None and self.d.link.up and self.states, timeout)

    def command(self, mode, utime=None, seq=None, **fields):
        m = MC()
        self.seq += 1
        m.seq = self.seq if seq is None else seq
        m.utime = self.clock.utime() if utime is None else utime
        m.robot_id = 1
        m.mode = mode
        for k, v in fields.items():
            setattr(m, k, v)
        self.lc.publish("R1_MOTION_CMD", m.encode())

    def close(self):
        self.d.shutdown()
        self.d.loop.close()


@pytest.fixture
def clock():
    return FakeClock()


@pytest.fixture
def peer_pty(clock):
    p = FwPeer(kind="pty", clock=clock).start()
    yield p
    p.stop()


@pytest.fixture
def peer_tcp(clock):
    p = FwPeer(kind="tcp", clock=clock).start()
    yield p
    p.stop()


def wait_cmd(h, peer, cmd, n=1, timeout=3.0):
    assert h.run_until(lambda: len(peer.commands(cmd)) >= n, timeout), \
        f"command {C.NAMES.get(cmd, cmd)} not seen; got {[r[1] for r in peer.commands()]}"
    return peer.commands(cmd)


def test_handshake_over_pty_and_state(peer_pty):
    h = Harness(peer_pty)
    try:
        assert h.up(), f"not connected: {h.links[-1].last_error if h.links else 'no LINK'}"
        assert h.run_until(lambda: len(peer_pty.commands()) >= 7, 2)
        seqcmds = [r[1] for r in peer_pty.commands()]
        # SYNC0, SYNC1, SYNC2, OPEN, then ENABLE 1, CONFIG, ENCODER 2
        assert seqcmds[:4] == [0, 1, 2, C.OPEN]
        rest = peer_pty.commands()[4:7]
        assert [(r[1], r[3]) for r in rest] == [(C.ENABLE, 1), (C.CONFIG, 1), (C.ENCODER, 2)]
        assert h.run_until(lambda: h.configs, 3)
        assert h.configs[-1].ticks_mm == 128 and h.configs[-1].rev_count == 16570
        assert h.configs[-1].robot_subclass == "p3dx-sh"
        c = h.configs[-1]
        assert c.configpac_received and (c.used_ticks_mm, c.used_rev_count) == (128, 16570)
        assert (c.ticks_mm_source, c.rev_count_source, c.drift_factor_source) == (
            (lcmtypes.firmware_config_t.SOURCE_FIRMWARE,) * 3)
        assert h.run_until(lambda: h.states[-1].pose_source == RS.POSE_ENCODER, 2)
        s = h.states[-1]
        assert s.battery_v == pytest.approx(12.5)      # BATTERYX10 125 = 12.5 V
        assert s.stall_left and not s.stall_right
        assert s.front_bumpers == 1 and s.rear_bumpers == 0
        assert list(s.sonar_id) == [3] and s.sonar_range_m[0] == pytest.approx(1.5)
        assert s.motors_enabled and s.link_state == LS.STATE_UP
        assert any(m.state == LS.STATE_UP for m in h.links)
        assert not math.isnan(s.x_m)
    finally:
        h.close()
    # clean close: ENABLE 0 then CLOSE on the wire
    peer_pty.pump()
    tail = [(r[1], r[3]) for r in peer_pty.commands()][-2:]
    assert tail == [(C.ENABLE, 0), (C.CLOSE, 1)]


def test_controller_left_open_is_closed_and_resynced(peer_pty):
    peer_pty.opened = True                    # a dead client left it streaming SIPs
    h = Harness(peer_pty)
    try:
        assert h.up()
        assert peer_pty.closes >= 1
        assert h.d.link.left_open_closes >= 1
        cmds = [r[1] for r in peer_pty.commands()]
        i = cmds.index(C.CLOSE)
        assert cmds[i + 1:i + 4] == [0, 1, 2]   # resync from SYNC0 after the CLOSE
    finally:
        h.close()


def test_velocity_command_bytes_on_wire_tcp(peer_tcp):
    h = Harness(peer_tcp)
    try:
        assert h.up()
        peer_tcp.clear()
        h.command(MC.MODE_VELOCITY, v_mps=0.3, omega_radps=-0.5)
        vel = wait_cmd(h, peer_tcp, C.VEL)[0]
        rvel = wait_cmd(h, peer_tcp, C.RVEL)[0]
        assert vel[4] == bytes([C.VEL, ARGINT, 0x2C, 0x01])          # +300 mm/s
        assert rvel[4] == bytes([C.RVEL, ARGNINT, 29, 0x00])         # -28.6 deg/s -> -29
        # the set-point is re-sent every cycle while the command is fresh
        for _ in range(4):
            h.command(MC.MODE_VELOCITY, v_mps=0.3, omega_radps=-0.5)
            h.run_for(0.1)
        assert len(peer_tcp.commands(C.VEL)) >= 4
        assert h.d.counters["cmd_accepted"] == 5
    finally:
        h.close()


def test_wheel_mode_vel2_bytes(peer_tcp):
    h = Harness(peer_tcp)
    try:
        assert h.up()
        peer_tcp.clear()
        h.command(MC.MODE_WHEEL, left_mps=0.2, right_mps=-0.1)
        r = wait_cmd(h, peer_tcp, C.VEL2)[0]
        # left 200/20 = 10 (high byte), right -100/20 = -5 (low byte 0xFB): 0x0AFB = +2811
        assert r[4] == bytes([C.VEL2, ARGINT, 0xFB, 0x0A])
        h.command(MC.MODE_WHEEL, left_mps=-0.02, right_mps=0.0)
        assert h.run_until(lambda: any(x[4] == bytes([C.VEL2, ARGNINT, 0x00, 0x01])
                                       for x in peer_tcp.commands(C.VEL2)), 2)
    finally:
        h.close()


def test_accel_mode_integrates_setpoints_to_limit(peer_tcp):
    h = Harness(peer_tcp, cmd_watchdog_s=2.0)
    try:
        assert h.up()
        peer_tcp.clear()
        t0 = h.clock.monotonic()
        while h.clock.monotonic() - t0 < 1.2:
            h.command(MC.MODE_ACCEL, accel_mps2=0.2, alpha_radps2=0.0, max_v_mps=0.15)
            h.run_for(0.1)
        vels = [r[3] for r in peer_tcp.commands(C.VEL)]
        assert len(vels) >= 8
        assert all(b >= a for a, b in zip(vels, vels[1:])), vels     # monotone ramp
        assert vels[0] <= 30 and vels[-1] == 150                     # from rest up to the cap
        assert any(30 < v < 150 for v in vels)                       # intermediate set-points
        # negative acceleration ramps back down
        t0 = h.clock.monotonic()
        while h.clock.monotonic() - t0 < 1.2:
            h.command(MC.MODE_ACCEL, accel_mps2=-0.3, max_v_mps=0.15)
            h.run_for(0.1)
        assert peer_tcp.commands(C.VEL)[-1][3] == -150
    finally:
        h.close()


def test_stale_and_non_advancing_commands_ignored(peer_tcp):
    """Freshness on the daemon's own clock (mrobot_common.auth): a counter that does not
    advance is a replay; a command arriving much later than its counter says is stale.
    Unsigned test commands (the core's default verifier is insecure) use utime as counter."""
    h = Harness(peer_tcp)
    try:
        assert h.up()
        peer_tcp.clear()
        ut = int((h.clock.time() - 3600) * 1e6)      # the sender's clock disagrees: irrelevant
        h.command(MC.MODE_VELOCITY, utime=ut, seq=10, v_mps=0.1)
        h.command(MC.MODE_VELOCITY, utime=ut, seq=11, v_mps=0.4)          # same counter
        h.command(MC.MODE_VELOCITY, utime=ut - 1000, seq=12, v_mps=0.4)   # older
        h.command(MC.MODE_VELOCITY, utime=0, v_mps=0.4)                   # no counter
        h.run_for(0.3)
        assert h.d.auth.counters["replayed"] == 2 and h.d.auth.counters["malformed"] == 1
        assert {r[3] for r in peer_tcp.commands(C.VEL)} == {100}
        h.run_for(1.0)
        peer_tcp.clear()
        # held back: its counter says 10 ms after the first one, it arrives 1.3 s after
        h.command(MC.MODE_VELOCITY, utime=ut + 10_000, v_mps=0.4)
        h.run_for(0.3)
        assert h.d.auth.counters["stale"] == 1 and h.d.counters["cmd_rejected"] == 4
        assert not peer_tcp.commands(C.VEL)
    finally:
        h.close()


def test_command_watchdog_stops_robot(peer_pty):
    h = Harness(peer_pty, cmd_watchdog_s=0.5)
    try:
        assert h.up()
        peer_pty.clear()
        h.command(MC.MODE_VELOCITY, v_mps=0.25)
        wait_cmd(h, peer_pty, C.VEL)
        t_cmd = peer_pty.commands(C.VEL)[0][0]
        stop = wait_cmd(h, peer_pty, C.ESTOP, timeout=3)[0]
        delay = stop[0] - t_cmd
        print(f"watchdog ESTOP {delay * 1000:.0f} ms after the last command")
        assert delay >= 0.45                       # never before the window ends
        assert h.d.counters["watchdog_stops"] == 1
        # after the stop nothing but keep-alives: no further VEL
        n = len(peer_pty.commands(C.VEL))
        h.run_for(0.7)
        assert len(peer_pty.commands(C.VEL)) == n
        assert peer_pty.commands(C.PULSE)            # PULSE while idle
        assert peer_pty.v == 0.0
    finally:
        h.close()


def test_command_watchdog_stop_action_decelerates(peer_tcp):
    h = Harness(peer_tcp, cmd_watchdog_s=0.3, watchdog_action="stop")
    try:
        assert h.up()
        h.command(MC.MODE_WHEEL, left_mps=0.1, right_mps=0.1)
        wait_cmd(h, peer_tcp, C.VEL2)
        wait_cmd(h, peer_tcp, C.STOP, timeout=3)
        assert not peer_tcp.commands(C.ESTOP)
    finally:
        h.close()


def test_stop_and_estop_modes(peer_tcp):
    h = Harness(peer_tcp)
    try:
        assert h.up()
        h.command(MC.MODE_VELOCITY, v_mps=0.2)
        wait_cmd(h, peer_tcp, C.VEL)
        h.command(MC.MODE_ESTOP)
        wait_cmd(h, peer_tcp, C.ESTOP)
        h.command(MC.MODE_STOP)
        wait_cmd(h, peer_tcp, C.STOP)
        assert peer_tcp.commands(C.ESTOP)[0][4] == bytes([C.ESTOP])
    finally:
        h.close()


def test_reconnect_after_tcp_peer_restart(clock):
    peer = FwPeer(kind="tcp", clock=clock).start()
    port = peer.tcp_port
    h = Harness(peer)
    try:
        assert h.up()
        peer.stop()
        assert h.run_until(lambda: h.d.link is None or not h.d.link.up, 3)
        assert h.run_until(lambda: h.links and h.links[-1].state == LS.STATE_ERROR, 3)
        assert h.links[-1].last_error
        h.run_for(0.5)                             # port closed: connects keep failing
        peer = h.peer = FwPeer(kind="tcp", tcp_port=port, clock=clock).start()
        n_states = len(h.states)
        assert h.run_until(lambda: h.d.connects == 2 and len(h.states) > n_states + 2, 6)
        assert h.links[-1].state == LS.STATE_UP
    finally:
        h.close()
        peer.stop()


def test_reconnect_after_pty_closed_and_reopened(tmp_path, clock):
    link = tmp_path / "robot1"
    peer = FwPeer(kind="pty", clock=clock).start()
    os.symlink(peer.path, link)
    h = Harness(peer, str(link))
    try:
        assert h.up()
        peer.stop()                                # master and slave closed: EIO / hang-up
        link.unlink()
        assert h.run_until(lambda: h.d.link is None, 3)
        h.run_for(0.4)
        peer = h.peer = FwPeer(kind="pty", clock=clock).start()
        os.symlink(peer.path, link)
        assert h.run_until(lambda: h.d.connects == 2 and h.d.link is not None and h.d.link.up, 6)
    finally:
        h.close()
        peer.stop()


def test_calibration_write_then_config_reread(peer_tcp):
    h = Harness(peer_tcp)
    try:
        assert h.up() and h.run_until(lambda: h.configs, 3)
        m = lcmtypes.calibration_write_t()
        m.utime, m.robot_id = h.clock.utime(), 1
        m.set_ticks_mm, m.ticks_mm = True, 130
        m.set_drift_factor, m.drift_factor = True, -40
        m.set_rev_count, m.rev_count = True, 16000
        peer_tcp.clear()
        h.lc.publish("R1_CALIB_WRITE", m.encode())
        assert h.run_until(lambda: h.configs and h.configs[-1].ticks_mm == 130, 3)
        got = [(r[1], r[3]) for r in peer_tcp.commands()
               if r[1] in (C.TICKSMM, C.DRIFTFACTOR, C.REVCOUNT, C.CONFIG)]
        assert got[:4] == [(C.TICKSMM, 130), (C.DRIFTFACTOR, -40), (C.REVCOUNT, 16000), (C.CONFIG, 1)]
        assert h.configs[-1].drift_factor == -40 and h.configs[-1].rev_count == 16000
        assert h.d.odo.calib.ticks_mm == 130 and h.d.odo.calib.drift_factor == -40
        # out-of-range values are rejected, nothing written
        m.ticks_mm = 0
        peer_tcp.clear()
        h.lc.publish("R1_CALIB_WRITE", m.encode())
        h.run_for(0.3)
        assert h.d.counters["calib_rejected"] == 1 and not peer_tcp.commands(C.TICKSMM)
    finally:
        h.close()


def test_lost_and_zero_config_is_rerequested(clock):
    peer = FwPeer(kind="tcp", config_drop=1, config_zero=1, clock=clock).start()
    h = Harness(peer)
    try:
        assert h.up()
        assert h.run_until(lambda: h.configs, 4)
        assert h.configs[-1].ticks_mm == 128
        assert h.d.link.config_invalid == 1
        assert len(peer.commands(C.CONFIG)) >= 3
    finally:
        h.close()
        peer.stop()


def test_encoder_odometry_follows_motion(peer_tcp):
    h = Harness(peer_tcp, cmd_watchdog_s=2.0)
    try:
        assert h.up()
        t0 = h.clock.monotonic()
        while h.clock.monotonic() - t0 < 1.0:
            h.command(MC.MODE_VELOCITY, v_mps=0.2)
            h.run_for(0.1)
        h.command(MC.MODE_STOP)
        h.run_for(0.3)
        s = h.states[-1]
        expect = (peer_tcp.ticks[0] + peer_tcp.ticks[1]) / 2 / 128 / 1000.0
        assert s.x_m > 0.1
        assert s.x_m == pytest.approx(expect, abs=0.03)   # minus the packets still in flight
        assert abs(s.y_m) < 1e-6 and abs(s.theta_rad) < 1e-6
        assert s.left_ticks > 0 and s.right_ticks > 0
    finally:
        h.close()


def test_unknown_subclass_is_a_named_config_error(clock):
    peer = FwPeer(kind="tcp", subclass="wheelchair-sh", clock=clock).start()
    h = Harness(peer)
    try:
        assert h.run_until(lambda: h.d.fatal is not None, 4)
        assert isinstance(h.d.fatal, ConfigError)
        assert "wheelchair-sh" in str(h.d.fatal)
    finally:
        h.close()
        peer.stop()


def test_cli_help_and_bad_ports(capsys):
    with pytest.raises(SystemExit) as e:
        arcosd.main(["--help"])
    assert e.value.code == 0
    out = capsys.readouterr().out
    assert "exit codes" in out and "--port" in out and "--cmd-watchdog" in out
    assert arcosd.main(["--robot-id", "1", "--port", "tty0", "--lcm-url", "memq://"]) == 2
    assert "must be absolute" in capsys.readouterr().err
    assert arcosd.main(["--robot-id", "1", "--port", "bogus://x", "--lcm-url", "memq://"]) == 2
    assert arcosd.main(["--robot-id", "1", "--port", "/nonexistent/tty", "--lcm-url", "memq://",
                        "--max-connect-failures", "1", "--insecure"]) == 1
    err = capsys.readouterr().err
    assert "/nonexistent/tty" in err and "No such file" in err
    assert arcosd.main(["--robot-id", "1", "--port", "/dev/null", "--model", "roomba",
                        "--lcm-url", "memq://"]) == 2


def test_daemon_process_sigterm_closes_session_cleanly(py_env):
    """arcosd as a process: the peer runs in a thread on the wall clock."""
    import signal
    peer_tcp = FwPeer(kind="tcp").start()
    import subprocess
    import sys
    proc = subprocess.Popen([sys.executable, "-m", "onboard.arcosd", "--robot-id", "4",
                             "--port", peer_tcp.path, "--lcm-url", "memq://", "--insecure"],
                            env=py_env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        end = time.monotonic() + 10
        while time.monotonic() < end and not peer_tcp.commands(C.ENCODER):
            time.sleep(0.05)
        assert peer_tcp.commands(C.ENCODER), "daemon process did not connect"
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(5) == 0
        time.sleep(0.1)
        tail = [(r[1], r[3]) for r in peer_tcp.commands()][-3:]
        assert tail == [(C.STOP, None), (C.ENABLE, 0), (C.CLOSE, 1)]
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        peer_tcp.stop()
