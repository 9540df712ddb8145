"""Child processes that never outlive the process that started them.

``subprocess.Popen(..., preexec_fn=die_with_parent)``: the kernel sends the child SIGTERM
when its parent exits, even when the parent is SIGKILLed or killed by ``timeout`` (Linux
``prctl(PR_SET_PDEATHSIG)``). The launcher, the benchmarks and the simulation stacks start
their processes this way, so a stopped run leaves no simulator or team running behind it.
"""
from __future__ import annotations

import ctypes
import signal

_PR_SET_PDEATHSIG = 1


def die_with_parent() -> None:
    """``preexec_fn`` for Popen (runs in the child between fork and exec)."""
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(_PR_SET_PDEATHSIG, signal.SIGTERM)
    except OSError:
        pass
