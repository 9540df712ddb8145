"""Every message a page sends, checked before it has any effect.

:func:`decode` parses one WebSocket text frame (JSON; ``NaN``/``Infinity`` literals and
numbers that overflow to infinity are refused) and :func:`check` checks it against
:data:`SCHEMA`: a known ``type``, no field the type does not have, and each field's
type, range or known name (robot ids are integers in the registry's range -- never a
boolean or a float --, resources and scanner command words are known names, scan names
short printable text). A refusal is a :class:`Refused` with the reason counted under
(``reason``) and the words shown to the page (``text``).
"""
from __future__ import annotations

import json
import re

from mrobot_common import channels

MAX_NAME = 64
RESOURCE_RE = re.compile(r"team|scanner:R[0-9]{1,4}")


class Refused(Exception):
    def __init__(self, reason: str, text: str):
        super().__init__(text)
        self.reason = reason
        self.text = text


def _robot(v):
    if type(v) is not int:
        raise Refused("bad field", f"robot must be an integer robot id, got {v!r}")
    if not 0 <= v <= channels.MAX_ROBOT_ID:
        raise Refused("bad field", f"robot {v} is outside 0..{channels.MAX_ROBOT_ID}")
    return v


def _name(v):
    if not isinstance(v, str) or len(v) > MAX_NAME or not v.isprintable():
        raise Refused("bad field",
                      f"a name must be printable text of at most {MAX_NAME} characters")
    return v


def _resource(v):
    if not isinstance(v, str) or not RESOURCE_RE.fullmatch(v):
        raise Refused("bad field", f"unknown resource {v!r} (team or scanner:R<id>)")
    return v


def _client(v):
    if not isinstance(v, str) or not re.fullmatch(r"c[0-9]{1,9}", v):
        raise Refused("bad field", f"must be a page's client id (c<n>), got {v!r}")
    return v


def _one_of(*names):
    def chk(v):
        if v not in names:
            raise Refused("bad field", f"must be one of {', '.join(names)}, got {v!r}")
        return v
    return chk


def _word(v):
    from .scanner import PAGE_WORDS
    if not isinstance(v, str) or v not in PAGE_WORDS:
        raise Refused("unknown command", f"unknown scanner command {v!r}")
    return v


#: type -> {field: (checker, required)}
SCHEMA = {
    "hb": {},
    "take": {"resource": (_resource, True)},
    "release": {"resource": (_resource, True)},
    "handover": {"resource": (_resource, True), "to": (_client, True)},
    "stop_all": {},
    "resume_all": {},
    "rmmt": {"robot": (_robot, True), "cmd": (_word, True), "argument": (_name, False)},
    "autoscan": {"robot": (_robot, True), "action": (_one_of("start", "stop"), True),
                 "name": (_name, False)},
}


def _no_constant(name):
    raise Refused("malformed", f"malformed message: {name} is not a number")


def _float(text):
    v = float(text)
    if v in (float("inf"), float("-inf")):
        raise Refused("malformed", f"malformed message: {text} overflows")
    return v


def decode(text) -> dict:
    """One text frame -> a message dict (not yet :func:`check`-ed)."""
    if not isinstance(text, str):
        raise Refused("malformed", "malformed message: not a JSON text frame")
    try:
        data = json.loads(text, parse_constant=_no_constant, parse_float=_float)
    except ValueError:
        raise Refused("malformed", "malformed message: not JSON") from None
    return data


def check(data) -> dict:
    """``data`` itself when it is a well-formed message, else :class:`Refused`."""
    if not isinstance(data, dict) or not isinstance(data.get("type"), str):
        raise Refused("malformed", "malformed message: an object with a type is expected")
    kind = data["type"]
    spec = SCHEMA.get(kind)
    if spec is None:
        raise Refused("unknown type", f"unknown message type {kind[:32]!r}")
    for k in data:
        if k != "type" and k not in spec:
            raise Refused("bad field", f"{kind}: unknown field {str(k)[:32]!r}")
    for k, (chk, required) in spec.items():
        if k in data:
            try:
                chk(data[k])
            except Refused as e:
                raise Refused(e.reason, f"{kind}: {k}: {e.text}") from None
        elif required:
            raise Refused("bad field", f"{kind}: {k} missing")
    return data
