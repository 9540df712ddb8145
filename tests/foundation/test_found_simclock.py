"""The simulated clock: ``python -m sim.clock`` and the processes that follow it
(``MROBOT_TIME_SOURCE=bus``), over a real udpm bus inside ``sim.isolate``. Peers are real
processes (``clock_peer.py``: a heartbeat that stalls, a watchdog on it)."""
from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import lcm
import pytest

import lcmtypes
from mrobot_common.busclock import MONO_BASE, clock_urls
from mrobot_common.daemon import Loop
from mrobot_common.subproc import die_with_parent

PEER = Path(__file__).with_name("clock_peer.py")
LOOKAHEAD = 0.05
STEP = 0.01
# What a peer may see beyond the lookahead: its second clock's receiver thread reads the
# time a few steps late while the loop thread spins, and a heartbeat still in flight in
# LCM's receive path when the watchdog acknowledges is handled a step or so later
# (messages between participants are not counted). Measured at most 0.08 s / 0.1 s here;
# a scaled clock is off by seconds.
SLOP = 0.15


class Peer:
    def __init__(self, env, *args):
        self.proc = subprocess.Popen([sys.executable, str(PEER), *map(str, args)], env=env,
                                     stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                                     preexec_fn=die_with_parent)
        line = self.proc.stdout.readline()
        assert line.strip() == "ready", line + self.proc.stderr.read()

    def stop(self) -> dict:
        self.proc.send_signal(signal.SIGINT)
        out, err = self.proc.communicate(timeout=20)
        assert self.proc.returncode == 0, err
        return json.loads(out.strip().splitlines()[-1])


class Observer:
    """Listens to SIM_CLOCK and SIM_CLOCK_ACK (nothing of the clock code): the published
    time, how many participants the master counts, who acknowledged."""

    def __init__(self, url):
        clock_at, ack_at = clock_urls(url)
        self.lc, self.ack_lc = lcm.LCM(clock_at), lcm.LCM(ack_at)
        self.acks: dict[int, int] = {}
        self.ack_times: dict[int, list] = {}
        self.names: dict[int, str] = {}
        self.sim_us = 0
        self.times: set[int] = set()
        self.participants = []
        self._stop = False
        self.lc.subscribe("SIM_CLOCK", self._clock)
        self.ack_lc.subscribe("SIM_CLOCK_ACK", self._ack)
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _run(self):
        import select
        while not self._stop:
            ready, _, _ = select.select([self.lc.fileno(), self.ack_lc.fileno()], [], [], 0.05)
            for lc in (self.ack_lc, self.lc):
                if lc.fileno() in ready:
                    while lc.handle_timeout(0) > 0:
                        pass

    def _clock(self, ch, data):
        m = lcmtypes.sim_clock_t.decode(data)
        self.sim_us = m.sim_us
        self.times.add(m.sim_us)
        self.participants.append(m.participants)

    def _ack(self, ch, data):
        m = lcmtypes.sim_clock_ack_t.decode(data)
        if m.leaving:
            self.acks.pop(m.pid, None)
            return
        self.acks[m.pid] = max(self.acks.get(m.pid, 0), m.sim_us)
        self.ack_times.setdefault(m.pid, []).append(m.sim_us)
        self.names[m.pid] = m.name

    def close(self):
        self._stop = True
        self.thread.join(2)


def _wait_wall(cond, timeout_s=20.0):
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if cond():
            return True
        time.sleep(0.01)
    return False


