"""A NON-editable install (pip into a temporary target, no network, no build isolation)
ships the localiser's C sources and builds the native kernel from them, ships the LCM
type sources, and installs no top-level package that collides with other robotics software
on a robot laptop (ROS 2 installs a top-level ``launch``)."""
from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def installed(tmp_path_factory):
    target = tmp_path_factory.mktemp("install") / "site"
    src = tmp_path_factory.mktemp("src") / "mrobot"
    # a clean copy of the sources (no build/ or .venv), as a fresh clone would be
    shutil.copytree(REPO, src, ignore=shutil.ignore_patterns(
        ".venv", "build", "out", ".git", "*.egg-info", "__pycache__", ".pytest_cache",
        ".hypothesis"))
    res = subprocess.run([sys.executable, "-m", "pip", "install", "--no-deps", "--no-build-isolation",
                          "--no-index", "--disable-pip-version-check", "-q", "--target", str(target),
                          str(src)], capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stdout[-2000:] + res.stderr[-3000:]
    return target


def test_no_colliding_top_level_packages(installed):
    top = {p.name for p in installed.iterdir() if p.is_dir() and not p.name.endswith(".dist-info")}
    for bad in ("common", "launch", "bench", "tests"):
        assert bad not in top, f"installs a top-level {bad!r}: {sorted(top)}"
    assert {"mrobot_common", "mrobot_launch", "lcmtypes", "host", "onboard", "sim"} <= top


def test_c_sources_and_lcm_types_are_shipped(installed):
    for name in ("localizer/_gn_kernel.c", "localizer/_p3p_kernel.c", "localizer/_solve_kernel.c",
                 "localizer/_detect_kernel.c", "localizer/_loc_native.h", "planner/_step_kernel.c"):
        assert (installed / "host" / name).stat().st_size > 1000, name
    assert len(list((installed / "lcmtypes").glob("*.lcm"))) == len(list((REPO / "lcmtypes").glob("*.lcm")))


def test_installed_copy_builds_the_native_kernel(installed, tmp_path):
    if shutil.which(os.environ.get("CC", "cc")) is None:
        if os.environ.get("CI"):
            pytest.fail("CI must build the native kernels: no C compiler found")
        pytest.skip("no C compiler: the numpy path is used (tested elsewhere)")
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    env["PYTHONPATH"] = str(installed)
    code = ("import sys; from pathlib import Path; from host.localizer import gn_native as g; "
            f"assert Path(g.__file__).is_relative_to({str(installed)!r}), g.__file__; "
            f"lib = g.load(build_dir=Path({str(tmp_path)!r})); print(g.library_path(Path({str(tmp_path)!r})))")
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env,
                         cwd=tmp_path, timeout=300)
    assert res.returncode == 0, res.stderr[-3000:]
    lib = Path(res.stdout.strip())
    assert lib.exists() and lib.stat().st_size > 1000 and lib.parent == tmp_path
