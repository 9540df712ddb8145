"""The pulse mimicker against Table 5.1 and the independent quadrature decoder."""
from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from onboard.rmmt_daq import mimicker as M
from sim.rmmt.dio_node import DioNode
from sim.rmmt.quadrature import QuadratureDecoder
from sim.rmmt.tmapr import TmaprModel

STEP = 250e-6


def test_conversion_derived_from_table_5_1():
    assert M.K_CYCLES_PER_MM == pytest.approx(0.9547, abs=5e-5)
    assert M.TRACK_MM == pytest.approx(540.1, abs=0.1)
    # the conversion gives back the table: a tile on both wheels, a quarter pivot on one
    assert M.K_CYCLES_PER_MM * M.TILE_MM == pytest.approx(582)
    assert M.K_CYCLES_PER_MM * M.TRACK_MM * math.pi / 2 == pytest.approx(810)


# Table 5.1, CW positive per wheel: (left, right)
TABLE = {"forward tile": ((1, 0), (582, -582)), "back tile": ((-1, 0), (-582, 582)),
         "left turn": ((0, 1), (0, -810)), "right turn": ((0, -1), (810, 0))}


@pytest.mark.parametrize("move", TABLE)
def test_table_cycles(move):
    (tiles, quarters), cw = TABLE[move]
    assert M.table_cycles(tiles, quarters) == cw


def _odometry(kind, tiles, quarters, n, rng):
    """Noisy increments of one movement whose true total is off the ideal by a bit."""
    ds = tiles * M.TILE_MM * (1 + rng.normal(0, 0.01)) / n
    dth = quarters * math.pi / 2 * (1 + rng.normal(0, 0.01)) / n
    out = []
    for _ in range(n):
        out.append((ds + rng.normal(0, 0.5), dth + rng.normal(0, 0.002)))
    if kind != M.MOVE:          # a turn manoeuvre also backs up and drives out again
        out += [(-300.0, 0.0), (300.0 + rng.normal(0, 3), 0.0)]
    return out


@pytest.mark.parametrize("move,kind", [("forward tile", M.MOVE), ("back tile", M.MOVE),
                                       ("left turn", M.TURN_LEFT), ("right turn", M.TURN_RIGHT)])
@pytest.mark.parametrize("seed", [1, 2, 3])
def test_each_movement_gives_exactly_table_5_1(move, kind, seed):
    """Whatever the robot's stop error and wobble, the cycles of a movement that ends
    on a snapped tile are exactly Table 5.1's."""
    rng = np.random.default_rng(seed)
    (tiles, quarters), cw = TABLE[move]
    acc = M.CycleAccount(1000.0, 2000.0)          # anywhere: the box counts from power-up
    base = acc.sent[:]
    acc.begin(kind)
    for ds, dth in _odometry(kind, tiles, quarters, 30, rng):
        acc.feed(ds, dth)
        acc.due()
    acc.snap(tiles, quarters)
    acc.due()
    got = M.CycleAccount.to_cw(acc.sent[0] - base[0], acc.sent[1] - base[1])
    assert got == cw
    assert acc.carry() == (0.0, 0.0)


@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(st.floats(-40, 40), st.floats(-0.05, 0.05)), min_size=1, max_size=300),
       st.sampled_from(M.KINDS))
def test_carry_over_never_accumulates(increments, kind):
    """After any increments, what was sent is within half a cycle of the exact total."""
    acc = M.CycleAccount()
    acc.begin(kind)
    exact = [0.0, 0.0]
    for ds, dth in increments:
        acc.feed(ds, dth)
        acc.due()
        trans = M.K_CYCLES_PER_MM * ds if kind == M.MOVE else 0.0
        rot = M.K_CYCLES_PER_MM * M.TRACK_MM * dth
        exact[0] += trans + (-rot if kind == M.TURN_RIGHT else 0.0)
        exact[1] += trans + (rot if kind != M.TURN_RIGHT else 0.0)
        for k in (0, 1):
            assert abs(acc.sent[k] - exact[k]) <= 0.5 + 1e-6


def test_rounding_each_increment_would_drift_but_the_account_does_not():
    """10 000 increments of 0.3 cycles: per-increment rounding sends 0, the account 3000."""
    acc = M.CycleAccount()
    acc.begin(M.MOVE)
    for _ in range(10_000):
        acc.feed(0.3 / M.K_CYCLES_PER_MM, 0.0)
        acc.due()
    assert acc.sent == [3000, 3000]


def _move(seq, left, right, ms):
    return bytes([seq % 64]) + int(left).to_bytes(2, "little", signed=True) \
        + int(right).to_bytes(2, "little", signed=True) + int(ms).to_bytes(2, "little") + b"\x00"


def _play(targets, rate_hz=400.0, gap_s=0.5):
    """Movements to successive CW cycle targets, each played by the simulated node at
    ``rate_hz`` (both wheels over the same time); returns the words and their times."""
    words, times = [np.zeros(1, np.uint8)], [np.zeros(1)]        # the lines at rest, then edges
    node = DioNode(16, on_words=lambda w, t: (words.append(w), times.append(t)))
    t, prev = 0.0, (0, 0)
    for i, (left, right) in enumerate(targets):
        dl, dr = 4 * (left - prev[0]), 4 * (right - prev[1])
        ms = max(1, math.ceil(max(abs(dl), abs(dr)) / (4 * rate_hz) * 1000))
        node.handle(0x310, _move(i + 1, dl, dr, ms), t)
        t += ms / 1000 + gap_s
        node.advance(t)
        prev = (left, right)
    return node, np.concatenate(words), np.concatenate(times)


