"""A time scale shared by the simulators and the daemons (an injected clock).

``ScaledClock(scale, anchor)`` runs ``scale`` times faster than the wall clock:

* ``time()``      = ``anchor + scale * (wall_time - anchor)`` (epoch seconds, so every
  process given the same ``anchor`` and ``scale`` agrees on the time, and message
  ``utime`` stamps and freshness windows keep their meaning across processes);
* ``monotonic()`` = ``scale * time.monotonic()`` (local deadlines);
* ``rate``        = ``scale``: :class:`mrobot_common.daemon.Loop` divides its select
  wait by it, so a timer 0.1 simulated seconds away sleeps 0.1/scale wall seconds.

Modelled durations (the thermal scanner's 3 s settle and 2 s trigger, the firmware's
SIP cycle, watchdogs) stay what they are in simulated seconds; only the wall time
they take shrinks.

Command lines: :func:`add_time_args` adds ``--time-scale K`` and ``--time-anchor T``
(defaults ``$MROBOT_TIME_SCALE`` and ``$MROBOT_TIME_ANCHOR``); :func:`clock_from_args`
builds the clock. A scale other than 1 needs an anchor (every cooperating process must
use the same one), else it is a usage error naming the option. The demo and the tests
set both variables once, so every child process inherits them.

A scaled clock cannot hold back: a process the machine starves falls behind the others.
``--time-source bus`` (``$MROBOT_TIME_SOURCE=bus``, :func:`bus_env`) makes
:func:`clock_from_args` return a :class:`mrobot_common.busclock.BusClock` instead, which
follows the time ``python -m sim.clock`` publishes in lock-step with every process's
progress (see ``docs/foundation.md``, "Simulated time").
"""
from __future__ import annotations

import math
import os
import sys
import time

from mrobot_common import cliargs
from mrobot_common.daemon import Clock, ConfigError

ENV_SCALE = "MROBOT_TIME_SCALE"
ENV_ANCHOR = "MROBOT_TIME_ANCHOR"
ENV_SOURCE = "MROBOT_TIME_SOURCE"
SOURCES = ("wall", "bus")
MAX_SCALE = 1000.0


class ScaledClock(Clock):
    """Wall clock sped up ``scale`` times around a shared epoch ``anchor`` (seconds)."""

    def __init__(self, scale: float = 1.0, anchor: float | None = None):
        if not (math.isfinite(scale) and 0 < scale <= MAX_SCALE):
            raise ValueError(f"time scale must be in (0, {MAX_SCALE:g}], got {scale!r}")
        self.rate = float(scale)
        self.anchor = float(time.time() if anchor is None else anchor)

    def monotonic(self) -> float:
        return self.rate * time.monotonic()

    def time(self) -> float:
        return self.anchor + self.rate * (time.time() - self.anchor)

    def __repr__(self):
        return f"ScaledClock(scale={self.rate:g}, anchor={self.anchor:.3f})"


def add_time_args(parser) -> None:
    g = parser.add_argument_group("simulated time")
    g.add_argument("--time-scale", type=cliargs.float_range(0.0, MAX_SCALE, lo_open=True),
                   default=None, metavar="K",
                   help=f"run K times faster than the wall clock (simulation; default "
                        f"${ENV_SCALE} or 1). Every process of one simulation needs the same "
                        f"K and --time-anchor")
    g.add_argument("--time-anchor", type=cliargs.nonneg_float, default=None, metavar="T",
                   help=f"epoch seconds the scaled clock is anchored at (default ${ENV_ANCHOR}; "
                        f"required when K != 1)")
    g.add_argument("--time-source", choices=SOURCES, default=None,
                   help=f"wall: the (scaled) wall clock; bus: follow the simulated time that "
                        f"python -m sim.clock publishes on SIM_CLOCK, in lock-step (default "
                        f"${ENV_SOURCE} or wall; with bus --time-scale/--time-anchor are the "
                        f"master's)")


def _env_float(env, name: str, check) -> float | None:
    text = env.get(name)
    if text in (None, ""):
        return None
    try:
        return check(text)
    except Exception as e:  # argparse.ArgumentTypeError and friends
        raise ConfigError(f"${name}: {e}") from None


def _process_name() -> str:
    spec = getattr(sys.modules.get("__main__"), "__spec__", None)
    name = getattr(spec, "name", None) or os.path.basename(sys.argv[0] or "python")
    return name.removesuffix(".__main__")


def time_source(args, env=None) -> str:
    env = os.environ if env is None else env
    src = getattr(args, "time_source", None) or env.get(ENV_SOURCE) or "wall"
    if src not in SOURCES:
        raise ConfigError(f"${ENV_SOURCE}: {src!r} is not one of {', '.join(SOURCES)}")
    return src


def clock_from_args(args, env=None, name: str | None = None) -> Clock:
    """The process clock from ``--time-source``/``--time-scale``/``--time-anchor`` (or
    the environment). A bus clock opens its own LCM instance on ``--lcm-url`` (else
    ``$LCM_DEFAULT_URL``) and waits for the clock master; ``name`` (default: the running
    module) is how the master lists this process."""
    env = os.environ if env is None else env
    if time_source(args, env) == "bus":
        from mrobot_common.busclock import BusClock
        from mrobot_common.lcmbus import resolve_url
        return BusClock(resolve_url(getattr(args, "lcm_url", None), env), name or _process_name())
    scale = args.time_scale
    if scale is None:
        scale = _env_float(env, ENV_SCALE, cliargs.float_range(0.0, MAX_SCALE, lo_open=True))
    anchor = args.time_anchor
    if anchor is None:
        anchor = _env_float(env, ENV_ANCHOR, cliargs.nonneg_float)
    if scale is None or scale == 1.0:
        return Clock()
    if anchor is None:
        raise ConfigError(f"--time-scale {scale:g} needs --time-anchor (or ${ENV_ANCHOR}): "
                          "every process of the simulation must share one anchor")
    return ScaledClock(scale, anchor)


def scaled_env(scale: float, anchor: float | None = None, env=None) -> dict:
    """A copy of ``env`` with the time-scale variables set (for child processes)."""
    out = dict(os.environ if env is None else env)
    out[ENV_SCALE] = repr(float(scale))
    out[ENV_ANCHOR] = repr(float(time.time() if anchor is None else anchor))
    out.pop(ENV_SOURCE, None)
    return out


def bus_env(env=None) -> dict:
    """A copy of ``env`` whose processes follow ``python -m sim.clock`` (for children)."""
    out = dict(os.environ if env is None else env)
    out[ENV_SOURCE] = "bus"
    out.pop(ENV_SCALE, None)
    out.pop(ENV_ANCHOR, None)
    return out
