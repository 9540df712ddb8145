"""Benchmark: CPU per simulated second of multi-process stacks on the simulated clock.

Two stacks run on ``python -m sim.clock`` (``MROBOT_TIME_SOURCE=bus``) for a fixed
simulated time after :data:`WARM_S` simulated seconds of start-up, and every process's
CPU (user + system, from ``/proc``) over that span is divided by the simulated seconds;
the CPU the processes used until then (interpreters, imports, connecting) is printed as
"start-up":

* ``rmmt``: the thermal scanner's four processes (``sim.arcos`` PatrolBot at 50 Hz
  physics, ``sim.rmmt``, ``onboard.arcosd``, ``onboard.rmmt_daq``), the robot at rest;
* ``rmmt_x20``: the same at most x20 (:data:`STACK_SCALES`, whatever ``--time-scale``),
  the tests' scale: on a quiet machine the master's rate limit, not the stack, sets the
  pace there (the steps it takes while held back by it are what this one shows);
* ``team``: ``sim.arcos`` with 10 Pioneers and one ``onboard.arcosd`` per robot (TCP);
* ``scan``: the ``rmmt`` stack at work: an operator (the test's process) drives a scripted
  serpentine of :data:`SCAN_TILES` tiles of the lab (moves, turns, acquisitions); the span
  measured is the scan's, from its start command to its last acquisition, whatever its
  simulated length (``--sim-s`` does not apply);
* ``fleet``: two scanners at work in one room, as ``tests/rmmt/test_multi_fleet.py`` runs
  them: two ``rmmt`` stacks (robots 0 and 1, each with its own ground-truth bus) on one
  master (``SharedClock``, eight participants) and ``python -m host.rmmt fleet`` scanning
  the :data:`FLEET_ROOM` rack room with both; the span is from :data:`WARM_S` to the
  fleet's exit (the fleet's CPU counted too; ``--sim-s`` does not apply).

The baseline is the same stacks run from another commit of this repository in the same
run (``--baseline REV``, default :data:`BASELINE_REV`, the runtime before the clock's
ack and start-up savings; ``git archive`` into a temporary folder, the
LCM bindings of this checkout), so both figures share the machine's load. The ratio is
baseline CPU / this tree's CPU per simulated second; ``--baseline ''`` runs this tree only.
The load of the machine is printed beside (CPU per simulated second is what a process
costs wherever it runs; the wall time is not).

    python -m bench bench_simclock [--quick]
    python -m sim.isolate -- python -m bench.bench_simclock [--sim-s S] [--baseline REV] [--stacks rmmt,team]
"""
from __future__ import annotations

import argparse
import compileall
import json
import math
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
#: what a stack needs of a tree (the worker below runs against it)
TREE_DIRS = ("lcmtypes", "mrobot_common", "onboard", "sim", "host", "layouts")
STACKS = ("rmmt", "rmmt_x20", "team", "scan", "fleet")
#: stacks run at their own scale, not ``--time-scale``
STACK_SCALES = {"rmmt_x20": 20.0}
#: the commit measured beside this tree by default: the runtime before the savings of
#: docs/foundation.md "What it costs"
BASELINE_REV = "a76f40b"
TEAM_ROBOTS = 10
#: the scripted scan of the ``scan`` stack: lanes of this length from the lab's start tile
SCAN_TILES, SCAN_LANE = 12, 6
#: the ``fleet`` stack's room (columns, rows of racks and aisles: 57 free tiles, the carts
#: meet) and the acquisition daemons' settle time (the fleet tests dwell 0.5 + 0.5 s a tile)
FLEET_ROOM, FLEET_SETTLE = (9, 7), 1.5
#: simulated seconds before the measured span (start-up, connections, first SIPs)
WARM_S = 2.0


def _proc_cpu(pid: int) -> float:
    try:
        with open(f"/proc/{pid}/stat") as f:
            fields = f.read().rsplit(")", 1)[1].split()
    except OSError:
        return 0.0
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


# -- the worker: runs inside the tree under test (PYTHONPATH), prints one JSON line -----
def _run_rmmt(out: Path, sim_s: float, scale: float) -> tuple:
    from mrobot_common import layout as L
    from sim.rmmt.procs import Stack
    path = REPO_UNDER_TEST / "layouts" / "lab.layout"
    lay = L.load(path)
    st = Stack(out, lay, path, (2, 2, 0), scale=scale, seed=3, time_source="bus")
    st.start_all()
    return st.children, st.stop_all


