"""``make demo``: run a simulated team end to end, record an LCM log, then report
from the log.

Steps: start the launcher on the team file for ``--duration`` seconds, always inside
an isolated network (``sim.isolate``: a private network namespace, or where none can
be made the ttl=0 fallback on its own port, said on stderr), then run the replay tools
on ``OUT/run.lcmlog``: ``info`` always, ``metrics`` (with figures) when the team
runs the deployment planner.

The web console runs beside the team (a ``[[process]]`` added to a copy of the team
file, ``OUT/team+console.toml``, with the base station's key) on ``--console-port``;
the URL it prints goes to stdout. The port is forwarded out of the namespace
(:mod:`mrobot_common.portforward`), so it opens in a browser on this machine. ``--no-console``
runs the team alone.
"""
from __future__ import annotations

import argparse
import subprocess
import sys
import time
from pathlib import Path

from mrobot_common import cliargs, portforward
from mrobot_common.daemon import EXIT_CODES_HELP, EXIT_LINK, EXIT_OK, EXIT_USAGE, run_main
from mrobot_launch import console_proc
from mrobot_launch import team as team_mod
from mrobot_launch.__main__ import DEFAULT_BUS_SCALE, EPHEMERAL_KEY, TIME_SCALE
from mrobot_launch.table import DAEMONS
from mrobot_common import isolation as isolate

REPO = Path(__file__).resolve().parent.parent
DEFAULT_TEAM = REPO / "teams" / "demo.toml"


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m mrobot_launch.demo",
                                description="Run the simulated team, record its LCM log, report "
                                            "metrics and figures from the log.",
                                epilog=EXIT_CODES_HELP + ".")
    p.add_argument("--team", type=Path, default=DEFAULT_TEAM, help="team file (default %(default)s)")
    p.add_argument("--duration", type=cliargs.positive_float, default=None, metavar="S",
                   help="seconds to run, > 0 (default: 75 with a planner, else 10)")
    p.add_argument("--require-netns", action="store_true",
                   help="fail (exit 3) instead of using the ttl=0 fallback when no private "
                        "network namespace can be made")
    p.add_argument("--no-console", action="store_true", help="do not start the web console")
    p.add_argument("--console-port", type=cliargs.int_range(1, 65535), default=8080, metavar="PORT",
                   help="the console's port (default %(default)s)")
    p.add_argument("--time-source", choices=("wall", "bus"), default="wall",
                   help="the launcher's --time-source: wall (default) or bus (the simulated "
                        "clock: --duration in simulated seconds, the result the same on a "
                        "loaded machine)")
    p.add_argument("--time-scale", type=TIME_SCALE, default=None, metavar="K",
                   help="with --time-source bus: at most K simulated seconds per wall second "
                        f"(default {DEFAULT_BUS_SCALE:g})")
    p.add_argument("--out", type=Path, default=REPO / "out" / "demo",
                   help="output folder for the log, process output and figures (default %(default)s)")
    return p


def planner_arg(team, flag: str) -> str | None:
    """Value of ``flag`` in the team file's [daemon.planner] args, if given."""
    ov = team.overrides.get("planner")
    args = ov.args if ov else []
    for i, a in enumerate(args):
        if a == flag and i + 1 < len(args):
            return args[i + 1]
        if a.startswith(flag + "="):
            return a.split("=", 1)[1]
    return None


def with_console(team, args, out: Path) -> Path:
    """A copy of the team file with the console as one more ``[[process]]``."""
    if any(p.name == "console" for p in team.processes):
        return args.team                         # the team runs its own
    key = console_proc.key_file_for(team, out, EPHEMERAL_KEY)
    path = out / "team+console.toml"
    path.write_text(args.team.read_text() + console_proc.console_process(
        team, path, key, args.console_port))
    return path


def _replay(args: list[str]) -> int:
    cmd = [sys.executable, "-m", "host.replay", *args]
    print("$ " + " ".join(cmd[1:]), flush=True)
    return subprocess.run(cmd).returncode


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    return run_main(lambda: run(args))


def run(args) -> int:
    team = team_mod.load(args.team, known_daemons=DAEMONS)
    has_planner = "planner" in team.base_daemons
    duration = args.duration if args.duration is not None else (75.0 if has_planner else 10.0)
    out = args.out
    out.mkdir(parents=True, exist_ok=True)
    log = out / "run.lcmlog"
    if log.exists():
        log.unlink()
    team_path = args.team if args.no_console else with_console(team, args, out)
    cmd = [sys.executable, "-m", "mrobot_launch", str(team_path), "--duration", str(duration),
           "--log-dir", str(out), "-v", "--time-source", args.time_source]
    if args.time_scale is not None:
        if args.time_source != "bus":
            print("demo: --time-scale: only with --time-source bus", file=sys.stderr)
            return EXIT_USAGE
        cmd += ["--time-scale", str(args.time_scale)]
    try:       # the launcher runs isolated whether or not the demo was started that way
        argv, env, mode = isolate.isolated_command(cmd, require=args.require_netns)
    except RuntimeError as e:
        print(f"demo: {e}", file=sys.stderr)
        return isolate.EXIT_CANNOT_ISOLATE
    print(f"demo: team {team.name} ({len(team.robots)} robots), {duration:g} s "
          f"({'simulated' if args.time_source == 'bus' else 'wall'} clock), "
          f"isolation={mode}, output {out}", flush=True)
    t0 = time.monotonic()
    if args.no_console:
        rc = subprocess.run(argv, env=env).returncode
    else:
        (out / "console.log").unlink(missing_ok=True)
        console_proc.follow_urls(console_proc.file_lines(out / "console.log"), "demo",
                                 args.console_port, timeout_s=min(60.0, duration))
        try:      # a new namespace gets the console's port forwarded to this machine
            rc = portforward.run_forwarding(cmd, args.console_port, isolate.isolated_command,
                                            require=args.require_netns)
        except OSError as e:
            print(f"demo: --console-port {args.console_port}: {e} (choose another port, or "
                  f"--no-console)", file=sys.stderr)
            return EXIT_LINK
    print(f"demo: launcher exited {rc} after {time.monotonic() - t0:.1f} s", flush=True)
    if rc != 0:
        return rc
    if not log.exists() or log.stat().st_size == 0:
        print(f"demo: no log recorded at {log}", file=sys.stderr)
        return EXIT_LINK
    rc = _replay(["info", str(log)])
    if rc == 0 and has_planner:
        margs = ["metrics", str(log), "--plots", str(out), "--json-out", str(out / "metrics.json")]
        desired = planner_arg(team, "--desired-distance")
        if desired:
            margs += ["--desired-distance", desired]
        rc = _replay(margs)
    print(f"demo: Foxglove: `python -m host.replay export {log} --out {out} --format mcap`; "
          f"live: `foxglove` in [base] daemons, ws://127.0.0.1:8765 (docs/replay.md)", flush=True)
    print(f"demo: log and outputs in {out}", flush=True)
    return EXIT_OK if rc == 0 else rc


if __name__ == "__main__":
    sys.exit(main())
