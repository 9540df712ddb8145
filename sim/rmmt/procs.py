"""Child processes of the multi-process RMMT runs (the demo, the crash tests).

:class:`Stack` starts ``sim.arcos`` (one PatrolBot), ``sim.rmmt``, ``onboard.arcosd``
and ``onboard.rmmt_daq`` as separate processes on one clock, in whatever LCM network the
caller is in (the demo and the tests run inside ``sim.isolate``): with
``time_source="wall"`` a scaled wall clock (the ``MROBOT_TIME_SCALE``/``ANCHOR``
variables), with ``"bus"`` the simulated time of a ``sim.clock`` master started first
(``MROBOT_TIME_SOURCE=bus``; at most ``scale`` times real time, held back by the slowest
of the four). Output of each goes to ``OUT/<name>.log``.

Several stacks on one simulated clock (the fleet's runs): a :class:`SharedClock` started
first with every stack's four processes as its participants, and ``Stack(...,
clock=shared)`` for each; the host's tools (``host.rmmt fleet``) and the test's own
clocks follow the same master through ``shared.env``.
"""
from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

from mrobot_common import auth
from mrobot_common.busclock import ENV_CLOCK_URL, clock_urls
from mrobot_common.simtime import ScaledClock, bus_env, scaled_env
from mrobot_common.subproc import die_with_parent
from sim.rmmt.obstacles import CART_CONTACT_M, tile_boxes

REPO = Path(__file__).resolve().parents[2]


#: a folder: every child runs under cProfile and writes ``<folder>/<name>.prof`` as it
#: exits (the method of docs/foundation.md "Where the CPU goes")
ENV_PROFILE_DIR = "MROBOT_PROFILE_DIR"


def profiled(argv: list[str], env: dict, name: str) -> list[str]:
    """``argv`` (``python -m module ...``) under ``sim.cpuprofile`` where
    ``$MROBOT_PROFILE_DIR`` is set, else ``argv`` itself."""
    folder = env.get(ENV_PROFILE_DIR)
    if not folder or argv[1:2] != ["-m"]:
        return argv
    Path(folder).mkdir(parents=True, exist_ok=True)
    return [argv[0], "-m", "sim.cpuprofile", str(Path(folder) / f"{name}.prof"), *argv[1:]]


class Child:
    def __init__(self, name: str, argv: list[str], env: dict, out: Path, ready: bool = False,
                 timeout_s: float = 60.0):
        self.name = name
        self.argv = argv = profiled(argv, env, name)
        self.log_path = out / f"{name}.log"
        self.log = open(self.log_path, "a")
        self.proc = subprocess.Popen(argv, env=env, cwd=REPO, stdout=subprocess.PIPE if ready else self.log,
                                     stderr=self.log, text=True, start_new_session=True,
                                     preexec_fn=die_with_parent)
        self.info: list[dict] = []
        if ready:
            self._wait_ready(timeout_s)

    def _wait_ready(self, timeout_s):
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            line = self.proc.stdout.readline()
            if not line:
                raise RuntimeError(f"{self.name} exited ({self.proc.poll()}) before 'ready'; "
                                   f"see {self.log_path}")
            if line.strip() == "ready":
                return
            try:
                self.info.append(json.loads(line))
            except ValueError:
                self.log.write(line)
        raise RuntimeError(f"{self.name}: no 'ready' within {timeout_s} s")

    def alive(self) -> bool:
        return self.proc.poll() is None

    def kill9(self):
        if self.alive():
            os.kill(self.proc.pid, signal.SIGKILL)
        self.proc.wait(10)

    def stop(self, grace_s: float = 10.0) -> int | None:
        if self.alive():
            try:
                os.kill(self.proc.pid, signal.SIGINT)
                self.proc.wait(grace_s)
            except subprocess.TimeoutExpired:
                os.killpg(self.proc.pid, signal.SIGKILL)
                self.proc.wait(5)
            except ProcessLookupError:
                pass
        if self.proc.stdout:
            self.proc.stdout.close()
        self.log.close()
        return self.proc.returncode


#: ground-truth buses of several stacks: port + TRUTH_PORT_OFFSET + TRUTH_PORT_STRIDE x
#: (index + 1), clear of the clock's ports (+1000, +2000) and of the other pytest-xdist
#: workers' buses (base + 100 + N): runs side by side never hear each other's truth
TRUTH_PORT_OFFSET, TRUTH_PORT_STRIDE = 3000, 100


def truth_url(base: str, index: int) -> str:
    """The ground-truth LCM URL of stack ``index`` of several: ``base`` (a udpm URL) on a
    port of its own (see :data:`TRUTH_PORT_OFFSET`)."""
    head, _, query = base.partition("?")
    addr, _, port = head.rpartition(":")
    port = int(port) + TRUTH_PORT_OFFSET + TRUTH_PORT_STRIDE * (index + 1)
    return f"{addr}:{port}" + (f"?{query}" if query else "")


