"""Autonomous scan: a coverage path over every free tile, with turn and move
bounds (:mod:`host.rmmt.bounds`) and replanning when a tile turns out blocked.

The cart moves one tile forward (``f``) or backward (``b``) along its heading, or
turns 90 deg in place (``l`` counter-clockwise, ``r`` clockwise): the thesis's
keys. A *move* is one tile; a *turn* is one 90 deg turn command (driving
backward needs none).

Method. The floor's maximal straight segments are the only places a straight
run can lie; a cover of the target tiles by segments with few segments per
axis (the one the turn bound's integer programme finds), or all horizontal /
all vertical segments, gives the *lines* to sweep (each cut to the stretch between
its first and last target). For each line set: a greedy chain (the line whose
unvisited part is reached soonest, from the cart's tile and heading, Dijkstra over
(tile, heading) states at the firmware's times) and a nearest-first order are
improved as a travelling-salesman tour over the lines' ends and headings
(:mod:`host.rmmt.line_tour`); the plan sweeps the lines in the tour's order, each
over its part still unvisited, and is toured again over the stretches it actually
swept (``TOUR_ROUNDS``). The quickest plan's walk is toured again over its targets,
each in one of four headings (:mod:`host.rmmt.state_tour`, up to 800 targets), and
the quickest plans are improved on the walk itself (:mod:`host.rmmt.walk_search`),
the quickest of them toured and searched again while that gains
(``STATE_ROUNDS``); the plan with the least driving time (moves x
``MOVE_S`` + turns x ``TURN_S``) wins, a near-tie (``NEAR``) going to the plan nearer
the ratio goals; everything is deterministic. Revisited tiles are crossed
without a new acquisition (``acquire`` false).
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
from scipy import sparse
from scipy.sparse.csgraph import dijkstra

from . import bounds, line_tour, state_tour, walk_improve
from .grid import HEADINGS_DEG, STEPS, Grid, heading_index

TOUR_ROUNDS = 3                # tours, each over the stretches the last one swept
#: how far (in moves) the tour's costs are searched; beyond, the cost is this + the
#: Manhattan distance (the plan then drives a shortest path found when it gets there)
TOUR_REACH = 20.0
NEAREST_START_TILES = 800      # above: fewer tours (plan time; see _tours)
#: the tour's cost of a turn, as multiples of its true cost (TURN_S / MOVE_S moves): each
#: gives another plan (a dearer turn steers the local search to other tours), all are
#: judged at the true times; above NEAREST_START_TILES only the first (plan time)
#: a cheaper turn (x0.5, x0.3) steers them to plans of fewer moves and more turns, which
#: the walk search and the near-tie rule (``NEAR``) then judge; those two are toured over
#: the balanced cover's lines only (plan time)
TURN_WEIGHTS = (1.0, 1.35, 2.0, 0.5, 0.3)
MAX_LINES_X = 2.0              # line sets of more than this x the fewest lines are not tried
#: the scan's time per command, measured on the firmware simulator (sim.arcos PatrolBot
#: towing the cart 0.75 m behind, the acquisition daemon's motion, in-process rig): one
#: tile rest to rest 3.3 s; a 90 deg turn in the tile (back up by the offset, spin, drive
#: out) 9.75 s; an acquisition adds its dwell, the same for every plan
MOVE_S, TURN_S = 3.3, 9.75
#: of the plans within this fraction of the quickest one's driving time, the one nearest
#: the ratio goals (moves <= GOAL_MOVES x move bound, turns <= GOAL_TURNS x turn bound) wins
NEAR = 0.01
WALK_NEAR = 0.01
#: rounds of state tour (host.rmmt.state_tour) + walk search on the quickest plan
STATE_ROUNDS = 3
GOAL_MOVES, GOAL_TURNS = 1.05, 1.3
#: the acquisition daemon's command word (mrobot_common.rmmt_commands.WORDS) of a step:
#: (planner command, acquire) -> word; the first step acquires on the start tile
DAEMON_WORDS = {("f", True): "forward", ("b", True): "backward",
                ("f", False): "move-forward", ("b", False): "move-backward",
                ("l", False): "turn-left", ("r", False): "turn-right",
                (None, True): "acquire"}


@dataclass
class Plan:
    tiles: list                      # (row, col) per state, start first
    headings: list                   # heading index per state
    commands: list                   # "f" "b" "l" "r" between consecutive states
    acquire: list                    # per state: first visit of a target tile
    moves: int = 0
    turns: int = 0
    unreachable: list = field(default_factory=list)
    bounds: dict = field(default_factory=dict)
    variant: str = ""
    plan_s: float = 0.0

    def report(self) -> dict:
        b = self.bounds
        return {"moves": self.moves, "turns": self.turns, "tiles": int(sum(self.acquire)),
                "move_bound": b.get("moves"), "turn_bound": b.get("turns"),
                "move_ratio": self.moves / b["moves"] if b.get("moves") else 1.0,
                "turn_ratio": self.turns / b["turns"] if b.get("turns") else
                (1.0 if self.turns == 0 else float("inf")),
                "turn_bound_exact": b.get("exact"), "turn_bound_stop": b.get("stop"),
                "unreachable": self.unreachable,
                "variant": self.variant, "plan_s": self.plan_s,
                "drive_s": round(self.moves * MOVE_S + self.turns * TURN_S, 1)}

    def daemon_commands(self) -> list[str]:
        """The plan as the acquisition daemon's command words, in order (a revisited
        tile is moved through without acquiring)."""
        out = []
        for a, cmd in zip(self.acquire, [None] + self.commands):
            if cmd is None and not a:
                continue
            out.append(DAEMON_WORDS[(cmd, bool(a) if cmd in (None, "f", "b") else False)])
        return out

    def to_json(self, grid: Grid) -> dict:
        """JSON-ready plan in the layout's tile coordinates (x, y) and names."""
        rep = self.report()
        rep["unreachable"] = [list(grid.xy(t)) for t in self.unreachable]
        x, y = grid.xy(self.tiles[0])
        steps = []
        for (r, c), k, a, cmd in zip(self.tiles, self.headings, self.acquire, [None] + self.commands):
            tx, ty = grid.xy((r, c))
            word = None
            if cmd is not None or a:
                word = DAEMON_WORDS[(cmd, bool(a) if cmd in (None, "f", "b") else False)]
            steps.append({"tile": [tx, ty], "tile_id": grid.name((r, c)),
                          "heading_deg": HEADINGS_DEG[k], "acquire": bool(a), "command": cmd,
                          "daemon": word})
        return {**rep, "start": {"tile": [x, y], "tile_id": grid.name(self.tiles[0]),
                                 "heading_deg": HEADINGS_DEG[self.headings[0]]},
                "steps": steps}


