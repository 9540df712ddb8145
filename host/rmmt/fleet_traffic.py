"""How the scanners of a :class:`~host.rmmt.fleet.Fleet` get past each other (a mixin of
the fleet): which of two waiting for each other gives way and how, keeping out of the
other's way afterwards, driving a finished scanner out of the way, planning around a
parked one, and ending a scan that has no way on, so that the fleet never waits for ever
(docs/rmmt_host.md, "Carts that meet")."""
from __future__ import annotations

import logging

import numpy as np

from mrobot_common import rmmt_commands as cm

from . import coverage
from .footprint import conflict
from .grid import HEADINGS_DEG
from .reserve import cover_clear, detour_avoid, retreat
from .scan_step import Step

log = logging.getLogger("host.rmmt.fleet")
#: commands of the other scanner's plan (besides those it has sent) that one which gave way
#: to it keeps out of, until it has passed
AHEAD = 3


def yielder(chosen: dict, r: int, b: int, detours: dict, most: int) -> int:
    """Which of two scanners waiting for each other gives way: the one ``chosen`` for the
    pair, else (their first meeting, and from then on) the one that gave way less often,
    else the higher robot id. Always the same one, so that the other gets through: taking
    turns, two carts head-on in an aisle stepped back and forth for ever. Once it has
    given way ``most`` times (a scanner's limit) the other one does."""
    pair = frozenset((r, b))
    y = chosen.setdefault(pair, r if (detours[r], -r) < (detours[b], -b) else b)
    if detours[y] >= most:
        y = chosen[pair] = b if y == r else r
    return y


class Traffic:
    def _in_the_way(self, r, tiles) -> int | None:
        """The scanner ``r`` gave way to, if ``tiles`` are on its next commands: a scanner
        that gave way keeps out of the other's way until it has passed. (Planned again the
        moment its give-way was done, it drove straight back into the tiles the other had
        been waiting for, and the two met again: twenty times in one run.)"""
        b = self.gave_way.get(r)
        other = self.ex.get(b)
        if b is None or b in self.dead or other is None or other.finished:
            self.gave_way.pop(r, None)
            return None
        ahead = set()
        for s in list(other.sent) + other.steps[:AHEAD]:
            ahead |= self._step_tiles(s)
        return b if conflict(tiles, ahead) else None

    def _resolve_waits(self, now):
        for r, since in list(self.waiting.items()):
            b, ex = self.blocked_by.get(r), self.ex[r]
            if (now - since < self.detour_s or b is None or r in self.dead or ex.sent
                    or ex.replan_when_idle):
                continue
            other = self.ex.get(b)
            mutual = (b not in self.dead and self.blocked_by.get(b) == r and b in self.waiting
                      and bool(other.steps))
            if self.detours[r] >= self.max_detours:
                if not (mutual and self.detours[b] < self.max_detours):   # else b gives way
                    self._no_give_way_left(r, b, now)
                continue
            if b in self.dead or (other is not None and other.finished):
                if not self._finished_gives_way(r, b):
                    self._around_parked(r, b, now - since)
            elif mutual:
                if yielder(self.yielder, r, b, self.detours, self.max_detours) != r:
                    continue                               # the other one gives way
                if not self._give_way(r, b, other.steps[0]):
                    # no way out: the other one tries; the try counts, so neither waits for ever
                    self.yielder[frozenset((r, b))] = b
            else:
                continue
            self.detours[r] += 1
            self.waiting[r] = now

    def _give_way(self, r, b, step) -> bool:
        """``r`` drives the fewest commands clear of ``b``'s ``step`` (False: none), then
        keeps out of ``b``'s next commands."""
        way = retreat(self.ex[r].free, self._pose_rc(self._pose(r)), self.fp, self.res.held[b],
                      self._step_tiles(step))
        if not way:
            return False
        log.warning("robot %d gives way to robot %d: %d command(s)", r, b, len(way))
        self.ex[r].give_way([self._way_step(w) for w in way])
        self.gave_way[r] = b
        if self.gave_way.get(b) == r:
            del self.gave_way[b]
        return True

    def _finished_gives_way(self, r, b) -> bool:
        """A live scanner ``b`` that has done its tiles and stands in ``r``'s way drives
        out of it (it has nothing left to lose); False when it cannot (or is dead)."""
        ex = self.ex[r]
        if b in self.dead or not ex.steps:
            return False
        return self._give_way(b, r, ex.steps[0])

    def _around_parked(self, r, b, waited):
        """``r`` plans once around ``b`` (dead, or done and unable to move away); the
        second time, its tiles by steps clear of ``b``."""
        if self.detours[r] and self.last_detour.get(r) == b:
            self._cover_clear(r, b)                # the tile plan could not get round
        else:
            held = self.res.parked.get(b) or self.res.held.get(b, frozenset())
            log.warning("robot %d waited %.0f s for robot %d: planning around it", r, waited, b)
            self.ex[r].detour(detour_avoid(held))
        self.last_detour[r] = b

    def _no_give_way_left(self, r, b, now):
        """``r`` has used its ``max_detours`` and still waits for ``b``: once, its
        remaining tiles by steps clear of where ``b`` stands (those out of reach dropped and
        reported); if it waits again, its scan ends with the reason, so the fleet finishes
        instead of waiting for ever."""
        ex = self.ex[r]
        if r not in self.stuck:
            self.stuck.add(r)
            log.warning("robot %d waited %.0f s for robot %d after %d give-ways: its tiles "
                        "clear of it", r, now - self.waiting[r], b, self.detours[r])
            self.gave_way.pop(r, None)
            self._cover_clear(r, b)
            self.waiting[r] = now
            return
        ex.give_up(f"waiting for robot {b} after {self.detours[r]} give-ways and the tiles "
                   f"clear of it")
        self.waiting.pop(r, None)
        self.res.hold(r, self._standing(r))

    def _cover_clear(self, r, b):
        """``r``'s remaining tiles by heading-aware nearest-first steps clear of ``b`` (which
        no longer moves); the tiles no such steps reach are dropped and reported."""
        ex = self.ex[r]
        other = self.res.parked.get(b) or self.res.held.get(b, frozenset())

        def allowed(tiles):
            return not conflict(tiles, other)
        todo = {tuple(map(int, t)) for t in np.argwhere(ex.targets & ~ex.done & ex.free)}
        steps, left = cover_clear(ex.free, self._pose_rc(self._pose(r)), self.fp, todo, allowed)
        log.warning("robot %d: %d tile(s) in %d commands clear of robot %d; %d out of reach",
                    r, len(todo) - len(left), len(steps), b, len(left))
        for rc in sorted(left):
            self.out_of_reach.append({"robot": r, "tile": list(self._xy(rc)), "near": b})
        ex.drop_targets(left)
        ex.give_way([self._way_step(w) for w in steps])

    def _way_step(self, w) -> Step:
        rc0, k0, rc1, k1, cmd, acq = w
        word = coverage.DAEMON_WORDS[(cmd, acq if cmd in "fb" else False)]
        return Step(word, cm.code_of(word), (*self._xy(rc1), HEADINGS_DEG[k1]), acq,
                    (*self._xy(rc0), HEADINGS_DEG[k0]), clears=True)
