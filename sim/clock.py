"""``python -m sim.clock``: the master of simulated time (lock-step with back-pressure).

Publishes ``sim_clock_t`` on ``SIM_CLOCK`` (on the clock's own bus beside ``--lcm-url``:
``$MROBOT_CLOCK_URL``, else the same udpm group on port + 1000; the acks on port + 2000);
every process started with
``MROBOT_TIME_SOURCE=bus`` (or ``--time-source bus``) follows it through a
:class:`mrobot_common.busclock.BusClock` and acknowledges on ``SIM_CLOCK_ACK`` the time
its loop has processed up to. Rules:

* time never runs faster than ``--scale`` simulated seconds per wall second; held back
  by that limit it goes, once the limit allows, to where the participants let it (the
  rules below: the steps it takes on a busy machine), not in steps short of there, which
  would run no timer and wake every participant; with no participant, in steps of
  ``--step``;
* it stops at each participant's next deadline (its earliest timer, which every ack
  carries; plus ``--slack``) until that participant has acknowledged it, so timers run at
  their deadlines (at most ``--slack`` late, 10 ms by default);
* it never runs more than ``--lookahead`` past the smallest acknowledgement of the live
  participants (a loop busy with input): a slow or starved process holds everyone; one
  that joins with an ack behind the present (it read a time already gone) counts from
  the present (the time before it joined is not lag behind it);
* with ``--participants N`` time stays at 0 until N participants have acknowledged;
* a participant is dropped when its process is gone (pid not running, or a zombie),
  when it says it leaves, or when it has been silent ``--silence`` wall seconds; an ack
  from it later makes it a participant again;
* while time is held the last time is repeated every 50 ms of wall time, so newcomers
  and lost datagrams catch up.

Prints one JSON line with its channel and settings, then ``ready``; on SIGINT/SIGTERM a
JSON summary (simulated and wall seconds, the largest lag it allowed, who was dropped)
on stdout (and to ``--summary``), and exits 0.
"""
from __future__ import annotations

import argparse
import json
import logging
import math
import os
import sys
import time
from pathlib import Path

from mrobot_common import channels, cliargs, clockwire
from mrobot_common.daemon import (EXIT_CODES_HELP, Clock, ConfigError, Loop, run_main,
                                  setup_logging)
from mrobot_common.busclock import clock_urls
from mrobot_common.lcmbus import add_lcm_args, open_lcm, resolve_url, with_recv_buf
from mrobot_common.udpm import ChannelReader

log = logging.getLogger("sim.clock")

HEARTBEAT_S = 0.05
ENV_SLACK = "MROBOT_CLOCK_SLACK"
#: How late a timer may run by default: deadlines within 10 ms of each other are one step
#: (a 10-robot team: 4x less CPU per simulated second than stopping at every deadline),
#: and no daemon's period is shorter than 20 ms.
DEFAULT_SLACK_S = 0.01
PID_CHECK_S = 0.1
NO_NAME_PART = clockwire.ack_name_part("")


def _env_slack() -> float:
    text = os.environ.get(ENV_SLACK, "")
    if text == "":
        return DEFAULT_SLACK_S
    try:
        return cliargs.float_range(0.0, 10.0)(text)
    except Exception as e:                      # argparse's type errors name no option here
        raise SystemExit(f"sim.clock: ${ENV_SLACK}: {e}") from None


