"""Operator commands into the scanner: state rules and refusals, the queue, one command
running at a time, and how it ended (done, stopped, blocked by an obstacle, failed).

A motion command is checked twice: when it arrives (from where the cart will be after
the running command and the queue) and when it is next (from where the cart is). A
journalled intent left by a crash is ``pending``: it runs first, on RESUME (or at once
with ``auto_resume``)."""
from __future__ import annotations

import collections
import logging

import lcmtypes
from mrobot_common.layout import tile_name
from onboard.drivers.mmt_box import BoxError
from onboard.rmmt_daq import commands as cm
from onboard.rmmt_daq.failures import Blocked, StepFailed
from onboard.rmmt_daq.tasks import Cancelled
from onboard.rmmt_daq.tile_steps import pose_after, step_target, target_pose

log = logging.getLogger("rmmt_daq")
C = lcmtypes.rmmt_cmd_t
S = lcmtypes.rmmt_status_t


class CommandIntake:
    def __init__(self, scanner):
        self.sc = scanner               # the cart's pose, the open scan, state and mode
        self.d = scanner.d
        self.set = scanner.set
        self.queue = collections.deque()
        self.task = None
        self.current = None             # (msg) running
        self.current_to = None          # the pose the running command ends on
        self.pending = None             # journalled intent waiting for RESUME
        self.paused = False
        self.completed: list[int] = []  # seqs done lately (motion finished, session taken)
        self.last_aborted_seq = -1
        self.errors = 0
        self.last_error = ""
        self.obstacles = 0
        self.blocked_seq = -1
        self.blocked_tile = (0, 0)
        self.blocked_reason = ""

    def restore(self, st):
        """The journal's completed seq and interrupted intent (after a restart)."""
        self.completed = [st.last_done_seq]
        sc = self.sc
        if st.pending is not None:
            self.pending = st.pending
            self.paused = not self.set.auto_resume
            sc.state = S.STATE_PAUSED if self.paused else S.STATE_READY
            log.warning("resuming: command %s (seq %d) was interrupted; %s",
                        st.pending.get("cmd"), st.pending["seq"],
                        "waiting for RESUME" if self.paused else "finishing it")
        elif sc.scan is not None:
            sc.state = S.STATE_READY

    # -- completion ---------------------------------------------------------
    def complete(self, seq: int):
        self.completed = sorted(self.completed + [seq])[-200:]

    @property
    def last_done_seq(self) -> int:
        """The highest seq done with every command taken before it done too."""
        inflight = [m.seq for m in self.queue]
        if self.current is not None:
            inflight.append(self.current.seq)
        if self.pending is not None:
            inflight.append(self.pending["seq"])
        lo = min(inflight) if inflight else None
        done = [s for s in self.completed if lo is None or s < lo]
        return max(done) if done else -1

    # -- intake -----------------------------------------------------------------
    def submit(self, msg) -> str:
        """State rules for an accepted command; returns '' or the reason to refuse it."""
        c, sc = msg.command, self.sc
        if c == C.CMD_NOP:
            return ""
        if c == C.CMD_STOP:
            self.stop("operator stop")
            return ""
        if c == C.CMD_PAUSE:
            self.paused = True
            if self.task is None:
                sc.state = S.STATE_PAUSED
            return ""
        if c == C.CMD_RESUME:
            self.paused = False
            if sc.state in (S.STATE_PAUSED, S.STATE_ERROR):
                sc.state = S.STATE_READY
            self.next()
            return ""
        if c == C.CMD_START:
            sc.scan = self.d.dataset.open_scan(msg.argument or (sc.scan or {}).get("name") or "scan",
                                               self.d.clock.utime())
            if sc.state == S.STATE_IDLE:
                sc.state = S.STATE_READY
            self.next()
            return ""
        if c == C.CMD_SET_TILE:
            return self._set_tile(msg)
        return self._enqueue(msg)

    def _enqueue(self, msg) -> str:
        why = self._motion_refusal(msg)
        if why:
            return why
        if len(self.queue) >= self.set.queue_len:
            return f"queue full: {self.set.queue_len} commands waiting"
        self.queue.append(msg)
        self.next()
        return ""

    def _motion_refusal(self, msg, pose=None) -> str:
        """Why ``msg`` cannot run; ``pose``: where the cart will be when it starts
        (default: after the running command and the queue)."""
        c, sc = msg.command, self.sc
        if c in cm.ACQUISITION and sc.scan is None:
            return "no scan open: send CMD_START first"
        if sc.anchor is None or sc.pose is None:
            return "the cart's tile is unknown: give --start-tile or send CMD_SET_TILE"
        if self.d.robot_fresh() is False:
            return "no robot state from onboard.arcosd"
        if self.d.pulses is None:
            return "data board link is down"
        if c in cm.ACQUISITION and not self.d.box_up:
            return "interface box link is down"
        if c in cm.TILE_MOVES and sc.layout is not None:
            tx, ty = step_target(c, pose or self._last_queued_pose())
            if not sc.layout.is_free(tx, ty):
                return f"tile {tile_name(tx, ty) if tx >= 0 and ty >= 0 else (tx, ty)} is " \
                       f"{sc.layout.kind(tx, ty)}, not free floor"
        return ""

    def _last_queued_pose(self):
        """Pose the cart will have when the running command (or the interrupted intent
        that runs first) and the queue have run, in that order (for layout checks). The
        running command counts by the pose it ends on, fixed when it started, not by
        applying it to the cart's pose again: a resumed move or turn may have updated
        that pose before it was interrupted."""
        if self.current is not None:
            base = self.current_to
        elif self.pending is not None:
            base = tuple(self.pending["to"])
        else:
            base = self.sc.pose
        return pose_after(base, self.queue)

    def _set_tile(self, msg) -> str:
        sc = self.sc
        if self.task is not None:
            return "a command is running: CMD_SET_TILE only when the cart stands"
        if msg.heading_deg % 90 or not 0 <= msg.heading_deg < 360:
            return f"heading_deg must be 0, 90, 180 or 270, got {msg.heading_deg}"
        if sc.layout is not None and not sc.layout.is_free(msg.tile_x, msg.tile_y):
            return f"tile ({msg.tile_x}, {msg.tile_y}) is not free floor in the layout"
        r = self.d.robot
        if r is None:
            return "no robot state from onboard.arcosd"
        if self.d.pulses is not None:
            self.d.pulses.snap(self.d.clock.monotonic())
        sc.set_anchor((r.x, r.y, r.th), msg.tile_x, msg.tile_y, msg.heading_deg, r.seq)
        self.pending = None
        if sc.state == S.STATE_ERROR:
            sc.state = S.STATE_READY if sc.scan else S.STATE_IDLE
        return ""

    def stop(self, reason: str):
        """Everything stops: queue, running command, pending intent, trigger, the open scan."""
        sc = self.sc
        dropped = [m.seq for m in self.queue] + ([self.current.seq] if self.current is not None else [])
        if self.pending is not None:
            dropped.append(self.pending["seq"])
        if dropped:
            self.last_aborted_seq = max(self.last_aborted_seq, *dropped)
        self.queue.clear()
        if self.task is not None:
            self.task.cancel()
        self.d.motion.abort(reason)
        if self.pending is not None or self.current is not None:
            seq = (self.pending or {}).get("seq", self.current.seq if self.current is not None else -1)
            self.d.dataset.journal("aborted", {"seq": seq, "reason": reason}, self.d.clock.utime())
        self.pending = None
        self.current = None
        self.task = None
        if self.d.board is not None:
            try:
                self.d.board.set_trigger(False)
            except Exception as e:       # the link may be the reason we stop
                log.warning("trigger low failed: %s", e)
        if sc.scan is not None:
            self.d.dataset.stop_scan(sc.scan["id"], self.d.clock.utime())
            sc.scan = None
        self.paused = False
        sc.state, sc.mode = S.STATE_IDLE, S.MODE_NONE

    # -- one at a time ------------------------------------------------------------
    def next(self):
        """Start the pending intent, else the first queued command still allowed, if
        nothing runs and the scanner is not paused."""
        if self.task is not None or self.paused:
            return
        if self.pending is not None:
            p = self.pending
            msg = cm.make(p["cmd"], self.d.robot_id, p["seq"], sender=p.get("sender", ""))
            if p["cmd"] in cm.ACQUISITION and self.sc.scan is None:
                return
            self._run(msg, resume=p)
            return
        if self.queue:
            msg = self.queue.popleft()
            why = self._motion_refusal(msg, self.sc.pose)       # it is next: from where the cart is
            if why:
                self.d.acceptance.reject_state(why, msg.seq)
                self.next()
                return
            self._run(msg, resume=None)

    def _run(self, msg, resume):
        self.current = msg
        c = msg.command
        self.current_to = tuple(resume["to"]) if resume is not None else target_pose(c, self.sc.pose)
        self.sc.mode = S.MODE_ACQUISITION if c in cm.ACQUISITION else S.MODE_ADJUSTMENT
        gen = self.sc.command_body(msg, resume)
        self.task = self.d.runner.start(gen, cm.name(c), lambda res, exc: self._finished(msg, exc))

    def _finished(self, msg, exc):
        sc = self.sc
        self.task = None
        self.current = None
        sc.mode = S.MODE_NONE
        if exc is None:
            self.pending = None
            self.complete(msg.seq)
            sc.state = S.STATE_PAUSED if self.paused else S.STATE_READY
            self.next()
            self.d.status.publish_status()            # an operator waits for this
            return
        if isinstance(exc, Cancelled):
            return
        if isinstance(exc, Blocked):
            self._blocked(msg, exc)
            return
        self.d.motion.abort(str(exc))
        if isinstance(exc, (BoxError, ConnectionError)):
            self.d.box_up = False
        self.error(f"{cm.name(msg.command)} (seq {msg.seq}) failed: {exc}")
        if not isinstance(exc, (StepFailed, BoxError, ConnectionError)):
            log.error("internal error in %s", cm.name(msg.command), exc_info=exc)

    def _blocked(self, msg, exc: Blocked):
        """The move is undone (the cart is back where it started): abort it, drop the
        queue, report the obstacle, stay ready."""
        sc = self.sc
        self.obstacles += 1
        self.blocked_seq = msg.seq
        self.blocked_tile = tuple(exc.tile) if exc.tile is not None else tuple(sc.pose[:2])
        self.blocked_reason = str(exc)
        dropped = [m.seq for m in self.queue]
        self.last_aborted_seq = max([self.last_aborted_seq, msg.seq] + dropped)
        self.queue.clear()
        self.d.dataset.journal("aborted", {
            "seq": msg.seq, "sender": msg.auth.sender_id, "cmd": msg.command, "reason": "blocked",
            "blocked_tile": list(self.blocked_tile), "what": self.blocked_reason,
            "pose": list(sc.pose), "base": list(self.d.pulses.account.base),
            "dropped": dropped, "state_seq": self.d.robot.seq if self.d.robot else None},
            self.d.clock.utime())
        self.pending = None
        log.warning("%s (seq %d): obstacle on tile %s: %s; back on %s, %d queued command(s) "
                    "dropped", cm.name(msg.command), msg.seq, sc.layout_name(*self.blocked_tile),
                    self.blocked_reason, sc.layout_name(*sc.pose[:2]), len(dropped))
        sc.state = S.STATE_PAUSED if self.paused else S.STATE_READY
        self.d.status.publish_status()

    def error(self, text: str):
        """The scanner needs the operator: state ERROR, paused, the reason reported."""
        self.errors += 1
        self.last_error = text
        self.sc.state = S.STATE_ERROR
        self.paused = True
        log.error("%s", text)
