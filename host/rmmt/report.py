"""Rack-inlet readings against ASHRAE's thermal guidelines for data centres.

ASHRAE TC 9.9 (Thermal Guidelines for Data Processing Environments): the
*recommended* envelope for IT inlet air is 18-27 deg C; the *allowable* range of
class A1 is 15-32 deg C. What counts is the air entering the equipment, so a
rack is judged at its inlet: the tile in front of its front face (the cold-aisle
side), at every sensor height (0.5 ... 7.5 ft).

The report lists

- every rack and height outside the recommended range, with the class
  (``above recommended``, ``above allowable A1``, ``below ...``);
- hot spots: groups of inlet readings above the recommended maximum that touch
  (same rack, adjacent heights; or adjacent rack tiles of one row, same or
  adjacent height), each with its racks, heights and peak;
- the supply-to-return rise per rack row: mean exhaust (the tile behind each
  rack, hot-aisle side) minus mean inlet, over the valid readings;
- inlets without data (missing tiles or heights), so nothing is silently passed.
"""
from __future__ import annotations

import html
import json

import numpy as np

from .thermal import LEVELS, LEVELS_FT, Room, Scan, front_tile

RECOMMENDED = (18.0, 27.0)
ALLOWABLE_A1 = (15.0, 32.0)


def classify(t: float) -> str | None:
    if t > ALLOWABLE_A1[1]:
        return "above allowable A1"
    if t > RECOMMENDED[1]:
        return "above recommended"
    if t < ALLOWABLE_A1[0]:
        return "below allowable A1"
    if t < RECOMMENDED[0]:
        return "below recommended"
    return None


def _inlets(room: Room, scan: Scan):
    """(rack, rack tile, row name, position along the row, level, inlet T, exhaust T)."""
    pos = {}
    for rk in room.racks:
        for t in rk.tiles:
            row = rk.row_name or rk.name
            i = pos.setdefault(row, 0)
            pos[row] = i + 1
            for k in range(LEVELS):
                yield (rk, t, row, i, k, scan.level_value(front_tile(t, rk.front_deg), k),
                       scan.level_value(front_tile(t, rk.front_deg, -1), k))


def build(room: Room, scan: Scan) -> dict:
    out_of_range, missing, hot = [], [], {}
    rows: dict[str, dict] = {}
    for rk, t, row, i, k, tin, tex in _inlets(room, scan):
        rs = rows.setdefault(row, {"inlet": [], "exhaust": []})
        inlet = front_tile(t, rk.front_deg)
        where = {"rack": rk.name, "row": row, "tile": room.xy(t), "tile_id": room.name(t),
                 "inlet_tile": room.xy(inlet), "inlet_tile_id": room.name(inlet), "level": k,
                 "height_ft": LEVELS_FT[k]}
        if not np.isfinite(tin):
            missing.append(where)
        else:
            rs["inlet"].append(tin)
            c = classify(tin)
            if c:
                out_of_range.append({**where, "temperature_c": round(tin, 2), "class": c})
            if tin > RECOMMENDED[1]:
                hot[(row, i, k)] = {**where, "temperature_c": tin}
        if np.isfinite(tex):
            rs["exhaust"].append(tex)
    spots = _groups(hot)
    rise = []
    for row, rs in sorted(rows.items()):
        ti = float(np.mean(rs["inlet"])) if rs["inlet"] else None
        te = float(np.mean(rs["exhaust"])) if rs["exhaust"] else None
        rise.append({"row": row, "mean_inlet_c": _r(ti), "mean_exhaust_c": _r(te),
                     "rise_c": _r(te - ti) if ti is not None and te is not None else None,
                     "inlet_readings": len(rs["inlet"]), "exhaust_readings": len(rs["exhaust"])})
    n_in = sum(len(rk.tiles) for rk in room.racks) * LEVELS
    return {"guideline": {"recommended_c": list(RECOMMENDED), "allowable_a1_c": list(ALLOWABLE_A1)},
            "racks": len(room.racks), "inlet_readings": n_in - len(missing),
            "inlet_missing": len(missing), "out_of_range": out_of_range, "hot_spots": spots,
            "rows": rise, "missing": missing,
            "verdict": "within recommended" if not out_of_range and not missing else
                       ("outside allowable A1" if any("allowable" in o["class"] for o in out_of_range)
                        else "outside recommended" if out_of_range else "incomplete")}


def _r(v):
    return None if v is None else round(v, 2)


