"""The launcher on the simulated clock (``--time-source bus``).

* :class:`MasterProc`: the ``python -m sim.clock`` child the launcher starts before any
  other (``--participants`` = the bus-clock children it starts at time 0, plus the
  launcher itself), stopped after all of them; its summary goes to
  ``LOG_DIR/sim_clock_summary.json``.
* :class:`JoinWatch`: after the launcher starts a bus-clock child later on (a start delay,
  a restart after a crash or kill -9), it waits in its own loop callback until that
  child's first acknowledgement. The launcher is a participant, so time stands still
  meanwhile: a process's start-up (the interpreter, imports, opening its links), which
  takes wall seconds, takes no simulated time, and the team never runs on without it
  for longer than the same start takes on the wall clock.
"""
from __future__ import annotations

import json
import logging
import signal
import subprocess
import sys
import time
from pathlib import Path

from mrobot_common import channels
from mrobot_common.busclock import clock_urls
from mrobot_common.daemon import LinkError
from mrobot_common.lcmbus import open_lcm
from mrobot_common.subproc import die_with_parent

log = logging.getLogger("launch")

#: Wall seconds a started child may take to join the clock before time goes on without it.
JOIN_TIMEOUT_S = 30.0


class MasterProc:
    """``python -m sim.clock`` as a child of the launcher."""

    def __init__(self, env: dict, log_dir: Path, scale: float, participants: int):
        self.summary_path = log_dir / "sim_clock_summary.json"
        self.log_path = log_dir / "sim_clock.log"
        argv = [sys.executable, "-m", "sim.clock", "--scale", repr(float(scale)),
                "--participants", str(participants), "--summary", str(self.summary_path)]
        self._logf = open(self.log_path, "ab", buffering=0)
        self.proc = subprocess.Popen(argv, env=env, stdin=subprocess.DEVNULL,
                                     stdout=subprocess.PIPE, stderr=self._logf,
                                     start_new_session=True, preexec_fn=die_with_parent)
        first = self.proc.stdout.readline()
        ready = self.proc.stdout.readline()
        if ready.strip() != b"ready":
            self.stop()
            raise LinkError(f"the clock master (python -m sim.clock) did not start; see "
                            f"{self.log_path}")
        self.info = json.loads(first)

    @property
    def pid(self) -> int:
        return self.proc.pid

    def running(self) -> bool:
        return self.proc.poll() is None

    def stop(self, timeout_s: float = 10.0) -> dict | None:
        """SIGINT, wait for its summary (SIGKILL after ``timeout_s``)."""
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
        try:
            out, _ = self.proc.communicate(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            out, _ = self.proc.communicate()
        self._logf.close()
        lines = (out or b"").decode(errors="replace").strip().splitlines()
        try:
            return json.loads(lines[-1]) if lines else None
        except ValueError:
            return None


class JoinWatch:
    """Waits for the first ``SIM_CLOCK_ACK`` of given pids (see the module docstring).
    Open it before starting the children (it hears only acks sent after it opened)."""

    def __init__(self, lcm_url: str):
        import lcmtypes
        self._types = lcmtypes
        _, ack_at = clock_urls(lcm_url)
        self.lc = open_lcm(ack_at)
        self.seen: set[int] = set()
        self._sub = self.lc.subscribe(channels.channel("SIM_CLOCK_ACK"), self._on_ack)

    def _on_ack(self, channel, data) -> None:
        try:
            self.seen.add(self._types.sim_clock_ack_t.decode(data).pid)
        except Exception:                      # foreign or corrupt: not an ack
            pass

    def wait(self, procs: dict[int, object], timeout_s: float = JOIN_TIMEOUT_S) -> list[int]:
        """Block until every pid in ``procs`` (pid -> Popen) has acknowledged or exited;
        returns the pids that did neither within ``timeout_s`` wall seconds."""
        pending = dict(procs)
        end = time.monotonic() + timeout_s
        while pending and time.monotonic() < end:
            self.lc.handle_timeout(50)
            for pid, popen in list(pending.items()):
                if pid in self.seen or popen.poll() is not None:
                    del pending[pid]
        return sorted(pending)

    def close(self) -> None:
        try:
            self.lc.unsubscribe(self._sub)
        except Exception:
            pass
        self.lc = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
