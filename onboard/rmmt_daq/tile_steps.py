"""Where commands take the cart on the tile grid: poses ``(tile_x, tile_y, heading_deg)``,
headings one of 0/90/180/270 (pure arithmetic, no state)."""
from __future__ import annotations

import lcmtypes
from onboard.rmmt_daq import commands as cm
from onboard.rmmt_daq.floor import DIRS

C = lcmtypes.rmmt_cmd_t


def step_target(c: int, pose) -> tuple[int, int]:
    """The tile a tile move ``c`` (forward or backward along the heading) ends on."""
    x, y, h = pose
    dx, dy = DIRS[h]
    k = 1 if c in cm.FORWARDS else -1
    return x + k * dx, y + k * dy


def target_pose(c: int, pose) -> tuple[int, int, int]:
    """The pose after command ``c`` from ``pose`` (nudges and the rest keep it)."""
    x, y, h = pose
    if c in cm.TILE_MOVES:
        x, y = step_target(c, pose)
    elif c == C.CMD_TURN_LEFT:
        h = (h + 90) % 360
    elif c == C.CMD_TURN_RIGHT:
        h = (h - 90) % 360
    return (x, y, h)


def pose_after(pose, msgs) -> tuple[int, int, int]:
    """The pose after the commands ``msgs`` have run from ``pose``, in that order."""
    for m in msgs:
        pose = target_pose(m.command, pose)
    return tuple(pose)