def robot_start(layout, tile, heading_deg: int, offset_m: float):
    """Robot pose (x m, y m, heading deg) that puts its cart on ``tile`` facing ``heading_deg``."""
    cx, cy = layout.tile_center(*tile)
    th = math.radians(heading_deg)
    return (cx - offset_m * math.cos(th), cy - offset_m * math.sin(th), heading_deg)


#: the processes of one stack that follow the clock and hold it (each with its Loop)
PARTICIPANTS_PER_STACK = 4


def clock_env(env=None) -> dict:
    """``bus_env(env)`` with the clock's bus pinned (``$MROBOT_CLOCK_URL``) to the one beside
    ``$LCM_DEFAULT_URL``: a simulator on a ground-truth bus of its own (``--lcm-url``) then
    still follows the one master."""
    out = bus_env(env)
    if out.get("LCM_DEFAULT_URL"):
        out.setdefault(ENV_CLOCK_URL, clock_urls(out["LCM_DEFAULT_URL"], out)[0])
    return out


def child_env(env: dict) -> dict:
    """``env`` for the project's child processes (the repository on ``PYTHONPATH``)."""
    out = dict(env)
    if out.get("PYTHONPATH", "").split(os.pathsep)[0] != str(REPO):
        out["PYTHONPATH"] = str(REPO) + os.pathsep + out.get("PYTHONPATH", "")
    out.setdefault("PYTHONUNBUFFERED", "1")
    return out


class SharedClock:
    """One ``sim.clock`` master for several stacks: time starts once ``stacks`` x 4
    processes have joined; its summary goes to ``OUT/sim_clock_summary.json``."""

    def __init__(self, out: Path, stacks: int, *, scale: float = 10.0, env=None, clock_args=()):
        self.out = Path(out)
        self.out.mkdir(parents=True, exist_ok=True)
        self.env, self.scale = child_env(clock_env(env)), scale
        self.summary_path = self.out / "sim_clock_summary.json"
        argv = [sys.executable, "-m", "sim.clock", "--scale", str(scale), "--participants",
                str(PARTICIPANTS_PER_STACK * stacks), "--summary", str(self.summary_path),
                *map(str, clock_args)]
        self.child = Child("sim_clock", argv, self.env, self.out, ready=True)

    def clock(self, name: str = "operator"):
        """A clock on this time for the calling process (follows it, never holds it)."""
        from mrobot_common.busclock import BusClock
        return BusClock(self.env.get("LCM_DEFAULT_URL"), name)

    def stop(self) -> int | None:
        return self.child.stop()

    def summary(self) -> dict:
        """The master's summary (simulated and wall seconds, ratio, lag, drops) after stop."""
        try:
            return json.loads(self.summary_path.read_text())
        except (OSError, ValueError):
            return {}


