"""The screenshots of docs/console.md, taken with headless Chromium (Playwright) on the
simulations the demos run, through the URL each demo prints:

    python -m sim.isolate -- python tests/console/screenshots.py docs/img

- ``console_team.png`` (1280x800, whole page) and ``console_team_800x600.png``: the
  ten-robot team of ``make demo`` (teams/demo.toml) spreading out, ~35 s in;
- ``console_scanner.png``: ``make demo-rmmt`` on the lab layout (the autonomous scan),
  the Scanner page with a tile's hover read-out and the cart's camera.
"""
from __future__ import annotations

import os
import re
import subprocess
import sys
import threading
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from console_browser import chromium, free_port, require_isolation, wait_js  # noqa: E402
from test_vision_browser import FRAME_STATS  # noqa: E402

REPO = Path(__file__).resolve().parents[2]


def _start(argv, out: Path):
    proc = subprocess.Popen(argv, cwd=REPO, text=True, stdout=subprocess.PIPE,
                            stderr=open(out / "stderr.log", "w"))
    found = {}

    def read():
        for line in proc.stdout:
            m = re.search(r"(http://\S+/(team|scanner)\S*)", line)
            if m:
                found[m.group(2)] = m.group(1)
    threading.Thread(target=read, daemon=True).start()
    end = time.monotonic() + 90
    while len(found) < 2 and time.monotonic() < end:
        time.sleep(0.2)
    if len(found) < 2:
        proc.kill()
        raise SystemExit(f"no console URL from {argv[2]}; see {out / 'stderr.log'}")
    return proc, found


def team(dest: Path, tmp: Path):
    proc, urls = _start([sys.executable, "-m", "mrobot_launch.demo", "--duration", "70",
                         "--console-port", str(free_port()), "--out", str(tmp / "demo")], tmp)
    try:
        with chromium(viewport=(1280, 800)) as ctx:
            page = ctx.new_page()
            page.goto(urls["team"])
            wait_js(page, "window.consoleStats && consoleStats.robots === 10", timeout=60000)
            page.wait_for_timeout(35000)
            page.screenshot(path=str(dest / "console_team.png"), full_page=True)
            page.set_viewport_size({"width": 800, "height": 600})
            page.wait_for_timeout(1500)
            page.screenshot(path=str(dest / "console_team_800x600.png"))
    finally:
        proc.terminate()
        proc.wait(60)


def scanner(dest: Path, tmp: Path):
    proc, urls = _start([sys.executable, "-m", "sim.rmmt.demo", "--layout",
                         str(REPO / "layouts" / "lab.layout"), "--no-maps",
                         "--console-port", str(free_port()),
                         "--out", str(tmp / "rmmt")], tmp)
    try:
        with chromium(viewport=(1280, 1040)) as ctx:
            page = ctx.new_page()
            page.goto(urls["scanner"])
            wait_js(page, "window.scannerStats && scannerStats.samples >= 30", timeout=240000)
            wait_js(page, "document.getElementById('video').naturalWidth > 0", timeout=20000)
            end = time.monotonic() + 90          # a moment the camera sees more than a wall
            while time.monotonic() < end and page.evaluate(FRAME_STATS)["std"] < 30:
                page.wait_for_timeout(500)
            s = page.evaluate("""() => { const list = st.samples[st.robot]; return list[list.length - 3].tile; }""")
            g = page.evaluate("window.heatmapStats.geometry")
            box = page.locator("#floor").bounding_box()
            k = box["width"] / page.evaluate("document.getElementById('floor').width")
            page.mouse.move(box["x"] + (g["left"] + (s[0] + 0.5) * g["tp"]) * k,
                            box["y"] + (g["top"] + (g["ny"] - s[1] - 0.5) * g["tp"]) * k)
            page.wait_for_timeout(800)
            page.screenshot(path=str(dest / "console_scanner.png"))
    finally:
        proc.terminate()
        proc.wait(60)


def main() -> int:
    require_isolation("the demos")
    dest = Path(sys.argv[1] if len(sys.argv) > 1 else REPO / "docs" / "img").resolve()
    dest.mkdir(parents=True, exist_ok=True)
    tmp = Path(os.environ.get("TMPDIR", "/tmp")) / f"console-shots-{os.getpid()}"
    tmp.mkdir(parents=True, exist_ok=True)
    which = sys.argv[2:] or ["team", "scanner"]
    if "team" in which:
        team(dest, tmp)
    if "scanner" in which:
        scanner(dest, tmp)
    print(f"screenshots in {dest}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
