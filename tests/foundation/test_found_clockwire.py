"""mrobot_common.clockwire against lcm-gen's codec of the same types: the same bytes out,
the same fields in, and what lcm-gen's decode refuses is refused (and only that)."""
from __future__ import annotations

import random

import pytest

import lcmtypes
from mrobot_common import clockwire as W

I64 = (-2 ** 63, 2 ** 63 - 1)
NAMES = ["", "onboard.arcosd", "sim.rmmt", "t\u00e9st@proc", "x" * 200]


def _clock(rnd):
    m = lcmtypes.sim_clock_t()
    m.utime, m.seq, m.sim_us, m.scale_milli, m.lookahead_us = (rnd.randint(*I64) for _ in range(5))
    m.participants, m.slowest_us = rnd.randint(-2 ** 31, 2 ** 31 - 1), rnd.randint(*I64)
    m.slowest = rnd.choice(NAMES)
    return m


def _ack(rnd):
    m = lcmtypes.sim_clock_ack_t()
    m.utime, m.seq, m.sim_us, m.next_us = (rnd.randint(*I64) for _ in range(4))
    m.pid, m.name = rnd.randint(-2 ** 31, 2 ** 31 - 1), rnd.choice(NAMES)
    m.instance, m.leaving = rnd.randint(*I64), rnd.random() < 0.5
    return m


def test_the_clock_message_decodes_as_lcm_gen_decodes_it():
    rnd = random.Random(1)
    for _ in range(500):
        m = _clock(rnd)
        got = W.decode_clock(m.encode())
        assert got == (m.utime, m.seq, m.sim_us, m.scale_milli, m.lookahead_us)


def test_the_clock_message_encodes_to_lcm_gen_bytes():
    rnd = random.Random(3)
    for _ in range(500):
        m = _clock(rnd)
        data = W.encode_clock(m.utime, m.seq, m.sim_us, m.scale_milli, m.lookahead_us,
                              m.participants, m.slowest_us, W.ack_name_part(m.slowest))
        assert data == m.encode()


def test_an_ack_encodes_to_lcm_gen_bytes_and_decodes_back():
    rnd = random.Random(2)
    for _ in range(500):
        m = _ack(rnd)
        data = W.encode_ack(m.utime, m.seq, m.sim_us, m.next_us, m.pid, W.ack_name_part(m.name),
                            m.instance, m.leaving)
        assert data == m.encode()
        a = W.decode_ack(data)
        assert a == (m.utime, m.seq, m.sim_us, m.next_us, m.pid, m.name, m.instance, m.leaving)


def _refused_by_lcm_gen(cls, data) -> bool:
    try:
        cls.decode(data)
    except Exception:
        return True
    return False


@pytest.mark.parametrize("kind", ["clock", "ack"])
def test_what_lcm_gen_refuses_is_refused(kind):
    rnd = random.Random(3)
    cls, make, dec = ((lcmtypes.sim_clock_t, _clock, W.decode_clock) if kind == "clock"
                      else (lcmtypes.sim_clock_ack_t, _ack, W.decode_ack))
    other_make = _ack if kind == "clock" else _clock
    refused = 0
    for _ in range(300):
        good = make(rnd).encode()
        cut = good[:rnd.randrange(len(good))]
        flipped = bytes([good[0] ^ 0x01]) + good[1:]           # a wrong fingerprint
        for bad in (cut, flipped, b"", b"\0" * 7):
            if _refused_by_lcm_gen(cls, bad):
                refused += 1
                with pytest.raises(ValueError):
                    dec(bad)
            else:                                              # and what it takes is taken
                dec(bad)
    assert refused > 600
    with pytest.raises(ValueError):                            # the other type's message
        dec(other_make(rnd).encode())
