"""Round trip of the recorded demo run: every message decoded and exported; Parquet read
back with pyarrow equals the CSV; the MCAP file read back with the mcap reader has every
message, every JSON message validates against its JSON Schema, and every Foxglove message
carries foxglove-sdk's own schema and decodes with it (Google's protobuf)."""
import base64
import csv
import json
from collections import Counter

import cv2
import jsonschema
import numpy as np
import pyarrow.parquet as pq
import pytest
from mcap.reader import make_reader

import fxproto

from host.replay import export, logread, mcapx, schema
from mrobot_common import channels


@pytest.fixture(scope="module")
def counts(demo_log_path):
    c = Counter()
    for ev in logread.events(demo_log_path):
        if ev.msg is not None:
            c[ev.channel] += 1
    return c


@pytest.fixture(scope="module")
def demo_log_path():
    from host.replay import specs
    return specs.INPUT_LOG


@pytest.fixture(scope="module")
def tables(tmp_path_factory, demo_log_path):
    out = tmp_path_factory.mktemp("tables")
    a = export.export_tables(demo_log_path, out / "csv", "csv", progress=False)
    b = export.export_tables(demo_log_path, out / "pq", "parquet", progress=False)
    return out, a, b


def _csv_cell(text, field):
    t = field.type
    import pyarrow as pa
    if pa.types.is_boolean(t):
        assert text in ("true", "false")
        return text == "true"
    if pa.types.is_floating(t):
        return float(text)
    if pa.types.is_integer(t):
        return int(text)
    if pa.types.is_binary(t):
        return bytes.fromhex(text)
    if pa.types.is_list(t):
        return json.loads(text)
    return text


def _key(v):
    """Equality that holds NaN equal to NaN (odometry is NaN before calibration)."""
    if isinstance(v, float) and v != v:
        return "nan"
    if isinstance(v, list):
        return [_key(x) for x in v]
    return v


def test_every_message_is_exported(tables, counts):
    _, a, b = tables
    assert a["rows"] == dict(counts) == b["rows"]
    assert a["undecodable"] == 0 and a["unknown_channel_events"] > 0    # LCM_SELF_TEST
    assert len(counts) >= 20 and "R0_CAMERA_FRAME" in counts


def test_parquet_equals_csv(tables, counts):
    out, _, _ = tables
    for ch in counts:
        t = pq.read_table(out / "pq" / f"{ch}.parquet")
        with open(out / "csv" / f"{ch}.csv", newline="") as f:
            rows = list(csv.reader(f))
        assert rows[0] == t.schema.names
        assert len(rows) - 1 == t.num_rows == counts[ch]
        cols = t.to_pydict()
        for k, field in enumerate(t.schema):
            got = [_csv_cell(r[k], field) for r in rows[1:]]
            want = cols[field.name]
            if field.type.id == 11:                       # float32: CSV has float32's digits
                want = [float(np.float32(v)) for v in want]
                got = [float(np.float32(v)) for v in got]
            assert [_key(v) for v in got] == [_key(v) for v in want], (ch, field.name)


def test_columns_carry_units_and_types(tables):
    out, _, _ = tables
    t = pq.read_table(out / "pq" / "R1_STATE.parquet")
    names = t.schema.names
    assert names[:5] == ["log_time_s", "log_utime_us", "utime_us", "seq", "robot_id"]
    for n in ("x_m", "theta_rad", "v_mps", "omega_radps", "battery_v", "sonar_range_m"):
        assert n in names
    assert str(t.schema.field("robot_id").type) == "int32"
    typ = t.schema.field("sonar_range_m").type
    assert typ.id == 25 and str(typ.value_type) == "float"           # list of float32
    cam = pq.read_table(out / "pq" / "R0_CAMERA_POSE.parquet").schema.names
    assert [f"covariance_{i}" for i in range(36)] == [n for n in cam if n.startswith("covariance")]
    cmd = pq.read_table(out / "pq" / "R0_MOTION_CMD.parquet")
    assert cmd.column("auth_sender_id")[0].as_py() == "planner@base"


