"""``python -m onboard.rmmt_daq [export|send|info] ...``: the daemon, or a subcommand."""
import sys

SUBCOMMANDS = {"export": "onboard.rmmt_daq.export:main", "info": "onboard.rmmt_daq.export:info_main",
               "send": "onboard.rmmt_daq.send:main"}


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    if argv and argv[0] in SUBCOMMANDS:
        mod, func = SUBCOMMANDS[argv[0]].split(":")
        return getattr(__import__(mod, fromlist=[func]), func)(argv[1:])
    from onboard.rmmt_daq.daemon import main as daemon_main
    return daemon_main(argv)


if __name__ == "__main__":
    sys.exit(main())
