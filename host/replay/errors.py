"""Errors of the replay tools and their exit codes (see ``python -m host.replay --help``)."""
from __future__ import annotations

from host.replay.logread import LogError  # noqa: F401  (exit 1: the log cannot be used)


class UsageError(Exception):
    """A bad combination of options or an unsafe request. Exit code 2."""