def test_parquet_values_match_the_decoded_messages(tables, demo_log_path):
    out, _, _ = tables
    t = pq.read_table(out / "pq" / "R2_STATE.parquet").to_pylist()
    msgs = [e for e in logread.events(demo_log_path) if e.channel == "R2_STATE"]
    assert len(t) == len(msgs)
    for row, ev in zip(t, msgs):
        assert row["utime_us"] == ev.msg.utime and _key(row["x_m"]) == _key(ev.msg.x_m)
        assert row["log_utime_us"] == ev.utime
        assert row["sonar_id"] == list(ev.msg.sonar_id)


def test_window_and_channel_selection(tmp_path, demo_log_path):
    res = export.export_tables(demo_log_path, tmp_path, "parquet", channel_regex="_STATE$",
                               start_s=3.0, end_s=5.0, progress=False)
    assert set(res["rows"]) == {"R0_STATE", "R1_STATE", "R2_STATE"}
    for ch, n in res["rows"].items():
        t = pq.read_table(tmp_path / f"{ch}.parquet").column("log_time_s").to_pylist()
        assert len(t) == n and 18 <= n <= 22                # 10 Hz for 2 s
        assert 3.0 <= min(t) and max(t) < 5.0


@pytest.fixture(scope="module")
def mcap_file(tmp_path_factory, demo_log_path):
    out = tmp_path_factory.mktemp("mcap")
    res = mcapx.export_mcap(demo_log_path, out, progress=False)
    return out / "demo3.mcap", res


def test_mcap_has_every_message_and_valid_schemas(mcap_file, counts, demo_log_path):
    path, res = mcap_file
    topics = Counter()
    validators = {}
    with open(path, "rb") as f:
        reader = make_reader(f)
        for sch, ch, msg in reader.iter_messages():
            topics[ch.topic] += 1
            if sch.id not in validators:
                validators[sch.id] = (sch.name, _validator(sch, ch))
            name, check = validators[sch.id]
            check(ch.topic, msg.data)
        summary = reader.get_summary()
    for ch, n in counts.items():
        assert topics[ch] == n, ch
    names = {n for n, _ in validators.values()}
    assert {"foxglove.PoseInFrame", "foxglove.SceneUpdate", "foxglove.CompressedImage",
            "foxglove.FrameTransform", "mrobot.robot_state_t", "mrobot.camera_frame_t"} <= names
    assert topics["/scene"] == counts["SIM_GROUND_TRUTH"] and res["scene_source"] == "truth"
    from mrobot_common.robot_pose import robot_pose
    posed = Counter(e.channel for e in logread.events(demo_log_path, only={"STATE"})
                    if robot_pose(e.msg) is not None)   # none until the link is up
    for r in (0, 1, 2):
        assert topics[f"/R{r}/truth"] == counts["SIM_GROUND_TRUTH"]
        assert topics[f"/R{r}/odometry"] == posed[f"R{r}_STATE"] > 0.9 * counts[f"R{r}_STATE"]
    assert topics["/R0/fused"] == counts["R0_FUSED_POSE"]
    solved = Counter(e.channel for e in logread.events(demo_log_path, only={"CAMERA_POSE"})
                     if e.msg.ok)
    assert topics["/R0/camera"] == counts["R0_CAMERA_FRAME"]
    assert topics["/R0/camera_pose"] == solved["R0_CAMERA_POSE"] > 0
    assert topics["/tf"] == 3 + sum(solved.values())        # odometry origins + camera poses
    assert summary.statistics.message_count == sum(topics.values())


def _validator(sch, ch):
    if sch.name.startswith("foxglove."):
        assert sch.encoding == "protobuf" and ch.message_encoding == "protobuf"
        assert sch.data == fxproto.official_schema(sch.name)     # the package's, unchanged
        decode = fxproto.decoder(sch.name, sch.data)
        return lambda topic, data: decode(data)
    assert sch.encoding == "jsonschema" and ch.message_encoding == "json"
    doc = json.loads(sch.data)
    jsonschema.Draft202012Validator.check_schema(doc)
    v = jsonschema.Draft202012Validator(doc)

    def check(topic, data):
        errors = list(v.iter_errors(json.loads(data)))
        assert not errors, (topic, sch.name, errors[0].message)
    return check


def _messages(path, topic):
    with open(path, "rb") as f:
        for sch, ch, msg in make_reader(f).iter_messages(topics=[topic]):
            if ch.message_encoding == "protobuf":
                yield msg, fxproto.decoder(sch.name, sch.data)(msg.data)
            else:
                yield msg, json.loads(msg.data)


