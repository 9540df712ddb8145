"""Property tests of the two command lines (tests/cli_props.py's contract): a bad value
exits 2 with a message naming the option and the value, never a traceback."""
import pytest
from hypothesis import given, settings, strategies as st

from cli_props import BAD_NUMBERS, check_usage_error
from onboard import calibrate, motion_test

CAL = ["--robot-id", "0", "--reference", "truth"]
MOT = ["linear", "--robot-id", "0", "--out", "/nonexistent-never-created"]

CAL_NUMERIC = ["--distance", "--speed", "--angle", "--turn-speed", "--max-iterations",
               "--linear-bound", "--rotation-bound", "--margin", "--sim-index", "--fixes",
               "--connect-timeout"]
MOT_NUMERIC = ["--stage-seconds", "--sim-index", "--step-speed", "--settle", "--move-seconds",
               "--step-timeout", "--connect-timeout"]


@settings(max_examples=40, deadline=None)
@given(opt=st.sampled_from(CAL_NUMERIC), text=BAD_NUMBERS)
def test_calibrate_rejects_non_numbers(opt, text):
    err = check_usage_error(calibrate.main, CAL + [f"{opt}={text}"], names=[opt])
    assert repr(text) in err


@settings(max_examples=40, deadline=None)
@given(opt=st.sampled_from(MOT_NUMERIC), text=BAD_NUMBERS)
def test_motion_test_rejects_non_numbers(opt, text):
    err = check_usage_error(motion_test.main, MOT + [f"{opt}={text}"], names=[opt])
    assert repr(text) in err


@settings(max_examples=40, deadline=None)
@given(opt=st.sampled_from([("--distance", 0.1, 20), ("--speed", 0.01, 1.5), ("--angle", 30, 720),
                            ("--margin", 0.05, 1.0), ("--turn-speed", 1, 200)]),
       v=st.floats(-1e6, 1e6, allow_nan=False))
def test_calibrate_ranges(opt, v):
    name, lo, hi = opt
    if lo <= v <= hi:
        return
    check_usage_error(calibrate.main, CAL + [f"{name}={v!r}"], names=[name, "out of range"])


@settings(max_examples=30, deadline=None)
@given(v=st.one_of(st.integers(max_value=-1), st.integers(min_value=1_000_000)))
def test_robot_id_range(v):
    check_usage_error(calibrate.main, ["--robot-id", str(v), "--reference", "truth"],
                      names=["--robot-id"])
    check_usage_error(motion_test.main, ["delay", "--robot-id", str(v), "--out", "x"],
                      names=["--robot-id"])


@pytest.mark.parametrize("argv,name", [
    (["--robot-id", "0", "--reference", "tape"], "--reference"),
    (["--robot-id", "0"], "--reference"),
    (["--robot-id", "1.5", "--reference", "truth"], "--robot-id"),
    (["--robot-id", "0", "--reference", "camera", "--camera-source", "x"], "--camera-source"),
])
def test_calibrate_usage_errors(argv, name):
    check_usage_error(calibrate.main, argv, names=[name])


@pytest.mark.parametrize("argv,name", [
    (["zigzag", "--robot-id", "0", "--out", "x"], "test"),
    (["linear", "--robot-id", "0"], "--out"),
    (["delay", "--robot-id", "0", "--out", "x", "--settle", "-1"], "--settle"),
])
def test_motion_test_usage_errors(argv, name):
    check_usage_error(motion_test.main, argv, names=[name])


def test_unwritable_out_dir_is_a_usage_error(tmp_path):
    f = tmp_path / "file"
    f.write_text("")
    err = check_usage_error(motion_test.main, ["linear", "--robot-id", "0", "--out",
                                               str(f / "sub")], names=["--out"])
    assert str(f) in err
