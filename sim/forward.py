"""``python -m sim.forward [--require] PORT -- CMD...``: run CMD in the private network
namespace of :mod:`sim.isolate` with its TCP port PORT reachable at 127.0.0.1:PORT of
this machine (:mod:`mrobot_common.portforward`), e.g. the console of ``make demo-rmmt``.
Exit code: CMD's; 3 if --require and no namespace can be made; 1 if PORT is taken here."""
from __future__ import annotations

import argparse
import sys

from mrobot_common import portforward
from mrobot_common import isolation as isolate


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m sim.forward", description=__doc__.splitlines()[0])
    p.add_argument("--require", action="store_true",
                   help="fail instead of falling back to ttl=0 when no namespace can be made")
    p.add_argument("port", type=int, help="TCP port, 1..65535")
    p.add_argument("cmd", nargs=argparse.REMAINDER, help="-- CMD [ARGS...]")
    args = p.parse_args(argv)
    cmd = args.cmd[1:] if args.cmd[:1] == ["--"] else args.cmd
    if not cmd:
        p.error("no command given (use: python -m sim.forward PORT -- CMD ...)")
    if not 1 <= args.port <= 65535:
        p.error(f"port: 1..65535, got {args.port}")
    try:
        return portforward.run_forwarding(cmd, args.port, isolate.isolated_command, args.require)
    except RuntimeError as e:
        print(f"sim.forward: {e}", file=sys.stderr)
        return isolate.EXIT_CANNOT_ISOLATE
    except OSError as e:
        print(f"sim.forward: cannot listen on 127.0.0.1:{args.port} here: {e} (another port: "
              f"make CONSOLE_PORT=N)", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
