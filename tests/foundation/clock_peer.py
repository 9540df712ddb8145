"""A participant process for the simulated-clock tests (``python tests/foundation/clock_peer.py``).

Roles, each one Loop on the clock ``clock_from_args`` gives it (``--time-source``,
``--time-scale``/``--time-anchor`` or the environment):

* ``beat``: publishes a heartbeat (its simulated time, 8 bytes) on ``--channel`` every
  ``--period`` simulated seconds; every ``--stall-every``-th beat it then stalls
  ``--stall`` wall seconds (``--burn``: spinning the CPU, else sleeping), as a process the
  machine does not schedule, and records how much simulated time passed meanwhile (read
  from a second clock of its own that no loop holds: its receiver thread follows the master),
  printing ``stall`` after each.
* ``watch``: a watchdog on those heartbeats: counts a trip whenever none came for more
  than ``--timeout`` simulated seconds (printing ``trip`` at each), and records the largest
  gap.

Prints ``ready`` once its loop runs, and on SIGINT one JSON line with its figures.
"""
from __future__ import annotations

import argparse
import json
import struct
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

from mrobot_common.daemon import Loop  # noqa: E402
from mrobot_common.lcmbus import add_lcm_args, open_lcm  # noqa: E402
from mrobot_common.simtime import add_time_args, clock_from_args  # noqa: E402


def build_parser():
    p = argparse.ArgumentParser()
    p.add_argument("role", choices=("beat", "watch"))
    p.add_argument("--channel", default="TEST_BEAT")
    p.add_argument("--period", type=float, default=0.1)
    p.add_argument("--stall-every", type=int, default=0)
    p.add_argument("--stall", type=float, default=0.0)
    p.add_argument("--burn", action="store_true")
    p.add_argument("--timeout", type=float, default=0.5)
    add_lcm_args(p)
    add_time_args(p)
    return p


def stall(seconds: float, burn: bool):
    end = time.monotonic() + seconds
    if not burn:
        time.sleep(seconds)
    while time.monotonic() < end:
        pass


def run_beat(args, lc, clock, loop, out):
    out.update(beats=0, stalls=0, max_stall_sim_s=0.0)
    watch = clock_from_args(args, name="peer-beat-watch")       # a Clock() or a second BusClock

    def beat():
        lc.publish(args.channel, struct.pack(">d", clock.monotonic()))
        out["beats"] += 1
        if args.stall_every and out["beats"] % args.stall_every == 0:
            t0 = watch.monotonic()
            stall(args.stall, args.burn)
            out["stalls"] += 1
            out["max_stall_sim_s"] = max(out["max_stall_sim_s"], watch.monotonic() - t0)
            print("stall", flush=True)

    loop.call_every(args.period, beat)


def run_watch(args, lc, clock, loop, out):
    out.update(beats=0, trips=0, max_gap_s=0.0)
    state = {"last": None, "tripped": False}

    def on_beat(ch, data):
        now = clock.monotonic()
        if state["last"] is not None:
            out["max_gap_s"] = max(out["max_gap_s"], now - state["last"])
        state["last"], state["tripped"] = now, False
        out["beats"] += 1

    def check():
        last = state["last"]
        if last is not None and not state["tripped"] and clock.monotonic() - last > args.timeout:
            out["trips"] += 1
            state["tripped"] = True
            print("trip", flush=True)

    lc.subscribe(args.channel, on_beat)
    loop.add_reader(lc.fileno(), lambda: lc.handle_timeout(0))
    loop.call_every(0.02, check)


def main(argv=None):
    args = build_parser().parse_args(argv)
    lc = open_lcm(args.lcm_url)
    clock = clock_from_args(args, name=f"peer-{args.role}")
    loop = Loop(clock)
    out: dict = {"role": args.role}
    (run_beat if args.role == "beat" else run_watch)(args, lc, clock, loop, out)
    loop.install_signal_handlers()
    loop.call_later(0.0, lambda: print("ready", flush=True))
    t0 = clock.monotonic()
    try:
        loop.run(max_wait=0.05)
    finally:
        loop.close()
    out["sim_s"] = round(clock.monotonic() - t0, 3)
    print(json.dumps(out), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
