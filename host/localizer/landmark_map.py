"""Landmark map of a room: several copies of the Fig. 3.2 board, each identified by the
ArUco tag printed in its corner, and the tags the robots carry on their four sides.

Room frame F: x, y on the floor, z up, metres (the frame of the robots' poses).  Each
board's own frame W is that of :mod:`host.localizer.board` (mm, board in Z = 0, +Z towards
the camera); ``facing`` places it:

* ``"ceiling"``: W +Z points down, board X at ``yaw_deg`` from room x (the single-board
  rig of :class:`host.localizer.fusion.Rig`);
* ``"wall"``: W +Z is horizontal at azimuth ``yaw_deg`` (the direction the board faces,
  into the room), W +Y is up.

The board's id is the id of its ArUco tag (``aruco_dict``), printed with side ``tag_mm``
centred at ``tag_xy_mm`` on the board's paper (outside the outer circle; the paper grows
by ``margin_mm`` around the circles to keep a white quiet zone round the tag).  Robot
``r`` carries tags ``robot_tag_base + 4 (r - 1) + side`` (side 0 front, 1 left, 2 back,
3 right), each centred on that face of its body box at ``tag_height_m``.

Map file (TOML or JSON, the same keys)::

    aruco_dict = "DICT_4X4_100"
    tag_mm = 120.0
    [[board]]
    id = 1
    xyz_m = [6.0, 0.0, 0.7]
    facing = "wall"
    yaw_deg = 90.0
    [robots]
    tag_mm = 200.0
    body_m = [0.5, 0.4, 0.6]      # length, width, height of the body box
    tag_height_m = 0.35
    robot_tag_base = 16

Every error names the file and the field (``map.toml:7: board[1].facing: expected
"wall" or "ceiling", got 'floor'``).
"""
from __future__ import annotations

import json
import math
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from mrobot_common import tomlfile
from host.localizer.board import THESIS_BOARD, Board
from host.localizer.fusion import Rig

__all__ = ["MapError", "BoardPlacement", "RobotMarkers", "LandmarkMap", "load_map",
           "map_from_dict", "ARUCO_DICTS"]

ARUCO_DICTS = ("DICT_4X4_50", "DICT_4X4_100", "DICT_4X4_250", "DICT_5X5_100", "DICT_6X6_250")
_DICT_SIZE = {"DICT_4X4_50": 50, "DICT_4X4_100": 100, "DICT_4X4_250": 250,
              "DICT_5X5_100": 100, "DICT_6X6_250": 250}
SIDES = ("front", "left", "back", "right")


class MapError(ValueError):
    """A malformed landmark map; the message names the file and the field."""


