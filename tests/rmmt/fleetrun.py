"""Two scanners in one room through the real processes, on one simulated clock (the
helpers of tests/rmmt/test_multi_fleet*.py): two Stacks (sim.arcos, sim.rmmt,
onboard.arcosd, onboard.rmmt_daq each; robot ids 0 and 1, their own ptys, box, data board
and dataset, their own ground-truth bus) following one ``sim.clock`` master
(:class:`sim.rmmt.procs.SharedClock`, eight participants), ``python -m host.rmmt fleet
--time-source bus`` as a process, then ``python -m host.rmmt merge``; what the
simulators' ground truth says (SIM_GROUND_TRUTH of each sim.arcos, the true tile of every
box scan in sim.rmmt's report)."""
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
from sim.rmmt.procs import REPO, Stack, truth_url

BUS_SCALE = 20.0                    # at most x20: the master goes only as fast as all keep up
#: conflicts, reassignment and coverage are what these tests are about, not the dwell at
#: each tile: 0.5 s of settle and of trigger instead of the demo's 1.5 and 2 (the box counts
#: a trigger of 50 ms; tests/rmmt/test_rmmt_scan.py checks the thesis's timing): a quarter
#: less simulated time per cart
SETTLE = TRIGGER = 0.5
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


def bodies(x, y, th):
    return (x + OFFSET * math.cos(th), y + OFFSET * math.sin(th)), (x, y)    # cart, robot


def truth_checks(truth, lay):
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
        for pa, ra in zip(bodies(*row[1:]), (CART_R, ROBOT_R)):
            for pb, rb in zip(bodies(*b[j, 1:]), (CART_R, ROBOT_R)):
                clearance = min(clearance, math.dist(pa, pb) - ra - rb)
                ta = (math.floor(pa[0] / m), math.floor(pa[1] / m))
                tb = (math.floor(pb[0] / m), math.floor(pb[1] / m))
                sep = min(sep, max(abs(ta[0] - tb[0]), abs(ta[1] - tb[1])))
    assert pairs > 100
    return clearance, sep


def room(tmp_path):
    lay = rooms.rack_room(*ROOM, top=2, name="twin")
    path = tmp_path / "twin.layout"
    path.write_text(L.to_text(lay))
    lay = L.load(path)
    ny = lay.free_array().shape[0]
    starts = [(c, ny - 1 - r, 90 * k) for (r, c), k in split.fleet_starts(lay.free_array(), 2)]
    return lay, path, starts


def stacks(tmp_path, lay, path, starts, base_url, clock):
    key = tmp_path / "fleet.key"
    auth.write_keyring(key, auth.Keyring(key, {1: os.urandom(auth.KEY_BYTES)}, 1))
    env = dict(os.environ, MROBOT_KEY_FILE=str(key))
    return [Stack(tmp_path / f"r{i}", lay, path, st, robot_id=i, seed=4 + i, env=env, clock=clock,
                  truth_url=truth_url(base_url, i), daq_args=["--settle", SETTLE, "--trigger", TRIGGER])
            for i, st in enumerate(starts)]


def fleet(stacks, path, out, *extra):
    argv = [sys.executable, "-m", "host.rmmt", "fleet", str(path), "--robot", "0", "--robot", "1",
            "--settle", str(SETTLE), "--trigger", str(TRIGGER), "--json", str(out), "--ready-timeout", "60",
            *stacks[0].time_args(), *extra]
    return subprocess.Popen(argv, env=stacks[0].env, cwd=REPO, stdout=subprocess.PIPE,
                            stderr=open(out.with_suffix(".log"), "w"), text=True)


def true_tiles_agree(out):
    db = sqlite3.connect(out / "scan.sqlite")
    rows = db.execute("SELECT box_scan, tile_x, tile_y FROM samples").fetchall()
    reports = {r["scan"]: r for r in map(json.loads, (out / "sim_report.jsonl").read_text()
                                         .splitlines())}
    return rows, all(reports[s]["true_tile"] == [x, y] for s, x, y in rows)


def merge(tmp_path, stacks, path):
    merged = tmp_path / "merged.sqlite"
    res = subprocess.run([sys.executable, "-m", "host.rmmt", "merge", str(merged),
                          *[str(s.dataset) for s in stacks], "--layout", str(path),
                          "--json", str(tmp_path / "merge.json")],
                         capture_output=True, text=True, env=stacks[0].env, cwd=REPO)
    assert res.returncode == 0, res.stdout + res.stderr
    db = sqlite3.connect(merged)
    cur = db.execute("SELECT tile_x, tile_y FROM current_samples").fetchall()
    return json.loads((tmp_path / "merge.json").read_text()), cur, db


def kill_when(stack, n, proc, clock):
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


def check_fleet_run(res, lay, truth):
    """What the fleet reports and the ground truth say of a run without deaths."""
    assert res["ok"] and not res["dead"]
    free = lay.free_tiles()
    parts = [p["tiles"] for p in res["parts"]]
    assert sum(parts) == len(free) and min(parts) > 0.4 * len(free)
    # the room makes them meet: the gate held one back for the other at least once
    assert sum(res["gate_waits"].values()) >= 1, res["gate_waits"]
    clearance, sep = truth_checks(truth, lay)
    assert sep >= 2, f"the carts were on neighbouring tiles (ground truth: {sep})"
    assert clearance > 0.0


def maperror_inlets(lay):
    from sim.rmmt.maperror import inlet_tiles
    return inlet_tiles(lay)
