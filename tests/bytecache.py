"""The project's byte-code, compiled once per test run.

Every multi-process test starts interpreters that import the project (daemons,
simulators, command-line tools: thousands in one ``make test``). With
``PYTHONDONTWRITEBYTECODE`` set, or a fresh clone, none of them finds a ``.pyc`` of the
project's own modules and each compiles them again (about 0.1 s of CPU per
daemon start, measured with ``python -X importtime``). The controller compiles every
stale module once before the workers start; reading a ``.pyc`` is allowed under
``PYTHONDONTWRITEBYTECODE`` (only writing one is not), and a module edited since is
compiled again on the next run (the ``.pyc`` records its source's time and size).
"""
from __future__ import annotations

import compileall
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
#: what child processes import (the generated LCM bindings included)
DIRS = ("mrobot_common", "mrobot_launch", "onboard", "host", "sim", "lcmtypes", "bench",
        "tests", "build/lcmgen")


def compile_project(config) -> None:
    if hasattr(config, "workerinput"):          # an xdist worker: the controller did it
        return
    for d in DIRS:
        if (REPO / d).is_dir():
            compileall.compile_dir(REPO / d, quiet=2, workers=1)
