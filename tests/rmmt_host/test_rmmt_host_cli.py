"""``python -m host.rmmt``: bad values exit 2 naming the option, never a traceback; bad
layout files name file:line:column; unreadable datasets are I/O errors (exit 1)."""
from __future__ import annotations

from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from cli_props import BAD_NUMBERS, check_usage_error, negative_numbers, run_module, with_option
from host.rmmt.cli import main

REPO = Path(__file__).resolve().parents[2]
LAB = str(REPO / "layouts" / "lab.layout")
PLAN = ["plan", LAB, "--json", "/tmp/never-written.json"]
MAPS = ["maps", "/tmp/none.sqlite", "--layout", LAB, "--out", "/tmp/never"]
SCAN = ["scan", LAB, "--robot-id", "0"]

NUMBERS = {"plan": (PLAN, ["--bound-time"]),
           "maps": (MAPS, ["--vmin", "--vmax", "--dpi"]),
           "scan": (SCAN, ["--window", "--resend", "--max-replans", "--retry-errors",
                           "--step-timeout", "--ready-timeout", "--robot-id", "--time-scale",
                           "--time-anchor"])}
CASES = [(sub, opt) for sub, (_, opts) in NUMBERS.items() for opt in opts]
NONNEG = [c for c in CASES if c[1] not in ("--vmin", "--vmax")]


@settings(max_examples=40, deadline=None)
@given(st.sampled_from(CASES), BAD_NUMBERS)
def test_every_numeric_option_rejects_text_and_non_finite(case, text):
    sub, opt = case
    check_usage_error(main, with_option(NUMBERS[sub][0], opt, text), names=[opt])


@settings(max_examples=30, deadline=None)
@given(st.sampled_from(NONNEG), negative_numbers())
def test_counts_and_durations_reject_negatives(case, text):
    sub, opt = case
    check_usage_error(main, with_option(NUMBERS[sub][0], opt, text), names=[opt])


@pytest.mark.parametrize("argv,needle", [
    (PLAN + ["--start", "1,2"], "--start"),
    (PLAN + ["--start", "1,1,45"], "heading 0, 90, 180 or 270"),
    (["plan", "/nonexistent.layout", "--json", "/tmp/x.json"], "cannot read layout"),
    (["maps", "/tmp/none.sqlite", "--layout", LAB, "--out", "/tmp/x", "--vmin", "30", "--vmax", "20"],
     "--vmin"),
    (["report", "/tmp/none.sqlite"], "--layout"),
    (["scan", LAB], "--robot-id"),
    (["frobnicate"], "invalid choice"),
])
def test_configuration_errors_exit_2(argv, needle):
    check_usage_error(main, argv, names=[needle])


def test_a_bad_layout_file_names_line_and_column(tmp_path):
    bad = tmp_path / "bad.layout"
    bad.write_text('name = "b"\n---\n###\n#Z#\n###\n')
    err = check_usage_error(main, ["plan", str(bad), "--json", str(tmp_path / "p.json")])
    assert f"{bad}:4:2: unknown tile character 'Z'" in err


def test_a_missing_dataset_is_an_io_error(tmp_path, capsys):
    assert main(["report", str(tmp_path / "none.sqlite"), "--layout", LAB]) == 1
    err = capsys.readouterr().err
    assert "no such dataset" in err and "Traceback" not in err


def test_help_of_the_module_and_every_subcommand():
    for argv in ([], ["plan"], ["maps"], ["report"], ["scan"]):
        res = run_module("host.rmmt", argv + ["--help"], cwd=str(REPO))
        assert res.returncode == 0 and "usage:" in res.stdout, res.stderr