def _rz(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


@dataclass(frozen=True)
class BoardPlacement:
    id: int
    xyz_m: tuple
    facing: str = "wall"
    yaw_deg: float = 0.0

    @property
    def R_FW(self) -> np.ndarray:
        """Board axes (columns X, Y, Z of W) in the room frame."""
        a = math.radians(self.yaw_deg)
        if self.facing == "ceiling":
            return _rz(a) @ np.diag([1.0, -1.0, -1.0])
        z = np.array([math.cos(a), math.sin(a), 0.0])
        y = np.array([0.0, 0.0, 1.0])
        return np.stack([np.cross(y, z), y, z], axis=1)

    def to_room(self, pts_mm) -> np.ndarray:
        """Board-frame points [n, 3] mm -> room frame [n, 3] m."""
        return np.asarray(self.xyz_m, float) + (np.asarray(pts_mm, float) / 1000.0) @ self.R_FW.T

    def to_board(self, pts_m) -> np.ndarray:
        """Room-frame points [n, 3] m -> board frame [n, 3] mm."""
        return (np.asarray(pts_m, float) - np.asarray(self.xyz_m, float)) @ self.R_FW * 1000.0


@dataclass(frozen=True)
class RobotMarkers:
    tag_mm: float = 200.0
    body_m: tuple = (0.5, 0.4, 0.6)
    tag_height_m: float = 0.35
    robot_tag_base: int = 16

    def tag_id(self, robot_id: int, side: int) -> int:
        return self.robot_tag_base + 4 * (int(robot_id) - 1) + int(side)

    def owner(self, tag_id: int) -> tuple[int, int] | None:
        """(robot id, side) of a robot tag id, None for ids below the base."""
        k = int(tag_id) - self.robot_tag_base
        return None if k < 0 else (k // 4 + 1, k % 4)

    def face_frame(self, side: int):
        """(centre [3] m, outward normal [3], tag x axis [3]) of a face in the robot frame.
        The tag's x axis is horizontal, to the right as seen from outside."""
        L, W, _ = self.body_m
        a = side * math.pi / 2.0
        n = np.array([math.cos(a), math.sin(a), 0.0])
        half = L / 2.0 if side % 2 == 0 else W / 2.0
        centre = n * half + np.array([0.0, 0.0, self.tag_height_m])
        xaxis = np.array([-math.sin(a), math.cos(a), 0.0])      # up x n: right, seen from outside
        return centre, n, xaxis

    def tag_corners_robot(self, side: int) -> np.ndarray:
        """The tag's 4 corners [4, 3] m in the robot frame, in ArUco order (top-left,
        top-right, bottom-right, bottom-left as seen from outside)."""
        c, _, x = self.face_frame(side)
        up = np.array([0.0, 0.0, 1.0])
        h = self.tag_mm / 2000.0
        return np.array([c - h * x + h * up, c + h * x + h * up, c + h * x - h * up,
                         c - h * x - h * up])


@dataclass
class LandmarkMap:
    boards: dict = field(default_factory=dict)          # id -> BoardPlacement
    robots: RobotMarkers = field(default_factory=RobotMarkers)
    aruco_dict: str = "DICT_4X4_100"
    tag_mm: float = 120.0
    tag_xy_mm: tuple = (360.0, 360.0)
    margin_mm: float = 120.0
    board: Board = THESIS_BOARD

    def placement(self, board_id: int) -> BoardPlacement:
        try:
            return self.boards[int(board_id)]
        except KeyError:
            raise KeyError(f"board id {board_id} is not in the map") from None

    def rig(self, board_id: int, camera: Rig) -> Rig:
        """A :class:`Rig` with ``camera``'s mount and this board's placement."""
        return BoardRig(board_xyz_m=tuple(self.placement(board_id).xyz_m),
                        mount_xyz_m=camera.mount_xyz_m, mount_yaw_deg=camera.mount_yaw_deg,
                        mount_elevation_deg=camera.mount_elevation_deg,
                        placement=self.placement(board_id))

    def tag_corners_board(self) -> np.ndarray:
        """The board tag's corners [4, 3] mm in the board frame (ArUco order as seen from
        the camera side, +Z: top-left = (-X, +Y) ... ; the image of +Y is 'up')."""
        cx, cy = self.tag_xy_mm
        h = self.tag_mm / 2.0
        return np.array([[cx - h, cy + h, 0.0], [cx + h, cy + h, 0.0], [cx + h, cy - h, 0.0],
                         [cx - h, cy - h, 0.0]])

    def paper_half_mm(self) -> float:
        return max(self.board.radii_mm) + self.board.marker_radius_mm + self.margin_mm


@dataclass
class BoardRig(Rig):
    """The rig of one board of a map (ceiling or wall), for Rig.robot_pose / camera_pose."""
    placement: BoardPlacement | None = None

    @property
    def R_FW(self):
        return self.placement.R_FW


# ------------------------------------------------------------------ loading
def _num(v, where, lo=-math.inf, hi=math.inf):
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise MapError(f"{where}: expected a finite number, got {v!r}")
    if not lo <= v <= hi:
        raise MapError(f"{where}: {v} outside {lo}..{hi}")
    return float(v)


def _vec(v, n, where):
    if not isinstance(v, list) or len(v) != n:
        raise MapError(f"{where}: expected {n} numbers, got {v!r}")
    return tuple(_num(x, where) for x in v)


def _int(v, where, lo, hi):
    if isinstance(v, bool) or not isinstance(v, int) or not lo <= v <= hi:
        raise MapError(f"{where}: expected an integer {lo}..{hi}, got {v!r}")
    return v


def _check_keys(d, allowed, where):
    if not isinstance(d, dict):
        raise MapError(f"{where}: expected a table, got {type(d).__name__}")
    for k in d:
        if k not in allowed:
            raise MapError(f"{where}.{k}: unknown field (known: {', '.join(sorted(allowed))})"
                           if where else f"{k}: unknown field (known: {', '.join(sorted(allowed))})")


def _board(d, i, where_of, n_ids):
    w = where_of("board", i)
    _check_keys(d, {"id", "xyz_m", "facing", "yaw_deg"}, w)
    for k in ("id", "xyz_m"):
        if k not in d:
            raise MapError(f"{w}.{k}: missing")
    facing = d.get("facing", "wall")
    if facing not in ("wall", "ceiling"):
        raise MapError(f'{w}.facing: expected "wall" or "ceiling", got {facing!r}')
    return BoardPlacement(id=_int(d["id"], f"{w}.id", 0, n_ids - 1),
                          xyz_m=_vec(d["xyz_m"], 3, f"{w}.xyz_m"), facing=facing,
                          yaw_deg=_num(d.get("yaw_deg", 0.0), f"{w}.yaw_deg", -360, 360))


def _robots(d, where, n_ids):
    _check_keys(d, {"tag_mm", "body_m", "tag_height_m", "robot_tag_base"}, where)
    r = RobotMarkers()
    body = _vec(d["body_m"], 3, f"{where}.body_m") if "body_m" in d else r.body_m
    if min(body) <= 0:
        raise MapError(f"{where}.body_m: every size must be > 0, got {list(body)}")
    out = RobotMarkers(tag_mm=_num(d.get("tag_mm", r.tag_mm), f"{where}.tag_mm", 1.0, 2000.0),
                       body_m=body,
                       tag_height_m=_num(d.get("tag_height_m", r.tag_height_m),
                                         f"{where}.tag_height_m", 0.0, 10.0),
                       robot_tag_base=_int(d.get("robot_tag_base", r.robot_tag_base),
                                           f"{where}.robot_tag_base", 0, n_ids - 4))
    if out.tag_mm / 1000.0 > min(body[0], body[1]):
        raise MapError(f"{where}.tag_mm: a {out.tag_mm} mm tag does not fit a "
                       f"{min(body[:2])} m face")
    return out


def map_from_dict(d: dict) -> LandmarkMap:
    """Map from parsed TOML/JSON; errors start with the field (``board[1].id: ...``)."""
    where_of = lambda t, i: f"{t}[{i}]"
    _check_keys(d, {"aruco_dict", "tag_mm", "tag_xy_mm", "margin_mm", "board", "robots"}, "")
    name = d.get("aruco_dict", "DICT_4X4_100")
    if name not in ARUCO_DICTS:
        raise MapError(f"aruco_dict: unknown dictionary {name!r} (known: {', '.join(ARUCO_DICTS)})")
    n_ids = _DICT_SIZE[name]
    boards_in = d.get("board", [])
    if not isinstance(boards_in, list) or not boards_in:
        raise MapError("board: expected at least one [[board]] table")
    boards = {}
    for i, b in enumerate(boards_in):
        p = _board(b, i, where_of, n_ids)
        if p.id in boards:
            raise MapError(f"{where_of('board', i)}.id: board id {p.id} appears twice")
        boards[p.id] = p
    robots = _robots(d.get("robots", {}), "robots", n_ids)
    clash = [i for i in boards if i >= robots.robot_tag_base]
    if clash:
        raise MapError(f"robots.robot_tag_base: board id {clash[0]} is not below it "
                       f"({robots.robot_tag_base}); board and robot tags would clash")
    m = LandmarkMap(boards=boards, robots=robots, aruco_dict=name,
                    tag_mm=_num(d.get("tag_mm", 120.0), "tag_mm", 10.0, 400.0),
                    tag_xy_mm=_vec(d.get("tag_xy_mm", [360.0, 360.0]), 2, "tag_xy_mm"),
                    margin_mm=_num(d.get("margin_mm", 120.0), "margin_mm", 0.0, 1000.0))
    corners = m.tag_corners_board()
    half = m.paper_half_mm()
    if np.abs(corners[:, :2]).max() > half - 10.0:
        raise MapError(f"tag_xy_mm: the tag reaches beyond the board's paper (+-{half:.0f} mm)")
    if np.hypot(corners[:, 0], corners[:, 1]).min() < max(m.board.radii_mm) + m.board.marker_radius_mm + 20:
        raise MapError("tag_xy_mm: the tag overlaps the outer circle of markers")
    return m


_FIELD = re.compile(r"^([A-Za-z_]+)(?:\[(\d+)\])?(?:\.([A-Za-z_]+))?:")


def _toml_line(text, msg):
    """Line of the field an error message starts with (``board[1].id: ...``), or None."""
    m = _FIELD.match(msg)
    if not m:
        return None
    name, idx, key = m.group(1), m.group(2), m.group(3)
    if idx is None and key is None:                  # a top-level key
        return tomlfile.key_line(text, None, name)
    if idx is None:                                  # [robots] key
        return tomlfile.key_line(text, name, key) or tomlfile.key_line(text, name)
    i = int(idx)
    return (tomlfile.key_line(text, name, key, i) if key else None) or tomlfile.key_line(text, name, None, i)


def load_map(path) -> LandmarkMap:
    """Read a map file (``.toml`` or ``.json``); :class:`MapError` names file, line, field."""
    path = Path(path)
    if path.suffix.lower() == ".json":
        text = tomlfile.read_text(path, MapError, "landmark map")
        try:
            data = json.loads(text)
        except json.JSONDecodeError as e:
            raise MapError(f"{path}:{e.lineno}: landmark map: JSON syntax error: {e.msg}") from None
        if not isinstance(data, dict):
            raise MapError(f"{path}: landmark map: expected a JSON object")
        try:
            return map_from_dict(data)
        except MapError as e:
            raise MapError(f"{path}: {e}") from None
    text, data = tomlfile.load(path, MapError, "landmark map")
    try:
        return map_from_dict(data)
    except MapError as e:
        line = _toml_line(text, str(e))
        raise MapError(f"{path}:{line}: {e}" if line else f"{path}: {e}") from None