class Stack:
    def __init__(self, out: Path, layout, layout_path: str, start, *, scale: float = 10.0,
                 robot_id: int = 0, offset_m: float = -0.75, dataset: Path | None = None,
                 sim_args=(), daq_args=(), ideal: bool = True, seed: int = 0, env=None,
                 blocked=(), anchor: float | None = None, truth_url: str | None = None,
                 time_source: str = "wall", clock_args=(), clock: SharedClock | None = None):
        if clock is not None:
            time_source = "bus"
        if time_source not in ("wall", "bus"):
            raise ValueError(f"time_source must be 'wall' or 'bus', got {time_source!r}")
        self.out = Path(out)
        self.out.mkdir(parents=True, exist_ok=True)
        self.layout, self.layout_path, self.start = layout, str(layout_path), start
        self.robot_id, self.offset_m = robot_id, offset_m
        self.time_source, self.clock_args = time_source, list(clock_args)
        self.shared = clock
        # several stacks on the scaled clock: one anchor; on the bus: one master
        self.env = child_env(clock_env(env) if time_source == "bus"
                             else scaled_env(scale, anchor, env=env))
        if "MROBOT_KEY_FILE" not in self.env:     # rmmt_daq verifies and signs, arcosd verifies
            key = self.out / "stack.key"
            auth.write_keyring(key, auth.Keyring(key, {1: os.urandom(auth.KEY_BYTES)}, 1))
            self.env["MROBOT_KEY_FILE"] = str(key)
        self.scale = scale
        self.dataset = Path(dataset or self.out / "scan.sqlite")
        self.children: dict[str, Child] = {}
        self.sim_args, self.daq_args = list(sim_args), list(daq_args)
        self.ideal, self.seed = ideal, seed
        self.blocked = [tuple(t) for t in blocked]       # tiles with an obstacle on the floor
        self.daq_starts = 0
        self.held_s: list[float] = []            # simulated s each held restart let pass
        # several stacks in one network: each simulator pair has its own ground-truth bus
        # (each sim.arcos calls its one robot 0 on SIM_GROUND_TRUTH)
        self.truth_url = truth_url

    def signer(self, sender: str, clock):
        """A command signer with the stack's key (operator commands are verified)."""
        return auth.Signer(sender, auth.KeySource(self.env["MROBOT_KEY_FILE"], clock.monotonic),
                           wall=clock.time, mono=clock.monotonic)

    def _py(self, module, *args):
        return [sys.executable, "-m", module, *map(str, args)]

    def clock(self, name: str = "operator"):
        """A clock on the stack's time for the calling process (on the bus it follows
        time and never holds it)."""
        if self.shared is not None:
            return self.shared.clock(name)
        if self.time_source == "bus":
            from mrobot_common.busclock import BusClock
            return BusClock(self.env.get("LCM_DEFAULT_URL"), name)
        return ScaledClock(float(self.env["MROBOT_TIME_SCALE"]), float(self.env["MROBOT_TIME_ANCHOR"]))

    def start_clock(self):
        """The clock master, before anything that follows it; time starts once the four
        processes of the stack have joined."""
        argv = self._py("sim.clock", "--scale", self.scale, "--participants", PARTICIPANTS_PER_STACK,
                        "--summary", self.out / "sim_clock_summary.json", *self.clock_args)
        self.children["sim_clock"] = Child("sim_clock", argv, self.env, self.out, ready=True)

    def start_all(self):
        if self.time_source == "bus" and self.shared is None and "sim_clock" not in self.children:
            self.start_clock()
        x, y, h = robot_start(self.layout, self.start[:2], self.start[2], self.offset_m)
        argv = self._py("sim.arcos", "--robots", 1, "--models", "patrolbot", "--tcp-port", 0,
                        "--no-pty", "--start", f"{x},{y},{h}", "--startup-delay", 0,
                        "--physics-hz", 50, "--seed", self.seed)
        if self.ideal:
            argv.append("--ideal")
        if self.truth_url:
            argv.append(f"--lcm-url={self.truth_url}")
        # the towed cart, and the obstacles it meets on blocked tiles
        argv.append(f"--cart={self.offset_m},{CART_CONTACT_M}")
        for box in tile_boxes(self.layout, self.blocked):
            argv.append("--cart-obstacle=" + ",".join(f"{v:.4f}" for v in box))
        self.children["sim_arcos"] = Child("sim_arcos", argv, self.env, self.out, ready=True)
        self.arcos_url = self.children["sim_arcos"].info[0]["url"]
        pty = self.out / "pty"
        sx, sy, sh = self.start
        argv = self._py("sim.rmmt", "--layout", self.layout_path, "--pty-dir", pty,
                        "--cart-offset", self.offset_m, "--start-tile", f"{sx},{sy},{sh}",
                        "--seed", self.seed, "--report", self.out / "sim_report.jsonl",
                        "--summary", self.out / "sim_summary.json", *self.sim_args,
                        *([f"--lcm-url={self.truth_url}"] if self.truth_url else []))
        self.children["sim_rmmt"] = Child("sim_rmmt", argv, self.env, self.out, ready=True)
        self.endpoints = self.children["sim_rmmt"].info[0]
        self.children["arcosd"] = Child("arcosd", self._py("onboard.arcosd", "--robot-id", self.robot_id,
                                                           "--port", self.arcos_url), self.env, self.out)
        self.start_daq()

    def start_daq(self, *extra):
        """Start ``onboard.rmmt_daq``; a restart on the simulated clock holds time until it
        has joined (``sim.clockhold``: its start-up takes no simulated time)."""
        sx, sy, sh = self.start
        argv = self._py("onboard.rmmt_daq", "--robot-id", self.robot_id, "--box", self.endpoints["box"],
                        "--dio", f"{self.endpoints['dio_url']}?fd=1", "--dataset", self.dataset,
                        "--layout", self.layout_path, "--start-tile", f"{sx},{sy},{sh}",
                        "--cart-offset", self.offset_m, "-v", *self.daq_args, *extra)
        restart = self.daq_starts > 0 and self.time_source == "bus"
        self.daq_starts += 1

        def start():
            self.children["rmmt_daq"] = Child("rmmt_daq", argv, self.env, self.out)
            return self.children["rmmt_daq"].proc
        if restart:
            from sim.clockhold import held_while_starting
            _, held_s = held_while_starting(self.env, start)
            self.held_s.append(held_s)
        else:
            start()
        return self.children["rmmt_daq"]

    def stop_all(self) -> dict:
        codes = {}
        for name in ("rmmt_daq", "arcosd", "sim_rmmt", "sim_arcos", "sim_clock"):
            c = self.children.get(name)
            if c is not None:
                codes[name] = c.stop()
        return codes

    def operator_env(self) -> dict:
        return self.env

    def time_args(self) -> list[str]:
        """The ``--time-source`` of a host tool on this stack's clock (its env has the rest)."""
        return ["--time-source", "bus"] if self.time_source == "bus" else []