def test_waveform_decodes_to_the_targets_with_legal_transitions_and_phase_under_45():
    targets = [(582, -582), (582, -1392), (1392, -1392), (810, -810), (0, 0), (-3, 5)]
    node, w, t = _play(targets)
    dec = QuadratureDecoder(keep_phases=True)
    dec.feed(w, t)
    assert dec.counts == (4 * -3, 4 * 5)
    assert dec.left.illegal == 0 and dec.right.illegal == 0
    for wheel in (dec.left, dec.right):
        assert wheel.cycles_measured > 300
        assert wheel.max_phase_error_deg < 1.0          # 1 us timer on 625 us quarters
    # every line change is one bit of one wheel's pair (Gray order)
    d = w[1:] ^ w[:-1]
    assert np.all(((d & 3) != 3) & (((d >> 2) & 3) != 3))


def test_edges_are_evenly_spaced_at_the_rate():
    node, w, t = _play([(4000, -4000)])
    left = t[np.nonzero(np.diff(np.concatenate(([0], w & 3))))[0]]
    assert np.diff(left) == pytest.approx(np.full(len(left) - 1, 1 / 1600), abs=1.01e-6)


def test_decoder_catches_a_waveform_without_gray_order():
    """Binary counting order (00, 01, 10, 11) makes double-line changes: counted illegal."""
    binary = np.array([0, 1, 2, 3] * 50, dtype=np.uint8)
    dec = QuadratureDecoder()
    dec.feed(binary, STEP * 8 * np.arange(len(binary)))
    assert dec.left.illegal >= 49


def test_decoder_measures_a_known_phase_error():
    """B lags A by 60 degrees instead of 90: a 30-degree phase error, measured as such."""
    period = 0.01
    t = np.arange(0, 0.5, 1e-5)
    a = (np.mod(t, period) < period / 2).astype(np.uint8)
    b = (np.mod(t - period * 60 / 360, period) < period / 2).astype(np.uint8)
    dec = QuadratureDecoder(keep_phases=True)
    dec.feed(a | (b << 1), t)
    assert dec.left.cycles_measured > 40
    assert np.median(dec.left.phase_errors) == pytest.approx(30.0, abs=0.5)
    assert dec.left.count > 0                         # A leads B: CW, counting up


def test_decoder_direction_and_stop_classification():
    _, w, t = _play([(10, 0)])
    back = w[::-1].copy()                              # the same edges in reverse order
    dec = QuadratureDecoder()
    dec.feed(w, t)
    dec.feed(back, t[-1] + 1.0 + t)
    assert dec.left.count == 0 and dec.left.illegal == 0
    held = np.repeat(w, 200)                           # so slow that every quarter is a stop
    d2 = QuadratureDecoder()
    d2.feed(held, STEP * np.arange(len(held)))
    assert d2.left.cycles_measured == 0 and d2.left.cycles_stopped > 0


def test_ibm_software_view_follows_table_5_1_moves():
    """Tmapr's reconstruction from counts alone: f, l, f, r, b from tile (3, 3) facing +x."""
    tm = TmaprModel((3, 3), 0)
    counts = np.array([0, 0])
    path = [((582, -582), (4, 3, 0)), ((0, -810), (4, 3, 90)), ((582, -582), (4, 4, 90)),
            ((810, 0), (4, 4, 0)), ((-582, 582), (3, 4, 0))]
    for (dl, dr), want in path:
        for k in range(10):                            # counts arrive in pieces
            counts = counts + 4 * np.array([dl, dr]) // 10 if k < 9 else counts
            tm.update(tuple(counts))
        counts = counts + 4 * np.array([dl, dr]) - (4 * np.array([dl, dr]) // 10) * 9
        tm.update(tuple(counts))
        assert tm.snap() == want


@settings(max_examples=80, deadline=None)
@given(st.lists(st.tuples(st.integers(-3000, 3000), st.integers(-3000, 3000), st.integers(1, 3000),
                          st.floats(0.0, 1.0)), min_size=1, max_size=12))
def test_any_sequence_of_movements_keeps_every_transition_legal(moves):
    """Segments of any size and direction, back to back or overlapping in arrival:
    every line change is one Gray step per wheel, and the counts are their sum."""
    words = []
    node = DioNode(16, on_words=lambda w, t: words.append(w))
    t = 0.0
    for i, (dl, dr, ms, gap) in enumerate(moves):
        node.handle(0x310, _move(i + 1, dl, dr, ms), t)
        t += gap
    node.advance(t + 3000 * 12)
    w = np.concatenate([np.zeros(1, np.uint8)] + words)
    ch = w[1:] ^ w[:-1]
    assert np.all(((ch & 3) != 3) & (((ch >> 2) & 3) != 3))
    dec = QuadratureDecoder()
    dec.feed(w, np.arange(len(w), dtype=float))
    assert dec.counts == (sum(m[0] for m in moves), sum(m[1] for m in moves))
