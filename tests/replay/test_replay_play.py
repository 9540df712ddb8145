"""``host.replay play``: re-publishes what the log holds, with its timing, and refuses to
send commands where a robot could hear them."""
import os
import subprocess
import sys
import time

import lcm
import pytest

from host.replay import logread, play

from test_replay_reader import T0, _state


def _run(*args, env):
    return subprocess.run([sys.executable, "-m", "host.replay", "play", *map(str, args)],
                          capture_output=True, text=True, env=env, timeout=120)


def test_refuses_commands_on_a_network_robots_may_hear(demo_log, py_env):
    env = dict(py_env, MROBOT_ISOLATION="ttl0")
    for url in ("udpm://239.255.76.67:7667?ttl=1", "udpm://239.255.76.68:7668?ttl=0"):
        res = _run(demo_log, "--speed", "0", "--lcm-url", url, env=env)
        assert res.returncode == 2, res.stderr
        assert "refusing to play" in res.stderr and "R0_MOTION_CMD" in res.stderr
        assert "played" not in res.stdout


def test_commands_left_out_or_allowed(demo_log, py_env):
    env = dict(py_env, MROBOT_ISOLATION="ttl0")
    url = "udpm://239.255.76.68:7668?ttl=0"
    from mrobot_common import channels
    names = [e.channel for e in logread.events(demo_log, decode=False)]
    known = [n for n in names if channels.lookup(n) is not None]
    n_keep = sum(1 for n in known if not n.endswith("MOTION_CMD"))
    res = _run(demo_log, "--speed", "0", "--lcm-url", url, "--exclude", "MOTION_CMD", env=env)
    assert res.returncode == 0 and f"played {n_keep} messages" in res.stdout, res.stderr
    n_gt = names.count("SIM_GROUND_TRUTH")
    res = _run(demo_log, "--speed", "0", "--lcm-url", url, "--channels", "GROUND", env=env)
    assert res.returncode == 0 and f"played {n_gt} messages on 1 channel" in res.stdout


def test_isolation_rules(monkeypatch):
    assert play.isolation("memq://")[0]
    monkeypatch.setenv("MROBOT_ISOLATION", "ttl0")
    assert not play.isolation("udpm://239.255.76.68:7668?ttl=0")[0]
    import lcmtypes
    assert play.is_command_type(lcmtypes.motion_cmd_t)
    assert play.is_command_type(lcmtypes.calibration_write_t)
    assert play.is_command_type(lcmtypes.operator_cmd_t)
    assert play.is_command_type(lcmtypes.motor_enable_t)       # a type added later: no code
    assert not play.is_command_type(lcmtypes.robot_state_t)


def test_isolated_namespace_counts_as_safe_only_when_it_is():
    from mrobot_common import isolation as isolate
    safe, why = play.isolation("udpm://239.255.76.67:7667?ttl=0")
    if os.environ.get("MROBOT_ISOLATION") == "netns":
        assert safe == (not isolate.check_isolated()), why
    else:
        assert not safe


def test_republishes_bytes_in_order_with_timing(tmp_path):
    path = tmp_path / "p.lcmlog"
    log = lcm.EventLog(str(path), "w", overwrite=True)
    for i in range(10):
        log.write_event(T0 + i * 200_000, "R1_STATE", _state(i))
    log.write_event(T0 + 2_100_000, "R1_STATE", b"\x00broken")
    log.write_event(T0 + 2_200_000, "ELSEWHERE", b"foreign")
    log.close()
    lc = lcm.LCM("memq://")
    got = []
    lc.subscribe(".*", lambda ch, data: got.append((ch, data)))
    now = [100.0]
    slept = []

    def sleep(d):
        slept.append(d)
        now[0] += d

    keep = lambda ch: True                                    # noqa: E731
    res = play.play(path, lc, lambda ch: keep(ch) and ch != "ELSEWHERE", None, None, 2.0,
                    sleep=sleep, clock=lambda: now[0])
    while lc.handle_timeout(0) > 0:
        pass
    assert got == [("R1_STATE", _state(i)) for i in range(10)]
    assert res["held_undecodable"] == 1 and res["skipped"] == 1
    assert sum(slept) == pytest.approx(0.9)                   # 1.8 s of log at speed 2
    assert all(d == pytest.approx(0.1) for d in slept)


def test_plays_to_another_process_in_the_isolated_network(demo_log, py_env, udpm_url):
    """Through the real network stack: a subscriber in this process receives what the
    play process sends (inside `make test`'s namespace); outside it play refuses."""
    lc = lcm.LCM(udpm_url)
    got = []
    lc.subscribe("R[0-9]+_(STATE|MOTION_CMD)", lambda ch, data: got.append(ch))
    proc = subprocess.Popen([sys.executable, "-m", "host.replay", "play", str(demo_log),
                             "--speed", "4", "--end", "4", "--lcm-url", udpm_url],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=py_env)
    deadline = time.monotonic() + 60
    while proc.poll() is None and time.monotonic() < deadline:
        lc.handle_timeout(50)
    while lc.handle_timeout(100) > 0:
        pass
    out, err = proc.communicate(timeout=30)
    if os.environ.get("MROBOT_ISOLATION") == "netns":
        assert proc.returncode == 0, err
        want = sum(1 for e in logread.events(demo_log, channel_regex="_(STATE|MOTION_CMD)$",
                                             decode=False)
                   if e.utime < logread.first_timestamp(demo_log) + 4_000_000)
        assert len(got) >= 0.9 * want and "R2_MOTION_CMD" in got
    else:
        assert proc.returncode == 2 and "refusing to play" in err
