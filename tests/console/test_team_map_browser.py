"""The Team page's map and plots in a real browser (headless Chromium at 800x600): a
console is fed three robots moving in a line (states, ground truth, layer depths, the
planner's acceleration commands, the team localiser's pose of robots 1 and 2) over LCM;
the test reads what the page drew.

Axes in metres and a scale bar, labels drawn at their size on screen, a depth key that
explains "4:1", trails, the commanded acceleration drawn, a stop shown as the command
while it repeats (not the planner's acceleration between its repeats), pan and zoom, the
speed and smallest-gap plots over the last minute."""
from __future__ import annotations

import threading
import time

import lcmtypes
from console_browser import chromium, open_page, require_isolation, wait_until
from feed import Feed, console

MC = lcmtypes.motion_cmd_t
# id: (start x, y, radius); all move +x at 0.3 m/s
ROBOTS = {0: (0.0, 0.0, 0.3), 1: (1.0, 0.0, 0.1), 2: (0.0, 1.5, 0.3)}
V = 0.3


class Team(threading.Thread):
    """Publishes the three robots at 10 Hz; ``estop`` makes robot 0's commands an e-stop
    repeated at 10 Hz with the planner's acceleration command published after each one."""

    def __init__(self):
        super().__init__(daemon=True)
        self.feed, self.stop, self.estop, self.t0 = Feed(), threading.Event(), False, time.monotonic()

    def run(self):
        f = self.feed
        while not self.stop.is_set():
            dx = V * (time.monotonic() - self.t0)
            f.truth({i: (x + dx, y, 0.0, r) for i, (x, y, r) in ROBOTS.items()}, v={i: V for i in ROBOTS})
            for i, (x, y, r) in ROBOTS.items():
                f.state(i, x + dx, y, 0.0, V)
                if i:
                    f.team_pose(i, x + dx + 0.05, y, 0.0)
                f.depth(i, i, nbrs=[j for j in ROBOTS if j != i])
                if self.estop and i == 0:
                    f.cmd(0, MC.MODE_ESTOP)
                f.cmd(i, MC.MODE_ACCEL, a=0.3 if i == 0 else -0.2, vmax=0.5)
            time.sleep(0.1)


def _cmd_cell(page, rid):
    return page.inner_text(f'#robots tr[data-robot="{rid}"] td:nth-child(9)')


def test_team_map_axes_depth_key_accel_stop_pan_zoom_and_plots(tmp_path):
    require_isolation("the console")
    team = Team()
    team.start()
    try:
        with console(tmp_path) as url, chromium(viewport=(800, 600)) as ctx:
            page = open_page(ctx, url + "/team", "window.consoleStats && window.consoleStats.robots === 3",
                             15000)
            wait_until(lambda: page.evaluate("window.plotStats.samples") >= 8, 10, "plot samples")
            page.wait_for_timeout(500)
            m = page.evaluate("window.teamMapStats")
            # the canvas's pixels are its size on screen: 12 px labels stay 12 px at 800x600
            ratio = page.evaluate("""(() => { const c = document.getElementById("map");
                return c.width / c.getBoundingClientRect().width / (window.devicePixelRatio || 1); })()""")
            assert abs(ratio - 1) < 0.02, ratio
            assert page.evaluate("document.getElementById('map').getBoundingClientRect().width") > 600
            # axes in metres, a scale bar
            assert len(m["ticksX"]) >= 2 and len(m["ticksY"]) >= 2, m
            assert m["scaleBar"]["label"].endswith("m") and 60 <= m["scaleBar"]["px"] <= 260, m["scaleBar"]
            # trails (the robots move), the planner's accelerations drawn, no stop yet
            assert m["trails"] == 3 and m["accelArrows"] == 3 and m["stops"] == 0, m
            assert m["teamMarks"] == 2, m                 # robots 1 and 2 have a team pose
            assert "team estimate" in page.inner_text("#legend")
            # the depth key and what "4:1" means
            key = page.inner_text("#depth-key")
            assert "0 (outer layer)" in key and "1" in key and "2" in key, key
            assert '"4:1" is robot 4 in layer 1' in page.inner_text("#legend")
            assert _cmd_cell(page, 0).startswith("acc 0.30")
            # a stop repeated at 10 Hz with the planner's command after each: the stop shows
            team.estop = True
            wait_until(lambda: _cmd_cell(page, 0).startswith("E-STOP"), 5, "robot 0's command shows the stop")
            for _ in range(8):
                page.wait_for_timeout(120)
                assert _cmd_cell(page, 0).startswith("E-STOP"), _cmd_cell(page, 0)
            assert _cmd_cell(page, 1).startswith("acc -0.20")
            assert page.evaluate("window.teamMapStats.stops") == 1
            page.screenshot(path=str(tmp_path / "team_map_800x600.png"))
            # zoom with the wheel over the map, pan by dragging, double-click fits again
            box = page.locator("#map").bounding_box()
            cx, cy = box["x"] + box["width"] / 2, box["y"] + box["height"] / 2
            s0 = page.evaluate("window.teamMapStats.pxPerM")
            page.mouse.move(cx, cy)
            page.mouse.wheel(0, -400)
            page.wait_for_timeout(300)
            s1 = page.evaluate("window.teamMapStats.pxPerM")
            assert s1 > 1.5 * s0 and page.evaluate("window.teamMapStats.manual"), (s0, s1)
            v0 = page.evaluate("TeamMap.view()")
            page.mouse.down()
            page.mouse.move(cx + 100, cy, steps=5)
            page.mouse.up()
            page.wait_for_timeout(200)
            v1 = page.evaluate("TeamMap.view()")
            assert abs((v0["cx"] - v1["cx"]) * v1["s"] - 100) < 3 and abs(v1["cy"] - v0["cy"]) < 1e-6, (v0, v1)
            page.dblclick("#map")
            page.wait_for_timeout(300)
            assert not page.evaluate("window.teamMapStats.manual")
            # the plots: fastest speed and the smallest gap (R0-R1: 1.0 m - 0.3 - 0.1)
            p = page.evaluate("window.plotStats")
            assert abs(p["lastMaxV"] - V) < 1e-6 and p["lastPair"] == [0, 1], p
            assert abs(p["lastGap"] - 0.6) < 0.01, p
            assert "0.60 m (R0-R1)" in page.inner_text("#plot-gap-text")
            assert "fastest 0.30 m/s" in page.inner_text("#plot-speed-text")
            page.set_viewport_size({"width": 1280, "height": 800})
            page.wait_for_timeout(500)
            page.screenshot(path=str(tmp_path / "team_map.png"), full_page=True)
            assert not page.errors, page.errors
    finally:
        team.stop.set()
        team.join(2)
