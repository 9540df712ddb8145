"""Suite-wide fixtures.

`make test` runs pytest inside ``sim.isolate`` (a private network namespace), so
LCM_DEFAULT_URL points at a udpm group that cannot leave the machine. Run bare
(``pytest`` without the harness), the suite falls back to the ttl=0 simulation URL
so multicast still stays on this host.
"""
from __future__ import annotations

import os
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


def pytest_addoption(parser):
    parser.addoption("--hardware-port", default=None, metavar="URL",
                     help="run the hardware tier (tests/hardware) against a real robot "
                          "controller on this serial device or pyserial URL")


def pytest_collection_modifyitems(config, items):
    """Hardware tests are deselected (not skipped) unless --hardware-port is given."""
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
