"""The tally and result of the autonomous scan (:mod:`host.rmmt.executor`): each command
done counted (moves, moves through a tile already acquired, turns, tiles acquired, the
words in order), and :meth:`ScanResult.result`, the report of a scan.

A mixin of :class:`~host.rmmt.executor.ScanExecutor`."""
from __future__ import annotations

from mrobot_common import rmmt_commands as cm

from .scan_step import Step


class ScanResult:
    def _done(self, s: Step, now):
        self.pose = s.pose
        self.executed.append(s.word)
        self.last_progress_t = now
        if s.code in cm.TILE_MOVES:
            self.moves += 1
            self.through += s.code in cm.THROUGH
        elif s.code in cm.TURNS:
            self.turns += 1
        if s.acquire:
            self.done[self._rc(s.pose)] = True
            self.acquired += 1
            if self.progress:
                self.progress(self)

    def result(self) -> dict:
        targets = int(self.targets.sum()) if self.targets is not None else 0
        sim_s = (self.t_end - self.t_start) if self.t_start is not None and self.t_end else None
        return {"ok": self.phase == "done", "error": self.error, "scan": self.name,
                "layout": self.layout.name, "targets": targets, "acquired": self.acquired,
                "skipped": [list(t) for t in self.skipped],
                "skipped_names": [self._name(t) for t in self.skipped],
                "obstacles": [list(t) for t in self.discovered],
                "obstacle_names": [self._name(t) for t in self.discovered],
                "replans": self.replans, "refusals": self.refusals,
                "moves": self.moves, "turns": self.turns,
                "moves_through": self.through, "commands": self.commands,
                "resends": self.resends, "resumes": self.resumes,
                "simulated_s": round(sim_s, 1) if sim_s is not None else None,
                "plan": self.first_plan, "executed": list(self.executed)}
