"""The pulse requirements fail a run loudly: the checks one by one; ``python -m
sim.rmmt`` as a process, driven through its SLCAN pty by python-can and its box pty by
pyserial, exiting 3 and naming each requirement a host broke (0 when none was); the
demo's verdict on what its run left behind (exit 3, ``ok: false``, the requirement
named)."""
from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import can
import pytest
import serial

from mrobot_common import layout as L
from mrobot_common.rmmt_dataset import Dataset, Sample
from sim.rmmt import demo
from sim.rmmt import requirements as R

REPO = Path(__file__).resolve().parents[2]


def _summary(phase=(10.0, 12.0), illegal=(0, 0), underruns=0, mismatches=()):
    dec = {w: {"max_phase_error_deg": p, "illegal": i} for w, p, i in
           (("left", phase[0], illegal[0]), ("right", phase[1], illegal[1]))}
    return {"decoder": dec, "underruns": underruns, "underrun_at": [1.5] * underruns,
            "count_mismatches": list(mismatches)}


def test_a_clean_run_breaks_nothing():
    assert R.failures(_summary()) == []
    assert R.failures(_summary(phase=(44.9, 0.0))) == []


@pytest.mark.parametrize("summary,needle", [
    (_summary(phase=(45.0, 3.0)), "phase error 45.0 deg: the A/B phase error must be less than 45"),
    (_summary(phase=(3.0, 215.9)), "phase error 215.9 deg"),
    (_summary(illegal=(0, 2)), "2 illegal quadrature transition(s) (left 0, right 2)"),
    (_summary(underruns=42), "42 data-board underrun(s) during movements"),
    (_summary(mismatches=[{"scan": 7, "counts": [2324, -2328], "previous": [0, 0]}]),
     "counts 2324,-2328 after 0,0"),
])
def test_each_broken_requirement_is_named(summary, needle):
    out = R.failures(summary)
    assert len(out) == 1 and needle in out[0]


def test_the_daemons_own_count_mismatches_are_named():
    assert "the box's counts differ from the cycles the mimicker generated" in \
        R.failures(_summary(), dataset_mismatches=2)[0]


@pytest.mark.parametrize("dl,dr,ok", [(2328, -2328, True), (-2328, 2328, True), (0, -3240, True),
                                      (3240, 0, True), (2328 + 3240, -2328, True),
                                      (2 * 2328, -2 * 2328 - 3240, True), (0, 0, True),
                                      (2324, -2328, False), (2332, -2332, False), (2, 0, False),
                                      (2328, -2324, False)])
def test_counts_are_whole_table_5_1_movements(dl, dr, ok):
    assert R.table_movements(dl, dr) is ok


def test_count_mismatches_are_per_scan_since_the_one_before():
    reps = [{"scan": 1, "counts": [0, 0]}, {"scan": 2, "counts": [2328, -2328]},
            {"scan": 3, "counts": [2328 + 2324, -2328 - 2328]}, {"scan": 4, "counts": [2328 * 3 - 4, -2328 * 3]}]
    assert [m["scan"] for m in R.count_mismatches(reps)] == [3]
    # a few cycles short or over on both wheels is no combination of tiles and turns
    assert [v for v in range(560, 605) if R.table_movements(4 * v, -4 * v)] == [582]


# -- the simulator as a process ------------------------------------------------------

def _move(seq, left, right, ms, more=False):
    """MOVE frame by hand, from docs/rmmt.md."""
    return bytes([seq | (0x40 if more else 0)]) + left.to_bytes(2, "little", signed=True) \
        + right.to_bytes(2, "little", signed=True) + ms.to_bytes(2, "little") + b"\x00"


