"""Two scanners in one room through the real processes, on one simulated clock
(tests/rmmt/fleetrun.py), and one of them killed mid-scan: its rmmt_daq gets SIGKILL once
its dataset has KILL_AT samples; the fleet finds it silent, and the other scanner does
its remaining tiles. Checked from the simulators' ground truth. Every process holds or
follows the one clock, so the outcome does not depend on the machine's load; the test
waits in simulated seconds."""
from __future__ import annotations

import json
import math

import fleetrun as fr
from sim.rmmt.procs import SharedClock
from stackstop import stop_together


def test_a_scanner_killed_mid_scan_has_its_tiles_done_by_the_other(tmp_path, udpm_url):
    lay, path, starts = fr.room(tmp_path)
    clock = SharedClock(tmp_path, 2, scale=fr.BUS_SCALE)
    stacks = fr.stacks(tmp_path, lay, path, starts, udpm_url, clock)
    truth = fr.Truth([s.truth_url for s in stacks])
    truth.start()
    killed, proc = {}, None
    try:
        # the fleet first: its start-up (python, imports) passes while time stays at 0 (the
        # master waits for the stacks' eight processes), not at x20 of the stacks' time
        proc = fr.fleet(stacks, path, tmp_path / "fleet.json", "--dead-after", "15")
        for s in stacks:
            s.start_all()
        killed = fr.kill_when(stacks[1], fr.KILL_AT, proc, clock.clock("test@fleet"))
        out, _ = proc.communicate(timeout=900)
    finally:
        truth.running = False
        if proc is not None and proc.poll() is None:
            proc.kill()
        stop_together(stacks)
        clock.stop()
    assert proc.returncode == 0, out[-2000:] + (tmp_path / "fleet.log").read_text()[-3000:]
    res = json.loads((tmp_path / "fleet.json").read_text())
    assert killed, "the scan ended before the kill"
    assert list(res["dead"]) == ["1"]
    moved = res["reassigned"][0]["tiles"]
    assert moved > 5                                          # its remaining tiles ...
    r0 = res["scanners"]["0"]
    lost = len(res["under_parked"]) + len(res["out_of_reach"])   # by the dead cart
    assert r0["ok"] and r0["acquired"] >= res["parts"][0]["tiles"] + moved - lost
    clearance, sep = fr.truth_checks(truth, lay)                # ... done by the other, safely
    assert sep >= 2 and clearance > 0.0
    rows1, agree1 = fr.true_tiles_agree(stacks[1].out)
    rows0, agree0 = fr.true_tiles_agree(stacks[0].out)
    assert agree0 and agree1 and len(rows1) >= fr.KILL_AT
    m, cur, db = fr.merge(tmp_path, stacks, path)
    under = {tuple(t) for t in res["under_parked"]}
    # the tiles under the dead cart (by ground truth: its cart and robot discs where it stopped)
    x, y, th = truth.poses[1][-1][1:]
    cover = set()
    for (px, py), rad in zip(fr.bodies(x, y, th), (fr.CART_R, fr.ROBOT_R)):
        for tx in range(math.floor((px - rad) / lay.tile_m), math.floor((px + rad) / lay.tile_m) + 1):
            for ty in range(math.floor((py - rad) / lay.tile_m), math.floor((py + rad) / lay.tile_m) + 1):
                cover.add((tx, ty))
    assert under <= cover, (under, cover)
    # tiles no command clear of the dead cart (with the one-tile margin) reaches: next to it
    reach = {tuple(t["tile"]) for t in res["out_of_reach"]}
    assert all(min(max(abs(x - a), abs(y - b)) for a, b in cover) <= 2 for x, y in reach)
    free = set(lay.free_tiles())
    assert set(cur) <= free and len(cur) == len(set(cur))     # every tile at most once ...
    assert free - set(cur) <= under | reach                   # ... and all but those by it
    assert sorted(tuple(t) for t in m["missing"]) == sorted(free - set(cur))
    assert free - set(cur) <= {tuple(t) for t in res["left_unscanned"]}   # what the top-up scans
    assert not res["left_unscanned"] or "--only-tiles" in res["topup"]["command"]
