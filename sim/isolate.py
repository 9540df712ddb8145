"""Run processes inside a private network namespace so simulated LCM traffic
cannot reach a real robot network.

The namespace has only the loopback interface, brought up, with one route:
``239.0.0.0/8 dev lo`` for LCM multicast. Nothing else is reachable. Inside it,
``LCM_DEFAULT_URL`` is set to :data:`ISOLATED_URL` and ``MROBOT_ISOLATION=netns``.

When no namespace can be made (not root and no user namespaces, no
``unshare``/``ip``), the harness says so on stderr and falls back to
:data:`mrobot_common.lcmbus.SIM_FALLBACK_URL` (``ttl=0``, a port distinct from the
robots' default) with ``MROBOT_ISOLATION=ttl0``. ``--require`` makes that an error.

CLI::

    python -m sim.isolate [--require] [--check] -- CMD [ARGS...]

Library: :func:`isolated_command` builds the argv that runs a command isolated;
:func:`run` runs it; :func:`check_isolated` verifies the current namespace.
"""
from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys

from urllib.parse import parse_qs, urlparse

from mrobot_common.daemon import ConfigError
from mrobot_common.lcmbus import SIM_FALLBACK_URL, TEAM_URL

ISOLATED_URL = "udpm://239.255.76.67:7667?ttl=0"
ENV_FLAG = "MROBOT_ISOLATION"
MCAST_ROUTE = "239.0.0.0/8"

EXIT_CANNOT_ISOLATE = 3


def _unshare_argv() -> list[str] | None:
    exe = shutil.which("unshare")
    if exe is None:
        return None
    if os.geteuid() == 0:
        return [exe, "--net"]
    return [exe, "--net", "--map-root-user"]


def can_isolate() -> tuple[bool, str]:
    """Whether a network namespace can be made here, and why not if not."""
    argv = _unshare_argv()
    if argv is None:
        return False, "the 'unshare' program is not installed"
    if shutil.which("ip") is None:
        return False, "the 'ip' program (iproute2) is not installed"
    try:
        res = subprocess.run(argv + ["true"], capture_output=True, text=True, timeout=10)
    except (OSError, subprocess.TimeoutExpired) as e:
        return False, f"unshare failed: {e}"
    if res.returncode != 0:
        return False, f"unshare --net refused: {res.stderr.strip() or res.returncode}"
    return True, ""


def interfaces() -> list[str]:
    """Interfaces of this namespace (``ip -j link``; /sys/class/net shows the mounter's)."""
    out = subprocess.run(["ip", "-j", "link", "show"], capture_output=True, text=True,
                         check=True).stdout
    return sorted(link["ifname"] for link in json.loads(out or "[]"))


def routes() -> list[dict]:
    """All routes of all tables in this namespace (``ip -j route show table all``)."""
    out = subprocess.run(["ip", "-j", "route", "show", "table", "all"],
                         capture_output=True, text=True, check=True).stdout
    return json.loads(out or "[]")


def check_isolated() -> list[str]:
    """Problems that make the current namespace not isolated (empty list = isolated)."""
    problems = []
    ifs = [i for i in interfaces() if i != "lo"]
    if ifs:
        problems.append(f"interfaces other than lo: {', '.join(ifs)}")
    for r in routes():
        dev = r.get("dev")
        if dev != "lo":
            problems.append(f"route via {dev}: {r}")
    return problems


def _setup_inside() -> None:
    subprocess.run(["ip", "link", "set", "lo", "up"], check=True)
    subprocess.run(["ip", "route", "replace", MCAST_ROUTE, "dev", "lo"], check=True)
    problems = check_isolated()
    if problems:
        raise RuntimeError("namespace is not isolated: " + "; ".join(problems))


def isolation_env(mode: str, env: dict | None = None) -> dict:
    env = dict(os.environ if env is None else env)
    env[ENV_FLAG] = mode
    env["LCM_DEFAULT_URL"] = ISOLATED_URL if mode == "netns" else SIM_FALLBACK_URL
    return env


def isolated_command(cmd: list[str], require: bool = False) -> tuple[list[str], dict, str]:
    """argv, environment and mode ("netns" or "ttl0") that run ``cmd`` isolated."""
    if os.environ.get(ENV_FLAG) == "netns" and not check_isolated():
        return list(cmd), isolation_env("netns"), "netns"
    ok, why = can_isolate()
    if ok:
        argv = _unshare_argv() + [sys.executable, "-m", "sim.isolate", "--inside", "--", *cmd]
        return argv, dict(os.environ), "netns"
    if require:
        raise RuntimeError(f"cannot create a private network namespace: {why}")
    print(f"sim.isolate: WARNING: cannot create a private network namespace ({why}); "
          f"falling back to {SIM_FALLBACK_URL} (ttl=0: multicast stays on this host)",
          file=sys.stderr, flush=True)
    return list(cmd), isolation_env("ttl0"), "ttl0"


def run(cmd: list[str], require: bool = False, **kw) -> int:
    argv, env, _ = isolated_command(cmd, require)
    return subprocess.run(argv, env=env, **kw).returncode


