"""``python -m mrobot_launch TEAM.toml``: start the processes a team file lists and supervise them."""
from __future__ import annotations

import argparse
import json
import logging
import os
import secrets
import signal
import sys
from pathlib import Path

from mrobot_common import auth, cliargs, lcmbus, roles
from mrobot_common.daemon import (EXIT_CODES_HELP, EXIT_OK, Clock, ConfigError, Loop,
                           run_main, setup_logging)
from mrobot_launch import team as team_mod
from mrobot_launch.supervisor import ProcSpec, Supervisor
from mrobot_launch.table import DAEMONS, Ctx, build_argv
from mrobot_common import isolation as isolate
from mrobot_common.simtime import bus_env

EPHEMERAL_KEY = "ephemeral.key"
EPHEMERAL_KEY_DIR = "keys"            # roles = true, ephemeral: every role's key, trust.toml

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
    p.add_argument("--duration", type=cliargs.positive_float, default=None, metavar="S",
                   help="stop everything after S > 0 seconds (default: run until signalled)")
    p.add_argument("--grace", type=cliargs.nonneg_float, default=5.0, metavar="S",
                   help="seconds between SIGINT and SIGKILL on shutdown (default %(default)s)")
    p.add_argument("--backoff-max", type=BACKOFF_MAX, default=30.0, metavar="S",
                   help="longest restart back-off, >= 0.5 (the first back-off; "
                        "default %(default)s)")
    p.add_argument("--only", default=None, metavar="NAMES",
                   help="comma-separated daemon or process names to start (default: all "
                        "listed); a name the team file does not list is an error")
    p.add_argument("--key-file", default=None, metavar="FILE",
                   help="command-signing key file for this host's daemons (default: "
                        f"${auth.ENV_KEY_FILE}, else the team file's [auth] key_file)")
    p.add_argument("--insecure", action="store_true",
                   help="run without command authentication (unsigned commands accepted); "
                        "unsafe next to real robots, announced loudly")
    p.add_argument("--time-source", choices=("wall", "bus"), default="wall",
                   help="wall: the wall clock (default); bus: start the simulated clock "
                        "(python -m sim.clock) first and run every daemon that has a clock on "
                        "it (MROBOT_TIME_SOURCE=bus), lock-step: --duration, restart back-off "
                        "and start delays are simulated seconds, and a loaded machine makes "
                        "the run slower, not different")
    p.add_argument("--time-scale", type=TIME_SCALE, default=None, metavar="K",
                   help="with --time-source bus: at most K simulated seconds per wall second "
                        f"(the clock master's --scale; default {DEFAULT_BUS_SCALE:g})")
    p.add_argument("--dry-run", action="store_true", help="print the process table as JSON and exit")
    p.add_argument("-v", "--verbose", action="count", default=1)
    return p


BACKOFF_MAX = cliargs.float_range(0.5)
TIME_SCALE = cliargs.float_range(0.0, 1000.0, lo_open=True)
DEFAULT_BUS_SCALE = 10.0


def auth_args(team: team_mod.Team, spec, robot, name: str, log_dir: Path, host: str,
              key_file: str | None = None, insecure: bool = False) -> list[str]:
    """--key-file / --insecure / --auth-state for a daemon that signs or verifies commands
    (with per-role keys: its role's --key-file, --trust-file and its --allow lists)."""
    if not spec.auth:
        return []
    a = team.auth
    insecure = insecure or a.insecure
    if a.roles and key_file is None:
        return role_auth_args(team, spec, robot, name, log_dir, host, insecure)
    if key_file is None and a.ephemeral:
        if host != "all":
            raise ConfigError(f"{team.path}: auth.ephemeral: a fresh key per start works only "
                              f"when one launcher runs the whole team (--host all, simulation)")
        key_file = str(log_dir / EPHEMERAL_KEY)
    key_file = key_file or a.key_file_for(robot)
    if key_file is None and not insecure:
        where = f"robot {robot.id}" if robot is not None else "the base station"
        verb = "signs" if spec.auth == "sign" else "verifies"
        raise ConfigError(
            f"{team.path}: {spec.name} on {where} {verb} commands but no key file is given: "
            f"set [auth] key_file (or {'[[robot]]' if robot is not None else '[base]'} key_file, "
            f"or --key-file), [auth] ephemeral = true in a simulation, or choose unsigned "
            f"operation explicitly with [auth] insecure = true / --insecure")
    out = ["--key-file", key_file] if key_file else []
    if insecure:
        out.append("--insecure")
    if spec.auth == "verify":
        out += ["--auth-state", str(log_dir / f"{name.replace('@', '_')}.auth.json")]
    return out


def role_paths(team: team_mod.Team, log_dir: Path, host: str) -> tuple[Path, Path]:
    """(key_dir, trust_file) of a team with per-role keys."""
    a = team.auth
    if a.ephemeral:
        if host != "all":
            raise ConfigError(f"{team.path}: auth.ephemeral: fresh keys per start work only "
                              f"when one launcher runs the whole team (--host all, simulation)")
        d = log_dir / EPHEMERAL_KEY_DIR
        return d, d / "trust.toml"
    return Path(a.key_dir), Path(a.trust_file)


