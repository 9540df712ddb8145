"""The command-line tools as processes: ``python -m sim.arcos`` (a miscalibrated robot with
a start-up delay), ``python -m onboard.arcosd`` over TCP and ``python -m onboard.calibrate``
/ ``python -m onboard.motion_test`` on the udpm bus of the isolated namespace (a port of
this module's own), with short runs, every process on the simulated clock of one
``python -m sim.clock`` (at most x8): the tools too are participants, so the robot's
answer to each set-point comes at the same simulated time however loaded the machine is,
and every wait of the test is in simulated seconds."""
from __future__ import annotations

import json
import os
import random
import re
import signal
import subprocess
import sys
import time

import lcm
import pytest

import lcmtypes
from onboard import calibration_store as store

CS = lcmtypes.calibration_status_t
DELAY = 0.8
SCALE = 8


@pytest.fixture(scope="module")
def bus_url():
    url = os.environ["LCM_DEFAULT_URL"]
    assert url.startswith("udpm://239.") and "ttl=0" in url
    port = random.Random(os.getpid() * 7 + time.time_ns() % 997).randint(20000, 60000)
    return re.sub(r":\d+", f":{port}", url, count=1)


class Proc:
    def __init__(self, args, env, log):
        self.args, self.env, self.log_path = args, env, log
        self.start()

    def start(self):
        self.log = open(self.log_path, "a")
        self.p = subprocess.Popen([sys.executable, "-m", *self.args], stdout=subprocess.PIPE,
                                  stderr=self.log, env=self.env, text=True)

    def stop(self, sig=signal.SIGTERM):
        if self.p.poll() is None:
            self.p.send_signal(sig)
            try:
                self.p.wait(10)
            except subprocess.TimeoutExpired:
                self.p.kill()
                self.p.wait()
        self.log.close()
        return self.p.returncode


class Stack:
    """Simulator + arcosd, and an LCM listener for the test."""

    def __init__(self, tmp, env, url, clock):
        from mrobot_common import auth
        key = tmp / "team.key"                 # every process signs / verifies with it
        auth.write_keyring(key, auth.Keyring(key, {1: b"\x42" * 32}, 1))
        env = dict(env, MROBOT_KEY_FILE=str(key))
        self.tmp, self.env, self.url, self.clock = tmp, env, url, clock
        self.calib_dir = tmp / "calib"
        world = tmp / "world.toml"
        world.write_text("[[robot]]\nstart = [0.0, 0.0, 0.0]\ntick_scale_error = 0.03\n"
                         "wheel_imbalance = 0.01\ntrack_error = 0.02\n")
        self.sim_args = ["sim.arcos", "--robots", "1", "--no-pty", "--world", str(world),
                         "--startup-delay", str(DELAY), "--lcm-url", url, "--tcp-port", "0"]
        self.start_sim()
        self.start_arcosd()
        self.lc = lcm.LCM(url)
        self.status = []
        self.configs = []
        self.lc.subscribe("R0_CALIB_STATUS", lambda c, d: self.status.append(CS.decode(d)))
        self.lc.subscribe("R0_FW_CONFIG",
                          lambda c, d: self.configs.append(lcmtypes.firmware_config_t.decode(d)))

    def start_sim(self):
        self.sim = Proc(self.sim_args, self.env, self.tmp / "sim.log")
        deadline = time.monotonic() + 20
        while time.monotonic() < deadline:
            line = self.sim.p.stdout.readline()
            if line.strip() == "ready":
                return
            if line.startswith("{"):
                self.port = json.loads(line)["tcp_port"]
                self.sim_args[-1] = str(self.port)       # a restart serves the same port
        raise RuntimeError("simulator did not start")

    def start_arcosd(self):
        self.arcosd = Proc(["onboard.arcosd", "--robot-id", "0", "--port",
                            f"socket://127.0.0.1:{self.port}", "--calib-dir", str(self.calib_dir),
                            "--lcm-url", self.url, "--reconnect-delay", "0.2", "-v"],
                           self.env, self.tmp / "arcosd.log")

    def tool(self, *args, timeout=240):
        return subprocess.run([sys.executable, "-m", *args, "--lcm-url", self.url],
                              capture_output=True, text=True, env=self.env, timeout=timeout)

    def wait(self, cond, timeout):
        """Until ``cond()``, at most ``timeout`` simulated seconds."""
        end = self.clock.monotonic() + timeout
        while self.clock.monotonic() < end:
            self.lc.handle_timeout(50)
            if cond():
                return True
        return False

    def close(self):
        self.arcosd.stop()
        self.sim.stop()


@pytest.fixture(scope="module")
def stack(tmp_path_factory, bus_url, module_sim_clock):
    master = module_sim_clock("--scale", SCALE, "--participants", 2, lcm_url=bus_url)
    env = dict(master.env)
    env.pop("MROBOT_CALIB_DIR", None)
    s = Stack(tmp_path_factory.mktemp("stack"), env, bus_url, master.clock)
    yield s
    s.close()


