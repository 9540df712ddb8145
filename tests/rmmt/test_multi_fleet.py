"""Two scanners in one room through the real processes, on one simulated clock: two Stacks
(sim.arcos, sim.rmmt, onboard.arcosd, onboard.rmmt_daq each; robot ids 0 and 1, their own
ptys, box, data board and dataset, their own ground-truth bus) following one ``sim.clock``
master (:class:`sim.rmmt.procs.SharedClock`, eight participants), ``python -m host.rmmt
fleet --time-source bus`` as a process, then ``python -m host.rmmt merge``. Checked from
the simulators' ground truth (SIM_GROUND_TRUTH of each sim.arcos, the true tile of every
box scan in sim.rmmt's report). Every process holds or follows the one clock, so the
outcome does not depend on the machine's load; the kill test waits in simulated seconds."""
from __future__ import annotations

import json
import math
import os
import sqlite3
import subprocess
import sys
import threading

import lcm
import numpy as np

import lcmtypes
from host.rmmt import rooms, split
from mrobot_common import auth
from mrobot_common import layout as L
from sim.rmmt.procs import REPO, SharedClock, Stack, truth_url

from stackstop import stop_together

BUS_SCALE, SETTLE = 20.0, 1.5       # at most x20: the master goes only as fast as all keep up
OFFSET, ROBOT_R, CART_R = -0.75, 0.3, 0.35
ROOM = (9, 7)                       # 57 free tiles: small, and the two carts still meet
KILL_AT = 18                        # samples of scanner 1 (of about 28) when its rmmt_daq is killed


class Truth(threading.Thread):
    """SIM_GROUND_TRUTH of every stack: (utime, x, y, theta) of its one robot."""

    def __init__(self, urls):
        super().__init__(daemon=True)
        self.lcs = [lcm.LCM(u) for u in urls]
        self.poses = [[] for _ in urls]
        for i, lc in enumerate(self.lcs):
            lc.subscribe("SIM_GROUND_TRUTH", lambda ch, data, i=i: self._on(i, data))
        self.running = True

    def _on(self, i, data):
        m = lcmtypes.sim_ground_truth_t.decode(data)
        self.poses[i].append((m.utime, m.x_m[0], m.y_m[0], m.theta_rad[0]))

    def run(self):
        while self.running:
            for lc in self.lcs:
                lc.handle_timeout(20)


def _bodies(x, y, th):
    return (x + OFFSET * math.cos(th), y + OFFSET * math.sin(th)), (x, y)    # cart, robot


def _truth_checks(truth, lay):
    """Smallest body clearance and smallest tile separation (Chebyshev, between the tiles
    under the cart and robot centres of one and of the other) over ground-truth pairs close
    in time."""
    a = np.array(truth.poses[0])
    b = np.array(truth.poses[1])
    assert len(a) > 100 and len(b) > 100, (len(a), len(b))
    m = lay.tile_m
    clearance, sep, pairs = math.inf, math.inf, 0
    for row in a:
        j = int(np.argmin(np.abs(b[:, 0] - row[0])))
        if abs(b[j, 0] - row[0]) > 0.15e6:
            continue
        pairs += 1
        for pa, ra in zip(_bodies(*row[1:]), (CART_R, ROBOT_R)):
            for pb, rb in zip(_bodies(*b[j, 1:]), (CART_R, ROBOT_R)):
                clearance = min(clearance, math.dist(pa, pb) - ra - rb)
                ta = (math.floor(pa[0] / m), math.floor(pa[1] / m))
                tb = (math.floor(pb[0] / m), math.floor(pb[1] / m))
                sep = min(sep, max(abs(ta[0] - tb[0]), abs(ta[1] - tb[1])))
    assert pairs > 100
    return clearance, sep


def _room(tmp_path):
    lay = rooms.rack_room(*ROOM, top=2, name="twin")
    path = tmp_path / "twin.layout"
    path.write_text(L.to_text(lay))
    lay = L.load(path)
    ny = lay.free_array().shape[0]
    starts = [(c, ny - 1 - r, 90 * k) for (r, c), k in split.fleet_starts(lay.free_array(), 2)]
    return lay, path, starts


