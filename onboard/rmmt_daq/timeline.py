"""When each part of the running command happened, for the journal's ``done`` record
(``timing``: ``[[mark, seconds since the command was taken], ...]``) and the scan's time
breakdown (``sim.rmmt.timeline``).

Marks: ``drive <what>`` (a motion goal sent), ``reached`` (within tolerance, the stop
sent), ``stopped`` (a robot state below the stop speed: the drive is done), ``still`` (a robot state at rest: the settle
starts), ``pulses out`` (the board
has played the movement and the box counts it), ``trigger`` (the line raised),
``scan`` (the box's new scan seen), ``read`` (its readings fetched and the error queue
checked), ``done``."""
from __future__ import annotations


class CommandTimeline:
    def __init__(self, now: float):
        self.t0 = now
        self.marks: list[list] = []

    def mark(self, what: str, now: float):
        self.marks.append([what, round(now - self.t0, 3)])

    def as_json(self) -> list:
        return [list(m) for m in self.marks]
