"""Two scanners in one room through the real processes: two Stacks (sim.arcos, sim.rmmt,
onboard.arcosd, onboard.rmmt_daq each; robot ids 0 and 1, their own ptys, box, data board
and dataset, their own ground-truth bus), ``python -m host.rmmt fleet`` as a process, then
``python -m host.rmmt merge``. Checked from the simulators' ground truth (SIM_GROUND_TRUTH
of each sim.arcos, the true tile of every box scan in sim.rmmt's report)."""
from __future__ import annotations

import json
import math
import os
import sqlite3
import subprocess
import sys
import threading
import time

import lcm
import numpy as np

import lcmtypes
from host.rmmt import rooms, split
from mrobot_common import auth
from mrobot_common import layout as L
from sim.rmmt.procs import REPO, Stack, truth_url

SCALE, SETTLE = 3.0, 1.5
OFFSET, ROBOT_R, CART_R = -0.75, 0.3, 0.35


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
    lay = rooms.rack_room(10, 10, top=2, name="twin")
    path = tmp_path / "twin.layout"
    path.write_text(L.to_text(lay))
    lay = L.load(path)
    ny = lay.free_array().shape[0]
    starts = [(c, ny - 1 - r, 90 * k) for (r, c), k in split.fleet_starts(lay.free_array(), 2)]
    return lay, path, starts


def _stacks(tmp_path, lay, path, starts, base_url):
    key = tmp_path / "fleet.key"
    auth.write_keyring(key, auth.Keyring(key, {1: os.urandom(auth.KEY_BYTES)}, 1))
    env = dict(os.environ, MROBOT_KEY_FILE=str(key))
    anchor = time.time()
    return [Stack(tmp_path / f"r{i}", lay, path, st, scale=SCALE, robot_id=i, seed=4 + i, env=env,
                  anchor=anchor, truth_url=truth_url(base_url, i), daq_args=["--settle", SETTLE])
            for i, st in enumerate(starts)]


def _fleet(stacks, path, out, *extra):
    argv = [sys.executable, "-m", "host.rmmt", "fleet", str(path), "--robot", "0", "--robot", "1",
            "--settle", str(SETTLE), "--json", str(out), "--ready-timeout", "600", *extra]
    return subprocess.Popen(argv, env=stacks[0].env, cwd=REPO, stdout=subprocess.PIPE,
                            stderr=open(out.with_suffix(".log"), "w"), text=True)


