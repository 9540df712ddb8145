"""Process replay: feed a recorded log through a daemon's core in lockstep and compare
what it publishes with a reference log.

The core runs on an in-process bus (``memq://``) with an injected
:class:`mrobot_common.daemon.FakeClock`. For each input record, in log order, the driver
first runs the core's periodic work that falls due before the record's time (advancing
the clock to each deadline), then sets the clock to the record's time, publishes the
record's bytes unchanged, handles everything pending and calls the core's ``after_input``
hook. A core with timers of its own (an event loop) says when the next is due
(``next_due_us``) and the driver runs it there (``run_due``), in time order with the
ticks and the records. Every message the core publishes on an output channel is captured
with the clock's time. Same input, same code: same outputs, bit for bit.

Comparison (:func:`compare`) decodes reference and replay messages with the registry
types, flattens them to columns (:mod:`host.replay.schema`) and compares column by column
per channel, in order: named ignored fields are skipped, numbers within a tolerance
(absolute + relative; a tolerance's column may be a glob, ``temperature_c_*``) are
equal, and every difference is listed readably
(``R1_MOTION_CMD #17 at +3.400 s: accel_mps2 0.0123 != reference 0.0124``). The
reference is an LCM log; :func:`write_log` re-records it (the tests' ``--update-refs``).
"""
from __future__ import annotations

import fnmatch
import math
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

from mrobot_common import channels
from mrobot_common.daemon import FakeClock
from mrobot_common.lcmbus import Bus
from host.replay import logread, schema


@dataclass
class Output:
    utime: int          # replay clock when published [us]
    channel: str
    data: bytes


@dataclass
class Spec:
    """One daemon core under replay.

    ``build(bus, clock)`` returns the core; it may have ``tick()`` (run every
    ``period_s`` of log time), ``after_input()`` (after every input record),
    ``next_due_us()`` and ``run_due()`` (its own timers: the log time of the next one,
    None for none, and running what is due; the driver sets the clock there first) and
    ``close()`` (after the replay).
    ``ignore`` names flattened columns never compared (``"*"`` for every channel or a
    registry key such as ``"MOTION_CMD"``); ``unordered`` names list columns whose order
    carries no meaning (compared sorted); ``tolerance`` gives per-column absolute
    tolerances (``"*"`` default for all float columns; keys may be globs) and ``rel_tol``
    a relative one. ``input_log``: the log the spec is replayed on, when it is not the
    default one of :mod:`host.replay.specs`."""
    name: str
    inputs: str                           # regex of the log channels fed in
    outputs: str                          # regex of the channels compared
    build: Callable
    period_s: float | None = None
    ignore: dict = field(default_factory=dict)
    unordered: dict = field(default_factory=dict)   # list columns compared as sets, same keys
    tolerance: dict = field(default_factory=lambda: {"*": 1e-9})
    rel_tol: float = 1e-9
    compare_time: bool = True             # compare publish times too (column "publish_utime_us")
    input_log: Path | None = None


class ReplayClock(FakeClock):
    """FakeClock kept in whole microseconds of log time (no drift from float sums)."""

    def __init__(self, t0_us: int):
        super().__init__(t0_us / 1e6)
        self.t0_us = self.now_us = int(t0_us)

    def set_us(self, t_us: int):
        if t_us > self.now_us:
            self.now_us = int(t_us)
            self._wall = self.now_us / 1e6
            self._mono = (self.now_us - self.t0_us) / 1e6

    def advance(self, dt: float):
        self.set_us(self.now_us + round(dt * 1e6))

    def utime(self) -> int:
        return self.now_us


class _Capture:
    """Outputs of the core, minus the input records the driver itself injected."""

    def __init__(self, clock):
        self.clock = clock
        self.injected: dict[str, list[bytes]] = {}
        self.out: list[Output] = []

    def inject(self, channel: str, data: bytes):
        self.injected.setdefault(channel, []).append(data)

    def __call__(self, channel, data):
        mine = self.injected.get(channel)
        if mine and mine[0] == data:
            mine.pop(0)
            return
        self.out.append(Output(self.clock.utime(), channel, bytes(data)))


