"""The Scanner page with two real carts, in headless Chromium: one ``sim.arcos`` with two
PatrolBots each towing a cart, a ``sim.rmmt`` per cart (its own box, board and thermal
field, pulled by its robot of SIM_GROUND_TRUTH), ``onboard.arcosd`` and
``onboard.rmmt_daq`` per robot (robot ids 0 and 1, one key), and the console, on the lab
layout in the isolated network. The seven processes of the two carts follow one
simulated clock (a ``sim.clock`` master started first, lock-step: a loaded machine makes
the run slower, not different), the console follows it too; the page-side checks wait
for what the page shows.

The page draws both carts at the tiles their daemons report, a panel each; control taken
of R1 drives R1 a tile (the simulator's ground truth moves robot 1, robot 0 stays) and its
sample reaches the map; R0's daemon killed: R0 greys on the map and in its panel while R1
stays live. The page's screenshot is ``scanner_carts_stack.png`` in the test's tmp dir
(``docs/img/console_scanner_carts.png`` is one of them)."""
from __future__ import annotations

import json
import math
import os
import secrets
import subprocess
import sys
import urllib.request
from pathlib import Path

from console_browser import (TOKEN, GroundTruth, chromium, free_port, open_page, require_isolation,
                             wait_js, wait_until, write_token)
from mrobot_common import auth
from mrobot_common import layout as L
from mrobot_common.simtime import bus_env
from sim.rmmt.obstacles import CART_CONTACT_M
from sim.rmmt.procs import Child, robot_start

REPO = Path(__file__).resolve().parents[2]
LAB = REPO / "layouts" / "lab.layout"
# at most x3 of the wall clock: the page's actions run in wall time, and the idle
# stack's simulated seconds cost CPU
SCALE = 3.0
#: the processes that hold the simulated clock: sim.arcos, and per cart sim.rmmt, arcosd, rmmt_daq
PARTICIPANTS = 1 + 3 * 2
OFFSET = -0.75
#: page-side waits (milliseconds, wall): what the page shows, on a loaded machine's browser
UI_MS = 60000
#: waits for the simulation (a move, a sample): simulated seconds at whatever pace the load allows
SIM_MS = 90000
#: the pages' dead-man (wall seconds of silence): a browser starved on a loaded machine
#: missed heartbeats for 3 s; the dead-man tested here is the closed page's, at once
DEADMAN_S = "20"
#: robot -> the tile its cart starts on and its heading
STARTS = {0: (2, 2, 0), 1: (8, 3, 180)}


class Truth(GroundTruth):
    """Each robot's true pose (SIM_GROUND_TRUTH), and the fastest robot per message."""

    def __init__(self):
        self.pose = {}
        self.v = {0: [], 1: []}
        super().__init__()

    def record(self, m):
        for i, rid in enumerate(m.robot_id):
            self.pose[rid] = (m.x_m[i], m.y_m[i], m.theta_rad[i])
            self.v.setdefault(rid, []).append(abs(m.v_mps[i]))

    def tile(self, lay, rid):
        x, y, th = self.pose[rid]
        return lay.tile_at(x + OFFSET * math.cos(th), y + OFFSET * math.sin(th))


def _py(module, *args):
    return [sys.executable, "-m", module, *map(str, args)]


def start_two_carts(d: Path, env: dict) -> dict:
    """The clock master, sim.arcos (two towing robots), then per robot sim.rmmt, arcosd and
    rmmt_daq; time starts once all seven have joined the clock."""
    lay = L.load(LAB)
    starts = ";".join(",".join(f"{v:.4f}" for v in robot_start(lay, s[:2], s[2], OFFSET))
                      for s in STARTS.values())
    kids = {"sim_clock": Child("sim_clock", _py(
        "sim.clock", "--scale", SCALE, "--participants", PARTICIPANTS,
        "--summary", d / "sim_clock_summary.json"), env, d, ready=True)}
    kids["sim_arcos"] = Child("sim_arcos", _py(
        "sim.arcos", "--robots", 2, "--models", "patrolbot", "--tcp-port", 0, "--no-pty",
        "--start", starts, "--startup-delay", 0, "--physics-hz", 50, "--ideal",
        f"--cart={OFFSET},{CART_CONTACT_M}"), env, d, ready=True)
    for rid, (x, y, h) in STARTS.items():
        out = d / f"r{rid}"
        out.mkdir(exist_ok=True)
        sim = kids[f"sim_rmmt{rid}"] = Child(f"sim_rmmt{rid}", _py(
            "sim.rmmt", "--layout", LAB, "--robot", rid, "--pty-dir", out / "pty",
            "--cart-offset", OFFSET, "--start-tile", f"{x},{y},{h}", "--seed", rid,
            "--open-sensors", 13), env, out, ready=True)
        ep = sim.info[0]
        kids[f"arcosd{rid}"] = Child(f"arcosd{rid}", _py(
            "onboard.arcosd", "--robot-id", rid, "--port", kids["sim_arcos"].info[rid]["url"]), env, out)
        kids[f"rmmt_daq{rid}"] = Child(f"rmmt_daq{rid}", _py(
            "onboard.rmmt_daq", "--robot-id", rid, "--box", ep["box"], "--dio", f"{ep['dio_url']}?fd=1",
            "--dataset", out / "scan.sqlite", "--layout", LAB, "--start-tile", f"{x},{y},{h}",
            "--cart-offset", OFFSET, "-v"), env, out)
    return kids


def _api(port):
    with urllib.request.urlopen(f"http://127.0.0.1:{port}/api/scanner", timeout=2) as r:
        return json.loads(r.read())


