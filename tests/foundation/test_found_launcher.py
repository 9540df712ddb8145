"""The launcher: team-file errors, supervision, restart with back-off, shutdown."""
import contextlib
import io
import os
import runpy
import signal
import subprocess
import sys
import textwrap
import time
import warnings
from pathlib import Path

import lcm
import pytest

import lcmtypes
from mrobot_common.daemon import ConfigError, FakeClock
from mrobot_launch import team as team_mod
from mrobot_launch.__main__ import plan
from mrobot_launch.supervisor import BACKOFF, FAILED, RUNNING, ProcSpec, Supervisor
from mrobot_launch.table import DAEMONS

SLEEPER = """
import os, signal, sys, time
if len(sys.argv) > 2 and sys.argv[2] == "stubborn":
    signal.signal(signal.SIGINT, signal.SIG_IGN)
with open(sys.argv[1], "a") as f:
    f.write(f"{os.getpid()}\\n")
time.sleep(600)
"""


def write_team(tmp_path: Path, body: str) -> Path:
    p = tmp_path / "team.toml"
    p.write_text(textwrap.dedent(body))
    return p


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    # a zombie still answers kill(0); read its state
    try:
        return Path(f"/proc/{pid}/stat").read_text().split()[2] != "Z"
    except OSError:
        return False


def _wait(pred, timeout=10.0):
    t = time.monotonic() + timeout
    while time.monotonic() < t:
        if pred():
            return True
        time.sleep(0.05)
    return False


def _pids(f: Path) -> list[int]:
    return [int(x) for x in f.read_text().split()] if f.exists() else []


@pytest.mark.parametrize("body, where", [
    ("[team]\nname = 3\n", ":2: team.name: must be a non-empty string"),
    ("[[robot]]\nid = 0\nmodel = \"p3dx-sh\"\n[[robot]]\nid = 0\nmodel = \"amigo\"\n",
     ":5: robot[1].id: duplicate robot id 0"),
    ("[[robot]]\nid = 1\nmodel = \"roomba\"\n", ":3: robot[0].model: unknown model 'roomba'"),
    ("[base]\ndaemons = [\"planner\", \"teleporter\"]\n", ":2: base.daemons: unknown daemon 'teleporter'"),
    ("[daemon.planner]\nrestart = \"sometimes\"\n", ":2: daemon.planner.restart: must be one of"),
    ("[team]\nname = \"x\"\n[[robot]]\nid = 2\nmodel = \"amigo\"\nstart = [1, 2]\n",
     ":6: robot[0].start: must be [x_m, y_m, theta_deg]"),
    ("[team\nname = 1\n", "TOML syntax error"),
    ("[teem]\n", ":1: teem: unknown section"),
])
def test_bad_team_file_names_file_line_and_field(tmp_path, body, where):
    path = write_team(tmp_path, body)
    with pytest.raises(ConfigError) as e:
        team_mod.load(path, known_daemons=DAEMONS)
    assert str(e.value).startswith(str(path))
    assert where in str(e.value)


def test_missing_team_file_is_a_config_error(tmp_path):
    with pytest.raises(ConfigError, match="cannot read team file"):
        team_mod.load(tmp_path / "nope.toml")


def test_cli_bad_team_file_exits_2(tmp_path, py_env):
    path = write_team(tmp_path, "[[robot]]\nid = -4\nmodel = \"amigo\"\n")
    res = subprocess.run([sys.executable, "-m", "mrobot_launch", str(path)], capture_output=True,
                         text=True, env=py_env, timeout=30)
    assert res.returncode == 2
    assert f"{path}:2: robot[0].id" in res.stderr


@pytest.mark.parametrize("path", sorted(Path(__file__).resolve().parents[2].glob("teams/*.toml")),
                         ids=lambda p: p.name)
def test_shipped_team_files_validate_and_plan(path):
    team = team_mod.load(path, known_daemons=DAEMONS)
    specs = plan(team, "all", "udpm://239.255.76.67:7667?ttl=0", Path("/tmp/x"))
    assert specs and all(s.argv for s in specs)