def role_auth_args(team, spec, robot, name: str, log_dir: Path, host: str,
                   insecure: bool) -> list[str]:
    key_dir, trust = role_paths(team, log_dir, host)
    out: list[str] = []
    sender = roles.DAEMON_SENDER.get(spec.name)
    if sender:                                   # it signs: its own role's key
        out += ["--key-file", str(roles.key_path(key_dir, sender.format(
            id=robot.id if robot is not None else "")))]
    if spec.auth == "verify":
        table = {**roles.DEFAULT_ALLOW, **{k: tuple(v) for k, v in team.auth.allow.items()}}
        out += ["--trust-file", str(trust)]
        out += roles.allow_args(robot.id if robot is not None else 0, table)
        out += ["--auth-state", str(log_dir / f"{name.replace('@', '_')}.auth.json")]
    if insecure:
        out.append("--insecure")
    return out


def check_only(team: team_mod.Team, only: set[str] | None) -> None:
    if not only:
        return
    known = set(team.sim_daemons) | set(team.base_daemons) | {p.name for p in team.processes}
    for r in team.robots:
        known |= set(r.daemons)
    unknown = sorted(only - known)
    if unknown:
        raise ConfigError(f"--only: {', '.join(map(repr, unknown))} not in {team.path} "
                          f"(it lists: {', '.join(sorted(known)) or 'nothing'})")


def plan(team: team_mod.Team, host: str, lcm_url: str, log_dir: Path,
         only: set[str] | None = None, key_file: str | None = None,
         insecure: bool = False) -> list[ProcSpec]:
    """The processes this host runs, in start order: sim, robots, base."""
    if host not in ("all", "base", "sim") and not host.startswith("robot:"):
        raise ConfigError(f"--host must be all, base, sim or robot:ID, got {host!r}")
    check_only(team, only)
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
        name = f"{dname}@r{robot.id}" if robot is not None else dname
        ctx = Ctx(team, robot, lcm_url, log_dir,
                  auth_args(team, spec, robot, name, log_dir, host, key_file, insecure))
        specs.append(ProcSpec(name=name, argv=build_argv(spec, ctx, ov.args),
                              restart=ov.restart or spec.restart, env=ov.env,
                              start_delay_s=ov.start_delay_s, follows_clock=spec.clock,
                              log_path=log_dir / f"{name.replace('@', '_')}.log"))
    for cp in team.processes:
        if only and cp.name not in only:
            continue
        if host == "all" or cp.where == host or (want_robot is not None and cp.where == f"robot:{want_robot}"):
            specs.append(ProcSpec(name=cp.name, argv=[subst(a, team, log_dir, host) for a in cp.cmd],
                                  restart=cp.restart, env=cp.env, start_delay_s=cp.start_delay_s,
                                  log_path=log_dir / f"{cp.name}.log"))
    return specs


def subst(arg: str, team: team_mod.Team, log_dir: Path, host: str) -> str:
    """``{python}``, and with per-role keys ``{key_dir}`` and ``{trust_file}``, in a
    [[process]] cmd (e.g. the console's ``"--key-file", "{key_dir}/console@base.key"``)."""
    arg = arg.replace("{python}", sys.executable)
    if team.auth.roles and ("{key_dir}" in arg or "{trust_file}" in arg):
        key_dir, trust = role_paths(team, log_dir, host)
        arg = arg.replace("{key_dir}", str(key_dir)).replace("{trust_file}", str(trust))
    return arg


def prepare_keys(team: team_mod.Team, specs: list[ProcSpec], log_dir: Path, insecure: bool):
    """Make the ephemeral key of a simulation, check every key file this host's daemons
    use (a bad one is one clear error here, not a restart loop), and announce the mode."""
    files = sorted({s.argv[s.argv.index("--key-file") + 1] for s in specs if "--key-file" in s.argv})
    trusts = sorted({s.argv[s.argv.index("--trust-file") + 1] for s in specs
                     if "--trust-file" in s.argv})
    if team.auth.roles and team.auth.ephemeral:
        roles.make_team_keys(log_dir / EPHEMERAL_KEY_DIR, [r.id for r in team.robots])
    for f in trusts:
        auth.load_trust(f)
    for f in files:
        if team.auth.ephemeral and Path(f) == log_dir / EPHEMERAL_KEY:
            log_dir.mkdir(parents=True, exist_ok=True)
            auth.write_keyring(f, auth.Keyring(Path(f), {1: secrets.token_bytes(auth.KEY_BYTES)}, 1))
        auth.load_keyring(f)
    if any("--insecure" in s.argv for s in specs):
        print("launch: " + "!" * 72 + "\nlaunch: " + auth.INSECURE_BANNER.format(
            why="--insecure / [auth] insecure") + "\nlaunch: " + "!" * 72,
            file=sys.stderr, flush=True)
    elif team.auth.roles and (files or trusts):
        print(f"launch: commands signed with a key per role, verified against "
              f"{', '.join(trusts) or '(no receiver here)'} with per-channel allow-lists"
              + (" (fresh keys for this run)" if team.auth.ephemeral else ""),
              file=sys.stderr, flush=True)
    elif files:
        print(f"launch: commands signed and verified with {', '.join(files)}"
              + (" (fresh key for this run)" if team.auth.ephemeral else ""),
              file=sys.stderr, flush=True)


