"""``python -m host.replay play LOG [--speed X] [--channels REGEX] [--start S] [--end S]
[--lcm-url URL]``: re-publish a log on LCM with its original timing.

Registry-aware: only channels of the registry are re-published (``--include-unknown``
for all), and a message that does not decode as its channel's type is held back and
counted, so a damaged log never puts garbage on the bus. ``--speed`` scales time
(2 = twice as fast; 0 = as fast as possible); ``--start``/``--end`` are seconds after
the log's first record.

Safety: a log holds commands (every type with an ``auth`` block: motion commands,
calibration writes, motor enable, operator commands). Re-published on a network a robot listens to,
they would move it. Unless the URL is in-process (``memq://``) or the process runs in the
isolated network namespace of ``sim.isolate`` (``MROBOT_ISOLATION=netns``, checked), play
refuses such a log (exit 2) and says which channels; leave them out with
``--exclude REGEX`` or pass ``--allow-commands`` to send them anyway.
"""
from __future__ import annotations

import argparse
import os
import re
import time

from mrobot_common import channels, cliargs
from mrobot_common.lcmbus import open_lcm, resolve_url
from host.replay import export, logread
from host.replay.errors import UsageError


MIN_SPEED, MAX_SPEED = 1e-3, 1e6


def is_command_type(cls) -> bool:
    """Commands carry an auth_t block (docs/foundation.md): any new command type too."""
    return any(t.split(".")[-1] == "auth_t" for t in getattr(cls, "__typenames__", ()))


def isolation(url: str) -> tuple[bool, str]:
    """Whether messages on ``url`` cannot reach a robot, and why."""
    if url.startswith("memq://"):
        return True, "in-process memq://"
    if os.environ.get("MROBOT_ISOLATION") == "netns" and url.startswith("udpm://"):
        from mrobot_common import isolation as isolate
        problems = isolate.check_isolated()
        if not problems:
            return True, "isolated network namespace"
        return False, "MROBOT_ISOLATION=netns but the namespace is not isolated: " + problems[0]
    return False, f"{url} is a network a robot may listen to"


def _selection(args, t0):
    rx = re.compile(args.channels) if args.channels else None
    ex = re.compile(args.exclude) if args.exclude else None
    start_us = None if args.start is None else t0 + round(args.start * 1e6)
    end_us = None if args.end is None else t0 + round(args.end * 1e6)

    def keep(name: str) -> bool:
        if rx is not None and not rx.search(name):
            return False
        if ex is not None and ex.search(name):
            return False
        return args.include_unknown or channels.lookup(name) is not None
    return keep, start_us, end_us


def commands_in(path, keep, start_us, end_us) -> list[str]:
    """Command channels the selection would re-publish (a pass without decoding)."""
    found = set()
    names = {}
    for ev in logread.events(path, decode=False, start_us=start_us, end_us=end_us):
        hit = names.get(ev.channel)
        if hit is None:
            entry = channels.lookup(ev.channel)
            hit = names[ev.channel] = bool(keep(ev.channel) and entry is not None
                                           and is_command_type(entry[0].type))
        if hit:
            found.add(ev.channel)
    return sorted(found)


def play(path, lc, keep, start_us, end_us, speed: float, sleep=time.sleep,
         clock=time.monotonic, report=None) -> dict:
    sent: dict[str, int] = {}
    held = skipped = 0
    first = None
    wall0 = clock()
    stats = logread.ReadStats()
    last_report = wall0
    for ev in logread.events(path, stats, start_us=start_us, end_us=end_us):
        if not keep(ev.channel):
            skipped += 1
            continue
        if ev.msg is None and channels.lookup(ev.channel) is not None:
            held += 1
            continue
        if first is None:
            first = ev.utime
        if speed > 0:
            due = wall0 + (ev.utime - first) / 1e6 / speed
            delay = due - clock()
            if delay > 0:
                sleep(delay)
        lc.publish(ev.channel, ev.data)
        sent[ev.channel] = sent.get(ev.channel, 0) + 1
        if report and clock() - last_report > 5.0:
            last_report = clock()
            report(f"play: {sum(sent.values())} messages, log time "
                   f"+{(ev.utime - first) / 1e6:.1f} s")
    return {"sent": sent, "held_undecodable": held, "skipped": skipped}


def register(sub):
    p = sub.add_parser("play", help="re-publish a log on LCM (refuses commands on a network "
                                    "robots may hear)",
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter,
                       epilog="exit codes: 0 played (or interrupted), 1 log unreadable or LCM "
                              "cannot be opened, 2 usage error or refused")
    p.add_argument("log", help="LCM log file")
    p.add_argument("--speed", type=cliargs.float_range(0.0, MAX_SPEED), default=1.0,
                   help=f"time scale, 0 (as fast as possible) or {MIN_SPEED:g}..{MAX_SPEED:g} "
                        f"(default 1)")
    export.add_window_args(p)
    p.add_argument("--exclude", metavar="REGEX", default=None, help="leave out these channels")
    p.add_argument("--include-unknown", action="store_true",
                   help="also re-publish channels the registry does not know")
    p.add_argument("--lcm-url", default=None,
                   help="LCM URL (default: $LCM_DEFAULT_URL, else the team's)")
    p.add_argument("--allow-commands", action="store_true",
                   help="re-publish command channels even where a robot may hear them")
    p.set_defaults(func=run)


def run(args) -> int:
    import sys
    export.time_window(args)
    if 0 < args.speed < MIN_SPEED:
        raise UsageError(f"--speed {args.speed:g}: use 0 (as fast as possible) or at least "
                         f"{MIN_SPEED:g}")
    if args.exclude:
        export.check_regex("--exclude", args.exclude)
    url = resolve_url(args.lcm_url)
    t0 = logread.first_timestamp(args.log) or 0
    keep, start_us, end_us = _selection(args, t0)
    safe, why = isolation(url)
    if not safe and not args.allow_commands:
        cmds = commands_in(args.log, keep, start_us, end_us)
        if cmds:
            shown = ", ".join(cmds[:6]) + (f" and {len(cmds) - 6} more" if len(cmds) > 6 else "")
            raise UsageError(
                f"refusing to play: the log holds commands ({shown}) and {why}; a robot "
                f"there would obey them. Run inside `python -m sim.isolate --`, use "
                f"--lcm-url memq://, leave them out with --exclude, or pass --allow-commands")
    lc = open_lcm(url)
    print(f"play: {args.log} on {url} ({why}), speed {args.speed:g}", file=sys.stderr, flush=True)
    try:
        res = play(args.log, lc, keep, start_us, end_us, args.speed,
                   report=lambda s: print(s, file=sys.stderr, flush=True))
    except KeyboardInterrupt:
        print("play: interrupted", file=sys.stderr)
        return 0
    n = sum(res["sent"].values())
    print(f"played {n} messages on {len(res['sent'])} channel(s); held back "
          f"{res['held_undecodable']} undecodable, skipped {res['skipped']} not selected")
    return 0
