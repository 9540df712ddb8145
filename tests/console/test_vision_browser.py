"""The Scanner page's vision window in a real browser (headless Chromium) on the simulated
camera: ``sim.camera publish --layout`` follows the ground truth and renders what the
cart's camera sees; the test reads the frame the page shows. And a stream for a robot
with no camera is a 404, not a connection that never ends."""
from __future__ import annotations

import json
import subprocess
import sys
import urllib.request

from console_browser import chromium, open_page, require_isolation, wait_until
from feed import LAB, REPO, Feed, console
from mrobot_common import layout as L
from sim.camera.cartview import COLOUR

# the pixels of the shown frame: spread, and the share of rack-front blue (BGR -> RGB)
FRAME_STATS = """(() => {
    const img = document.getElementById("video"), c = document.createElement("canvas");
    c.width = img.naturalWidth; c.height = img.naturalHeight;
    const g = c.getContext("2d"); g.drawImage(img, 0, 0);
    const d = g.getImageData(0, 0, c.width, c.height).data;
    let n = 0, s = 0, s2 = 0, blue = 0;
    for (let i = 0; i < d.length; i += 4) {
        const v = (d[i] + d[i + 1] + d[i + 2]) / 3; n++; s += v; s2 += v * v;
        if (d[i + 2] > d[i] + 40 && d[i + 2] > 60) blue++;
    }
    return { w: c.width, h: c.height, std: Math.sqrt(s2 / n - (s / n) ** 2), blue: blue / n };
})()"""


def test_vision_window_shows_the_carts_view_and_unknown_streams_are_404(tmp_path):
    require_isolation("the console and the camera")
    lay = L.load(LAB)
    t = lay.tile_m
    feed = Feed()
    assert COLOUR["front"][0] > COLOUR["front"][2]      # the rack front is blue (BGR)
    with console(tmp_path, "--layout", str(LAB), "--scanner", "0") as url:
        cam = subprocess.Popen([sys.executable, "-m", "sim.camera", "publish", "--robot-id", "0",
                                "--rate", "4", "--layout", str(LAB)], cwd=REPO,
                               stdout=subprocess.DEVNULL, stderr=open(tmp_path / "camera.log", "w"))
        try:
            # the robot in the cold aisle heading +x; the cart 0.75 m behind it, on tile B6
            pose = {0: (1.5 * t + 0.75, 5.5 * t, 0.0, 0.4)}
            feed.sample(0, 1, 5, [22.0] * 8)       # the cart is heard (the page selects it)

            def frames():
                feed.truth(pose)
                with urllib.request.urlopen(url + "/api/scanner", timeout=2) as r:
                    return json.loads(r.read())["camera"].get("0")
            wait_until(frames, 30, "camera frames in the console", interval=0.3)
            with chromium(viewport=(1280, 800)) as ctx:
                page = open_page(ctx, url + "/scanner",
                                 "document.getElementById('video').naturalWidth > 0", 15000)
                page.wait_for_timeout(600)
                s = page.evaluate(FRAME_STATS)
                assert (s["w"], s["h"]) == (320, 240), s
                assert s["std"] > 25, s                 # a scene, not a flat grey frame
                assert s["blue"] > 0.1, s               # the racks' inlet faces along the aisle
                assert "cart0" in page.inner_text("#video-text")
                page.screenshot(path=str(tmp_path / "vision.png"))
                r = page.goto(url + "/video/9.mjpeg", timeout=5000)
                assert r.status == 404, r.status
                assert "no frame" in page.inner_text("body")
        finally:
            cam.terminate()
            cam.wait(5)
