"""Landmark map files: boards in the room frame, robot tags, errors that name the field."""
from __future__ import annotations

import json

import numpy as np
import pytest

from host.localizer.landmark_map import MapError, load_map, map_from_dict

GOOD = """\
aruco_dict = "DICT_4X4_100"
tag_mm = 120.0

[[board]]
id = 1
xyz_m = [6.0, 0.0, 0.7]
facing = "wall"
yaw_deg = 90.0

[[board]]
id = 2
xyz_m = [3.0, 4.0, 2.5]
facing = "ceiling"
yaw_deg = 30.0

[robots]
tag_mm = 200.0
body_m = [0.5, 0.4, 0.6]
tag_height_m = 0.35
robot_tag_base = 16
"""


def test_map_toml_and_json_agree(tmp_path):
    t = tmp_path / "room.toml"
    t.write_text(GOOD)
    m = load_map(t)
    assert sorted(m.boards) == [1, 2]
    j = tmp_path / "room.json"
    j.write_text(json.dumps({"board": [{"id": 1, "xyz_m": [6, 0, 0.7], "facing": "wall",
                                        "yaw_deg": 90}]}))
    assert load_map(j).boards[1] == m.boards[1]


def test_board_frames_are_rotations_facing_the_room(tmp_path):
    t = tmp_path / "room.toml"
    t.write_text(GOOD)
    m = load_map(t)
    wall, ceil = m.boards[1].R_FW, m.boards[2].R_FW
    for R in (wall, ceil):
        assert np.allclose(R @ R.T, np.eye(3)) and np.isclose(np.linalg.det(R), 1.0)
    assert np.allclose(wall[:, 2], [0, 1, 0], atol=1e-12)       # faces +y (yaw 90)
    assert np.allclose(ceil[:, 2], [0, 0, -1])                  # faces down
    p = m.boards[1].to_room([[0, 0, 1000.0]])[0]                 # 1 m in front of the board
    assert np.allclose(p, [6.0, 1.0, 0.7])
    assert np.allclose(m.boards[1].to_board([p])[0], [0, 0, 1000.0])


def test_robot_tags_ids_and_faces():
    m = map_from_dict({"board": [{"id": 0, "xyz_m": [0, 0, 1]}]})
    r = m.robots
    assert r.tag_id(1, 0) == 16 and r.tag_id(3, 2) == 26
    assert r.owner(26) == (3, 2) and r.owner(5) is None
    for side in range(4):
        c = r.tag_corners_robot(side)
        _, n, _ = r.face_frame(side)
        # corners in ArUco order seen from outside: (TR - TL) x (BL - TL) points into the face
        assert np.cross(c[1] - c[0], c[3] - c[0]) @ n < 0
        assert np.isclose(np.linalg.norm(c[1] - c[0]), 0.2)


@pytest.mark.parametrize("edit, words", [
    (('facing = "wall"', 'facing = "floor"'), ["room.toml:7", "board[0].facing", "'floor'"]),
    (("id = 2", "id = 1"), ["room.toml:11", "board[1].id", "appears twice"]),
    (("yaw_deg = 30.0", "yaw_deg = 30.0\ncolour = 3"), ["board[1].colour", "unknown field"]),
    (("xyz_m = [6.0, 0.0, 0.7]", "xyz_m = [6.0, 0.0]"), ["board[0].xyz_m", "3 numbers"]),
    (('aruco_dict = "DICT_4X4_100"', 'aruco_dict = "DICT_9X9"'), ["room.toml:1", "aruco_dict"]),
    (("robot_tag_base = 16", "robot_tag_base = 2"), ["board id 2", "robot_tag_base"]),
    (("tag_mm = 200.0", "tag_mm = 900.0"), ["robots.tag_mm", "does not fit"]),
    (("xyz_m = [6.0, 0.0, 0.7]", "xyz_m = [6.0, nan, 0.7]"), ["board[0].xyz_m", "finite"]),
])
def test_bad_map_names_file_line_and_field(tmp_path, edit, words):
    t = tmp_path / "room.toml"
    t.write_text(GOOD.replace(*edit, 1))
    with pytest.raises(MapError) as e:
        load_map(t)
    for w in words:
        assert w in str(e.value), str(e.value)


def test_bad_json_map_names_line(tmp_path):
    j = tmp_path / "room.json"
    j.write_text('{"board": [\n {"id": 1,, }]}')
    with pytest.raises(MapError, match=r"room.json:2: .*JSON syntax"):
        load_map(j)
    j.write_text(json.dumps({"board": []}))
    with pytest.raises(MapError, match="at least one"):
        load_map(j)


def test_ceiling_board_is_the_single_board_rig_and_round_trips():
    from host.localizer.fusion import Rig
    m = map_from_dict({"board": [{"id": 3, "xyz_m": [0.0, 0.0, 2.2], "facing": "ceiling"}]})
    up = Rig()                                     # the thesis rig: board above, camera at 45 deg
    rig = m.rig(3, up)
    assert np.allclose(rig.R_FW, up.R_FW)
    pose = np.array([1.4, 0.3, 2.0])
    for a, b in zip(rig.camera_pose(pose), up.camera_pose(pose)):
        assert np.allclose(a, b)
    # a forward camera (elevation 0) on a wall board: camera pose -> robot pose is exact
    wall = map_from_dict({"board": [{"id": 1, "xyz_m": [5.0, 2.0, 0.7], "yaw_deg": 180.0}]})
    fwd = wall.rig(1, Rig(mount_xyz_m=(0.15, 0.0, 0.7), mount_yaw_deg=0.0, mount_elevation_deg=0.0))
    R, C = fwd.camera_pose(pose)
    back, herr, tilt = fwd.robot_pose(R, C)
    assert np.allclose(back, pose) and abs(herr) < 1e-12 and tilt < 1e-6
    assert C[2] > 0                                 # the camera is on the board's front side