def test_calibrate_cli_then_reapplied_after_restarts(stack):
    r = stack.tool("onboard.calibrate", "--robot-id", "0", "--reference", "truth",
                   "--calib-dir", str(stack.calib_dir), "--distance", "0.5", "--speed", "0.3",
                   "--turn-speed", "60")
    print(r.stdout[-3000:], r.stderr[-2000:])
    assert r.returncode == 0, r.stderr
    assert "calibrated after" in r.stdout and "saved " in r.stdout
    c = store.load(stack.calib_dir / "robot0.toml", 0)
    assert c.within_bounds and c.reference == "truth"
    assert c.ticks_mm == 131 and -84 <= c.drift_factor <= -78
    assert abs(c.rev_count - 17340) < 40
    assert c.residual["linear_mm_per_3m"] < 10 and abs(c.residual["rotation_deg_per_180"]) < 0.9
    saved = (c.ticks_mm, c.drift_factor, c.rev_count)
    # the fraction for arcosd's odometry (true 131.2 ticks/mm), taken by arcosd at once
    assert c.odometry_ticks_mm is not None and abs(c.odometry_ticks_mm - 131.2) < 0.1
    assert f"arcosd's odometry now uses TicksMM {c.odometry_ticks_mm:.3f}" in r.stdout

    # arcosd restarts: the controller goes back to FLASH values, the new arcosd re-applies
    assert stack.arcosd.stop() == 0
    stack.status.clear()
    stack.start_arcosd()
    assert stack.wait(lambda: any(m.state == CS.STATE_CONFIRMED for m in stack.status), 15), \
        [m.message for m in stack.status]
    m = [m for m in stack.status if m.state == CS.STATE_CONFIRMED][-1]
    assert (m.ticks_mm, m.drift_factor, m.rev_count) == saved
    assert (m.before_ticks_mm, m.before_drift_factor, m.before_rev_count) == (128, 0, 16570)
    assert f"odometry TicksMM {c.odometry_ticks_mm:.3f}" in m.message
    assert stack.wait(lambda: stack.configs and (stack.configs[-1].ticks_mm,
                      stack.configs[-1].drift_factor, stack.configs[-1].rev_count) == saved, 5)

    # the simulator restarts (controller power cycle): arcosd reconnects and re-applies
    stack.sim.stop()
    stack.status.clear()
    stack.start_sim()
    assert stack.wait(lambda: any(m.state == CS.STATE_CONFIRMED for m in stack.status), 20), \
        [m.message for m in stack.status]
    m = [m for m in stack.status if m.state == CS.STATE_CONFIRMED][-1]
    assert (m.ticks_mm, m.drift_factor, m.rev_count) == saved and m.connects == 2
    log = (stack.tmp / "arcosd.log").read_text()
    assert "applying saved calibration" in log and "read back" in log


# every program runs full length through the arcosd core in test_motion_sim.py; as a
# process here the mixed one (both axes, the trajectory figure), short
@pytest.mark.parametrize("test,figs", [
    ("mixed", ["fig2_7_mixed_linear.png", "fig2_8_mixed_angular.png", "fig2_9_mixed_trajectory.png"]),
])
def test_motion_test_cli_short_programs(stack, tmp_path, test, figs):
    r = stack.tool("onboard.motion_test", test, "--robot-id", "0", "--out", str(tmp_path),
                   "--stage-seconds", "1.5", timeout=120)
    print(r.stdout, r.stderr[-2000:])
    assert r.returncode == 0, r.stderr
    for f in [f"{test}.csv", f"{test}_summary.json", f"{test}_summary.txt", *figs]:
        assert (tmp_path / f).stat().st_size > 500, f
    s = json.loads((tmp_path / f"{test}_summary.json").read_text())
    assert s["samples"] >= s["duration_s"] * 10 - 3
    assert s["delay"]["startup_delay_s"] < 0.15        # arcosd's standing command at connect


def test_motion_test_cli_delay(stack, tmp_path):
    r = stack.tool("onboard.motion_test", "delay", "--robot-id", "0", "--out", str(tmp_path),
                   "--settle", "1.5", "--move-seconds", "0.5", timeout=120)
    print(r.stdout, r.stderr[-2000:])
    assert r.returncode == 0, r.stderr
    s = json.loads((tmp_path / "delay_summary.json").read_text())
    without = s["startup_delay_without_standing_command_s"]
    with_ = s["startup_delay_with_standing_command_s"]
    assert abs(without - DELAY) < s["sip_cycle_s"], s
    assert abs(with_) < s["sip_cycle_s"], s
    assert (tmp_path / "fig2_10_delay.png").stat().st_size > 5000


def test_calibrate_cli_errors(stack, tmp_path):
    # no arcosd for robot 7: a link error naming the channel, exit 1, after the 2 s asked
    # for (simulated seconds; the tool's start-up adds to it), not the default 10
    t0 = stack.clock.monotonic()
    r = stack.tool("onboard.calibrate", "--robot-id", "7", "--reference", "truth",
                   "--calib-dir", str(tmp_path), "--connect-timeout", "2", timeout=60)
    assert r.returncode == 1 and "R7_STATE" in r.stderr and "Traceback" not in r.stderr
    assert stack.clock.monotonic() - t0 >= 2.0 and "within 2 s" in r.stderr, r.stderr
    assert not list(tmp_path.iterdir())
    bad = tmp_path / "rig.json"
    bad.write_text('{"mount_xyz_m": [1, 2]}')
    r = stack.tool("onboard.calibrate", "--robot-id", "0", "--reference", "camera", "--rig",
                   str(bad), timeout=60)
    assert r.returncode == 2 and "--rig" in r.stderr and "mount_xyz_m" in r.stderr
