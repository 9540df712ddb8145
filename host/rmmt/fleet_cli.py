"""``python -m host.rmmt fleet`` (several scanners in one room, :mod:`host.rmmt.fleet`) and
``python -m host.rmmt merge`` (their datasets into one, :mod:`host.rmmt.merge`)."""
from __future__ import annotations

import json
import sys

import lcmtypes
from mrobot_common import auth, channels, cliargs

from mrobot_common.layout import tile_name

from . import fleet_topup as topup
from .executor import SENDER

SCAN_EPILOG = ("Every daemon must run with the same layout. Progress is printed every 10 tiles "
               "per scanner; --json writes the result (the split, each scanner's result, the "
               "dead ones, the tiles reassigned, waits and give-ways, simulated time, the tiles "
               "left unscanned). A run that leaves tiles (a dead scanner's cart stood on them "
               "or next to them) prints the top-up that scans them once the cart is moved "
               "away: the same command with --only-tiles RESULT.json.")


def add_parsers(sub):
    from mrobot_common.lcmbus import add_lcm_args
    from mrobot_common.simtime import add_time_args
    q = sub.add_parser("fleet", help="several scanners in one room, from one host process",
                       description="Split the layout's free tiles among the scanners so they "
                                   "finish together and run one autonomous scan per scanner on "
                                   "one loop, with one reservation table: a cart only enters "
                                   "tiles no other cart holds. A scanner silent for --dead-after "
                                   "s is dead: its tiles go to the others.",
                       epilog=SCAN_EPILOG)
    q.add_argument("layout", metavar="LAYOUT")
    q.add_argument("--robot", type=cliargs.int_range(0, channels.MAX_ROBOT_ID), action="append",
                   required=True, metavar="ID", help="a scanner's robot id (repeat per scanner)")
    q.add_argument("--name", default="", help="scan name (default LAYOUTNAME-auto, with "
                                               "--only-tiles LAYOUTNAME-topup)")
    q.add_argument("--only-tiles", default=None, metavar="RESULT.json|A12,B3",
                   help="a top-up: scan only these tiles (driving through the others without "
                        "acquiring): the tiles an earlier fleet run's result JSON left "
                        "(under_parked, out_of_reach, left_unscanned), a merge's result JSON "
                        "(missing), or tile names as the layout names them")
    q.add_argument("--settle", type=cliargs.float_range(0.0, 30.0), default=3.0, metavar="S",
                   help="the daemons' settle time, for the split's estimate (default %(default)s)")
    q.add_argument("--trigger", type=cliargs.float_range(0.05, 30.0), default=2.0, metavar="S",
                   help="the daemons' trigger time (default %(default)s)")
    q.add_argument("--dead-after", type=cliargs.float_range(1.0, 3600.0), default=30.0, metavar="S",
                   help="a scanner without status this long (simulated s) is dead (default %(default)s)")
    q.add_argument("--give-way-after", type=cliargs.float_range(0.5, 3600.0), default=20.0,
                   metavar="S", help="two scanners waiting for each other this long: one gives "
                                     "way (default %(default)s s)")
    q.add_argument("--sender", default=SENDER, help="auth.sender_id (default %(default)s)")
    q.add_argument("--window", type=cliargs.int_range(1, 8), default=2, metavar="N")
    q.add_argument("--resend", type=cliargs.float_range(0.05, 60.0), default=1.0, metavar="S")
    q.add_argument("--retry-errors", type=cliargs.int_range(0, 100), default=3, metavar="N")
    q.add_argument("--step-timeout", type=cliargs.float_range(1.0, 3600.0), default=300.0, metavar="S")
    q.add_argument("--ready-timeout", type=cliargs.float_range(1.0, 3600.0), default=60.0, metavar="S",
                   help="wait this long for every daemon to be ready (default %(default)s s). "
                        "Every time here is the process clock's: simulated seconds with "
                        "--time-source bus or a --time-scale")
    q.add_argument("--json", default=None, metavar="OUT.json", help="write the result here")
    q.add_argument("-q", "--quiet", action="store_true")
    auth.add_auth_args(q)
    add_time_args(q)
    add_lcm_args(q)
    q.set_defaults(func=cmd_fleet)

    q = sub.add_parser("merge", help="several scanners' datasets into one",
                       description="Merge the datasets of several scanners on one layout into "
                                   "one dataset (then one map and one report): every tile once; "
                                   "a tile in several keeps its latest sample (listed).")
    q.add_argument("out", metavar="OUT.sqlite")
    q.add_argument("datasets", nargs="+", metavar="DATASET.sqlite")
    q.add_argument("--layout", required=True, metavar="LAYOUT")
    q.add_argument("--json", default=None, metavar="F", help="write what was merged here")
    q.set_defaults(func=cmd_merge)


def _run(fleet, bus, clock, args):
    from mrobot_common.daemon import LinkError
    t0 = clock.monotonic()
    rate = getattr(clock, "rate", 1.0)
    while not fleet.finished:
        bus.drain(0.1 / rate)
        fleet.tick()
        if fleet.phase == "wait" and clock.monotonic() - t0 > args.ready_timeout:
            missing = [r for r in fleet.ids if r not in fleet.status or not fleet.status[r].ready]
            raise LinkError(f"acquisition daemon(s) of robot(s) {missing} not ready after "
                            f"{args.ready_timeout:g} s")