class _Floor:
    """(tile, heading) state graph over the passable tiles."""

    def __init__(self, free: np.ndarray, turn_weight: float, no_turn: np.ndarray | None = None):
        self.free, self.turn_weight, self.no_turn = free, turn_weight, no_turn
        rows, cols = free.shape
        self.cols = cols
        n = rows * cols
        src, dst, w = [], [], []
        idx = np.arange(n).reshape(rows, cols)
        for k, (dr, dc) in enumerate(STEPS):
            # tiles whose step along k stays on a free tile
            r0, r1 = max(0, -dr), rows - max(0, dr)
            c0, c1 = max(0, -dc), cols - max(0, dc)
            ok = free[r0:r1, c0:c1] & free[r0 + dr:r1 + dr, c0 + dc:c1 + dc]
            s = idx[r0:r1, c0:c1][ok]
            t = idx[r0 + dr:r1 + dr, c0 + dc:c1 + dc][ok]
            # forward along heading k, and backward along the opposite heading
            for hk in (k, (k + 2) % 4):
                src.append(s * 4 + hk), dst.append(t * 4 + hk), w.append(np.ones(len(s)))
        cells = idx[free if no_turn is None else free & ~no_turn]
        for dk in (1, 3):
            for k in range(4):
                src.append(cells * 4 + k), dst.append(cells * 4 + (k + dk) % 4)
                w.append(np.full(len(cells), turn_weight))
        src, dst, w = np.concatenate(src), np.concatenate(dst), np.concatenate(w)
        self.g = sparse.csr_matrix((w, (src, dst)), shape=(n * 4, n * 4))

    def state(self, r, c, k):
        return (r * self.cols + c) * 4 + k

    def box(self, r0, r1, c0, c1) -> "_Floor":
        """The graph of rows ``r0:r1``, columns ``c0:c1`` alone (tiles numbered in it)."""
        nt = None if self.no_turn is None else self.no_turn[r0:r1, c0:c1]
        return _Floor(self.free[r0:r1, c0:c1], self.turn_weight, nt)

    def unstate(self, s):
        cell, k = divmod(int(s), 4)
        return divmod(cell, self.cols) + (k,)


