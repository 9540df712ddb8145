"""``python -m mrobot_launch TEAM.toml``: start the processes a team file lists and supervise them."""
from __future__ import annotations

import argparse
import json
import logging
import os
import sys
from pathlib import Path

from mrobot_common import lcmbus
from mrobot_common.daemon import (EXIT_CODES_HELP, EXIT_OK, EXIT_USAGE, Clock, ConfigError, Loop,
                           run_main, setup_logging)
from mrobot_launch import team as team_mod
from mrobot_launch.supervisor import ProcSpec, Supervisor
from mrobot_launch.table import DAEMONS, Ctx, build_argv

log = logging.getLogger("launch")


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python -m mrobot_launch",
        description="Start the daemons a team file lists for this machine, restart a crashed "
                    "one with back-off, publish PROCESS_STATUS, and stop them all on "
                    "Ctrl-C/SIGTERM (SIGINT, then SIGKILL after --grace).",
        epilog="daemons known: " + ", ".join(f"{d.name} ({d.where})" for d in DAEMONS.values())
               + ". " + EXIT_CODES_HELP + ".")
    p.add_argument("team", help="team TOML file (see teams/*.toml)")
    p.add_argument("--host", default="all",
                   help="which machine this is: all (simulation: everything), base, sim, "
                        "or robot:ID (default %(default)s)")
    lcmbus.add_lcm_args(p)
    p.add_argument("--log-dir", type=Path, default=None,
                   help="where run.lcmlog and each process's output go (default: team.log_dir)")
    p.add_argument("--duration", type=float, default=None, metavar="S",
                   help="stop everything after S seconds (default: run until signalled)")
    p.add_argument("--grace", type=float, default=5.0, metavar="S",
                   help="seconds between SIGINT and SIGKILL on shutdown (default %(default)s)")
    p.add_argument("--backoff-max", type=float, default=30.0, metavar="S",
                   help="longest restart back-off (default %(default)s)")
    p.add_argument("--only", default=None, metavar="NAMES",
                   help="comma-separated daemon names to start (default: all listed)")
    p.add_argument("--dry-run", action="store_true", help="print the process table as JSON and exit")
    p.add_argument("-v", "--verbose", action="count", default=1)
    return p


def plan(team: team_mod.Team, host: str, lcm_url: str, log_dir: Path,
         only: set[str] | None = None) -> list[ProcSpec]:
    """The processes this host runs, in start order: sim, robots, base."""
    if host not in ("all", "base", "sim") and not host.startswith("robot:"):
        raise ConfigError(f"--host must be all, base, sim or robot:ID, got {host!r}")
    want_robot = None
    if host.startswith("robot:"):
        try:
            want_robot = int(host.split(":", 1)[1])
            team.robot(want_robot)
        except (ValueError, KeyError):
            raise ConfigError(f"--host {host}: no such robot in {team.path}") from None
    rows: list[tuple[str, object]] = []
    if host in ("all", "sim"):
        rows += [(d, None) for d in team.sim_daemons]
    for r in team.robots:
        if host == "all" or want_robot == r.id:
            rows += [(d, r) for d in r.daemons]
    if host in ("all", "base"):
        rows += [(d, None) for d in team.base_daemons]
    specs = []
    for dname, robot in rows:
        if only and dname not in only:
            continue
        spec = DAEMONS[dname]
        if spec.where == "robot" and robot is None:
            raise ConfigError(f"{team.path}: daemon {dname} runs on a robot; list it in a [[robot]]")
        if spec.where != "robot" and robot is not None:
            raise ConfigError(f"{team.path}: robot {robot.id}: daemon {dname} runs on the {spec.where}")
        ov = team.overrides.get(dname, team_mod.DaemonOverride())
        ctx = Ctx(team, robot, lcm_url, log_dir)
        name = f"{dname}@r{robot.id}" if robot is not None else dname
        specs.append(ProcSpec(name=name, argv=build_argv(spec, ctx, ov.args),
                              restart=ov.restart or spec.restart, env=ov.env,
                              start_delay_s=ov.start_delay_s,
                              log_path=log_dir / f"{name.replace('@', '_')}.log"))
    for cp in team.processes:
        if only and cp.name not in only:
            continue
        if host == "all" or cp.where == host or (want_robot is not None and cp.where == f"robot:{want_robot}"):
            specs.append(ProcSpec(name=cp.name, argv=[a.replace("{python}", sys.executable) for a in cp.cmd],
                                  restart=cp.restart, env=cp.env, start_delay_s=cp.start_delay_s,
                                  log_path=log_dir / f"{cp.name}.log"))
    return specs


def run(args, clock: Clock | None = None) -> int:
    setup_logging(args.verbose, "launch")
    team = team_mod.load(args.team, known_daemons=DAEMONS)
    # arguments, then environment, then the team file
    lcm_url = args.lcm_url or os.environ.get("LCM_DEFAULT_URL") or team.lcm_url or lcmbus.TEAM_URL
    log_dir = args.log_dir or team.log_dir
    only = set(args.only.split(",")) if args.only else None
    specs = plan(team, args.host, lcm_url, log_dir, only)
    if args.dry_run:
        print(json.dumps([{"name": s.name, "argv": s.argv, "restart": s.restart,
                           "log": str(s.log_path)} for s in specs], indent=2))
        return EXIT_OK
    if not specs:
        raise ConfigError(f"{team.path}: nothing to run on host {args.host!r}")
    log_dir.mkdir(parents=True, exist_ok=True)
    clock = clock or Clock()
    bus = lcmbus.Bus(lcmbus.open_lcm(lcm_url, args.lcm_recv_buf), clock.monotonic)
    env = dict(os.environ)
    env["LCM_DEFAULT_URL"] = lcm_url
    sup = Supervisor(specs, clock=clock, bus=bus, base_env=env, grace_s=args.grace,
                     backoff_max_s=args.backoff_max)
    loop = Loop(clock)
    loop.install_signal_handlers()
    print(f"launch: team {team.name}: {len(specs)} process(es) on {args.host}; "
          f"LCM {lcm_url}; logs in {log_dir}", file=sys.stderr, flush=True)
    try:
        sup.start_all()
        loop.call_every(0.1, sup.tick)
        loop.call_every(1.0, sup.publish_all)
        loop.add_reader(bus.fileno(), lambda: bus.drain(0))
        if args.duration is not None:
            loop.call_later(args.duration, lambda: loop.stop("duration reached"))
        loop.run()
        print(f"launch: stopping ({loop.stop_reason})", file=sys.stderr, flush=True)
    finally:
        sup.stop_all()
        loop.close()
    for row in sup.summary():
        log.info("%s", row)
    return EXIT_OK


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    return run_main(lambda: run(args))


if __name__ == "__main__":
    sys.exit(main())
