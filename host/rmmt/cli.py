"""``python -m host.rmmt plan|maps|report|scan|fleet|merge|correct``: the RMMT host
tools on layout files and acquisition datasets.

* ``plan LAYOUT --json OUT.json``: a coverage path over the layout's free tiles from
  its start tile, with its moves and turns beside their lower bounds;
* ``maps DATASET --layout L --out DIR``: one PNG and one CSV grid per level (0.5 ...
  7.5 ft) on one colour scale, and a 3-D view of rack rows' inlet faces;
* ``report DATASET --layout L``: rack inlets against ASHRAE's thermal guidelines
  (Markdown on stdout, or ``--out DIR`` / ``--md`` / ``--html`` / ``--json`` files);
* ``scan LAYOUT --robot-id ID``: the autonomous scan: the plan fed to the acquisition
  daemon command by command, replanned around tiles found blocked (host.rmmt.executor).
* ``fleet LAYOUT --robot ID --robot ID ...``: several scanners in one room, the tiles
  split and reserved in time (host.rmmt.fleet); ``merge OUT DATASET...``: their datasets
  into one (host.rmmt.merge).

Exit codes: 0 done, 1 a dataset or file cannot be read or written (or the scan
failed), 2 usage or configuration (a bad layout names file:line:column).
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

from mrobot_common import cliargs
from mrobot_common import layout as layout_mod
from mrobot_common.daemon import EXIT_CODES_HELP, ConfigError, LinkError, run_main

EPILOG = f"""\
examples:
  python -m host.rmmt plan layouts/southbury.layout --json plan.json
  python -m host.rmmt maps scans/site.sqlite --layout layouts/southbury.layout --out maps/
  python -m host.rmmt report scans/site.sqlite --layout layouts/southbury.layout --out report/
  python -m host.rmmt scan layouts/lab.layout --robot-id 0 --name lab-auto
  python -m host.rmmt fleet layouts/southbury.layout --robot 0 --robot 1 --settle 1.5
  python -m host.rmmt merge merged.sqlite r0.sqlite r1.sqlite --layout layouts/southbury.layout

