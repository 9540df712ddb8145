"""The cart's moves on the tile grid (navigation): one tile straight, a quarter turn that
keeps the cart on its tile, the nudges. A tile move or turn ends snapped (the cart within
``snap_tolerance_m`` of the tile's centre on one of four headings, the pulses made
Table 5.1's); one stopped by an obstacle is driven back the way it came and raises
:class:`Blocked`."""
from __future__ import annotations

import math

import lcmtypes
from mrobot_common.layout import tile_name
from onboard.rmmt_daq.failures import Blocked, StepFailed
from onboard.rmmt_daq.floor import DIRS, snap_heading, wrap
from onboard.rmmt_daq.mimicker import MOVE, TURN_LEFT, TURN_RIGHT
from onboard.rmmt_daq.tasks import Until

C = lcmtypes.rmmt_cmd_t
S = lcmtypes.rmmt_status_t


class CartMoves:
    def __init__(self, scanner):
        self.sc = scanner               # the cart's pose (set when a move has snapped) and state
        self.d = scanner.d              # clock, motion controller, pulses
        self.geo = scanner.geo
        self.set = scanner.set
        self.end_t = None               # monotonic time the last drive stopped (done)
        self.still_t = None             # when the wheels were seen still after it (acquisition)

    def drive(self, goal_fn, what: str):
        """Run the motion goal ``goal_fn()`` makes until it is done."""
        tl, now = self.sc.timeline, self.d.clock.monotonic
        goal = goal_fn()
        tl.mark(f"drive {what}", now())
        ok = yield Until(lambda: goal.done, goal.timeout_s + 5.0)
        if goal.reached_t is not None:
            tl.mark("reached", goal.reached_t)
        if ok and goal.blocked:
            raise Blocked(f"{what}: {goal.failed}", self._obstacle_tile(goal))
        if not ok or goal.failed:
            raise StepFailed(f"{what}: {goal.failed or 'no progress'}")
        self.end_t = now()
        tl.mark("stopped", self.end_t)

    def _obstacle_tile(self, goal):
        """The tile the cart was moving into when it was stopped: 0.3 m ahead of the
        cart along its motion (straight: along the heading; spin: the cart swings
        round the robot's centre)."""
        r = self.sc.robot_floor()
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
        self.sc.state = S.STATE_MOVING
        for fn, what in steps:
            try:
                yield from self.drive(fn, what)
            except Blocked as b:
                raise StepFailed(f"{blocked} and then blocked backing away: {b}") from None

    def move_tile(self, target):
        """Drive the cart to the centre of tile ``target`` on its heading (one tile on)."""
        sc = self.sc
        tx, ty, h = target
        th = math.radians(h)
        sc.state = S.STATE_MOVING
        self.d.pulses.begin(MOVE)
        rx, ry = self.geo.robot_for_cart(*self.geo.tile_center(tx, ty), th)
        now = self.d.clock.monotonic
        try:
            yield from self.drive(lambda: self.d.motion.straight(rx, ry, th, now()),
                                  f"move to tile {sc.layout_name(tx, ty)}")
        except Blocked as b:
            b.tile = (tx, ty)
            fx, fy, fh = sc.pose
            sx, sy = self.geo.robot_for_cart(*self.geo.tile_center(fx, fy), th)
            yield from self._retreat([(lambda: self.d.motion.straight(sx, sy, th, now(), True),
                                       f"back to tile {sc.layout_name(fx, fy)}")], b)
            self._check_snap((fx, fy, h))
            self.d.pulses.undo(self.d.clock.monotonic())
            raise
        self._check_snap(target)
        fx, fy, _ = sc.pose
        dx, dy = DIRS[h]
        tiles = (tx - fx) * dx + (ty - fy) * dy
        self.d.pulses.snap(self.d.clock.monotonic(), tiles=int(tiles))
        sc.pose = target

    def _check_snap(self, target):
        cart = self.sc.cart_floor()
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

    def turn(self, start, target):
        """Turn +-90 degrees on the start tile: back the robot up over the cart's tile,
        spin, drive out again (a resumed turn starts at the phase the robot is in)."""
        sx, sy, h0 = start
        h1 = target[2]
        quarters = 1 if (h1 - h0) % 360 == 90 else -1
        self.sc.state = S.STATE_TURNING
        self.d.pulses.begin(TURN_LEFT if quarters > 0 else TURN_RIGHT)
        c0 = self.geo.tile_center(sx, sy)
        t0, t1 = math.radians(h0), math.radians(h1)
        now = self.d.clock.monotonic
        m = self.d.motion
        d = self.geo.offset_m
        out = self.geo.robot_for_cart(c0[0], c0[1], t1)
        phase = self._turn_phase(c0, t1)
        cur = phase
        try:
            if d != 0 and phase <= 1:
                cur = 1
                yield from self.drive(lambda: m.straight(c0[0], c0[1], t0, now()),
                                      "turn: over the tile")
            if phase <= 2:
                cur = 2
                yield from self.drive(lambda: m.spin(t1, now()), "turn: spin")
            if d != 0:
                cur = 3
                yield from self.drive(lambda: m.straight(out[0], out[1], t1, now()),
                                      "turn: out again")
        except Blocked as b:
            yield from self._retreat(self._turn_undo(cur, c0, t0, t1), b)
            self._check_snap((sx, sy, h0))
            self.d.pulses.undo(self.d.clock.monotonic())
            raise
        self._check_snap((sx, sy, h1))
        self.d.pulses.snap(self.d.clock.monotonic(), quarters=quarters)
        self.sc.pose = (sx, sy, h1)

    def _turn_phase(self, c0, t1) -> int:
        """Where a turn to heading ``t1`` on the tile centred at ``c0`` starts: 1 over the
        tile, 2 spin, 3 out again (the robot already faces ``t1``)."""
        p = self.sc.robot_floor()
        if p is not None and abs(wrap(p[2] - t1)) < math.radians(20):
            return 3
        if p is not None and math.hypot(p[0] - c0[0], p[1] - c0[1]) < 0.2:
            return 2
        return 1

    def _turn_undo(self, cur: int, c0, t0, t1):
        """The drives that undo a turn blocked in phase ``cur``, last phase first."""
        now = self.d.clock.monotonic
        m = self.d.motion
        back = self.geo.robot_for_cart(c0[0], c0[1], t0)
        steps = []
        if cur >= 3:
            steps.append((lambda: m.straight(c0[0], c0[1], t1, now(), True),
                          "turn undone: over the tile"))
        if cur >= 2:
            steps.append((lambda: m.spin(t0, now(), True), "turn undone: spin back"))
        if self.geo.offset_m != 0:
            steps.append((lambda: m.straight(back[0], back[1], t0, now(), True),
                          "turn undone: out"))
        return steps

    def nudge(self, msg):
        """Move or turn slightly (``nudge_m`` / ``nudge_deg`` unless the command says)."""
        c = msg.command
        p = self.sc.robot_floor()
        if p is None:
            raise StepFailed("no pose")
        now = self.d.clock.monotonic
        m = self.d.motion
        self.sc.state = S.STATE_MOVING
        if c in (C.CMD_NUDGE_FORWARD, C.CMD_NUDGE_BACKWARD):
            dist = (msg.nudge_m or self.set.nudge_m) * (1 if c == C.CMD_NUDGE_FORWARD else -1)
            self.d.pulses.begin(MOVE)
            x, y = p[0] + dist * math.cos(p[2]), p[1] + dist * math.sin(p[2])
            yield from self.drive(lambda: m.straight(x, y, p[2], now()), "nudge")
        else:
            ang = math.radians(msg.nudge_deg or self.set.nudge_deg)
            left = c == C.CMD_NUDGE_LEFT
            self.d.pulses.begin(TURN_LEFT if left else TURN_RIGHT)
            yield from self.drive(lambda: m.spin(wrap(p[2] + (ang if left else -ang)), now()), "nudge")
        self.d.pulses.end(now())
