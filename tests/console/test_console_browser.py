"""The Team page in a real browser (Debian's headless Chromium via Playwright) on a
running simulated team: the ARCOS firmware simulator, one onboard.arcosd per robot
over TCP, the live planner and the console, all started by the launcher inside the
isolated network. Checks that every robot is shown, that stop-all stops the robots
(measured on the simulator's ground truth, independently of the console), and the
control and dead-man rules with two pages. Screenshots go to the test's tmp dir."""
from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import textwrap
import time
import urllib.request
from pathlib import Path

import pytest

from console_browser import (TOKEN, GroundTruth, browser, context, free_port, open_page,
                             require_isolation, start_console, stop_procs, wait_js, wait_until,
                             write_token)

# compact start (centre distances 0.7-0.8 m): the planner spreads them to 1.3 m
ROBOTS = [(0, "p3dx-sh", 0.3, (0.0, 0.0, 0.0)), (1, "amigo", 0.1, (0.8, 0.0, 90.0)),
          (2, "p3dx-sh", 0.3, (0.0, 0.8, 180.0)), (3, "amigo", 0.1, (0.8, 0.8, -90.0))]


def _free_block(n: int) -> int:
    for base in range(21000, 60000, 97):
        socks = []
        try:
            for k in range(n):
                s = socket.socket()
                socks.append(s)
                s.bind(("127.0.0.1", base + k))
            return base
        except OSError:
            continue
        finally:
            for s in socks:
                s.close()
    raise RuntimeError("no free block of TCP ports")


def team_file(path: Path, console_port: int, arcos_base: int) -> Path:
    body = f"""\
        [team]
        name = "console-test"
        log_dir = "{path}"

        [auth]
        ephemeral = true

        [sim]
        daemons = ["sim_arcos"]

        [base]
        daemons = ["planner"]

        [daemon.planner]
        args = ["--desired-distance", "1.3", "--alert-distance", "0.9", "--avoidance", "layered"]
        start_delay_s = 1.0

        [[process]]
        name = "console"
        cmd = ["{{python}}", "-m", "host.console", "--team", "{path / 'team.toml'}",
               "--port", "{console_port}", "--deadman-timeout", "1.0",
               "--key-file", "{path / 'ephemeral.key'}", "--token-file", "{path / 'console.token'}"]
        """
    body = textwrap.dedent(body)
    for rid, mdl, rad, (x, y, th) in ROBOTS:
        body += textwrap.dedent(f"""
            [[robot]]
            id = {rid}
            model = "{mdl}"
            radius_m = {rad}
            start = [{x}, {y}, {th}]
            daemons = ["arcosd"]
            links = {{ arcos = "socket://127.0.0.1:{arcos_base + rid}" }}
            """)
    f = path / "team.toml"
    f.write_text(body)
    return f


def _snapshot(port):
    with urllib.request.urlopen(f"http://127.0.0.1:{port}/api/snapshot", timeout=2) as r:
        return json.loads(r.read())


@pytest.fixture(scope="module")
def team(tmp_path_factory):
    require_isolation("the team")
    d = tmp_path_factory.mktemp("console_team")
    repo = str(Path(__file__).resolve().parents[2])
    py_env = dict(os.environ, PYTHONUNBUFFERED="1",
                  PYTHONPATH=repo + os.pathsep + os.environ.get("PYTHONPATH", ""))
    port = free_port()
    f = team_file(d, port, _free_block(len(ROBOTS)))
    write_token(d / "console.token")
    launcher = subprocess.Popen([sys.executable, "-m", "mrobot_launch", str(f), "--log-dir", str(d),
                                 "--duration", "300", "--grace", "3"], env=py_env,
                                stdout=subprocess.DEVNULL, stderr=open(d / "launcher.err", "w"))
    truth = GroundTruth()
    try:
        def ready():
            s = _snapshot(port)
            rs = s["robots"]
            ok = (len(rs) == len(ROBOTS) and all(r["odo"] and r["truth"] and "depth" in r
                                                  for r in rs))
            return s if ok else None
        wait_until(ready, 60, "every robot's state, ground truth and layer depth in the console")
        yield {"port": port, "dir": d, "truth": truth, "team_file": f,
               "url": f"http://127.0.0.1:{port}/team?token={TOKEN}"}
    finally:
        truth.close()
        launcher.send_signal(signal.SIGINT)
        try:
            launcher.wait(20)
        except subprocess.TimeoutExpired:
            launcher.kill()
            launcher.wait()


@pytest.fixture(scope="module")
def chrome():
    """One headless Chromium for the module; each test takes fresh contexts of it."""
    with browser() as b:
        yield b


