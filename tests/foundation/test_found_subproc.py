"""Processes started by the benchmarks, the launcher and the simulation stacks die with
their parent, even when it is SIGKILLed (a run stopped by `timeout` or kill -9 must not
leave a simulator or a team running)."""
import os
import signal
import subprocess
import sys
import time

import pytest

PARENT = r'''
import subprocess, sys, time
from mrobot_common.subproc import die_with_parent
kw = {"preexec_fn": die_with_parent} if sys.argv[1] == "yes" else {}
c = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"],
                     start_new_session=True, **kw)
print(c.pid, flush=True)
time.sleep(60)
'''


def status(pid: int) -> dict:
    """The fields of /proc/PID/status ({} once the process is gone)."""
    try:
        with open(f"/proc/{pid}/status") as f:
            return dict(line.rstrip("\n").split(":\t", 1) for line in f if ":\t" in line)
    except (FileNotFoundError, ProcessLookupError):
        return {}


def alive(pid: int) -> bool:
    """Running and not about to die: not a zombie awaiting its reaper, and no fatal signal
    (SIGTERM, SIGKILL) pending for it."""
    st = status(pid)
    if not st or st["State"].startswith(("Z", "X")):
        return False
    pending = int(st["SigPnd"], 16) | int(st["ShdPnd"], 16)
    return not pending & ((1 << (signal.SIGTERM - 1)) | (1 << (signal.SIGKILL - 1)))


def orphan_after_kill_9(mode: str) -> tuple[int, bool]:
    p = subprocess.Popen([sys.executable, "-c", PARENT, mode], stdout=subprocess.PIPE, text=True)
    child = int(p.stdout.readline())
    assert alive(child)
    p.send_signal(signal.SIGKILL)
    p.wait()
    # The parent is reaped: the kernel has re-parented the child and sent it the parent-death
    # signal on the way (exit_notify), so the child is dead or has that signal pending now;
    # only its dying may take scheduling time.
    assert int(status(child).get("PPid", 0)) != p.pid
    end = time.monotonic() + 5.0
    while mode == "yes" and alive(child) and time.monotonic() < end:
        time.sleep(0.05)
    return child, alive(child)


@pytest.mark.parametrize("mode", ["yes", "no"])
def test_a_child_dies_with_its_killed_parent(mode):
    child, survived = orphan_after_kill_9(mode)
    try:
        # with die_with_parent the kernel ends it; without, it outlives its parent
        assert survived == (mode == "no")
    finally:
        if survived:
            os.kill(child, signal.SIGKILL)
