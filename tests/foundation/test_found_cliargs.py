"""The shared argument types reject bad values with a message naming them (exit 2)."""
import argparse
import math

import pytest
from hypothesis import given, strategies as st

from mrobot_common import cliargs
from cli_props import BAD_NUMBERS, check_usage_error


def _main(argv):
    p = argparse.ArgumentParser(prog="t")
    p.add_argument("--rate", type=cliargs.positive_float, default=1.0)
    p.add_argument("--port", type=cliargs.port)
    p.add_argument("--jobs", type=cliargs.int_range(1, 8))
    p.parse_args(argv)
    return 0


@given(BAD_NUMBERS)
def test_bad_float_text_is_a_usage_error(text):
    err = check_usage_error(_main, ["--rate=" + text], names=["--rate"])
    assert repr(text) in err


@given(st.floats(max_value=0.0, allow_nan=False, allow_infinity=False))
def test_non_positive_rejected(v):
    check_usage_error(_main, [f"--rate={v!r}"], names=["--rate", "> 0"])


@given(st.one_of(st.integers(max_value=0), st.integers(min_value=65536)))
def test_port_range(v):
    check_usage_error(_main, [f"--port={v}"], names=["--port", "1..65535"])


@pytest.mark.parametrize("text", ["3.0", "true", "nan", "", "1e3"])
def test_int_rejects_non_integers(text):
    check_usage_error(_main, ["--jobs=" + text], names=["--jobs"])


@given(st.floats(min_value=1e-300, max_value=1e300))
def test_good_values_pass_through(v):
    assert cliargs.positive_float(repr(v)) == v
    assert math.isfinite(cliargs.finite_float(repr(v)))


def test_bounds_inclusive_and_open():
    assert cliargs.nonneg_float("0") == 0.0
    with pytest.raises(argparse.ArgumentTypeError):
        cliargs.positive_float("0")
    assert cliargs.fraction("1") == 1.0
    with pytest.raises(argparse.ArgumentTypeError, match="<= 1"):
        cliargs.fraction("1.5")
    assert cliargs.port("65535") == 65535
