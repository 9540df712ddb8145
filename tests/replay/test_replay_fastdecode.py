"""The compiled decoders give what the generated ``decode`` gives, for every type of the
registry and any field values (hypothesis), and ``encode()`` returns the original bytes."""
import struct

import pytest
from hypothesis import given, settings, strategies as st

import lcmtypes
from host.replay import fastdecode
from mrobot_common import channels

TYPES = sorted({c.type_name for c in channels.all_channels()})
_INT = {"int8_t": 8, "int16_t": 16, "int32_t": 32, "int64_t": 64}


def _value(draw, tn):
    if tn in _INT:
        b = _INT[tn]
        return draw(st.integers(-(1 << (b - 1)), (1 << (b - 1)) - 1))
    if tn == "double":
        return draw(st.floats(allow_nan=False, width=64))
    if tn == "float":
        return draw(st.floats(allow_nan=False, width=32))
    if tn == "boolean":
        return draw(st.booleans())
    if tn == "string":
        return draw(st.text(st.characters(blacklist_characters="\x00",
                                          blacklist_categories=("Cs",)), max_size=12))
    if tn == "byte":
        return draw(st.integers(0, 255))
    return _message(draw, lcmtypes.by_name(tn.split(".")[-1]))


def _message(draw, cls):
    m = cls()
    lengths = {}
    for name, tn, dims in zip(cls.__slots__, cls.__typenames__, cls.__dimensions__):
        if not dims:
            if name in lengths:
                continue
            if any(name in (d or ()) for d in cls.__dimensions__):     # a length field
                n = draw(st.integers(0, 5))
                lengths[name] = n
                setattr(m, name, n)
                continue
            setattr(m, name, _value(draw, tn))
            continue
        (d,) = dims
        n = int(d) if isinstance(d, int) or str(d).isdigit() else lengths[d]
        if tn == "byte":
            setattr(m, name, bytes(draw(st.binary(min_size=n, max_size=n))))
        else:
            setattr(m, name, [_value(draw, tn) for _ in range(n)])
    return m


@st.composite
def messages(draw):
    cls = lcmtypes.by_name(draw(st.sampled_from(TYPES)))
    return cls, _message(draw, cls)


def _same(a, b):
    if hasattr(type(a), "__slots__") and hasattr(type(a), "__typenames__"):
        return type(a) is type(b) and all(_same(getattr(a, f), getattr(b, f))
                                          for f in type(a).__slots__)
    if isinstance(a, (list, tuple)):
        return type(a) is type(b) and len(a) == len(b) and all(map(_same, a, b))
    return a == b and type(a) is type(b)


@settings(max_examples=300, deadline=None)
@given(messages())
def test_same_as_the_generated_decode(cm):
    cls, m = cm
    data = m.encode()
    fast = fastdecode.decoder(cls)(data)
    assert _same(fast, cls.decode(data))
    assert fast.encode() == data


@pytest.mark.parametrize("name", TYPES)
def test_broken_messages_raise_value_error(name):
    cls = lcmtypes.by_name(name)
    data = cls().encode() if name != "camera_frame_t" else cls().encode()
    dec = fastdecode.decoder(cls)
    with pytest.raises(ValueError, match="fingerprint"):
        dec(b"\x00" * 8 + data[8:])
    for cut in range(8, len(data)):
        try:
            dec(data[:cut])
        except ValueError:
            continue
        raise AssertionError(f"{name}: {cut} of {len(data)} bytes decoded")


def test_negative_array_length_is_an_error():
    m = lcmtypes.layer_depth_t()
    data = bytearray(m.encode())
    off = 8 + 8 + 8 + 4 + 2 + 1                     # utime, seq, robot_id, depth, released
    data[off:off + 2] = struct.pack(">h", -3)
    with pytest.raises(ValueError):
        fastdecode.decoder(lcmtypes.layer_depth_t)(bytes(data))
