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


def alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    with open(f"/proc/{pid}/stat") as f:          # a zombie awaiting its reaper is gone
        return f.read().split(") ")[-1].split()[0] != "Z"


def orphan_after_kill_9(mode: str) -> tuple[int, bool]:
    p = subprocess.Popen([sys.executable, "-c", PARENT, mode], stdout=subprocess.PIPE, text=True)
    child = int(p.stdout.readline())
    assert alive(child)
    p.send_signal(signal.SIGKILL)
    p.wait()
    end = time.monotonic() + 5.0
    while alive(child) and time.monotonic() < end:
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
