"""Planning and replanning of the autonomous scan (:mod:`host.rmmt.executor`): the
coverage plan from the daemon's tile and heading, obstacles found on the way (the tile
blocked, turns forbidden on its eight neighbours: a turn swings the cart over them), and
commands the daemon refused (the rest replanned from where it says the cart is, once
what it had taken is done). On the bus clock a plan takes no simulated time
(:func:`mrobot_common.timehold.holding`): the daemons wait for it at the present, so the
scan's simulated time does not follow how long the machine took to plan.

A mixin of :class:`~host.rmmt.executor.ScanExecutor`; it owns the executor's ``free``,
``no_turn``, ``targets``, ``steps``, ``replans`` and ``replan_when_idle``."""
from __future__ import annotations

import logging

import numpy as np

from mrobot_common import rmmt_commands as cm
from mrobot_common.timehold import holding

from . import coverage
from .grid import HEADINGS_DEG, Grid
from .scan_step import ScanFailed, Step

log = logging.getLogger("host.rmmt.executor")


def _at(shape, rc) -> np.ndarray:
    m = np.zeros(shape, bool)
    m[rc] = True
    return m


class Replanner:
    def _replan_if_idle(self, st) -> bool:
        """A replan waiting for the daemon to be idle (a refusal, a fleet's change): made
        once it is; False while what was taken still runs."""
        if self.replan_when_idle:
            if self.sent or st.current_cmd_seq != -1 or st.queue_depth:
                return False                              # what was taken runs first
            self.replan_when_idle = False
            self.pose = (st.tile_x, st.tile_y, st.heading_deg)
            self._plan(first=False)
        return True

    def _refused(self, st, s: Step):
        """The daemon refused a command (its state or the layout): what it had taken runs
        on; then the rest is replanned from where it says the cart is."""
        self.refusals += 1
        self.replans += 1
        log.warning("%s (seq %d) refused: %s; replanning from the daemon's pose", s.word, s.seq,
                    st.last_reject_reason)
        if self.replans > self.max_replans:
            raise ScanFailed(f"{s.word} (seq {s.seq}) refused: {st.last_reject_reason} "
                             f"(more than {self.max_replans} replans)")
        i = self.sent.index(s)
        self.sent = self.sent[:i]                          # taken before it: still to be done
        self.steps.clear()
        self.replan_when_idle = True

    def _blocked(self, st, s: Step):
        b = (st.blocked_tile_x, st.blocked_tile_y)
        self.discovered.append(b)
        log.warning("%s (seq %d) blocked: obstacle on %s (%s); replanning from %s",
                    s.word, s.seq, self._name(b), st.blocked_reason,
                    self._name((st.tile_x, st.tile_y)))
        if self.layout.in_bounds(*b):
            r, c = self._rc(b)
            self.free[r, c] = False
            self._forbid_turns_around((r, c))
        self.pose = (st.tile_x, st.tile_y, st.heading_deg)
        self.sent.clear()
        self.steps.clear()
        self.replans += 1
        if self.replans > self.max_replans:
            raise ScanFailed(f"more than {self.max_replans} replans")
        self._plan(first=False)

    def _forbid_turns_around(self, rc):
        r, c = rc
        self.no_turn[max(0, r - 1):r + 2, max(0, c - 1):c + 2] = True

    def _plan(self, first: bool):
        x, y, h = self.pose
        if not self.layout.is_free(x, y):
            raise ScanFailed(f"the daemon's tile {self._name((x, y))} is not free floor")
        grid = Grid(self.free, self._rc((x, y)), float(h))
        if first:
            self.targets = self.free & coverage.reachable(self.free, grid.start)
            if self.assigned is not None:
                self.targets &= self.assigned
        tg = self.targets & self.free & ~self.done
        if self.avoid is not None:
            grid = Grid(self.free & ~self.avoid | _at(self.free.shape, grid.start), grid.start, float(h))
        with holding(self.clock, "rmmt-plan"):
            p = coverage.plan(grid, tg & grid.free, with_bounds=first,
                              no_turn=self.no_turn if self.no_turn.any() else None)
        if first:
            self.first_plan = p.report()
            self.first_plan["unreachable"] = [self._xy(t) for t in p.unreachable]
        self.steps = self._steps_of(p)
        log.info("%s: %d commands for %d tiles (%d moves, %d turns) from %s heading %d",
                 "plan" if first else f"replan {self.replans}", len(self.steps), int(tg.sum()),
                 p.moves, p.turns, self._name((x, y)), h)

    def _steps_of(self, p) -> list[Step]:
        """The daemon commands of coverage plan ``p``, each with its pose before and after."""
        steps = []
        for i, (cmd, acq) in enumerate(zip([None] + p.commands, p.acquire)):
            if cmd is None and not acq:
                continue
            word = coverage.DAEMON_WORDS[(cmd, bool(acq) if cmd in (None, "f", "b") else False)]
            pose = (*self._xy(p.tiles[i]), HEADINGS_DEG[p.headings[i]])
            pose0 = (*self._xy(p.tiles[max(0, i - 1)]), HEADINGS_DEG[p.headings[max(0, i - 1)]])
            steps.append(Step(word, cm.code_of(word), pose, bool(acq), pose0))
        return steps
