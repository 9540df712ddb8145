"""Process supervision: start, watch, restart with back-off, stop (SIGINT, then
SIGKILL after a grace period), and publish each process's status on LCM."""
from __future__ import annotations

import logging
import os
import signal
import socket
import subprocess
import time
from dataclasses import dataclass, field
from pathlib import Path

from mrobot_common.daemon import EXIT_USAGE, Clock
from mrobot_common.subproc import die_with_parent

log = logging.getLogger("launch")

@dataclass
class ProcSpec:
    name: str
    argv: list[str]
    restart: str = "on-failure"     # always | on-failure | never
    env: dict[str, str] = field(default_factory=dict)
    start_delay_s: float = 0.0
    log_path: Path | None = None
    follows_clock: bool = False     # a participant of the simulated clock (--time-source bus)


STARTING, RUNNING, BACKOFF, STOPPING, STOPPED, FAILED = range(6)
STATE_NAMES = ["starting", "running", "backoff", "stopping", "stopped", "failed"]


class Proc:
    def __init__(self, spec: ProcSpec):
        self.spec = spec
        self.popen: subprocess.Popen | None = None
        self.state = STOPPED
        self.restarts = 0
        self.failures_in_row = 0
        self.last_exit: int | None = None
        self.started_at = 0.0
        self.next_start = 0.0
        self.message = ""
        self._logf = None

    @property
    def pid(self) -> int:
        return self.popen.pid if self.popen else 0


