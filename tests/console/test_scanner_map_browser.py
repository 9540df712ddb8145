"""The Scanner page's localisation window in a real browser (headless Chromium): a console
on the lab layout is fed tile samples with known temperatures over LCM, and the test
reads the colours the page drew, its legend and its hover read-out.

One colour scale for every level (three tiles within 0.3 C look alike, a tile keeps its
colour when hotter tiles arrive, two heights 2 C apart look different), a perceptually
uniform map, the ASHRAE bands on the legend, rack inlets outside them outlined, tile
names on the grid, the hover, a full legend, the cart's ground truth (not the robot's)."""
from __future__ import annotations

import math

from console_browser import chromium, open_page, require_isolation, wait_until
from feed import LAB, Feed, console


def _px(page, x, y):
    """RGB at the centre of tile (x, y) of the floor canvas."""
    return page.evaluate("""([x, y]) => {
        const G = window.heatmapStats.geometry, cv = document.getElementById("floor");
        const px = G.left + (x + 0.5) * G.tp, py = G.top + (G.ny - y - 0.5) * G.tp;
        return Array.from(cv.getContext("2d").getImageData(Math.round(px), Math.round(py), 1, 1).data.slice(0, 3));
    }""", [x, y])


def _dist(a, b):
    return math.dist(a, b)


def _levels(v, lower_by=2.0):
    """8 level means: level 4 (4.5 ft) = v, level 2 (2.5 ft) = v - lower_by."""
    lv = [v] * 8
    lv[2] = v - lower_by
    return lv


def test_heat_map_scale_bands_names_hover_and_cart_truth(tmp_path):
    require_isolation("the console")
    feed = Feed()
    with console(tmp_path, "--layout", str(LAB), "--scanner", "0") as url, \
            chromium(viewport=(1280, 800)) as ctx:
        page = open_page(ctx, url + "/scanner", "window.scannerStats && window.scannerStats.snapshots > 0",
                         15000)
        feed.sample(0, 4, 1, _levels(22.0))
        feed.sample(0, 5, 1, _levels(22.1))
        feed.sample(0, 6, 1, _levels(22.3))
        feed.sample(0, 7, 1, _levels(22.0), invalid_levels=(4,))       # no valid sensor at 4.5 ft
        wait_until(lambda: page.evaluate("window.scannerStats.samples") >= 4, 10, "4 samples on the page")
        page.wait_for_timeout(300)
        a, b, c = (_px(page, x, 1) for x in (4, 5, 6))
        # within 0.3 C: alike (jet auto-ranged over 1 C showed them blue, cyan and green)
        assert max(_dist(a, b), _dist(b, c), _dist(a, c)) < 25, (a, b, c)
        # hotter tiles arrive at two rack inlets: the first tiles keep their colour
        feed.sample(0, 5, 5, _levels(29.5))       # F6: above recommended (27), within A1 (32)
        feed.sample(0, 6, 5, _levels(33.0))       # G6: above allowable A1
        feed.sample(0, 7, 5, _levels(24.0))       # H6: within recommended
        wait_until(lambda: page.evaluate("window.scannerStats.samples") >= 7, 10, "7 samples")
        page.wait_for_timeout(300)
        assert _dist(_px(page, 4, 1), a) < 3, "a tile changed colour when hotter tiles arrived"
        hot = _px(page, 6, 5)
        assert _dist(hot, a) > 120, (hot, a)
        outlined = {o["tile"]: o["band"] for o in page.evaluate("window.heatmapStats.outlined")}
        assert outlined == {"F6": "recommended", "G6": "allowable"}, outlined
        # two heights 2 C apart: different colours on the shared scale
        page.select_option("#level", "2")
        page.wait_for_timeout(300)
        low = _px(page, 4, 1)
        assert _dist(low, a) > 15, (low, a)
        assert page.evaluate("window.heatmapStats.scale") == {"lo": 14, "hi": 34}
        # the legend: the bands and their edges as ticks, every kind of tile named
        ticks = page.evaluate("window.heatmapStats.ticks")
        for t in (15, 18, 27, 32):
            assert t in ticks, ticks
        legend = page.inner_text("#legend")
        for word in ("rack", "inlet", "perforated tile", "wall", "unscanned", "CRAC", "column",
                     "ground truth", "outside recommended"):
            assert word in legend, word
        # the operator sets the scale: the same tile changes colour
        page.fill("#scale-min", "20")
        page.fill("#scale-max", "25")
        page.press("#scale-max", "Enter")
        page.wait_for_timeout(300)
        assert page.evaluate("window.heatmapStats.scale") == {"lo": 20, "hi": 25}
        assert _dist(_px(page, 4, 1), low) > 30
        page.select_option("#level", "4")
        # tile names along the grid: the names status uses
        names = page.evaluate("window.heatmapStats.names")
        assert names["cols"][:4] == ["A", "B", "C", "D"] and names["cols"][-1] == "L", names
        assert names["rows"][0] == "1" and names["rows"][-1] == "9", names
        # hover: tile name, value, time, sensor status
        box = page.locator("#floor").bounding_box()
        G = page.evaluate("window.heatmapStats.geometry")
        k = box["width"] / page.evaluate("document.getElementById('floor').width")

        def hover(x, y):
            page.mouse.move(box["x"] + (G["left"] + (x + 0.5) * G["tp"]) * k,
                            box["y"] + (G["top"] + (G["ny"] - y - 0.5) * G["tp"]) * k)
            page.wait_for_timeout(150)
            return page.inner_text("#hover")
        t = hover(5, 5)
        assert t.startswith("F6 (5, 5)") and "29.50 °C at 4.5 ft" in t and "outside recommended" in t, t
        assert "sensors 72/72 valid" in t and ":" in t.split("sample at ")[1], t
        t = hover(7, 1)
        assert t.startswith("H2") and "no valid sensor at 4.5 ft" in t and "63/72" in t, t
        assert "not scanned" in hover(2, 6), hover(2, 6)
        # ground truth: the robot at (2.0, 1.5) heading +x tows the cart 0.75 m behind it
        feed.truth({0: (2.0, 1.5, 0.0, 0.4)})
        wait_until(lambda: page.evaluate("window.heatmapStats.cartTruth"), 10, "the cart's truth drawn")
        cx, cy = page.evaluate("window.heatmapStats.cartTruth")
        assert abs(cx - 1.25) < 1e-6 and abs(cy - 1.5) < 1e-6, (cx, cy)
        page.screenshot(path=str(tmp_path / "scanner_map.png"))
        assert not page.errors, page.errors
