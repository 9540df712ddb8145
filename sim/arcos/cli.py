"""``python -m sim.arcos``: serve N emulated Pioneer controllers on ptys and TCP.

Prints one JSON line per robot (where it is served), then the line ``ready``,
and runs until SIGINT/SIGTERM.
"""
from __future__ import annotations

import argparse
import json
import logging
import os
import sys

from mrobot_common import cliargs
from mrobot_common.daemon import EXIT_CODES_HELP, ConfigError, Loop, run_main, setup_logging
from mrobot_common.simtime import add_time_args, clock_from_args
from sim.arcos.config import build_config, load_world, parse_delay, parse_starts
from sim.arcos.models import MODELS

log = logging.getLogger("sim.arcos")

EPILOG = f"""\
Each robot i gets its own pty (path printed; with --pty-dir also a symlink
DIR/robot<i>) and its own TCP port BASE+i on 127.0.0.1 (MobileSim style; a
client connects with pyserial URL socket://127.0.0.1:PORT). --tcp-port 0 picks
free ports; --no-tcp serves ptys only. Default start poses: robot i at
(0, i) m facing +x, side by side, so each can drive forward. Startup output on stdout, one JSON
object per robot:
  {{"robot": 0, "name": "robot0", "model": "p3dx-sh", "pty": "/dev/pts/5",
    "tcp_port": 8101, "url": "socket://127.0.0.1:8101", ...}}
followed by the line "ready".

Fault knobs (--byte-loss, --corrupt, --latency, --jitter, --drop-link-at,
--restore-after) apply to the robots listed by --fault-robots (default all);
per-robot values can also be set in the world file. See docs/sim_arcos.md.

examples:
  python -m sim.arcos --robots 3 --models p3dx-sh,amigo --tcp-port 0
  python -m sim.arcos --robots 2 --pty-dir /tmp/sim --start "0,0,0;1,0,90" \\
      --lcm-url memq:// --corrupt 0.01 --drop-link-at 20 --restore-after 5

{EXIT_CODES_HELP}
"""


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python -m sim.arcos", description="Pioneer ARCOS firmware simulator for N robots "
        "in one shared 2-D world.", epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--robots", type=cliargs.int_range(1, 10000), default=None, metavar="N",
                   help="number of robots (default: robots in --world, else 1)")
    p.add_argument("--models", default="", metavar="M1,M2,...",
                   help=f"model per robot, last one repeats; known: {', '.join(MODELS)} "
                        "(default p3dx-sh)")
    p.add_argument("--tcp-port", type=cliargs.int_range(0, 65535), default=8101, metavar="BASE",
                   help="robot i listens on BASE+i (default 8101); 0 = free ports")
    p.add_argument("--no-tcp", action="store_true", help="serve ptys only")
    p.add_argument("--no-pty", action="store_true", help="serve TCP only")
    p.add_argument("--pty-dir", default=None, metavar="DIR",
                   help="also symlink each pty as DIR/robot<i> (DIR is created)")
    p.add_argument("--lcm-url", default=None, metavar="URL",
                   help="publish SIM_GROUND_TRUTH at 10 Hz on this LCM URL "
                        "(default: $LCM_DEFAULT_URL if set, else no ground truth)")
    p.add_argument("--world", default=None, metavar="FILE.toml",
                   help="world file: walls, per-robot models, poses, radii, truth errors, faults")
    p.add_argument("--start", default=None, metavar="x,y,th;...",
                   help="start poses in metres/degrees, ';'-separated (default: robot i at "
                        "(0, i) facing +x, side by side)")
    p.add_argument("--seed", type=cliargs.nonneg_int, default=0,
                   help="seed for per-robot true calibration errors and noise (default 0)")
    p.add_argument("--ideal", action="store_true",
                   help="no true wheel/tick/track errors unless the world file sets them")
    p.add_argument("--startup-delay", default=None, metavar="S|LO-HI",
                   help="start-up response delay after ENABLE (the first motion command "
                        "starts it), seconds or a range drawn per enable. Default: the "
                        "robot model's, 0.5 s (thesis Ch. 2.6 measured 0.48-2.1 s on a "
                        "Pioneer 3-DX's own controller; MobileSim and AMRISim show none), "
                        "but 0 for a robot emulating MobileSim (world file mobilesim = true, "
                        "the default), as MobileSim")
    p.add_argument("--slip-noise", type=cliargs.float_range(0.0, 1.0), default=None, metavar="SD",
                   help="relative wheel-speed noise std-dev (default 0)")
    p.add_argument("--sip-cycle", type=cliargs.float_range(0.01, 10.0), default=0.1, metavar="S",
                   help="SIP period (default 0.1 s)")
    p.add_argument("--gt-rate", type=cliargs.float_range(0.0, 1000.0, lo_open=True), default=10.0,
                   metavar="HZ",
                   help="SIM_GROUND_TRUTH publishing rate (default 10 Hz)")
    p.add_argument("--watchdog", type=cliargs.float_range(0.0, 60.0), default=2.0, metavar="S",
                   help="firmware watchdog: stop after S s without a client packet "
                        "(default 2.0; 0 disables)")
    p.add_argument("--watchdog-resume", action="store_true",
                   help="after a watchdog stop, resume the previous setpoint when packets "
                        "return (AROS manuals; default: stay stopped)")
    p.add_argument("--physics-hz", type=cliargs.float_range(10.0, 10000.0), default=100.0,
                   help="physics rate, 10..10000 (default 100)")
    g = p.add_argument_group("towed cart (RMMT)")
    g.add_argument("--cart", type=_floats(2, "OFFSET_M,RADIUS_M"), default=None,
                   metavar="OFFSET_M,RADIUS_M",
                   help="every robot tows a cart: a disc of RADIUS_M rigidly attached OFFSET_M "
                        "along its heading (negative: behind), e.g. -0.75,0.05")
    g.add_argument("--cart-obstacle", type=_floats(4, "X0,Y0,X1,Y1"), action="append",
                   default=[], metavar="X0,Y0,X1,Y1",
                   help="a box on the floor (metres) that towed carts cannot enter (their robot "
                        "stalls); repeatable. Needs --cart")
    g = p.add_argument_group("fault knobs")
    g.add_argument("--byte-loss", type=cliargs.fraction, default=None, metavar="P",
                   help="probability each byte is lost (both directions)")
    g.add_argument("--corrupt", type=cliargs.fraction, default=None, metavar="P",
                   help="probability an outgoing packet gets a bad checksum")
    g.add_argument("--latency", type=cliargs.float_range(0.0, 60.0), default=None, metavar="S",
                   help="added latency, each way (s)")
    g.add_argument("--jitter", type=cliargs.float_range(0.0, 60.0), default=None, metavar="S",
                   help="extra uniform 0..S delay, each way (order kept)")
    g.add_argument("--drop-link-at", type=cliargs.nonneg_float, default=None, metavar="T",
                   help="link silent in both directions from simulated time T (s)")
    g.add_argument("--restore-after", type=cliargs.nonneg_float, default=None, metavar="S",
                   help="restore the dropped link S seconds later (default never)")
    g.add_argument("--fault-robots", default=None, metavar="I,J,...",
                   help="robots the fault knobs apply to (default all)")
    add_time_args(p)
    p.add_argument("-v", "--verbose", action="count", default=0)
    return p