def _lines(free, targets, axes, cover=None):
    """Lines to sweep: (cells [L, 2] in order, axis heading index) per segment."""
    hseg, vseg, hlen, vlen = bounds.segments(free)
    out = []
    rr, cc = np.nonzero(targets)
    if cover is not None:
        hs, vs = set(cover[0]), set(cover[1])
    else:
        hs = set(hseg[rr, cc][hlen[hseg[rr, cc]] >= 2].tolist()) if "h" in axes else set()
        vs = set(vseg[rr, cc][vlen[vseg[rr, cc]] >= 2].tolist()) if "v" in axes else set()
        # tiles no chosen line reaches get their other segment
        for r, c in zip(rr, cc):
            if hseg[r, c] not in hs and vseg[r, c] not in vs:
                (hs if hlen[hseg[r, c]] >= 2 else vs).add(int(hseg[r, c] if hlen[hseg[r, c]] >= 2
                                                               else vseg[r, c]))
    for s in sorted(hs):
        r, c = np.nonzero(hseg == s)
        out.append((np.stack([r, c], 1), 0))
    for s in sorted(vs):
        r, c = np.nonzero(vseg == s)
        out.append((np.stack([r, c], 1), 3))
    return out


def _chain(floor: _Floor, targets: np.ndarray, lines, start, k0):
    """Greedy: the line whose unvisited stretch is reached soonest, swept end to end,
    until every target is visited. The states, the targets left (unreachable) and the
    stretches swept, in order."""
    todo = targets.copy()
    r, c = start
    states, swept = [(r, c, k0)], []
    todo[r, c] = False
    cur = floor.state(r, c, k0)
    if not lines:
        return states, todo, swept
    cells = np.concatenate([ln for ln, _ in lines])            # every line's tiles, in order
    lid = np.concatenate([np.full(len(ln), i) for i, (ln, _) in enumerate(lines)])
    axis = np.array([ax for _, ax in lines])
    flat = cells[:, 0] * floor.cols + cells[:, 1]
    while todo.any():
        dist, pred = dijkstra(floor.g, indices=cur, return_predecessors=True)
        idx = np.nonzero(todo[cells[:, 0], cells[:, 1]])[0]
        if len(idx) == 0:
            break
        ids, first = np.unique(lid[idx], return_index=True)
        last = np.r_[first[1:], len(idx)] - 1
        a_end, b_end = idx[first], idx[last]                   # uncovered hull of each line
        span = b_end - a_end
        # candidates: enter at either end, sweeping towards the other, heading along
        # the sweep (drive forward) or against it (drive backward)
        ent = np.r_[a_end, a_end, b_end, b_end]
        ext = np.r_[b_end, b_end, a_end, a_end]
        ax = axis[ids]
        kk = np.r_[ax, (ax + 2) % 4, (ax + 2) % 4, ax]
        st = flat[ent] * 4 + kk
        d = dist[st]
        key = np.lexsort((-np.r_[span, span, span, span], d))
        j = key[0]
        if not np.isfinite(d[j]):
            break                                               # the rest is unreachable
        goal, a, b, hk = int(st[j]), int(ent[j]), int(ext[j]), int(kk[j])
        hop = []
        s = goal
        while s != cur:
            hop.append(s)
            s = pred[s]
        for s in reversed(hop):
            states.append(floor.unstate(s))
        step = 1 if b >= a else -1
        for i in range(a + step, b + step, step):
            states.append((int(cells[i][0]), int(cells[i][1]), hk))
        for rr_, cc_, _ in states[-(len(hop) + abs(b - a)) - 1:]:
            todo[rr_, cc_] = False
        cur = floor.state(*states[-1])
        swept.append((cells[min(a, b):max(a, b) + 1], int(axis[lid[a]])))
    return states, todo, swept


