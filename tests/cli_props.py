"""Shared checks for the property-based command-line tests (hypothesis).

Every CLI's test module feeds its parser values a new user might type and asserts the
same contract: a bad value exits 2 with one line naming the option and the value, and
no traceback; it never hangs.  Run in-process through ``main(argv)`` (fast) or as a
subprocess (:func:`run_module`) when the module must not be imported twice.
"""
from __future__ import annotations

import contextlib
import importlib
import io
import math
import subprocess
import sys

import pytest
from hypothesis import strategies as st

#: Text a user might type where a number is expected.
BAD_NUMBERS = st.sampled_from(["nan", "NaN", "inf", "-inf", "1e999", "", " ", "abc",
                               "0x10", "1,5", "\u00e9", "1e", "+-1"])


def non_finite_or_text():
    return BAD_NUMBERS


def negative_numbers():
    return st.floats(max_value=-1e-6, allow_nan=False, allow_infinity=False,
                     min_value=-1e9).map(lambda v: f"{v:g}" if v < -1e-6 else "-1")


def out_of_port_range():
    return st.one_of(st.integers(max_value=0, min_value=-10**6),
                     st.integers(min_value=65536, max_value=10**9)).map(str)


def check_usage_error(main, argv, *, names=()) -> str:
    """Run ``main(argv)`` in-process; assert exit 2, no traceback, ``names`` in stderr.

    Returns stderr.  ``main`` may exit through ``SystemExit`` (argparse) or return
    the exit code (``run_main``).
    """
    err = io.StringIO()
    out = io.StringIO()
    code = None
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(out):
        try:
            code = main(list(argv))
        except SystemExit as e:
            code = e.code
    text = err.getvalue()
    assert code == 2, f"argv {argv!r}: exit {code!r}, stderr: {text[-800:]}"
    assert "Traceback" not in text, f"argv {argv!r}: traceback:\n{text[-2000:]}"
    for n in names:
        assert n in text, f"argv {argv!r}: stderr does not name {n!r}: {text[-800:]}"
    return text


def with_option(base, opt, value):
    """``base`` with ``opt`` (and its value) taken out, then ``opt=value`` appended."""
    argv = list(base)
    if opt in argv:
        i = argv.index(opt)
        del argv[i:i + 2]
    return argv + [f"{opt}={value}"]


def refuse_to_serve(module: str, cls: str, method: str = "run"):
    """A module-scoped autouse fixture patching ``module.cls.method`` to exit 99.

    An accepted bad value would start serving for ever: this makes it fail fast instead.
    Use as ``never_serve = refuse_to_serve("onboard.arcosd", "ArcosDaemon")``.
    """
    @pytest.fixture(autouse=True, scope="module")
    def never_serve():
        target = getattr(importlib.import_module(module), cls)

        def refuse(*a, **k):
            raise SystemExit(99)
        with pytest.MonkeyPatch.context() as mp:
            mp.setattr(target, method, refuse)
            yield
    return never_serve


def run_module(module: str, argv, *, env=None, timeout=30, cwd=None):
    """Run ``python -m module argv`` and return the CompletedProcess (text)."""
    return subprocess.run([sys.executable, "-m", module, *argv], capture_output=True,
                          text=True, env=env, timeout=timeout, cwd=cwd)


def is_finite_number(text: str) -> bool:
    try:
        return math.isfinite(float(text))
    except ValueError:
        return False
