"""The interface-box driver against the simulated box on a real pty: the SCPI protocol
of docs/rmmt.md, invalid thermocouples, malformed replies counted and retried."""
from __future__ import annotations

import select
import threading
import time

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mrobot_common import layout as L
from onboard.drivers import mmt_box as mb
from sim.rmmt.box import BoxPort, InterfaceBox
from sim.rmmt.cart import CartSensors
from sim.rmmt.field import ThermalField
from sim.rmmt.quadrature import QuadratureDecoder

LAB = L.load(__import__("pathlib").Path(__file__).resolve().parents[2] / "layouts" / "lab.layout")


class BoxRig:
    """The simulated box served from a thread; the driver talks to it over the pty."""

    def __init__(self, seed=1):
        rng = np.random.default_rng(seed)
        self.sensors = CartSensors(ThermalField(LAB), rng)
        self.sensors.set_pose((*LAB.tile_center(2, 2), 0.0), 0.0)
        self.box = InterfaceBox(self.sensors, QuadratureDecoder(), rng)
        self.port = BoxPort(self.box)
        self.t0 = time.monotonic()
        self.stop = False
        self.th = threading.Thread(target=self._run, daemon=True)
        self.th.start()
        self.link = mb.open_box_link(self.port.path)
        self.drv = mb.ScpiBox(timeout_s=0.3, retries=3)

    def now(self):
        return time.monotonic() - self.t0

    def _run(self):
        while not self.stop:
            r, _, _ = select.select([self.port.fileno()], [], [], 0.005)
            if r:
                self.port.on_readable(self.now())
            self.box.advance(self.now())

    def do(self, op):
        return mb.run_sync(op, self.link)

    def trigger(self, hold=0.1):
        self.box.on_trigger(True, self.now())
        time.sleep(hold)
        self.box.on_trigger(False, self.now())
        time.sleep(self.box.convert_s + 0.05)

    def close(self):
        self.stop = True
        self.th.join(2)
        self.link.close()
        self.port.close()


@pytest.fixture
def rig():
    r = BoxRig()
    yield r
    r.close()


def test_identify_configure_trigger_fetch(rig):
    assert rig.do(rig.drv.identify()).startswith("IBM,MMT-INTERFACE-BOX-SIM,")
    rig.do(rig.drv.configure())
    assert rig.box.source == "EXT" and rig.box.channels == list(range(101, 173))
    assert rig.do(rig.drv.scan_info()) == mb.ScanInfo(0, 0, 0)
    rig.trigger()
    info = rig.do(rig.drv.scan_info())
    assert info.number == 1
    r = rig.do(rig.drv.fetch())
    assert len(r.values) == 72 and r.n_valid == 72
    assert r.values == pytest.approx(rig.box.scans[-1]["true_c"], abs=1.0)   # noise 0.1 C
    assert rig.do(rig.drv.check_errors()) == []
    assert rig.drv.counters.replies_bad == 0


def test_a_short_trigger_is_a_glitch_not_a_scan(rig):
    rig.do(rig.drv.configure())
    rig.trigger(hold=0.01)
    assert rig.do(rig.drv.scan_info()).number == 0 and rig.box.glitches == 1


def test_open_and_overloaded_thermocouples_are_invalid_never_numbers(rig):
    rig.do(rig.drv.configure())
    rig.box.open_sensors = {0, 40}
    rig.box.overload_sensors = {71}
    rig.trigger()
    r = rig.do(rig.drv.fetch())
    assert r.status[0] == r.status[40] == mb.OPEN and r.status[71] == mb.OVER
    assert r.values[0] is None and r.values[40] is None and r.values[71] is None
    assert r.n_valid == 69


def test_errors_reach_the_queue_and_configure_refuses_them(rig):
    rig.link.send("FOO:BAR")
    rig.link.send("CONF:TEMP TC,J,(@101:172)")
    errs = rig.do(rig.drv.check_errors())
    assert [c for c, _ in errs] == [-113, -224]
    assert rig.drv.counters.box_errors == 2
    rig.link.send("FETC?")                       # nothing scanned yet: no reply, an error
    time.sleep(0.1)
    assert rig.do(rig.drv.check_errors()) == [(-230, "Data corrupt or stale")]


