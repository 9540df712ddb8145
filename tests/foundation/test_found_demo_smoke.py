"""The demo machinery end to end: launcher + firmware simulator + log recorder
inside the isolated network, then the replay tool on the recorded log."""
import json
import subprocess
import sys
import textwrap

from mrobot_common import isolation as isolate


def test_launcher_records_ground_truth_log(tmp_path, py_env):
    team = tmp_path / "team.toml"
    team.write_text(textwrap.dedent(f"""
        [team]
        name = "smoke"
        log_dir = "{tmp_path / 'out'}"
        [sim]
        daemons = ["sim_arcos"]
        [base]
        daemons = ["logger"]
        [[robot]]
        id = 0
        model = "p3dx-sh"
        start = [0.5, -1.0, 30.0]
        links = {{ arcos = "socket://127.0.0.1:8301" }}
        [[robot]]
        id = 1
        model = "amigo"
        radius_m = 0.1
        links = {{ arcos = "socket://127.0.0.1:8302" }}
    """))
    argv, env, mode = isolate.isolated_command(
        [sys.executable, "-m", "mrobot_launch.demo", "--team", str(team), "--duration", "4",
         "--out", str(tmp_path / "out"), "--no-console"], require=True)
    env.update({k: v for k, v in py_env.items() if k == "PYTHONPATH"})
    res = subprocess.run(argv, env=env, capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stdout[-3000:] + res.stderr[-3000:]
    log = tmp_path / "out" / "run.lcmlog"
    assert log.stat().st_size > 0
    assert "SIM_GROUND_TRUTH" in res.stdout          # the demo printed `replay info`
    info = json.loads(subprocess.run([sys.executable, "-m", "host.replay", "info", "--json", str(log)],
                                     capture_output=True, text=True, env=py_env).stdout)
    rows = {r["channel"]: r for r in info["channels"]}
    gt = rows["SIM_GROUND_TRUTH"]
    assert gt["count"] >= 20 and 7.0 < gt["rate_hz"] < 12.0 and gt["decode_errors"] == 0
    assert "PROCESS_STATUS" in rows
    # ground truth carries the team's start pose
    from host.replay.logread import events
    first = next(e.msg for e in events(log, only={"SIM_GROUND_TRUTH"}))
    assert first.n == 2 and abs(first.x_m[0] - 0.5) < 0.05 and abs(first.y_m[0] + 1.0) < 0.05