class Supervisor:
    """Supervises a list of processes. Drive it with :meth:`tick` from a select loop."""

    def __init__(self, specs: list[ProcSpec], clock: Clock | None = None, bus=None,
                 base_env: dict | None = None, grace_s: float = 5.0,
                 backoff_initial_s: float = 0.5, backoff_max_s: float = 30.0,
                 stable_s: float = 10.0, max_failures: int = 0, join_url: str | None = None):
        """``join_url``: on the simulated clock, the process bus whose clock acks
        :meth:`tick` waits for after starting a clock-following child
        (:class:`mrobot_launch.simclock.JoinWatch`); None on the wall clock."""
        self.clock = clock or Clock()
        self.join_url = join_url
        self.procs = [Proc(s) for s in specs]
        self.bus = bus
        self.base_env = dict(os.environ if base_env is None else base_env)
        self.grace_s = grace_s
        self.backoff_initial_s = backoff_initial_s
        self.backoff_max_s = backoff_max_s
        self.stable_s = stable_s
        self.max_failures = max_failures      # 0 = retry forever
        self.stopping = False
        self.host = socket.gethostname()

    # -- lifecycle ------------------------------------------------------------
    def start_all(self):
        now = self.clock.monotonic()
        for p in self.procs:
            p.state = BACKOFF
            p.next_start = now + p.spec.start_delay_s
            p.message = "scheduled"
        self.tick()

    def _spawn(self, p: Proc):
        env = dict(self.base_env)
        env.update(p.spec.env)
        out = subprocess.DEVNULL
        if p.spec.log_path:
            p.spec.log_path.parent.mkdir(parents=True, exist_ok=True)
            if p._logf is None:
                p._logf = open(p.spec.log_path, "ab", buffering=0)
            out = p._logf
        try:
            p.popen = subprocess.Popen(p.spec.argv, env=env, stdin=subprocess.DEVNULL,
                                       stdout=out, stderr=subprocess.STDOUT,
                                       start_new_session=True, preexec_fn=die_with_parent)
        except OSError as e:
            p.popen = None
            p.last_exit = 127
            p.message = f"cannot start: {e}"
            log.error("%s: cannot start %s: %s", p.spec.name, p.spec.argv[0], e)
            self._after_exit(p, 127)
            return
        p.state = RUNNING
        p.started_at = self.clock.monotonic()
        p.message = "running"
        log.info("%s: started pid %d: %s", p.spec.name, p.popen.pid, " ".join(p.spec.argv))
        self.publish(p)

    def _after_exit(self, p: Proc, rc: int):
        now = self.clock.monotonic()
        ran = now - p.started_at if p.started_at else 0.0
        p.last_exit = rc
        p.popen = None
        if self.stopping:
            p.state = STOPPED
            p.message = f"stopped (exit {rc})"
            self.publish(p)
            return
        failed = rc != 0
        if ran >= self.stable_s:
            p.failures_in_row = 0
        if failed:
            p.failures_in_row += 1
        policy = p.spec.restart
        if rc == EXIT_USAGE:
            # a usage or configuration error does not go away by restarting
            p.state = FAILED
            p.message = f"exited {rc} (usage or configuration error), not restarted; see its log"
        elif policy == "never" or (policy == "on-failure" and not failed):
            p.state = STOPPED if not failed else FAILED
            p.message = f"exited {rc}, not restarted ({policy})"
        elif self.max_failures and p.failures_in_row > self.max_failures:
            p.state = FAILED
            p.message = f"exited {rc}; {p.failures_in_row} failures in a row, giving up"
        else:
            n = max(p.failures_in_row, 1)
            delay = min(self.backoff_max_s, self.backoff_initial_s * 2 ** (n - 1))
            p.state = BACKOFF
            p.next_start = now + delay
            p.restarts += 1
            p.message = f"exited {rc}; restart in {delay:.1f} s"
        log.warning("%s: %s", p.spec.name, p.message)
        self.publish(p)

    def tick(self):
        """Reap exited children and start those whose back-off has elapsed (on the
        simulated clock: and wait until the clock-following ones have joined it)."""
        now = self.clock.monotonic()
        due = []
        for p in self.procs:
            if p.popen is not None:
                rc = p.popen.poll()
                if rc is not None:
                    self._after_exit(p, rc)
            if p.state == BACKOFF and not self.stopping and now >= p.next_start:
                due.append(p)
        if self.join_url and any(p.spec.follows_clock for p in due):
            self._spawn_joined(due)
            return
        for p in due:
            self._start(p)

    def _start(self, p: Proc):
        if p.restarts:
            log.info("%s: restarting (restart %d)", p.spec.name, p.restarts)
        self._spawn(p)

    def _spawn_joined(self, due: list[Proc]):
        """Start ``due`` and block until each clock-following one has acknowledged the
        clock: this process holds simulated time meanwhile."""
        from mrobot_launch.simclock import JoinWatch
        with JoinWatch(self.join_url) as watch:
            for p in due:
                self._start(p)
            started = {p.pid: p for p in due if p.spec.follows_clock and p.popen is not None}
            t0 = time.monotonic()
            late = watch.wait({pid: p.popen for pid, p in started.items()})
        for pid in late:
            log.warning("%s: not on the simulated clock after %.0f s; time goes on without it",
                        started[pid].spec.name, time.monotonic() - t0)
        if started:
            log.info("%s joined the simulated clock in %.1f s of wall time",
                     ", ".join(p.spec.name for p in started.values()), time.monotonic() - t0)

    def stop_all(self, sleep=None) -> None:
        """SIGINT every child, wait up to the grace period (wall seconds: shutting down is
        the machine's business, and on the simulated clock this process no longer holds
        time), then SIGKILL the rest."""
        sleep = sleep or time.sleep
        self.stopping = True
        for p in self.procs:
            if p.popen is not None and p.popen.poll() is None:
                p.state = STOPPING
                p.message = "SIGINT sent"
                self.publish(p)
                try:
                    os.killpg(p.popen.pid, signal.SIGINT)
                except ProcessLookupError:
                    pass
            elif p.state == BACKOFF:
                p.state = STOPPED
        deadline = time.monotonic() + self.grace_s
        while time.monotonic() < deadline and any(
                p.popen is not None and p.popen.poll() is None for p in self.procs):
            sleep(0.05)
        for p in self.procs:
            if p.popen is not None and p.popen.poll() is None:
                log.warning("%s: still running after %.1f s grace, SIGKILL", p.spec.name, self.grace_s)
                try:
                    os.killpg(p.popen.pid, signal.SIGKILL)
                except ProcessLookupError:
                    pass
                p.popen.wait()
            if p.popen is not None:
                self._after_exit(p, p.popen.wait())
            if p._logf:
                p._logf.close()
                p._logf = None

    # -- status -----------------------------------------------------------------
    def publish(self, p: Proc):
        if self.bus is None:
            return
        import lcmtypes
        from mrobot_common import channels
        m = lcmtypes.process_status_t()
        m.host = self.host
        m.name = p.spec.name
        m.pid = p.pid
        m.state = p.state
        m.restarts = p.restarts
        m.last_exit_code = p.last_exit if p.last_exit is not None else 0
        now = self.clock.monotonic()
        m.uptime_s = now - p.started_at if p.state == RUNNING else 0.0
        m.next_start_in_s = max(0.0, p.next_start - now) if p.state == BACKOFF else 0.0
        m.message = p.message
        try:
            self.bus.publish(channels.channel("PROCESS_STATUS"), m)
        except OSError as e:
            log.debug("status publish failed: %s", e)

    def publish_all(self):
        for p in self.procs:
            self.publish(p)

    def summary(self) -> list[dict]:
        return [{"name": p.spec.name, "state": STATE_NAMES[p.state], "pid": p.pid,
                 "restarts": p.restarts, "last_exit": p.last_exit, "message": p.message}
                for p in self.procs]
