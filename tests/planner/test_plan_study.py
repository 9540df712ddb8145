"""host.planner.study: Dask LocalCluster (two workers, loopback), a killed worker and a
killed run lose no finished result, spec errors name file:line:field, report files."""
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from hypothesis import given, settings, strategies as st

from cli_props import BAD_NUMBERS, check_usage_error
from host.planner import study, study_spec
from host.planner.study_spec import SpecError, task_key, tasks

ROOT = Path(__file__).resolve().parents[2]

SPEC = """
[study]
name = "t"
robots = 10
steps = {steps}
trials = {trials}
seed = 3

[params]
law = "4.7"
avoidance = "slowdown"
robot = "nonholonomic"
guard = false

[sweep]
side_m = 2.5
k_x = [0.4, 1.6]
k_c = [0.0, 4.8]

[area]
sides_m = [2.5, 6.0]
sets = [{{k_x = 0.8}}]
"""


def write_spec(tmp_path, steps=120, trials=2, text=None):
    p = tmp_path / "spec.toml"
    p.write_text(text if text is not None else SPEC.format(steps=steps, trials=trials))
    return p


def snapshot(out):
    return {f.name: f.read_bytes() for f in (Path(out) / "results").glob("*.json")}


def test_two_worker_cluster_killed_worker_loses_no_result(tmp_path):
    from distributed import Client
    spec = study_spec.load(write_spec(tmp_path, steps=400, trials=3))
    out = tmp_path / "out"
    cluster = study.local_cluster(2, 1)
    client = Client(cluster)
    killed = {}
    try:
        pids = client.run(os.getpid)
        assert len(pids) == 2
        assert all(addr.startswith("tcp://127.0.0.1:") for addr in pids)

        def on_result(n):
            if n == 2 and not killed:
                addr, pid = sorted(pids.items())[0]
                killed["before"] = snapshot(out)
                killed["pid"] = pid
                os.kill(pid, signal.SIGKILL)
        counts = study.run_study(spec, out, client, progress=False, on_result=on_result)
    finally:
        client.close()
        cluster.close()
    assert killed and len(killed["before"]) >= 2
    with pytest.raises(ProcessLookupError):
        os.kill(killed["pid"], 0)
    assert counts == {"total": len(tasks(spec)), "resumed": 0, "ran": len(tasks(spec)),
                      "failed": 0}
    after = snapshot(out)
    assert set(after) == {f"{task_key(t)}.json" for t in tasks(spec)}
    for name, data in killed["before"].items():          # finished results untouched
        assert after[name] == data
    # results are the trial's own: recompute two of them in this process
    for t in tasks(spec)[:1] + tasks(spec)[-1:]:
        again = study.run_trial(t)
        got = json.loads(after[f"{task_key(t)}.json"])
        for k in study.RESULT_FIELDS:
            assert got[k] == pytest.approx(again[k]), k


