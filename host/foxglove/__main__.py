"""``python -m host.foxglove``: the live team in Foxglove.

Bridges every LCM channel of the registry to Foxglove's WebSocket protocol
(``foxglove.websocket.v1``, foxglove-sdk's server) on ws://127.0.0.1:8765: the channels
as JSON with their schemas, and the team scene, frame transforms, poses, camera images
and the scanner's tiles as Foxglove's well-known messages (:mod:`host.foxglove.bridge`).
Open Foxglove, "Open connection", "Foxglove WebSocket", ``ws://127.0.0.1:8765``. Read-only:
nothing a WebSocket client sends reaches LCM.
"""
from __future__ import annotations

import argparse
import logging
import sys

from mrobot_common import cliargs
from mrobot_common.daemon import EXIT_CODES_HELP, Loop, run_main, setup_logging
from mrobot_common.lcmbus import Bus, add_lcm_args, open_lcm
from mrobot_common.simtime import add_time_args, clock_from_args

log = logging.getLogger("host.foxglove")


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python -m host.foxglove",
        description="Read-only bridge of the live team to Foxglove (WebSocket, "
                    "foxglove.websocket.v1): every registry channel as JSON, the team scene, "
                    "transforms, poses, camera images and scanner tiles with Foxglove's schemas.",
        epilog=EXIT_CODES_HELP + ".")
    p.add_argument("--bind", default="127.0.0.1", metavar="ADDR",
                   help="address to listen on (default %(default)s: this machine only)")
    p.add_argument("--port", type=cliargs.int_range(0, 65535), default=8765,
                   help="TCP port (default %(default)s; 0 = any free port, printed at start)")
    p.add_argument("--team", default=None, metavar="TEAM.toml",
                   help="team file: the robots' radii in the scene (else 0.3 m until the "
                        "ground truth gives them)")
    p.add_argument("--layout", default=None, metavar="FILE.layout",
                   help="data-centre layout: the tile size of the scanner's tiles")
    add_lcm_args(p)
    add_time_args(p)
    p.add_argument("-v", "--verbose", action="count", default=1)
    return p


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    setup_logging(args.verbose, "host.foxglove")

    def body():
        from host.foxglove.bridge import Bridge, subscription_regex
        from host.replay.foxglove import TILE_M
        team = None
        if args.team:
            from host.planner.live import load_team
            team = load_team(args.team)
        tile_m = TILE_M
        if args.layout:
            from mrobot_common.layout import load
            tile_m = load(args.layout).tile_m
        clock = clock_from_args(args)
        bus = Bus(open_lcm(args.lcm_url, args.lcm_recv_buf), clock.monotonic, clock.utime)
        bridge = Bridge(bus.utime, args.bind, args.port, team, tile_m)
        bus.subscribe(subscription_regex(), bridge.on_message, queue_capacity=1000)
        print(f"host.foxglove: serving ws://{args.bind}:{bridge.port} "
              f"(Foxglove: Open connection > Foxglove WebSocket)", flush=True)
        loop = Loop(clock)
        loop.add_reader(bus.fileno(), lambda: bus.drain(0))
        loop.install_signal_handlers()
        try:
            loop.run()
        finally:
            loop.restore_signal_handlers()
            loop.close()
            bridge.close()
            bus.close()
        log.info("bridge stopped: %d message(s) in, %d topic(s)", bridge.stats.received,
                 len(bridge.stats.logged))
        return 0

    return run_main(body)


if __name__ == "__main__":
    sys.exit(main())