def test_a_loop_on_the_bus_clock_follows_the_master(sim_clock, udpm_url):
    obs = Observer(udpm_url)
    master = sim_clock("--scale", 50, "--step", STEP, "--lookahead", LOOKAHEAD, "--participants", 1,
                       "--slack", 0)
    clock = master.clock
    loop = Loop(clock)          # time is held until it acknowledges: the first tick is on time too
    seen = []
    loop.call_every(0.1, lambda: seen.append(clock.monotonic()))
    t0 = clock.monotonic()
    loop.run(until=lambda: clock.monotonic() >= t0 + 2.0, max_wait=0.5)
    assert _participants_now(obs) == 1
    loop.close()
    assert _wait_wall(lambda: _participants_now(obs) == 0, 5.0), "Loop.close did not leave"
    obs.close()
    assert 19 <= len(seen) <= 21, seen
    gaps = [b - a for a, b in zip(seen, seen[1:])]
    assert all(abs(g - 0.1) < 2e-6 for g in gaps), gaps     # each timer at its deadline
    assert abs(clock.time() - (master.info["anchor_us"] / 1e6 + clock.monotonic() - MONO_BASE)) < 1e-6
    summary = master.stop()
    assert summary["sim_s"] >= 2.0
    assert [d["why"] for d in summary["dropped"]] == ["left"], summary     # Loop.close says so


def test_a_timer_a_float_step_above_a_microsecond_runs_and_time_goes_on(sim_clock, udpm_url):
    """A timer at the next float above a whole simulated microsecond: its deadline rounds
    up to that microsecond, the present once time is there. The master must not take it
    for a deadline that has come while the loop waits for a time after it (time stood
    still there for good)."""
    start = 2201.0                  # late in a scan: a float step is 4.5e-13 s there
    master = sim_clock("--scale", 50, "--step", STEP, "--lookahead", LOOKAHEAD,
                       "--participants", 1, "--slack", 0, "--start", start)
    clock = master.clock
    loop = Loop(clock)
    # the first 10 ms step 0.3 s on where the next float rounds up to that microsecond
    us = next(u for u in range(int((start + 0.3) * 1e6), int((start + 5) * 1e6), 10_000)
              if math.ceil((math.nextafter(MONO_BASE + u / 1e6, math.inf) - MONO_BASE) * 1e6) == u)
    due = math.nextafter(MONO_BASE + us / 1e6, math.inf)
    fired = []
    loop.call_at(due, lambda: fired.append(clock.monotonic()))
    guard = threading.Timer(20.0, loop.stop, args=("time stood still",))   # wall seconds
    guard.start()
    loop.run(until=lambda: bool(fired) and clock.monotonic() >= due + 0.2, max_wait=0.5)
    guard.cancel()
    loop.close()
    master.stop()
    assert fired and fired[0] >= due and fired[0] - due < 1e-5, (due, fired, clock.monotonic())
    assert clock.monotonic() >= due + 0.2, (due, clock.monotonic())


def test_the_master_holds_time_for_a_participant_that_burns_the_cpu(sim_clock, udpm_url):
    """A participant spinning 200 ms of wall time every 0.5 s simulated; at x50 a scaled
    clock would run 10 s meanwhile. The bus clock lets no more than the lookahead pass."""
    master = sim_clock("--scale", 50, "--step", STEP, "--lookahead", LOOKAHEAD, "--participants", 2)
    obs = Observer(udpm_url)
    beat = Peer(master.env, "beat", "--period", 0.1, "--stall-every", 5, "--stall", 0.2, "--burn")
    watch = Peer(master.env, "watch", "--timeout", 0.5)
    try:
        t_wall = time.monotonic()
        clock = master.clock
        assert not clock.wait_until(MONO_BASE + 4.0)
        wall = time.monotonic() - t_wall
    finally:
        obs.close()                                 # measured while both take part
        w, b = watch.stop(), beat.stop()
        summary = master.stop()
    assert b["stalls"] >= 7
    assert b["max_stall_sim_s"] <= LOOKAHEAD + SLOP, b             # x50 would be 10 s
    assert wall >= 0.2 * (b["stalls"] - 1)         # the master waited for it (the last stall
    #                                                may still run when time reaches 4 s)
    assert w["trips"] == 0 and w["max_gap_s"] <= 0.1 + LOOKAHEAD + SLOP, w
    assert set(obs.names.values()) == {"peer-beat", "peer-watch"}
    assert summary["max_lag_s"] <= LOOKAHEAD + 1e-9 and summary["held_by_acks"] > 0