def _true_tiles_agree(stack):
    db = sqlite3.connect(stack.dataset)
    rows = db.execute("SELECT box_scan, tile_x, tile_y FROM samples").fetchall()
    reports = {r["scan"]: r for r in map(json.loads, (stack.out / "sim_report.jsonl").read_text()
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


def _run(tmp_path, udpm_url, kill_after=None):
    lay, path, starts = _room(tmp_path)
    stacks = _stacks(tmp_path, lay, path, starts, udpm_url)
    truth = Truth([s.truth_url for s in stacks])
    truth.start()
    killed = {}
    try:
        for s in stacks:
            s.start_all()
        proc = _fleet(stacks, path, tmp_path / "fleet.json", "--dead-after", "15")
        if kill_after is not None:
            killed = _kill_when(stacks[1], kill_after, proc)
        out, _ = proc.communicate(timeout=900)
    finally:
        truth.running = False
        codes = [s.stop_all() for s in stacks]
    assert proc.returncode == 0, out[-2000:] + (tmp_path / "fleet.log").read_text()[-3000:]
    res = json.loads((tmp_path / "fleet.json").read_text())
    return lay, path, stacks, truth, res, killed, codes


def _kill_when(stack, n, proc):
    """kill -9 the stack's rmmt_daq once its dataset has ``n`` samples."""
    while proc.poll() is None:
        try:
            k = sqlite3.connect(stack.dataset, timeout=1).execute("SELECT COUNT(*) FROM samples").fetchone()[0]
        except sqlite3.Error:
            k = 0
        if k >= n:
            stack.children["rmmt_daq"].kill9()
            return {"samples": k}
        time.sleep(0.2)
    return {}


def test_two_scanners_finish_without_conflict_and_merge_every_tile_once(tmp_path, udpm_url):
    lay, path, stacks, truth, res, _, codes = _run(tmp_path, udpm_url)
    assert res["ok"] and not res["dead"]
    free = lay.free_tiles()
    parts = [p["tiles"] for p in res["parts"]]
    assert sum(parts) == len(free) and min(parts) > 0.4 * len(free)
    clearance, sep = _truth_checks(truth, lay)
    assert sep >= 2, f"the carts were on neighbouring tiles (ground truth: {sep})"
    assert clearance > 0.0
    for s, p in zip(stacks, res["parts"]):
        rows, agree = _true_tiles_agree(s)
        assert agree and len(rows) == p["tiles"]
    assert all(c["rmmt_daq"] == 0 for c in codes)
    m, cur, db = _merge(tmp_path, stacks, path)
    assert sorted(cur) == sorted(free)                       # every tile exactly once
    assert len(cur) == len(set(cur)) == db.execute("SELECT COUNT(*) FROM samples").fetchone()[0]
    assert m["missing"] == [] and m["duplicates"] == [] and m["integrity"] == "ok"
    assert db.execute("SELECT COUNT(*) FROM readings").fetchone()[0] == 72 * len(free)
    scans = [n for (n,) in db.execute("SELECT name FROM scans ORDER BY id")]
    assert scans == ["twin-auto@R0", "twin-auto@R1"]


def test_a_scanner_killed_mid_scan_has_its_tiles_done_by_the_other(tmp_path, udpm_url):
    lay, path, stacks, truth, res, killed, _ = _run(tmp_path, udpm_url, kill_after=12)
    assert killed, "the scan ended before the kill"
    assert list(res["dead"]) == ["1"]
    moved = res["reassigned"][0]["tiles"]
    assert moved > 5                                          # its remaining tiles ...
    r0 = res["scanners"]["0"]
    lost = len(res["under_parked"]) + len(res["out_of_reach"])   # by the dead cart
    assert r0["ok"] and r0["acquired"] >= res["parts"][0]["tiles"] + moved - lost
    clearance, sep = _truth_checks(truth, lay)                # ... done by the other, safely
    assert sep >= 2 and clearance > 0.0
    rows1, agree1 = _true_tiles_agree(stacks[1])
    rows0, agree0 = _true_tiles_agree(stacks[0])
    assert agree0 and agree1 and len(rows1) >= 12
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


def test_demo_with_two_scanners_end_to_end(tmp_path, udpm_url, py_env):
    """make demo-rmmt DEMO_ARGS="--scanners 2" at small scale: two stacks, the fleet, the
    merge, the maps and the report of the merged dataset, the summary's time and map error."""
    lay, path, _ = _room(tmp_path)
    out = tmp_path / "demo"
    res = subprocess.run([sys.executable, "-m", "sim.rmmt.demo", "--layout", str(path), "--scanners",
                          "2", "--out", str(out), "--time-scale", str(SCALE), "--no-console"],
                         capture_output=True, text=True, env=py_env, timeout=900)
    assert res.returncode == 0, res.stdout[-3000:] + res.stderr[-3000:]
    s = json.loads((out / "summary.json").read_text())
    n = len(lay.free_tiles())
    assert s["mode"] == "fleet" and s["scanners"] == 2 and s["samples"] == n
    assert s["merge"]["tiles"] == n and s["merge"]["missing_names"] == [] and not s["dead"]
    assert [c["robot_id"] for c in s["carts"]] == [0, 1]
    assert all(c["true_tile_agrees"] == c["samples"] > 0.4 * n for c in s["carts"])
    assert 0 < s["floor_min"] < s["simulated_min"] and s["manual_cart_min"] == 60.0
    me = s["map_error"]["estimated"]["vs_air"]
    assert me["tiles"] == len(maperror_inlets(lay)) and len(me["levels"]) == 8
    assert "2 scanners" in res.stdout and "per level" in res.stdout
    assert len(list((out / "maps").glob("level_*.png"))) == 8
    rep = json.loads((out / "report" / "report.json").read_text())
    assert rep["dataset"]["tiles"] == n


def maperror_inlets(lay):
    from sim.rmmt.maperror import inlet_tiles
    return inlet_tiles(lay)