def test_killed_run_resumes_without_redoing_finished_trials(tmp_path, py_env):
    spec_path = write_spec(tmp_path, steps=300, trials=3)
    out = tmp_path / "out"
    cmd = [sys.executable, "-m", "host.planner.study", str(spec_path), "--out", str(out),
           "--workers", "1"]
    proc = subprocess.Popen(cmd, cwd=ROOT, env=py_env, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, start_new_session=True)
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and len(list((out / "results").glob("*.json"))
                                                   if (out / "results").exists() else []) < 3:
            time.sleep(0.05)
            assert proc.poll() is None, proc.stderr.read().decode()
        os.killpg(proc.pid, signal.SIGKILL)
    finally:
        proc.wait(timeout=30)
    before = snapshot(out)
    total = len(tasks(study_spec.load(spec_path)))
    assert 3 <= len(before) < total
    r = subprocess.run(cmd, cwd=ROOT, env=py_env, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert f"{total} trials, {len(before)} already on disk, {total - len(before)} to run" \
        in r.stderr
    assert "100%" in r.stderr
    after = snapshot(out)
    assert len(after) == total
    for name, data in before.items():
        assert after[name] == data
    for f in ("table.md", "summary.json", "trials.csv", "sweep_collisions.png",
              "sweep_settling.png", "area.png"):
        assert (out / f).stat().st_size > 0
    summary = json.loads((out / "summary.json").read_text())
    assert len(summary["sweep"]["cells"]) == 4
    assert all(c["trials"] == 3 for c in summary["sweep"]["cells"])
    assert "Smallest start square with zero collisions" in r.stdout
    # a corrupt result file is set aside and its trial runs again
    victim = sorted(after)[0]
    (out / "results" / victim).write_text("{truncated")
    r = subprocess.run(cmd + ["--no-figures"], cwd=ROOT, env=py_env, capture_output=True,
                       text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert "unreadable result" in r.stderr and f"{total - 1} already on disk, 1 to run" in r.stderr
    again = json.loads((out / "results" / victim).read_bytes())
    first = json.loads(after[victim])
    again.pop("wall_s"), first.pop("wall_s")
    assert again == first                                # deterministic trial


def test_summary_smallest_zero_collision_side():
    spec = study_spec.Spec("x", "t", "ch4.3.1", 10, 5, 2, 1, "p3dx", "random", {},
                           area_sides=[5.0, 6.0, 7.0], area_sets=[{}])
    res = {}
    # collisions at 5 m and 7 m (not 6 m): the smallest side with zero collisions at and
    # above it is 7.5? none listed beyond 7 -> none; then make 7 m clean -> 6 m
    for t in tasks(spec):
        res[task_key(t)] = {"max_simultaneous_collisions": 1 if t["side_m"] in (5.0, 7.0) else 0,
                            "contact_events": 0, "closest_gap_m": 0.1, "settling_step": 3,
                            "E_l": 1.0, "start_side_m": t["side_m"], "task": t}
    from host.planner import study_report
    s = study_report.summarise(spec, res)
    assert s["area"]["sets"][0]["smallest_zero_collision_side_m"] is None
    for t in tasks(spec):
        if t["side_m"] == 7.0:
            res[task_key(t)]["max_simultaneous_collisions"] = 0
    s = study_report.summarise(spec, res)
    assert s["area"]["sets"][0]["smallest_zero_collision_side_m"] == 6.0
    assert "6 m (36 m^2)" in study_report.render(s)


@pytest.mark.parametrize("body,where", [
    ('[study]\nrobots = 0\n[sweep]\nside_m = 3\nk_x = [1]\n', ":2: study.robots"),
    ('[study]\nrobots = 5\n[sweep]\nside_m = 3\nk_y = [1]\n', ":5: sweep.k_y"),
    ('[sweep]\nside_m = 3\nk_c = [1.2, -1]\n', ":3: sweep.k_c: [1]: parameter k_c"),
    ('[sweep]\nside_m = 0\nk_c = [1.2]\n', ":2: sweep.side_m"),
    ('[params]\nlaw = 4.7\n[sweep]\nside_m = 3\nk_c = [1]\n', ":2: params.law"),
    ('[area]\nsides_m = [5, "six"]\n', ":2: area.sides_m"),
    ('[area]\nsets = [{k_q = 1}]\n', ":2: area.sets"),
    ('[study]\nname = "x"\n', "needs a [sweep] or an [area]"),
    ('[studdy]\n', ":1: studdy"),
    ('[study\n', "TOML syntax error"),
])
def test_spec_errors_name_file_line_field(tmp_path, body, where):
    p = write_spec(tmp_path, text=body)
    with pytest.raises(SpecError) as e:
        study_spec.load(p)
    assert where in str(e.value)
    err = check_usage_error(study.main, [str(p), "--out", str(tmp_path / "o")])
    assert where in err and str(p) in err


def test_spec_not_utf8_and_missing(tmp_path):
    p = tmp_path / "bad.toml"
    p.write_bytes(b"[study]\nname = \"\xff\"\n")
    err = check_usage_error(study.main, [str(p), "--out", str(tmp_path / "o")])
    assert "not UTF-8" in err
    err = check_usage_error(study.main, [str(tmp_path / "nope.toml"), "--out", str(tmp_path)])
    assert "cannot read" in err


def test_out_folder_checked_before_running(tmp_path):
    p = write_spec(tmp_path)
    err = check_usage_error(study.main, [str(p), "--out", str(tmp_path / "no" / "such")])
    assert "--out" in err and "does not exist" in err
    f = tmp_path / "file"
    f.write_text("x")
    check_usage_error(study.main, [str(p), "--out", str(f)], names=["--out"])


@settings(max_examples=40, deadline=None)
@given(opt=st.sampled_from(["--workers", "--threads-per-worker"]),
       value=st.one_of(BAD_NUMBERS, st.integers(max_value=0).map(str),
                       st.sampled_from(["1.5", "1e3", "9999"])))
def test_cli_numbers_property(tmp_path_factory, opt, value):
    d = tmp_path_factory.mktemp("s")
    p = write_spec(d)
    check_usage_error(study.main, [str(p), "--out", str(d / "o"), f"{opt}={value}"],
                      names=[opt])


@settings(max_examples=40, deadline=None)
@given(st.one_of(st.text(max_size=30),
                 st.integers(min_value=65536, max_value=10**7).map(lambda v: f"tcp://h:{v}"),
                 st.sampled_from(["tcp://host", "127.0.0.1:8786", "http://h:1", "tcp://:99",
                                  "tcp://h:0", "tcp://h:-1"])))
def test_cli_scheduler_property(tmp_path_factory, text):
    if study._SCHED_RE.match(text) and 1 <= int(study._SCHED_RE.match(text).group(3)) <= 65535:
        return
    d = tmp_path_factory.mktemp("s")
    p = write_spec(d)
    check_usage_error(study.main, [str(p), "--out", str(d / "o"), f"--scheduler={text}"],
                      names=["--scheduler"])


@pytest.mark.parametrize("path", sorted((ROOT / "host" / "planner" / "studies").glob("*.toml")),
                         ids=lambda p: p.name)
def test_shipped_specs_validate(path):
    spec = study_spec.load(path)
    assert spec.axes and spec.area_sets and len(tasks(spec)) > 50
    keys = [task_key(t) for t in tasks(spec)]
    # the area sets that are also sweep cells share those trials (run once)
    shared = sum(1 for s in spec.area_sets for side in spec.area_sides
                 if side == spec.sweep_side and all(s.get(k) in v for k, v in spec.axes.items()))
    assert len(set(keys)) == len(keys) - shared * spec.trials
