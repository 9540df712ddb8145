"""Scripted scans: a serpentine over a rectangle of free tiles, as operator commands.

From the start tile and heading, ``lanes`` lanes of ``length`` tiles side by side:
acquire the start tile, ``f`` along the lane, at its end turn towards the next lane
(``r`` or ``l``), ``f`` onto it, turn the same way again, and back along it. Every tile
is registered once. (The coverage planner over a whole layout is the console's job,
see docs/rmmt.md.)
"""
from __future__ import annotations

import math

import lcmtypes
from mrobot_common import layout as L

C = lcmtypes.rmmt_cmd_t
_DIRS = {0: (1, 0), 90: (0, 1), 180: (-1, 0), 270: (0, -1)}


def serpentine(layout: L.Layout, start, length: int, lanes: int, first_turn: str = "right"):
    """-> (commands [(code, fields)], tiles in visiting order). Raises ValueError when a
    tile of the rectangle is not free."""
    x, y, h = start
    if length < 1 or lanes < 1:
        raise ValueError("length and lanes must be >= 1")
    cmds = [(C.CMD_ACQUIRE, {})]
    tiles = [(x, y)]
    turn = first_turn
    for lane in range(lanes):
        for _ in range(length - 1):
            dx, dy = _DIRS[h]
            x, y = x + dx, y + dy
            cmds.append((C.CMD_FORWARD, {}))
            tiles.append((x, y))
        if lane == lanes - 1:
            break
        code = C.CMD_TURN_RIGHT if turn == "right" else C.CMD_TURN_LEFT
        step = -90 if turn == "right" else 90
        h = (h + step) % 360
        cmds.append((code, {}))
        dx, dy = _DIRS[h]
        x, y = x + dx, y + dy
        cmds.append((C.CMD_FORWARD, {}))
        tiles.append((x, y))
        h = (h + step) % 360
        cmds.append((code, {}))
        turn = "left" if turn == "right" else "right"
    bad = [t for t in tiles if not layout.is_free(*t)]
    if bad:
        raise ValueError(f"the serpentine crosses tiles that are not free: "
                         f"{', '.join(L.tile_name(*t) if min(t) >= 0 else str(t) for t in bad[:5])}")
    return cmds, tiles


def move_floor_s(d_m: float, accel: float, decel: float, vmax: float) -> float:
    """Fastest rest-to-rest run of d metres with these limits (triangle or trapezoid)."""
    v_peak = math.sqrt(2 * d_m * accel * decel / (accel + decel))
    if v_peak <= vmax:
        return v_peak / accel + v_peak / decel
    return vmax / accel + vmax / decel + (d_m - vmax ** 2 / (2 * accel) - vmax ** 2 / (2 * decel)) / vmax


def spin_floor_s(angle_rad: float, accel: float, decel: float, vmax: float) -> float:
    """Fastest rest-to-rest turn in place (rad, rad/s^2, rad/s): the same profile."""
    return move_floor_s(angle_rad, accel, decel, vmax)


def path_floor_s(words, lim: dict, tile_m: float, offset_m: float, settle_s: float = 3.0,
                 trigger_s: float = 2.0) -> dict:
    """Floor of a scan executed as the daemon's command words (forward, backward,
    move-forward, move-backward, turn-left, turn-right, acquire): every acquisition
    costs settle + trigger; straight runs between stops (an acquisition, a turn, a
    reversal) at the robot's limits ``lim`` (accel, decel, vmax in m/s^2, m/s; racc,
    rdec, rvmax in rad/s^2, rad/s); a 90 deg turn in the tile is the daemon's manoeuvre:
    back the robot up by the cart offset, spin, drive out again. Returns the parts."""
    acq = runs = turns = 0.0
    n_acq = n_turns = 0
    run, run_dir = 0, 0

    def close_run():
        nonlocal run, runs
        if run:
            runs += move_floor_s(run * tile_m, lim["accel"], lim["decel"], lim["vmax"])
        run = 0

    turn_s = spin_floor_s(math.pi / 2, lim["racc"], lim["rdec"], lim["rvmax"])
    if offset_m:
        turn_s += 2 * move_floor_s(abs(offset_m), lim["accel"], lim["decel"], lim["vmax"])
    for w in words:
        if w in ("turn-left", "turn-right"):
            close_run()
            turns += turn_s
            n_turns += 1
            continue
        if w == "acquire":
            close_run()
        else:
            d = 1 if w in ("forward", "move-forward") else -1
            if run and d != run_dir:
                close_run()
            run, run_dir = run + 1, d
        if w in ("forward", "backward", "acquire"):
            close_run()
            acq += settle_s + trigger_s
            n_acq += 1
    close_run()
    return {"acquisitions": n_acq, "turns": n_turns, "settle_trigger_s": acq, "runs_s": runs,
            "turns_s": turns, "total_s": acq + runs + turns, "turn_manoeuvre_s": turn_s}


def lane_intervals(samples):
    """Seconds between consecutive samples ``[(t, (x, y, heading))]``: along a lane (same
    heading) and across a U-turn."""
    lane, turn = [], []
    for (t0, (_, _, h0)), (t1, (_, _, h1)) in zip(samples, samples[1:]):
        (lane if h0 == h1 else turn).append(t1 - t0)
    return lane, turn