def run(spec: Spec, log_path, start_us: int | None = None, end_us: int | None = None,
        lc=None) -> list[Output]:
    """Replay ``log_path`` through ``spec``'s core; returns the captured outputs."""
    import lcm
    lc = lc or lcm.LCM("memq://")
    rx_in = re.compile(spec.inputs)      # full channel names, as LCM subscriptions match
    t0 = start_us if start_us is not None else logread.first_timestamp(log_path)
    if t0 is None:
        return []
    clock = ReplayClock(t0)
    bus = Bus(lc, clock.monotonic, clock.utime)
    cap = _Capture(clock)
    lc.subscribe(spec.outputs, cap)
    core = spec.build(bus, clock)
    tick = getattr(core, "tick", None) if spec.period_s else None
    after = getattr(core, "after_input", None)
    due = getattr(core, "next_due_us", None)
    period_us = round(spec.period_s * 1e6) if tick else 0
    next_tick = t0 + period_us if tick else math.inf

    def run_ticks(until_us: int):
        """The ticks and the core's own timers due up to ``until_us``, in time order."""
        nonlocal next_tick
        while True:
            nd = due() if due else None
            nd = math.inf if nd is None else nd
            n = min(next_tick, nd)
            if n > until_us:
                return
            clock.set_us(n)
            if n == next_tick:
                tick()
                bus.drain(0.0)
                next_tick += period_us
            if n == nd:
                core.run_due()
                bus.drain(0.0)

    last = t0
    try:
        for ev in logread.raw_events(log_path, start_offset=logread.offset_at(log_path, t0)
                                     if start_us is not None else 0):
            if ev.timestamp < t0 or not rx_in.fullmatch(ev.channel):
                continue
            if end_us is not None and ev.timestamp >= end_us:
                break
            run_ticks(ev.timestamp)
            clock.set_us(ev.timestamp)
            last = ev.timestamp
            cap.inject(ev.channel, ev.data)
            lc.publish(ev.channel, ev.data)
            bus.drain(0.0)
            if after:
                after()
                bus.drain(0.0)
        run_ticks(last)
        return list(cap.out)
    finally:
        close = getattr(core, "close", None)
        if close:
            close()


# ---------------------------------------------------------------------- logs
def write_log(path, outputs: list[Output]) -> Path:
    """Write outputs as an LCM log (``lcm.EventLog``, readable by every LCM tool)."""
    import lcm
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    log = lcm.EventLog(str(path), "w", overwrite=True)
    try:
        for o in outputs:
            log.write_event(o.utime, o.channel, o.data)
    finally:
        log.close()
    return path


def read_log(path) -> list[Output]:
    return [Output(e.timestamp, e.channel, e.data) for e in logread.raw_events(path)]


# ---------------------------------------------------------------------- comparing
@dataclass
class Difference:
    channel: str
    index: int          # message number on the channel
    t_s: float          # seconds after the first reference message
    column: str
    replay: object
    reference: object

    def __str__(self):
        return (f"{self.channel} #{self.index} at +{self.t_s:.3f} s: {self.column} "
                f"{_fmt(self.replay)} != reference {_fmt(self.reference)}")


@dataclass
class Report:
    spec: str
    channels: dict = field(default_factory=dict)    # channel -> (replay n, reference n)
    differences: list[Difference] = field(default_factory=list)
    count_mismatch: dict = field(default_factory=dict)

    @property
    def ok(self) -> bool:
        return not self.differences and not self.count_mismatch

    def summary(self, max_lines: int = 25) -> str:
        verdict = "outputs match the reference" if self.ok else "outputs DIFFER from the reference"
        lines = [f"process replay '{self.spec}': {verdict}"]
        for ch, (n, m) in sorted(self.count_mismatch.items()):
            lines.append(f"  {ch}: {n} messages in the replay, {m} in the reference")
        # the elements of a flattened array (temperature_c_0 ... _71) count as one field
        per: dict[tuple, tuple[set, set]] = {}
        for d in self.differences:
            msgs, cols = per.setdefault((d.channel, _ARRAY_ELEMENT.sub("_*", d.column)),
                                        (set(), set()))
            msgs.add(d.index)
            cols.add(d.column)
        for (ch, col), (msgs, cols) in sorted(per.items()):
            many = f" ({len(cols)} elements)" if len(cols) > 1 else ""
            lines.append(f"  {ch}.{col}{many}: {len(msgs)} message(s) differ")
        for d in self.differences[:max_lines]:
            lines.append("    " + str(d))
        if len(self.differences) > max_lines:
            lines.append(f"    ... {len(self.differences) - max_lines} more")
        return "\n".join(lines)