class _Sim:
    def __init__(self, tmp_path):
        self.summary = tmp_path / "summary.json"
        env = dict(os.environ, PYTHONPATH=str(REPO))
        env.pop("MROBOT_TIME_SCALE", None)
        self.p = subprocess.Popen(
            [sys.executable, "-m", "sim.rmmt", "--layout", str(REPO / "layouts" / "lab.layout"),
             "--lcm-url", "memq://", "--summary", str(self.summary)],
            cwd=REPO, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        self.ep = json.loads(self.p.stdout.readline())
        assert self.p.stdout.readline().strip() == "ready"
        self.bus = can.Bus(interface="slcan", channel=self.ep["dio"], bitrate=500_000, sleep_after_open=0)
        self.box = serial.Serial(self.ep["box"], timeout=2)
        for line in ("CONF:TEMP TC,K,(@101:172)", "TRIG:SOUR EXT", "*OPC?"):
            self.box.write(line.encode() + b"\n")
        assert self.box.readline().strip() == b"1"

    def send(self, base, data):
        self.bus.send(can.Message(arbitration_id=base + 16, data=data, is_extended_id=False))

    def trigger(self):
        self.send(0x200, bytes([1]) + (200).to_bytes(2, "little"))     # 200 ms, timed by the node
        time.sleep(0.8)

    def counts(self):
        self.box.write(b"MEAS:ENC?\n")
        return self.box.readline().strip().decode()

    def stop(self):
        self.bus.shutdown()
        self.box.close()
        self.p.send_signal(signal.SIGINT)
        _, err = self.p.communicate(timeout=20)
        return self.p.returncode, err


def test_the_simulator_exits_0_when_the_pulses_keep_the_requirements(tmp_path):
    sim = _Sim(tmp_path)
    try:
        sim.send(0x300, _move(1, 2328, -2328, 300))          # one tile at ~1940 cycles/s
        sim.send(0x300, _move(2, 0, -3240, 500))             # a left turn
        time.sleep(1.2)
        assert sim.counts() == "+2328,-5568"
        sim.trigger()
    finally:
        rc, err = sim.stop()
    assert rc == 0, err
    s = json.loads(sim.summary.read_text())
    assert s["scans"] == 1 and s["requirements_broken"] == [] and s["underruns"] == 0


def test_the_simulator_exits_3_naming_each_requirement_broken(tmp_path):
    sim = _Sim(tmp_path)
    try:
        sim.send(0x300, _move(1, 2324, -2328, 300))          # a cycle short on the left wheel
        time.sleep(0.5)
        sim.trigger()                                        # ... latched: a count mismatch
        sim.send(0x300, _move(2, 400, 0, 50, more=True))     # a continuation promised ...
        time.sleep(0.3)                                      # ... and sent late: an underrun
        sim.send(0x300, _move(3, 400, 0, 50))
        time.sleep(0.3)
        sim.send(0x300, _move(4, 400, 0, 50, more=True))     # continued in time, but 10x slower:
        sim.send(0x300, _move(5, 400, 0, 500))               # the cycle across the seam is lopsided
        time.sleep(0.8)
    finally:
        rc, err = sim.stop()
    assert rc == R.EXIT_REQUIREMENT
    assert "REQUIREMENT FAILED" in err
    for needle in ("not whole Table 5.1 movements", "underrun(s) during movements",
                   "phase error must be less than 45 deg"):
        assert needle in err, err
    assert len(json.loads(sim.summary.read_text())["requirements_broken"]) == 3


# -- the demo's verdict ---------------------------------------------------------------

def _demo_out(tmp_path, summary, generated_left=2328):
    """What a scripted demo leaves behind: the daemon's dataset (one tile forward from
    C3), the simulator's report and summary."""
    out = tmp_path / "demo"
    out.mkdir()
    ds = Dataset(out / "scan.sqlite", layout="lab")
    scan = ds.open_scan("demo", 1)
    for seq, (tile, counts, gen) in enumerate([((2, 2), (0, 0), (0, 0)),
                                               ((3, 2), (2328, -2328), (generated_left, -2328))]):
        ds.add_sample(scan["id"], Sample(
            tile=tile, tile_id="C3", heading_deg=0, utime=1_000_000 * (1 + 9 * seq), cart_pose=(0, 0, 0),
            box_scan=seq + 1, counts=counts, generated=gen, settle_s=3.0, premature=False,
            values=[20.0] * 72, status=["ok"] * 72, cmd_sender="t", cmd_seq=seq + 1), {"seq": seq + 1})
    ds.db.close()
    reports = [{"scan": 1, "counts": [0, 0], "tmapr_tile": [2, 2], "tmapr_heading_deg": 0, "true_tile": [2, 2]},
               {"scan": 2, "counts": [2328, -2328], "tmapr_tile": [3, 2], "tmapr_heading_deg": 0,
                "true_tile": [3, 2]}]
    (out / "sim_report.jsonl").write_text("".join(json.dumps(r) + "\n" for r in reports))
    full = dict(_summary(), garbled=0, scans=2)
    full.update(summary)
    (out / "sim_summary.json").write_text(json.dumps(full))
    return out


@pytest.mark.parametrize("summary,generated_left,needle", [
    ({}, 2328, None),
    ({"decoder": _summary(phase=(45.2, 1.0))["decoder"]}, 2328, "phase error 45.2 deg"),
    ({}, 2324, "the box's counts differ from the cycles the mimicker generated"),
    ({"decoder": _summary(illegal=(1, 0))["decoder"]}, 2328, "1 illegal quadrature transition"),
    ({"underruns": 1, "underrun_at": [4.2]}, 2328, "1 data-board underrun(s) during movements"),
])
def test_the_demo_exits_3_naming_a_broken_requirement(tmp_path, capsys, summary, generated_left, needle):
    out = _demo_out(tmp_path, summary, generated_left)
    lay = L.load(REPO / "layouts" / "lab.layout")
    stack = argparse.Namespace(dataset=out / "scan.sqlite", env=dict(os.environ, PYTHONPATH=str(REPO)),
                               offset_m=-0.75)
    res = {"mode": "scripted", "tiles_planned": 2, "simulated_s": 10.0, "wall_s": 1.0, "ok": True}
    rc = demo.finish(out, stack, lay, res, demo.build_parser().parse_args(["--no-maps"]))
    err = capsys.readouterr().err
    saved = json.loads((out / "summary.json").read_text())
    if needle is None:
        assert rc == 0 and saved["ok"] is True and "REQUIREMENT" not in err
    else:
        assert rc == R.EXIT_REQUIREMENT and saved["ok"] is False
        assert "demo-rmmt: REQUIREMENT FAILED:" in err and needle in err, err