def _groups(hot: dict) -> list:
    """Connected groups of hot inlet readings (8-neighbourhood in (position, level))."""
    left = set(hot)
    spots = []
    while left:
        seed = left.pop()
        group, stack = [seed], [seed]
        while stack:
            row, i, k = stack.pop()
            for di in (-1, 0, 1):
                for dk in (-1, 0, 1):
                    q = (row, i + di, k + dk)
                    if q in left:
                        left.remove(q)
                        group.append(q)
                        stack.append(q)
        items = [hot[g] for g in group]
        peak = max(items, key=lambda x: x["temperature_c"])
        spots.append({"row": seed[0], "racks": sorted({x["rack"] for x in items}),
                      "tiles": sorted({tuple(x["tile"]) for x in items}),
                      "heights_ft": sorted({x["height_ft"] for x in items}),
                      "readings": len(items), "peak_c": round(peak["temperature_c"], 2),
                      "peak_rack": peak["rack"], "peak_height_ft": peak["height_ft"]})
    spots.sort(key=lambda s: -s["peak_c"])
    for n, s in enumerate(spots, 1):
        s["id"] = n
        s["tiles"] = [list(t) for t in s["tiles"]]
    return spots


def to_json(rep: dict) -> str:
    return json.dumps(rep, indent=2)


def _table(head, rows):
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    lines += ["| " + " | ".join(str(x) for x in r) + " |" for r in rows]
    return lines


def to_markdown(rep: dict) -> str:
    g = rep["guideline"]
    out = ["# Rack inlet temperatures against ASHRAE's thermal guidelines", "",
           f"Recommended {g['recommended_c'][0]:g}-{g['recommended_c'][1]:g} C, allowable class A1 "
           f"{g['allowable_a1_c'][0]:g}-{g['allowable_a1_c'][1]:g} C, at rack inlets (front face, "
           f"cold aisle). {rep['racks']} racks, {rep['inlet_readings']} inlet readings, "
           f"{rep['inlet_missing']} missing. Verdict: **{rep['verdict']}**.", "",
           f"## Hot spots ({len(rep['hot_spots'])})", ""]
    out += _table(["#", "row", "racks", "heights ft", "peak C", "at"],
                  [(s["id"], s["row"], ", ".join(s["racks"]), ", ".join(f"{h:g}" for h in s["heights_ft"]),
                    f"{s['peak_c']:.1f}", f"{s['peak_rack']} {s['peak_height_ft']:g} ft")
                   for s in rep["hot_spots"]]) if rep["hot_spots"] else ["none"]
    out += ["", f"## Out of the recommended range ({len(rep['out_of_range'])})", ""]
    out += _table(["rack", "row", "inlet tile", "height ft", "inlet C", "class"],
                  [(o["rack"], o["row"], o["inlet_tile_id"], f"{o['height_ft']:g}",
                    f"{o['temperature_c']:.1f}", o["class"])
                   for o in rep["out_of_range"]]) if rep["out_of_range"] else ["none"]
    out += ["", "## Supply-to-return rise per row", ""]
    out += _table(["row", "mean inlet C", "mean exhaust C", "rise C"],
                  [(r["row"], r["mean_inlet_c"], r["mean_exhaust_c"], r["rise_c"]) for r in rep["rows"]])
    changes = rep.get("layout_changes")
    if changes is not None:
        out += ["", f"## Layout corrections ({len(changes)})", "",
                "Tiles the layout calls free that the cart found blocked (`python -m host.rmmt "
                "correct` writes the corrected layout and its diff).", ""]
        out += _table(["tile", "was", "now", "why"],
                      [(c["tile_id"], c["was"], "blocked", c["why"]) for c in changes]) \
            if changes else ["none"]
    if rep["missing"]:
        out += ["", f"## Inlets without data ({len(rep['missing'])})", ""]
        out += _table(["rack", "height ft", "inlet tile"],
                      [(m["rack"], f"{m['height_ft']:g}", m["inlet_tile_id"]) for m in rep["missing"]])
    return "\n".join(out) + "\n"


def to_html(rep: dict) -> str:
    """The Markdown report's content as a standalone HTML page (no external files)."""
    body = []
    for line in to_markdown(rep).splitlines():
        if line.startswith("# "):
            body.append(f"<h1>{html.escape(line[2:])}</h1>")
        elif line.startswith("## "):
            body.append(f"<h2>{html.escape(line[3:])}</h2>")
        elif line.startswith("|---"):
            continue
        elif line.startswith("| "):
            cells = [html.escape(c.strip()) for c in line.strip("|").split("|")]
            body.append("<tr>" + "".join(f"<td>{c}</td>" for c in cells) + "</tr>")
        elif line:
            body.append(f"<p>{html.escape(line).replace('**', '')}</p>")
    text, rows = [], []
    for b in body:                                        # wrap consecutive rows in tables
        if b.startswith("<tr>"):
            rows.append(b)
            continue
        if rows:
            text.append("<table>" + "".join(rows) + "</table>")
            rows = []
        text.append(b)
    if rows:
        text.append("<table>" + "".join(rows) + "</table>")
    return ("<!DOCTYPE html><html><head><meta charset='utf-8'><title>ASHRAE inlet report</title>"
            "<style>body{font-family:sans-serif}td{border:1px solid #ccc;padding:2px 6px}"
            "table{border-collapse:collapse}</style></head><body>" + "\n".join(text) +
            "</body></html>\n")