def test_plan_per_host(tmp_path):
    path = write_team(tmp_path, """
        [auth]
        key_file = "/etc/mrobot/team.key"
        [base]
        daemons = ["logger"]
        [[robot]]
        id = 4
        model = "p3dx-sh"
        daemons = ["arcosd"]
        links = { arcos = "/dev/ttyUSB0" }
        key_file = "/etc/mrobot/r4.key"
    """)
    team = team_mod.load(path, known_daemons=DAEMONS)
    names = lambda host: [s.name for s in plan(team, host, "memq://", tmp_path)]
    assert names("all") == ["arcosd@r4", "logger"]
    assert names("robot:4") == ["arcosd@r4"]
    assert names("base") == ["logger"]
    arcosd = plan(team, "robot:4", "memq://", tmp_path)[0]
    assert arcosd.argv[-10:] == ["--robot-id", "4", "--port", "/dev/ttyUSB0",
                                 "--key-file", "/etc/mrobot/r4.key",
                                 "--auth-state", str(tmp_path / "arcosd_r4.auth.json"),
                                 "--lcm-url", "memq://"]
    with pytest.raises(ConfigError, match="no such robot"):
        plan(team, "robot:9", "memq://", tmp_path)


def test_supervisor_restarts_with_exponential_backoff(tmp_path):
    clock = FakeClock()
    sup = Supervisor([ProcSpec("crasher", [sys.executable, "-c", "import sys; sys.exit(3)"],
                               restart="always")], clock=clock, backoff_initial_s=0.5,
                     backoff_max_s=2.0)
    p = sup.procs[0]
    sup.start_all()
    delays = []
    for _ in range(4):
        assert p.state == RUNNING
        p.popen.wait()
        t = clock.monotonic()
        sup.tick()
        assert p.state == BACKOFF and p.last_exit == 3
        delays.append(round(p.next_start - t, 3))
        clock.advance(p.next_start - t - 0.01)
        sup.tick()
        assert p.state == BACKOFF          # not yet
        clock.advance(0.02)
        sup.tick()
    sup.stop_all()
    assert delays == [0.5, 1.0, 2.0, 2.0] and p.restarts == 4


def test_on_failure_policy_leaves_clean_exit_alone(tmp_path):
    sup = Supervisor([ProcSpec("ok", [sys.executable, "-c", "pass"], restart="on-failure"),
                      ProcSpec("bad", [sys.executable, "-c", "raise SystemExit(2)"], restart="never")])
    sup.start_all()
    for p in sup.procs:
        p.popen.wait()
    sup.tick()
    assert [s["state"] for s in sup.summary()] == ["stopped", "failed"]
    assert sup.procs[1].state == FAILED
    sup.stop_all()


def test_config_error_exit_is_not_restarted():
    sup = Supervisor([ProcSpec("misconfigured", [sys.executable, "-c", "raise SystemExit(2)"],
                               restart="always")])
    sup.start_all()
    sup.procs[0].popen.wait()
    sup.tick()
    assert sup.procs[0].state == FAILED and sup.procs[0].restarts == 0
    assert "configuration error" in sup.procs[0].message
    sup.stop_all()


