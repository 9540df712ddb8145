"""Several scanners in one room: k :class:`~host.rmmt.executor.ScanExecutor` on one loop
with one online reservation table.

1. Wait until every scanner's daemon is ready and reports its tile and heading; split
   the layout's free tiles among them so that they finish together
   (:func:`host.rmmt.split.split`, from where they stand).
2. Each executor runs its part; before it sends a command the fleet's gate checks the
   command's footprint against what every other scanner holds (where it stands and the
   commands it has sent and not seen done, :class:`host.rmmt.reserve.Reservations`), so
   a cart only enters tiles no other cart holds, whatever the carts' real speeds.
3. A scanner waiting longer than ``detour_s`` for another that waits for it too gives
   way (of each pair always the same one: at their first meeting the one that gave way
   less often, else the higher robot id; the other one when it finds no way out): it drives, without
   acquiring, the fewest commands clear of the other's next command
   (:func:`host.rmmt.reserve.retreat`), then plans its tiles again from there, and keeps
   out of the other's next commands until it has passed. One waiting for a scanner that
   has finished plans once around it; what that holds back is planned when the rest is
   done. One that has given way ``max_detours`` times and waits again drives its remaining
   tiles by steps clear of the other (what they do not reach is reported); waiting once
   more, its scan ends with the reason: the fleet finishes, it never waits for ever.
4. A scanner whose status is silent for ``dead_s`` is dead: its cart stays where its last
   status put it (with the command it reported running), an obstacle to the others (tiles
   blocked, no turn next to them); its tiles not acquired are split again with the others'
   remaining tiles among the live scanners, from where they stand. Tiles under the dead
   cart cannot be scanned and are reported (``under_parked``).
5. When every executor is done, the live scans are closed (CMD_STOP). The result names
   the tiles of the run left unscanned (``left_unscanned``) and, if any, the top-up that
   scans them (``topup``).

A **top-up** (``only``: tiles (x, y), :mod:`host.rmmt.fleet_topup`) splits and scans those
tiles only: the carts drive through the other free tiles without acquiring there, under
the same reservations.
"""
from __future__ import annotations

import logging

import numpy as np

import lcmtypes
from mrobot_common import channels
from mrobot_common.layout import tile_name
from mrobot_common.timehold import holding

from . import split as split_mod
from .executor import ScanExecutor
from .footprint import Footprints
from .fleet_traffic import Traffic
from .grid import heading_index
from .reserve import Reservations

log = logging.getLogger("host.rmmt.fleet")
S = lcmtypes.rmmt_status_t
MOVING = (S.STATE_MOVING, S.STATE_TURNING)
HOST_STALL_S = 2.0         # a gap between two ticks longer than this is the host's own


