"""Malformed input never crashes the firmware and never moves a robot it should not."""
from __future__ import annotations

from hypothesis import given, settings
from hypothesis import strategies as st

from onboard.drivers.arcos_packet import command, frame
from sim.arcos.firmware import Firmware
from sim.arcos.physics import Fleet
from sim.arcos.server import RobotLink
from sim.arcos.faults import LinkFaults
from sim.arcos.models import RobotSpec, get_model

import numpy as np

from sim_arcos_helpers import FakeRig


def make_fw(state):
    spec = RobotSpec(model=get_model("p3dx-sh"), startup_delay_s=(0.0, 0.0))
    fleet = Fleet([spec])
    out = []
    fw = Firmware(0, spec, fleet, emit=out.append)
    fw.state = state
    return fw, fleet, out


@settings(max_examples=300, deadline=None)
@given(st.sampled_from(["SYNC0", "SYNC1", "SYNC2", "SYNCED", "OPEN"]),
       st.lists(st.binary(min_size=1, max_size=40), max_size=8))
def test_random_payloads_never_raise(state, payloads):
    fw, fleet, out = make_fw(state)
    for k, p in enumerate(payloads):
        fw.handle(p, now=0.01 * k)
        fleet.step(0.01)
    assert fw.state in ("SYNC0", "SYNC1", "SYNC2", "SYNCED", "OPEN")
    assert np.all(np.isfinite(fleet.x)) and np.all(np.isfinite(fleet.odo_x))
    for pkt in out:
        assert pkt[:2] == b"\xfa\xfb" and pkt[2] == len(pkt) - 3


GARBAGE = st.binary(max_size=80).filter(lambda b: b"\xfa\xfb" not in b)
VALID = st.one_of(
    st.tuples(st.just(11), st.integers(-2000, 2000)),        # VEL mm/s
    st.tuples(st.just(6), st.integers(0, 3000)),              # SETV mm/s
    st.tuples(st.just(21), st.integers(-300, 300)),           # RVEL deg/s
    st.tuples(st.just(0), st.none()))                         # PULSE


@settings(max_examples=80, deadline=None)
@given(st.lists(st.tuples(GARBAGE, VALID), min_size=1, max_size=12), GARBAGE)
def test_valid_packets_between_garbage_are_all_decoded(pairs, tail):
    """Line noise between valid commands (no header inside it): every valid packet
    reaches the firmware in order, every garbage byte is accounted as skipped, and
    the firmware's state is what the valid commands alone would give."""
    spec = RobotSpec(model=get_model("p3dx-sh"), startup_delay_s=(0.0, 0.0))
    fleet = Fleet([spec])
    fw = Firmware(0, spec, fleet, emit=lambda b: None)
    fw.state = "OPEN"
    fleet.enable(0, True, 0.0)
    link = RobotLink(fw, LinkFaults(np.random.default_rng(0)), None, None)
    seen = []
    handle = fw.handle
    fw.handle = lambda payload, now: (seen.append(bytes(payload)), handle(payload, now))
    stream, sent = b"", []
    for junk, (cmd, arg) in pairs:
        pkt = command(cmd, arg)
        stream += junk + pkt
        sent.append(pkt[3:-2])
    stream += tail
    for k in range(0, len(stream), 7):                         # arrives in small chunks
        link._deliver(link.pty_reader, stream[k:k + 7], 0.0)
    r = link.pty_reader
    assert seen == sent                                        # all of them, in order
    assert r.packets_ok == len(sent) and r.bad_checksum == 0
    garbage = sum(len(j) for j, _ in pairs) + len(tail)
    pending = len(r.buf)
    assert r.bytes_fed == len(stream) and r.bytes_skipped + pending == garbage
    assert pending <= 1                                        # at most a lone trailing 0xFA
    vel = [a for c, a in (v for _, v in pairs) if c == 11]
    setv = [a for c, a in (v for _, v in pairs) if c == 6]
    rvel = [a for c, a in (v for _, v in pairs) if c == 21]
    assert fw.state == "OPEN" and fw.counts["commands"] == len(sent)
    assert fleet.vmax[0] == (min(setv[-1], 2200) if setv else 1200)
    assert fleet.v_sp[0] == (vel[-1] if vel else 0.0)
    assert fleet.w_sp[0] == (rvel[-1] if rvel else 0.0)


@settings(max_examples=100, deadline=None)
@given(st.binary(max_size=600))
def test_random_bytes_through_link_reader(data):
    """Pure noise: the reader accounts for every byte and never raises."""
    spec = RobotSpec(model=get_model("p3dx-sh"))
    fleet = Fleet([spec])
    fw = Firmware(0, spec, fleet, emit=lambda b: None)
    link = RobotLink(fw, LinkFaults(np.random.default_rng(0)), None, None)
    link._deliver(link.pty_reader, data, 0.0)
    r = link.pty_reader
    assert r.bytes_fed == len(data)
    assert r.bytes_skipped + len(r.buf) + 5 * r.packets_ok <= len(data)
    assert fw.state == "SYNC0" or r.packets_ok > 0


def test_truncated_and_odd_arguments_are_counted_not_obeyed():
    rig = FakeRig(n=1)
    try:
        rig.handshake()
        fw = rig.sim.firmwares[0]
        rig.write(frame(bytes((11, 0x3B, 0x10))))          # VEL with a truncated int
        rig.write(frame(bytes((11, 0x2B, 2, 1, 2))))      # VEL with a string argument
        rig.write(frame(bytes((11, 0x77, 1, 2))))         # unknown argument type
        rig.write(frame(bytes((93, 0x3B, 0, 0))))         # TICKSMM 0
        rig.pulse_run(1.0)
        assert fw.counts["bad_args"] == 4
        assert rig.sim.truth(0)["v_mps"] == 0.0
        assert rig.sim.fleet.ticks_mm[0] == 128
    finally:
        rig.close()
