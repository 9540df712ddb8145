"""The hardware tier is deselected by default and really runs when given a port:
here the simulator's pty stands in for the robot's serial port."""
import json
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]


def test_hardware_tier_deselected_without_port(py_env):
    res = subprocess.run([sys.executable, "-m", "pytest", "-q", "tests/hardware"], cwd=REPO,
                         capture_output=True, text=True, env=py_env, timeout=120)
    assert "2 deselected" in res.stdout, res.stdout[-2000:]


def test_hardware_tier_against_simulator_pty(py_env, tmp_path):
    sim = subprocess.Popen([sys.executable, "-m", "sim.arcos", "--robots", "1", "--no-tcp",
                            "--startup-delay", "0"], stdout=subprocess.PIPE, text=True,
                           env={k: v for k, v in py_env.items() if k != "LCM_DEFAULT_URL"})
    try:
        pty = json.loads(sim.stdout.readline())["pty"]
        assert sim.stdout.readline().strip() == "ready"
        res = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider",
                              "tests/hardware", "--hardware-port", pty], cwd=REPO,
                             capture_output=True, text=True, env=py_env, timeout=180)
        assert res.returncode == 0, res.stdout[-3000:]
        assert "2 passed" in res.stdout
    finally:
        sim.terminate()
        sim.wait(10)
