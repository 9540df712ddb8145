"""The shared LCM -> Foxglove converter on the scanner's tiles: the mean counts only the
sensors the masks mark valid (and finite), a tile with none is grey, a tile sampled again
keeps one square; every message decodes with foxglove-sdk's own schema."""
import math

import pytest

import fxproto
import lcmtypes
from host.replay import foxglove as fx


def _tile(row, col, temps, lo=-1, mid=-1, hi=0xFF):
    m = lcmtypes.tile_sample_t()
    m.utime, m.robot_id, m.tile_row, m.tile_col = 1_000_000, 4, row, col
    m.x_m, m.y_m, m.heading_rad = (col + 0.5) * 0.6096, (row + 0.5) * 0.6096, math.pi / 2
    m.temperature_c = temps
    m.valid_mask_lo, m.valid_mask_mid, m.valid_mask_hi = lo, mid, hi
    return m


def _decode(msg):
    sch = fx.schema(msg)
    return fxproto.decoder(sch.name, sch.data)(msg.encode())


def test_mean_of_valid_sensors_only():
    temps = [20.0] * 72
    temps[0] = 90.0                 # sensor 0 marked invalid below
    temps[40] = math.nan            # valid bit set, but not a number
    temps[70] = 80.0                # sensor 70 (hi word bit 6) marked invalid
    m = _tile(0, 0, temps, lo=-2, hi=0xFF & ~(1 << 6))
    assert fx.tile_mean_c(m) == pytest.approx(20.0)
    assert fx.tile_mean_c(_tile(0, 0, [30.0] * 72, lo=0, mid=0, hi=0)) is None


def test_tiles_scene_colours_and_cart():
    conv = fx.Converter(fx.Scene("truth"))
    conv.convert(_tile(0, 0, [40.0] * 72), 1_000_000, 4)                  # hot
    conv.convert(_tile(0, 1, [15.0] * 72, lo=0, mid=0, hi=0), 1_100_000, 4)   # no valid
    out = conv.convert(_tile(0, 0, [15.0] * 72), 1_200_000, 4)              # again, cold
    [(topic, msg, pub)] = out
    assert topic == "/R4/tiles" and pub == 1_000_000
    ents = {e["id"]: e for e in _decode(msg)["entities"]}
    cubes = ents["tiles4"]["cubes"]
    assert len(cubes) == 2                                  # tile (0, 0) once
    by_x = {round(c["pose"]["position"]["x"], 4): c["color"] for c in cubes}
    cold, grey = by_x[round(0.5 * 0.6096, 4)], by_x[round(1.5 * 0.6096, 4)]
    assert (cold["r"], cold["b"]) == (0.0, 1.0)
    assert cold["g"] == pytest.approx(0.2)
    assert (grey["r"], grey["g"], grey["b"]) == (0.5, 0.5, 0.5)
    assert [t["text"] for t in ents["tiles4"]["texts"]] == ["15.0 C"]
    cart = ents["cart4"]
    assert cart["cubes"][0]["pose"]["position"]["x"] == pytest.approx(0.5 * 0.6096)
    assert fx.temperature_color(40.0).encode() == fx.color(1.0, 0.2, 0.0, 0.9).encode()


def test_typed_topics_name_every_topic_the_converter_emits():
    """The live bridge creates these channels before a client connects: each topic a
    robot's messages turn into must be among them, with its message class."""
    m = lcmtypes
    gt = m.sim_ground_truth_t()
    gt.utime, gt.n, gt.robot_id = 1_000_000, 1, [4]
    gt.x_m, gt.y_m, gt.theta_rad, gt.v_mps, gt.omega_radps, gt.radius_m = \
        [1.0], [2.0], [0.5], [0.0], [0.0], [0.3]
    st = m.robot_state_t()
    st.utime, st.robot_id, st.x_m, st.y_m, st.theta_rad = 1_000_000, 4, 0.1, 0.2, 0.3
    st.pose_source = st.POSE_ENCODER
    fp = m.fused_pose_t()
    fp.utime, fp.robot_id, fp.x_m, fp.y_m, fp.theta_rad = 1_000_000, 4, 1.0, 2.0, 0.5
    cam = m.camera_frame_t()
    cam.utime, cam.robot_id, cam.format, cam.data, cam.nbytes = 1_000_000, 4, "jpeg", b"\xff", 1
    cp = m.camera_pose_t()
    cp.utime, cp.robot_id, cp.ok = 1_000_000, 4, True
    cp.position_m, cp.rotation = [1.0, 2.0, 0.5], [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]
    emitted = set()
    for source in ("truth", "fused", "odometry"):
        conv = fx.Converter(fx.Scene(source))
        for k, msg in enumerate([gt, st, fp, cam, cp, _tile(0, 0, [30.0] * 72)]):
            rid = None if msg is gt else 4
            emitted |= {(t, type(f)) for t, f, _ in conv.convert(msg, 1_000_000 + k, rid)}
    declared = set(fx.typed_topics([4]))
    assert {t for t, _ in emitted} == {"/scene", "/tf", "/R4/truth", "/R4/odometry", "/R4/fused",
                                       "/R4/camera", "/R4/camera_pose", "/R4/tiles"}
    assert emitted <= declared, emitted - declared
