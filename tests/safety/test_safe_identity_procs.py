"""Sender identity and replay protection against the real daemon: ``onboard.arcosd`` (a
process) driving the firmware simulator ``sim.arcos`` (a process) over TCP, in the
isolated network of `make test`; commands published by this test over udpm; what the
robot did read from the simulator's ground truth, what arcosd counted from its
``R0_ARCOS_AUTH`` status.

* kill -9 of arcosd right after it accepted commands: its successor accepts none of
  them again, nor a command signed before the kill and withheld (team HMAC key, as the
  launcher's default teams use).
* per-role keys: a command claiming to be the planner but signed with another robot's
  key, and another robot's correctly signed motion command, are rejected and counted;
  the robot does not move; the planner's own command moves it.

The first two run on the simulated clock (one ``python -m sim.clock``, at most x8, that
arcosd and the simulator follow): the test's pauses, signatures and stamps are simulated
seconds; its timeouts are wall seconds, backstops only."""
from __future__ import annotations

import json
import os
import random
import re
import signal
import subprocess
import sys
import threading
import time

import lcm
import pytest

import lcmtypes
from mrobot_common import auth, roles
from team_rig import make_key

MC = lcmtypes.motion_cmd_t
SCALE = 8


def _wall_wait(cond, timeout: float) -> bool:
    end = time.monotonic() + timeout
    while not cond():
        if time.monotonic() > end:
            return False
        time.sleep(0.01)
    return True


class Bus:
    """This test's LCM: the latest auth status (of the current arcosd pid) and ground truth,
    stamped with the simulated ``clock``'s time."""

    def __init__(self, url, clock):
        self.lc = lcm.LCM(url)
        self.clock = clock
        self.status: list = []
        self.truth: list = []           # (simulated time, v, omega)
        self.lc.subscribe("R0_ARCOS_AUTH", lambda c, d: self.status.append(
            (clock.time(), lcmtypes.auth_status_t.decode(d))))
        self.lc.subscribe("SIM_GROUND_TRUTH", self._truth)
        self.lc.subscribe("R0_STATE", lambda c, d: setattr(self, "state_t", clock.time()))
        self.state_t = 0.0
        self._stop = False
        self._t = threading.Thread(target=self._run, daemon=True)
        self._t.start()

    def _truth(self, c, d):
        m = lcmtypes.sim_ground_truth_t.decode(d)
        if m.n:
            self.truth.append((self.clock.time(), m.v_mps[0], m.omega_radps[0]))

    def _run(self):
        while not self._stop:
            self.lc.handle_timeout(50)

    def publish(self, data: bytes):
        self.lc.publish("R0_MOTION_CMD", data)

    def status_after(self, t0: float, cond, timeout: float):
        """The first status stamped after simulated time ``t0`` for which ``cond`` holds,
        within ``timeout`` wall seconds."""
        def fresh():
            return [s for t, s in self.status if t > t0]
        if _wall_wait(lambda: fresh() and cond(fresh()[-1]), timeout):
            return fresh()[-1]
        fresh = fresh()
        raise AssertionError(f"no such status within {timeout} wall s; last: "
                             f"{counts(fresh[-1]) if fresh else None}")

    def moving(self, t0: float, t1: float) -> float:
        return max((abs(v) for t, v, w in self.truth if t0 <= t <= t1), default=0.0)

    def close(self):
        self._stop = True
        self._t.join(2)


