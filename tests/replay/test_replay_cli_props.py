"""Property tests of the ``host.replay`` parsers (the shared contract of tests/cli_props):
a bad number, a negative time or an inverted window is a usage error (exit 2) naming the
option, never a traceback; good values are accepted."""
import pytest
from hypothesis import HealthCheck, given, settings, strategies as st

from cli_props import BAD_NUMBERS, check_usage_error, negative_numbers
from host.replay.__main__ import main

LOG = "tests/data/replay/demo3.lcmlog"
FAST = settings(max_examples=25, deadline=None,
                suppress_health_check=[HealthCheck.function_scoped_fixture])

#: (subcommand argv before the option, option) for every numeric option of the tool
NUMERIC = [
    (["metrics", LOG], "--dt"), (["metrics", LOG], "--radius"),
    (["metrics", LOG], "--comm-range"), (["metrics", LOG], "--w-a"),
    (["metrics", LOG], "--desired-distance"), (["metrics", LOG], "--turn-deg"),
    (["export", LOG, "--out", "/nonexistent/x"], "--start"),
    (["export", LOG, "--out", "/nonexistent/x"], "--end"),
    (["plot", LOG, "--out", "/nonexistent/x"], "--start"),
    (["play", LOG, "--lcm-url", "memq://"], "--speed"),
    (["play", LOG, "--lcm-url", "memq://"], "--start"),
]
NON_NEGATIVE = [n for n in NUMERIC if n[1] not in ("--turn-deg",)]


@pytest.mark.parametrize("prefix,opt", NUMERIC, ids=[f"{p[0]}{o}" for p, o in NUMERIC])
@FAST
@given(text=BAD_NUMBERS)
def test_bad_numbers(prefix, opt, text):
    err = check_usage_error(main, prefix + [f"{opt}={text}"], names=[opt])
    assert repr(text) in err


@pytest.mark.parametrize("prefix,opt", NON_NEGATIVE, ids=[f"{p[0]}{o}" for p, o in NON_NEGATIVE])
@FAST
@given(text=negative_numbers())
def test_negative_values(prefix, opt, text):
    check_usage_error(main, prefix + [f"{opt}={text}"], names=[opt])


@pytest.mark.parametrize("cmd", [["export", LOG, "--out", "/nonexistent/x"],
                                 ["plot", LOG, "--out", "/nonexistent/x"],
                                 ["play", LOG, "--lcm-url", "memq://"]])
@FAST
@given(a=st.floats(0, 1e6), b=st.floats(0, 1e6))
def test_inverted_window(cmd, a, b):
    start, end = max(a, b), min(a, b)
    check_usage_error(main, cmd + ["--start", repr(start), "--end", repr(end)],
                      names=["--end", "--start"])


@pytest.mark.parametrize("opt", ["--turn-deg"])
@FAST
@given(v=st.one_of(st.floats(max_value=0.0, allow_nan=False, allow_infinity=False),
                   st.floats(min_value=180.0001, max_value=1e9)))
def test_turn_threshold_range(opt, v):
    check_usage_error(main, ["metrics", LOG, f"{opt}={v!r}"], names=[opt])


@FAST
@given(v=st.floats(min_value=1e-300, max_value=0.000999))
def test_speed_too_slow(v):
    check_usage_error(main, ["play", LOG, "--lcm-url", "memq://", "--speed", repr(v)],
                      names=["--speed"])


@pytest.mark.parametrize("bad", [["export", LOG, "--out", "/tmp/x", "--format", "xlsx"],
                                 ["metrics", LOG, "--neighbourhood", "delaunay"],
                                 ["export", LOG], ["nosuch", LOG], []])
def test_usage_errors(bad):
    check_usage_error(main, bad)


@settings(max_examples=12, deadline=None)
@given(speed=st.one_of(st.just(0.0), st.floats(5.0, 1e6)), start=st.floats(0.0, 30.0))
def test_good_values_run(speed, start):
    """Accepted values do run: play half a second of log onto the in-process bus (fast
    enough that the test stays short; a window past the end of the log plays nothing)."""
    import contextlib
    import io
    out = io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(io.StringIO()):
        rc = main(["play", LOG, "--lcm-url", "memq://", "--speed", repr(speed), "--start",
                   repr(start), "--end", repr(start + 0.5)])
    assert rc == 0 and "played" in out.getvalue()