def test_a_participant_acknowledges_only_what_lets_time_go_on(sim_clock, udpm_url):
    """A 50 Hz peer makes a step every 20 ms; a peer whose timer is 1 s away need not
    answer each: it acknowledges when the 0.2 s lookahead left is within two steps, and at
    its deadline, and time runs as far (an ack for every step would be one per step, as
    the fast peer sends)."""
    master = sim_clock("--scale", 50, "--step", STEP, "--lookahead", 0.2, "--participants", 2,
                       "--slack", 0)
    obs = Observer(udpm_url)
    fast = Peer(master.env, "beat", "--period", 0.02)
    slow = Peer(master.env, "beat", "--period", 1.0, "--channel", "TEST_BEAT_SLOW")
    try:
        assert not master.clock.wait_until(MONO_BASE + 4.0)
    finally:
        obs.close()
        f, sl = fast.stop(), slow.stop()
        summary = master.stop()
    assert f["beats"] >= 190 and sl["beats"] >= 3, (f, sl)

    def in_span(times):                 # from 1 s on: not the repeated time 0 of the start
        return sum(1_000_000 <= t <= 4_000_000 for t in times)
    steps = in_span(obs.times)
    slow_acks, fast_acks = (in_span(obs.ack_times[p.proc.pid]) for p in (slow, fast))
    assert steps >= 140 and slow_acks <= 0.4 * steps < fast_acks, (slow_acks, fast_acks, steps)
    assert summary["max_lag_s"] <= 0.2 + 1e-9


def _beat_and_watch(env, stop_when):
    """``stop_when(beat, watch)`` returns when the peers have run long enough."""
    beat = Peer(env, "beat", "--period", 0.1, "--stall-every", 10, "--stall", 0.3)
    watch = Peer(env, "watch", "--timeout", 0.5)
    try:
        stop_when(beat, watch)
    finally:
        w, b = watch.stop(), beat.stop()            # the watchdog first: no beat after the last
    return b, w


def test_a_stalled_heartbeat_trips_the_watchdog_on_a_scaled_clock(py_env):
    """The same peers on ScaledClock x10: the 0.3 s wall stall is 3 s simulated, and the
    0.5 s watchdog trips (this is what the bus clock prevents)."""
    env = dict(py_env, MROBOT_TIME_SCALE="10", MROBOT_TIME_ANCHOR=repr(time.time()))
    env.pop("MROBOT_TIME_SOURCE", None)
    # until the beat's first stall is over and the watch's first trip (20 s at most each)
    b, w = _beat_and_watch(env, lambda beat, watch: (_first_line(beat, 20.0),
                                                     _first_line(watch, 20.0)))
    assert b["stalls"] >= 1 and w["trips"] >= 1, (b, w)


def _first_line(peer, timeout_s: float) -> str:
    """The next line the peer prints (a beat: ``stall``, a watch: ``trip``), waited for at
    most ``timeout_s`` wall seconds ('' if none: its figures then tell)."""
    got = []
    t = threading.Thread(target=lambda: got.append(peer.proc.stdout.readline()), daemon=True)
    t.start()
    t.join(timeout_s)
    return got[0] if got else ""


def test_a_stalled_heartbeat_does_not_trip_the_watchdog_on_the_bus_clock(sim_clock):
    master = sim_clock("--scale", 10, "--step", STEP, "--lookahead", LOOKAHEAD, "--participants", 2)
    b, w = _beat_and_watch(master.env,
                           lambda beat, watch: master.clock.wait_until(MONO_BASE + 3.0))
    master.stop()
    assert b["stalls"] >= 2 and w["beats"] >= 25, (b, w)
    assert w["trips"] == 0 and w["max_gap_s"] <= 0.1 + LOOKAHEAD + SLOP, w


def _participants_now(obs):
    return obs.participants[-1] if obs.participants else None