class Stack:
    def __init__(self, tmp, env, url, auth_argv):
        port = random.Random(os.getpid() + time.time_ns()).randint(20000, 40000)
        self.tmp, self.env, self.url = tmp, env, url
        self.sim = subprocess.Popen(
            [sys.executable, "-m", "sim.arcos", "--robots", "1", "--tcp-port", str(port),
             "--no-pty", "--ideal", "--start", "0,0,0", "--startup-delay", "0",
             "--gt-rate", "50", "--lcm-url", url],
            stdout=subprocess.PIPE, stderr=open(tmp / "sim.log", "w"), env=env, text=True)
        endpoints = []
        for line in self.sim.stdout:
            if line.strip() == "ready":
                break
            endpoints.append(json.loads(line))
        assert endpoints, (tmp / "sim.log").read_text()
        self.argv = [sys.executable, "-m", "onboard.arcosd", "--robot-id", "0",
                     "--port", endpoints[0]["url"], "--auth-state", str(tmp / "arcosd.auth.json"),
                     "--lcm-url", url, *auth_argv]
        self.arcosd = None
        self.starts = 0

    def start_arcosd(self, bus: Bus):
        self.starts += 1
        t0 = bus.clock.time()
        self.arcosd = subprocess.Popen(self.argv, env=self.env, stdout=subprocess.DEVNULL,
                                       stderr=open(self.tmp / f"arcosd{self.starts}.log", "w"))
        bus.status_after(t0, lambda s: True, 15)            # subscribed and publishing
        _wall_wait(lambda: bus.state_t > t0, 10)            # link up: states flow
        assert bus.state_t > t0, (self.tmp / f"arcosd{self.starts}.log").read_text()[-2000:]
        return t0

    def kill9(self):
        os.kill(self.arcosd.pid, signal.SIGKILL)
        self.arcosd.wait(5)

    def close(self):
        for p in (self.arcosd, self.sim):
            if p is not None and p.poll() is None:
                p.send_signal(signal.SIGTERM)
                try:
                    p.wait(10)
                except subprocess.TimeoutExpired:
                    p.kill()
                    p.wait()


@pytest.fixture
def rig(tmp_path, sim_clock, udpm_url):
    port = random.Random(os.getpid() * 7 + time.time_ns()).randint(20000, 60000)
    url = re.sub(r":\d+", f":{port}", udpm_url, count=1)   # our own ground truth
    master = sim_clock("--scale", SCALE, lcm_url=url)      # its clock beside it
    env = master.env
    made = []

    def make(auth_argv):
        bus = Bus(url, master.clock)
        st = Stack(tmp_path, env, url, auth_argv)
        made.append((bus, st))
        return bus, st
    yield make
    for bus, st in made:
        st.close()
        bus.close()


def counts(s) -> dict:
    return {k: getattr(s, k) for k in ("accepted", "bad_mac", "unknown_key", "replayed", "stale",
                                       "unsigned_rejected", "malformed", "last_rejection")}


def velocity(signer, clock, v=0.15):
    m = MC()
    m.utime, m.robot_id, m.mode, m.v_mps, m.valid_for_s = clock.utime(), 0, \
        MC.MODE_VELOCITY, v, 0.4
    return signer.sign(m).encode()


def signer(key_path, clock, sender="x"):
    """A signer whose signatures carry the simulated clock's time."""
    return auth.Signer(sender, auth.KeySource(key_path), wall=clock.time, mono=clock.monotonic)


def test_nothing_is_accepted_twice_across_a_kill9_of_arcosd(rig, tmp_path):
    key = make_key(tmp_path / "team.key")
    bus, st = rig(["--key-file", str(key)])
    clock = bus.clock
    st.start_arcosd(bus)
    planner = signer(key, clock, "planner@base")
    sent = []
    t_drive = clock.time()
    for _ in range(12):                     # 1.2 s at 10 Hz, as the planner drives
        sent.append(velocity(planner, clock))
        bus.publish(sent[-1])
        clock.sleep(0.1)
    withheld = velocity(planner, clock)     # signed after every accepted one, never sent
    clock.sleep(0.05)
    st.kill9()                              # no shutdown, no final save of the state
    assert bus.moving(t_drive, clock.time()) > 0.05, "the rig cannot see the robot move"
    clock.sleep(1.0)                        # the robot stops (link closed)
    t1 = st.start_arcosd(bus)
    clock.sleep(0.5)
    t_replay = clock.time()
    for data in sent + [withheld]:          # a captured stream, re-sent at its own pace
        bus.publish(data)
        clock.sleep(0.1)
    s = counts(bus.status_after(clock.time() + 1.05, lambda s: True, 4))   # after all of it
    assert s["accepted"] == 0, s
    assert s["replayed"] == len(sent) and s["stale"] == 1, s
    assert bus.moving(t_replay, clock.time()) < 0.02
    bus.publish(velocity(planner, clock))   # the live sender goes on at once
    assert bus.status_after(t1, lambda s: s.accepted == 1, 5).accepted == 1


