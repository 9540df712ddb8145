"""arcosd's callback guard: an exception in one callback is logged, and the loop runs on."""
from __future__ import annotations

import logging

log = logging.getLogger("arcosd")


def guard(fn):
    """Wrap a loop callback (timer, reader, subscription) of the daemon."""
    def wrapped(*a):
        try:
            fn(*a)
        except Exception as e:  # a daemon callback must never take the loop down
            log.exception("internal error in %s: %s", fn.__name__, e)
    wrapped.__name__ = fn.__name__
    return wrapped
