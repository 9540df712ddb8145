"""The layout corrected from what the cart finds (host.rmmt.correct), checked from
ground truth: obstacles placed in the simulator (the towed cart meets them), found by
the real daemon during the autonomous scan, written into a corrected layout with a
diff and listed in the report; a rescan with the corrected layout plans around them
and meets none."""
from __future__ import annotations

from pathlib import Path

from host.console.commands import CommandPublisher
from host.rmmt import cli, correct
from host.rmmt.executor import S, ScanExecutor
from mrobot_common import channels
from mrobot_common import layout as L
from onboard.rmmt_daq.settings import ScanSettings
from sim.rmmt.rig import Rig

LAB = Path(__file__).resolve().parents[2] / "layouts" / "lab.layout"
#: the obstacles, the correction and the rescan are what this test is about, not the dwell
#: at each tile: 0.5 s of settle and of trigger instead of the thesis's 3 and 2 (the box
#: counts a trigger of 50 ms; tests/rmmt/test_rmmt_scan.py checks the thesis's timing)
#: halve each scan's simulated time
SHORT_DWELL = dict(settle_s=0.5, trigger_s=0.5, premature_below_s=0.5)


def _scan(rig, name):
    rig.wait_ready()
    pub = CommandPublisher(rig._bus(), rig.clock, sender="rmmt-scan@test")
    ex = ScanExecutor(pub, 0, rig.layout, rig.clock, name=name)
    rig.op_bus.subscribe(channels.channel("RMMT_STATUS", rig.robot_id), ex.on_status, S)
    t0 = last = rig.clock.monotonic()
    while not ex.finished and rig.clock.monotonic() - t0 < 3000.0:
        rig.step()
        if rig.clock.monotonic() - last > 0.25:
            ex.tick()
            last = rig.clock.monotonic()
    return ex.result()


#: a small room (32 free tiles: the test scans it twice), one rack row facing a cold aisle
NOOK = """name = "nook"
description = "small room: one rack row in front of its cold aisle"
tile_ft = 2.0

[start]
heading_deg = 0

[thermal]
supply_c = 16.0
rack_rise_c = 10.0
---
#########
#.......#
#..vvv..#
#..:::..#
#.......#
#@......#
#########
"""


def test_a_corrected_layout_is_written_when_the_room_differs_from_its_file(tmp_path, capsys):
    path = tmp_path / "nook.layout"
    path.write_text(NOOK)
    room = L.load(path)
    truth = [(5, 1), (1, 3)]                    # boxes on two tiles of free floor in the file
    assert all(room.kind(*t) == "floor" for t in truth)
    names = [L.tile_name(*t) for t in truth]
    rig = Rig(tmp_path / "first", layout=room, blocked=truth, scan=ScanSettings(**SHORT_DWELL))
    try:
        res = _scan(rig, "nook-auto")
    finally:
        rig.close()
    assert res["ok"], res["error"]
    assert sorted(map(tuple, res["obstacles"])) == sorted(truth)
    ds = str(tmp_path / "first" / "scan.sqlite")
    assert sorted(correct.found_blocked(ds)) == sorted(truth)
    out = tmp_path / "nook-corrected.layout"
    assert cli.main(["correct", ds, "--layout", str(path), "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert all(n in printed for n in names) and "2 change(s)" in printed
    new = L.load(out)
    assert new.name == room.name and new.start == room.start
    assert set(new.free_tiles()) == set(room.free_tiles()) - set(truth)
    assert all(new.kind(*t) == "column" for t in truth)
    diff = (tmp_path / "nook-corrected.layout.diff").read_text()
    minus = [ln for ln in diff.splitlines() if ln.startswith("-#")]
    plus = [ln for ln in diff.splitlines() if ln.startswith("+#")]
    assert len(minus) == len(plus) == 2 and all("X" in ln for ln in plus)
    md = tmp_path / "report.md"
    assert cli.main(["report", ds, "--layout", str(path), "--md", str(md)]) == 0
    text = md.read_text()
    assert "## Layout corrections (2)" in text and f"| {names[0]} | floor | blocked |" in text
    # the rescan with the corrected layout: planned around the boxes, none met
    rig = Rig(tmp_path / "second", layout=new, blocked=truth, scan=ScanSettings(**SHORT_DWELL))
    try:
        res2 = _scan(rig, "nook-rescan")
    finally:
        rig.close()
    assert res2["ok"], res2["error"]
    assert res2["obstacles"] == [] and res2["replans"] == 0 and res2["skipped"] == []
    assert res2["targets"] == res2["acquired"] == len(room.free_tiles()) - 2
    assert correct.found_blocked(str(tmp_path / "second" / "scan.sqlite")) == []


def test_changes_name_the_rack_row_a_blocked_tile_continues():
    lab = L.load(LAB)
    new, changes = correct.correct(lab, [(2, 4), (6, 3), lab.start[:2], (3, 4), (99, 0)])
    assert [c["tile_id"] for c in changes] == ["C5", "G4"]   # start, a rack, off-grid: no change
    assert changes[0]["continues_rack_row_of"] == "D5" and "rack D5" in changes[0]["why"]
    assert changes[1]["continues_rack_row_of"] == ""
    assert new.kind(2, 4) == new.kind(6, 3) == "column"
    assert correct.correct(lab, [])[1] == [] and correct.diff(lab, lab) == ""