def _hulls(lines, targets):
    """Each line cut to the stretch from its first to its last target tile."""
    out = []
    for cells, ax in lines:
        t = np.nonzero(targets[cells[:, 0], cells[:, 1]])[0]
        if len(t):
            out.append((cells[t[0]:t[-1] + 1], ax))
    return out


def _tour(floor: _Floor, lines, start, k0, order=None):
    """Order and ways of sweeping ``lines`` (hulls): a :class:`~host.rmmt.line_tour.Tour`
    from ``order`` (default: nearest line first) improved by local search; with the
    tour's source states and their shortest-path predecessors (for :func:`_sweep`)."""
    n = len(lines)
    src = np.empty(4 * n + 1, dtype=np.int64)
    for i, (cells, ax) in enumerate(lines):
        for e, (r, c) in enumerate((cells[0], cells[-1])):
            for h in (0, 1):
                src[4 * i + 2 * e + h] = floor.state(int(r), int(c), (ax + 2 * h) % 4)
    src[-1] = floor.state(*start, k0)
    dist, pred = dijkstra(floor.g, indices=src, return_predecessors=True, limit=TOUR_REACH)
    cost = dist[:, src[:-1]]
    far = ~np.isfinite(cost)
    if far.any():                               # beyond the search radius: an estimate
        cell = src // 4
        rr, cc = cell // floor.cols, cell % floor.cols
        manhattan = np.abs(rr[:, None] - rr[None, :-1]) + np.abs(cc[:, None] - cc[None, :-1])
        cost = np.where(far, TOUR_REACH + manhattan, cost)
    tour = line_tour.Tour(cost, n)
    order, ways, _ = tour.improve(_nearest_order(tour) if order is None else order)
    return order, ways, src, pred


