"""The Scanner page with two carts at once, in a real browser (headless Chromium): a console
on the lab layout is fed the real LCM types of two acquisition daemons (``R0_*`` and
``R1_*`` status and tile samples, robot ids 0 and 1) from this test, in the isolated
network, and the test reads the page's DOM and canvas.

Both carts drawn at the tiles their status gives (each in its colour, with its id), both
panels (state, tile, progress n/N, links, freshness, refusals in words per cart), the
merged map (the hover names who scanned a tile), control taken of one cart sends
commands to that robot only, and a silenced cart greys on the map and in its panel
("no status for N s") while the other stays live."""
from __future__ import annotations

import math
import os
import threading
import time

import lcm

import lcmtypes
from console_browser import (TOKEN, CommandObserver, chromium, open_page, require_isolation,
                             wait_js, wait_until, write_token)
from feed import LAB, Feed, console

S = lcmtypes.rmmt_status_t
# R0 on D2 facing +x, its floor pose measured; R1 on I6 facing +y, pose not anchored
# (drawn at its tile's centre)
CARTS = {0: {"tile": (3, 1), "heading": 0, "pose": True, "registered": 5},
         1: {"tile": (8, 5), "heading": 90, "pose": False, "registered": 7}}
TILE_M = 0.6096


def _name(x, y):
    return f"{chr(65 + x)}{y + 1}"


def _status(rid, seq, rejected=0, reason=""):
    c = CARTS[rid]
    m = S()
    m.utime, m.seq, m.robot_id = int(time.time() * 1e6), seq, rid
    m.state, m.ready, m.mode = S.STATE_READY, True, S.MODE_NONE
    m.tile_x, m.tile_y = c["tile"]
    m.tile_id, m.heading_deg = _name(*c["tile"]), c["heading"]
    m.pose_known = c["pose"]
    m.cart_x_m, m.cart_y_m = ((v + 0.5) * TILE_M for v in c["tile"])
    m.cart_theta_rad = math.radians(c["heading"])
    m.tiles_registered, m.tiles_total, m.samples_recorded = c["registered"], 60, c["registered"]
    m.box_state = m.dio_state = m.robot_state = 2           # up
    m.layout_name = "lab"
    m.last_reject_seq, m.last_accepted_seq, m.last_aborted_seq = -1, -1, -1
    m.cmds_rejected, m.last_reject_reason = rejected, reason
    return m


class Daemons:
    """Two carts' status at 5 Hz on their own channels (what two rmmt_daq would send);
    ``silence(rid)`` stops one of them."""

    def __init__(self, url=None):
        self.lc = lcm.LCM(url or os.environ["LCM_DEFAULT_URL"])
        self.live = {0, 1}
        self.reject = {1: (1, "no scan open")}
        self.stop = False
        self.t = threading.Thread(target=self._run, daemon=True)
        self.t.start()

    def _run(self):
        seq = 0
        while not self.stop:
            seq += 1
            for rid in sorted(self.live):
                n, why = self.reject.get(rid, (0, ""))
                self.lc.publish(f"R{rid}_RMMT_STATUS", _status(rid, seq, n, why).encode())
            time.sleep(0.2)

    def silence(self, rid):
        self.live.discard(rid)

    def close(self):
        self.stop = True
        self.t.join(2)


def _panel(page, rid, key):
    return page.eval_on_selector(f"#carts .cartpanel[data-robot='{rid}'] tr[data-key='{key}'] td:nth-child(2)",
                                 "e => e.textContent")


def _pixel(page, x, y):
    return page.evaluate("""([x, y]) => Array.from(document.getElementById("floor").getContext("2d")
        .getImageData(Math.round(x), Math.round(y), 1, 1).data.slice(0, 3))""", [x, y])


def _rgb(h):
    return [int(h[i:i + 2], 16) for i in (1, 3, 5)]


def _drawn(page):
    return {d["id"]: d for d in page.evaluate("window.heatmapStats.carts || []")}


def _hover(page, x, y):
    box = page.locator("#floor").bounding_box()
    G = page.evaluate("window.heatmapStats.geometry")
    k = box["width"] / page.evaluate("document.getElementById('floor').width")
    page.mouse.move(box["x"] + (G["left"] + (x + 0.5) * G["tp"]) * k,
                    box["y"] + (G["top"] + (G["ny"] - y - 0.5) * G["tp"]) * k)
    page.wait_for_timeout(150)
    return page.inner_text("#hover")