def _panel(page, rid, key):
    return page.eval_on_selector(f"#carts .cartpanel[data-robot='{rid}'] tr[data-key='{key}'] td:nth-child(2)",
                                 "e => e.textContent")


def _drawn(page):
    return {d["id"]: d for d in page.evaluate("window.heatmapStats.carts || []")}


def test_two_real_carts_on_the_page_one_driven_one_silenced(tmp_path):
    require_isolation("the stack")
    lay = L.load(LAB)
    key = tmp_path / "stack.key"
    auth.write_keyring(key, auth.Keyring(key, {1: secrets.token_bytes(auth.KEY_BYTES)}, 1))
    env = bus_env()
    env.update(MROBOT_KEY_FILE=str(key), PYTHONUNBUFFERED="1",
               PYTHONPATH=str(REPO) + os.pathsep + env.get("PYTHONPATH", ""))
    kids, console, truth = {}, None, None
    try:
        kids = start_two_carts(tmp_path, env)
        port = free_port()
        console = subprocess.Popen(
            _py("host.console", "--port", port, "--layout", LAB, "--scanner", 0, "--scanner", 1,
                "--deadman-timeout", DEADMAN_S, "--token-file", write_token(tmp_path / "console.token")),
            env=env, cwd=REPO, stdout=subprocess.DEVNULL, stderr=open(tmp_path / "console.log", "w"))
        truth = Truth()

        def ready():
            c = _api(port)["carts"]
            return all(c.get(str(r), {}).get("status") and c[str(r)]["status"]["ready"] for r in STARTS)
        wait_until(ready, 180, "both carts' daemons ready in the console")
        wait_until(lambda: len(truth.pose) == 2, UI_MS / 1000, "both robots' ground truth")
        with chromium(viewport=(1400, 1000)) as ctx:
            ctx.set_default_timeout(UI_MS)
            page = open_page(ctx, f"http://127.0.0.1:{port}/scanner?token={TOKEN}",
                             "window.scannerStats && document.querySelectorAll('#carts .cartpanel').length === 2",
                             UI_MS)
            wait_until(lambda: len(_drawn(page)) == 2 and all(d["tile"] for d in _drawn(page).values()),
                       UI_MS / 1000, "both carts drawn")
            for rid, (x, y, h) in STARTS.items():
                d = _drawn(page)[rid]
                assert tuple(d["tile"]) == (x, y) and d["heading_deg"] % 360 == h, d
                assert _panel(page, rid, "tile").startswith(f"{L.tile_name(x, y)} ({x}, {y}) heading {h}")
                assert _panel(page, rid, "links").startswith("box up, DIO up, ARCOS up"), _panel(page, rid, "links")
                assert truth.tile(lay, rid) == (x, y)
            # control of R1: a scan, acquire, one tile forward (heading 180: to (7, 3))
            page.click("#carts .cartpanel[data-robot='1']")
            page.click("#take-control")
            wait_js(page, "document.getElementById('control-status').textContent === 'you control R1'",
                    timeout=UI_MS)
            page.fill("#scan-name", "two-carts")
            page.click("button[data-cmd='start']")
            wait_js(page, "document.querySelector(\"#status tr[data-key='scan'] td:nth-child(2)\")"
                          ".textContent === 'two-carts'", timeout=UI_MS)
            page.click("button[data-cmd='acquire']")
            wait_js(page, "(st.samples[1] || []).length >= 1", timeout=SIM_MS)
            n0 = len(truth.v[0])
            page.keyboard.press("f")
            wait_js(page, "(st.samples[1] || []).length >= 2", timeout=SIM_MS)
            assert truth.tile(lay, 1) == (7, 3)
            assert truth.tile(lay, 0) == STARTS[0][:2]
            assert max(truth.v[0][n0:]) < 0.01, "robot 0 moved while only R1 was driven"
            wait_until(lambda: tuple(_drawn(page)[1]["tile"]) == (7, 3), UI_MS / 1000, "R1 drawn on (7, 3)")
            assert tuple(_drawn(page)[0]["tile"]) == STARTS[0][:2]
            assert not _api(port)["samples"].get("0")                # R0 scanned nothing
            # the progress comes with R1's next status, which may follow its sample
            wait_until(lambda: _panel(page, 1, "progress").startswith("2 / "), UI_MS / 1000,
                       "R1's panel at 2 tiles")
            page.click("#release-control")
            wait_js(page, "document.getElementById('events').textContent"
                          ".includes('released scanner:R1')", timeout=UI_MS)
            page.screenshot(path=str(tmp_path / "scanner_carts_stack.png"))
            # R0's daemon dies: R0 grey on the map and in its panel, R1 live
            kids["rmmt_daq0"].kill9()
            wait_js(page, "/no status for [3-9] s/.test(document.querySelector(\"#carts "
                          ".cartpanel[data-robot='0'] tr[data-key='freshness'] td:nth-child(2)\")"
                          ".textContent)", timeout=UI_MS)
            assert "stale" in page.eval_on_selector("#carts .cartpanel[data-robot='0']", "e => e.className")
            assert "stale" not in page.eval_on_selector("#carts .cartpanel[data-robot='1']", "e => e.className")
            assert _panel(page, 1, "freshness") == "live"
            drawn = _drawn(page)
            assert drawn[0]["stale"] and not drawn[1]["stale"], drawn
            page.screenshot(path=str(tmp_path / "scanner_carts_stack_silent.png"))
            assert not page.errors, page.errors
    finally:
        if truth is not None:
            truth.close()
        if console is not None:
            console.terminate()
            try:
                console.wait(10)
            except subprocess.TimeoutExpired:
                console.kill()
                console.wait()
        for c in reversed(list(kids.values())):
            c.stop()