def _sweep(floor: _Floor, targets, lines, sol, start, k0):
    """States of a plan sweeping the lines in the tour's order (``sol`` from
    :func:`_tour`), each only over the stretch still unvisited (in its tour way while the
    stretch is the whole line, else the way reached soonest); and the stretches swept."""
    order, ways, src, pred = sol
    todo = targets.copy()
    r, c = start
    todo[r, c] = False
    states, swept = [(r, c, k0)], []
    row = len(src) - 1                          # the cart's state as a tour source, if it is one
    for i, w in zip(order.tolist(), ways.tolist()):
        cells, ax = lines[i]
        t = np.nonzero(todo[cells[:, 0], cells[:, 1]])[0]
        if len(t) == 0:
            continue
        hull = cells[t[0]:t[-1] + 1]
        cur = floor.state(*states[-1])
        whole = len(hull) == len(cells)
        goal = _entry_state(floor, hull, ax, w)
        if whole and row is not None and (pred[row, goal] >= 0 or goal == cur):
            back = pred[row]
        else:
            dist, back = dijkstra(floor.g, indices=cur, return_predecessors=True)
            if not whole:
                w = min(range(4), key=lambda v: (dist[_entry_state(floor, hull, ax, v)], v != w))
                goal = _entry_state(floor, hull, ax, w)
        hop, s = [], goal
        while s != cur:
            if s < 0:
                return None, None
            hop.append(s)
            s = int(back[s])
        states.extend(floor.unstate(s) for s in reversed(hop))
        h = (ax + 2 * (w % 2)) % 4
        seq = hull if w // 2 == 0 else hull[::-1]
        states.extend((int(a), int(b), h) for a, b in seq[1:])
        for a, b, _ in states[-(len(hop) + len(hull)):]:
            todo[a, b] = False
        swept.append((hull, ax))
        row = 4 * i + 2 * (1 - w // 2) + w % 2 if whole else None
    return states, swept


def _entry_state(floor, cells, ax, way):
    r, c = cells[0] if way // 2 == 0 else cells[-1]
    return floor.state(int(r), int(c), (ax + 2 * (way % 2)) % 4)


def _tour_plans(floor: _Floor, targets, lines, start, k0, greedy: bool):
    """Plans from :func:`_tour` + :func:`_sweep`, ``TOUR_ROUNDS`` times, each round's
    lines the stretches the last one swept (in its order): the tour then counts what
    the sweeps really drive."""
    n = int(targets.sum())
    if greedy:
        states, left, lines = _chain(floor, targets, lines, start, k0)
        if left.any():
            return
        yield _plan_from_states(states, targets)
    order = np.arange(len(lines)) if greedy else None
    for _ in range(TOUR_ROUNDS):
        sol = _tour(floor, lines, start, k0, order)
        states, swept = _sweep(floor, targets, lines, sol, start, k0)
        if states is None:
            return
        p = _plan_from_states(states, targets)
        if sum(p.acquire) < n:
            return
        yield p
        if len(swept) == len(lines) and all(len(a) == len(b) for (a, _), (b, _) in zip(swept, lines)):
            return                              # nothing trimmed: the same tour again
        lines, order = swept, np.arange(len(swept))


def _nearest_order(tour: line_tour.Tour) -> np.ndarray:
    """A first order: repeatedly the line (in its best way) nearest to the cart."""
    left = np.ones(tour.n, bool)
    order, at = [], tour.start
    for _ in range(tour.n):
        d = np.where(left[:, None], tour.cost[at, tour.entry], np.inf)
        i, w = np.unravel_index(int(np.argmin(d)), d.shape)
        order.append(int(i))
        left[i] = False
        at = int(tour.exit[i, w])
    return np.array(order, dtype=np.int64)


def _no_reversals(states):
    """The states with every run of turns on one tile cut to what it needs: a net 0 or
    180 deg none (after a half turn the cart drives the rest of the plan the other way
    round, forward for backward: the same tiles, headings turned by 180 deg, the same
    turn commands), a net 90 deg one; turns after the last move dropped."""
    out = [states[0]]
    flip = 0                                    # 2: the rest is driven turned by 180 deg
    i, n = 1, len(states)
    while i < n:
        r, c, _ = states[i]
        if (r, c) != out[-1][:2]:
            out.append((r, c, (states[i][2] + flip) % 4))
            i += 1
            continue
        j = i
        while j + 1 < n and states[j + 1][:2] == (r, c):
            j += 1                              # states i..j: turns on this tile
        if j + 1 == n:
            break                               # turns after the last move: not needed
        k_from, k_to = out[-1][2], (states[j][2] + flip) % 4
        net = (k_to - k_from) % 4
        if net % 2:
            out.append((r, c, k_to))
        elif net == 2:
            flip = (flip + 2) % 4
        i = j + 1
    return out


def _plan_from_states(states, targets):
    states = _no_reversals(states)
    seen = np.zeros_like(targets)
    tiles, heads, cmds, acq = [], [], [], []
    moves = turns = 0
    for i, (r, c, k) in enumerate(states):
        if i:
            pr, pc, pk = states[i - 1]
            if (r, c) == (pr, pc):
                cmds.append("l" if k == (pk + 1) % 4 else "r")
                turns += 1
            else:
                dr, dc = r - pr, c - pc
                cmds.append("f" if (dr, dc) == STEPS[k] else "b")
                moves += 1
        tiles.append((r, c))
        heads.append(k)
        acq.append(bool(targets[r, c] and not seen[r, c]))
        seen[r, c] = True
    return Plan(tiles, heads, cmds, acq, moves, turns)


def reachable_states(free: np.ndarray, start, k0: int, no_turn: np.ndarray) -> np.ndarray:
    """Tiles the cart can reach from (start, heading k0) without turning on ``no_turn``."""
    floor = _Floor(free, 1.0, no_turn)
    d = dijkstra(floor.g, indices=floor.state(*start, k0))
    return np.isfinite(d.reshape(-1, 4)).any(axis=1).reshape(free.shape)


def reachable(free: np.ndarray, start) -> np.ndarray:
    seen = np.zeros_like(free)
    stack = [tuple(start)]
    seen[start] = True
    rows, cols = free.shape
    while stack:
        r, c = stack.pop()
        for dr, dc in STEPS:
            q = (r + dr, c + dc)
            if 0 <= q[0] < rows and 0 <= q[1] < cols and free[q] and not seen[q]:
                seen[q] = True
                stack.append(q)
    return seen


def plan(grid: Grid, targets: np.ndarray | None = None, with_bounds: bool = True,
         no_turn: np.ndarray | None = None, bound_time_s: float = bounds.SAFETY_TIME_S,
         turn_weights: tuple = TURN_WEIGHTS, walk_windows: int | None = None,
         state_tours: bool = True) -> Plan:
    """A path from the grid's start visiting every reachable target (default: every
    free tile); unreachable targets are listed in ``Plan.unreachable``. ``no_turn``:
    tiles where the cart must not turn (next to an obstacle found during a scan: the
    turn manoeuvre swings the cart over the neighbouring tiles). ``bound_time_s``: HiGHS's
    wall-clock safety stop on the turn bound (it stops at ``bounds.NODE_LIMIT`` nodes, a
    count of work, so the cover and the plan do not depend on the machine's load; the
    benchmark's rooms solve at the root); ``turn_weights``: :data:`TURN_WEIGHTS`;
    ``walk_windows``: windows the walk search solves (default
    ``walk_search.WINDOWS_PER_TILE`` x targets; 0: no walk search); ``state_tours``: the
    state tour's candidates (:mod:`host.rmmt.state_tour`, up to its ``MAX_TILES``)."""
    t0 = time.perf_counter()
    free = grid.free
    tg = free.copy() if targets is None else (np.asarray(targets, bool) & free)
    reach = reachable(free, grid.start) if no_turn is None else reachable_states(
        free, grid.start, heading_index(grid.heading_deg), no_turn)
    unreachable = [tuple(map(int, x)) for x in np.argwhere(tg & ~reach)]
    tg &= reach
    k0 = heading_index(grid.heading_deg)
    tb = bounds.turn_bound(free, tg, bound_time_s, start_heading=k0, start=grid.start) if tg.sum() > 1 else {
        "turns": 0, "cover_h": [], "cover_v": [], "exact": True, "stop": "optimal"}
    cands = []
    for name, axes, cover in (("balanced", None, (tb["cover_h"], tb["cover_v"])),
                              ("rows", "h", None), ("columns", "v", None)):
        if cover is not None and not (cover[0] or cover[1]):
            continue
        lines = _hulls(_lines(free, tg, axes or "hv", cover), tg)
        if lines:
            cands.append((name, lines))
    small = int(tg.sum()) <= NEAREST_START_TILES
    found = []
    for wt, sets, orders in _tours(turn_weights, cands, small):
        b = _best_tour_plan(_Floor(free, wt * TURN_S / MOVE_S, no_turn), tg, sets, grid.start, k0,
                            orders, "" if wt == 1.0 else f", turns weighted x{wt}")
        if b is not None and all(q.commands != b[1].commands for q in found):
            found.append(b[1])
    # plan time: the walk search on the quickest only above NEAREST_START_TILES, else on
    # those within WALK_NEAR of the quickest (docs/rmmt_host.md: 3 % against 1 %)
    found = sorted(found, key=_drive)
    walk_floor = _Floor(free, TURN_S / MOVE_S, no_turn)
    legs = _state_legs(walk_floor, tg, grid.start, k0) if found and small and state_tours else None
    if legs is not None:                   # the quickest tour plan toured over its targets
        q = _state_tour(legs, found[0], tg, found)
        found = sorted(found + ([q] if q is not None else []), key=_drive)
    found = [q for q in found[:1 if not small else None] if _drive(q) <= _drive(found[0]) * (1 + WALK_NEAR)]
    plans = [_walk_searched(walk_floor, q, tg, walk_windows) for q in found]
    if legs is not None:
        plans += _state_toured(legs, plans, tg, walk_windows)
    move_bound = bounds.move_bound(tg, free, grid.start) if with_bounds else None
    p = _choose(plans, move_bound, tb["turns"]) if plans else _plan_from_states([(*grid.start, k0)], tg)
    p.unreachable = unreachable
    if with_bounds:
        p.bounds = {"moves": move_bound, "turns": tb["turns"],
                    "line_cover": tb.get("line_cover"), "balanced": tb.get("balanced"),
                    "exact": tb["exact"], "stop": tb["stop"]}
    p.plan_s = time.perf_counter() - t0
    return p


def _drive(p: Plan) -> float:
    return p.moves * MOVE_S + p.turns * TURN_S


def _state_legs(floor: _Floor, tg, start, k0):
    """The legs of :mod:`host.rmmt.state_tour` over the targets (``floor`` at the true turn
    cost), or None above ``state_tour.MAX_TILES`` targets (plan time and memory)."""
    cells = tg.copy()
    cells[tuple(start)] = False
    if not cells.any() or cells.sum() > state_tour.MAX_TILES:
        return None
    return state_tour.Legs(floor, np.argwhere(cells), start, k0)


def _state_tour(legs, p: Plan, tg, others=()) -> Plan | None:
    """The plan of :mod:`host.rmmt.state_tour` (the targets toured in (tile, heading) states
    at the true driving time) from the walk of ``p``; None if there is none, or it is
    ``p`` or one of ``others`` again."""
    walk = state_tour.improved(legs, [(r, c, k) for (r, c), k in zip(p.tiles, p.headings)])
    if walk is None:
        return None
    q = _plan_from_states(walk, tg)
    if sum(q.acquire) != int(tg.sum()) or any(q.commands == o.commands for o in [p, *others]):
        return None
    q.variant = f"{p.variant}, state tour"
    return q


def _state_toured(legs, plans, tg, windows) -> list:
    """Plans from the quickest of ``plans`` by :func:`_state_tour` and the walk search,
    again from the new one, while that drives less (``STATE_ROUNDS`` at most)."""
    out = []
    best = min(plans, key=_drive, default=None)
    for _ in range(STATE_ROUNDS if best is not None else 0):
        q = _state_tour(legs, best, tg, plans + out)
        if q is None:
            break
        q = _walk_searched(legs.floor, q, tg, windows)
        out.append(q)
        if _drive(q) >= _drive(best) - 1e-6:
            break
        best = q
    return out


def _walk_searched(floor: _Floor, p: Plan, tg, windows: int | None) -> Plan:
    """``p`` improved by :func:`host.rmmt.walk_improve.improve` (``floor`` at the true turn
    cost) if that drives less (the search keeps only gains; the check here is a second
    one, with the acquisitions counted)."""
    if windows == 0:
        return p
    states = [(r, c, k) for (r, c), k in zip(p.tiles, p.headings)]
    q = _plan_from_states(walk_improve.improve(floor, states, tg, TURN_S / MOVE_S, windows,
                                                cut=_no_reversals), tg)
    if sum(q.acquire) == sum(p.acquire) and _drive(q) < _drive(p) - 1e-6:
        q.variant = p.variant + ", walk search"
        return q
    return p


def _choose(plans, move_bound, turn_bound) -> Plan:
    """The quickest plan; of those within ``NEAR`` of its driving time, the one nearest
    both ratio goals (the larger of moves / (1.05 x move bound) and turns / (1.3 x turn
    bound) least), when the bounds are known. The objective stays the time: this only
    breaks near-ties."""
    fastest = min(_drive(p) for p in plans)
    if not move_bound:
        return min(plans, key=_drive)
    near = [p for p in plans if _drive(p) <= fastest * (1 + NEAR)]
    return min(near, key=lambda p: (max(p.moves / (GOAL_MOVES * move_bound),
                                        p.turns / (GOAL_TURNS * max(turn_bound, 1))), _drive(p)))


def _tours(turn_weights, cands, small: bool):
    """(turn weight, line sets, first orders) of the tours to try: on a room of up to
    ``NEAREST_START_TILES`` targets every weight, every set (a weight below 1: the first
    set, the balanced cover's, alone), both first orders (the greedy chain's and
    nearest-first); above, the greedy chain at the first weight over every
    set, and nearest-first at the second weight over the set of fewest
    lines (plan time)."""
    if small:
        return [(wt, cands if wt >= 1.0 else cands[:1], (True, False)) for wt in turn_weights]
    out = [(turn_weights[0], cands, (True,))]
    if len(turn_weights) > 1 and cands:
        out.append((turn_weights[1], [min(cands, key=lambda c: len(c[1]))], (False,)))
    return out


def _best_tour_plan(floor, tg, cands, start, k0, orders=(True, False), note: str = ""):
    """(driving time, plan) of the quickest of the tour plans (every round, and the greedy
    chain) over the line sets ``cands``; ``orders``: the first orders tried (True: the
    greedy chain's, False: nearest-first)."""
    fewest = min((len(lines) for _, lines in cands), default=0)
    best = None
    for name, lines in cands:
        if len(lines) > MAX_LINES_X * fewest:
            continue                            # many more lines than the fewest: not tried
        for greedy in orders:
            for it, p in enumerate(_tour_plans(floor, tg, lines, start, k0, greedy), 1 - greedy):
                p.variant = f"{name} lines, " + (f"tour {it}" if it else "greedy chain") + (
                    " from the greedy chain" if greedy and it else "") + note
                score = p.moves * MOVE_S + p.turns * TURN_S
                if best is None or score < best[0]:
                    best = (score, p)
    return best


@dataclass
class ScanReport:
    visited: list            # tiles acquired, in order
    skipped: list            # targets never reached (behind discovered obstacles)
    discovered: list         # tiles found blocked during the scan
    replans: int
    moves: int
    turns: int


def scan(grid: Grid, blocked_truth) -> ScanReport:
    """Execute :func:`plan` on a floor where ``blocked_truth`` tiles are blocked
    although the grid says free; each is discovered when the cart is about to
    enter it, and the rest is replanned from where the cart stands."""
    truth = set(map(tuple, blocked_truth))
    known = grid.free.copy()
    targets = grid.free & reachable(grid.free, grid.start)
    done = np.zeros_like(targets)
    visited, discovered = [], []
    replans = moves = turns = 0
    g = grid
    p = plan(g, targets, with_bounds=False)
    i = 0
    r, c = grid.start
    k = heading_index(grid.heading_deg)
    done[r, c] = True
    visited.append((r, c))
    while i < len(p.commands):
        cmd = p.commands[i]
        nr, nc = p.tiles[i + 1]
        if cmd in "fb" and (nr, nc) in truth:
            discovered.append((nr, nc))
            known[nr, nc] = False
            targets[nr, nc] = False
            replans += 1
            g = Grid(known, (r, c), HEADINGS_DEG[k])
            p = plan(g, targets & ~done, with_bounds=False)
            i = 0
            continue
        if cmd in "fb":
            moves += 1
        else:
            turns += 1
        r, c, k = nr, nc, p.headings[i + 1]
        if targets[r, c] and not done[r, c]:
            done[r, c] = True
            visited.append((r, c))
        i += 1
    skipped = [tuple(map(int, x)) for x in np.argwhere(targets & ~done)]
    return ScanReport(visited, skipped, discovered, replans, moves, turns)