def pid_alive(pid: int) -> bool:
    """The process exists and is not a zombie (a SIGKILLed child nobody has reaped)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] != "Z"
    except (OSError, IndexError):
        return True


class Participant:
    def __init__(self, key, name, pid, sim_us, wall):
        self.key, self.name, self.pid = key, name, pid
        self.sim_us, self.last_wall = sim_us, wall
        self.next_us = -1
        self.acked_us = -1               # the time of its newest ack as sent (sim_us: at least the join time)
        self.acks = 0
        self.label_part = clockwire.ack_name_part(self.label())   # as sim_clock_t's slowest

    def label(self) -> str:
        return f"{self.name}[{self.pid}]"


class ClockMaster:
    """The clock's state and rules, driven by :meth:`on_ack` and :meth:`tick`."""

    def __init__(self, lc, *, scale: float, step_s: float = 0.01, lookahead_s: float = 0.05,
                 slack_s: float = 0.0, anchor: float | None = None, silence_s: float = 10.0,
                 participants: int = 0, wall=time.monotonic, alive=pid_alive,
                 start_s: float = 0.0):
        """``lc`` publishes the time; acks go to :meth:`on_ack` (wired by the caller)."""
        if not step_s <= lookahead_s:
            raise ValueError(f"--step {step_s:g} must not exceed --lookahead {lookahead_s:g}")
        self.lc, self.scale, self.wall, self.alive = lc, scale, wall, alive
        self.step_us, self.lookahead_us = int(round(step_s * 1e6)), int(round(lookahead_s * 1e6))
        self.slack_us = int(round(slack_s * 1e6))
        self.scale_milli = int(round(scale * 1000))
        self.anchor_us = int(round((time.time() if anchor is None else anchor) * 1e6))
        self.silence_s, self.needed = silence_s, participants
        self.channel = channels.channel("SIM_CLOCK")
        self.sim_us = int(round(start_s * 1e6))
        self.seq = 0
        self.parts: dict[tuple, Participant] = {}
        self.started = participants == 0
        self.t_wall0 = wall()
        self._base = (self.t_wall0, self.sim_us)   # (wall, sim_us) the rate limit counts from
        self._last_pub = -math.inf
        self._last_pid_check = -math.inf
        self.max_lag_us = 0
        self.held_by_acks = 0
        self.dropped: list[dict] = []
        self.ack_errors = 0

    # -- acknowledgements -----------------------------------------------------
    def on_ack(self, channel, data) -> None:
        try:
            m = clockwire.decode_ack(data)
        except Exception:
            self.ack_errors += 1
            return
        key = (m.pid, m.instance)
        p = self.parts.get(key)
        if m.leaving:
            if p is not None:
                self._drop(p, "left")
            return
        now = self.wall()
        if p is None:
            # one that joins behind the present (its first ack read a time already gone) is
            # taken at the present: time cannot go back for it, and the time before it
            # joined is not lag behind it (``max_lag_s``); its deadline still holds time
            p = self.parts[key] = Participant(key, m.name, m.pid, max(m.sim_us, self.sim_us), now)
            log.info("participant %s joined at %.3f s", p.label(), m.sim_us / 1e6)
            if not self.started and len(self.parts) >= self.needed:
                self.started = True
                self._base = (now, self.sim_us)
        if m.sim_us >= p.acked_us:                 # not an older ack arriving late
            p.acked_us, p.next_us = m.sim_us, m.next_us
            p.sim_us = max(p.sim_us, m.sim_us)
        p.last_wall = now
        p.acks += 1

    def _drop(self, p: Participant, why: str) -> None:
        self.parts.pop(p.key, None)
        self.dropped.append({"name": p.label(), "why": why, "at_s": round(self.sim_us / 1e6, 3)})
        log.info("participant %s dropped at %.3f s: %s", p.label(), self.sim_us / 1e6, why)

    def _check_participants(self, now: float) -> None:
        """Every :data:`PID_CHECK_S`: drop the participants whose process is gone or that
        have been silent ``silence_s``."""
        if now - self._last_pid_check < PID_CHECK_S:
            return
        self._last_pid_check = now
        for p in list(self.parts.values()):
            if not self.alive(p.pid):
                self._drop(p, "process gone")
            elif now - p.last_wall > self.silence_s:
                self._drop(p, f"silent {now - p.last_wall:.1f} s")

    def slowest(self) -> Participant | None:
        """The participant furthest behind (the first of equals), or None."""
        slow = None
        for p in self.parts.values():
            if slow is None or p.sim_us < slow.sim_us:
                slow = p
        return slow

    # -- advancing -------------------------------------------------------------
    def bound_us(self) -> float:
        """How far the participants let time go: the smallest over them of their
        acknowledged time plus the lookahead and their next deadline plus the slack; the
        time now for one whose deadline has come (its timer runs at this time: a step
        into the slack before its ack would only wake every participant again, as
        deadlines a float rounding apart, 2100000 and 2100001 us, did). One loop without
        a call per participant: the master runs it on every round (a few per step)."""
        look, slack, now = self.lookahead_us, self.slack_us, self.sim_us
        best = math.inf
        for p in self.parts.values():
            b = p.sim_us + look
            nxt = p.next_us
            if nxt >= 0:
                if nxt <= now:
                    b = now
                elif nxt + slack < b:
                    b = nxt + slack
            if b < best:
                best = b
        return best

    def _rate_us(self, now: float) -> float:
        """The furthest time the rate limit allows at wall time ``now``."""
        w0, s0 = self._base
        return s0 + self.scale * (now - w0) * 1e6

    def target_us(self, now: float, bound: float) -> int:
        """Where time may go now: to ``bound`` (:meth:`bound_us`: a participant's deadline
        plus the slack, or the lookahead past the slowest) once the rate limit allows it,
        and not before (a step short of it runs no timer and wakes every participant);
        with no participant, whole steps as the rate limit allows."""
        if not self.started:
            return self.sim_us
        rate = self._rate_us(now)
        if bound <= rate:
            return max(self.sim_us, int(bound))
        if math.isfinite(bound):
            return self.sim_us
        steps = int((rate - self.sim_us) // self.step_us)
        return self.sim_us + max(0, steps) * self.step_us

    def tick(self) -> float:
        """Advance if the rules allow; returns the wall seconds until the next useful tick."""
        now = self.wall()
        self._check_participants(now)
        bound = self.bound_us()
        target = self.target_us(now, bound)
        if target > self.sim_us:
            self.sim_us = target
            self._base = (now, target)
            self._publish(now)
        elif now - self._last_pub >= HEARTBEAT_S:
            self._publish(now)
        if self.started:
            if bound <= self.sim_us:
                self.held_by_acks += 1
                return HEARTBEAT_S                   # an ack wakes the loop before then
            if math.isfinite(bound):                 # until the rate limit reaches it
                return min(HEARTBEAT_S, max(0.0, (bound - self._rate_us(now)) / 1e6 / self.scale))
            return min(HEARTBEAT_S, self.step_us / 1e6 / self.scale)
        return HEARTBEAT_S

    def _publish(self, now: float) -> None:
        self.seq += 1
        slow = self.slowest()
        if slow is not None:
            self.max_lag_us = max(self.max_lag_us, self.sim_us - slow.sim_us)
            slow_us, slow_part = slow.sim_us, slow.label_part
        else:
            slow_us, slow_part = -1, NO_NAME_PART
        data = clockwire.encode_clock(self.anchor_us + self.sim_us, self.seq, self.sim_us,
                                      self.scale_milli, self.lookahead_us, len(self.parts),
                                      slow_us, slow_part)
        try:
            self.lc.publish(self.channel, data)
        except OSError as e:                         # a refused datagram: the heartbeat repeats it
            log.warning("publish refused: %s", e)
        self._last_pub = now

    def summary(self) -> dict:
        wall = self.wall() - self.t_wall0
        return {"sim_s": round(self.sim_us / 1e6, 3), "wall_s": round(wall, 3),
                "ratio": round(self.sim_us / 1e6 / wall, 2) if wall > 0 else None,
                "published": self.seq, "max_lag_s": round(self.max_lag_us / 1e6, 4),
                "lookahead_s": self.lookahead_us / 1e6, "slack_s": self.slack_us / 1e6,
                "held_by_acks": self.held_by_acks,
                "participants": sorted(p.label() for p in self.parts.values()),
                "dropped": self.dropped, "ack_errors": self.ack_errors}


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python -m sim.clock",
        description="Master of simulated time: publishes SIM_CLOCK, lock-step with the "
                    "acknowledgements of every bus-clock process (MROBOT_TIME_SOURCE=bus).",
        epilog=EXIT_CODES_HELP)
    p.add_argument("--scale", type=cliargs.float_range(0.0, 1e6, lo_open=True), default=10.0,
                   metavar="K", help="at most K simulated seconds per wall second (default "
                                     "%(default)s); less when a participant is slower")
    p.add_argument("--step", type=cliargs.float_range(0.0, 1.0, lo_open=True), default=0.01,
                   metavar="S", help="simulated seconds per published step while no participant sets "
                        "the steps (default %(default)s)")
    p.add_argument("--lookahead", type=cliargs.float_range(0.0, 10.0, lo_open=True),
                   default=0.05, metavar="S",
                   help="how far time may run past the slowest participant (default %(default)s)")
    p.add_argument("--slack", type=cliargs.float_range(0.0, 10.0),
                   default=_env_slack(), metavar="S",
                   help=f"how late a participant's timer may run (default ${ENV_SLACK} or "
                        f"{DEFAULT_SLACK_S:g}; 0: time stops at every deadline until it has "
                        "run; more: deadlines close together are one step, fewer round trips)")
    p.add_argument("--participants", type=cliargs.nonneg_int, default=0, metavar="N",
                   help="hold time at its start until N participants have acknowledged "
                        "(default 0)")
    p.add_argument("--start", type=cliargs.float_range(0.0, 1e7), default=0.0, metavar="S",
                   help="simulated seconds time starts from (default 0; the time anchor stays "
                        "simulated time 0): runs late in a long scenario without its start")
    p.add_argument("--silence", type=cliargs.float_range(0.0, 3600.0, lo_open=True),
                   default=10.0, metavar="S",
                   help="drop a participant silent this many wall seconds (default %(default)s)")
    p.add_argument("--summary", type=Path, default=None, metavar="JSON",
                   help="also write the summary printed on exit to this file")
    p.add_argument("--time-anchor", type=cliargs.nonneg_float, default=None, metavar="T",
                   help="epoch seconds at simulated time 0 (default: now)")
    add_lcm_args(p)
    p.add_argument("-v", "--verbose", action="count", default=0)
    return p


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    setup_logging(args.verbose, "sim.clock")

    def body():
        if args.step > args.lookahead:
            raise ConfigError(f"--step {args.step:g} must not exceed --lookahead {args.lookahead:g}")
        clock_at, ack_at = clock_urls(resolve_url(args.lcm_url))
        lc = open_lcm(clock_at)
        master = ClockMaster(lc, scale=args.scale, step_s=args.step, lookahead_s=args.lookahead,
                             slack_s=args.slack, anchor=args.time_anchor, silence_s=args.silence,
                             participants=args.participants, start_s=args.start)
        acks = ChannelReader(with_recv_buf(ack_at, args.lcm_recv_buf),
                             channels.channel("SIM_CLOCK_ACK"), master.on_ack,
                             lc=lc if ack_at == clock_at else None)
        loop = Loop(Clock())
        loop.add_reader(acks.fileno(), acks.handle_pending)
        print(json.dumps({"channel": master.channel, "url": clock_at, "ack_url": ack_at,
                          "scale": args.scale, "step_s": args.step,
                          "lookahead_s": args.lookahead, "anchor_us": master.anchor_us}), flush=True)
        print("ready", flush=True)
        loop.install_signal_handlers()
        try:
            wait = 0.0
            while not loop.stopping:
                loop.run_once(max_wait=wait)
                wait = master.tick()
        finally:
            loop.close()
            acks.close()
        summary = json.dumps(master.summary())
        if args.summary:
            args.summary.write_text(summary + "\n")
        print(summary, flush=True)
        return 0

    return run_main(body)


if __name__ == "__main__":
    sys.exit(main())