def _stacks(tmp_path, lay, path, starts, base_url, clock):
    key = tmp_path / "fleet.key"
    auth.write_keyring(key, auth.Keyring(key, {1: os.urandom(auth.KEY_BYTES)}, 1))
    env = dict(os.environ, MROBOT_KEY_FILE=str(key))
    return [Stack(tmp_path / f"r{i}", lay, path, st, robot_id=i, seed=4 + i, env=env, clock=clock,
                  truth_url=truth_url(base_url, i), daq_args=["--settle", SETTLE])
            for i, st in enumerate(starts)]


def _fleet(stacks, path, out, *extra):
    argv = [sys.executable, "-m", "host.rmmt", "fleet", str(path), "--robot", "0", "--robot", "1",
            "--settle", str(SETTLE), "--json", str(out), "--ready-timeout", "60",
            *stacks[0].time_args(), *extra]
    return subprocess.Popen(argv, env=stacks[0].env, cwd=REPO, stdout=subprocess.PIPE,
                            stderr=open(out.with_suffix(".log"), "w"), text=True)


def _true_tiles_agree(out):
    db = sqlite3.connect(out / "scan.sqlite")
    rows = db.execute("SELECT box_scan, tile_x, tile_y FROM samples").fetchall()
    reports = {r["scan"]: r for r in map(json.loads, (out / "sim_report.jsonl").read_text()
                                         .splitlines())}
    return rows, all(reports[s]["true_tile"] == [x, y] for s, x, y in rows)


def _merge(tmp_path, stacks, path):
    merged = tmp_path / "merged.sqlite"
    res = subprocess.run([sys.executable, "-m", "host.rmmt", "merge", str(merged),
                          *[str(s.dataset) for s in stacks], "--layout", str(path),
                          "--json", str(tmp_path / "merge.json")],
                         capture_output=True, text=True, env=stacks[0].env, cwd=REPO)
    assert res.returncode == 0, res.stdout + res.stderr
    db = sqlite3.connect(merged)
    cur = db.execute("SELECT tile_x, tile_y FROM current_samples").fetchall()
    return json.loads((tmp_path / "merge.json").read_text()), cur, db


def _kill_when(stack, n, proc, clock):
    """kill -9 the stack's rmmt_daq once its dataset has ``n`` samples (looked at every
    0.2 simulated s)."""
    while proc.poll() is None:
        try:
            k = sqlite3.connect(stack.dataset, timeout=1).execute("SELECT COUNT(*) FROM samples").fetchone()[0]
        except sqlite3.Error:
            k = 0
        if k >= n:
            stack.children["rmmt_daq"].kill9()
            return {"samples": k, "at_s": clock.monotonic()}
        clock.sleep(0.2)
    return {}


def _check_fleet_run(res, lay, truth):
    """What the fleet reports and the ground truth say of a run without deaths."""
    assert res["ok"] and not res["dead"]
    free = lay.free_tiles()
    parts = [p["tiles"] for p in res["parts"]]
    assert sum(parts) == len(free) and min(parts) > 0.4 * len(free)
    # the room makes them meet: the gate held one back for the other at least once
    assert sum(res["gate_waits"].values()) >= 1, res["gate_waits"]
    clearance, sep = _truth_checks(truth, lay)
    assert sep >= 2, f"the carts were on neighbouring tiles (ground truth: {sep})"
    assert clearance > 0.0