def run(args, clock: Clock | None = None) -> int:
    setup_logging(args.verbose, "launch")
    team = team_mod.load(args.team, known_daemons=DAEMONS)
    # arguments, then environment, then the team file
    lcm_url = args.lcm_url or os.environ.get("LCM_DEFAULT_URL") or team.lcm_url
    if team.sim_daemons or "sim" in team.raw:   # simulated robots never reach real ones
        lcm_url, note = isolate.sim_lcm_url(lcm_url, team.path)
        print(f"launch: {note}", file=sys.stderr, flush=True)
    lcm_url = lcm_url or lcmbus.TEAM_URL
    log_dir = args.log_dir or team.log_dir
    only = {n.strip() for n in args.only.split(",") if n.strip()} if args.only else None
    if args.only is not None and not only:
        raise ConfigError("--only: no names given")
    key_file = args.key_file or os.environ.get(auth.ENV_KEY_FILE) or None
    specs = plan(team, args.host, lcm_url, log_dir, only, key_file, args.insecure)
    if args.dry_run:
        print(json.dumps([{"name": s.name, "argv": s.argv, "restart": s.restart,
                           "log": str(s.log_path)} for s in specs], indent=2))
        return EXIT_OK
    if not specs:
        raise ConfigError(f"{team.path}: nothing to run on host {args.host!r}")
    if args.time_scale is not None and args.time_source != "bus":
        raise ConfigError("--time-scale: only with --time-source bus (the wall clock's scale "
                          "comes from $MROBOT_TIME_SCALE/$MROBOT_TIME_ANCHOR)")
    log_dir.mkdir(parents=True, exist_ok=True)
    prepare_keys(team, specs, log_dir, args.insecure)
    env = dict(os.environ)
    env["LCM_DEFAULT_URL"] = lcm_url
    master = None
    if args.time_source == "bus":
        env = bus_env(env)
        master, clock = start_clock(specs, env, log_dir, lcm_url,
                                    args.time_scale or DEFAULT_BUS_SCALE)
    clock = clock or Clock()
    try:
        return supervise(args, team, specs, clock, env, lcm_url, log_dir, master)
    finally:
        if master is not None:
            clock.close()
            summary = master.stop()
            print(f"launch: simulated clock: {json.dumps(summary)}", file=sys.stderr, flush=True)


def start_clock(specs: list[ProcSpec], env: dict, log_dir: Path, lcm_url: str, scale: float):
    """The clock master, before every child: time starts once the clock-following
    children started at time 0 and this launcher have joined it."""
    from mrobot_common.busclock import BusClock
    from mrobot_launch.simclock import MasterProc
    at_start = sum(1 for s in specs if s.follows_clock and s.start_delay_s == 0)
    master = MasterProc(env, log_dir, scale, at_start + 1)
    print(f"launch: simulated clock (python -m sim.clock --scale {scale:g}, "
          f"{at_start + 1} participants to start) on {master.info['url']}", file=sys.stderr,
          flush=True)
    try:
        return master, BusClock(lcm_url, "launch")
    except BaseException:
        master.stop()
        raise


def supervise(args, team, specs, clock, env, lcm_url, log_dir, master) -> int:
    bus = lcmbus.Bus(lcmbus.open_lcm(lcm_url, args.lcm_recv_buf), clock.monotonic)
    sup = Supervisor(specs, clock=clock, bus=bus, base_env=env, grace_s=args.grace,
                     backoff_max_s=args.backoff_max,
                     join_url=lcm_url if master is not None else None)
    loop = Loop(clock)
    loop.install_signal_handlers()
    print(f"launch: team {team.name}: {len(specs)} process(es) on {args.host}; "
          f"LCM {lcm_url}; logs in {log_dir}", file=sys.stderr, flush=True)
    closed = False
    try:
        sup.start_all()
        loop.call_every(0.1, sup.tick)
        loop.call_every(1.0, sup.publish_all)
        loop.add_reader(bus.fileno(), lambda: bus.drain(0))
        if master is not None:
            loop.call_every(0.5, lambda: master.running() or loop.stop("the clock master exited"))
        if args.duration is not None:
            loop.call_later(args.duration, lambda: loop.stop("duration reached"))
        loop.run()
        print(f"launch: stopping ({loop.stop_reason})", file=sys.stderr, flush=True)
        if master is not None:       # leave the clock: the children's shutdown runs on it
            loop.close()
            closed = True
            for sig in (signal.SIGINT, signal.SIGTERM):   # already stopping, as before
                signal.signal(sig, lambda signum, frame: None)
    finally:
        sup.stop_all()
        if not closed:
            loop.close()
    for row in sup.summary():
        log.info("%s", row)
    return EXIT_OK


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    return run_main(lambda: run(args))


if __name__ == "__main__":
    sys.exit(main())
