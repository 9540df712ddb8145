"""Generic views of the LCM types, built from the generated classes' own field tables
(``__slots__``, ``__typenames__``, ``__dimensions__``), so a new type in ``lcmtypes/``
exports, converts to JSON and gets a JSON Schema with no code of its own.

- :func:`columns` / :func:`flattener`: one flat row per message for tables; fixed-size
  numeric arrays become one column per element (``covariance_0`` ...), variable-size arrays
  one list column, nested structs prefixed columns (``auth_sender_id``), ``utime`` becomes
  ``utime_us`` (the only field whose unit is a convention rather than part of its name).
- :func:`to_json` / :func:`json_schema`: JSON documents and their JSON Schema (non-finite
  floats become ``null``; byte arrays base64).
"""
from __future__ import annotations

import base64
import json
import math
from dataclasses import dataclass
from functools import lru_cache

PRIMITIVES = {"int8_t": "b", "int16_t": "h", "int32_t": "i", "int64_t": "q",
              "float": "f", "double": "d", "boolean": "?", "byte": "B"}
INT_RANGE = {"int8_t": 8, "int16_t": 16, "int32_t": 32, "int64_t": 64}
RENAME = {"utime": "utime_us"}


@dataclass(frozen=True)
class Field:
    name: str
    typename: str               # "double", "string", "mrobot.auth_t"
    dims: tuple                 # () scalar; ints (fixed) or field names (variable)

    @property
    def primitive(self) -> bool:
        return self.typename in PRIMITIVES

    @property
    def fixed(self) -> bool:
        return all(isinstance(d, int) for d in self.dims)


def _cls(typename: str):
    import lcmtypes
    return lcmtypes.by_name(typename.split(".")[-1])


def fields(cls) -> list[Field]:
    out = []
    for name, tn, dims in zip(cls.__slots__, cls.__typenames__, cls.__dimensions__):
        dd = tuple(int(d) if isinstance(d, int) or str(d).isdigit() else str(d)
                   for d in (dims or ()))
        out.append(Field(name, tn, dd))
    return out


# ---------------------------------------------------------------------- flat rows
@dataclass(frozen=True)
class Column:
    name: str
    kind: str           # "int", "float", "bool", "str", "bytes", "list", "json"
    typename: str


def _kind(typename: str) -> str:
    if typename in ("float", "double"):
        return "float"
    if typename == "boolean":
        return "bool"
    if typename == "string":
        return "str"
    if typename == "byte":
        return "bytes"
    if typename in PRIMITIVES:
        return "int"
    return "json"


def _flat_plan(cls, prefix=""):
    """[(column, getter expression over ``r``)]."""
    out = []
    for f in fields(cls):
        name = prefix + f.name if prefix else RENAME.get(f.name, f.name)
        acc = f"r.{f.name}"
        if not f.dims:
            if f.primitive or f.typename == "string":
                out.append((Column(name, _kind(f.typename), f.typename), acc))
            else:
                for col, expr in _flat_plan(_cls(f.typename), name + "_"):
                    out.append((col, expr.replace("r.", acc + ".", 1)))
        elif f.typename == "byte" and len(f.dims) == 1:
            out.append((Column(name, "bytes", f.typename), acc))
        elif f.primitive and f.fixed and len(f.dims) == 1 and f.dims[0] <= 128:
            for i in range(f.dims[0]):
                out.append((Column(f"{name}_{i}", _kind(f.typename), f.typename), f"{acc}[{i}]"))
        elif f.primitive and len(f.dims) == 1:
            out.append((Column(name, "list", f.typename), acc))
        else:
            out.append((Column(name, "json", f.typename), f"_json({acc})"))
    return out


@lru_cache(maxsize=None)
def columns(cls) -> tuple[Column, ...]:
    return tuple(c for c, _ in _flat_plan(cls))


@lru_cache(maxsize=None)
def flattener(cls):
    """``flat(msg) -> tuple`` in the order of :func:`columns` (``msg`` decoded by ``cls``)."""
    exprs = [e for _, e in _flat_plan(cls)]
    env = {"_json": lambda v: json.dumps(to_json(v))}
    src = "def flat(r):\n    return (" + ", ".join(exprs) + ",)\n"
    exec(src, env)      # noqa: S102 (generated from type tables)
    return env["flat"]


# ---------------------------------------------------------------------- JSON
def to_json(v):
    """JSON-safe value: messages to dicts, sequences to lists, bytes base64, NaN/inf to None."""
    slots = getattr(type(v), "__slots__", None)
    if slots is not None and hasattr(type(v), "__typenames__"):
        return {k: to_json(getattr(v, k)) for k in slots}
    if isinstance(v, float):
        return v if math.isfinite(v) else None
    if isinstance(v, (bytes, bytearray)):
        return base64.b64encode(v).decode("ascii")
    if isinstance(v, (tuple, list)):
        return [to_json(x) for x in v]
    return v


def _scalar_schema(typename: str) -> dict:
    if typename in ("float", "double"):
        return {"type": ["number", "null"]}
    if typename == "boolean":
        return {"type": "boolean"}
    if typename == "string":
        return {"type": "string"}
    if typename == "byte":
        return {"type": "integer", "minimum": 0, "maximum": 255}
    if typename in INT_RANGE:
        b = INT_RANGE[typename]
        return {"type": "integer", "minimum": -(1 << (b - 1)), "maximum": (1 << (b - 1)) - 1}
    return json_schema(_cls(typename), top=False)


def json_schema(cls, top: bool = True) -> dict:
    """JSON Schema (draft 2020-12) of :func:`to_json` of a message of ``cls``."""
    props = {}
    for f in fields(cls):
        if f.typename == "byte" and len(f.dims) == 1:
            s = {"type": "string", "contentEncoding": "base64"}
        else:
            s = _scalar_schema(f.typename)
            for d in reversed(f.dims):
                s = {"type": "array", "items": s}
                if isinstance(d, int):
                    s.update(minItems=d, maxItems=d)
        props[f.name] = s
    out = {"type": "object", "title": f"mrobot.{cls.__name__}", "properties": props,
           "required": list(cls.__slots__)}
    if top:
        out["$schema"] = "https://json-schema.org/draft/2020-12/schema"
        doc = (cls.__doc__ or "").strip()
        if doc:
            out["description"] = doc
    return out
