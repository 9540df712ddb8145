"""A stand-in for NI's ``nidaqmx`` package (tests only): the calls the NI back end makes,
with the real API's signatures (``Task(new_task_name="")``,
``task.do_channels.add_do_chan(lines, name_to_assign_to_lines="",
line_grouping=LineGrouping.CHAN_FOR_ALL_LINES)``, ``task.write(data,
auto_start=AUTO_START_UNSET, timeout=10.0)``, ``start``, ``stop``, ``close``), and a
device ``Dev1`` with ``port0`` of 8 lines. Every write is recorded with its time and
thread: ``WRITES`` = [(time.monotonic(), thread id, value)]; ``WRITE_DELAY_S`` maps a
write's index to a delay (a slow USB round trip)."""
from __future__ import annotations

import re
import threading
import time

from nidaqmx.constants import LineGrouping
from nidaqmx.errors import DaqError

__all__ = ["Task", "DaqError", "WRITES", "WRITE_DELAY_S", "DEVICES"]

AUTO_START_UNSET = object()
DEVICES = {"Dev1": {"port0": 8}}
WRITES: list[tuple[float, int, int]] = []
WRITE_DELAY_S: dict[int, float] = {}
_lock = threading.Lock()


class _DOChannel:
    def __init__(self, name: str, nlines: int, grouping):
        self.name, self.nlines, self.grouping = name, nlines, grouping


class _DOChannelCollection:
    def __init__(self, task):
        self._task = task
        self._chans: list[_DOChannel] = []

    def add_do_chan(self, lines, name_to_assign_to_lines="", line_grouping=LineGrouping.CHAN_FOR_ALL_LINES):
        m = re.fullmatch(r"(\w+)/(port\d+)/line(\d+)(?::(\d+))?", lines)
        if not m:
            raise DaqError(f"Physical channel name not valid: {lines}", -201003)
        dev, port, lo, hi = m.group(1), m.group(2), int(m.group(3)), int(m.group(4) or m.group(3))
        if dev not in DEVICES:
            raise DaqError(f"Device identifier is invalid: {dev}", -200220)
        if port not in DEVICES[dev] or not 0 <= lo <= hi < DEVICES[dev][port]:
            raise DaqError(f"Physical channel does not exist: {lines}", -200170)
        if not isinstance(line_grouping, LineGrouping):
            raise TypeError("line_grouping must be a LineGrouping")
        ch = _DOChannel(name_to_assign_to_lines or lines, hi - lo + 1, line_grouping)
        self._chans.append(ch)
        return ch


class Task:
    def __init__(self, new_task_name=""):
        self.name = new_task_name
        self.do_channels = _DOChannelCollection(self)
        self.started = False
        self.closed = False

    def _check(self):
        if self.closed:
            raise DaqError("Task specified is invalid or does not exist.", -200088)

    def start(self):
        self._check()
        self.started = True

    def stop(self):
        self._check()
        self.started = False

    def close(self):
        self.closed = True

    def write(self, data, auto_start=AUTO_START_UNSET, timeout=10.0):
        self._check()
        chans = self.do_channels._chans
        if len(chans) != 1 or chans[0].grouping != LineGrouping.CHAN_FOR_ALL_LINES:
            raise DaqError("Write cannot be performed: one channel for all lines expected here", -200524)
        if not isinstance(data, int) or isinstance(data, bool) or not 0 <= data < (1 << chans[0].nlines):
            raise DaqError(f"Data to write {data!r} does not fit {chans[0].nlines} lines", -200561)
        if not self.started and auto_start is False:
            raise DaqError("Task is not running", -200479)
        with _lock:
            i = len(WRITES)
        time.sleep(WRITE_DELAY_S.get(i, 0.0))
        with _lock:
            WRITES.append((time.monotonic(), threading.get_ident(), data))
        return 1
