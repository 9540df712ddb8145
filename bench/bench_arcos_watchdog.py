"""Command watchdog, in wall time: host silent -> robot at rest.

arcosd (in process) drives the firmware simulator (``python -m sim.arcos``, a
subprocess, TCP) at 0.2 m/s, then the commander goes silent. Measured from the
last accepted command: when the watchdog's ESTOP left, and when the simulator's
ground truth (50 Hz, LCM udpm of $LCM_DEFAULT_URL) shows the robot below 1 cm/s.

Baseline measured in the same run: the same daemon and simulator in lock step on
one simulated clock (no scheduling, no transport delay). Goal: at rest within
0.6 s of wall time (plus one 50 Hz ground-truth period).

Usage: python -m bench.bench_arcos_watchdog [--quick]
"""
from __future__ import annotations

import argparse
import json
import os
import random
import subprocess
import sys
import time

import lcm

import lcmtypes
from mrobot_common.daemon import FakeClock, Loop
from mrobot_common.lcmbus import Bus
from mrobot_common.subproc import die_with_parent
from onboard.arcosd import ArcosDaemon, Settings

MC = lcmtypes.motion_cmd_t
GOAL_S = 0.6 + 0.02


def _command(lc, seq, clock_time, **fields):
    m = MC()
    m.seq, m.utime, m.robot_id, m.mode = seq, int(clock_time * 1e6), 1, MC.MODE_VELOCITY
    for k, v in fields.items():
        setattr(m, k, v)
    lc.publish("R1_MOTION_CMD", m.encode())


def lockstep_once() -> float:
    """At-rest time after the last command, in simulated time."""
    from sim.arcos import Simulator, build_config
    clock = FakeClock()
    sim = Simulator(build_config(n_robots=1, tcp_base=None, truth_errors=False,
                                 defaults={"startup_delay_s": 0.0}), clock=clock)
    ep = sim.start()[0]
    lc = lcm.LCM("memq://")
    d = ArcosDaemon(Bus(lc, clock.monotonic, clock.utime), 1, ep["pty"], clock=clock,
                    loop=Loop(clock), settings=Settings(cycle_s=0.05, cmd_watchdog_s=0.5))
    d.start()

    def step():
        clock.advance(0.01)
        for _ in range(3):
            sim.poll(0.0)
            sim.tick()
            d.loop.run_once(0)
    try:
        while not (d.link and d.link.up and d.odo.updates > 2):
            step()
        for k in range(15):
            _command(lc, k + 1, clock.time(), v_mps=0.2)
            for _ in range(10):
                step()
        t_silent = d.motion.cmd_received_at
        while abs(sim.truth(0)["v_mps"]) >= 0.01:
            step()
        return clock.monotonic() - t_silent
    finally:
        d.shutdown()
        d.loop.close()
        sim.close()


def wall_once(url_gt: str) -> tuple[float, float]:
    env = dict(os.environ)
    proc = subprocess.Popen([sys.executable, "-m", "sim.arcos", "--robots", "1", "--tcp-port", "0",
                             "--no-pty", "--ideal", "--startup-delay", "0", "--gt-rate", "50",
                             "--lcm-url", url_gt], stdout=subprocess.PIPE,
                            stderr=subprocess.DEVNULL, text=True, env=env, preexec_fn=die_with_parent)
    try:
        eps = []
        for line in proc.stdout:
            if line.strip() == "ready":
                break
            eps.append(json.loads(line))
        lc = lcm.LCM("memq://")
        d = ArcosDaemon(Bus(lc), 1, eps[0]["url"], settings=Settings(cycle_s=0.05,
                                                                     cmd_watchdog_s=0.5))
        gt = lcm.LCM(url_gt)
        truth = {}
        gt.subscribe("SIM_GROUND_TRUTH", lambda c, data: truth.update(
            t=time.monotonic(), v=lcmtypes.sim_ground_truth_t.decode(data).v_mps[0]))
        d.start()

        def step():
            d.loop.run_once(0.005)
            while gt.handle_timeout(0) > 0:
                pass
        end = time.monotonic() + 15
        while not (d.link and d.link.up and d.odo.updates > 2 and truth) and time.monotonic() < end:
            step()
        t_end, k = time.monotonic() + 1.5, 0
        while time.monotonic() < t_end:
            k += 1
            _command(lc, k, time.time(), v_mps=0.2)
            t_next = time.monotonic() + 0.1
            while time.monotonic() < t_next:
                step()
        t_silent = d.motion.cmd_received_at
        while not (truth["t"] > t_silent + 0.3 and abs(truth["v"]) < 0.01):
            step()
        fired = d.motion.watchdog_at - t_silent
        # the first ground-truth sample below 1 cm/s is what run_until saw last
        at_rest = truth["t"] - t_silent
        d.shutdown()
        d.loop.close()
        return fired, at_rest
    finally:
        proc.terminate()
        proc.wait(5)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m bench.bench_arcos_watchdog", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--quick", action="store_true", help="3 runs instead of 8")
    args = p.parse_args(argv)
    n = 3 if args.quick else 8
    base = os.environ.get("LCM_DEFAULT_URL", "udpm://239.255.76.68:7668?ttl=0")
    port = random.Random(os.getpid()).randint(20000, 60000)
    url_gt = base.split("?")[0].rsplit(":", 1)[0] + f":{port}?ttl=0"
    sim_rest = lockstep_once()
    fired, rest = zip(*(wall_once(url_gt) for _ in range(n)))
    srt = sorted(rest)
    p50, worst = srt[len(srt) // 2], srt[-1]
    print(f"baseline (lock step, simulated time): at rest {sim_rest * 1000:.0f} ms after the "
          f"last command")
    print(f"wall time over {n} runs: watchdog fired {min(fired) * 1000:.0f}-"
          f"{max(fired) * 1000:.0f} ms; at rest p50 {p50 * 1000:.0f} ms, max {worst * 1000:.0f} ms "
          f"(x{worst / sim_rest:.2f} the baseline)")
    ok = worst <= GOAL_S
    print(f"{'PASS' if ok else 'FAIL'}: at rest within {GOAL_S * 1000:.0f} ms "
          "(0.6 s goal + one 50 Hz ground-truth period)")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
