"""``python -m host.console``: the base station's web console.

Serves the Team page (the live deployment: every robot's odometry, fused and
ground-truth pose, neighbourhood edges, layer depths, commanded vs measured
speed, link and process status, stop-all) and the Scanner page (the RMMT cart: the
thesis's keys and buttons, the localisation window on the layout, status, the
camera, a gamepad, the autonomous scan) on http://127.0.0.1:8080/ and bridges LCM to
the browser over one WebSocket per page. ``--bind 0.0.0.0`` (or an address of the
team network) opens it to other machines: then only over HTTPS (``--cert``/``--key``)
unless ``--insecure``. Control needs the token printed at start (``/team?token=...``).
"""
from __future__ import annotations

import argparse
import asyncio
import logging
import signal
import socket
import ssl
import sys

from mrobot_common import auth, channels, cliargs
from mrobot_common.daemon import EXIT_CODES_HELP, Clock, ConfigError, run_main, setup_logging
from mrobot_common.lcmbus import Bus, add_lcm_args, open_lcm
from mrobot_common.simtime import add_time_args, clock_from_args

from .access import Access, TokenError, is_loopback, load_or_make_token
from .commands import CommandPublisher
from .core import ConsoleCore, Settings
from .dataclock import data_clock
from .server import ConsoleServer

log = logging.getLogger("host.console")


def build_parser() -> argparse.ArgumentParser:
    d = Settings()
    p = argparse.ArgumentParser(
        prog="python -m host.console",
        description="Web console of the base station: the live team view with stop-all, "
                    "bridging LCM and the browser (WebSockets). Pages ship with the package; "
                    "no internet needed.",
        epilog=EXIT_CODES_HELP + ".")
    p.add_argument("--bind", default="127.0.0.1", metavar="ADDR",
                   help="address to listen on (default %(default)s: this machine only; "
                        "0.0.0.0 opens it to the team network)")
    p.add_argument("--port", type=cliargs.int_range(0, 65535), default=8080,
                   help="TCP port (default %(default)s; 0 = any free port, printed at start)")
    p.add_argument("--cert", default=None, metavar="FILE.pem",
                   help="serve HTTPS with this certificate (PEM; with --key)")
    p.add_argument("--key", default=None, metavar="FILE.pem",
                   help="the certificate's private key (PEM, with --cert)")
    p.add_argument("--token-file", default=None, metavar="FILE",
                   help="control token: read from FILE (one word, mode 0600), or made and "
                        "written there when FILE does not exist (default: a new token each "
                        "start); the address to open with it is printed at start")
    p.add_argument("--allow-origin", action="append", default=[], metavar="URL",
                   help="another origin (scheme://host:port) whose pages may use the console "
                        "(repeatable; default: only the console's own pages)")
    p.add_argument("--team", default=None, metavar="TEAM.toml",
                   help="team file: robot ids, models, radii and odometry origins "
                        "(start = [x_m, y_m, theta_deg]); without it robots appear when heard")
    add_lcm_args(p)
    p.add_argument("--snapshot-hz", type=cliargs.float_range(0.5, 120.0), default=d.snapshot_hz,
                   help="team snapshots per second sent to each page (default %(default)s)")
    p.add_argument("--heartbeat", type=cliargs.float_range(0.02, 10.0), default=d.heartbeat_s,
                   metavar="S", help="heartbeat period the pages use (default %(default)s s)")
    p.add_argument("--deadman-timeout", type=cliargs.float_range(0.1, 60.0),
                   default=d.heartbeat_timeout_s, metavar="S",
                   help="dead-man: a page holding control that is silent this long loses it "
                        "and its robots are stopped (default %(default)s s)")
    p.add_argument("--stop-repeat-hz", type=cliargs.float_range(1.0, 100.0),
                   default=d.stop_repeat_hz,
                   help="while stop-all is engaged, stops are re-sent to every robot this "
                        "often (default %(default)s)")
    p.add_argument("--stale-after", type=cliargs.positive_float, default=d.stale_s, metavar="S",
                   help="data older than this is shown stale (default %(default)s s)")
    p.add_argument("--layout", default=None, metavar="FILE.layout",
                   help="data-centre layout for the Scanner page's localisation window and the "
                        "autonomous scan")
    p.add_argument("--scanner", type=cliargs.int_range(0, channels.MAX_ROBOT_ID), action="append",
                   default=[], metavar="ID",
                   help="a robot with the RMMT cart (repeatable; others appear when heard)")
    auth.add_auth_args(p)
    add_time_args(p)
    p.add_argument("-v", "--verbose", action="count", default=1)
    return p