{EXIT_CODES_HELP}. See docs/rmmt_host.md."""


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m host.rmmt", epilog=EPILOG,
                                formatter_class=argparse.RawDescriptionHelpFormatter,
                                description="RMMT host tools: coverage plan of a layout, thermal "
                                            "maps and ASHRAE report of a scan dataset, the "
                                            "autonomous scan.")
    sub = p.add_subparsers(dest="cmd", metavar="{plan,maps,report,scan,fleet,merge,correct}")
    sub.required = True

    q = sub.add_parser("plan", help="coverage path over a layout's free tiles",
                       description="A coverage path over the layout's free tiles from its start "
                                   "(every free tile acquired once, revisits moved through), "
                                   "with its moves and turns beside their lower bounds.")
    q.add_argument("layout", metavar="LAYOUT")
    q.add_argument("--json", required=True, metavar="OUT.json", help="where the plan is written")
    q.add_argument("--start", type=layout_mod.tile_heading_arg, default=None,
                   metavar="X,Y,HEADING",
                   help="start tile and heading (default: the layout's start)")
    q.add_argument("--bound-time", type=cliargs.float_range(0.05, 120.0), default=120.0, metavar="S",
                   help="wall-clock safety stop of the turn bound's integer programme (default "
                        "%(default)s s; it stops at a node limit first, so the plan does not depend "
                        "on the machine's load; at a limit its proven bound is used)")
    q.set_defaults(func=cmd_plan)

    q = sub.add_parser("maps", help="per-level thermal maps (PNG, CSV) and 3-D inlet faces",
                       description="One PNG and one CSV grid per level on one colour scale "
                                   "(missing tiles shown as missing), and a 3-D view of rack "
                                   "rows' inlet faces.")
    q.add_argument("dataset", metavar="DATASET.sqlite")
    q.add_argument("--layout", required=True, metavar="LAYOUT")
    q.add_argument("--out", required=True, metavar="DIR")
    q.add_argument("--row", action="append", default=None, metavar="NAME",
                   help="rack row for the 3-D inlet view (repeatable; default every row)")
    q.add_argument("--vmin", type=cliargs.float_range(-50.0, 150.0), default=None, metavar="C",
                   help="low end of the colour scale (default: the scan's lowest reading)")
    q.add_argument("--vmax", type=cliargs.float_range(-50.0, 150.0), default=None, metavar="C",
                   help="high end of the colour scale (default: the scan's highest reading)")
    q.add_argument("--dpi", type=cliargs.int_range(30, 600), default=110)
    q.add_argument("--raw", action="store_true",
                   help="the raw readings, not the settled values estimated from the sensors' "
                        "first-order response")
    q.set_defaults(func=cmd_maps)

    q = sub.add_parser("report", help="rack inlets against ASHRAE's thermal guidelines",
                       description="Readings at rack inlets against ASHRAE's recommended "
                                   "18-27 C and allowable A1 15-32 C: every rack and height out "
                                   "of range, hot spots, supply-to-return rise per row.")
    q.add_argument("dataset", metavar="DATASET.sqlite")
    q.add_argument("--layout", required=True, metavar="LAYOUT")
    q.add_argument("--out", default=None, metavar="DIR",
                   help="write DIR/report.md, report.html and report.json")
    q.add_argument("--md", default=None, metavar="FILE.md")
    q.add_argument("--html", default=None, metavar="FILE.html")
    q.add_argument("--json", default=None, metavar="FILE.json")
    q.add_argument("--raw", action="store_true",
                   help="the raw readings, not the settled values estimated from the sensors' "
                        "first-order response")
    q.set_defaults(func=cmd_report)

    q = sub.add_parser("correct", help="the layout corrected from the tiles the cart found blocked",
                       description="Every tile the acquisition daemon found blocked (its journal) "
                                   "that the layout calls free is written as blocked ('X'); "
                                   "writes the corrected layout and a unified diff for the "
                                   "operator. A rescan with it plans around them.")
    q.add_argument("dataset", metavar="DATASET.sqlite")
    q.add_argument("--layout", required=True, metavar="LAYOUT")
    q.add_argument("--out", required=True, metavar="NEW.layout")
    q.add_argument("--diff", default=None, metavar="FILE.diff", help="default NEW.layout.diff")
    q.add_argument("--json", default=None, metavar="FILE.json", help="the changes as JSON")
    q.set_defaults(func=cmd_correct)

    from host.rmmt.executor import add_scan_parser
    add_scan_parser(sub)
    from host.rmmt.fleet_cli import add_parsers as add_fleet_parsers
    add_fleet_parsers(sub)
    return p


# -- helpers -------------------------------------------------------------------------

def _layout(path):
    return layout_mod.load(path)


def _write(path: Path, text: str) -> None:
    """Write through a temporary name and rename (a reader never sees half a file)."""
    path = Path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
        tmp.write_text(text)
        os.replace(tmp, path)
    except OSError as e:
        raise LinkError(f"{path}: {e}") from None


def _load(args):
    from host.rmmt.thermal import Room, ScanError, load_scan
    lay = _layout(args.layout)
    room = Room.from_layout(lay)
    try:
        scan, info = load_scan(args.dataset, room, estimate=not args.raw)
    except ScanError as e:
        msg = str(e)
        if "recorded on layout" in msg:
            raise ConfigError(f"--layout {args.layout}: {msg}") from None
        raise LinkError(msg) from None
    if info["off_layout"]:
        print(f"warning: {len(info['off_layout'])} sample(s) on tiles that are not free floor in "
              f"{args.layout}, left out: {info['off_layout'][:8]}", file=sys.stderr)
    return lay, room, scan, info


# -- plan ------------------------------------------------------------------------------

def cmd_plan(args) -> int:
    from host.rmmt import coverage
    from host.rmmt.grid import from_layout
    lay = _layout(args.layout)
    try:
        grid = from_layout(lay, args.start)
    except ValueError as e:
        raise ConfigError(f"{args.layout}: {e}") from None
    t0 = time.perf_counter()
    pl = coverage.plan(grid, bound_time_s=args.bound_time)
    dt = time.perf_counter() - t0
    out = pl.to_json(grid)
    out.update(layout=lay.name, layout_path=str(args.layout), tile_m=lay.tile_m,
               free_tiles=len(lay.free_tiles()), commands=pl.daemon_commands())
    _write(Path(args.json), json.dumps(out, indent=1) + "\n")
    r = pl.report()
    through = sum(1 for s in out["steps"] if s["command"] in ("f", "b") and not s["acquire"])
    print(f"{args.json}: {lay.name}, {r['tiles']} tiles from {out['start']['tile_id']} heading "
          f"{out['start']['heading_deg']}: {r['moves']} moves (bound {r['move_bound']}, "
          f"x{r['move_ratio']:.3f}), {r['turns']} turns (bound {r['turn_bound']}, "
          f"x{r['turn_ratio']:.2f}), {through} tiles moved through again; planned in "
          f"{dt * 1e3:.0f} ms")
    if pl.unreachable:
        print(f"{len(pl.unreachable)} free tile(s) cannot be reached from the start: "
              f"{out['unreachable'][:8]}", file=sys.stderr)
    return 0


# -- maps ------------------------------------------------------------------------------

def cmd_maps(args) -> int:
    from host.rmmt import thermal
    if args.vmin is not None and args.vmax is not None and args.vmin >= args.vmax:
        raise ConfigError(f"--vmin ({args.vmin:g}) must be below --vmax ({args.vmax:g})")
    lay, room, scan, info = _load(args)
    rows = sorted({rk.row_name for rk in room.racks})
    wanted = args.row or rows
    unknown = [r for r in wanted if r not in rows]
    if unknown:
        raise ConfigError(f"--row {unknown[0]}: no such rack row in {args.layout} (rows: "
                          f"{', '.join(rows) or 'none'})")
    lo, hi = thermal.colour_range(scan, room.free.shape)
    vr = (args.vmin if args.vmin is not None else lo, args.vmax if args.vmax is not None else hi)
    if vr[0] >= vr[1]:
        vr = (vr[0], vr[0] + 1.0)
    out = Path(args.out)
    print(f"maps: {info['tiles']} tiles of {len(lay.free_tiles())} free in {lay.name}, colour "
          f"scale {vr[0]:g}..{vr[1]:g} C -> {out}", flush=True)
    try:
        pngs = thermal.level_maps(room, scan, out, vrange=vr, dpi=args.dpi,
                                  progress=lambda p: print(f"  {p.name}", flush=True))
        faces = []
        for rw in wanted:
            faces.append(thermal.inlet_face_3d(room, scan, rw, out / f"inlet_row_{rw}.png",
                                               vrange=vr, dpi=args.dpi))
            print(f"  {faces[-1].name}", flush=True)
    except OSError as e:
        raise LinkError(f"{out}: {e}") from None
    print(f"maps: {len(pngs)} level maps + CSV grids, {len(faces)} inlet views")
    return 0


# -- report ------------------------------------------------------------------------------

def cmd_report(args) -> int:
    from host.rmmt import report
    lay, room, scan, info = _load(args)
    from host.rmmt import correct
    rep = report.build(room, scan)
    rep["dataset"] = {k: info[k] for k in ("dataset", "layout", "samples", "tiles", "scans",
                                           "settled_estimate")}
    try:
        rep["layout_changes"] = correct.from_dataset(args.dataset, lay)[1]
    except OSError as e:
        raise LinkError(str(e)) from None
    rep["dataset"]["free_tiles"] = len(lay.free_tiles())
    targets = []
    if args.out:
        d = Path(args.out)
        targets += [(d / "report.md", report.to_markdown), (d / "report.html", report.to_html),
                    (d / "report.json", report.to_json)]
    for path, fn in ((args.md, report.to_markdown), (args.html, report.to_html),
                     (args.json, report.to_json)):
        if path:
            targets.append((Path(path), fn))
    for path, fn in targets:
        _write(path, fn(rep))
    if not targets:
        sys.stdout.write(report.to_markdown(rep))
    else:
        print(f"report: {rep['verdict']}; {len(rep['out_of_range'])} inlet readings out of the "
              f"recommended range, {len(rep['hot_spots'])} hot spot(s), {rep['inlet_missing']} "
              f"missing -> {', '.join(str(p) for p, _ in targets)}")
    return 0


# -- correct ------------------------------------------------------------------------------

def cmd_correct(args) -> int:
    from host.rmmt import correct
    lay = _layout(args.layout)
    try:
        new, changes = correct.from_dataset(args.dataset, lay)
    except OSError as e:
        raise LinkError(str(e)) from None
    out = Path(args.out)
    diff_path = Path(args.diff) if args.diff else out.with_name(out.name + ".diff")
    _write(out, layout_mod.to_text(new))
    _write(diff_path, correct.diff(lay, new, str(args.layout), str(out)))
    if args.json:
        _write(Path(args.json), json.dumps({"layout": lay.name, "changes": changes}, indent=1) + "\n")
    for c in changes:
        print(f"{c['tile_id']} ({c['tile'][0]}, {c['tile'][1]}): {c['was']} -> blocked ({c['why']})")
    print(f"correct: {len(changes)} change(s) to {args.layout} -> {out}, diff {diff_path}")
    return 0


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    return run_main(lambda: args.func(args))


if __name__ == "__main__":
    sys.exit(main())
