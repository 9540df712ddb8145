"""Stopping the processes of :class:`sim.rmmt.procs.Stack` s together (a test's helper).

``Stack.stop_all`` stops a stack's processes one after the other, each with SIGINT and a
wait for it to exit; meanwhile the simulated clock runs on for those still up (at x40,
a 0.3 s shutdown is 12 simulated s of the others' work, for nothing a test looks at).
:func:`stop_together` sends SIGINT to every process of the stacks at once (a stack's own
clock master last: the daemons' shutdowns may wait on its time), waits for them, then
calls each ``stop_all``, which finds them gone and returns their exit codes.
"""
from __future__ import annotations

import os
import signal
import subprocess

CLOCK = "sim_clock"


def _interrupt_and_wait(kids, timeout_s: float) -> None:
    for c in kids:
        os.kill(c.proc.pid, signal.SIGINT)
    for c in kids:
        try:
            c.proc.wait(timeout_s)
        except subprocess.TimeoutExpired:
            pass                                  # stop_all's grace, then SIGKILL


def stop_together(stacks, timeout_s: float = 10.0) -> list[dict]:
    """Every stack's exit codes (``stop_all``'s), the processes stopped at once."""
    _interrupt_and_wait([c for s in stacks for n, c in s.children.items()
                         if n != CLOCK and c.alive()], timeout_s)
    return [s.stop_all() for s in stacks]
