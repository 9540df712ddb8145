"""Who may control the console, in a real browser (Debian's headless Chromium via
Playwright) against the real console process in the isolated network: a page served
from another origin, and a page without the console's token (or with a wrong one),
control nothing -- no control taken, no command on the bus (an LCM observer of its
own records every ``R<id>_MOTION_CMD`` and ``R<id>_RMMT_CMD``), stop-all neither
engaged nor released. The same browser with the token printed at start controls."""
from __future__ import annotations

import http.server
import json
import threading
import time
import urllib.request

import pytest

from console_browser import (TOKEN, CommandObserver, browser, context, free_port, open_page,
                             publish_robots, require_isolation, start_console, stop_procs, wait_js,
                             wait_until, write_token)

EVIL_PAGE = """<!DOCTYPE html><html><body><script>
window.result = {open: false, closed: false, replies: []};
const ws = new WebSocket("ws://127.0.0.1:%(port)d/ws");
ws.onopen = () => {
  result.open = true;
  for (const m of [{type: "take", resource: "team"}, {type: "take", resource: "scanner:R0"},
                   {type: "stop_all"}, {type: "resume_all"},
                   {type: "rmmt", robot: 0, cmd: "forward"}, {type: "rmmt", robot: 0, cmd: "stop"}])
    ws.send(JSON.stringify(m));
};
ws.onmessage = (e) => { const m = JSON.parse(e.data); if (m.type === "reply") result.replies.push(m); };
ws.onclose = () => { result.closed = true; };
ws.onerror = () => { result.closed = true; };
</script></body></html>"""


@pytest.fixture(scope="module")
def console(tmp_path_factory):
    require_isolation("the console")
    d = tmp_path_factory.mktemp("console_access")
    token_file = write_token(d / "console.token")
    obs = CommandObserver()
    port = free_port()
    procs = [start_console(d, port, ["--scanner", "0", "--token-file", str(token_file)])]
    try:
        wait_until(lambda: _snapshot(port), 30, "the console up")
        publish_robots([0, 1])
        wait_until(lambda: len(_snapshot(port)["robots"]) == 2, 10, "the robots heard")
        evil = _serve_evil(EVIL_PAGE % {"port": port})
        yield {"port": port, "dir": d, "obs": obs, "evil": evil,
               "url": f"http://127.0.0.1:{port}"}
        evil.shutdown()
    finally:
        obs.close()
        stop_procs(procs)


@pytest.fixture(scope="module")
def chrome():
    """One headless Chromium for the module; each test takes fresh contexts of it."""
    with browser() as b:
        yield b


def _snapshot(port):
    with urllib.request.urlopen(f"http://127.0.0.1:{port}/api/snapshot", timeout=2) as r:
        return json.loads(r.read())


def _serve_evil(body: str):
    """Another origin: a plain HTTP server on another port of this machine."""
    class H(http.server.BaseHTTPRequestHandler):
        def do_GET(self):
            data = body.encode()
            self.send_response(200)
            self.send_header("Content-Type", "text/html")
            self.send_header("Content-Length", str(len(data)))
            self.end_headers()
            self.wfile.write(data)

        def log_message(self, *a):
            pass
    srv = http.server.ThreadingHTTPServer(("127.0.0.1", free_port()), H)
    threading.Thread(target=srv.serve_forever, daemon=True).start()
    srv.url = f"http://127.0.0.1:{srv.server_address[1]}/evil.html"
    return srv


def _control(port):
    s = _snapshot(port)
    return s["control"], s["stop_all"]["engaged"]


def _release_all(page):
    """The token holder's page: release stop-all and control (a clean state)."""
    wait_js(page, "document.getElementById('take-control').disabled === false "
                  "|| document.getElementById('control-status').classList.contains('mine')",
            timeout=5000)
    if not page.evaluate("document.getElementById('control-status').classList.contains('mine')"):
        page.click("#take-control")
        page.wait_for_selector("#control-status.mine", timeout=5000)
    if page.is_enabled("#resume-all"):
        page.click("#resume-all")
    page.click("#release-control")


