"""Freshness on the Team page, in a real browser against the real console process in
the isolated network: robot 0's state keeps coming (10 Hz, published here as arcosd
would), robot 1's stops; robot 1's row greys and its age keeps growing while robot 0's
stays live; when the console dies every value greys at once, every control is
disabled, and the holder's page never says that someone else has control."""
from __future__ import annotations

import json
import os
import threading
import time
import urllib.request

import lcm
import pytest

import lcmtypes
from console_browser import (TOKEN, browser, context, free_port, open_page, require_isolation,
                             start_console, stop_procs, wait_js, wait_until, write_token)


class StatePublisher:
    """``R<id>_STATE`` at 10 Hz for the robots in ``ids`` (a set the test changes)."""

    def __init__(self, ids):
        self.ids = set(ids)
        self.lc = lcm.LCM(os.environ["LCM_DEFAULT_URL"])
        self.stop = False
        self.t = threading.Thread(target=self._run, daemon=True)
        self.t.start()

    def _run(self):
        seq = 0
        while not self.stop:
            for rid in list(self.ids):
                m = lcmtypes.robot_state_t()
                m.robot_id, m.seq, m.utime, m.x_m = rid, seq, int(time.time() * 1e6), 0.5 * rid
                self.lc.publish(f"R{rid}_STATE", m.encode())
            seq += 1
            time.sleep(0.1)

    def close(self):
        self.stop = True
        self.t.join(2)


def _snapshot(port):
    with urllib.request.urlopen(f"http://127.0.0.1:{port}/api/snapshot", timeout=2) as r:
        return json.loads(r.read())


@pytest.fixture
def console(tmp_path):
    require_isolation("the console")
    port = free_port()
    procs = [start_console(tmp_path, port, ["--token-file", str(write_token(tmp_path / "t")),
                                            "--stale-after", "1.0"])]
    pub = StatePublisher([0, 1])
    try:
        wait_until(lambda: len(_snapshot(port)["robots"]) == 2, 30, "the console hearing both")
        yield {"port": port, "procs": procs, "pub": pub, "dir": tmp_path,
               "url": f"http://127.0.0.1:{port}/team?token={TOKEN}"}
    finally:
        pub.close()
        stop_procs(procs)


@pytest.fixture(scope="module")
def chrome():
    """One headless Chromium for the module; each test takes fresh contexts of it."""
    with browser() as b:
        yield b


def _row(page, rid):
    return page.evaluate(f"""() => {{
        const tr = document.querySelector('#robots tbody tr[data-robot="{rid}"]');
        return {{odo: tr.cells[2].className, age: tr.cells[11].textContent,
                 ageCls: tr.cells[11].className}}; }}""")


def test_stale_values_grey_per_robot_and_all_at_once_on_disconnect(console, chrome):
    with context(chrome) as ctx:
        page = open_page(ctx, console["url"], "window.consoleStats && consoleStats.snapshots > 2",
                         10000)
        wait_js(page, "document.querySelectorAll('#robots tbody tr').length === 2",
                timeout=5000)
        page.click("#take-control")
        page.wait_for_selector("#control-status.mine", timeout=10000)
        assert _row(page, 0)["odo"] == "" and _row(page, 1)["odo"] == ""
        console["pub"].ids.discard(1)                            # robot 1 falls silent
        wait_js(page, "document.querySelector('#robots tbody tr[data-robot=\"1\"]')"
                      ".cells[2].className === 'stale'", timeout=5000)
        r0, r1 = _row(page, 0), _row(page, 1)
        assert r0["odo"] == "" and r0["ageCls"] == "" and float(r0["age"]) < 1.0, r0
        assert r1["ageCls"] == "stale" and float(r1["age"]) >= 1.0, r1
        # the console dies: everything greys at once, controls off, nobody else "has control"
        console["procs"][0].kill()
        console["procs"][0].wait()
        wait_js(page, "document.body.classList.contains('offline')", timeout=5000)
        wait_js(page, "document.querySelector('#robots tbody tr[data-robot=\"0\"]')"
                      ".cells[2].className === 'stale'", timeout=5000)
        a0 = float(_row(page, 0)["age"])
        wait_until(lambda: float(_row(page, 0)["age"]) > a0 + 0.5, 5, "the age growing",
                   interval=0.05)
        assert float(_row(page, 0)["age"]) > a0 + 0.5           # ages keep growing
        for sel in ("#stop-all", "#take-control", "#release-control", "#resume-all"):
            assert page.is_disabled(sel), sel
        ctl = page.inner_text("#control-status")
        assert "disconnected" in ctl and "has control" not in ctl, ctl
        assert "unknown" in page.inner_text("#stop-status")
        assert "disconnected" in page.inner_text("#conn-status")
        page.screenshot(path=str(console["dir"] / "team_disconnected.png"), full_page=True)
        assert page.errors == []


def test_an_explicit_hand_over_gives_control_and_the_dead_man_to_the_named_page(console, chrome):
    port = console["port"]
    with context(chrome) as ctx:
        a = open_page(ctx, console["url"], "window.consoleStats && consoleStats.snapshots > 2",
                      10000)
        b = open_page(ctx, console["url"], "window.consoleStats && consoleStats.snapshots > 2",
                      10000)
        b_client = b.evaluate("session.client")
        a.click("#take-control")
        a.wait_for_selector("#control-status.mine", timeout=10000)
        # b must be in a's list of pages (a page whose heartbeats run late on a loaded
        # machine can drop out of it for a moment)
        wait_js(a, "(c) => { const s = document.getElementById('handover-to');"
                   " return !s.hidden && [...s.options].some((o) => o.value === c); }",
                arg=b_client, timeout=15000)
        a.select_option("#handover-to", b_client)
        a.click("#handover")
        b.wait_for_selector("#control-status.mine", timeout=10000)
        assert "you control the team" in b.inner_text("#control-status")
        wait_js(a, "document.getElementById('control-status').textContent"
                   ".includes('has control')", timeout=5000)
        assert "handed team over" in a.inner_text("#events")
        a.close()                                   # the old holder leaves: nothing stops
        time.sleep(1.5)
        assert not _snapshot(port)["stop_all"]["engaged"]
        b.close()                                   # the new holder's page: the dead-man
        wait_until(lambda: _snapshot(port)["stop_all"]["engaged"], 5, "the dead-man of b")
        assert "page closed" in _snapshot(port)["stop_all"]["by"]