def _floats(n: int, what: str):
    def parse(text: str):
        parts = text.split(",")
        if len(parts) != n:
            raise argparse.ArgumentTypeError(f"{text!r}: expected {what}")
        return tuple(cliargs.finite_float(p.strip()) for p in parts)
    parse.__name__ = what
    return parse


def config_from_args(args):
    world = load_world(args.world) if args.world else None
    models = [m.strip() for m in args.models.split(",")] if args.models else []
    starts = parse_starts(args.start) if args.start else []
    faults = {"byte_loss": args.byte_loss, "corrupt": args.corrupt,
              "latency_s": args.latency, "jitter_s": args.jitter,
              "drop_at_s": args.drop_link_at, "restore_after_s": args.restore_after}
    common = {}
    if args.startup_delay is not None:
        common["startup_delay_s"] = parse_delay(args.startup_delay, "--startup-delay")
    if args.slip_noise is not None:
        common["slip_noise"] = args.slip_noise
    if args.pty_dir:
        try:
            os.makedirs(args.pty_dir, exist_ok=True)
        except OSError as e:
            raise ConfigError(f"--pty-dir {args.pty_dir}: {e}") from None
    lcm_url = args.lcm_url or os.environ.get("LCM_DEFAULT_URL") or None
    cfg = build_config(
        n_robots=args.robots, models=models, world=world, starts=starts, seed=args.seed,
        defaults=common, truth_errors=not args.ideal,
        tcp_base=None if args.no_tcp else args.tcp_port, pty=not args.no_pty,
        pty_dir=args.pty_dir, sip_cycle_s=args.sip_cycle, watchdog_s=args.watchdog,
        watchdog_resume=args.watchdog_resume,
        physics_hz=args.physics_hz, gt_hz=args.gt_rate, lcm_url=lcm_url,
        cart=args.cart, cart_obstacles=[list(b) for b in args.cart_obstacle])
    if args.cart_obstacle and args.cart is None:
        raise ConfigError("--cart-obstacle needs --cart (the obstacles stop towed carts only)")
    if args.cart is not None and not 0 <= args.cart[1] <= 2.0:
        raise ConfigError(f"--cart: radius {args.cart[1]:g} m must be between 0 and 2 m")
    if not cfg.pty and cfg.tcp_base is None:
        raise ConfigError("--no-pty with --no-tcp leaves nothing to serve")
    if cfg.tcp_base and cfg.tcp_base + len(cfg.robots) - 1 > 65535:
        raise ConfigError(f"--tcp-port {cfg.tcp_base}: robot {len(cfg.robots) - 1} would listen "
                          f"on {cfg.tcp_base + len(cfg.robots) - 1} > 65535")
    targets = range(len(cfg.robots))
    if args.fault_robots:
        try:
            targets = [int(s) for s in args.fault_robots.split(",") if s.strip()]
        except ValueError:
            raise ConfigError(f"--fault-robots: {args.fault_robots!r} is not a list of ints") from None
        bad = [k for k in targets if not 0 <= k < len(cfg.robots)]
        if bad:
            raise ConfigError(f"--fault-robots: no robot(s) {bad}")
    for k in targets:
        cfg.robots[k].faults.update({n: v for n, v in faults.items() if v is not None})
    return cfg


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    setup_logging(args.verbose + 1, "sim.arcos")

    def body():
        from sim.arcos.simulator import Simulator
        cfg = config_from_args(args)
        sim = Simulator(cfg, clock=clock_from_args(args))
        try:
            endpoints = sim.start()
        except ValueError as e:
            raise ConfigError(str(e)) from None
        loop = Loop(sim.clock)
        try:
            for ep in endpoints:
                print(json.dumps(ep), flush=True)
            print("ready", flush=True)
            loop.install_signal_handlers()
            sim.run(loop)
            log.info("stopping: %s", loop.stop_reason)
        finally:
            sim.close()
        return 0

    return run_main(body)


if __name__ == "__main__":
    sys.exit(main())
