"""Suite-wide fixtures.

`make test` runs pytest inside ``sim.isolate`` (a private network namespace), so
LCM_DEFAULT_URL points at a udpm group that cannot leave the machine. Run bare
(``pytest`` without the harness), the suite falls back to the ttl=0 simulation URL
so multicast still stays on this host.
"""
from __future__ import annotations

import os
import re
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

from mrobot_common.lcmbus import SIM_FALLBACK_URL  # noqa: E402

if not os.environ.get("MROBOT_ISOLATION"):
    os.environ["LCM_DEFAULT_URL"] = SIM_FALLBACK_URL
    os.environ["MROBOT_ISOLATION"] = "ttl0"


def _worker_url(url: str, worker: str) -> str:
    """pytest-xdist runs tests side by side in one namespace: each worker (``gw0``,
    ``gw1``, ...) gets a udpm port of its own, so two simulators running at once never
    hear each other's ground truth or commands. Same group, same ttl=0."""
    m = re.fullmatch(r"(udpm://[0-9.]+):(\d+)(\?.*)?", url)
    n = re.fullmatch(r"gw(\d+)", worker or "")
    if not (m and n):
        return url
    return f"{m.group(1)}:{int(m.group(2)) + 100 + int(n.group(1))}{m.group(3) or ''}"


os.environ["LCM_DEFAULT_URL"] = _worker_url(os.environ["LCM_DEFAULT_URL"],
                                            os.environ.get("PYTEST_XDIST_WORKER", ""))


def pytest_addoption(parser):
    parser.addoption("--hardware-port", default=None, metavar="URL",
                     help="run the hardware tier (tests/hardware) against a real robot "
                          "controller on this serial device or pyserial URL")


# Fixtures that only a test starting other processes asks for (a child's environment, the
# namespace's udpm bus), and modules whose tests start processes without them.
PROCESS_FIXTURES = {"py_env", "udpm_url"}
PROCESS_MODULES = {
    "test_found_cli_help.py", "test_found_daemon_loop.py", "test_found_isolate.py",
    "test_found_packaging.py", "test_found_subproc.py", "test_found_hardware_tier.py",
    "test_console_browser.py", "test_scanner_browser.py", "test_console_cli.py",
    "test_demo_deployment.py", "test_rmmt_processes.py", "test_loc_cli.py",
    "test_loc_cli_input.py", "test_plan_cli.py", "test_plan_study.py",
    "test_cam_camerad_cli.py", "test_sim_arcos_live.py",
}


def _starts_processes(item) -> bool:
    if PROCESS_FIXTURES & set(getattr(item, "fixturenames", ())):
        return True
    return item.path.name in PROCESS_MODULES or item.get_closest_marker("multiprocess") is not None


def pytest_configure(config):
    config.addinivalue_line(
        "markers", "multiprocess: starts other processes (daemons, simulators, a browser); "
                   "`make test-fast` leaves these out")


def pytest_collection_modifyitems(config, items):
    """Tests that start processes get the ``multiprocess`` marker (``make test-fast`` runs
    ``-m 'not multiprocess'``). Hardware tests are deselected (not skipped) unless
    --hardware-port is given."""
    for item in items:
        if _starts_processes(item) and item.get_closest_marker("multiprocess") is None:
            item.add_marker(pytest.mark.multiprocess)
    if config.getoption("--hardware-port"):
        return
    keep, drop = [], []
    for item in items:
        (drop if item.get_closest_marker("hardware") else keep).append(item)
    if drop:
        config.hook.pytest_deselected(items=drop)
        items[:] = keep


@pytest.fixture
def hardware_port(request) -> str:
    return request.config.getoption("--hardware-port")


@pytest.fixture
def udpm_url() -> str:
    """LCM URL for multi-process tests (isolated namespace, or ttl=0 fallback)."""
    url = os.environ["LCM_DEFAULT_URL"]
    assert url.startswith("udpm://239.") and ("ttl=0" in url), url
    return url


@pytest.fixture
def memq_lcm():
    import lcm
    return lcm.LCM("memq://")


@pytest.fixture
def repo_root() -> Path:
    return REPO


@pytest.fixture
def py_env() -> dict:
    """Environment for child Python processes that import the project."""
    env = dict(os.environ)
    env["PYTHONPATH"] = str(REPO) + os.pathsep + env.get("PYTHONPATH", "")
    env.setdefault("PYTHONUNBUFFERED", "1")
    return env
