"""The launcher's ``foxglove`` row: a team file that lists it in its base daemons gets
``python -m host.foxglove`` with the team file and the team's LCM URL; the daemon's
usage errors exit 2 naming the option, a port it cannot bind exits 1 saying so."""
import json
import socket
import subprocess
import sys

from cli_props import check_usage_error
from host.foxglove.__main__ import main


def test_team_file_lists_the_bridge(tmp_path, repo_root, py_env):
    text = (repo_root / "teams/demo.toml").read_text()
    assert 'daemons = ["planner", "logger"]' in text
    team = tmp_path / "team.toml"
    team.write_text(text.replace('daemons = ["planner", "logger"]',
                                 'daemons = ["planner", "logger", "foxglove"]'))
    r = subprocess.run([sys.executable, "-m", "mrobot_launch", str(team), "--dry-run"],
                       cwd=tmp_path, env=py_env, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    rows = {p["name"]: p for p in json.loads(r.stdout)}
    argv = rows["foxglove"]["argv"]
    assert argv[1:5] == ["-m", "host.foxglove", "--team", str(team)]
    planner = rows["planner"]["argv"]
    team_url = planner[planner.index("--lcm-url") + 1]
    assert argv[-2:] == ["--lcm-url", team_url] and team_url.startswith("udpm://239.")


def test_usage_errors():
    check_usage_error(main, ["--port", "70000"], names=["--port"])
    check_usage_error(main, ["--port", "nan"], names=["--port"])


def test_port_in_use_is_a_clear_error(py_env):
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        r = subprocess.run([sys.executable, "-m", "host.foxglove", "--port", str(port),
                            "--lcm-url", "memq://"], env=py_env, capture_output=True,
                           text=True, timeout=60)
    assert r.returncode == 1, r.stderr
    assert f"cannot serve on 127.0.0.1:{port}" in r.stderr and "in use" in r.stderr
    assert "Traceback" not in r.stderr
