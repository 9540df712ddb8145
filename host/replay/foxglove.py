"""Foxglove's well-known message schemas (JSON encoding) for what the replay tools show:
``foxglove.PoseInFrame``, ``foxglove.FrameTransform``, ``foxglove.CompressedImage`` and
``foxglove.SceneUpdate`` (entities of cylinders, arrows, lines and texts).

The JSON Schemas are written here from Foxglove's published field lists (the
``foxglove-sdk`` schema definitions: field names, types and the required fields), for
the subset of fields these messages use; every message builder below fills every
required field, and the tests validate each exported message against its schema.
Time is ``{"sec", "nsec"}``; lengths are metres; orientations are quaternions.
"""
from __future__ import annotations

import math

# ---------------------------------------------------------------------- schemas
_NUM = {"type": "number"}


def _obj(title, props, required=None):
    return {"title": title, "type": "object", "properties": props,
            "required": list(props) if required is None else required}


TIME = _obj("time", {"sec": {"type": "integer", "minimum": 0},
                     "nsec": {"type": "integer", "minimum": 0, "maximum": 999_999_999}})
DURATION = _obj("duration", {"sec": {"type": "integer"},
                             "nsec": {"type": "integer", "minimum": 0, "maximum": 999_999_999}})
VECTOR3 = _obj("foxglove.Vector3", {"x": _NUM, "y": _NUM, "z": _NUM})
POINT3 = _obj("foxglove.Point3", {"x": _NUM, "y": _NUM, "z": _NUM})
QUATERNION = _obj("foxglove.Quaternion", {"x": _NUM, "y": _NUM, "z": _NUM, "w": _NUM})
POSE = _obj("foxglove.Pose", {"position": VECTOR3, "orientation": QUATERNION})
COLOR = _obj("foxglove.Color", {k: {"type": "number", "minimum": 0, "maximum": 1}
                                for k in "rgba"})
KEY_VALUE = _obj("foxglove.KeyValuePair", {"key": {"type": "string"}, "value": {"type": "string"}})


def _array(item):
    return {"type": "array", "items": item}


ARROW = _obj("foxglove.ArrowPrimitive", {"pose": POSE, "shaft_length": _NUM,
                                         "shaft_diameter": _NUM, "head_length": _NUM,
                                         "head_diameter": _NUM, "color": COLOR})
CYLINDER = _obj("foxglove.CylinderPrimitive", {"pose": POSE, "size": VECTOR3,
                                               "bottom_scale": _NUM, "top_scale": _NUM,
                                               "color": COLOR})
LINE = _obj("foxglove.LinePrimitive", {
    "type": {"type": "integer", "enum": [0, 1, 2]},      # LINE_STRIP, LINE_LOOP, LINE_LIST
    "pose": POSE, "thickness": _NUM, "scale_invariant": {"type": "boolean"},
    "points": _array(POINT3), "color": COLOR, "colors": _array(COLOR),
    "indices": _array({"type": "integer", "minimum": 0})})
TEXT = _obj("foxglove.TextPrimitive", {"pose": POSE, "billboard": {"type": "boolean"},
                                       "font_size": _NUM, "scale_invariant": {"type": "boolean"},
                                       "color": COLOR, "text": {"type": "string"}})
_PRIMITIVE_LISTS = ("arrows", "cubes", "spheres", "cylinders", "lines", "triangles", "texts",
                    "models")
ENTITY = _obj("foxglove.SceneEntity", {
    "timestamp": TIME, "frame_id": {"type": "string"}, "id": {"type": "string"},
    "lifetime": DURATION, "frame_locked": {"type": "boolean"}, "metadata": _array(KEY_VALUE),
    "arrows": _array(ARROW), "cubes": _array({"type": "object"}),
    "spheres": _array({"type": "object"}), "cylinders": _array(CYLINDER),
    "lines": _array(LINE), "triangles": _array({"type": "object"}), "texts": _array(TEXT),
    "models": _array({"type": "object"})})
DELETION = _obj("foxglove.SceneEntityDeletion", {
    "timestamp": TIME, "type": {"type": "integer", "enum": [0, 1]}, "id": {"type": "string"}})