def test_forged_sender_and_robot_to_robot_motion_rejected_by_arcosd(rig, tmp_path):
    keys = tmp_path / "keys"
    trust = roles.make_team_keys(keys, [0, 1])
    bus, st = rig(["--trust-file", str(trust), *roles.allow_args(0)])
    clock = bus.clock
    t0 = st.start_arcosd(bus)
    forged_key = tmp_path / "forged.key"    # robot 1's laptop: rmmt_daq@robot1's key
    auth.write_keyring(forged_key, auth.load_keyring(roles.key_path(keys, "rmmt_daq@robot1")))
    forger = signer(forged_key, clock)
    forger.sender_id = "planner@base"       # claims to be the planner
    robot1 = signer(roles.key_path(keys, "rmmt_daq@robot1"), clock)
    t_bad = clock.time()
    for _ in range(10):
        bus.publish(velocity(forger, clock, 0.3))
        bus.publish(velocity(robot1, clock, 0.3))
        clock.sleep(0.1)
    s = bus.status_after(t_bad + 1.0, lambda s: "wrong_key=10 not_allowed=10" in s.last_rejection, 5)
    assert s.accepted == 0 and s.bad_mac == 0, counts(s)
    assert bus.moving(t_bad, clock.time()) < 0.02
    planner = signer(roles.key_path(keys, "planner@base"), clock)
    t_ok = clock.time()
    for _ in range(10):
        bus.publish(velocity(planner, clock))
        clock.sleep(0.1)
    assert bus.status_after(t_ok, lambda s: s.accepted >= 8, 5).accepted >= 8
    assert bus.moving(t_ok, clock.time()) > 0.05
    assert t0 < t_bad


def test_demo_team_with_role_keys_deploys_and_a_robot_key_cannot_steer_another(tmp_path, py_env,
                                                                              udpm_url):
    """teams/demo.toml as shipped (per-role keys made by the launcher for this run): every
    robot's arcosd accepts the planner's commands and nothing else is rejected, while a
    process holding robot 5's rmmt_daq key (what robot 5's laptop holds) sends robot 3
    commands claiming to be the planner, and as itself: all counted, none obeyed. The team
    runs on the simulated clock (the launcher's --time-source bus); the waits are simulated
    seconds, and the team is stopped once they are done (its 30 s are a backstop)."""
    from team_rig import DEMO_TEAM, TeamRun
    out = tmp_path / "out"
    team = tmp_path / "team.toml"
    team.write_text(DEMO_TEAM.read_text().replace('log_dir = "out/demo"', f'log_dir = "{out}"'))
    run = TeamRun(team, 30.0, dict(py_env, LCM_DEFAULT_URL=udpm_url), time_source="bus")
    L, clock = run.listener, run.clock
    try:
        L.wait(lambda: len(L.auth) == 10 and all(s.accepted > 5 for s in L.auth.values()), 25,
               "every arcosd accepting the planner's commands")
        key5 = out / "keys" / "rmmt_daq@robot5.key"
        assert oct(os.stat(key5).st_mode & 0o777) == "0o600"
        forged = tmp_path / "forged.key"
        auth.write_keyring(forged, auth.load_keyring(key5))
        forger = auth.Signer("x", auth.KeySource(forged), wall=clock.time, mono=clock.monotonic)
        forger.sender_id = "planner@base"
        robot5 = auth.Signer("x", auth.KeySource(key5), wall=clock.time, mono=clock.monotonic)
        lc = lcm.LCM(udpm_url)
        for _ in range(20):
            for s in (forger, robot5):
                m = MC()
                m.utime, m.robot_id, m.mode, m.v_mps = clock.utime(), 3, \
                    MC.MODE_VELOCITY, 0.9
                lc.publish("R3_MOTION_CMD", s.sign(m).encode())
            clock.sleep(0.05)
        L.wait(lambda: "wrong_key=20 not_allowed=20" in L.auth[3].last_rejection, 5,
               "robot 3's arcosd counting the forgeries")
        before = {r: s.accepted for r, s in L.auth.items()}
        L.wait(lambda: all(L.auth[r].accepted > before[r] for r in before), 5,
               "the planner's commands still accepted")
    finally:
        run.end()                      # the checks are done (or one failed): no idle tail
        text = run.wait(600)           # wall seconds: a backstop only
    for r, s in L.auth.items():
        assert (s.bad_mac, s.unknown_key, s.replayed, s.stale, s.unsigned_rejected,
                s.malformed) == (0,) * 6, (r, counts(s))
        if r != 3:
            assert s.last_rejection == "", (r, s.last_rejection)
    assert run.proc.returncode == 0, text[-3000:]
    assert "signed with a key per role" in text, text[-3000:]