async def serve(core: ConsoleCore, bind: str, port: int, access: Access, ssl_context=None,
                install_signals: bool = True) -> None:
    stopping = asyncio.Event()
    loop = asyncio.get_running_loop()
    if install_signals:
        for s in (signal.SIGINT, signal.SIGTERM):
            loop.add_signal_handler(s, stopping.set)

    def ready(bound):
        host = f"[{bind}]" if ":" in bind else bind
        if bind in ("0.0.0.0", "::"):
            host = socket.gethostname()
        print(f"host.console: scanner page {access.scheme}://{host}:{bound}/scanner", flush=True)
        print(f"host.console: serving {access.scheme}://{host}:{bound}/team", flush=True)
        print(f"host.console: to control (the pages above only watch), open "
              f"{access.url(host, bound, '/team')}", flush=True)

    await ConsoleServer(core, access, ssl_context).run(bind, port, stopping, ready)


def tls_context(args):
    """The HTTPS context of ``--cert``/``--key`` (None without them)."""
    if bool(args.cert) != bool(args.key):
        raise ConfigError("--cert and --key go together (HTTPS needs both)")
    if not args.cert:
        return None
    ctx = ssl.create_default_context(ssl.Purpose.CLIENT_AUTH)
    ctx.minimum_version = ssl.TLSVersion.TLSv1_2
    try:
        ctx.load_cert_chain(args.cert, args.key)
    except (OSError, ssl.SSLError) as e:
        raise ConfigError(f"--cert {args.cert} / --key {args.key}: cannot load them: {e}") from None
    return ctx


def access_from_args(args, ssl_context) -> Access:
    if not is_loopback(args.bind) and ssl_context is None and not args.insecure:
        raise ConfigError(f"--bind {args.bind} opens the console to the network: give --cert "
                          f"and --key (HTTPS; the control token then cannot be read on the "
                          f"wire), or --insecure for a lab that chooses plain HTTP")
    try:
        token = load_or_make_token(args.token_file)
    except TokenError as e:
        raise ConfigError(str(e)) from None
    return Access(token, tls=ssl_context is not None, allow_origins=args.allow_origin)


class StampClock(Clock):
    """Wall time for the console's own timers (heartbeats, dead-man, snapshots: people
    use the pages), the simulation's time for message stamps (``--time-scale`` or
    ``--time-source bus``: the daemons judge a command's freshness on their clock). The
    robots' data is aged on :func:`host.console.dataclock.data_clock`."""

    def __init__(self, stamps: Clock):
        self.stamps = stamps

    def time(self) -> float:
        return self.stamps.time()


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    setup_logging(args.verbose, "host.console")

    def body():
        ssl_context = tls_context(args)
        access = access_from_args(args, ssl_context)
        team = None
        if args.team:
            from host.planner.live import load_team
            team = load_team(args.team)
        settings = Settings(snapshot_hz=args.snapshot_hz, heartbeat_s=args.heartbeat,
                            heartbeat_timeout_s=args.deadman_timeout,
                            stop_repeat_hz=args.stop_repeat_hz, stale_s=args.stale_after)
        if settings.heartbeat_timeout_s <= settings.heartbeat_s:
            raise ConfigError(f"--deadman-timeout ({settings.heartbeat_timeout_s:g} s) must be "
                              f"longer than --heartbeat ({settings.heartbeat_s:g} s)")
        layout = None
        if args.layout:
            from mrobot_common.layout import load
            layout = load(args.layout)
        clock = StampClock(clock_from_args(args))
        lc = open_lcm(args.lcm_url, args.lcm_recv_buf)
        bus = Bus(lc, clock.monotonic, clock.utime)
        # the signer's counter runs on the simulation's clock, as the receivers' do
        signer = auth.signer_from_args(args, f"console@{socket.gethostname()}",
                                       mono=clock.stamps.monotonic, wall=clock.stamps.time)
        core = ConsoleCore(bus, clock, settings, team,
                           publisher=CommandPublisher(bus, clock, signer=signer),
                           layout=layout, scanners=args.scanner,
                           data_clock=data_clock(clock.stamps))
        try:
            asyncio.run(serve(core, args.bind, args.port, access, ssl_context))
        finally:
            bus.close()
        log.info("console stopped; %d command(s) sent", sum(core.commands.sent.values()))
        return 0

    return run_main(body)


if __name__ == "__main__":
    sys.exit(main())