def _open(ctx, url):
    return open_page(ctx, url, "window.consoleStats && consoleStats.snapshots > 2", 10000)


def _release_stop(page):
    """Take control, resume, release (leaves the team running and nobody in control)."""
    page.click("#take-control")
    page.wait_for_selector("#control-status.mine", timeout=5000)
    if page.is_enabled("#resume-all"):
        page.click("#resume-all")
    wait_js(page, "document.getElementById('stop-status').textContent === 'running'",
            timeout=5000)
    page.click("#release-control")
    wait_js(page, "!document.getElementById('control-status').classList.contains('mine')",
            timeout=5000)


def test_stop_all_stops_every_robot(team, chrome):
    truth = team["truth"]
    with context(chrome) as ctx:
        page = _open(ctx, team["url"])
        # the planner is spreading the compact start: someone is moving
        wait_until(lambda: truth.max_speed(time.monotonic() - 1.0) > 0.03, 30, "a robot moving")
        page.click("#stop-all")
        wait_js(page, "document.getElementById('stop-status').textContent.startsWith('STOPPED')",
                timeout=5000)
        t0 = time.monotonic()
        time.sleep(3.0)
        v = truth.max_speed(t0 + 1.0, t0 + 3.0)
        print(f"max ground-truth speed 1-3 s after stop-all: {v:.4f} m/s")
        assert v < 0.02
        page.screenshot(path=str(team["dir"] / "stop_all.png"), full_page=True)
        _release_stop(page)
        assert page.errors == []


def test_team_page_shows_every_robot_of_the_running_team(team, chrome):
    with context(chrome) as ctx:
        page = _open(ctx, team["url"])
        wait_js(page, f"document.querySelectorAll('#robots tbody tr').length === {len(ROBOTS)}",
                timeout=10000)
        # wait until every row has odometry, ground truth, a depth and an 'up' link
        wait_js(page, """() => [...document.querySelectorAll('#robots tbody tr')].every(tr =>
   tr.cells[2].textContent !== '-' && tr.cells[4].textContent !== '-' &&
   tr.cells[9].textContent !== '-' && tr.cells[10].textContent.includes('arcos up'))""",
                timeout=15000)
        rows = page.eval_on_selector_all("#robots tbody tr", "rs => rs.map(r => r.dataset.robot)")
        assert sorted(map(int, rows)) == [r[0] for r in ROBOTS]
        procs = page.eval_on_selector_all("#processes tbody tr", "rs => rs.map(r => r.dataset.process)")
        for name in ["sim_arcos", "planner", "console"] + [f"arcosd@r{r[0]}" for r in ROBOTS]:
            assert name in procs, procs
        # odometry agrees with the simulator's truth (same frame through the team origins)
        snap = _snapshot(team["port"])
        for r in snap["robots"]:
            assert abs(r["odo"][0] - r["truth"][0]) < 0.1 and abs(r["odo"][1] - r["truth"][1]) < 0.1
            assert r["cmd"]["sender"] == "planner@base"
        wait_js(page, "consoleStats.drawn > 5 && consoleStats.fps > 5", timeout=10000)
        stats = page.evaluate("({fps: consoleStats.fps, drawn: consoleStats.drawn, robots: consoleStats.robots})")
        assert stats["robots"] == len(ROBOTS) and stats["drawn"] > 5 and stats["fps"] > 5
        assert page.errors == []
        shot = team["dir"] / "team_page.png"
        page.screenshot(path=str(shot), full_page=True)
        assert shot.stat().st_size > 20000
        print(f"screenshot {shot}; {stats}")


