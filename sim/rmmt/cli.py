"""``python -m sim.rmmt``: the simulated MMT cart, interface box and data board.

Serves the interface box (SCPI on a pty) and the data board's CAN I/O node behind a
simulated SLCAN adapter (a pty for python-can's ``slcan`` interface), builds the
thermal field from a layout, and moves the cart with the simulated robot's ground
truth (``SIM_GROUND_TRUTH`` from ``sim.arcos``). Prints one JSON line with the
endpoints, then ``ready``; runs until SIGINT/SIGTERM.
"""
from __future__ import annotations

import argparse
import json
import logging
import os
import sys

from mrobot_common import cliargs
from mrobot_common import layout as layout_mod
from mrobot_common.daemon import EXIT_CODES_HELP, ConfigError, Loop, run_main, setup_logging
from mrobot_common.simtime import add_time_args, clock_from_args
from sim.rmmt.requirements import EXIT_REQUIREMENT

log = logging.getLogger("sim.rmmt")

EPILOG = f"""\
Startup output on stdout, one JSON object:
  {{"box": "/dev/pts/7", "dio": "/dev/pts/8", "dio_url": "slcan:/dev/pts/8", ...}}
then the line "ready". With --pty-dir DIR also the symlinks DIR/box and DIR/dio.
With --report FILE every scan the box latches is written as a JSON line (box counts,
the tile IBM's software reconstructs from the pulses, the cart's true tile, decoder
statistics); --summary FILE gets the totals at exit.

The pulse requirements are checked on every scan (sim/rmmt/requirements.py): an A/B
phase error of 45 deg or more, counts that are not whole Table 5.1 movements, an
illegal transition or a board underrun is logged when it first happens, and the
simulator then exits 3 naming it.

example:
  python -m sim.rmmt --layout layouts/southbury.layout --pty-dir /tmp/rmmt \\
      --open-sensors 7,40 --garble 0.02 --time-scale 20 --time-anchor $(date +%s)

{EXIT_CODES_HELP}; 3 a pulse requirement broke (above)"""


def _sensor_list(text: str) -> set[int]:
    out = set()
    for part in text.split(","):
        part = part.strip()
        if not part:
            continue
        if not part.isdigit() or not 0 <= int(part) < 72:
            raise argparse.ArgumentTypeError(f"{part!r} is not a sensor index 0..71")
        out.add(int(part))
    return out


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m sim.rmmt", epilog=EPILOG,
                                formatter_class=argparse.RawDescriptionHelpFormatter,
                                description="Simulated MMT cart: thermal field from a layout, "
                                            "interface box on a pty, CAN I/O node behind an "
                                            "SLCAN adapter on a pty.")
    p.add_argument("--layout", required=True, metavar="FILE.layout")
    p.add_argument("--robot", type=cliargs.nonneg_int, default=0, metavar="I",
                   help="which robot of SIM_GROUND_TRUTH pulls the cart (default 0)")
    p.add_argument("--cart-offset", type=cliargs.float_range(-3.0, 3.0), default=-0.75, metavar="M",
                   help="cart centre along the robot's heading, m (default %(default)s)")
    p.add_argument("--start-tile", default=None, metavar="X,Y,HEADING",
                   help="where IBM's software starts counting (default: the layout's start)")
    p.add_argument("--pty-dir", default=None, metavar="DIR", help="also symlink DIR/box and DIR/dio")
    p.add_argument("--node", type=cliargs.int_range(1, 127), default=16, help="CAN node id (default 16)")
    p.add_argument("--seed", type=cliargs.nonneg_int, default=0)
    g = p.add_argument_group("sensors and faults")
    g.add_argument("--tau", type=cliargs.nonneg_float, default=2.6, metavar="S",
                   help="thermocouple time constant (default %(default)s s)")
    g.add_argument("--bias", type=cliargs.nonneg_float, default=2.2, metavar="C",
                   help="per-sensor bias drawn within +-C (default %(default)s)")
    g.add_argument("--noise", type=cliargs.nonneg_float, default=0.1, metavar="C",
                   help="reading noise std-dev (default %(default)s)")
    g.add_argument("--open-sensors", type=_sensor_list, default=set(), metavar="I,J,...",
                   help="open thermocouples (sensor indices 0..71)")
    g.add_argument("--overload-sensors", type=_sensor_list, default=set(), metavar="I,J,...")
    g.add_argument("--open-prob", type=cliargs.fraction, default=0.0, metavar="P",
                   help="chance per scan and sensor of an intermittent open thermocouple")
    g.add_argument("--garble", type=cliargs.fraction, default=0.0, metavar="P",
                   help="chance that a reply of the box is malformed")
    p.add_argument("--report", default=None, metavar="FILE.jsonl")
    p.add_argument("--summary", default=None, metavar="FILE.json")
    p.add_argument("--lcm-url", default=None, help="LCM for SIM_GROUND_TRUTH (default $LCM_DEFAULT_URL)")
    add_time_args(p)
    p.add_argument("-v", "--verbose", action="count", default=0)
    return p


def _start(text, lay):
    if text is None:
        return lay.start
    try:
        x, y, h = (int(v) for v in text.split(","))
    except ValueError:
        raise ConfigError(f"--start-tile: {text!r} is not X,Y,HEADING") from None
    if h % 90 or not lay.is_free(x, y):
        raise ConfigError(f"--start-tile: {text!r} must be a free tile and a heading of 0/90/180/270")
    return (x, y, h % 360)


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    setup_logging(args.verbose + 1, "sim.rmmt")

    def body():
        from mrobot_common.lcmbus import Bus, open_lcm
        from sim.rmmt.world import SimRmmt
        lay = layout_mod.load(args.layout)
        start = _start(args.start_tile, lay)
        clock = clock_from_args(args)
        if args.pty_dir:
            try:
                os.makedirs(args.pty_dir, exist_ok=True)
            except OSError as e:
                raise ConfigError(f"--pty-dir {args.pty_dir}: {e}") from None
        world = SimRmmt(lay, clock, offset_m=args.cart_offset, seed=args.seed, sim_robot=args.robot,
                        start=start, tau_s=args.tau, bias_c=args.bias, noise_c=args.noise,
                        node_id=args.node, pty_dir=args.pty_dir, report_path=args.report)
        world.box.open_sensors = set(args.open_sensors)
        world.box.overload_sensors = set(args.overload_sensors)
        world.box.open_prob = args.open_prob
        world.box.garble_prob = args.garble
        loop = Loop(clock)
        lc = open_lcm(args.lcm_url)
        bus = Bus(lc, clock.monotonic, clock.utime)
        world.attach(loop, bus)
        loop.add_reader(lc.fileno(), lambda: bus.drain(0))
        try:
            print(json.dumps(world.endpoints()), flush=True)
            print("ready", flush=True)
            loop.install_signal_handlers()
            loop.run(max_wait=0.05)
            log.info("stopping: %s", loop.stop_reason)
        finally:
            summary = world.summary()
            if args.summary:
                with open(args.summary, "w") as f:
                    json.dump(summary, f)
            world.close()
            loop.close()
        for text in summary["requirements_broken"]:
            print(f"sim.rmmt: REQUIREMENT FAILED: {text}", file=sys.stderr)
        return EXIT_REQUIREMENT if summary["requirements_broken"] else 0

    return run_main(body)


if __name__ == "__main__":
    sys.exit(main())