SCHEMAS = {
    "foxglove.PoseInFrame": _obj("foxglove.PoseInFrame", {
        "timestamp": TIME, "frame_id": {"type": "string"}, "pose": POSE}),
    "foxglove.FrameTransform": _obj("foxglove.FrameTransform", {
        "timestamp": TIME, "parent_frame_id": {"type": "string"},
        "child_frame_id": {"type": "string"}, "translation": VECTOR3, "rotation": QUATERNION}),
    "foxglove.CompressedImage": _obj("foxglove.CompressedImage", {
        "timestamp": TIME, "frame_id": {"type": "string"},
        "data": {"type": "string", "contentEncoding": "base64"},
        "format": {"type": "string"}}),
    "foxglove.SceneUpdate": _obj("foxglove.SceneUpdate", {
        "deletions": _array(DELETION), "entities": _array(ENTITY)}),
}


def schema(name: str) -> dict:
    return {"$schema": "https://json-schema.org/draft/2020-12/schema", **SCHEMAS[name]}


# ---------------------------------------------------------------------- builders
def stamp(utime_us: int) -> dict:
    utime_us = max(int(utime_us), 0)
    return {"sec": utime_us // 1_000_000, "nsec": (utime_us % 1_000_000) * 1000}


def yaw_quaternion(theta: float) -> dict:
    return {"x": 0.0, "y": 0.0, "z": math.sin(theta / 2.0), "w": math.cos(theta / 2.0)}


def matrix_quaternion(R) -> dict:
    """Unit quaternion of a 3x3 rotation matrix (rows)."""
    (a, b, c), (d, e, f), (g, h, i) = R
    tr = a + e + i
    if tr > 0:
        s = 2.0 * math.sqrt(tr + 1.0)
        q = ((h - f) / s, (c - g) / s, (d - b) / s, 0.25 * s)
    elif a > e and a > i:
        s = 2.0 * math.sqrt(1.0 + a - e - i)
        q = (0.25 * s, (b + d) / s, (c + g) / s, (h - f) / s)
    elif e > i:
        s = 2.0 * math.sqrt(1.0 + e - a - i)
        q = ((b + d) / s, 0.25 * s, (f + h) / s, (c - g) / s)
    else:
        s = 2.0 * math.sqrt(1.0 + i - a - e)
        q = ((c + g) / s, (f + h) / s, 0.25 * s, (d - b) / s)
    return dict(zip("xyzw", q))


def pose(x, y, z=0.0, q=None) -> dict:
    return {"position": {"x": float(x), "y": float(y), "z": float(z)},
            "orientation": q or {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}}


def pose_in_frame(utime_us, frame, x, y, theta) -> dict:
    return {"timestamp": stamp(utime_us), "frame_id": frame,
            "pose": pose(x, y, 0.0, yaw_quaternion(theta))}


def frame_transform(utime_us, parent, child, x, y, theta) -> dict:
    return {"timestamp": stamp(utime_us), "parent_frame_id": parent, "child_frame_id": child,
            "translation": {"x": float(x), "y": float(y), "z": 0.0},
            "rotation": yaw_quaternion(theta)}


def color(r, g, b, a=1.0) -> dict:
    return {"r": float(r), "g": float(g), "b": float(b), "a": float(a)}


def entity(utime_us, frame, ident, **prims) -> dict:
    e = {"timestamp": stamp(utime_us), "frame_id": frame, "id": ident,
         "lifetime": {"sec": 0, "nsec": 0}, "frame_locked": False, "metadata": []}
    for k in _PRIMITIVE_LISTS:
        e[k] = list(prims.get(k, []))
    return e


def disc(x, y, radius, c, height=0.05) -> dict:
    return {"pose": pose(x, y, height / 2.0), "size": {"x": 2 * radius, "y": 2 * radius,
                                                        "z": height},
            "bottom_scale": 1.0, "top_scale": 1.0, "color": c}


def arrow(x, y, theta, length, c, z=0.06) -> dict:
    return {"pose": pose(x, y, z, yaw_quaternion(theta)), "shaft_length": 0.7 * length,
            "shaft_diameter": 0.03, "head_length": 0.3 * length, "head_diameter": 0.08,
            "color": c}


def line_list(points, c, thickness=0.02) -> dict:
    return {"type": 2, "pose": pose(0, 0), "thickness": thickness, "scale_invariant": False,
            "points": [{"x": float(px), "y": float(py), "z": 0.02} for px, py in points],
            "color": c, "colors": [], "indices": []}


def text(x, y, z, s, c, size=0.15) -> dict:
    return {"pose": pose(x, y, z), "billboard": True, "font_size": size,
            "scale_invariant": False, "color": c, "text": s}
