"""``python -m host.replay COMMAND LOG ...``: tools over recorded LCM logs.

Each command is a module of this package exposing ``register(subparsers)``;
add a new tool by adding its module name to :data:`COMMANDS`.
"""
from __future__ import annotations

import argparse
import importlib
import sys

from mrobot_common.daemon import EXIT_LINK, EXIT_USAGE

COMMANDS = ["info", "metrics"]


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m host.replay",
                                description="Tools over recorded LCM logs.",
                                epilog="exit codes: 0 ok, 1 log unreadable, 2 usage error")
    sub = p.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name in COMMANDS:
        importlib.import_module(f"host.replay.{name}").register(sub)
    return p


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.func(args) or 0
    except FileNotFoundError as e:
        print(f"error: {e}", file=sys.stderr)
        return EXIT_LINK
    except OSError as e:
        print(f"error: {e}", file=sys.stderr)
        return EXIT_LINK
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        return EXIT_USAGE


if __name__ == "__main__":
    sys.exit(main())
