"""Malformed and foreign LCM messages on every channel every daemon subscribes to: random
bytes, truncated messages, other types, a right fingerprint with a garbage body. Each
daemon (real processes in the isolated network) counts them per channel, keeps running,
still acts on a valid message afterwards, and exits 0 on SIGTERM."""
from __future__ import annotations

import random
import signal
import subprocess
import sys
import time

import lcm

import lcmtypes
from mrobot_common import auth
from team_rig import make_key

N = 100                 # the Bus logs the running count at 1, 10 and 100


def garbage(cls, rng: random.Random, k: int) -> bytes:
    good = cls().encode() if cls is not lcmtypes.camera_frame_t else _frame()
    foreign = [lcmtypes.robot_state_t, lcmtypes.motion_cmd_t, lcmtypes.link_status_t,
               lcmtypes.sim_ground_truth_t, lcmtypes.auth_status_t]
    kind = k % 4
    if kind == 0:
        return bytes(rng.getrandbits(8) for _ in range(rng.randint(0, 300)))
    if kind == 1:
        return good[: rng.randint(0, len(good) - 1)]
    if kind == 2:
        other = rng.choice([c for c in foreign if c is not cls])
        return other().encode()
    return good[:8] + bytes(rng.getrandbits(8) for _ in range(rng.randint(1, 7)))   # short body


def _frame() -> bytes:
    m = lcmtypes.camera_frame_t()
    return m.encode()


DAEMONS = {
    "arcosd": (["onboard.arcosd", "--robot-id", "3", "--port", "/nonexistent/tty"],
               {"R3_MOTION_CMD": lcmtypes.motion_cmd_t, "R3_CALIB_WRITE": lcmtypes.calibration_write_t}),
    "planner": (["host.planner"], {"R3_STATE": lcmtypes.robot_state_t,
                                   "R7_STATE": lcmtypes.robot_state_t}),
    "localizer": (["host.localizer", "daemon", "--robot-id", "3", "--intrinsics", "thesis"],
                  {"R3_CAMERA_FRAME": lcmtypes.camera_frame_t, "R3_STATE": lcmtypes.robot_state_t}),
    "sim_camera": (["sim.camera", "publish", "--robot-id", "3"],
                   {"SIM_GROUND_TRUTH": lcmtypes.sim_ground_truth_t}),
}


def _catches_sigterm(pid: int) -> bool:
    """The process has installed its SIGTERM handler (its loop is about to run): bit 15-1
    of SigCgt in /proc/PID/status. A daemon killed before that dies of the signal."""
    try:
        for line in open(f"/proc/{pid}/status"):
            if line.startswith("SigCgt:"):
                return bool(int(line.split()[1], 16) >> (signal.SIGTERM - 1) & 1)
    except OSError:
        pass
    return False


def _wait_started(procs, lc, timeout=60.0):
    """Every daemon running its loop (however long a loaded machine takes to start it):
    each has its SIGTERM handler, then arcosd's first auth status shows its loop turning;
    a second more for the subscriptions made just after the handlers."""
    seen = []
    sub = lc.subscribe("R3_ARCOS_AUTH", lambda c, d: seen.append(d))
    end = time.monotonic() + timeout
    while time.monotonic() < end and not (seen and all(_catches_sigterm(p.pid) for p in procs.values())):
        lc.handle_timeout(100)
        assert all(p.poll() is None for p in procs.values()), {n: p.poll() for n, p in procs.items()}
    lc.unsubscribe(sub)
    assert seen and all(_catches_sigterm(p.pid) for p in procs.values()), "daemons did not start"
    time.sleep(1.0)


def test_malformed_and_foreign_messages_are_counted_never_fatal(tmp_path, py_env, udpm_url):
    key = make_key(tmp_path / "team.key")
    env = dict(py_env, LCM_DEFAULT_URL=udpm_url)
    procs = {}
    for name, (argv, _) in DAEMONS.items():
        extra = ["--key-file", str(key)] if name in ("arcosd", "planner") else []
        procs[name] = subprocess.Popen([sys.executable, "-m", *argv, *extra, "--lcm-url", udpm_url],
                                       env=env, stdout=subprocess.DEVNULL,
                                       stderr=open(tmp_path / f"{name}.log", "w"))
    lc = lcm.LCM(udpm_url)
    auth_seen = []
    lc.subscribe("R3_ARCOS_AUTH", lambda c, d: auth_seen.append(lcmtypes.auth_status_t.decode(d)))
    rng = random.Random(5)
    try:
        _wait_started(procs, lc)
        channels = {}
        for _, chans in DAEMONS.values():
            channels.update(chans)
        for k in range(N):
            for ch, cls in channels.items():
                lc.publish(ch, garbage(cls, rng, k))
            time.sleep(0.004)
        # a valid, signed command afterwards is still obeyed by arcosd's verifier
        signer = auth.Signer("test@base", auth.KeySource(key))
        m = lcmtypes.motion_cmd_t()
        m.utime, m.robot_id, m.mode = int(time.time() * 1e6), 3, lcmtypes.motion_cmd_t.MODE_STOP
        lc.publish("R3_MOTION_CMD", signer.sign(m).encode())
        end = time.monotonic() + 5
        while time.monotonic() < end and not (auth_seen and auth_seen[-1].accepted >= 1):
            lc.handle_timeout(100)
        alive = {n: p.poll() is None for n, p in procs.items()}
    finally:
        for p in procs.values():
            if p.poll() is None:
                p.send_signal(signal.SIGTERM)
        codes = {n: p.wait(15) for n, p in procs.items()}
    assert all(alive.values()), alive
    assert codes == dict.fromkeys(DAEMONS, 0), codes
    for name, (_, chans) in DAEMONS.items():
        log = (tmp_path / f"{name}.log").read_text()
        assert "Traceback" not in log, f"{name}:\n{log[-3000:]}"
        for ch in chans:
            assert f"{ch}: {N} undecodable message(s)" in log, f"{name} did not count {ch}:\n{log[-2000:]}"
    st = auth_seen[-1]
    assert st.accepted == 1, st
    assert (st.bad_mac, st.unknown_key, st.replayed, st.unsigned_rejected, st.malformed) == (0,) * 5
