"""sim.clockhold: a test harness holds simulated time while a process it starts on a running
clock gets going, as the launcher does for a restarted child. Real processes: a clock
master, a 50 Hz heartbeat peer that runs the clock on as fast as it may (x50), and a
process that takes 1.5 wall seconds before its loop joins (the start-up of a daemon that
imports and opens its links). Started without the hold, simulated time runs on meanwhile
(the control); started with it, time stands still until the process has joined, and goes
on after."""
from __future__ import annotations

import signal
import subprocess
import sys
import time
from pathlib import Path

from sim.clockhold import held_while_starting

PEER = Path(__file__).with_name("clock_peer.py")
SLOW_START_S = 1.5
LATE_PEER = ("import runpy, sys, time; time.sleep(%r); sys.argv = [%r, 'beat', '--period', '0.1']; "
             "runpy.run_path(%r, run_name='__main__')" % (SLOW_START_S, str(PEER), str(PEER)))


def _start_late(env):
    return subprocess.Popen([sys.executable, "-c", LATE_PEER], env=env, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)


def _stop(*procs):
    for p in procs:
        p.send_signal(signal.SIGINT)
    for p in procs:
        p.wait(20)


def test_time_stands_still_while_a_started_process_joins_and_goes_on_after(sim_clock):
    master = sim_clock("--scale", 50, "--participants", 1)
    beat = subprocess.Popen([sys.executable, str(PEER), "beat", "--period", "0.02"], env=master.env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    clock = master.clock
    procs = [beat]
    try:
        clock.sleep(0.5)                                    # time runs
        t0 = clock.monotonic()                              # the control: no hold
        procs.append(_start_late(master.env))
        time.sleep(SLOW_START_S)
        ran_on = clock.monotonic() - t0
        t1, w1 = clock.monotonic(), time.monotonic()
        proc, held = held_while_starting(master.env, lambda: _start_late(master.env))
        procs.append(proc)
        wall = time.monotonic() - w1
        clock.sleep(1.0)                                    # and time goes on after the hold
        after = clock.monotonic() - t1
    finally:
        _stop(*procs)
    summary = master.stop()
    assert ran_on > 1.0, ran_on                 # x50 over 1.5 s: up to 75 simulated s
    assert wall >= SLOW_START_S and held < 0.2, (wall, held)
    assert after >= 1.0
    holds = [d for d in summary["dropped"] if d["name"].startswith("harness-hold")]
    assert [d["why"] for d in holds] == ["left"], summary["dropped"]
