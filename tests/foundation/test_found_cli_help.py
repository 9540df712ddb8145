"""``--help`` of every CLI and daemon: every runnable module of the project and
every console script in pyproject.toml."""
import re
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
PACKAGES = ["mrobot_common", "mrobot_launch", "host", "onboard", "sim", "bench", "lcmtypes"]


def runnable_modules() -> list[str]:
    """Modules with a __main__ guard, and packages with a __main__.py."""
    mods = set()
    for pkg in PACKAGES:
        for f in (REPO / pkg).rglob("*.py"):
            if "__pycache__" in f.parts:
                continue
            rel = f.relative_to(REPO).with_suffix("")
            parts = list(rel.parts)
            text = f.read_text(errors="replace")
            if parts[-1] == "__main__":
                mods.add(".".join(parts[:-1]))
            elif re.search(r"^if __name__ == [\"']__main__[\"']", text, re.M):
                mods.add(".".join(parts))
    return sorted(mods)


def console_scripts() -> dict[str, str]:
    return tomllib.loads((REPO / "pyproject.toml").read_text())["project"]["scripts"]


def test_there_are_clis():
    mods = runnable_modules()
    assert {"mrobot_launch", "sim.isolate", "host.replay", "bench"} <= set(mods)


@pytest.mark.parametrize("module", runnable_modules())
def test_module_help(module, py_env):
    res = subprocess.run([sys.executable, "-m", module, "--help"], capture_output=True,
                         text=True, env=py_env, timeout=60, cwd=REPO)
    assert res.returncode == 0, res.stderr[-2000:]
    assert "usage:" in res.stdout.lower()
    assert len(res.stdout) > 100


@pytest.mark.parametrize("name", sorted(console_scripts()))
def test_console_script_targets_exist_and_run_as_modules(name):
    target = console_scripts()[name]
    mod, func = target.split(":")
    m = __import__(mod, fromlist=[func])
    assert callable(getattr(m, func))
    runnable = mod[:-len(".__main__")] if mod.endswith(".__main__") else mod
    mods = runnable_modules()
    assert runnable in mods or runnable.rsplit(".", 1)[0] in mods, \
        f"{name}: {runnable} must also run as python -m"
