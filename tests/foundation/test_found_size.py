"""Size guard on the shipped code: no function over 80 lines and no class over 300 (the
developers' guide: functions past ~80 lines get split; a class that big has more than one
job). Every .py of the shipped packages and the simulator is parsed with ``ast``; a
function's size runs from its ``def`` line to its last line (nested functions count in
their parent and on their own), a class's from its ``class`` line to its last."""
from __future__ import annotations

import ast
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
PACKAGES = ("onboard", "host", "sim", "mrobot_common", "mrobot_launch", "lcmtypes")
MAX_FUNCTION_LINES = 80
MAX_CLASS_LINES = 300

# Over the limit and allowed for now, "path::qualified name". Remove an entry when its
# split lands (test_every_allowed_entry_is_still_over says which have).
ALLOWED: set[str] = set()


def oversized(rel: str, source: str) -> list[tuple[str, str]]:
    """(``path::name``, what) for every function and class of ``source`` over its limit,
    outermost first."""
    found = []

    def visit(node, prefix):
        for child in ast.iter_child_nodes(node):
            if isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
                name = prefix + child.name
                is_class = isinstance(child, ast.ClassDef)
                limit = MAX_CLASS_LINES if is_class else MAX_FUNCTION_LINES
                lines = child.end_lineno - child.lineno + 1
                if lines > limit:
                    found.append((f"{rel}::{name}", f"{'class' if is_class else 'function'} of "
                                  f"{lines} lines (limit {limit}), line {child.lineno}"))
                visit(child, name + ".")
            else:
                visit(child, prefix)

    visit(ast.parse(source, rel), "")
    return found


def shipped_oversized() -> list[tuple[str, str]]:
    found = []
    for top in PACKAGES:
        for path in sorted((REPO / top).rglob("*.py")):
            found += oversized(path.relative_to(REPO).as_posix(), path.read_text(encoding="utf-8"))
    return found


def test_no_shipped_function_or_class_is_over_its_limit():
    over = [f"{key}: {what}" for key, what in shipped_oversized() if key not in ALLOWED]
    assert not over, "split these:\n" + "\n".join(over)


def test_every_allowed_entry_is_still_over():
    """An entry whose split has landed (or whose name changed) leaves the list."""
    stale = sorted(ALLOWED - {key for key, _ in shipped_oversized()})
    assert not stale, "no longer over the limit, remove from ALLOWED: " + ", ".join(stale)


def _function(name: str, body_lines: int) -> str:
    return f"def {name}():\n" + "    x = 1\n" * body_lines


def test_a_function_is_measured_from_def_to_its_last_line():
    assert oversized("m.py", _function("f", 79)) == []                      # 80 lines
    assert oversized("m.py", _function("f", 80)) == [
        ("m.py::f", "function of 81 lines (limit 80), line 1")]


def _indent(src: str) -> str:
    return "".join("    " + line + "\n" for line in src.splitlines())


def test_methods_and_nested_functions_are_named_by_their_path():
    src = "class K:\n    def small(self):\n        pass\n" + _indent(_function("big", 85))
    src += "def outer():\n" + _indent(_function("inner", 90))
    assert [key for key, _ in oversized("m.py", src)] == ["m.py::K.big", "m.py::outer",
                                                           "m.py::outer.inner"]


def test_a_class_over_300_lines_is_named_and_one_of_300_is_not():
    methods = "".join(_indent(_function(f"m{i}", 9)) for i in range(30))    # 30 x 10 lines
    assert oversized("m.py", "class Fits:\n" + methods[:-1].rsplit("\n", 1)[0] + "\n") == []
    found = oversized("m.py", "class Big:\n" + methods)
    assert found == [("m.py::Big", "class of 301 lines (limit 300), line 1")]