def test_a_killed_participant_is_dropped_and_time_goes_on(sim_clock, udpm_url):
    master = sim_clock("--scale", 20, "--step", STEP, "--lookahead", LOOKAHEAD)
    obs = Observer(udpm_url)
    beat = Peer(master.env, "beat", "--period", 0.1)
    try:
        assert _wait_wall(lambda: _participants_now(obs) == 1)
        beat.proc.kill()
        beat.proc.wait()
        t_kill = obs.sim_us
        assert _wait_wall(lambda: _participants_now(obs) == 0, 5.0), "not dropped"
        assert _wait_wall(lambda: obs.sim_us > t_kill + 1_000_000, 5.0), "time stopped"
    finally:
        obs.close()
        summary = master.stop()
    assert [d["why"] for d in summary["dropped"]] == ["process gone"], summary


def test_a_silent_participant_holds_time_until_dropped_then_rejoins(sim_clock, udpm_url):
    master = sim_clock("--scale", 20, "--step", STEP, "--lookahead", LOOKAHEAD, "--silence", 1.0)
    obs = Observer(udpm_url)
    beat = Peer(master.env, "beat", "--period", 0.1)
    try:
        assert _wait_wall(lambda: _participants_now(obs) == 1)
        os.kill(beat.proc.pid, signal.SIGSTOP)
        time.sleep(0.3)
        held = obs.sim_us
        time.sleep(0.4)                                            # still within --silence
        assert obs.sim_us - held <= (LOOKAHEAD + STEP) * 1e6
        assert _wait_wall(lambda: _participants_now(obs) == 0, 5.0), "not dropped"
        assert _wait_wall(lambda: obs.sim_us > held + 1_000_000, 5.0), "time stopped"
        os.kill(beat.proc.pid, signal.SIGCONT)
        assert _wait_wall(lambda: _participants_now(obs) == 1, 5.0), "did not rejoin"
        back = obs.sim_us
        assert _wait_wall(lambda: obs.sim_us > back + 1_000_000, 10.0)
        b = beat.stop()
    finally:
        obs.close()
        summary = master.stop()
    assert summary["dropped"][0]["why"].startswith("silent"), summary
    assert b["beats"] >= 10         # a participant again: no simulated second without its 10 beats


def test_time_is_held_until_the_participants_have_joined(sim_clock, udpm_url):
    master = sim_clock("--scale", 50, "--participants", 1)
    obs = Observer(udpm_url)
    try:
        assert _wait_wall(lambda: len(obs.participants) >= 3)      # heartbeats at time 0
        time.sleep(0.2)
        assert obs.sim_us == 0
        beat = Peer(master.env, "beat")
        assert _wait_wall(lambda: obs.sim_us > 500_000, 5.0)
        beat.stop()
    finally:
        obs.close()
        master.stop()


def test_cli_refuses_a_step_longer_than_the_lookahead(py_env):
    res = subprocess.run([sys.executable, "-m", "sim.clock", "--step", "0.1", "--lookahead", "0.05"],
                         env=py_env, capture_output=True, text=True, timeout=30)
    assert res.returncode == 2 and "--step 0.1 must not exceed --lookahead 0.05" in res.stderr


def test_a_bus_clock_without_a_master_names_what_is_missing(py_env):
    env = dict(py_env, MROBOT_TIME_SOURCE="bus")
    code = ("import argparse, sys; from mrobot_common.simtime import clock_from_args;"
            "from mrobot_common.busclock import BusClock;"
            "from mrobot_common.daemon import LinkError\n"
            "try:\n BusClock(None, 'x', wait_s=0.5)\n"
            "except LinkError as e:\n print(e); sys.exit(1)")
    res = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                         timeout=30)
    assert res.returncode == 1 and "no simulated time on SIM_CLOCK" in res.stdout, res


@pytest.mark.parametrize("bad", ["sun", ""])
def test_time_source_from_the_environment_is_checked(bad):
    from mrobot_common.daemon import ConfigError
    from mrobot_common.simtime import time_source
    args = type("A", (), {"time_source": None})()
    if bad:
        with pytest.raises(ConfigError, match="MROBOT_TIME_SOURCE"):
            time_source(args, {"MROBOT_TIME_SOURCE": bad})
    else:
        assert time_source(args, {}) == "wall"