def test_mcap_scene_and_images(mcap_file, demo_log_path):
    path, _ = mcap_file
    last = None
    for msg, scene in _messages(path, "/scene"):
        last = scene
    ents = {e["id"]: e for e in last["entities"]}
    assert set(ents) == {"robot0", "robot1", "robot2", "neighbourhood"}
    r1 = ents["robot1"]
    assert r1["cylinders"][0]["size"]["x"] == pytest.approx(0.2)    # AmigoBot, r = 0.1 m
    assert "depth" in r1["texts"][0]["text"] and len(r1["arrows"]) == 1
    assert len(ents["neighbourhood"]["lines"][0]["points"]) >= 4    # at least two edges
    gt = [e.msg for e in logread.events(demo_log_path, only={"SIM_GROUND_TRUTH"})][-1]
    k = list(gt.robot_id).index(1)
    assert r1["cylinders"][0]["pose"]["position"]["x"] == pytest.approx(gt.x_m[k])
    q = r1["arrows"][0]["pose"]["orientation"]
    assert 2 * np.arctan2(q["z"], q["w"]) == pytest.approx(
        np.arctan2(np.sin(gt.theta_rad[k]), np.cos(gt.theta_rad[k])), abs=1e-9)
    msg, img = next(_messages(path, "/R0/camera"))
    pic = cv2.imdecode(np.frombuffer(base64.b64decode(img["data"]), np.uint8),
                       cv2.IMREAD_GRAYSCALE)
    assert img["format"] == "jpeg" and pic.shape == (480, 640)
    assert msg.log_time % 1000 == 0 and msg.publish_time > 0


def test_mcap_raw_messages_round_trip(mcap_file, demo_log_path):
    path, _ = mcap_file
    want = [schema.to_json(e.msg) for e in logread.events(demo_log_path, only={"MOTION_CMD"})
            if e.channel == "R2_MOTION_CMD"]
    got = [m for _, m in _messages(path, "R2_MOTION_CMD")]
    assert got == want and got[0]["auth"]["mac"] == base64.b64encode(bytes(32)).decode()


def test_json_schema_of_every_registry_type_validates_its_messages():
    for ch in channels.all_channels():
        cls = ch.type
        doc = schema.json_schema(cls)
        jsonschema.Draft202012Validator.check_schema(doc)
        v = jsonschema.Draft202012Validator(doc)
        m = cls()
        for f in schema.fields(cls):            # fixed-size arrays at their size
            if f.dims and all(isinstance(d, int) for d in f.dims) and f.typename != "byte":
                setattr(m, f.name, [0] * f.dims[0])
        v.validate(schema.to_json(cls.decode(m.encode())))
        assert len(schema.columns(cls)) == len(schema.flattener(cls)(cls.decode(m.encode())))


def test_cli_export_formats(tmp_path, demo_log_path, py_env, counts):
    import subprocess
    import sys
    n_gt = counts["SIM_GROUND_TRUTH"]
    for fmt in ("csv", "parquet", "mcap"):
        res = subprocess.run([sys.executable, "-m", "host.replay", "export", str(demo_log_path),
                              "--out", str(tmp_path / fmt), "--format", fmt, "--channels",
                              "GROUND", "--quiet"], capture_output=True, text=True, env=py_env)
        assert res.returncode == 0, res.stderr
        assert f"exported {n_gt} messages of 1 channel(s)" in res.stdout or fmt == "mcap"
    assert (tmp_path / "csv" / "SIM_GROUND_TRUTH.csv").exists()
    res = subprocess.run([sys.executable, "-m", "host.replay", "export", str(demo_log_path),
                          "--out", str(tmp_path / "x"), "--start", "5", "--end", "2"],
                         capture_output=True, text=True, env=py_env)
    assert res.returncode == 2 and "--end 2 must be after --start 5" in res.stderr
    res = subprocess.run([sys.executable, "-m", "host.replay", "export", str(demo_log_path),
                          "--out", str(tmp_path / "x"), "--channels", "(("],
                         capture_output=True, text=True, env=py_env)
    assert res.returncode == 2 and "not a regular expression" in res.stderr
