"""The real arcosd core (in-process, memq://, a real verifier with a key file) driving one
robot of the firmware simulator ``python -m sim.arcos`` (a subprocess, over TCP), with
the simulator's ground truth (SIM_GROUND_TRUTH) on a udpm group of its own. Commands are
signed with the team key, as a legitimate sender's are."""
from __future__ import annotations

import argparse
import json
import os
import random
import re
import subprocess
import sys
import time

import lcm

import lcmtypes
from mrobot_common import auth, channels
from mrobot_common.lcmbus import Bus
from onboard.arcosd import ArcosDaemon, Settings

MC = lcmtypes.motion_cmd_t
REPO = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def own_udpm_url() -> str:
    """The suite's udpm URL with a port of this process's own (no other simulator's ground
    truth can be taken for ours)."""
    url = os.environ["LCM_DEFAULT_URL"]
    assert url.startswith("udpm://239.") and "ttl=0" in url, url
    port = random.Random(os.getpid() * 1000 + time.time_ns() % 1000).randint(20000, 60000)
    return re.sub(r":\d+", f":{port}", url, count=1)


def py_env() -> dict:
    env = dict(os.environ)
    env["PYTHONPATH"] = REPO + os.pathsep + env.get("PYTHONPATH", "")
    env["PYTHONUNBUFFERED"] = "1"
    return env


def key_args(key_file, **kw) -> argparse.Namespace:
    return argparse.Namespace(key_file=str(key_file), insecure=False, auth_state=None,
                              cmd_freshness=kw.get("freshness", 1.0))


class SimArcos:
    """``python -m sim.arcos`` with one ideal robot at the origin, TCP, ground truth at 50 Hz."""

    def __init__(self, gt_url: str, log_path):
        self.log = open(log_path, "a")
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "sim.arcos", "--robots", "1", "--tcp-port", "0", "--no-pty",
             "--ideal", "--start", "0,0,0", "--startup-delay", "0", "--gt-rate", "50",
             "--lcm-url", gt_url], stdout=subprocess.PIPE, stderr=self.log, env=py_env(), text=True)
        self.endpoints = []
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline:
            line = self.proc.stdout.readline()
            if not line:
                break
            if line.strip() == "ready":
                return
            self.endpoints.append(json.loads(line))
        self.stop()
        raise RuntimeError(f"simulator did not start; see {log_path}")

    @property
    def url(self) -> str:
        return self.endpoints[0]["url"]

    def stop(self):
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(5)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        self.log.close()


class ArcosRig:
    """arcosd (robot 1) on memq:// verifying with ``key_file``; a signer with the same key."""

    ROBOT = 1

    def __init__(self, sim_url: str, gt_url: str, key_file, **settings):
        self.lc = lcm.LCM("memq://")
        self.bus = Bus(self.lc)
        opts = dict(cycle_s=0.05, reconnect_delay_s=0.2, sync_timeout_s=0.5, max_sync_attempts=100,
                    calib_dir=None)
        opts.update(settings)
        verifier = auth.verifier_from_args(key_args(key_file), time.monotonic, name="arcosd")
        self.d = ArcosDaemon(self.bus, self.ROBOT, sim_url, settings=Settings(**opts),
                             verifier=verifier)
        self.signer = auth.signer_from_args(key_args(key_file), "planner@base")
        self.gt_lc = lcm.LCM(gt_url)
        self.truth = None
        self.truth_log: list[tuple] = []         # (t, v, omega) of every ground-truth message
        self.gt_lc.subscribe("SIM_GROUND_TRUTH", self._on_truth)
        self.check_status = None
        self.lc.subscribe(channels.channel("ARCOS_CMD_CHECK", self.ROBOT), self._on_check)
        self.d.start()

    def _on_truth(self, ch, data):
        m = lcmtypes.sim_ground_truth_t.decode(data)
        if m.n:
            self.truth = (time.monotonic(), m.x_m[0], m.y_m[0], m.theta_rad[0], m.v_mps[0],
                          m.omega_radps[0])
            self.truth_log.append((self.truth[0], m.v_mps[0], m.omega_radps[0]))

    def _on_check(self, ch, data):
        self.check_status = lcmtypes.cmd_check_status_t.decode(data)

    def step(self):
        self.d.loop.run_once(0.01)
        while self.gt_lc.handle_timeout(0) > 0:
            pass

    def run_until(self, cond, timeout: float) -> bool:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            self.step()
            if cond():
                return True
        return False

    def idle(self, seconds: float):
        self.run_until(lambda: False, seconds)

    def up(self, timeout: float = 15) -> bool:
        return self.run_until(lambda: self.d.link is not None and self.d.link.up
                              and self.d.odo.updates > 2 and self.truth is not None, timeout)

    def send(self, msg, channel_key: str = "MOTION_CMD"):
        """Sign ``msg`` (robot 1) with the team key and publish it, whatever its fields."""
        msg.robot_id = self.ROBOT
        self.signer.publish(self.bus, channels.channel(channel_key, self.ROBOT), msg)

    def motion(self, mode=MC.MODE_VELOCITY, **fields):
        m = MC()
        m.mode = mode
        for k, v in fields.items():
            setattr(m, k, v)
        self.send(m)

    def stop_and_rest(self, timeout: float = 5.0) -> bool:
        self.motion(MC.MODE_ESTOP)
        t0 = time.monotonic()
        return self.run_until(lambda: self.truth[0] > t0 + 0.1 and abs(self.truth[4]) < 0.005
                              and abs(self.truth[5]) < 0.01, timeout)

    def peak_since(self, t0: float) -> tuple[float, float]:
        """Largest |v| and |omega| in the ground truth since ``t0``."""
        vs = [(abs(v), abs(w)) for t, v, w in self.truth_log if t >= t0]
        return (max(v for v, _ in vs), max(w for _, w in vs)) if vs else (0.0, 0.0)

    def publish_status_now(self):
        self.d.status.publish_auth()
        self.lc.handle_timeout(0)
        while self.lc.handle_timeout(0) > 0:
            pass

    def close(self):
        self.d.shutdown()
        self.d.loop.close()
