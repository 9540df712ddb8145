"""What a fleet (:mod:`host.rmmt.fleet`) does to a running
:class:`~host.rmmt.executor.ScanExecutor`: a new part of the room, obstacles (a parked
scanner), a plan around another scanner, steps that clear another's way, closing the scan
at the end. Each change takes effect once the commands already sent are done (the
executor's replan-when-idle)."""
from __future__ import annotations

import numpy as np


class FleetHooks:
    def assign(self, mask):
        """The tiles to acquire from now on (a fleet's new split), replanned once what was
        sent is done; a scan that had finished without closing runs again."""
        mask = np.asarray(mask, bool) & self.free
        self.targets = mask | self.done if self.targets is None else (mask | (self.targets & self.done))
        self._replan_when_idle()

    def add_obstacles(self, tiles_rc):
        """Tiles that are blocked from now on (a parked scanner): no turn next to them."""
        for r, c in tiles_rc:
            if 0 <= r < self.free.shape[0] and 0 <= c < self.free.shape[1]:
                self.free[r, c] = False
                self._forbid_turns_around((r, c))
        self._replan_when_idle()

    def detour(self, avoid_rc):
        """Plan once around ``avoid_rc`` (another scanner's tiles); the targets it holds
        back are planned when the rest is done."""
        self.avoid = np.zeros_like(self.free)
        for r, c in avoid_rc:
            if 0 <= r < self.free.shape[0] and 0 <= c < self.free.shape[1]:
                self.avoid[r, c] = True
        self._replan_when_idle()

    def drop_targets(self, tiles_rc):
        """Tiles this scan no longer tries (out of reach of any command that is clear)."""
        for rc in tiles_rc:
            self.targets[rc] = False

    def give_way(self, steps):
        """Run ``steps`` (clearing another scanner's way, or tiles taken by steps clear of
        a cart that no longer moves), then plan the rest again from where they end."""
        self.steps = list(steps)
        self.avoid = np.zeros_like(self.free)
        if self.phase == "done" and not self.stop_at_end:   # done, and moving out of the way
            self.phase = "run"

    def give_up(self, why: str):
        """The fleet ends this scan: no way on for this cart (it stays where it stands)."""
        self.steps.clear()
        self._fail(why)

    def _replan_when_idle(self):
        if self.phase == "done" and not self.stop_at_end:
            self.phase = "run"
        self.steps.clear()
        self.replan_when_idle = True

    def close(self):
        """Close the scan (CMD_STOP) of an executor run with ``stop_at_end=False``."""
        if self.phase == "done":
            self.session = (self.pub.next_seq(), None)
            self.phase = "stop"