def test_malformed_replies_are_counted_retried_and_never_passed_on(rig):
    rig.do(rig.drv.configure())
    rig.trigger()
    clean = rig.box.scans[-1]["values"]
    rig.box.garble_prob = 0.4
    c = rig.drv.counters
    before = (c.replies_ok, c.replies_bad, c.timeouts, c.retries)
    got = 0
    for _ in range(25):
        try:
            r = rig.do(rig.drv.fetch())
        except mb.BoxError:
            continue
        got += 1
        assert [f"{v:+.8E}" for v in r.values] == clean     # exactly the box's scan
    ok, bad, timeouts, retries = (a - b for a, b in zip(
        (c.replies_ok, c.replies_bad, c.timeouts, c.retries), before))
    assert got >= 15 and rig.box.garbled > 0 and ok == got
    assert bad + timeouts == rig.box.garbled                  # every garbled reply was caught
    assert ok + bad + timeouts == 25 + retries                # ... and asked again


def test_no_reply_is_a_box_error_after_the_retries():
    import os
    master, slave = os.openpty()                 # a box that never answers
    link = mb.open_box_link(os.ttyname(slave))
    drv = mb.ScpiBox(timeout_s=0.05, retries=2)
    try:
        with pytest.raises(mb.BoxError, match="no valid reply after 3 tries"):
            mb.run_sync(drv.identify(), link)
        assert drv.counters.timeouts == 3
    finally:
        link.close()
        os.close(master)
        os.close(slave)


GOOD = ",".join(f"{20 + i / 10:+.8E}" for i in range(72))


@pytest.mark.parametrize("line,needle", [
    (GOOD.rsplit(",", 1)[0], "72 values expected, got 71"),
    (GOOD + ",+1.0E+01", "got 73"),
    (GOOD.replace("+2.00000000E+01", "+2.0#000000E+01", 1), "not a number"),
    (GOOD.replace("+2.00000000E+01", "+1.23450000E+05", 1), "type-K"),
    (GOOD.replace("+2.00000000E+01", "nan", 1), "not a number"),
    ("\x00" + GOOD, "non-printable"),
    ("A" * 5000, "limit"),
])
def test_reading_validation(line, needle):
    with pytest.raises(mb.BoxReplyError, match=needle):
        mb.parse_readings(line)


def test_reading_codes_and_plausibility():
    fields = GOOD.split(",")
    fields[3] = "+9.91000000E+37"
    fields[4] = "-9.90000000E+37"
    fields[5] = "+1.50000000E+02"                  # possible for type K, not a data centre
    r = mb.parse_readings(",".join(fields))
    assert r.status[3:6] == [mb.OPEN, mb.UNDER, mb.IMPLAUSIBLE] and r.n_valid == 69


@settings(max_examples=200, deadline=None)
@given(st.text(alphabet=st.characters(min_codepoint=32, max_codepoint=126), max_size=300))
def test_any_reply_is_either_72_readings_or_rejected(text):
    for parse in (mb.parse_readings, mb.parse_scan_info, mb.parse_counts, mb.parse_error):
        try:
            out = parse(text)
        except mb.BoxReplyError:
            continue
        if parse is mb.parse_readings:
            assert len(out.values) == 72


@pytest.mark.parametrize("line,want", [("3,+2328,-2328", mb.ScanInfo(3, 2328, -2328)),
                                       ("0,+0,+0", mb.ScanInfo(0, 0, 0))])
def test_scan_info(line, want):
    assert mb.parse_scan_info(line) == want


@pytest.mark.parametrize("line", ["3,2328", "-1,0,0", "3,23.5,0", "x,y,z", ""])
def test_bad_scan_info(line):
    with pytest.raises(mb.BoxReplyError):
        mb.parse_scan_info(line)