def _run_team(out: Path, sim_s: float, scale: float) -> tuple:
    from sim.rmmt.procs import Child, child_env, clock_env
    env = child_env(clock_env())
    py = sys.executable
    kids: dict = {}
    kids["sim_clock"] = Child("sim_clock", [py, "-m", "sim.clock", "--scale", str(scale),
                                            "--participants", str(TEAM_ROBOTS + 1),
                                            "--summary", str(out / "sim_clock_summary.json")],
                              env, out, ready=True)
    kids["sim_arcos"] = Child("sim_arcos", [py, "-m", "sim.arcos", "--robots", str(TEAM_ROBOTS),
                                            "--tcp-port", "0", "--no-pty", "--startup-delay", "0"],
                              env, out, ready=True)
    for i, ep in enumerate(kids["sim_arcos"].info):
        kids[f"arcosd{i}"] = Child(f"arcosd{i}", [py, "-m", "onboard.arcosd", "--robot-id", str(i),
                                                  "--port", ep["url"], "--insecure"], env, out)

    def stop():
        return {name: kids[name].stop() for name in reversed(list(kids))}
    return kids, stop


def _scan_thread(stack, out: Path):
    """A thread that, once started, runs the scripted serpentine through the real daemon
    (its ``result`` dict gets ``ok`` or ``error``) and the operator's status wait first."""
    import threading
    from mrobot_common import layout as L
    from mrobot_common.lcmbus import Bus, open_lcm
    from mrobot_common.rmmt_commands import C
    from onboard.rmmt_daq.send import Operator
    from sim.rmmt.script import serpentine
    lay = L.load(REPO_UNDER_TEST / "layouts" / "lab.layout")
    cmds, _tiles = serpentine(lay, (2, 2, 0), SCAN_LANE, -(-SCAN_TILES // SCAN_LANE),
                             first_turn="left")
    clock = stack.clock("bench@scan")
    op = Operator(Bus(open_lcm(None), clock.monotonic, clock.utime), 0, clock, "bench@scan",
                  timeout_s=300.0, retry_errors=5, signer=stack.signer("bench@scan", clock))
    op.wait_status(600.0)
    result: dict = {}

    def scan():
        try:
            op.run(C.CMD_START, argument="bench")
            for code, fields in cmds:
                op.run(code, **fields)
            result["ok"] = True
        except Exception as e:                   # reported by the driver
            result["error"] = repr(e)
    th = threading.Thread(target=scan, daemon=True)
    th.result = result
    return th


def _run_scan(out: Path, sim_s: float, scale: float) -> tuple:
    from mrobot_common import layout as L
    from sim.rmmt.procs import Stack
    path = REPO_UNDER_TEST / "layouts" / "lab.layout"
    st = Stack(out, L.load(path), path, (2, 2, 0), scale=scale, seed=3, time_source="bus")
    st.start_all()
    st.scan_thread = _scan_thread(st, out)
    return st.children, st.stop_all, st.scan_thread


def _fleet_room(out: Path):
    from host.rmmt import rooms, split
    from mrobot_common import layout as L
    path = out / "twin.layout"
    path.write_text(L.to_text(rooms.rack_room(*FLEET_ROOM, top=2, name="twin")))
    lay = L.load(path)
    free = lay.free_array()
    ny = free.shape[0]
    return lay, path, [(c, ny - 1 - r, 90 * k) for (r, c), k in split.fleet_starts(free, 2)]


def _run_fleet(out: Path, sim_s: float, scale: float) -> tuple:
    import threading
    from mrobot_common import auth
    from sim.rmmt.procs import Child, SharedClock, Stack, truth_url
    lay, path, starts = _fleet_room(out)
    key = out / "fleet.key"
    auth.write_keyring(key, auth.Keyring(key, {1: os.urandom(auth.KEY_BYTES)}, 1))
    env = dict(os.environ, MROBOT_KEY_FILE=str(key))
    shared = SharedClock(out, 2, scale=scale, env=env)
    base = os.environ["LCM_DEFAULT_URL"]
    stacks = [Stack(out / f"r{i}", lay, path, st, robot_id=i, seed=4 + i, env=env, clock=shared,
                    truth_url=truth_url(base, i), daq_args=["--settle", FLEET_SETTLE])
              for i, st in enumerate(starts)]
    for st in stacks:
        st.start_all()
    fleet = Child("fleet", [sys.executable, "-m", "host.rmmt", "fleet", str(path), "--robot", "0",
                            "--robot", "1", "--settle", str(FLEET_SETTLE), "--json",
                            str(out / "fleet.json"), "--ready-timeout", "60",
                            *stacks[0].time_args()], stacks[0].env, out)
    kids = {"sim_clock": shared.child, "fleet": fleet}
    for i, st in enumerate(stacks):
        kids.update({f"r{i}:{name}": child for name, child in st.children.items()})
    result: dict = {}

    def wait():                          # reaps it with its CPU (its /proc entry goes)
        _, status, usage = os.wait4(fleet.proc.pid, 0)
        fleet.proc.returncode = rc = os.waitstatus_to_exitcode(status)
        fleet.final_cpu_s = usage.ru_utime + usage.ru_stime
        if rc == 0:
            result["ok"] = True
        else:
            result["error"] = f"fleet exit {rc}: " + (out / "fleet.log").read_text()[-2000:]
    work = threading.Thread(target=wait, daemon=True)
    work.result = result

    def stop():
        codes = {"fleet": fleet.stop()}
        for i, st in enumerate(stacks):
            codes.update({f"r{i}:{k}": v for k, v in st.stop_all().items()})
        codes["sim_clock"] = shared.stop()
        return codes
    return kids, stop, work


def _span(clock, sim_s: float, work) -> None:
    """Wait out the measured span: ``sim_s`` simulated seconds, or the ``work`` thread."""
    from mrobot_common.busclock import MONO_BASE
    if work is None:
        clock.wait_until(MONO_BASE + WARM_S + sim_s)
        return
    work.start()
    clock.wait_until(math.inf, condition=lambda: not work.is_alive(), poll_s=0.5)
    if not work.result.get("ok"):
        raise RuntimeError(f"the work failed: {work.result.get('error')}")


def worker(stack: str, sim_s: float, scale: float, out: Path) -> dict:
    from mrobot_common.busclock import MONO_BASE, BusClock
    out.mkdir(parents=True, exist_ok=True)
    run = {"rmmt": _run_rmmt, "rmmt_x20": _run_rmmt, "team": _run_team, "scan": _run_scan,
           "fleet": _run_fleet}[stack]
    kids, stop, *work = run(out, sim_s, scale)
    work = work[0] if work else None
    codes, per = {}, {}

    def cpu_by_kind() -> dict:
        got: dict = {}
        for name, child in kids.items():
            kind = name.rsplit(":", 1)[-1]                 # r0:sim_arcos -> sim_arcos
            kind = "arcosd" if kind.startswith("arcosd") else kind
            cpu = getattr(child, "final_cpu_s", None)    # a child reaped by the work
            got[kind] = got.get(kind, 0.0) + (_proc_cpu(child.proc.pid) if cpu is None else cpu)
        return got
    try:
        clock = BusClock(os.environ.get("LCM_DEFAULT_URL"), "bench-observer")
        clock.wait_until(MONO_BASE + WARM_S)         # every process has joined and runs
        t0, seq0, start, sim0 = time.monotonic(), clock.received, cpu_by_kind(), clock.monotonic()
        _span(clock, sim_s, work)
        wall, steps = time.monotonic() - t0, clock.received - seq0
        reached = clock.monotonic() - sim0
        end = cpu_by_kind()
        clock.close()
        per = {k: end[k] - start.get(k, 0.0) for k in end}
    finally:
        codes = stop()
    return {"stack": stack, "sim_s": reached, "wall_s": wall, "cpu_s": sum(per.values()),
            "start_cpu_s": sum(start.values()), "per_process": per, "steps": steps, "codes": codes}


REPO_UNDER_TEST = Path(os.environ.get("BENCH_TREE", REPO))


# -- the driver -------------------------------------------------------------------------
def export_tree(rev: str, dest: Path) -> Path:
    """The files of ``rev`` a stack needs, in ``dest`` (``git archive``)."""
    dest.mkdir(parents=True)
    arch = subprocess.run(["git", "-C", str(REPO), "archive", "--format=tar", rev, *TREE_DIRS],
                          capture_output=True)
    if arch.returncode != 0:
        raise RuntimeError(f"git archive {rev}: {arch.stderr.decode().strip()}")
    subprocess.run(["tar", "-x", "-C", str(dest)], input=arch.stdout, check=True)
    return dest


def compile_tree(tree: Path) -> None:
    """Byte-code for every module of ``tree`` (the comparison is of the runtime, not of
    compiling: ``make test`` compiles the tree once, tests/bytecache.py)."""
    for d in TREE_DIRS:
        if (tree / d).is_dir():
            compileall.compile_dir(tree / d, quiet=2)


def measure(tree: Path, stack: str, sim_s: float, scale: float, out: Path) -> dict:
    env = dict(os.environ, PYTHONPATH=str(tree), BENCH_TREE=str(tree), PYTHONUNBUFFERED="1",
               LCMTYPES_GEN_DIR=str(REPO / "build" / "lcmgen"))
    res = subprocess.run([sys.executable, str(Path(__file__).resolve()), "--worker", stack,
                          "--sim-s", str(sim_s), "--time-scale", str(scale), "--out", str(out)],
                         env=env, capture_output=True, text=True, timeout=1800)
    if res.returncode != 0:
        raise RuntimeError(f"{stack} on {tree}: exit {res.returncode}\n{res.stderr[-3000:]}")
    return json.loads(res.stdout.strip().splitlines()[-1])


def _line(label: str, r: dict) -> str:
    per = ", ".join(f"{k} {v / r['sim_s'] * 1000:.1f}" for k, v in
                    sorted(r["per_process"].items(), key=lambda kv: -kv[1]))
    return (f"  {label:9s} {r['cpu_s'] / r['sim_s'] * 1000:7.1f} ms CPU per simulated s "
            f"({r['cpu_s']:.1f} s for {r['sim_s']:.1f} s; {r['steps'] / r['sim_s']:.0f} clock "
            f"messages/s; x{r['sim_s'] / r['wall_s']:.1f} real time); start-up "
            f"{r['start_cpu_s']:.1f} s CPU (until {WARM_S:g} simulated s)\n            per process (ms/s): {per}")


def build_parser():
    p = argparse.ArgumentParser(prog="python -m bench.bench_simclock", description=__doc__.splitlines()[0])
    p.add_argument("--quick", action="store_true", help="20 simulated seconds per stack")
    p.add_argument("--sim-s", type=float, default=None, help="simulated seconds per stack (default 60)")
    p.add_argument("--time-scale", type=float, default=50.0, metavar="K",
                   help="the master's limit (default %(default)s: the stacks set the pace)")
    p.add_argument("--stacks", default=",".join(STACKS), help="rmmt, rmmt_x20, team, scan, "
                                                             "fleet or a list (default: all five)")
    p.add_argument("--baseline", default=BASELINE_REV, metavar="REV",
                   help="the commit measured beside this tree (default %(default)s; '' for none)")
    p.add_argument("--worker", choices=STACKS, help=argparse.SUPPRESS)
    p.add_argument("--out", type=Path, help=argparse.SUPPRESS)
    return p


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    sim_s = args.sim_s or (20.0 if args.quick else 60.0)
    if args.worker:
        print(json.dumps(worker(args.worker, sim_s, args.time_scale, args.out)))
        return 0
    stacks = [s for s in args.stacks.split(",") if s]
    bad = [s for s in stacks if s not in STACKS]
    if bad:
        print(f"--stacks: unknown {', '.join(bad)} (choose from {', '.join(STACKS)})", file=sys.stderr)
        return 2
    with tempfile.TemporaryDirectory() as tmp:
        trees = {"this tree": REPO}
        if args.baseline:
            try:
                trees = {f"{args.baseline}": export_tree(args.baseline, Path(tmp) / "base"), **trees}
            except (RuntimeError, OSError, subprocess.CalledProcessError) as e:
                print(f"no baseline: {e}")
        for tree in trees.values():
            compile_tree(tree)
        for stack in stacks:
            print(f"{stack}: {sim_s:g} simulated s, load {os.getloadavg()[0]:.1f}", flush=True)
            got = {}
            for label, tree in trees.items():
                try:
                    got[label] = measure(tree, stack, sim_s,
                                         STACK_SCALES.get(stack, args.time_scale),
                                         Path(tmp) / f"{stack}-{len(got)}")
                except RuntimeError as e:
                    if tree == REPO:                       # this tree's failure is the news
                        raise
                    print(f"  {label}: no figure ({str(e).splitlines()[0]})", flush=True)
                    continue
                print(_line(label, got[label]), flush=True)
            if len(got) == 2:
                (lb, b), (_, n) = got.items()
                print(f"  ratio {lb} / this tree: x{(b['cpu_s'] / b['sim_s']) / (n['cpu_s'] / n['sim_s']):.2f} "
                      f"CPU per simulated second", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
