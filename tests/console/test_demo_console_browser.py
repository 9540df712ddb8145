"""One command to see it: ``python -m mrobot_launch.demo`` starts the console beside the
team and prints the URL the console prints; that URL opens the Team page in a real
browser (headless Chromium), which links to the Scanner page and back. ``--no-console``
starts none. And the port forwarding that makes a console inside the isolated network
reachable from this machine carries HTTP and a stream both ways."""
from __future__ import annotations

import re
import socket
import subprocess
import sys
import textwrap
import threading
import time
from pathlib import Path

from console_browser import chromium, free_port, open_page, require_isolation, wait_js
from mrobot_common import portforward

REPO = Path(__file__).resolve().parents[2]


def _team(d: Path) -> Path:
    base = free_port()
    body = textwrap.dedent(f"""\
        [team]
        name = "demo-console-test"
        log_dir = "{d}"

        [auth]
        ephemeral = true

        [sim]
        daemons = ["sim_arcos"]

        [base]
        daemons = ["logger"]
        """)
    for rid, (x, y) in enumerate([(0.0, 0.0), (1.0, 0.0)]):
        body += textwrap.dedent(f"""
            [[robot]]
            id = {rid}
            model = "p3dx-sh"
            radius_m = 0.3
            start = [{x}, {y}, 0.0]
            daemons = ["arcosd"]
            links = {{ arcos = "socket://127.0.0.1:{base + 1 + rid}" }}
            """)
    f = d / "team.toml"
    f.write_text(body)
    return f


def _demo(d: Path, *args: str) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "mrobot_launch.demo", "--team", str(_team(d)),
                             "--out", str(d / "out"), *args], cwd=REPO, text=True,
                            stdout=subprocess.PIPE, stderr=open(d / "demo.err", "w"))


def _lines_until(proc, pattern: str, timeout: float) -> tuple[list[str], re.Match]:
    got, found = [], {}

    def read():
        for line in proc.stdout:
            got.append(line)
            m = re.search(pattern, line)
            if m:
                found["m"] = m
                return
    t = threading.Thread(target=read, daemon=True)
    t.start()
    t.join(timeout)
    assert "m" in found, f"no line matching {pattern!r} within {timeout} s: {got}"
    return got, found["m"]


def test_demo_prints_the_console_url_that_opens_the_team_page(tmp_path):
    require_isolation("the demo")
    port = free_port()
    demo = _demo(tmp_path, "--duration", "40", "--console-port", str(port))
    try:
        lines, m = _lines_until(demo, r"(http://127\.0\.0\.1:\d+/team\S*)", 40)
        url = m.group(1)
        assert f":{port}/" in url
        text = "".join(lines)
        assert "demo: console (" in text and "/scanner" in text, text
        # inside a namespace without forwarding the demo says where the URL opens
        assert "inside the isolated network only" in text and "sim.forward" in text, text
        with chromium(viewport=(1280, 800)) as ctx:
            page = open_page(ctx, url, "window.consoleStats && window.consoleStats.robots === 2", 30000)
            page.click("a.nav[href='/scanner']")
            page.wait_for_url("**/scanner")
            wait_js(page, "window.scannerStats && window.scannerStats.snapshots > 0", timeout=10000)
            assert page.locator("a.nav[href='/team']").is_visible()     # and back
            page.screenshot(path=str(tmp_path / "demo_scanner.png"))
            assert not page.errors, page.errors
    finally:
        demo.terminate()
        demo.wait(30)


def test_demo_no_console_starts_none(tmp_path):
    require_isolation("the demo")
    port = free_port()
    demo = _demo(tmp_path, "--duration", "4", "--no-console", "--console-port", str(port))
    out, _ = demo.communicate(timeout=90)
    assert demo.returncode == 0, (out, (tmp_path / "demo.err").read_text()[-2000:])
    assert "http://" not in out and "demo: console" not in out, out
    assert not (tmp_path / "out" / "console.log").exists()
    with socket.socket() as s:
        assert s.connect_ex(("127.0.0.1", port)) != 0


def test_port_forward_carries_http_and_streams_both_ways(tmp_path):
    """TCP a -> Unix socket -> TCP b: the two halves of mrobot_common.portforward."""
    b = socket.socket()
    b.bind(("127.0.0.1", 0))
    b.listen(4)
    port_b = b.getsockname()[1]

    def echo_server():
        c, _ = b.accept()
        with c:
            for _ in range(3):                  # a stream: three messages, a pause between
                data = c.recv(100)
                c.sendall(data.upper())
    threading.Thread(target=echo_server, daemon=True).start()
    sock = str(tmp_path / "fwd.sock")
    inner = portforward.serve_unix(sock, port_b)
    port_a = free_port()
    outer = portforward.serve_tcp(port_a, sock)
    try:
        with socket.create_connection(("127.0.0.1", port_a), timeout=5) as c:
            for word in (b"get /team", b"frame 1", b"frame 2"):
                c.sendall(word)
                assert c.recv(100) == word.upper()
                time.sleep(0.3)
    finally:
        outer.close()
        inner.close()
        b.close()
