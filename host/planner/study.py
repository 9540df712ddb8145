"""The parameter study of dissertation Ch. 6 on Dask's distributed scheduler.

    python -m host.planner.study SPEC.toml --out DIR [--scheduler tcp://HOST:PORT]
        [--workers N] [--threads-per-worker 1] [--quiet] [--no-figures]

Part 1 (``[sweep]``): the effect of the parameters (damping k_x, the resistive
coefficient k_c of (4.19), ...) on collisions and settling at a fixed start area.
Part 2 (``[area]``): for each parameter set, the smallest start square with zero
collisions. The spec format is in :mod:`host.planner.study_spec`.

Every trial is one Dask task (:func:`run_trial`, a pure function of its inputs).
Without ``--scheduler`` a ``LocalCluster`` of ``--workers`` processes on this
machine (loopback only) runs them; with it, the workers of that scheduler do
(they need this project installed). The client writes each finished trial to
``DIR/results/<key>.json`` at once, atomically (temporary file, fsync, rename),
so a killed run, a killed worker or a crash loses no finished result and never
leaves a half-written one; a new run with the same DIR skips every trial whose
result is on disk (the key is a hash of the trial's inputs). When every trial is
done it writes ``DIR/table.md``, ``DIR/summary.json``, ``DIR/trials.csv`` and the
figures (``sweep_*.png``, ``area.png``).

Exit codes: 0 done, 1 a trial failed, the scheduler is unreachable or an output
cannot be written, 2 usage or spec error.
"""
from __future__ import annotations

import argparse
import json
import logging
import os
import re
import sys
import time
from pathlib import Path

from mrobot_common import cliargs

from . import study_report, study_spec
from .jsonsafe import clean
from .study_spec import SpecError, task_key, tasks

RESULT_FIELDS = ("max_simultaneous_collisions", "contact_events", "closest_gap_m",
                 "collisions_disappear_step", "settling_step", "final_mean_distance_m",
                 "E_l", "E_a", "max_alerted")
_SCHED_RE = re.compile(r"^(tcp|tls)://(\[[0-9a-fA-F:]+\]|[A-Za-z0-9.\-]+):([0-9]{1,5})$")


def run_trial(task: dict) -> dict:
    """Simulate one trial of the study (runs on a Dask worker)."""
    from .experiment import placements, trial_metrics
    from .params import model, preset
    from .sim import run_batch
    p = preset(task["preset"], **task["params"])
    m = model(task["model"])
    pl = placements(task["robots"], m.radius_m, task["side_m"], task["seed"], [task["trial"]],
                    task["start"])[0]
    t0 = time.perf_counter()
    res = run_batch(p, [pl.x], [pl.y], [pl.theta], m.radius_m, m.mass_kg, m.inertia_kgm2,
                    task["steps"], record=True)
    met = trial_metrics(res, 0, p, w_a=1.0)
    out = {k: met[k] for k in RESULT_FIELDS}
    out.update(start_side_m=pl.side_m, wall_s=time.perf_counter() - t0, task=task)
    return out


class Store:
    """One JSON file per finished trial, written atomically."""

    def __init__(self, out: Path):
        self.dir = Path(out) / "results"
        self.dir.mkdir(parents=True, exist_ok=True)
        self.warnings: list[str] = []

    def path(self, key: str) -> Path:
        return self.dir / f"{key}.json"

    def load(self) -> dict:
        done = {}
        for f in self.dir.glob(".*.tmp"):          # a write cut short by a crash
            f.unlink(missing_ok=True)
        for f in sorted(self.dir.glob("*.json")):
            try:
                r = json.loads(f.read_text())
                if not isinstance(r, dict) or "task" not in r:
                    raise ValueError("not a trial result")
                done[f.stem] = r
            except (OSError, ValueError) as e:
                bad = f.with_suffix(".corrupt")
                os.replace(f, bad)
                self.warnings.append(f"{f}: unreadable result ({e}); moved to {bad.name}, "
                                     f"the trial runs again")
        return done

    def save(self, key: str, result: dict) -> None:
        final = self.path(key)
        tmp = final.with_name(f".{key}.{os.getpid()}.tmp")
        data = json.dumps(clean(result), sort_keys=True, allow_nan=False).encode()
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
        try:
            os.write(fd, data)
            os.fsync(fd)
        finally:
            os.close(fd)
        os.replace(tmp, final)
        dfd = os.open(self.dir, os.O_RDONLY)
        try:
            os.fsync(dfd)
        finally:
            os.close(dfd)


class Progress:
    """A one-line progress bar on stderr (a line per 10 % when it is not a terminal)."""

    def __init__(self, total: int, resumed: int, enabled: bool = True, stream=None):
        self.total, self.done, self.resumed = total, resumed, resumed
        self.stream = stream or sys.stderr
        self.enabled = enabled
        self.tty = self.stream.isatty() if hasattr(self.stream, "isatty") else False
        self.t0 = time.monotonic()
        self.last_decile = -1
        self.failed = 0

    def update(self, n=1, failed=False):
        self.done += n
        self.failed += int(failed)
        if not self.enabled:
            return
        frac = self.done / self.total if self.total else 1.0
        decile = int(frac * 10)
        if self.tty or decile != self.last_decile or self.done == self.total:
            self.last_decile = decile
            el = time.monotonic() - self.t0
            ran = self.done - self.resumed
            eta = el / ran * (self.total - self.done) if ran else float("nan")
            bar = "#" * int(frac * 30)
            line = (f"[{bar:<30s}] {self.done}/{self.total} trials {frac * 100:3.0f}% "
                    f"({self.resumed} resumed, {self.failed} failed) {el:.0f} s"
                    + (f", eta {eta:.0f} s" if ran and self.done < self.total else ""))
            end = "\r" if self.tty and self.done < self.total else "\n"
            print(line, end=end, file=self.stream, flush=True)