def _exec(cmd: list[str], env: dict) -> None:
    try:
        os.execvpe(cmd[0], cmd, env)
    except OSError as e:
        print(f"sim.isolate: cannot run {cmd[0]}: {e}", file=sys.stderr)
        sys.exit(127)


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python -m sim.isolate",
        description="Run a command inside a private network namespace (loopback only, "
                    f"multicast route {MCAST_ROUTE} on lo) so simulated LCM traffic cannot "
                    "leave the machine. Sets LCM_DEFAULT_URL and MROBOT_ISOLATION for it.",
        epilog="Without a namespace (not root, no user namespaces, no unshare/ip) it warns "
               f"and falls back to {SIM_FALLBACK_URL}. Exit code: the command's own; "
               f"{EXIT_CANNOT_ISOLATE} if --require and no namespace can be made; "
               "2 usage error.")
    p.add_argument("--require", action="store_true",
                   help="fail instead of falling back to ttl=0 when no namespace can be made")
    p.add_argument("--check", action="store_true",
                   help="print the isolation state of the current namespace as JSON and exit "
                        "(0 isolated, 1 not)")
    p.add_argument("--inside", action="store_true", help=argparse.SUPPRESS)
    p.add_argument("cmd", nargs=argparse.REMAINDER, help="-- CMD [ARGS...]")
    return p


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    cmd = args.cmd[1:] if args.cmd[:1] == ["--"] else args.cmd
    if args.check:
        problems = check_isolated()
        print(json.dumps({"interfaces": interfaces(), "routes": routes(),
                          "isolated": not problems, "problems": problems,
                          "mode": os.environ.get(ENV_FLAG, "")}))
        return 0 if not problems else 1
    if not cmd:
        build_parser().error("no command given (use: python -m sim.isolate -- CMD ...)")
    if args.inside:
        try:
            _setup_inside()
        except (subprocess.CalledProcessError, RuntimeError, OSError) as e:
            print(f"sim.isolate: namespace set-up failed: {e}", file=sys.stderr)
            return EXIT_CANNOT_ISOLATE
        _exec(cmd, isolation_env("netns"))
    try:
        argv2, env, mode = isolated_command(cmd, args.require)
    except RuntimeError as e:
        print(f"sim.isolate: {e}", file=sys.stderr)
        return EXIT_CANNOT_ISOLATE
    _exec(argv2, env)
    return 0  # not reached


def _udpm_ttl_port(url: str):
    u = urlparse(url)
    if u.scheme != "udpm":
        return None, None
    ttl = parse_qs(u.query).get("ttl", ["0"])[-1]     # lcm's default ttl is 0
    try:
        return int(ttl), u.port or 7667
    except ValueError:
        return None, None


def sim_lcm_url(url: str | None, who="this run") -> tuple[str, str]:
    """The LCM URL a run with simulated robots may use, and a note saying why.

    Inside a verified private network namespace any URL stays on this machine. Outside
    one, only ``memq://`` or a ``udpm`` URL with ``ttl=0`` on a port other than the
    robots' (:data:`TEAM_URL`'s) is allowed; with no URL given the ttl=0 fallback
    :data:`SIM_FALLBACK_URL` is used. Anything else is refused (ConfigError, exit 2).
    """
    if os.environ.get(ENV_FLAG) == "netns" and shutil.which("ip"):
        try:
            problems = check_isolated()
        except (OSError, subprocess.CalledProcessError, ValueError) as e:
            problems = [f"cannot inspect the namespace: {e}"]
        if not problems:
            url = url or ISOLATED_URL
            return url, f"simulated robots: isolated (private network namespace), LCM {url}"
    if url is None:
        return SIM_FALLBACK_URL, (f"simulated robots: NOT in a private network namespace; using "
                                  f"the ttl=0 fallback {SIM_FALLBACK_URL} (multicast stays on "
                                  f"this host, on a port the robots do not use)")
    if url.startswith("memq://"):
        return url, "simulated robots: in-process LCM (memq://)"
    ttl, port = _udpm_ttl_port(url)
    _, team_port = _udpm_ttl_port(TEAM_URL)
    if ttl == 0 and port != team_port:
        return url, (f"simulated robots: NOT in a private network namespace; ttl=0 fallback "
                     f"{url} (multicast stays on this host, port {port} is not the robots')")
    raise ConfigError(
        f"{who}: refusing to run simulated robots on LCM {url}: not in a private network "
        f"namespace, and not ttl=0 on a port other than the robots' {team_port}, so simulated "
        f"commands could reach real robots. Run it through `python -m sim.isolate -- ...` "
        f"(make demo does), or use {SIM_FALLBACK_URL}")


def route_lookup(addr: str) -> str | None:
    """Output of ``ip route get ADDR`` (a routing-table lookup; sends nothing), or None
    when the kernel has no route to ``addr``."""
    res = subprocess.run(["ip", "route", "get", addr], capture_output=True, text=True)
    return res.stdout.strip() if res.returncode == 0 else None


if __name__ == "__main__":
    sys.exit(main())
