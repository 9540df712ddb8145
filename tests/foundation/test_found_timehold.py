"""mrobot_common.timehold: a process that follows the bus clock (no Loop of its own) holds
simulated time while it is busy, as the host's scan does while it plans. Real processes: a
clock master and a 50 Hz heartbeat peer that runs the clock on as fast as it may (x50).
Busy for 1.5 wall seconds without the hold, simulated time runs on meanwhile (the
control); with it, time stands still, and goes on after."""
from __future__ import annotations

import signal
import subprocess
import sys
import time
from pathlib import Path

from mrobot_common.simtime import ScaledClock
from mrobot_common.timehold import TimeHold, holding

PEER = Path(__file__).with_name("clock_peer.py")
BUSY_S = 1.5


def test_time_stands_still_while_a_follower_is_busy_and_goes_on_after(sim_clock):
    master = sim_clock("--scale", 50, "--participants", 1)
    beat = subprocess.Popen([sys.executable, str(PEER), "beat", "--period", "0.02"], env=master.env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    clock = master.clock
    try:
        clock.sleep(0.5)                                    # time runs
        t0 = clock.monotonic()                              # the control: no hold
        time.sleep(BUSY_S)
        ran_on = clock.monotonic() - t0
        t1 = clock.monotonic()
        with holding(clock, "busy-test") as hold:
            time.sleep(BUSY_S)                              # longer than REPEAT_S: repeated acks
            held = clock.monotonic() - t1, hold.held_s
        assert isinstance(hold, TimeHold)
        clock.sleep(1.0)                                    # and time goes on after the hold
        after = clock.monotonic() - t1
    finally:
        beat.send_signal(signal.SIGINT)
        beat.wait(20)
    summary = master.stop()
    assert ran_on > 1.0, ran_on                 # x50 over 1.5 s: up to 75 simulated s
    assert max(held) < 0.2, held
    assert after >= 1.0
    holds = [d for d in summary["dropped"] if d["name"].startswith("busy-test")]
    assert [d["why"] for d in holds] == ["left"], summary["dropped"]


def test_on_a_scaled_clock_holding_does_nothing():
    with holding(ScaledClock(10.0, time.time()), "x") as hold:
        assert hold is None
