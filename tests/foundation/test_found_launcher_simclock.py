"""The launcher on the simulated clock (``--time-source bus``) with real processes: the
firmware simulator and one arcosd, the clock master the launcher starts first. Its
``--duration`` and restart back-off are simulated seconds, a child killed with kill -9 is
dropped from the clock and its successor joins it, and the launcher leaves the clock
before the children stop."""
from __future__ import annotations

import json
import os
import random
import signal
import subprocess
import sys
import textwrap
import threading
import time

import lcm
import pytest

import lcmtypes
from mrobot_common.busclock import BusClock

RUNNING = lcmtypes.process_status_t.STATE_RUNNING


class Statuses:
    """The launcher's PROCESS_STATUS, with the simulated time each arrived at."""

    def __init__(self, url: str, clock: BusClock):
        self.lc, self.clock = lcm.LCM(url), clock
        self.last: dict = {}
        self.lc.subscribe("PROCESS_STATUS", self._on)
        self._stop = False
        self._t = threading.Thread(target=self._run, daemon=True)
        self._t.start()

    def _on(self, channel, data):
        m = lcmtypes.process_status_t.decode(data)
        self.last[m.name] = (self.clock.time(), m)

    def _run(self):
        while not self._stop:
            self.lc.handle_timeout(50)

    def running_pid(self, name: str, not_pid: int = 0, timeout_s: float = 120.0):
        """(pid, simulated time it was first seen running) of ``name`` other than ``not_pid``."""
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            seen = self.last.get(name)
            if seen and seen[1].state == RUNNING and seen[1].pid not in (0, not_pid):
                return seen[1].pid, seen[0]
            time.sleep(0.01)
        raise AssertionError(f"{name} not running within {timeout_s} s: {self.last.get(name)}")

    def close(self):
        self._stop = True
        self._t.join(2)


@pytest.fixture
def team_file(tmp_path):
    port = random.Random(os.getpid() + time.time_ns()).randint(20000, 40000)
    path = tmp_path / "team.toml"
    path.write_text(textwrap.dedent(f"""
        [team]
        name = "clocked"
        log_dir = "{tmp_path / 'out'}"
        [auth]
        insecure = true
        [sim]
        daemons = ["sim_arcos"]
        [[robot]]
        id = 0
        model = "p3dx-sh"
        start = [0.0, 0.0, 0.0]
        daemons = ["arcosd"]
        links = {{ arcos = "socket://127.0.0.1:{port}" }}
    """))
    return path


def test_launcher_runs_the_team_on_the_simulated_clock_and_a_killed_child_rejoins(
        team_file, tmp_path, py_env, udpm_url):
    env = dict(py_env, LCM_DEFAULT_URL=udpm_url)
    proc = subprocess.Popen([sys.executable, "-m", "mrobot_launch", str(team_file),
                             "--duration", "12", "--time-source", "bus", "--time-scale", "5",
                             "--grace", "3"], env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True, start_new_session=True)
    clock = st = None
    try:
        clock = BusClock(udpm_url, "test", wait_s=60.0)
        st = Statuses(udpm_url, clock)
        old, _ = st.running_pid("arcosd@r0")
        clock.sleep(2.0)
        t_kill = clock.time()
        os.kill(old, signal.SIGKILL)
        new, t_new = st.running_pid("arcosd@r0", not_pid=old)
        out, _ = proc.communicate(timeout=600)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
        if st is not None:
            st.close()
        if clock is not None:
            clock.close()
    assert proc.returncode == 0, out[-3000:]
    summary = json.loads((tmp_path / "out" / "sim_clock_summary.json").read_text())
    dropped = {d["name"]: d for d in summary["dropped"]}
    report = dict(restart_after_kill_s=round(t_new - t_kill, 3), sim_s=summary["sim_s"],
                  wall_s=summary["wall_s"], dropped=summary["dropped"])
    print(json.dumps(report))
    # the launcher's back-off (0.5 s) is simulated, the reap comes with its 0.1 s tick, and
    # while the successor starts time stands still
    assert 0.5 <= t_new - t_kill <= 0.8, report
    # the killed one dropped as gone; its successor, the simulator and the launcher itself
    # were participants until they left at the end of the 12 simulated seconds
    assert dropped[f"onboard.arcosd[{old}]"]["why"] == "process gone", report
    assert dropped[f"onboard.arcosd[{new}]"]["why"] == "left", report
    assert any(n.startswith("sim.arcos[") and d["why"] == "left" for n, d in dropped.items())
    launch = [d for n, d in dropped.items() if n.startswith("launch[")]
    assert launch and launch[0]["why"] == "left" and launch[0]["at_s"] >= 12.0, report
    assert "simulated clock" in out and "joined the simulated clock" in out, out[-3000:]


def test_time_scale_needs_the_bus_clock(team_file, capsys):
    from mrobot_launch import __main__ as launcher
    assert launcher.main([str(team_file), "--time-scale", "5", "--duration", "1"]) == 2
    assert "--time-scale: only with --time-source bus" in capsys.readouterr().err
