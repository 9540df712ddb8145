"""The layers of docs/foundation.md, checked on every import statement of the shipped code
(module level and inside functions alike): ``lcmtypes`` and ``mrobot_common`` are the
ground and import no other layer; ``onboard`` and ``host`` stand on it side by side and
never import each other; nothing shipped imports ``sim``. The one exception is the
process-replay harness, which runs daemons of every layer against the simulator's parts
as openpilot's does."""
from __future__ import annotations

import ast
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
SHIPPED = ("lcmtypes", "mrobot_common", "mrobot_launch", "onboard", "host")

# layer -> the top-level packages it must never import
FORBIDDEN = {
    "lcmtypes": {"mrobot_common", "mrobot_launch", "onboard", "host", "sim"},
    "mrobot_common": {"mrobot_launch", "onboard", "host", "sim"},
    "onboard": {"host", "sim"},
    "host": {"onboard", "sim"},
    # the launcher starts daemons as processes and reads team files (which the planner
    # also reads): it imports neither layer's code
    "mrobot_launch": {"onboard", "host", "sim"},
}
# the process-replay harness: runs onboard daemons and the simulator's box and world
REPLAY_HARNESS = {"host/replay/procreplay.py", "host/replay/rmmt_spec.py",
                  "host/replay/specs.py"}


def imported_modules(source: str) -> list[tuple[int, str]]:
    """(line, module) of every import in ``source``, nested ones included."""
    out = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            out += [(node.lineno, a.name) for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            out.append((node.lineno, node.module))
    return out


def violations(rel: str, source: str) -> list[str]:
    layer = rel.split("/", 1)[0]
    if rel in REPLAY_HARNESS:
        return []
    bad = FORBIDDEN.get(layer, set())
    return [f"{rel}:{line}: {layer} imports {mod}" for line, mod in imported_modules(source)
            if mod.split(".", 1)[0] in bad]


def shipped_files():
    for top in SHIPPED:
        for path in sorted((REPO / top).rglob("*.py")):
            yield path.relative_to(REPO).as_posix(), path


def test_no_import_crosses_a_layer():
    found = []
    for rel, path in shipped_files():
        found += violations(rel, path.read_text(encoding="utf-8"))
    assert not found, "imports across layers:\n" + "\n".join(found)


def test_the_check_sees_every_kind_of_crossing():
    """The checker itself: each forbidden form is caught, the allowed ones are not."""
    assert violations("onboard/x.py", "from host.localizer.fusion import Rig\n")
    assert violations("onboard/x.py", "def f():\n    import host.rmmt.grid\n")
    assert violations("host/rmmt/x.py", "from onboard.rmmt_daq import commands as cm\n")
    assert violations("mrobot_launch/x.py", "from sim import isolate\n")
    assert violations("mrobot_launch/x.py", "from host.planner import live\n")
    assert violations("mrobot_common/x.py", "import onboard.odometry\n")
    assert violations("host/console/x.py", "from sim.camera import render\n")
    assert not violations("host/replay/rmmt_spec.py", "from sim.rmmt.world import SimRmmt\n")
    assert not violations("onboard/x.py", "from mrobot_common import auth\nimport lcmtypes\n")
    assert not violations("host/x.py", "from .grid import Grid\nimport hostname\n")
    assert sum(1 for _ in shipped_files()) > 100
