"""host.planner.study on a real Dask cluster: ``dask scheduler`` and two ``dask worker``
processes on 127.0.0.1 (no nanny: a killed worker stays dead), the study run through
``--scheduler`` as its own process. One worker is killed with SIGKILL mid-study, the
client itself is killed and started again; every trial's result equals the result of
the same study on a LocalCluster."""
import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from host.planner import study, study_spec
from host.planner.study_spec import task_key, tasks

ROOT = Path(__file__).resolve().parents[2]
DASK = str(Path(sys.executable).parent / "dask")
SPEC = """
[study]
name = "cluster"
robots = 10
steps = 300
trials = 3
seed = 5

[params]
law = "4.7"
avoidance = "slowdown"
robot = "nonholonomic"
guard = false

[sweep]
side_m = 2.5
k_x = [0.4, 1.6]
k_c = [0.0, 4.8]
"""


def _free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _results(out):
    d = Path(out) / "results"
    return {f.stem: json.loads(f.read_text()) for f in d.glob("*.json")} if d.exists() else {}


def _wait(pred, timeout, what, proc=None):
    end = time.monotonic() + timeout
    while not pred():
        assert time.monotonic() < end, f"timed out waiting for {what}"
        if proc is not None and proc.poll() is not None:
            raise AssertionError(f"{what}: process ended {proc.returncode}: "
                                 f"{proc.stderr.read().decode()[-2000:]}")
        time.sleep(0.05)


@pytest.fixture
def cluster(py_env, tmp_path):
    """(scheduler address, [worker processes]); everything killed at the end."""
    port = _free_port()
    addr = f"tcp://127.0.0.1:{port}"
    procs = [subprocess.Popen([DASK, "scheduler", "--host", "127.0.0.1", "--port", str(port),
                               "--no-dashboard"], cwd=tmp_path, env=py_env,
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)]
    try:
        workers = [subprocess.Popen([DASK, "worker", addr, "--host", "127.0.0.1", "--nthreads",
                                     "1", "--no-nanny", "--no-dashboard", "--name", f"w{i}"],
                                    cwd=tmp_path, env=py_env, stdout=subprocess.DEVNULL,
                                    stderr=subprocess.DEVNULL) for i in range(2)]
        procs += workers
        from distributed import Client
        with Client(addr, timeout="60s") as c:
            c.wait_for_workers(2, timeout=120)
            assert all(w.startswith("tcp://127.0.0.1:") for w in c.scheduler_info()["workers"])
        yield addr, workers
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
            p.wait(30)


def _study(spec, out, addr, py_env):
    return subprocess.Popen([sys.executable, "-m", "host.planner.study", str(spec), "--out",
                             str(out), "--scheduler", addr, "--no-figures"], cwd=ROOT,
                            env=py_env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            start_new_session=True)


def test_study_on_a_dask_cluster_survives_a_killed_worker_and_client(tmp_path, cluster,
                                                                     py_env):
    addr, workers = cluster
    spec_path = tmp_path / "spec.toml"
    spec_path.write_text(SPEC)
    spec = study_spec.load(spec_path)
    keys = {task_key(t) for t in tasks(spec)}
    out = tmp_path / "out"

    # 1. the client is killed mid-study (SIGKILL, its process group), then started again
    p = _study(spec_path, out, addr, py_env)
    try:
        _wait(lambda: len(_results(out)) >= 3, 240, "three results", p)
    finally:
        os.killpg(p.pid, signal.SIGKILL)
        p.wait(30)
    before = _results(out)
    assert 3 <= len(before) < len(keys)

    # 2. the rerun resumes; one of the two workers is killed while it runs
    p = _study(spec_path, out, addr, py_env)
    try:
        _wait(lambda: len(_results(out)) >= len(before) + 2, 240, "two more results", p)
        workers[0].send_signal(signal.SIGKILL)
        assert len(_results(out)) < len(keys)                  # mid-study
        workers[0].wait(30)
        stdout, stderr = p.communicate(timeout=600)
    finally:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGKILL)
            p.wait(30)
    assert p.returncode == 0, stderr.decode()[-2000:]
    assert f"{len(before)} already on disk" in stderr.decode()
    assert workers[0].returncode == -signal.SIGKILL and workers[1].poll() is None
    after = _results(out)
    assert set(after) == keys                                  # complete
    for k, r in before.items():                                # nothing redone
        assert after[k] == r
    assert (out / "table.md").exists() and (out / "summary.json").exists()

    # 3. the same study on a LocalCluster gives the same numbers, trial by trial
    ref = tmp_path / "ref"
    from distributed import Client
    lc = study.local_cluster(1, 1)
    try:
        with Client(lc) as c:
            assert study.run_study(spec, ref, c, progress=False)["failed"] == 0
    finally:
        lc.close()
    local = _results(ref)
    assert set(local) == keys
    for k in keys:
        for f in study.RESULT_FIELDS + ("start_side_m", "task"):
            assert after[k][f] == local[k][f], (k, f)