def test_one_operator_controls_and_the_dead_man_stops_the_team(team, chrome):
    truth = team["truth"]
    with context(chrome) as ctx:
        a = _open(ctx, team["url"])
        b = _open(ctx, team["url"])
        a.click("#take-control")
        a.wait_for_selector("#control-status.mine", timeout=5000)
        wait_js(b, "document.getElementById('control-status').textContent.startsWith('watching (')",
                timeout=5000)
        b.click("#take-control")                     # refused: a has it
        wait_js(b, "consoleStats.lastReply && consoleStats.lastReply.ok === false", timeout=5000)
        assert "controlled by" in b.evaluate("consoleStats.lastReply.text")
        assert "refused" in b.inner_text("#events")
        assert b.is_disabled("#resume-all")
        b.screenshot(path=str(team["dir"] / "watcher.png"))
        # a's page hangs (its script is paused in the debugger, the socket stays open):
        # no more heartbeats
        assert "dead-man" not in b.inner_text("#stop-status")    # a's heartbeats hold it
        cdp = ctx.new_cdp_session(a)
        cdp.send("Debugger.enable")
        cdp.send("Debugger.pause")
        t0 = time.monotonic()
        wait_js(b, "document.getElementById('stop-status').textContent.includes('dead-man')",
                timeout=6000)
        dt = time.monotonic() - t0
        # timeout 1.0 s after the last heartbeat, which came up to one heartbeat period (0.25 s)
        # before the pause -- on a loaded machine, when the page's timers run late, up to the
        # whole 1.0 s before it, so no lower bound here; + check period + snapshot. The exact
        # rule is tested on a fake clock in test_console_control.py.
        assert dt < 4.0, dt
        assert "dead-man" in b.inner_text("#events")
        time.sleep(2.5)
        v = truth.max_speed(time.monotonic() - 1.5)
        print(f"dead-man after {dt:.2f} s; max speed afterwards {v:.4f} m/s")
        assert v < 0.02
        b.screenshot(path=str(team["dir"] / "dead_man.png"), full_page=True)
        # the hung page comes back as a watcher
        cdp.send("Debugger.resume")
        wait_js(a, "!document.getElementById('control-status').classList.contains('mine')",
                timeout=5000)
        # b takes over, resumes; then b's page closes: dead-man again (socket closed)
        b.click("#take-control")
        b.wait_for_selector("#control-status.mine", timeout=5000)
        b.click("#resume-all")
        wait_js(a, "document.getElementById('stop-status').textContent === 'running'",
                timeout=5000)
        b.close()
        wait_js(a, "document.getElementById('stop-status').textContent.includes('page closed')",
                timeout=5000)
        _release_stop(a)
        assert a.errors == []


# Records every text of #stop-status from now on (a MutationObserver: none is missed,
# however briefly shown), each with the count of the page's status renderings when it was
# shown (``consoleStats.tables``, 4 Hz: the page writes the text only when it changes).
WATCH_STOP_STATUS = """() => {
  const el = document.getElementById('stop-status');
  window.stopTexts = [el.textContent];
  window.stopRenders = [consoleStats.tables];
  new MutationObserver(() => { window.stopTexts.push(el.textContent);
                               window.stopRenders.push(consoleStats.tables); })
    .observe(el, {childList: true, characterData: true, subtree: true});
}"""


def test_an_unsigned_console_beside_the_signed_team_never_shows_its_stop_done(team, chrome):
    """The console started --insecure (no key) beside a team whose arcosds verify: every
    stop it sends is refused, and its page says so instead of "STOPPED"."""
    d, port = team["dir"], free_port()
    procs = [start_console(d, port, ["--team", str(team["team_file"]), "--insecure",
                                     "--token-file", str(d / "console.token")],
                           name="console-unsigned", key=False)]
    try:
        wait_until(lambda: len(_snapshot(port)["robots"]) == len(ROBOTS), 30,
                   "the unsigned console up")
        with context(chrome) as ctx:
            page = _open(ctx, f"http://127.0.0.1:{port}/team?token={TOKEN}")
            # every text the stop status takes from the click on is recorded in the page
            page.evaluate(WATCH_STOP_STATUS)
            page.click("#stop-all")
            page.wait_for_selector("#sign-status:not([hidden])", timeout=5000)
            assert "UNSIGNED" in page.inner_text("#sign-status")
            wait_js(page,
                    f"(document.getElementById('stop-detail').textContent.match(/command rejected/g) "
                    f"|| []).length === {len(ROBOTS)}", timeout=10000)
            # from the click on, until twenty renderings of the status (5 s) after the
            # first "not at rest": none says STOPPED (not even before the receivers have
            # reported that they refuse the stop)
            not_at_rest = f"{len(ROBOTS)} of {len(ROBOTS)} not at rest"
            wait_js(page, "(n) => { const i = window.stopTexts.findIndex((x) => x.includes(n));"
                          " return i >= 0 && consoleStats.tables >= window.stopRenders[i] + 20; }",
                    arg=not_at_rest, timeout=10000)
            shown = page.evaluate("window.stopTexts")
            assert not any("STOPPED" in t for t in shown), \
                f"stop-all shown done while every stop is refused: {shown}"
            text = page.inner_text("#stop-status")
            assert "STOPPED" not in text and not_at_rest in text, text
            detail = page.inner_text("#stop-detail")
            for rid, *_ in ROBOTS:
                assert f"R{rid}: command rejected" in detail and "unsigned" in detail, detail
            wait_js(page, "[...document.querySelectorAll('#robots tbody tr')].every(tr => "
                          "tr.cells[10].textContent.includes('rejects this console'))",
                    timeout=5000)
            page.screenshot(path=str(d / "unsigned_stop.png"), full_page=True)
            _release_stop(page)
            assert page.errors == []
    finally:
        stop_procs(procs)
