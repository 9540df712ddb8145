"""The Scanner page in a real browser (Debian's headless Chromium via Playwright) on the
simulated RMMT stack in the isolated network: sim.arcos (the PatrolBot towing the
cart), sim.rmmt (box, board, thermal field), onboard.arcosd, onboard.rmmt_daq, the
simulated camera and the console. The four processes of the stack follow the
simulated clock (``sim.clock``, lock-step: a loaded machine makes the run slower, not
different); the console follows it too (its stamps and the ages of what the cart
reports, docs/console.md); the camera simulator and the browser run in wall time. The
test types the thesis's keys and checks against the simulator's ground truth (timed on
the simulated clock) that the cart moves a tile, that the samples arrive on the page,
the camera's frames show, a gamepad drives the cart, a watcher is refused, and that
closing the controlling page stops the cart (dead-man). The page-side checks wait for
what the page shows. One browser for the module, a fresh context per test.
Screenshots go to the test's tmp dir."""
from __future__ import annotations

import json
import math
import subprocess
import sys
import urllib.request
from pathlib import Path

import lcmtypes
import pytest

from console_browser import (TOKEN, CommandObserver, GroundTruth, browser, context, free_port,
                             open_page, require_isolation, wait_js, wait_until, write_token)
from mrobot_common import layout as L
from sim.rmmt.procs import Stack

REPO = Path(__file__).resolve().parents[2]
LAB = REPO / "layouts" / "lab.layout"
SCALE = 3.0         # at most x3 of the wall clock (the page's actions run in wall time)
OFFSET = -0.75
#: page-side waits (milliseconds, wall): what the page shows, on a loaded machine's browser
UI_MS = 60000
#: waits for the simulation (a move, a sample): simulated seconds at whatever pace the load allows
SIM_MS = 90000
#: the pages' dead-man (wall seconds of silence): a browser starved on a loaded machine
#: missed heartbeats for 3 s; the dead-man tested here is the closed page's, at once
DEADMAN_S = "20"
#: after the console's CMD_STOP, the cart brakes within this (simulated s: the daemon's and
#: arcosd's reaction, measured 0.01-0.02 s, and the firmware's next cycles) ...
REACT_S = 0.4
#: ... at least this hard (m/s^2; the firmware's TransDecel is 0.3, its velocity loop lags)
DECEL_MPS2 = 0.25
#: the daemon's dwell at a tile (the thesis's 3 s settle and 2 s trigger: 5 simulated s a
#: sample, 2.5 wall s at x2): the page shows samples as they come, whatever the dwell
DWELL = ["--settle", "0.5", "--trigger", "0.5"]


class CartTruth(GroundTruth):
    """The cart's true tile and speed from SIM_GROUND_TRUTH (robot 0)."""

    def __init__(self, lay, clock):
        self.lay = lay
        self.pose = None
        #: the console's CMD_STOPs to the cart as they went out: their own stamps (s)
        self.stops: list[float] = []
        super().__init__(clock=clock)

    def subscribe(self, lc):
        lc.subscribe("R0_RMMT_CMD", self._on_cmd)

    def _on_cmd(self, ch, data):
        m = lcmtypes.rmmt_cmd_t.decode(data)
        if m.command == m.CMD_STOP:
            self.stops.append(m.utime / 1e6)

    def speed_after_stop(self, n_before: int, until_s: float = 3.0):
        """The cart's fastest true speed after it should be at rest, until ``until_s`` after
        the first CMD_STOP the console sent after ``n_before`` of them. At rest: the
        reaction, then braking from its speed at the stop at :data:`DECEL_MPS2` (a page
        closed later in a move stops a faster cart). The times are stamps of the simulated
        clock, so neither the page's wall time nor this thread's lag moves them."""
        wait_until(lambda: len(self.stops) > n_before, UI_MS / 1000, "the console's CMD_STOP")
        t = self.stops[n_before]
        v0 = self.max_speed_stamped(t - 0.2, t + REACT_S)
        at_rest = REACT_S + v0 / DECEL_MPS2
        assert at_rest < until_s - 0.5, f"the cart was at {v0:.3f} m/s at the stop"
        v = self.max_speed_stamped(t + at_rest, t + until_s)
        print(f"max ground-truth speed {at_rest:.2f}-{until_s} s after the CMD_STOP (at "
              f"{v0:.3f} m/s then): {v:.4f} m/s")
        return v

    def record(self, m):
        self.pose = (m.x_m[0], m.y_m[0], m.theta_rad[0])

    def speed(self, m):
        return abs(m.v_mps[0])

    def tile(self):
        x, y, th = self.pose
        return self.lay.tile_at(x + OFFSET * math.cos(th), y + OFFSET * math.sin(th))


