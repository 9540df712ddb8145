"""Argument types for every command line of the project.

Each factory returns an ``argparse`` ``type=`` callable that rejects a bad value with
an :class:`argparse.ArgumentTypeError` naming the value and the accepted range, so
argparse prints ``error: argument --sip-cycle: ...`` and exits 2 (never a traceback,
never a silent default).  NaN and infinities are rejected by every float type.

    p.add_argument("--sip-cycle", type=cliargs.positive_float, default=0.1)
    p.add_argument("--tcp-port", type=cliargs.port)
    p.add_argument("--jobs", type=cliargs.int_range(1, 256))
"""
from __future__ import annotations

import argparse
import math
import re

_INT_RE = re.compile(r"^[+-]?[0-9]+$")


def _float(text: str) -> float:
    try:
        v = float(text)
    except (TypeError, ValueError):
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not math.isfinite(v):
        raise argparse.ArgumentTypeError(f"{text!r} is not a finite number")
    return v


def _int(text: str) -> int:
    if not isinstance(text, str) or not _INT_RE.match(text.strip()):
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer")
    return int(text)


def float_range(lo: float | None = None, hi: float | None = None, *,
                lo_open: bool = False, hi_open: bool = False):
    """Finite float in [lo, hi] (``lo_open``/``hi_open`` exclude the bound)."""
    def parse(text: str) -> float:
        v = _float(text)
        bad_lo = lo is not None and (v <= lo if lo_open else v < lo)
        bad_hi = hi is not None and (v >= hi if hi_open else v > hi)
        if bad_lo or bad_hi:
            raise argparse.ArgumentTypeError(f"{text!r} is out of range: must be {describe()}")
        return v

    def describe() -> str:
        parts = []
        if lo is not None:
            parts.append(("> " if lo_open else ">= ") + f"{lo:g}")
        if hi is not None:
            parts.append(("< " if hi_open else "<= ") + f"{hi:g}")
        return " and ".join(parts) or "finite"

    parse.__name__ = "number"
    return parse


def int_range(lo: int | None = None, hi: int | None = None):
    """Integer in [lo, hi]; ``"3.0"``, ``"nan"`` and booleans are rejected."""
    def parse(text: str) -> int:
        v = _int(text)
        if (lo is not None and v < lo) or (hi is not None and v > hi):
            rng = (f"{lo}..{hi}" if lo is not None and hi is not None
                   else f">= {lo}" if lo is not None else f"<= {hi}")
            raise argparse.ArgumentTypeError(f"{text!r} is out of range: must be {rng}")
        return v

    parse.__name__ = "integer"
    return parse


finite_float = float_range()
positive_float = float_range(0.0, lo_open=True)
nonneg_float = float_range(0.0)
positive_int = int_range(1)
nonneg_int = int_range(0)
port = int_range(1, 65535)
fraction = float_range(0.0, 1.0)
