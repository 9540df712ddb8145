"""Generator tasks on the daemon's select loop (no threads, no busy waiting).

A task is a generator; what it yields says what it waits for:

* :class:`Sleep` ``(seconds)``: a timer;
* :class:`Until` ``(predicate, timeout_s)``: resumes with True when the predicate holds
  (checked whenever the daemon calls :meth:`Runner.kick`, i.e. on every input event),
  False on timeout;
* :class:`~onboard.drivers.mmt_box.Request` / :class:`~onboard.drivers.mmt_box.Send`:
  a line to the interface box, resuming with its reply line (None on timeout).

So an acquisition reads top to bottom (move, stop, settle, trigger, fetch, commit)
while the loop keeps serving LCM, the box and the data board.
"""
from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import Callable

from onboard.drivers.mmt_box import Request, Send

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class Sleep:
    seconds: float


@dataclass(frozen=True)
class Until:
    predicate: Callable[[], bool]
    timeout_s: float


class Cancelled(Exception):
    """Thrown into a task that is cancelled (it may clean up)."""


class Task:
    def __init__(self, runner: "Runner", gen, name: str, on_done):
        self.runner = runner
        self.gen = gen
        self.name = name
        self.on_done = on_done
        self.wait = None            # what it waits for
        self.timer = None
        self.done = False

    def _clear_wait(self):
        if self.timer is not None:
            self.runner.loop.cancel(self.timer)
            self.timer = None
        self.wait = None

    def resume(self, value=None, exc: BaseException | None = None):
        self._clear_wait()
        while not self.done:
            try:
                req = self.gen.throw(exc) if exc is not None else self.gen.send(value)
            except StopIteration as stop:
                self._finish(stop.value, None)
                return
            except Exception as e:  # the task failed
                self._finish(None, e)
                return
            exc = None
            value = None
            if isinstance(req, Send):
                if not self.runner.box_send(req.line, self):
                    exc = ConnectionError("interface box link is down")
                continue
            if isinstance(req, Request):
                if not self.runner.box_send(req.line, self):
                    exc = ConnectionError("interface box link is down")
                    continue
                self.wait = req
                self.timer = self.runner.loop.call_later(req.timeout_s, lambda: self.resume(None))
                self.runner.kick()
                return
            if isinstance(req, Sleep):
                self.wait = req
                self.timer = self.runner.loop.call_later(max(0.0, req.seconds), lambda: self.resume(None))
                return
            if isinstance(req, Until):
                if req.predicate():
                    value = True
                    continue
                self.wait = req
                self.timer = self.runner.loop.call_later(req.timeout_s, lambda: self.resume(False))
                return
            exc = TypeError(f"task {self.name} yielded {req!r}")

    def poke(self):
        w = self.wait
        if isinstance(w, Until) and w.predicate():
            self.resume(True)
        elif isinstance(w, Request):
            line = self.runner.box_take()
            if line is not None:
                self.resume(line)

    def cancel(self):
        if not self.done:
            self.resume(exc=Cancelled())
            if not self.done:               # it ignored the cancellation
                self.gen.close()
                self._finish(None, Cancelled())

    def _finish(self, result, exc):
        self._clear_wait()
        self.done = True
        self.runner.tasks.discard(self)
        if self.on_done is not None:
            self.on_done(result, exc)


class Runner:
    def __init__(self, loop, box_link_getter: Callable[[], object]):
        self.loop = loop
        self._link = box_link_getter
        self.tasks: set[Task] = set()
        self._kicking = False
        self._again = False

    def start(self, gen, name: str, on_done=None) -> Task:
        t = Task(self, gen, name, on_done)
        self.tasks.add(t)
        t.resume(None)
        return t

    def box_send(self, line: str, task: Task) -> bool:
        link = self._link()
        if link is None:
            return False
        try:
            link.send(line)
        except OSError as e:
            log.warning("interface box write failed: %s", e)
            return False
        return True

    def box_take(self):
        link = self._link()
        return link.take() if link is not None else None

    def kick(self):
        """Re-check what every task waits for (call on each input event)."""
        if self._kicking:
            self._again = True
            return
        self._kicking = True
        try:
            while True:
                self._again = False
                for t in list(self.tasks):
                    if not t.done:
                        t.poke()
                if not self._again:
                    break
        finally:
            self._kicking = False

    def cancel_all(self):
        for t in list(self.tasks):
            t.cancel()