def cmd_fleet(args) -> int:
    from host.console.commands import CommandPublisher
    from mrobot_common.daemon import ConfigError
    from mrobot_common.layout import load
    from mrobot_common.lcmbus import Bus, open_lcm
    from mrobot_common.simtime import clock_from_args

    from .fleet import Fleet
    lay = load(args.layout)
    if len(set(args.robot)) != len(args.robot):
        raise ConfigError(f"--robot: the same robot twice in {args.robot}")
    only = _only_tiles(args, lay)
    clock = clock_from_args(args)
    signer = auth.signer_from_args(args, args.sender, mono=clock.monotonic, wall=clock.time)
    bus = Bus(open_lcm(args.lcm_url, args.lcm_recv_buf), clock.monotonic, clock.utime)
    pub = CommandPublisher(bus, clock, signer=signer)

    def progress(ex):
        n = int(ex.targets.sum())
        if not args.quiet and (ex.acquired % 10 == 0 or ex.acquired == n):
            el = clock.monotonic() - fleet.t_start
            print(f"fleet: R{ex.robot_id} {ex.acquired}/{n} tiles, at {ex.status.tile_id}, "
                  f"{el / 60:.1f} simulated min", flush=True)

    fleet = Fleet(pub, lay, clock, args.robot, settle_s=args.settle, trigger_s=args.trigger,
                  dead_s=args.dead_after, detour_s=args.give_way_after, progress=progress,
                  only=only, name=args.name or (f"{lay.name}-topup" if only else ""), window=args.window, resend_s=args.resend,
                  retry_errors=args.retry_errors, step_timeout_s=args.step_timeout)
    for r in args.robot:
        bus.subscribe(channels.channel("RMMT_STATUS", r), fleet.on_status, lcmtypes.rmmt_status_t)
    try:
        _run(fleet, bus, clock, args)
    except KeyboardInterrupt:
        for ex in fleet.ex.values():
            ex.abort("interrupted")
    finally:
        bus.close()
    return report(args, lay, fleet.result())


def report(args, lay, res) -> int:
    """The fleet's result ``res``: the top-up's command line added when tiles are left, the
    JSON written (``--json``), the summary and the top-up printed; the exit code."""
    if res["topup"]:
        res["topup"]["command"] = topup.command(args, lay.name, res["topup"]["robots"], args.json,
                                                res["topup"]["tiles"])
    if args.json:
        with open(args.json, "w") as f:
            json.dump(res, f, indent=1)
    if not args.quiet:
        print(json.dumps({k: v for k, v in res.items() if k != "scanners"}))
    if res["topup"]:
        print(_topup_note(res), file=sys.stderr)
    if not res["ok"]:
        print(f"error: {[s['error'] for s in res['scanners'].values() if s['error']]}", file=sys.stderr)
        return 1
    return 0


def _only_tiles(args, lay):
    from mrobot_common.daemon import ConfigError, LinkError
    if args.only_tiles is None:
        return None
    try:
        return topup.only_tiles(args.only_tiles, lay)
    except topup.TopupReadError as e:
        raise LinkError(str(e)) from None
    except topup.TopupError as e:
        raise ConfigError(str(e)) from None


def _topup_note(res) -> str:
    t = res["topup"]
    why = [f"robot {r} dead ({res['dead'][str(r)]})" for r in t["dead"]]
    if res["under_parked"]:
        why.append("under or next to its cart: "
                   + ", ".join(tile_name(*xy) for xy in res["under_parked"]))
    if res["out_of_reach"]:
        why.append("out of reach: " + ", ".join(tile_name(*o["tile"]) for o in res["out_of_reach"]))
    named = {tuple(t) for t in res["under_parked"]} | {tuple(o["tile"]) for o in res["out_of_reach"]}
    other = [tile_name(*t) for t in res["left_unscanned"] if tuple(t) not in named]
    if other:
        why.append("not reached (no way there from where the carts stood, or a scan that "
                   "failed): " + ", ".join(other))
    return (f"fleet: {len(t['tiles'])} tile(s) not scanned: {', '.join(t['tiles'])}"
            + (f" ({'; '.join(why)})" if why else "")
            + ".\nfleet: once the cart is moved away (a dead scanner's daemon restarted: add its "
              "--robot), scan them with:\n  " + t["command"])


def cmd_merge(args) -> int:
    from mrobot_common.daemon import ConfigError, LinkError
    from mrobot_common.layout import load

    from .merge import MergeConfigError, MergeError, merge
    lay = load(args.layout)
    try:
        res = merge(args.datasets, args.out, lay)
    except MergeError as e:
        raise (ConfigError if isinstance(e, MergeConfigError) else LinkError)(str(e)) from None
    if args.json:
        with open(args.json, "w") as f:
            json.dump(res, f, indent=1)
    print(f"merge: {res['tiles']} of {res['free_tiles']} free tiles from {len(args.datasets)} "
          f"datasets, {len(res['duplicates'])} tile(s) in more than one (latest kept"
          + (": " + ", ".join(d["tile_id"] for d in res["duplicates"]) if res["duplicates"] else "")
          + f"), {len(res['missing'])} missing -> {res['dataset']}")
    for d in res["duplicates"]:
        k = d["kept"]
        print(f"merge: {d['tile_id']}: kept R{k['robot_id']} {k['scan']} ({k['dataset']}), the "
              "later; dropped " + ", ".join(f"R{e['robot_id']} {e['scan']} ({e['dataset']})"
                                            for e in d["dropped"]))
    if res["missing"]:
        print(f"merge: missing {', '.join(res['missing_names'])}; scan them with python -m "
              f"host.rmmt fleet {args.layout} --robot ID ... --only-tiles "
              f"{args.json or ','.join(res['missing_names'])}, then merge again with its "
              "dataset(s)")
    return 0