def test_demo_with_two_scanners_on_one_clock_no_conflict_every_tile_once(tmp_path, udpm_url, py_env):
    """make demo-rmmt DEMO_ARGS="--scanners 2 --time-source bus" on a small room, watched from
    the simulators' ground truth: two stacks on one clock master, the fleet (no conflict
    between the carts' true poses), the merge (every tile exactly once, on its true tile),
    the maps and the report of the merged dataset, the summary's time and map error."""
    lay, path, _ = _room(tmp_path)
    out = tmp_path / "demo"
    truth = Truth([truth_url(udpm_url, i) for i in range(2)])   # the demo's ground-truth buses
    truth.start()
    try:
        run = subprocess.run([sys.executable, "-m", "sim.rmmt.demo", "--layout", str(path),
                              "--scanners", "2", "--out", str(out), "--time-source", "bus",
                              "--time-scale", str(BUS_SCALE), "--no-console"],
                             capture_output=True, text=True, env=py_env, timeout=900)
    finally:
        truth.running = False
    assert run.returncode == 0, run.stdout[-3000:] + run.stderr[-3000:]
    res = json.loads((out / "scan_result.json").read_text())
    _check_fleet_run(res, lay, truth)
    s = json.loads((out / "summary.json").read_text())
    n = len(lay.free_tiles())
    assert s["time_source"] == "bus" and s["sim_clock"]["sim_s"] >= s["simulated_s"] > 0
    for i, p in enumerate(res["parts"]):                       # each cart's dataset, ground truth
        rows, agree = _true_tiles_agree(out / f"r{i}")
        assert agree and len(rows) == p["tiles"]
    assert all(c["rmmt_daq"] == 0 for c in s["exit_codes"] if "rmmt_daq" in c)
    assert sum("rmmt_daq" in c for c in s["exit_codes"]) == 2
    db = sqlite3.connect(out / "scan.sqlite")                  # the merged dataset
    cur = db.execute("SELECT tile_x, tile_y FROM current_samples").fetchall()
    assert sorted(cur) == sorted(lay.free_tiles())             # every tile exactly once
    assert len(cur) == len(set(cur)) == db.execute("SELECT COUNT(*) FROM samples").fetchone()[0]
    m = json.loads((out / "merge.json").read_text())
    assert m["missing"] == [] and m["duplicates"] == [] and m["integrity"] == "ok"
    assert db.execute("SELECT COUNT(*) FROM readings").fetchone()[0] == 72 * n
    scans = [name for (name,) in db.execute("SELECT name FROM scans ORDER BY id")]
    assert scans == ["twin-auto@R0", "twin-auto@R1"]
    assert s["mode"] == "fleet" and s["scanners"] == 2 and s["samples"] == n
    assert s["merge"]["tiles"] == n and s["merge"]["missing_names"] == [] and not s["dead"]
    assert [c["robot_id"] for c in s["carts"]] == [0, 1]
    for i in range(len(res["parts"])):                         # where each cart's time went
        assert s["timeline"][str(i)]["commands"] > 0 and s["timeline"][str(i)]["total_min"] > 0
        assert f"where R{i}'s time went" in run.stdout
    assert all(c["true_tile_agrees"] == c["samples"] > 0.4 * n for c in s["carts"])
    assert 0 < s["floor_min"] < s["simulated_min"] and s["manual_cart_min"] == 60.0
    me = s["map_error"]["estimated"]["vs_air"]
    assert me["tiles"] == len(maperror_inlets(lay)) and len(me["levels"]) == 8
    assert "2 scanners" in run.stdout and "per level" in run.stdout
    assert len(list((out / "maps").glob("level_*.png"))) == 8
    rep = json.loads((out / "report" / "report.json").read_text())
    assert rep["dataset"]["tiles"] == n


def test_a_scanner_killed_mid_scan_has_its_tiles_done_by_the_other(tmp_path, udpm_url):
    lay, path, starts = _room(tmp_path)
    clock = SharedClock(tmp_path, 2, scale=BUS_SCALE)
    stacks = _stacks(tmp_path, lay, path, starts, udpm_url, clock)
    truth = Truth([s.truth_url for s in stacks])
    truth.start()
    killed, proc = {}, None
    try:
        # the fleet first: its start-up (python, imports) passes while time stays at 0 (the
        # master waits for the stacks' eight processes), not at x20 of the stacks' time
        proc = _fleet(stacks, path, tmp_path / "fleet.json", "--dead-after", "15")
        for s in stacks:
            s.start_all()
        killed = _kill_when(stacks[1], KILL_AT, proc, clock.clock("test@fleet"))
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
    clearance, sep = _truth_checks(truth, lay)                # ... done by the other, safely
    assert sep >= 2 and clearance > 0.0
    rows1, agree1 = _true_tiles_agree(stacks[1].out)
    rows0, agree0 = _true_tiles_agree(stacks[0].out)
    assert agree0 and agree1 and len(rows1) >= KILL_AT
    m, cur, db = _merge(tmp_path, stacks, path)
    under = {tuple(t) for t in res["under_parked"]}
    # the tiles under the dead cart (by ground truth: its cart and robot discs where it stopped)
    x, y, th = truth.poses[1][-1][1:]
    cover = set()
    for (px, py), rad in zip(_bodies(x, y, th), (CART_R, ROBOT_R)):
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


def maperror_inlets(lay):
    from sim.rmmt.maperror import inlet_tiles
    return inlet_tiles(lay)
