"""``python -m onboard.arcosd``: bad option values are usage errors naming the option."""
from __future__ import annotations

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from cli_props import BAD_NUMBERS, check_usage_error, negative_numbers, refuse_to_serve
from onboard.arcosd import main

BASE = ["--robot-id", "1", "--port", "/dev/null-arcos"]
FLOAT_OPTS = ["--cmd-watchdog", "--cmd-freshness", "--sip-timeout", "--sync-timeout",
              "--reconnect-delay"]
INT_OPTS = ["--robot-id", "--baud", "--max-connect-failures"]

never_serve = refuse_to_serve("onboard.arcosd", "ArcosDaemon")


@settings(max_examples=60, deadline=None)
@given(st.sampled_from(FLOAT_OPTS + INT_OPTS), BAD_NUMBERS)
def test_non_numbers_and_nan_rejected(opt, text):
    check_usage_error(main, BASE + [f"{opt}={text}"], names=[opt])


@settings(max_examples=60, deadline=None)
@given(st.sampled_from(FLOAT_OPTS + INT_OPTS), negative_numbers())
def test_negative_values_rejected(opt, text):
    check_usage_error(main, BASE + [f"{opt}={text}"], names=[opt])


@pytest.mark.parametrize("argv,name", [
    (["--cmd-watchdog", "0"], "--cmd-watchdog"), (["--robot-id", "1000000"], "--robot-id"),
    (["--baud", "9600.0"], "--baud"), (["--model", "roomba"], "--model"),
    (["--port", "relative/path"], "--port"), (["--port", "foo://x"], "scheme"),
])
def test_named_usage_errors(argv, name):
    args = dict(zip(BASE[::2], BASE[1::2]))
    args.update(dict(zip(argv[::2], argv[1::2])))
    check_usage_error(main, [x for kv in args.items() for x in kv], names=[name])