_ARRAY_ELEMENT = re.compile(r"_[0-9]+$")


def _fmt(v):
    if isinstance(v, float):
        r = repr(v)
        return r if len(r) <= 12 else f"{v:.10g}"
    if isinstance(v, (bytes, bytearray)):
        return v[:8].hex() + ("..." if len(v) > 8 else "")
    return repr(v)


def _named(table: dict, channel: str) -> set:
    """Columns ``table`` names for a channel ("*", its registry key or pattern, its name)."""
    out = set(table.get("*", ()))
    hit = channels.lookup(channel)
    if hit is not None:
        key = hit[0].pattern.replace("R{id}_", "")
        out |= set(table.get(key, ())) | set(table.get(hit[0].pattern, ()))
    out |= set(table.get(channel, ()))
    return out


def _tolerance(table: dict, col: str) -> float:
    """The column's tolerance: its own, else the first glob matching it, else ``"*"``."""
    if col in table:
        return table[col]
    for pat, tol in table.items():
        if pat != "*" and fnmatch.fnmatchcase(col, pat):
            return tol
    return table.get("*", 0.0)


def _rows(channel: str, msgs: list[Output]):
    hit = channels.lookup(channel)
    if hit is None:
        return ["data"], [(m.utime, (m.data,)) for m in msgs]
    cls = hit[0].type
    flat = schema.flattener(cls)
    cols = [c.name for c in schema.columns(cls)]
    return cols, [(m.utime, flat(cls.decode(m.data))) for m in msgs]


def _equal(a, b, tol: float, rel: float) -> bool:
    if isinstance(a, float) or isinstance(b, float):
        if isinstance(a, (int, float)) and isinstance(b, (int, float)):
            if math.isnan(a) and math.isnan(b):
                return True
            return abs(a - b) <= tol + rel * max(abs(a), abs(b))
        return False
    if isinstance(a, tuple) and isinstance(b, tuple):
        return len(a) == len(b) and all(_equal(x, y, tol, rel) for x, y in zip(a, b))
    return a == b


def compare(spec: Spec, replay: list[Output], reference: list[Output]) -> Report:
    rep = Report(spec.name)
    by_r: dict[str, list] = {}
    by_f: dict[str, list] = {}
    for o in replay:
        by_r.setdefault(o.channel, []).append(o)
    for o in reference:
        by_f.setdefault(o.channel, []).append(o)
    t_ref0 = reference[0].utime if reference else (replay[0].utime if replay else 0)
    for ch in sorted(set(by_r) | set(by_f)):
        a, b = by_r.get(ch, []), by_f.get(ch, [])
        rep.channels[ch] = (len(a), len(b))
        if len(a) != len(b):
            rep.count_mismatch[ch] = (len(a), len(b))
        ign = _named(spec.ignore, ch)
        unordered = _named(spec.unordered, ch)
        cols, ra = _rows(ch, a)
        _, rb = _rows(ch, b)
        for k, ((ta, va), (tb, vb)) in enumerate(zip(ra, rb)):
            t_s = (tb - t_ref0) / 1e6
            if spec.compare_time and "publish_utime_us" not in ign and ta != tb:
                rep.differences.append(Difference(ch, k, t_s, "publish_utime_us", ta, tb))
            for col, x, y in zip(cols, va, vb):
                if col in ign:
                    continue
                if col in unordered:
                    x, y = tuple(sorted(x)), tuple(sorted(y))
                tol = _tolerance(spec.tolerance, col)
                if not _equal(x, y, tol, spec.rel_tol):
                    rep.differences.append(Difference(ch, k, t_s, col, x, y))
    return rep


def check(spec: Spec, input_log, reference_log, update: bool = False) -> Report:
    """Replay and compare; with ``update`` write the reference instead (returns a clean
    report of the new reference). ``input_log`` None: the spec's own."""
    outputs = run(spec, input_log or spec.input_log)
    if update:
        write_log(reference_log, outputs)
    ref = read_log(reference_log)
    return compare(spec, outputs, ref)
