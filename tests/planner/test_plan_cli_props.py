"""Bad input to the planner's command lines (experiment, tables, the live daemon): a
clear error naming the option and value, exit 2, no traceback, and nothing run first.
Property-based (hypothesis) through the shared contract of tests/cli_props.py."""
import json
import subprocess
import sys
from pathlib import Path

import pytest
from hypothesis import given, settings, strategies as st

from cli_props import BAD_NUMBERS, check_usage_error, negative_numbers
from host.planner import experiment, live, tables

ROOT = Path(__file__).resolve().parents[2]
PROPS = settings(max_examples=30, deadline=None)

EXPERIMENT_NUMBERS = ["--order", "--trials", "--robots", "--steps", "--seed", "--side",
                      "--desired-distance", "--alert-distance", "--w-a", "--jobs"]
#: options where 0 is not a value (it used to mean "the default" silently)
EXPERIMENT_POSITIVE = ["--order", "--trials", "--robots", "--steps", "--side",
                       "--desired-distance", "--jobs"]
TABLES_NUMBERS = ["--trials", "--steps", "--robots", "--seed", "--jobs"]
LIVE_NUMBERS = ["--order", "--desired-distance", "--alert-distance", "--comm-range",
                "--damping", "--k", "--period", "--stale-after", "--valid-for"]
LIVE_POSITIVE = ["--order", "--desired-distance", "--comm-range", "--period", "--stale-after",
                 "--valid-for"]


def _live(argv):
    return live.main(list(argv) + ["--lcm-url", "memq://"])


@PROPS
@given(opt=st.sampled_from(EXPERIMENT_NUMBERS), value=BAD_NUMBERS)
def test_experiment_rejects_non_numbers(opt, value):
    err = check_usage_error(experiment.main, [f"{opt}={value}", "--quiet"], names=[opt])
    assert "step " not in err                       # nothing ran


@PROPS
@given(opt=st.sampled_from(EXPERIMENT_NUMBERS), value=negative_numbers())
def test_experiment_rejects_negative_values(opt, value):
    check_usage_error(experiment.main, [f"{opt}={value}", "--quiet"], names=[opt, value])


@pytest.mark.parametrize("opt", EXPERIMENT_POSITIVE)
def test_experiment_zero_is_not_the_default(opt):
    check_usage_error(experiment.main, [opt, "0", "--quiet"], names=[opt, "'0'"])


@PROPS
@given(st.text(min_size=1, max_size=12).filter(
    lambda s: s.strip().lower() not in ("p3dx", "amigo", "patrolbot", "pioneer", "p3-dx",
                                        "pioneer3dx", "amigobot", "patrol")))
def test_experiment_unknown_model(name):
    err = check_usage_error(experiment.main, [f"--model={name}", "--quiet"], names=["--model"])
    assert "known: p3dx, amigo, patrolbot" in err


def test_experiment_roomba_subprocess():
    r = subprocess.run([sys.executable, "-m", "host.planner.experiment", "--model", "roomba"],
                       cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert "--model: unknown robot model 'roomba'" in r.stderr


@pytest.mark.parametrize("opt", ["--json", "--csv", "--trajectories"])
def test_experiment_outputs_checked_before_the_run(tmp_path, opt):
    err = check_usage_error(experiment.main, [opt, str(tmp_path / "missing" / "out.x")],
                            names=[opt, "does not exist"])
    assert "step " not in err and "max collisions" not in err
    d = tmp_path / "isdir"
    d.mkdir()
    check_usage_error(experiment.main, [opt, str(d)], names=[opt, "is a folder"])
    f = tmp_path / "file"
    f.write_text("")
    check_usage_error(experiment.main, ["--plots", str(f / "sub")], names=["--plots"])


def test_experiment_refuses_runs_too_large_to_record():
    check_usage_error(experiment.main, ["--steps", "1000000", "--trials", "100"],
                      names=["GiB", "--steps"])


def test_experiment_w_a_is_used(tmp_path):
    out = {}
    for w in ("0", "2.5"):
        path = tmp_path / f"w{w}.json"
        assert experiment.main(["--trials", "1", "--robots", "6", "--steps", "20", "--w-a", w,
                                "--json", str(path), "--quiet", "--jobs", "1"]) == 0
        out[w] = json.loads(path.read_text())
    for w, rep in out.items():
        assert rep["w_a"] == float(w) and rep["w_a_calibration"] is None
        t = rep["per_trial"][0]
        assert t["energy"] == pytest.approx(t["E_l"] + float(w) * t["E_a"])
    assert out["0"]["per_trial"][0]["energy"] == pytest.approx(out["0"]["per_trial"][0]["E_l"])


def test_experiment_side_and_desired_distance_are_used(tmp_path):
    path = tmp_path / "r.json"
    assert experiment.main(["--trials", "1", "--robots", "6", "--steps", "5", "--side", "9",
                            "--desired-distance", "1.7", "--json", str(path), "--quiet",
                            "--jobs", "1"]) == 0
    rep = json.loads(path.read_text())
    assert rep["config"]["requested_side_m"] == 9.0 and rep["params"]["desired_distance_m"] == 1.7


@PROPS
@given(opt=st.sampled_from(TABLES_NUMBERS),
       value=st.one_of(BAD_NUMBERS, negative_numbers(), st.just("0")))
def test_tables_rejects_bad_numbers(opt, value):
    if opt == "--seed" and value == "0":
        return                                          # seed 0 is a seed
    err = check_usage_error(tables.main, [f"{opt}={value}", "--quiet"], names=[opt])
    assert "done " not in err


@PROPS
@given(st.lists(st.sampled_from(["4.4", "4.9", "5", "x", "4.1", ""]), min_size=1, max_size=4))
def test_tables_only_checked_before_running(items):
    spec = ",".join(items)
    known = {"4.1", "4.2", "4.3", "4.4", "4.5", "4.6", "4.7", "4.8"}
    wanted = [t.strip() for t in spec.split(",") if t.strip()]
    if wanted and all(t in known for t in wanted):
        return
    err = check_usage_error(tables.main, ["--only", spec], names=["--only"])
    assert "done " not in err and "Table" not in err


@pytest.mark.parametrize("argv,names", [
    (["--sweep-only", "--sweep-robots", "holonomic,wheelie"], ["--sweep-robots"]),
    (["--json", "/nonexistent-dir/t.json"], ["--json", "does not exist"]),
    (["--collisions-robot", "wheelie"], ["--collisions-robot"]),
])
def test_tables_other_bad_options(argv, names):
    check_usage_error(tables.main, argv, names=names)


@PROPS
@given(opt=st.sampled_from(LIVE_NUMBERS), value=st.one_of(BAD_NUMBERS, negative_numbers()))
def test_live_daemon_rejects_bad_numbers(opt, value):
    check_usage_error(_live, [f"{opt}={value}"], names=[opt])


@pytest.mark.parametrize("opt", LIVE_POSITIVE)
def test_live_daemon_zero_is_not_the_default(opt):
    check_usage_error(_live, [opt, "0"], names=[opt])


@pytest.mark.parametrize("opt,value", [("--period", "1e9"), ("--valid-for", "inf"),
                                       ("--stale-after", "1e300")])
def test_live_daemon_rejects_periods_that_never_come(opt, value):
    check_usage_error(_live, [opt, value], names=[opt])


def test_live_daemon_unknown_model_is_a_config_error():
    assert _live(["--model", "roomba"]) == 2