def _half_camera(path: Path) -> Path:
    """The thesis camera at half its resolution (320 x 240, the same field of view): the
    page shows its frames as it shows any camera's, and the simulator renders each in
    21 ms instead of 54 (at 4 frames a wall second, the module's costliest process)."""
    from host.localizer import intrinsics as im
    t = im.THESIS_INTRINSICS
    d = im.to_dict(t)
    for k in ("fc", "cc", "fc_error", "cc_error"):
        d[k] = [v / 2 for v in d[k]]
    d.update(width=t.width // 2, height=t.height // 2, id=t.id + "-half")
    path.write_text(json.dumps(d))
    return path


@pytest.fixture(scope="module")
def scanner(tmp_path_factory):
    require_isolation("the stack")
    d = tmp_path_factory.mktemp("scanner")
    lay = L.load(LAB)
    stack = Stack(d, lay, LAB, lay.start, scale=SCALE, seed=1, sim_args=["--open-sensors", "13"],
                  daq_args=DWELL, time_source="bus")
    procs = []
    truth = clock = None
    try:
        stack.start_all()
        clock = stack.clock("test@scanner")
        truth = CartTruth(lay, clock)
        env = stack.env                      # PYTHONPATH and the simulated clock
        port = free_port()
        token = write_token(d / "console.token")

        def start_console():
            return subprocess.Popen(
                [sys.executable, "-m", "host.console", "--port", str(port), "--layout", str(LAB),
                 "--scanner", "0", "--deadman-timeout", DEADMAN_S, "--token-file", str(token)],
                env=env, cwd=REPO, stdout=subprocess.DEVNULL, stderr=open(d / "console.log", "a"))
        procs.append(start_console())
        procs.append(subprocess.Popen(
            [sys.executable, "-m", "sim.camera", "publish", "--robot-id", "0", "--rate", "4",
             "--intrinsics", str(_half_camera(d / "camera_half.json"))],
            env=env, cwd=REPO, stdout=subprocess.DEVNULL, stderr=open(d / "camera.log", "w")))

        def ready():
            try:
                with urllib.request.urlopen(f"http://127.0.0.1:{port}/api/scanner", timeout=2) as r:
                    j = json.loads(r.read())
            except OSError:
                return None
            c = j["carts"].get("0")
            return j if c and c["status"] and c["status"]["ready"] and j["camera"].get("0") else None
        wait_until(ready, 180, "the cart's daemon ready and camera frames in the console")
        wait_until(lambda: truth.pose is not None, UI_MS / 1000, "ground truth")
        yield {"url": f"http://127.0.0.1:{port}/scanner?token={TOKEN}", "port": port, "dir": d,
               "truth": truth, "stack": stack, "lay": lay, "procs": procs, "clock": clock,
               "start_console": start_console, "api": lambda: _api(port)}
    finally:
        if truth is not None:
            truth.close()
        if clock is not None:
            clock.close()
        for p in procs:
            p.terminate()
            try:
                p.wait(10)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()
        stack.stop_all()


@pytest.fixture(scope="module")
def chrome():
    with browser() as b:
        yield b


def _api(port):
    with urllib.request.urlopen(f"http://127.0.0.1:{port}/api/scanner", timeout=2) as r:
        return json.loads(r.read())


def _open(ctx, url):
    page = open_page(ctx, url, "window.scannerStats && scannerStats.snapshots > 2", UI_MS)
    wait_js(page, "document.getElementById('robot').value === '0'", timeout=UI_MS)
    return page


def _status(page, key):
    return page.eval_on_selector(f"#status tr[data-key='{key}'] td:nth-child(2)", "e => e.textContent")


def test_keys_move_the_cart_samples_arrive_and_the_dead_man_stops_it(scanner, chrome):
    truth = scanner["truth"]
    with context(chrome, timeout_ms=UI_MS) as ctx:
        a = _open(ctx, scanner["url"])
        a.click("#take-control")
        a.wait_for_selector("#control-status.mine", timeout=UI_MS)
        a.fill("#scan-name", "browser")
        a.click("button[data-cmd='start']")
        wait_js(a, "document.querySelector(\"#status tr[data-key='scan'] td:nth-child(2)\")"
                   ".textContent === 'browser'", timeout=UI_MS)
        a.click("button[data-cmd='acquire']")
        wait_js(a, "scannerStats.samples >= 1", timeout=SIM_MS)
        assert truth.tile() == (2, 2)
        # the thesis's key: f = one tile forward and acquire
        a.keyboard.press("f")
        wait_js(a, "scannerStats.samples >= 2", timeout=SIM_MS)
        assert truth.tile() == (3, 2)                          # the simulated cart moved a tile
        assert _status(a, "tile").startswith("D3 (3, 2) heading 0")
        # l = turn 90 deg in the tile; an arrow = a nudge
        a.keyboard.press("l")
        wait_js(a, "document.querySelector(\"#status tr[data-key='tile'] td:nth-child(2)\")"
                   ".textContent.includes('heading 90')", timeout=SIM_MS)
        assert truth.tile() == (3, 2)
        a.keyboard.press("ArrowRight")
        wait_js(a, "scannerStats.sent.includes('nudge-right')", timeout=UI_MS)
        # the camera's frames in the vision window
        wait_js(a, "document.getElementById('video').naturalWidth > 0", timeout=UI_MS)
        # a gamepad: button A = f (the page polls the Gamepad API; here a pad is handed in)
        wait_js(a, "document.querySelector(\"#status tr[data-key='running'] td:nth-child(2)\")"
                   ".textContent === '-'", timeout=SIM_MS)
        a.evaluate("scannerGamepad.poll([{id: 'test pad', connected: true, axes: [0, 0], "
                   "buttons: [{pressed: true, value: 1}]}], 1e9)")
        a.evaluate("scannerGamepad.poll([{id: 'test pad', connected: true, axes: [0, 0], "
                   "buttons: [{pressed: true, value: 1}]}], 1e9 + 100)")       # held: once
        wait_js(a, "scannerStats.samples >= 3", timeout=SIM_MS)
        assert truth.tile() == (3, 3)
        assert a.evaluate("scannerStats.sent.filter(c => c === 'forward').length") == 2
        wait_js(a, "scannerStats.draws > 5", timeout=UI_MS)
        a.screenshot(path=str(scanner["dir"] / "scanner_page.png"), full_page=True)
        assert (scanner["dir"] / "scanner_page.png").stat().st_size > 30000
        # a second page watches: refused, the keys do nothing
        b = _open(ctx, scanner["url"])
        wait_js(b, "document.getElementById('control-status').textContent.startsWith('watching (')",
                timeout=UI_MS)
        b.click("#take-control")
        wait_js(b, "scannerStats.lastReply && scannerStats.lastReply.ok === false", timeout=UI_MS)
        b.keyboard.press("f")
        wait_js(b, "scannerStats.lastReply.text.includes('take control')", timeout=UI_MS)
        b.screenshot(path=str(scanner["dir"] / "scanner_watcher.png"), full_page=True)
        # dead-man: the controlling page goes away while the cart moves (b: back to (3, 2);
        # (3, 4) ahead is a rack, which the daemon refuses)
        a.keyboard.press("b")
        wait_until(truth.moving, UI_MS / 1000, "the cart moving")
        n_stops = len(truth.stops)
        a.close()
        wait_js(b, "[...document.querySelectorAll('#events li')].some(li => "
                   "li.textContent.includes('dead-man'))", timeout=UI_MS)
        wait_js(b, "document.querySelector(\"#status tr[data-key='scan'] td:nth-child(2)\")"
                   ".textContent === '(none open)'", timeout=UI_MS)
        assert truth.speed_after_stop(n_stops) < 0.01
        b.screenshot(path=str(scanner["dir"] / "scanner_dead_man.png"), full_page=True)
        assert a.errors == [] and b.errors == []


def _events(page):
    return page.inner_text("#events")


def _free_move(scanner):
    """The key (f or b) whose tile ahead is free floor from where the cart stands, and the
    key that comes back."""
    st = scanner["api"]()["carts"]["0"]["status"]
    x, y = st["tile"]
    dx, dy = {0: (1, 0), 90: (0, 1), 180: (-1, 0), 270: (0, -1)}[st["heading_deg"] % 360]
    if scanner["lay"].is_free(x + dx, y + dy):
        return "f", "b"
    assert scanner["lay"].is_free(x - dx, y - dy), st
    return "b", "f"


def _controlling_page(ctx, scanner):
    a = _open(ctx, scanner["url"])
    a.click("#take-control")
    a.wait_for_selector("#control-status.mine", timeout=UI_MS)
    return a


def test_a_refusal_of_the_daemon_is_shown_in_words_with_what_to_do(scanner, chrome):
    """After the first test the scan is closed (the dead-man stopped it)."""
    with context(chrome, timeout_ms=UI_MS) as ctx:
        a = _controlling_page(ctx, scanner)
        wait_js(a, "document.querySelector(\"#status tr[data-key='scan'] td:nth-child(2)\")"
                   ".textContent === '(none open)'", timeout=UI_MS)
        a.keyboard.press("f")               # before a scan is open: the daemon refuses
        wait_js(a, "document.getElementById('events').textContent"
                   ".includes('no scan open: press Start scan')", timeout=UI_MS)
        assert "R0 refused forward" in _events(a)
        a.click("#release-control")
        assert a.errors == []


def test_keys_with_ctrl_alt_or_meta_do_not_move_the_cart(scanner, chrome):
    observer = CommandObserver()            # what the console sends the cart, on the bus
    try:
        with context(chrome, timeout_ms=UI_MS) as ctx:
            a = _controlling_page(ctx, scanner)
            sent, before = a.evaluate("scannerStats.sent.length"), observer.rmmt()
            for k in ("Control+f", "Control+b", "Alt+l", "Meta+f", "Control+ArrowUp"):
                a.keyboard.press(k)
            # the same page's plain key does send; the page handles keys in order, so once
            # it has sent this one, the ones before it sent nothing
            a.keyboard.press("ArrowLeft")
            wait_js(a, f"scannerStats.sent.length >= {sent + 1}", timeout=UI_MS)
            assert a.evaluate(f"scannerStats.sent.slice({sent})") == ["nudge-left"]
            # and what went out to the cart is that nudge alone (the cart's ground truth
            # cannot tell: the nudge itself may carry it onto the next tile)
            wait_until(lambda: observer.rmmt() > before, UI_MS / 1000, "the nudge on the bus")
            assert [c for _, _, c in observer.scanner[before:]] == [lcmtypes.rmmt_cmd_t.CMD_NUDGE_LEFT]
            a.click("#release-control")
            assert a.errors == []
    finally:
        observer.close()


def test_releasing_control_mid_move_stops_the_cart_and_drops_its_queue(scanner, chrome):
    truth = scanner["truth"]
    with context(chrome, timeout_ms=UI_MS) as ctx:
        a = _controlling_page(ctx, scanner)
        a.fill("#scan-name", "release")
        a.click("button[data-cmd='start']")
        wait_js(a, "document.querySelector(\"#status tr[data-key='scan'] td:nth-child(2)\")"
                   ".textContent === 'release'", timeout=UI_MS)
        wait_js(a, "document.querySelector(\"#status tr[data-key='running'] td:nth-child(2)\")"
                   ".textContent === '-'", timeout=SIM_MS)
        go, back = _free_move(scanner)
        a.keyboard.press(go)
        a.keyboard.press(back)                                  # queued behind it
        wait_until(truth.moving, UI_MS / 1000, "the cart moving")
        n_stops = len(truth.stops)
        a.click("#release-control")
        wait_js(a, "document.getElementById('events').textContent"
                   ".includes('released scanner:R0: stopping the cart')", timeout=UI_MS)
        # the queued move must not start either: at rest until 4 s after the stop
        assert truth.speed_after_stop(n_stops, until_s=4.0) < 0.01
        st = scanner["api"]()["carts"]["0"]["status"]
        assert st["queue"] == 0 and st["current"] is None, st
        assert "released scanner:R0: stopping the cart" in _events(a)
        a.screenshot(path=str(scanner["dir"] / "scanner_release.png"), full_page=True)
        assert a.errors == []


def test_a_console_restart_greys_the_page_then_it_resynchronises(scanner, chrome):
    procs = scanner["procs"]
    with context(chrome, timeout_ms=UI_MS) as ctx:
        a = _open(ctx, scanner["url"])
        n = len(scanner["api"]()["samples"]["0"])
        assert n >= 3
        wait_js(a, f"scannerStats.samples >= {n}", timeout=UI_MS)
        wait_js(a, "document.getElementById('video').naturalWidth > 0", timeout=UI_MS)
        a.click("#take-control")                                # the holder's page ...
        a.wait_for_selector("#control-status.mine", timeout=UI_MS)
        procs[0].kill()                                         # ... when the console dies
        procs[0].wait()
        wait_js(a, "document.body.classList.contains('offline')", timeout=UI_MS)
        wait_js(a, "document.querySelector(\"#status tr[data-key='state'] td:nth-child(2)\")"
                   ".className === 'stale'", timeout=UI_MS)
        ctl = a.inner_text("#control-status")            # never "someone else has control"
        assert "disconnected" in ctl and "has control" not in ctl, ctl
        for sel in ("#stop", "#take-control", "button[data-cmd='forward']", "#auto-start"):
            assert a.is_disabled(sel), sel
        wait_js(a, "document.getElementById('vision').classList.contains('stale')",
                timeout=UI_MS)                  # its age passes the limit too
        age = _status(a, "status age")                          # the age keeps growing
        wait_js(a, "parseFloat(document.querySelector(\"#status tr[data-key='status age'] "
                   f"td:nth-child(2)\").textContent) > parseFloat({json.dumps(age)})", timeout=UI_MS)
        a.screenshot(path=str(scanner["dir"] / "scanner_disconnected.png"), full_page=True)
        # the console comes back: events (numbered from 1 again), samples, video
        procs[0] = scanner["start_console"]()
        wait_js(a, "!document.body.classList.contains('offline')", timeout=SIM_MS)
        wait_js(a, "document.getElementById('events').textContent.includes('console restarted')",
                timeout=UI_MS)
        assert "mine" not in a.eval_on_selector("#control-status", "e => e.className")
        a.click("#take-control")
        wait_js(a, "document.getElementById('events').textContent"
                   ".includes('took control of scanner:R0')", timeout=UI_MS)
        wait_js(a, f"(st.samples[0] || []).length >= {n}", timeout=UI_MS)
        assert "samples from the dataset" in (scanner["api"]()["carts"]["0"]["history"] or "")
        wait_until(lambda: scanner["api"]()["mjpeg_streams"] >= 1, UI_MS / 1000,
                   "the video stream reopened")
        wait_js(a, "document.getElementById('video').naturalWidth > 0", timeout=UI_MS)
        assert not a.is_disabled("#stop")
        a.click("#release-control")
        a.screenshot(path=str(scanner["dir"] / "scanner_reconnected.png"), full_page=True)
        assert a.errors == []