class Fleet(Traffic):
    def __init__(self, publisher, layout, clock, robot_ids, *, settle_s: float, trigger_s: float,
                 dead_s: float = 30.0, detour_s: float = 20.0, max_detours: int = 20,
                 fp: Footprints | None = None, progress=None, only=None, **executor_args):
        if len(set(robot_ids)) != len(robot_ids) or not robot_ids:
            raise ValueError(f"robot ids must be distinct and at least one: {robot_ids}")
        self.pub, self.layout, self.clock = publisher, layout, clock
        self.ids = [channels.check_robot_id(r) for r in robot_ids]
        self.settle_s, self.trigger_s = settle_s, trigger_s
        self.dead_s, self.detour_s, self.max_detours = dead_s, detour_s, max_detours
        self.fp = fp or Footprints(tile_m=layout.tile_m)
        self._fp_sets: dict[tuple, frozenset] = {}     # footprints by pose (see _footprint)
        self.progress = progress
        self.only = None if only is None else [tuple(map(int, t)) for t in only]
        self.aim = None                                # the tiles this run scans (its parts')
        self.executor_args = executor_args
        self.ny = layout.free_array().shape[0]
        self.status: dict[int, object] = {}
        self.heard: dict[int, float] = {}
        self.ex: dict[int, ScanExecutor] = {}
        self.res = Reservations()
        self.dead: dict[int, str] = {}
        self.under_parked: list[tuple[int, int]] = []
        self.waiting: dict[int, float] = {}            # robot -> since when the gate refused it
        self.blocked_by: dict[int, int] = {}
        self.detours = {r: 0 for r in self.ids}
        self.last_detour: dict[int, int] = {}          # robot -> the robot it last got round
        self.yielder: dict[frozenset, int] = {}        # {r, b} -> which gives way (yielder())
        self.gave_way: dict[int, int] = {}             # robot -> the one it last gave way to
        self.stuck: set[int] = set()                   # no give-way left: cleared round once
        self.out_of_reach: list[dict] = []             # tiles no command clear of a parked cart reaches
        self.gate_waits = {r: 0 for r in self.ids}
        self.reassigned: list[dict] = []
        self.phase = "wait"                            # wait, run, stop, done
        self.t_start = self.t_end = None
        self.parts = None
        self.t0 = self.last_tick = clock.monotonic()

    # -- inputs --------------------------------------------------------------------------
    def on_status(self, ch, m):
        if m.robot_id not in self.ids or m.robot_id in self.dead:
            return
        self.status[m.robot_id] = m
        self.heard[m.robot_id] = self.clock.monotonic()
        ex = self.ex.get(m.robot_id)
        if ex is not None:
            ex.on_status(ch, m)
        self.tick()

    @property
    def finished(self) -> bool:
        return self.phase == "done"

    # -- the loop ---------------------------------------------------------------------------
    def tick(self):
        now = self.clock.monotonic()
        gap, self.last_tick = now - self.last_tick, now
        if gap > HOST_STALL_S:                      # this process stalled (a split, a plan):
            for r in self.heard:                   # the silence is its own, not the daemons'
                self.heard[r] += gap
        if self.phase == "wait":
            if all(r in self.status and self.status[r].ready and self.status[r].pose_known
                   for r in self.ids):
                self._start(now)
            return
        for r, ex in self.ex.items():
            if r in self.dead:
                continue
            if not ex.finished and now - self.heard.get(r, now) > self.dead_s:
                self._died(r, f"no status for {now - self.heard[r]:.0f} s")
                continue
            self._hold(r)
            ex.tick()
        self._resolve_waits(now)
        live = [ex for r, ex in self.ex.items() if r not in self.dead]
        if self.phase == "run" and all(ex.finished for ex in live):
            for ex in live:
                ex.close()
            self.phase = "stop"
        if self.phase == "stop" and all(ex.finished for ex in live):
            self.t_end = now
            self.phase = "done"

    def _start(self, now):
        free = self.layout.free_array()
        starts = [(self._rc((st.tile_x, st.tile_y)), heading_index(st.heading_deg))
                  for st in (self.status[r] for r in self.ids)]
        tg = None
        if self.only is not None:
            tg = np.zeros_like(free)
            for xy in self.only:
                tg[self._rc(xy)] = True
        self.parts = self._split(free, starts, tg)
        self.aim = np.logical_or.reduce([p.targets for p in self.parts])
        for r, part in zip(self.ids, self.parts):
            ex = ScanExecutor(self.pub, r, self.layout, self.clock, stop_at_end=False,
                              assigned=part.targets, gate=self._gate, progress=self.progress,
                              **self.executor_args)
            self.ex[r] = ex
            log.info("robot %d: %d tiles, estimated %.1f min", r, part.tiles, part.estimate_s / 60)
        for r in self.ids:
            self._hold(r)
            self.ex[r].on_status(None, self.status[r])
        self.t_start = now
        self.phase = "run"

    def _split(self, free, starts, targets):
        """:func:`split_mod.split` of ``targets`` (None: the room) among ``starts``; with
        fewer tiles than scanners, among the scanners nearest to them (the others get
        none). On a bus clock simulated time stands still while it computes."""
        with holding(self.clock, "fleet-split"):
            return self._split_now(free, starts, targets)

    def _split_now(self, free, starts, targets):
        n = int((free & targets).sum()) if targets is not None else len(starts)
        if n >= len(starts):
            return split_mod.split(free, starts, self.settle_s, self.trigger_s, targets=targets)
        tiles = np.argwhere(free & targets)

        def dist(i):
            (r, c), _ = starts[i]
            return int(np.abs(tiles - (r, c)).sum(axis=1).min()), i
        use = sorted(range(len(starts)), key=dist)[:n]
        parts = [split_mod.Part(i, np.zeros_like(free), None, 0.0, starts[i])
                 for i in range(len(starts))]
        for i, p in zip(use, split_mod.split(free, [starts[i] for i in use], self.settle_s,
                                             self.trigger_s, targets=targets)):
            p.cart, parts[i] = i, p
        return parts

    # -- reservations ---------------------------------------------------------------------
    def _pose_rc(self, pose):
        return self._rc(pose[:2]), heading_index(pose[2])

    def _pose(self, r):
        ex, st = self.ex.get(r), self.status[r]
        return ex.pose if ex is not None and ex.pose is not None else (st.tile_x, st.tile_y,
                                                                       st.heading_deg)

    def _footprint(self, fn, *pose):
        """``fn(*pose)`` (the footprint's ``standing`` or ``command``: pure functions of
        the pose, frozensets) computed once per pose: every status and tick asks for the
        same few again (some 30 000 times in a two-scanner scan)."""
        got = self._fp_sets.get(pose)
        if got is None:
            got = self._fp_sets[pose] = fn(*pose)
        return got

    def _standing(self, r):
        return set(self._footprint(self.fp.standing, *self._pose_rc(self._pose(r))))

    def _step_tiles(self, s):
        return self._footprint(self.fp.command, *self._pose_rc(s.pose0 or s.pose),
                               *self._pose_rc(s.pose))

    def _hold(self, r):
        held = self._standing(r)
        for s in self.ex[r].sent if r in self.ex else ():
            held |= self._step_tiles(s)
        self.res.hold(r, held)

    def _gate(self, ex, step) -> bool:
        r = ex.robot_id
        tiles = self._step_tiles(step)
        b = self.res.blocker(r, tiles - self._standing(r))     # where it stands is no news
        if b is None and not step.clears:
            b = self._in_the_way(r, tiles)
        if b is not None:
            if r not in self.waiting:
                self.waiting[r] = self.clock.monotonic()
                self.gate_waits[r] += 1
            self.blocked_by[r] = b
            return False
        self.waiting.pop(r, None)
        self.blocked_by.pop(r, None)
        self.res.hold(r, set(self.res.held.get(r, ())) | tiles)
        return True

    # -- a scanner dies -------------------------------------------------------------------
    def _died(self, r, why):
        ex, st = self.ex[r], self.status[r]
        self.dead[r] = why
        log.error("robot %d's scanner is dead (%s): its tiles go to the others", r, why)
        parked = set(self.fp.standing(self._rc((st.tile_x, st.tile_y)), heading_index(st.heading_deg)))
        if st.state in MOVING:                      # the command it reported running
            for s in ex.sent:
                if s.seq == st.current_cmd_seq:
                    parked |= self._step_tiles(s)
        self.res.park(r, parked)
        self.waiting.pop(r, None)
        ex.abort(f"scanner dead: {why}")
        live = [q for q in self.ids if q not in self.dead]
        mine = ex.targets if ex.targets is not None else ex.assigned   # not planned yet: its part
        left = mine & ~ex.done
        inflight = {}
        for q in live:                              # what a live scanner has sent stays its own
            e = self.ex[q]
            e.add_obstacles(parked)
            inflight[q] = [self._rc(s.pose) for s in e.sent if s.acquire]
            if e.targets is not None:
                left |= e.targets & ~e.done & e.free
        for q in live:
            for rc in inflight[q]:
                left[rc] = False
        inside = {rc for rc in parked if 0 <= rc[0] < left.shape[0] and 0 <= rc[1] < left.shape[1]}
        for rc in sorted(inside):
            if left[rc]:
                self.under_parked.append(self._xy(rc))
                left[rc] = False
        self.reassigned.append({"robot": r, "why": why, "tiles": int((mine & ~ex.done).sum()),
                                "under_parked": [list(t) for t in self.under_parked]})
        if not live or not left.any():
            return
        free = self.ex[live[0]].free
        starts = [self._pose_rc(self._pose(q)) for q in live]
        parts = self._split(free, starts, left)
        for q, part in zip(live, parts):
            mask = part.targets.copy()
            for rc in inflight[q]:
                mask[rc] = True
            self.ex[q].assign(mask)
            log.info("robot %d: %d tiles from now on (estimated %.1f min)", q, part.tiles,
                     part.estimate_s / 60)

    # -- coordinates and report -----------------------------------------------------------
    def _rc(self, xy):
        return self.ny - 1 - int(xy[1]), int(xy[0])

    def _xy(self, rc):
        return int(rc[1]), int(self.ny - 1 - rc[0])

    def result(self) -> dict:
        per = {str(r): ex.result() for r, ex in self.ex.items()}
        sim_s = (self.t_end - self.t_start) if self.t_start is not None and self.t_end else None
        acquired = sum(ex.acquired for ex in self.ex.values())
        live_ok = all(per[str(r)]["ok"] for r in self.ids if r not in self.dead and str(r) in per)
        return {"ok": self.phase == "done" and live_ok and bool(self.ex), "robots": self.ids,
                "layout": self.layout.name, "acquired": acquired,
                "simulated_s": round(sim_s, 1) if sim_s is not None else None,
                "only_tiles": None if self.only is None else [tile_name(*t) for t in self.only],
                "parts": [{"robot": r, "tiles": p.tiles, "estimate_s": round(p.estimate_s, 1),
                           "moves": p.plan.moves if p.plan else 0,
                           "turns": p.plan.turns if p.plan else 0}
                          for r, p in zip(self.ids, self.parts or [])],
                "dead": {str(r): why for r, why in self.dead.items()},
                "reassigned": self.reassigned,
                "under_parked": [list(t) for t in self.under_parked],
                "out_of_reach": self.out_of_reach,
                "gate_waits": {str(r): n for r, n in self.gate_waits.items()},
                "detours": {str(r): n for r, n in self.detours.items()},
                "scanners": per, **self._left()}

    def _left(self) -> dict:
        """The tiles of the run's parts no scanner acquired (under a dead cart, out of
        reach, skipped as unreachable, a scan that failed) and the top-up that scans them:
        the live scanners over those tiles (its command line is the CLI's to add)."""
        if self.aim is None:
            return {"left_unscanned": [], "left_unscanned_names": [], "topup": None}
        done = np.logical_or.reduce([ex.done for ex in self.ex.values()])
        left = sorted(self._xy(rc) for rc in np.argwhere(self.aim & ~done))
        names = [tile_name(*t) for t in left]
        topup = {"tiles": names, "robots": [r for r in self.ids if r not in self.dead] or self.ids,
                 "dead": sorted(self.dead)} if left else None
        return {"left_unscanned": [list(t) for t in left], "left_unscanned_names": names,
                "topup": topup}
