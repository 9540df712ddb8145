"""The simulator shares no code with the host driver, so the two can disagree."""
from __future__ import annotations

import ast
from pathlib import Path

import sim.arcos

SIM_DIR = Path(sim.arcos.__file__).parent


def test_no_module_of_sim_arcos_imports_the_driver():
    offenders = []
    for path in sorted(SIM_DIR.glob("*.py")):
        for node in ast.walk(ast.parse(path.read_text())):
            names = ([a.name for a in node.names] if isinstance(node, ast.Import) else
                     [node.module or ""] if isinstance(node, ast.ImportFrom) else [])
            offenders += [f"{path.name}: {n}" for n in names if n.split(".")[0] == "onboard"]
    assert not offenders, offenders