def run_study(spec, out: Path, client, progress: bool = True, on_result=None) -> dict:
    """Run every trial not yet on disk on ``client``; returns the counts."""
    store = Store(out)
    done = store.load()
    for w in store.warnings:
        print(f"warning: {w}", file=sys.stderr)
    unique = {task_key(t): t for t in tasks(spec)}      # a trial shared by both parts runs once
    todo = [t for k, t in unique.items() if k not in done]
    total = len(unique)
    bar = Progress(total, total - len(todo), progress)
    if progress:
        print(f"study {spec.name!r}: {total} trials, {total - len(todo)} already on disk, "
              f"{len(todo)} to run", file=sys.stderr, flush=True)
    failed = []
    if todo:
        from distributed import as_completed
        keys = [task_key(t) for t in todo]
        futs = client.map(run_trial, todo, key=[f"trial-{k}" for k in keys], pure=False)
        key_of = {f.key: k for f, k in zip(futs, keys)}
        for fut in as_completed(futs):
            k = key_of[fut.key]
            try:
                res = fut.result()
            except Exception as e:          # a trial that raises: counted, reported
                failed.append((k, f"{type(e).__name__}: {e}"))
                bar.update(failed=True)
                continue
            finally:
                fut.release()
            store.save(k, res)
            bar.update()
            if on_result is not None:
                on_result(bar.done - bar.resumed)
    for k, why in failed:
        print(f"error: trial {k} failed: {why}", file=sys.stderr)
    return {"total": total, "resumed": bar.resumed, "ran": len(todo) - len(failed),
            "failed": len(failed)}


def check_scheduler(text: str) -> str:
    m = _SCHED_RE.match(text)
    if not m or not 1 <= int(m.group(3)) <= 65535:
        raise argparse.ArgumentTypeError(
            f"{text!r} is not a scheduler address (tcp://HOST:PORT or tls://HOST:PORT, "
            f"port 1..65535)")
    return text


check_scheduler.__name__ = "scheduler address"


def build_parser():
    ap = argparse.ArgumentParser(prog="python -m host.planner.study",
                                 description="Parameter study of Ch. 6 (collisions against "
                                             "damping, k_c and the start area) on Dask.",
                                 epilog="exit codes: 0 done, 1 a trial failed / scheduler "
                                        "unreachable / output not writable, 2 usage or spec "
                                        "error")
    ap.add_argument("spec", metavar="SPEC.toml", help="study specification")
    ap.add_argument("--out", metavar="DIR", required=True,
                    help="results folder (created; an existing one is resumed)")
    ap.add_argument("--scheduler", type=check_scheduler, default=None,
                    help="Dask scheduler address tcp://HOST:PORT (default: a LocalCluster here)")
    ap.add_argument("--workers", type=cliargs.int_range(1, 256), default=None,
                    help="LocalCluster worker processes (default: all cores)")
    ap.add_argument("--threads-per-worker", type=cliargs.int_range(1, 64), default=1)
    ap.add_argument("--no-figures", action="store_true", help="table and summary only")
    ap.add_argument("--quiet", action="store_true", help="no progress bar")
    return ap


def local_cluster(workers: int, threads: int):
    from distributed import LocalCluster
    # the scheduler serves HTTP (health, metrics) even without a dashboard: on a port of
    # its own, not on 8787, where a scheduler already running on this host listens
    return LocalCluster(n_workers=workers, threads_per_worker=threads, processes=True,
                        host="127.0.0.1", dashboard_address="127.0.0.1:0", silence_logs=logging.ERROR)


def main(argv=None) -> int:
    ap = build_parser()
    a = ap.parse_args(argv)
    from .cli_common import check_output_dir
    try:
        spec = study_spec.load(a.spec)
    except SpecError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    msg = check_output_dir("--out", a.out)
    if msg:
        ap.error(msg)
    out = Path(a.out)
    try:
        out.mkdir(parents=True, exist_ok=True)
        (out / "spec.toml").write_bytes(Path(a.spec).read_bytes())
    except OSError as e:
        print(f"error: --out {a.out!r}: {e}", file=sys.stderr)
        return 1
    from distributed import Client
    cluster = None
    try:
        if a.scheduler:
            try:
                client = Client(a.scheduler, timeout="10s")
            except (OSError, TimeoutError) as e:
                print(f"error: --scheduler {a.scheduler}: cannot connect: {e}", file=sys.stderr)
                return 1
        else:
            cluster = local_cluster(a.workers or os.cpu_count() or 1, a.threads_per_worker)
            client = Client(cluster)
        try:
            counts = run_study(spec, out, client, progress=not a.quiet)
        finally:
            client.close()
    except OSError as e:
        print(f"error: {e}", file=sys.stderr)
        return 1
    finally:
        if cluster is not None:
            cluster.close()
    if counts["failed"]:
        print(f"error: {counts['failed']} trial(s) failed; run again to retry them",
              file=sys.stderr)
        return 1
    try:
        results = list(Store(out).load().values())
        summary = study_report.write(spec, results, out, figures=not a.no_figures)
    except OSError as e:
        print(f"error: writing the report: {e}", file=sys.stderr)
        return 1
    print(study_report.render(summary))
    return 0


if __name__ == "__main__":
    sys.exit(main())