def test_two_carts_drawn_with_their_panels_control_of_one_and_a_silent_one_greyed(tmp_path):
    require_isolation("the console")
    token = write_token(tmp_path / "console.token")
    feed = Feed()
    daemons = Daemons()
    observer = CommandObserver()
    try:
        with console(tmp_path, "--layout", str(LAB), "--token-file", str(token)) as url, \
                chromium(viewport=(1400, 1000)) as ctx:
            page = open_page(ctx, f"{url}/scanner?token={TOKEN}",
                             "window.scannerStats && document.querySelectorAll('#carts .cartpanel').length === 2",
                             20000)
            # every cart drawn at the tile its status gives, heading and colour its own
            wait_until(lambda: len(_drawn(page)) == 2 and all(d["tile"] for d in _drawn(page).values()),
                       10, "both carts drawn")
            drawn = _drawn(page)
            for rid, c in CARTS.items():
                d = drawn[rid]
                assert tuple(d["tile"]) == c["tile"] and d["heading_deg"] == c["heading"], d
                assert not d["stale"], d
                x, y = c["tile"]
                assert _panel(page, rid, "tile") == f"{_name(x, y)} ({x}, {y}) heading {c['heading']}°"
                assert _panel(page, rid, "progress") == f"{c['registered']} / 60 tiles"
                assert _panel(page, rid, "links") == "box up, DIO up, ARCOS ?"
                assert _panel(page, rid, "freshness") == "live"
            assert drawn[0]["colour"] != drawn[1]["colour"]
            tp = page.evaluate("window.heatmapStats.geometry.tp")
            for rid in CARTS:        # the cart's body, off its white heading line, in its colour
                x, y = drawn[rid]["at"]
                px = _pixel(page, x - 0.2 * tp, y + 0.2 * tp)
                assert math.dist(px, _rgb(drawn[rid]["colour"])) < 40, (rid, px, drawn[rid]["colour"])
            # refusals in words, per cart
            assert _panel(page, 1, "refused") == "1 refused; the last: no scan open: press Start scan"
            assert _panel(page, 0, "refused") == "none"
            # the merged map: each cart's tiles, and a tile both scanned (R1 the later)
            t0 = int(time.time() * 1e6)
            feed.sample(0, 3, 1, [22.0] * 8, utime=t0)
            feed.sample(1, 8, 5, [25.0] * 8, utime=t0 + 1)
            feed.sample(0, 5, 3, [21.0] * 8, utime=t0 + 2)
            feed.sample(1, 5, 3, [23.0] * 8, utime=t0 + 3)
            wait_until(lambda: page.evaluate("window.scannerStats.samples") >= 4, 10, "4 samples on the page")
            page.wait_for_timeout(300)
            assert "scanned by R0;" in _hover(page, 3, 1)
            assert "scanned by R1;" in _hover(page, 8, 5)
            both = _hover(page, 5, 3)
            assert "23.00 °C" in both and "scanned by R1 (also R0)" in both, both
            assert page.inner_text("#scale-text") == "4 samples (R0 2, R1 2)"
            page.mouse.move(0, 0)
            feed.truth({0: (2.0, 0.9, 0.0, 0.4), 1: (5.0, 3.0, math.pi / 2, 0.4)})
            wait_until(lambda: all(d["truth"] for d in _drawn(page).values()), 10, "both carts' truth drawn")
            drawn = _drawn(page)
            assert math.dist(drawn[0]["truth"], (1.25, 0.9)) < 1e-6
            assert math.dist(drawn[1]["truth"], (5.0, 2.25)) < 1e-3        # heading sent to 3 decimals
            # control of R1 only: its panel selected, the keys go to R1 and nowhere else
            page.click("#carts .cartpanel[data-robot='1']")
            wait_js(page, "document.getElementById('robot').value === '1'", timeout=5000)
            assert page.inner_text("#cmd-robot") == "R1"
            page.click("#take-control")
            wait_js(page, "document.getElementById('control-status').textContent === 'you control R1'",
                    timeout=5000)
            wait_js(page, "document.querySelector(\"#carts .cartpanel[data-robot='1'] "
                          "tr[data-key='control'] td:nth-child(2)\").textContent === 'you'",
                    timeout=5000)
            assert _panel(page, 0, "control") == "nobody"
            before = len(observer.scanner)
            page.keyboard.press("f")
            page.keyboard.press("l")
            wait_until(lambda: len(observer.scanner) >= before + 2, 10, "two commands on the bus")
            # the other cart: the page watches it, its keys are refused and nothing goes out
            page.select_option("#robot", "0")
            wait_js(page, "document.getElementById('control-status').textContent.startsWith('watching')",
                    timeout=5000)
            page.keyboard.press("f")
            wait_js(page, "scannerStats.lastReply && scannerStats.lastReply.text.includes("
                          "'take control of scanner:R0')", timeout=5000)
            page.select_option("#robot", "1")
            page.click("#release-control")              # release means stop: to R1
            wait_until(lambda: any(c == lcmtypes.rmmt_cmd_t.CMD_STOP for _, _, c in observer.scanner),
                       10, "the release's stop on the bus")
            time.sleep(0.5)
            channels = {ch for _, ch, _ in observer.scanner}
            assert channels == {"R1_RMMT_CMD"}, channels
            page.screenshot(path=str(tmp_path / "scanner_carts.png"), full_page=True)
            # R1 stops reporting: grey on the map and in its panel, R0 stays live
            daemons.silence(1)
            wait_js(page, "document.querySelector(\"#carts .cartpanel[data-robot='1']\")"
                          ".classList.contains('stale')", timeout=10000)
            wait_js(page, "/no status for [3-9] s/.test(document.querySelector(\"#carts "
                          ".cartpanel[data-robot='1'] tr[data-key='freshness'] td:nth-child(2)\")"
                          ".textContent)", timeout=15000)
            assert "stale" not in page.eval_on_selector("#carts .cartpanel[data-robot='0']", "e => e.className")
            assert _panel(page, 0, "freshness") == "live"
            wait_until(lambda: _drawn(page)[1]["stale"], 5, "R1 drawn stale")
            drawn = _drawn(page)
            assert not drawn[0]["stale"] and drawn[1]["colour"] == "#9e9e9e", drawn
            x, y = drawn[1]["at"]
            grey = _pixel(page, x - 0.2 * tp, y + 0.2 * tp)
            assert max(grey) - min(grey) < 30, grey             # no colour left: grey
            x, y = drawn[0]["at"]
            assert math.dist(_pixel(page, x - 0.2 * tp, y + 0.2 * tp), _rgb(drawn[0]["colour"])) < 40
            page.screenshot(path=str(tmp_path / "scanner_carts_silent.png"), full_page=True)
            assert not page.errors, page.errors
    finally:
        daemons.close()
        observer.close()
