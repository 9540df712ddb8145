"""``python -m host.replay COMMAND LOG ...``: tools over recorded LCM logs.

Each command is a module of this package exposing ``register(subparsers)``;
add a new tool by adding its module name to :data:`COMMANDS`.

Exit codes (the project's convention): 0 ok; 1 the log is missing, unreadable, not an
LCM log, or lacks what the command needs, or an output cannot be written; 2 usage
(bad option values, refused unsafe playback).
"""
from __future__ import annotations

import argparse
import importlib
import sys

from mrobot_common.daemon import EXIT_LINK, EXIT_USAGE
from host.replay.errors import LogError, UsageError

COMMANDS = ["info", "export", "plot", "metrics", "play"]
EPILOG = ("exit codes: 0 ok, 1 log missing/unreadable/not an LCM log or an output cannot be "
          "written, 2 usage error")


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m host.replay",
                                description="Tools over recorded LCM logs: info, export "
                                            "(CSV, Parquet, MCAP), plot, metrics, play.",
                                epilog=EPILOG)
    sub = p.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name in COMMANDS:
        importlib.import_module(f"host.replay.{name}").register(sub)
    return p


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.func(args) or 0
    except UsageError as e:
        print(f"error: {e}", file=sys.stderr)
        return EXIT_USAGE
    except (LogError, OSError) as e:
        print(f"error: {e}", file=sys.stderr)
        return EXIT_LINK
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
