"""``host.replay info``: damage, clocks, robots; clear errors and exit codes for files
that are not logs (issue: '0 events ... truncated' for a non-log, no resync count)."""
import json
import subprocess
import sys

import lcm

from host.replay.info import summarize

from test_replay_reader import T0, write_log


def replay(*args, env):
    return subprocess.run([sys.executable, "-m", "host.replay", *map(str, args)],
                          capture_output=True, text=True, env=env, timeout=120)


def test_not_a_log_says_so_and_exits_1(tmp_path, py_env):
    junk = tmp_path / "photo.jpg"
    junk.write_bytes(b"\xff\xd8\xff\xe0" + bytes(range(256)) * 20)
    res = replay("info", junk, env=py_env)
    assert res.returncode == 1, res
    assert "is not an LCM log" in res.stderr and "Traceback" not in res.stderr
    assert "truncated" not in res.stdout + res.stderr and res.stdout == ""


def test_missing_log_exits_1_like_every_io_error(tmp_path, py_env):
    for cmd in (["info"], ["metrics"], ["export", "--out", tmp_path / "o"],
                ["plot", "--out", tmp_path / "p"], ["play", "--lcm-url", "memq://"]):
        res = replay(cmd[0], tmp_path / "none.lcmlog", *cmd[1:], env=py_env)
        assert res.returncode == 1 and "no such log" in res.stderr, (cmd, res.stderr)


def test_damaged_log_reports_resyncs_and_lost_records(tmp_path, py_env):
    from host.replay import logread
    path = tmp_path / "d.lcmlog"
    write_log(path, 30)
    offs = [e.offset for e in logread.raw_events(path)]
    raw = bytearray(path.read_bytes())
    for k in (4, 11, 12):
        raw[offs[k]:offs[k] + 4] = b"ZZZZ"
    path.write_bytes(bytes(raw) + raw[:20])             # and a partial record at the end
    s = summarize(path)
    assert s["resyncs"] == 2 and s["records_lost"] == 3 and s["events"] == 27
    assert s["truncated"] and s["truncated_bytes"] == 20
    res = replay("info", path, env=py_env)
    assert res.returncode == 0
    assert "2 resync(s) over damaged data" in res.stdout and "3 record(s) lost" in res.stdout
    assert "last record truncated (20 bytes)" in res.stdout


def test_clock_range_and_per_robot_summary(demo_log):
    s = summarize(demo_log)
    c = s["clock"]
    assert c["log_first"].endswith("Z") and c["log_first"] < c["log_last"]
    assert 0 <= c["receive_minus_message_s"]["median"] < 0.05      # same machine: ms
    assert c["sim_time_s"][1] > c["sim_time_s"][0]
    robots = {r["robot_id"]: r for r in s["robots"]}
    assert set(robots) == {0, 1, 2}
    for r in robots.values():
        assert 9.0 < r["state_rate_hz"] < 11.0 and r["commands"] > 40
        assert r["odometry_distance_m"] > 0.05 and r["last_link_state"] == "up"
        assert "R%d_STATE" % r["robot_id"] in r["channels"]
    assert "R0_CAMERA_FRAME" in robots[0]["channels"]
    assert s["resyncs"] == 0 and not s["truncated"] and s["decode_errors"] == 0
    assert s["unknown_channel_events"] > 0                 # LCM_SELF_TEST of the recorder


def test_table_output(demo_log, py_env):
    res = replay("info", demo_log, env=py_env)
    assert res.returncode == 0, res.stderr
    out = res.stdout
    assert "damage: no damage" in out and "log clock: " in out and "message clock:" in out
    assert "simulated time:" in out
    lines = [ln for ln in out.splitlines() if ln.strip().startswith(("0 ", "1 ", "2 "))]
    assert len(lines) == 3 and all(ln.rstrip().endswith("up") for ln in lines)
    js = json.loads(replay("info", "--json", demo_log, env=py_env).stdout)
    assert js["events"] == sum(r["count"] for r in js["channels"])


def test_empty_log(tmp_path, py_env):
    path = tmp_path / "e.lcmlog"
    lcm.EventLog(str(path), "w", overwrite=True).close()
    res = replay("info", path, env=py_env)
    assert res.returncode == 0 and "0 events" in res.stdout and "(empty log)" in res.stdout
    assert "damage: no damage" in res.stdout
    res = replay("metrics", path, env=py_env)
    assert res.returncode == 1 and "no poses" in res.stderr


def test_decode_errors_per_channel(tmp_path):
    path = tmp_path / "b.lcmlog"
    log = lcm.EventLog(str(path), "w", overwrite=True)
    log.write_event(T0, "R4_STATE", b"\x00" * 30)
    log.close()
    s = summarize(path)
    assert s["decode_errors"] == 1 and s["channels"][0]["decode_errors"] == 1
