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

Each command runs as a generator task (:mod:`onboard.rmmt_daq.tasks`). Before it
moves, a command's intent is journalled; after a crash the daemon comes back paused
with that intent pending, and CMD_RESUME (or ``--auto-resume``) finishes it from
wherever the robot is: the target tile, heading and pulse base come from the journal.
"""
from __future__ import annotations

import collections
import logging
import math
from dataclasses import dataclass

import numpy as np

import lcmtypes
from mrobot_common.layout import tile_name
from onboard.drivers.mmt_box import BoxError
from onboard.rmmt_daq import commands as cm
from mrobot_common.rmmt_dataset import Sample
from onboard.rmmt_daq.floor import DIRS, Anchor, Geometry, snap_heading, wrap
from onboard.rmmt_daq.mimicker import MOVE, TURN_LEFT, TURN_RIGHT
from onboard.rmmt_daq.tasks import Cancelled, Sleep, Until

log = logging.getLogger("rmmt_daq")
C = lcmtypes.rmmt_cmd_t
S = lcmtypes.rmmt_status_t


class StepFailed(Exception):
    """A command could not complete (the intent stays pending; RESUME retries)."""


class Blocked(Exception):
    """A move was stopped by an obstacle; ``tile`` is where the obstacle is."""

    def __init__(self, what: str, tile=None):
        super().__init__(what)
        self.tile = tile


@dataclass
class ScanSettings:
    settle_s: float = 3.0              # thesis: 3 s at each tile before triggering
    trigger_s: float = 2.0             # thesis: the handler's 2 s high level
    premature_below_s: float = 3.0     # samples settled for less are flagged
    nudge_m: float = 0.05
    nudge_deg: float = 5.0
    queue_len: int = 8
    snap_tolerance_m: float = 0.2      # cart this close to the target tile's centre
    scan_wait_s: float = 4.0           # trigger to a new box scan
    drain_timeout_s: float = 30.0     # the board plays a movement's pulses (NI: 50 cycles/s)
    count_wait_s: float = 2.0         # then the box's counts must equal the target
    auto_resume: bool = False


class Scanner:
    def __init__(self, daemon, geometry: Geometry, settings: ScanSettings, layout=None):
        self.d = daemon                 # the daemon: clock, runner, motion, box, pulses, dataset
        self.geo = geometry
        self.set = settings
        self.layout = layout
        self.anchor: Anchor | None = None
        self.pose = None                # (tx, ty, heading_deg) registered / declared
        self.scan = None                # {"id", "name"} of the open scan
        self.queue = collections.deque()
        self.task = None
        self.current = None             # (msg) running
        self.pending = None             # journalled intent waiting for RESUME
        self.paused = False
        self.state = S.STATE_IDLE
        self.mode = S.MODE_NONE
        self.completed: list[int] = []  # seqs done lately (motion finished, session taken)
        self.last_aborted_seq = -1
        self.motion_end_t = None
        self.last_sample = None
        self.last_settle_s = 0.0
        self.pulse_mismatches = 0
        self.samples = 0
        self.errors = 0
        self.last_error = ""
        self.obstacles = 0
        self.blocked_seq = -1
        self.blocked_tile = (0, 0)
        self.blocked_reason = ""

    # -- restore -------------------------------------------------------------
    def restore(self, st, state_seq_now: int | None):
        """Take the journal's word for where things stand (after a restart)."""
        self.completed = [st.last_done_seq]
        self.scan = st.scan
        self.pose = st.pose
        if st.anchor is not None:
            if st.state_seq is not None and state_seq_now is not None and state_seq_now < st.state_seq:
                self._error("arcosd restarted (its odometry began again): declare the cart's "
                            "tile with CMD_SET_TILE")
            else:
                self.anchor = Anchor.from_json(st.anchor)
        if st.pending is not None:
            self.pending = st.pending
            self.paused = not self.set.auto_resume
            self.state = S.STATE_PAUSED if self.paused else S.STATE_READY
            log.warning("resuming: command %s (seq %d) was interrupted; %s",
                        st.pending.get("cmd"), st.pending["seq"],
                        "waiting for RESUME" if self.paused else "finishing it")
        elif self.scan is not None:
            self.state = S.STATE_READY

    def set_anchor(self, odo_pose, tx: int, ty: int, heading: int, state_seq):
        self.anchor = self.geo.anchor_for(odo_pose, tx, ty, heading)
        self.pose = (tx, ty, heading)
        base = self.d.pulses.account.target() if self.d.pulses else None
        self.d.dataset.journal("anchor", dict(self.anchor.as_json(), pose=[tx, ty, heading],
                                              base=list(base) if base else None,
                                              state_seq=state_seq), self.d.clock.utime())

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

    # -- commands ---------------------------------------------------------------
    def submit(self, msg) -> str:
        """State rules for an accepted command; returns '' or the reason to refuse it."""
        c = msg.command
        if c == C.CMD_NOP:
            return ""
        if c == C.CMD_STOP:
            self.stop("operator stop")
            return ""
        if c == C.CMD_PAUSE:
            self.paused = True
            if self.task is None:
                self.state = S.STATE_PAUSED
            return ""
        if c == C.CMD_RESUME:
            self.paused = False
            if self.state in (S.STATE_PAUSED, S.STATE_ERROR):
                self.state = S.STATE_READY
            self._next()
            return ""
        if c == C.CMD_START:
            self.scan = self.d.dataset.open_scan(msg.argument or (self.scan or {}).get("name") or "scan",
                                                 self.d.clock.utime())
            if self.state == S.STATE_IDLE:
                self.state = S.STATE_READY
            self._next()
            return ""
        if c == C.CMD_SET_TILE:
            return self._set_tile(msg)
        # motion
        why = self._motion_refusal(msg)
        if why:
            return why
        if len(self.queue) >= self.set.queue_len:
            return f"queue full: {self.set.queue_len} commands waiting"
        self.queue.append(msg)
        self._next()
        return ""

    def _motion_refusal(self, msg, pose=None) -> str:
        """Why ``msg`` cannot run; ``pose``: where the cart will be when it starts
        (default: after the running command and the queue)."""
        c = msg.command
        if c in cm.ACQUISITION and self.scan is None:
            return "no scan open: send CMD_START first"
        if self.anchor is None or self.pose is None:
            return "the cart's tile is unknown: give --start-tile or send CMD_SET_TILE"
        if self.d.robot_fresh() is False:
            return "no robot state from onboard.arcosd"
        if self.d.pulses is None:
            return "data board link is down"
        if c in cm.ACQUISITION and not self.d.box_up:
            return "interface box link is down"
        if c in cm.TILE_MOVES and self.layout is not None:
            tx, ty = self._step_target(c, pose or self._last_queued_pose())
            if not self.layout.is_free(tx, ty):
                return f"tile {tile_name(tx, ty) if tx >= 0 and ty >= 0 else (tx, ty)} is " \
                       f"{self.layout.kind(tx, ty)}, not free floor"
        return ""

    def _last_queued_pose(self):
        """Pose the cart will have when the running command and the queue have run, in
        that order (for layout checks)."""
        x, y, h = self.pose
        for m in ([self.current] if self.current is not None else []) + list(self.queue):
            if m.command in cm.TILE_MOVES:
                x, y = self._step_target(m.command, (x, y, h))
            elif m.command == C.CMD_TURN_LEFT:
                h = (h + 90) % 360
            elif m.command == C.CMD_TURN_RIGHT:
                h = (h - 90) % 360
        return x, y, h

    @staticmethod
    def _step_target(c, pose):
        x, y, h = pose
        dx, dy = DIRS[h]
        k = 1 if c in cm.FORWARDS else -1
        return x + k * dx, y + k * dy

    def _set_tile(self, msg) -> str:
        if self.task is not None:
            return "a command is running: CMD_SET_TILE only when the cart stands"
        if msg.heading_deg % 90 or not 0 <= msg.heading_deg < 360:
            return f"heading_deg must be 0, 90, 180 or 270, got {msg.heading_deg}"
        if self.layout is not None and not self.layout.is_free(msg.tile_x, msg.tile_y):
            return f"tile ({msg.tile_x}, {msg.tile_y}) is not free floor in the layout"
        r = self.d.robot
        if r is None:
            return "no robot state from onboard.arcosd"
        if self.d.pulses is not None:
            self.d.pulses.snap(self.d.clock.monotonic())
        self.set_anchor((r.x, r.y, r.th), msg.tile_x, msg.tile_y, msg.heading_deg, r.seq)
        self.pending = None
        if self.state == S.STATE_ERROR:
            self.state = S.STATE_READY if self.scan else S.STATE_IDLE
        return ""

    def stop(self, reason: str):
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
        if self.scan is not None:
            self.d.dataset.stop_scan(self.scan["id"], self.d.clock.utime())
            self.scan = None
        self.paused = False
        self.state, self.mode = S.STATE_IDLE, S.MODE_NONE

    def _next(self):
        if self.task is not None or self.paused:
            return
        if self.pending is not None:
            p = self.pending
            msg = cm.make(p["cmd"], self.d.robot_id, p["seq"], sender=p.get("sender", ""))
            if p["cmd"] in cm.ACQUISITION and self.scan is None:
                return
            self._run(msg, resume=p)
            return
        if self.queue:
            msg = self.queue.popleft()
            why = self._motion_refusal(msg, self.pose)       # it is next: from where the cart is
            if why:
                self.d.acceptance.reject_state(why, msg.seq)
                self._next()
                return
            self._run(msg, resume=None)

    def _run(self, msg, resume):
        self.current = msg
        c = msg.command
        self.mode = S.MODE_ACQUISITION if c in cm.ACQUISITION else S.MODE_ADJUSTMENT
        gen = self._command(msg, resume)
        self.task = self.d.runner.start(gen, cm.name(c), lambda res, exc: self._finished(msg, exc))

    def _finished(self, msg, exc):
        self.task = None
        self.current = None
        self.mode = S.MODE_NONE
        if exc is None:
            self.pending = None
            self.complete(msg.seq)
            self.state = S.STATE_PAUSED if self.paused else S.STATE_READY
            self._next()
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
        self._error(f"{cm.name(msg.command)} (seq {msg.seq}) failed: {exc}")
        if not isinstance(exc, (StepFailed, BoxError, ConnectionError)):
            log.error("internal error in %s", cm.name(msg.command), exc_info=exc)

    def _blocked(self, msg, exc: Blocked):
        """The move is undone (the cart is back where it started): abort it, drop the
        queue, report the obstacle, stay ready."""
        self.obstacles += 1
        self.blocked_seq = msg.seq
        self.blocked_tile = tuple(exc.tile) if exc.tile is not None else tuple(self.pose[:2])
        self.blocked_reason = str(exc)
        dropped = [m.seq for m in self.queue]
        self.last_aborted_seq = max([self.last_aborted_seq, msg.seq] + dropped)
        self.queue.clear()
        self.d.dataset.journal("aborted", {
            "seq": msg.seq, "sender": msg.auth.sender_id, "cmd": msg.command, "reason": "blocked",
            "blocked_tile": list(self.blocked_tile), "what": self.blocked_reason,
            "pose": list(self.pose), "base": list(self.d.pulses.account.base),
            "dropped": dropped, "state_seq": self.d.robot.seq if self.d.robot else None},
            self.d.clock.utime())
        self.pending = None
        log.warning("%s (seq %d): obstacle on tile %s: %s; back on %s, %d queued command(s) "
                    "dropped", cm.name(msg.command), msg.seq, self.layout_name(*self.blocked_tile),
                    self.blocked_reason, self.layout_name(*self.pose[:2]), len(dropped))
        self.state = S.STATE_PAUSED if self.paused else S.STATE_READY
        self.d.status.publish_status()

    def _error(self, text: str):
        self.errors += 1
        self.last_error = text
        self.state = S.STATE_ERROR
        self.paused = True
        log.error("%s", text)

    # -- command bodies (generators) -----------------------------------------
    def _command(self, msg, resume):
        c = msg.command
        start = self.pose
        if resume is None:
            target = self._target_pose(c, start)
            if c in cm.ACQUISITION or c in cm.TURNS or c in cm.THROUGH:
                self.pending = {"seq": msg.seq, "sender": msg.auth.sender_id, "cmd": c,
                                "from": list(start), "to": list(target)}
                self.d.dataset.journal("intent", self.pending, self.d.clock.utime())
        else:
            start, target = tuple(resume["from"]), tuple(resume["to"])
        if c in (C.CMD_FORWARD, C.CMD_BACKWARD):
            yield from self._move_tile(target)
            yield from self._acquire(msg, target)
        elif c in cm.THROUGH:
            yield from self._move_tile(target)
            self._done(msg, target, snapped=True)
        elif c == C.CMD_ACQUIRE:
            self.d.pulses.begin(MOVE)
            self.d.pulses.snap(self.d.clock.monotonic())
            yield from self._acquire(msg, target)
        elif c in cm.TURNS:
            yield from self._turn(start, target)
            self._done(msg, target, snapped=True)
        else:
            yield from self._nudge(msg)
            self._done(msg, self.pose, snapped=False)

    def _target_pose(self, c, pose):
        x, y, h = pose
        if c in cm.TILE_MOVES:
            x, y = self._step_target(c, pose)
        elif c == C.CMD_TURN_LEFT:
            h = (h + 90) % 360
        elif c == C.CMD_TURN_RIGHT:
            h = (h - 90) % 360
        return (x, y, h)

    def _drive(self, goal_fn, what: str):
        goal = goal_fn()
        ok = yield Until(lambda: goal.done, goal.timeout_s + 5.0)
        if ok and goal.blocked:
            raise Blocked(f"{what}: {goal.failed}", self._obstacle_tile(goal))
        if not ok or goal.failed:
            raise StepFailed(f"{what}: {goal.failed or 'no progress'}")
        self.motion_end_t = self.d.clock.monotonic()

    def _obstacle_tile(self, goal):
        """The tile the cart was moving into when it was stopped: 0.3 m ahead of the
        cart along its motion (straight: along the heading; spin: the cart swings
        round the robot's centre)."""
        r = self.robot_floor()
        if r is None:
            return None
        x, y, th = r
        cx, cy = self.geo.cart_of_robot(x, y, th)
        if goal.kind == "straight":
            s = (goal.x - x) * math.cos(goal.heading) + (goal.y - y) * math.sin(goal.heading)
            ux, uy = math.copysign(1.0, s) * math.cos(th), math.copysign(1.0, s) * math.sin(th)
        else:
            w = math.copysign(1.0, wrap(goal.heading - th)) * self.geo.offset_m
            ux, uy = -w * math.sin(th), w * math.cos(th)
            n = math.hypot(ux, uy) or 1.0
            ux, uy = ux / n, uy / n
        return self.geo.tile_of(cx + 0.3 * ux, cy + 0.3 * uy)

    def _retreat(self, steps, blocked: Blocked):
        """Drive the goals of ``steps`` (callables) in order to undo a blocked move."""
        self.state = S.STATE_MOVING
        for fn, what in steps:
            try:
                yield from self._drive(fn, what)
            except Blocked as b:
                raise StepFailed(f"{blocked} and then blocked backing away: {b}") from None

    def _move_tile(self, target):
        tx, ty, h = target
        th = math.radians(h)
        self.state = S.STATE_MOVING
        self.d.pulses.begin(MOVE)
        rx, ry = self.geo.robot_for_cart(*self.geo.tile_center(tx, ty), th)
        now = self.d.clock.monotonic
        try:
            yield from self._drive(lambda: self.d.motion.straight(rx, ry, th, now()),
                                   f"move to tile {self.layout_name(tx, ty)}")
        except Blocked as b:
            b.tile = (tx, ty)
            fx, fy, fh = self.pose
            sx, sy = self.geo.robot_for_cart(*self.geo.tile_center(fx, fy), th)
            yield from self._retreat([(lambda: self.d.motion.straight(sx, sy, th, now(), True),
                                       f"back to tile {self.layout_name(fx, fy)}")], b)
            self._check_snap((fx, fy, h))
            self.d.pulses.undo(self.d.clock.monotonic())
            raise
        self._check_snap(target)
        fx, fy, _ = self.pose
        dx, dy = DIRS[h]
        tiles = (tx - fx) * dx + (ty - fy) * dy
        self.d.pulses.snap(self.d.clock.monotonic(), tiles=int(tiles))
        self.pose = target

    def _check_snap(self, target):
        cart = self.cart_floor()
        tx, ty, h = target
        if cart is None:
            raise StepFailed("no pose to snap")
        tile = self.geo.tile_of(cart[0], cart[1])
        cx, cy = self.geo.tile_center(tx, ty)
        off = math.hypot(cart[0] - cx, cart[1] - cy)
        if tile != (tx, ty) or off > self.set.snap_tolerance_m or snap_heading(cart[2]) != h:
            raise StepFailed(f"cart ended at ({cart[0]:.3f}, {cart[1]:.3f}) m heading "
                             f"{math.degrees(cart[2]):.1f} deg, {off:.3f} m from the centre of "
                             f"{tile_name(tx, ty)} at {h} deg")

    def _turn(self, start, target):
        sx, sy, h0 = start
        h1 = target[2]
        quarters = 1 if (h1 - h0) % 360 == 90 else -1
        self.state = S.STATE_TURNING
        self.d.pulses.begin(TURN_LEFT if quarters > 0 else TURN_RIGHT)
        c0 = self.geo.tile_center(sx, sy)
        t0, t1 = math.radians(h0), math.radians(h1)
        now = self.d.clock.monotonic
        m = self.d.motion
        d = self.geo.offset_m
        out = self.geo.robot_for_cart(c0[0], c0[1], t1)
        phase = 1
        p = self.robot_floor()
        if p is not None and abs(wrap(p[2] - t1)) < math.radians(20):
            phase = 3
        elif p is not None and math.hypot(p[0] - c0[0], p[1] - c0[1]) < 0.2:
            phase = 2
        cur = phase
        try:
            if d != 0 and phase <= 1:
                cur = 1
                yield from self._drive(lambda: m.straight(c0[0], c0[1], t0, now()),
                                       "turn: over the tile")
            if phase <= 2:
                cur = 2
                yield from self._drive(lambda: m.spin(t1, now()), "turn: spin")
            if d != 0:
                cur = 3
                yield from self._drive(lambda: m.straight(out[0], out[1], t1, now()),
                                       "turn: out again")
        except Blocked as b:
            back = self.geo.robot_for_cart(c0[0], c0[1], t0)
            steps = []
            if cur >= 3:
                steps.append((lambda: m.straight(c0[0], c0[1], t1, now(), True),
                              "turn undone: over the tile"))
            if cur >= 2:
                steps.append((lambda: m.spin(t0, now(), True), "turn undone: spin back"))
            if d != 0:
                steps.append((lambda: m.straight(back[0], back[1], t0, now(), True),
                              "turn undone: out"))
            yield from self._retreat(steps, b)
            self._check_snap((sx, sy, h0))
            self.d.pulses.undo(self.d.clock.monotonic())
            raise
        self._check_snap((sx, sy, h1))
        self.d.pulses.snap(self.d.clock.monotonic(), quarters=quarters)
        self.pose = (sx, sy, h1)

    def _nudge(self, msg):
        c = msg.command
        p = self.robot_floor()
        if p is None:
            raise StepFailed("no pose")
        now = self.d.clock.monotonic
        m = self.d.motion
        self.state = S.STATE_MOVING
        if c in (C.CMD_NUDGE_FORWARD, C.CMD_NUDGE_BACKWARD):
            dist = (msg.nudge_m or self.set.nudge_m) * (1 if c == C.CMD_NUDGE_FORWARD else -1)
            self.d.pulses.begin(MOVE)
            x, y = p[0] + dist * math.cos(p[2]), p[1] + dist * math.sin(p[2])
            yield from self._drive(lambda: m.straight(x, y, p[2], now()), "nudge")
        else:
            ang = math.radians(msg.nudge_deg or self.set.nudge_deg)
            left = c == C.CMD_NUDGE_LEFT
            self.d.pulses.begin(TURN_LEFT if left else TURN_RIGHT)
            yield from self._drive(lambda: m.spin(wrap(p[2] + (ang if left else -ang)), now()), "nudge")
        self.d.pulses.end(now())

    def _done(self, msg, pose, snapped: bool):
        data = {"seq": msg.seq, "sender": msg.auth.sender_id, "cmd": msg.command, "pose": list(pose),
                "state_seq": self.d.robot.seq if self.d.robot else None}
        if snapped:
            data["base"] = list(self.d.pulses.account.base)
        self.d.dataset.journal("done", data, self.d.clock.utime())

    # -- acquisition ----------------------------------------------------------
    def _acquire(self, msg, target):
        tx, ty, h = target
        clock = self.d.clock
        box = self.d.box
        self.state = S.STATE_SETTLING
        if self.motion_end_t is None:
            self.motion_end_t = clock.monotonic()
        settle_end = self.motion_end_t + self.set.settle_s
        yield from self._pulses_out()
        board = self.d.board
        before = yield from box.scan_info()
        wait = settle_end - clock.monotonic()
        if wait > 0:
            yield Sleep(wait)
        self.state = S.STATE_TRIGGERING
        t_trig = clock.monotonic()
        board.pulse_trigger(self.set.trigger_s)
        self.last_settle_s = t_trig - self.motion_end_t
        scan = None
        while clock.monotonic() - t_trig < self.set.trigger_s + self.set.scan_wait_s:
            yield Sleep(0.25)
            info = yield from box.scan_info()
            if info.number > before.number:
                scan = info
                break
        if scan is None:
            raise StepFailed(f"box made no scan within {self.set.trigger_s + self.set.scan_wait_s:g} s "
                             "of the trigger")
        left = self.set.trigger_s - (clock.monotonic() - t_trig)
        if left > 0:
            yield Sleep(left)
        self.state = S.STATE_READING
        readings = yield from box.fetch()
        errs = yield from box.check_errors()
        if errs:
            log.warning("box reported: %s", errs)
        self._register(msg, target, scan, readings)

    def _pulses_out(self):
        """Never trigger before the pulses are out: the board reports the movements
        played, then the box's live counts must equal the movement's target."""
        clock, pulses = self.d.clock, self.d.pulses
        ok = yield Until(lambda: pulses.drained(clock.monotonic()), self.set.drain_timeout_s)
        if not ok:
            raise StepFailed(f"the data board has not played the pulses out within "
                             f"{self.set.drain_timeout_s:g} s; not triggering")
        want = pulses.expected_counts()
        t0 = clock.monotonic()
        while True:
            counts = yield from self.d.box.live_counts()
            if tuple(counts) == want:
                return
            if clock.monotonic() - t0 >= self.set.count_wait_s:
                self.pulse_mismatches += 1
                raise StepFailed(f"the box counts {counts[0]},{counts[1]} but the movement's target "
                                 f"is {want[0]},{want[1]} (x4, CW) after {self.set.count_wait_s:g} s: "
                                 "the pulses are not out; not triggering")
            yield Sleep(0.05)

    def _register(self, msg, target, scan, readings):
        tx, ty, h = target
        exp = self.d.pulses.expected_counts()
        counts = (scan.counts_left, scan.counts_right)
        if counts != exp:
            self.pulse_mismatches += 1
            log.warning("box counted %s, the mimicker generated %s", counts, exp)
        cart = self.cart_floor() or (*self.geo.tile_center(tx, ty), math.radians(h))
        name = self.layout_name(tx, ty)
        sample = Sample(tile=(tx, ty), tile_id=name, heading_deg=h, utime=self.d.clock.utime(),
                        cart_pose=cart, box_scan=scan.number, counts=counts, generated=exp,
                        settle_s=self.last_settle_s,
                        premature=self.last_settle_s < self.set.premature_below_s,
                        values=readings.values, status=readings.status,
                        cmd_sender=msg.auth.sender_id, cmd_seq=msg.seq)
        done = {"seq": msg.seq, "sender": msg.auth.sender_id, "cmd": msg.command, "pose": [tx, ty, h],
                "base": list(self.d.pulses.account.base),
                "state_seq": self.d.robot.seq if self.d.robot else None}
        sid = self.d.dataset.add_sample(self.scan["id"], sample, done)
        self.samples += 1
        self.last_sample = (sample, sid)
        self.d.publish_sample(sample)

    def layout_name(self, tx, ty) -> str:
        if tx < 0 or ty < 0:
            return f"({tx},{ty})"
        return tile_name(tx, ty)


def sample_summary(sample) -> tuple[int, float, float, float]:
    vals = np.array([v for v in sample.values if v is not None], float)
    if not len(vals):
        return 0, math.nan, math.nan, math.nan
    return len(vals), float(vals.mean()), float(vals.min()), float(vals.max())
