"""``python -m host.localizer <subcommand> ...``: the localiser's command-line tools.

Subcommands come from a small table of modules, each exposing ``register(subparsers)``
which adds its parser and sets ``func`` (called with the parsed args, returns an exit
code).  To add a subcommand, write ``host/localizer/cli_<name>.py`` with ``register`` and
add it to ``SUBCOMMAND_MODULES``.
"""
from __future__ import annotations

import argparse
import importlib
import sys

SUBCOMMAND_MODULES = [
    "host.localizer.cli_solve",
    "host.localizer.error_analysis",
    "host.localizer.detect", "host.localizer.calibrate", "host.localizer.daemon",
    "host.localizer.teamd",
]
# subcommand name -> module, so that a command imports only its own module (the solver's
# stream starts in a fraction of the time the full set of imports takes)
SUBCOMMAND_NAMES = {"solve": "host.localizer.cli_solve", "tables": "host.localizer.error_analysis",
                    "detect": "host.localizer.detect", "calibrate": "host.localizer.calibrate",
                    "daemon": "host.localizer.daemon", "team": "host.localizer.teamd"}

EPILOG = """\
subcommands: run `python -m host.localizer <subcommand> --help` for details.
exit codes: 0 success, 1 runtime failure, 2 usage or configuration error."""


def build_parser(only: str | None = None) -> argparse.ArgumentParser:
    """The parser with every subcommand, or with ``only`` the module of that one."""
    p = argparse.ArgumentParser(prog="python -m host.localizer",
                                description="Single-camera localisation tools.",
                                epilog=EPILOG,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="command", metavar="<subcommand>")
    for name in ([only] if only else SUBCOMMAND_MODULES):
        importlib.import_module(name).register(sub)
    return p


def main(argv=None) -> int:
    args_in = sys.argv[1:] if argv is None else list(argv)
    first = args_in[0] if args_in else None
    parser = build_parser(SUBCOMMAND_NAMES.get(first))
    args = parser.parse_args(args_in)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    return int(args.func(args) or 0)


if __name__ == "__main__":
    sys.exit(main())