def test_a_page_from_another_origin_controls_nothing(console, chrome):
    port, obs = console["port"], console["obs"]
    with context(chrome) as ctx:
        # the operator's own page, logged in with the token: the browser holds the session
        own = open_page(ctx, f"{console['url']}/team?token={TOKEN}",
                        "window.consoleStats && consoleStats.snapshots > 2", 10000)
        # stop-all engaged by the operator: the other origin must not release it
        own.click("#stop-all")
        wait_until(lambda: _control(port)[1], 5, "stop-all engaged")
        n0 = obs.count()
        evil = ctx.new_page()
        evil.goto(console["evil"].url)
        wait_js(evil, "result.closed || result.replies.length >= 6", timeout=10000)
        time.sleep(0.5)
        res = evil.evaluate("result")
        control, engaged = _control(port)
        assert not res["open"], f"a cross-origin WebSocket was accepted: {res}"
        assert control == {}, control
        assert engaged, "stop-all was released by another origin"
        assert obs.rmmt() == 0, "a scanner command went out for another origin"
        # the operator's page now releases stop-all: nothing the evil page sent has stuck
        _release_all(own)
        wait_until(lambda: not _control(port)[1], 5, "stop-all released by its owner")
        time.sleep(0.3)
        n1 = obs.count()
        evil.reload()
        wait_js(evil, "result.closed || result.replies.length >= 6", timeout=10000)
        time.sleep(0.5)
        control, engaged = _control(port)
        assert not engaged, "another origin engaged stop-all"
        assert control == {} and obs.rmmt() == 0
        assert obs.count() == n1, "commands went out for another origin"
        print(f"stop-all repeats of the owner: {n1 - n0}; none for the other origin")
        assert own.errors == []


WS_WITH_TOKEN = """(tok) => new Promise((done) => {
  const ws = new WebSocket(`ws://${location.host}/ws?token=${tok}`), replies = [];
  ws.onopen = () => { ws.send(JSON.stringify({type: "take", resource: "team"}));
                      ws.send(JSON.stringify({type: "stop_all"})); };
  ws.onmessage = (e) => {
    const m = JSON.parse(e.data);
    if (m.type === "reply") { replies.push(m); if (replies.length === 2) done(replies); }
  };
  ws.onclose = () => done(replies);
})"""


def _press(page, selector):
    """Click a button as a user would, whether or not the page has disabled it meanwhile (a
    disabled button does nothing; waiting for it to be enabled would wait forever)."""
    page.eval_on_selector(selector, "el => el.click()")


def _try_everything(ctx, url):
    """A page without control tries: take control, STOP ALL, the scanner's f and STOP CART."""
    page = open_page(ctx, f"{url}/team", "window.consoleStats && consoleStats.snapshots > 2", 10000)
    _press(page, "#take-control")
    _press(page, "#stop-all")
    scanner = open_page(ctx, f"{url}/scanner", "window.scannerStats && scannerStats.snapshots > 2",
                        10000)
    _press(scanner, "#take-control")
    scanner.keyboard.press("f")
    _press(scanner, "#stop")
    return page


def test_a_page_without_the_token_or_with_a_wrong_one_controls_nothing(console, chrome):
    port, obs, url = console["port"], console["obs"], console["url"]
    with context(chrome) as ctx:
        n0 = obs.count()
        page = _try_everything(ctx, url)                       # no token at all
        # a wrong token: the page says so, and no session is made
        resp = page.goto(f"{url}/team?token=wrong-token-0000000000")
        assert resp.status == 403 and "token" in page.inner_text("body")
        page = _try_everything(ctx, url)
        # a script on the console's own origin with a wrong token on the socket
        replies = page.evaluate(WS_WITH_TOKEN, "wrong-token-0000000000")
        assert replies and not any(r["ok"] for r in replies), replies
        time.sleep(1.0)
        control, engaged = _control(port)
        assert control == {}, control
        assert not engaged, "stop-all engaged by a page without the token"
        assert obs.count() == n0, "commands sent for a page without the token"
        text = page.inner_text("#control-status") + page.inner_text("#events")
        assert "token" in text, text
        assert _snapshot(port)["rejects"].get("no token", 0) >= 4
    # the token printed at start gives control
    with context(chrome) as ctx:
        page = open_page(ctx, f"{url}/team?token={TOKEN}",
                         "window.consoleStats && consoleStats.snapshots > 2", 10000)
        assert "token=" not in page.url          # exchanged for a cookie, dropped from the URL
        cookies = ctx.cookies()
        assert any(c["httpOnly"] and c["sameSite"] == "Strict" for c in cookies), cookies
        page.click("#take-control")
        page.wait_for_selector("#control-status.mine", timeout=5000)
        page.click("#release-control")
        wait_until(lambda: _control(port)[0] == {}, 5, "control released")
        assert page.errors == []
