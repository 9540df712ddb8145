"""Rendered room frames (sim.camera.room_render) through cv2.aruco and the board
pipeline (host.localizer.room_detect): which board, the pose in the room frame, robots
seen and identified, occlusion by other robots, unknown tag ids rejected."""
from __future__ import annotations

import math

import numpy as np

from host.localizer.fusion import relative, wrap
from host.localizer.landmark_map import map_from_dict
from host.localizer.room_detect import detect_tags, observe_frame
from sim.camera.room_render import render_room
from sim.camera.team_world import FORWARD_INTRINSICS as INTR, FORWARD_RIG as CAM, room_map

MAP = room_map()
POSE = np.array([8.6, 5.0, 0.0])            # 3.4 m in front of board 1 (wall x = 12)


def _render(others, pose=POSE, seed=1):
    return render_room(MAP, INTR, CAM, pose, others, blur_sigma=0.7, noise_sigma=2.0, rng=seed)


def test_board_identified_and_pose_in_room_frame_with_a_robot_in_view():
    others = {3: np.array([10.7, 4.45, 3.0])}
    obs = observe_frame(_render(others), MAP, INTR, CAM)
    assert [f.board_id for f in obs.fixes] == [1] and obs.rejected == []
    f = obs.fixes[0]
    e = f.pose - POSE
    assert np.hypot(e[0], e[1]) < 0.01 and abs(wrap(e[2])) < math.radians(0.3), e
    assert f.n_landmarks == 36
    assert [(s.target_id, s.side) for s in obs.sightings] == [(3, 0)]
    s = obs.sightings[0]
    d = s.rel - relative(POSE, others[3])
    d[2] = wrap(d[2])
    assert np.hypot(d[0], d[1]) < 0.02 and abs(d[2]) < math.radians(3), d
    assert np.all(np.abs(d) < 4 * np.sqrt(np.diag(s.cov)) + 1e-3)


def test_other_robots_hide_the_board():
    clear = observe_frame(_render({}), MAP, INTR, CAM).fixes[0].n_landmarks
    part = observe_frame(_render({4: np.array([10.9, 4.55, 1.57])}), MAP, INTR, CAM)
    assert part.fixes and part.fixes[0].n_landmarks < clear         # some markers hidden
    # the tag in the board's lower corner (0.14 m above the floor), a robot in front of it:
    # the board cannot be identified, so it gives no fix
    low = map_from_dict({"tag_xy_mm": [360.0, -360.0], "board": [
        {"id": 1, "xyz_m": [12.0, 5.0, 0.5], "facing": "wall", "yaw_deg": 180.0}]})
    seen = render_room(low, INTR, CAM, POSE, {}, noise_sigma=2.0, rng=4)
    assert [f.board_id for f in observe_frame(seen, low, INTR, CAM).fixes] == [1]
    hidden = render_room(low, INTR, CAM, POSE, {4: np.array([11.2, 4.62, 1.57])},
                         noise_sigma=2.0, rng=4)
    assert 1 not in [t for t, _ in detect_tags(hidden, low.aruco_dict)]
    assert not observe_frame(hidden, low, INTR, CAM).fixes


def test_tag_of_a_board_not_in_the_map_is_rejected():
    other = map_from_dict({"board": [{"id": 7, "xyz_m": [12.0, 5.0, 0.55], "facing": "wall",
                                      "yaw_deg": 180.0}]})
    img = render_room(other, INTR, CAM, POSE, {}, noise_sigma=2.0, rng=3)
    obs = observe_frame(img, MAP, INTR, CAM)
    assert not obs.fixes and [t for t, _ in obs.rejected] == [7]
    assert "neither a board of the map nor a robot tag" in obs.rejected[0][1]


def test_shipped_room_map_is_the_evaluation_room_and_renders(tmp_path):
    from pathlib import Path

    import cv2

    from host.localizer.landmark_map import load_map
    from sim.camera import room_render
    path = Path(room_render.__file__).parent / "maps" / "room_12x10.toml"
    assert load_map(path) == MAP
    out = tmp_path / "f.png"
    assert room_render.main(["--map", str(path), "--pose", "8.6,5.0,0", "--robot",
                             "3:10.7,4.45,3.0", "--out", str(out)]) == 0
    obs = observe_frame(cv2.imread(str(out), cv2.IMREAD_GRAYSCALE), MAP, INTR, CAM)
    assert [f.board_id for f in obs.fixes] == [1] and [s.target_id for s in obs.sightings] == [3]
    assert room_render.main(["--map", str(path), "--pose", "8.6,nan,0", "--out", str(out)]) == 2
