"""The scanner's two exclusive modes (thesis Ch. 5.2.2), one command at a time.

* **Data acquisition** (f, b, acquire): move the cart exactly one tile forward or back
  (to the next tile's centre on the snapped heading), stop, snap the position to the
  tile and the heading to one of four directions, make the pulses exactly Table 5.1's,
  wait for the sensors to settle (``settle_s`` after the robot came to rest) and the
  pulses to play out, raise the trigger for ``trigger_s``, read the box's scan (72
  temperatures, latched encoder counts) and register it: sample, readings and the
  command's completion in one transaction, then publish it.
* **Navigation adjustment** (l, r, nudges, move-forward/backward): turn +-90 degrees
  keeping the cart on its tile (back the robot up by the cart offset so it stands over
  the cart's tile, spin, drive out again), move one tile without acquiring (a tile
  already scanned, crossed again), or move/turn slightly; no acquisition.

**Obstacles.** When a tile move or a turn is blocked (the motion controller sees the
wheels stall or no progress), the robot stops and drives back the way it came, so the
cart stands again on the tile and heading it started from (the pulses since the last
snap are made exactly zero); the command is aborted (journalled with the obstacle's
tile), the queued commands are dropped (they assumed the move), and the status reports
``blocked_seq`` and the tile. The daemon stays ready: the autonomous scan replans.

The scanner is the cart's floor pose (anchor, tile, heading), the open scan, its state
and mode, and three parts: :mod:`~onboard.rmmt_daq.intake` (commands in, refusals, the
queue, how a command ended), :mod:`~onboard.rmmt_daq.cart_moves` (tile moves, turns,
nudges, obstacles) and :mod:`~onboard.rmmt_daq.acquisition` (settle, pulses out,
trigger, read, register). Each command runs as a generator task
(:mod:`onboard.rmmt_daq.tasks`) of :meth:`Scanner.command_body`. Before it
moves, a command's intent is journalled; after a crash the daemon comes back paused
with that intent pending, and CMD_RESUME (or ``--auto-resume``) finishes it from
wherever the robot is: the target tile, heading and pulse base come from the journal.
"""
from __future__ import annotations

import lcmtypes
from mrobot_common.layout import tile_name
from onboard.rmmt_daq import commands as cm
from onboard.rmmt_daq.acquisition import Acquisition
from onboard.rmmt_daq.cart_moves import CartMoves
from onboard.rmmt_daq.failures import Blocked, StepFailed
from onboard.rmmt_daq.floor import Anchor, Geometry
from onboard.rmmt_daq.intake import CommandIntake
from onboard.rmmt_daq.mimicker import MOVE
from onboard.rmmt_daq.settings import ScanSettings
from onboard.rmmt_daq.tile_steps import target_pose
from onboard.rmmt_daq.timeline import CommandTimeline

__all__ = ["Blocked", "ScanSettings", "Scanner", "StepFailed"]

C = lcmtypes.rmmt_cmd_t
S = lcmtypes.rmmt_status_t


class Scanner:
    def __init__(self, daemon, geometry: Geometry, settings: ScanSettings, layout=None):
        self.d = daemon                 # the daemon: clock, runner, motion, box, pulses, dataset
        self.geo = geometry
        self.set = settings
        self.layout = layout
        self.anchor: Anchor | None = None
        self.pose = None                # (tx, ty, heading_deg) registered / declared
        self.scan = None                # {"id", "name"} of the open scan
        self.state = S.STATE_IDLE
        self.mode = S.MODE_NONE
        self.intake = CommandIntake(self)
        self.moves = CartMoves(self)
        self.acquisition = Acquisition(self)
        self.timeline = CommandTimeline(0.0)    # the running command's marks

    # -- restore -------------------------------------------------------------
    def restore(self, st, state_seq_now: int | None):
        """Take the journal's word for where things stand (after a restart)."""
        self.scan = st.scan
        self.pose = st.pose
        if st.anchor is not None:
            if st.state_seq is not None and state_seq_now is not None and state_seq_now < st.state_seq:
                self.intake.error("arcosd restarted (its odometry began again): declare the "
                                  "cart's tile with CMD_SET_TILE")
            else:
                self.anchor = Anchor.from_json(st.anchor)
        self.intake.restore(st)

    def set_anchor(self, odo_pose, tx: int, ty: int, heading: int, state_seq):
        self.anchor = self.geo.anchor_for(odo_pose, tx, ty, heading)
        self.pose = (tx, ty, heading)
        base = self.d.pulses.account.target() if self.d.pulses else None
        self.d.dataset.journal("anchor", dict(self.anchor.as_json(), pose=[tx, ty, heading],
                                              base=list(base) if base else None,
                                              state_seq=state_seq), self.d.clock.utime())

    # -- floor pose -------------------------------------------------------------
    def robot_floor(self):
        r = self.d.robot
        if self.anchor is None or r is None:
            return None
        return self.anchor.to_floor(r.x, r.y, r.th)

    def cart_floor(self):
        p = self.robot_floor()
        if p is None:
            return None
        cx, cy = self.geo.cart_of_robot(*p)
        return cx, cy, p[2]

    def layout_name(self, tx, ty) -> str:
        if tx < 0 or ty < 0:
            return f"({tx},{ty})"
        return tile_name(tx, ty)

    # -- command bodies (generators) -----------------------------------------
    def command_body(self, msg, resume):
        """What command ``msg`` does; ``resume``: its journalled intent after a crash."""
        c = msg.command
        start = self.pose
        self.timeline = CommandTimeline(self.d.clock.monotonic())
        if resume is None:
            target = target_pose(c, start)
            if c in cm.ACQUISITION or c in cm.TURNS or c in cm.THROUGH:
                self.intake.pending = {"seq": msg.seq, "sender": msg.auth.sender_id, "cmd": c,
                                       "from": list(start), "to": list(target)}
                self.d.dataset.journal("intent", self.intake.pending, self.d.clock.utime())
        else:
            start, target = tuple(resume["from"]), tuple(resume["to"])
        if c in (C.CMD_FORWARD, C.CMD_BACKWARD):
            yield from self.moves.move_tile(target)
            yield from self.acquisition.acquire(msg, target)
        elif c in cm.THROUGH:
            yield from self.moves.move_tile(target)
            self._done(msg, target, snapped=True)
        elif c == C.CMD_ACQUIRE:
            self.d.pulses.begin(MOVE)
            self.d.pulses.snap(self.d.clock.monotonic())
            yield from self.acquisition.acquire(msg, target)
        elif c in cm.TURNS:
            yield from self.moves.turn(start, target)
            self._done(msg, target, snapped=True)
        else:
            yield from self.moves.nudge(msg)
            self._done(msg, self.pose, snapped=False)

    def _done(self, msg, pose, snapped: bool):
        self.timeline.mark("done", self.d.clock.monotonic())
        data = {"seq": msg.seq, "sender": msg.auth.sender_id, "cmd": msg.command, "pose": list(pose),
                "state_seq": self.d.robot.seq if self.d.robot else None,
                "timing": self.timeline.as_json()}
        if snapped:
            data["base"] = list(self.d.pulses.account.base)
        self.d.dataset.journal("done", data, self.d.clock.utime())