def _start_launcher(tmp_path, py_env, extra_proc="", grace=2.0):
    pa, pb = tmp_path / "a.pids", tmp_path / "b.pids"
    script = tmp_path / "sleeper.py"
    script.write_text(SLEEPER)
    path = write_team(tmp_path, f"""
        [team]
        name = "t"
        log_dir = "{tmp_path / 'logs'}"
        [[process]]
        name = "a"
        cmd = ["{{python}}", "{script}", "{pa}"]
        restart = "always"
        [[process]]
        name = "b"
        cmd = ["{{python}}", "{script}", "{pb}"]
        restart = "always"
        {extra_proc}
    """)
    proc = subprocess.Popen([sys.executable, "-m", "mrobot_launch", str(path), "--grace", str(grace),
                             "--backoff-max", "0.5"], env=py_env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    assert _wait(lambda: _pids(pa) and _pids(pb)), proc.stderr.read() if proc.poll() is not None else ""
    return proc, pa, pb


def test_sigterm_to_launcher_stops_every_child(tmp_path, py_env):
    proc, pa, pb = _start_launcher(tmp_path, py_env)
    children = _pids(pa) + _pids(pb)
    assert all(_alive(p) for p in children)
    proc.send_signal(signal.SIGTERM)
    assert proc.wait(timeout=20) == 0
    assert _wait(lambda: not any(_alive(p) for p in children), 5)
    assert (tmp_path / "logs" / "a.log").exists()


def test_sigkill_to_launcher_still_stops_every_child(tmp_path, py_env):
    proc, pa, pb = _start_launcher(tmp_path, py_env)
    children = _pids(pa) + _pids(pb)
    proc.kill()
    proc.wait(timeout=10)
    assert _wait(lambda: not any(_alive(p) for p in children), 10)


def test_child_ignoring_sigint_is_killed_after_grace(tmp_path, py_env):
    pc = tmp_path / "c.pids"
    extra = f"""
        [[process]]
        name = "c"
        cmd = ["{{python}}", "{tmp_path / 'sleeper.py'}", "{pc}", "stubborn"]
    """
    proc, pa, pb = _start_launcher(tmp_path, py_env, textwrap.dedent(extra), grace=1.0)
    assert _wait(lambda: _pids(pc))
    t0 = time.monotonic()
    proc.send_signal(signal.SIGINT)
    assert proc.wait(timeout=20) == 0
    elapsed = time.monotonic() - t0
    assert not _alive(_pids(pc)[0])
    assert elapsed >= 0.9            # it waited the grace period before SIGKILL
    assert "SIGKILL" in proc.stderr.read()


def test_killed_child_is_restarted_and_status_published(tmp_path, py_env, udpm_url):
    lc = lcm.LCM(udpm_url)
    statuses = []
    lc.subscribe("PROCESS_STATUS", lambda c, d: statuses.append(lcmtypes.process_status_t.decode(d)))
    env = dict(py_env, LCM_DEFAULT_URL=udpm_url)
    proc, pa, pb = _start_launcher(tmp_path, env)
    try:
        first = _pids(pa)[0]
        os.kill(first, signal.SIGKILL)
        assert _wait(lambda: len(_pids(pa)) == 2, 10), "child was not restarted"
        second = _pids(pa)[1]
        assert second != first and _alive(second)
        assert _alive(_pids(pb)[0]) and len(_pids(pb)) == 1   # the other one untouched

        def restarted():
            lc.handle_timeout(100)
            return any(s.name == "a" and s.restarts >= 1 and s.state == RUNNING for s in statuses)
        assert _wait(restarted, 10), [(s.name, s.state, s.restarts) for s in statuses]
        killed = [s for s in statuses if s.name == "a" and s.last_exit_code == -signal.SIGKILL]
        assert killed, "exit by SIGKILL not reported"
    finally:
        proc.send_signal(signal.SIGTERM)
        proc.wait(timeout=20)


def _module_help(monkeypatch, module: str, sub: list) -> str:
    """What ``python -m MODULE SUB... --help`` prints, run as ``-m`` runs it (the module as
    ``__main__``) in this process: no interpreter start-up per module."""
    out = io.StringIO()
    monkeypatch.setattr(sys, "argv", [module, *sub, "--help"])
    with warnings.catch_warnings(), contextlib.redirect_stdout(out):
        warnings.simplefilter("ignore", RuntimeWarning)    # the module is imported already
        with pytest.raises(SystemExit) as exit_:
            runpy.run_module(module, run_name="__main__", alter_sys=True)
    assert exit_.value.code in (0, None), (module, exit_.value.code)
    assert "usage:" in out.getvalue(), module
    return out.getvalue()


def test_every_table_row_builds_a_command_its_module_accepts(tmp_path, monkeypatch):
    """Each daemon of the process table runs a real module, and every option the
    table passes is one that module's --help documents."""
    from mrobot_launch.table import Ctx, build_argv
    path = write_team(tmp_path, """
        [[robot]]
        id = 0
        model = "p3dx-sh"
        [robot.links]
        arcos = "socket://127.0.0.1:8101"
        camera = "/dev/video0"
        mmt = "/dev/ttyUSB1"
        dio = "slcan:/dev/ttyACM0"
    """)
    team = team_mod.load(path, known_daemons=DAEMONS)
    for spec in DAEMONS.values():
        ctx = Ctx(team, team.robots[0] if spec.where == "robot" else None,
                  "udpm://239.255.76.67:7667?ttl=0", tmp_path)
        argv = build_argv(spec, ctx, [])
        if argv[1:2] == ["-m"]:
            sub = [a for a in argv[3:4] if not a.startswith("-")]
            text = _module_help(monkeypatch, argv[2], sub)
        else:   # an external tool (lcm-logger exits 1 after its help)
            res = subprocess.run([argv[0], "--help"], capture_output=True, text=True, timeout=60)
            text = res.stdout + res.stderr
            assert "usage" in text.lower(), spec.name
        for a in argv:
            if a.startswith("--"):
                assert a.split("=")[0] in text, (spec.name, a)
