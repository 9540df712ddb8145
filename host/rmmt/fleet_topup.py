"""The top-up scan: a fleet run over named tiles only (``python -m host.rmmt fleet ...
--only-tiles``), typically the tiles a dead scanner's cart left unscanned, once the
operator has moved the cart away.

* :func:`only_tiles` reads ``--only-tiles``: the result JSON of an earlier ``fleet`` run
  (its ``under_parked``, ``out_of_reach`` and ``left_unscanned`` tiles), the result JSON of
  a ``merge`` (its ``missing`` tiles), or tile names as the layout names them
  (``A12,B3``). Every tile must be free floor of the layout; an error names the tile or
  the field.
* :func:`command` is the exact command line of the top-up a fleet run that left tiles
  prints and writes in its result (``topup.command``).
"""
from __future__ import annotations

import json
import shlex
from pathlib import Path

from mrobot_common.layout import parse_tile_name, tile_name

FLEET_KEYS = ("under_parked", "out_of_reach")     # a fleet result must have both
MERGE_KEY = "missing"


class TopupError(Exception):
    """Bad ``--only-tiles``; the message names the tile or the field."""


class TopupReadError(TopupError):
    """The result file cannot be read."""


def is_file_arg(text: str) -> bool:
    """``--only-tiles`` names a result file (a path, or anything ending in .json), not tiles."""
    return text.strip().lower().endswith(".json") or Path(text).is_file()


def only_tiles(text: str, layout) -> list[tuple[int, int]]:
    """The tiles (x, y) of ``--only-tiles`` ``text``, in the order given, each once."""
    if is_file_arg(text):
        tiles = _from_result(text, layout)
    else:
        tiles = _from_names(text)
    if not tiles:
        raise TopupError(f"--only-tiles {text!r}: no tiles to scan")
    out = []
    for x, y in tiles:
        name = _name(x, y)
        if not layout.in_bounds(x, y):
            raise TopupError(f"--only-tiles: tile {name} is not in layout {layout.name!r} "
                             f"({layout.nx} x {layout.ny} tiles, A1 to "
                             f"{tile_name(layout.nx - 1, layout.ny - 1)})")
        if not layout.is_free(x, y):
            raise TopupError(f"--only-tiles: tile {name} is {layout.kind(x, y)}, not free floor "
                             f"(layout {layout.name!r})")
        if (x, y) not in out:
            out.append((x, y))
    return out


def _name(x, y) -> str:
    return tile_name(x, y) if x >= 0 and y >= 0 else f"({x}, {y})"


def _from_names(text: str) -> list[tuple[int, int]]:
    out = []
    for part in text.split(","):
        if not part.strip():
            continue
        try:
            out.append(parse_tile_name(part))
        except ValueError as e:
            raise TopupError(f"--only-tiles: {e}") from None
    return out


def _tile(v, where: str) -> tuple[int, int]:
    if (isinstance(v, list) and len(v) == 2 and all(isinstance(i, int) and not isinstance(i, bool)
                                                    for i in v)):
        return int(v[0]), int(v[1])
    raise TopupError(f"{where}: {v!r} is not a tile [x, y]")


def _tiles(d, key, path, sub=None) -> list[tuple[int, int]]:
    v = d.get(key, [])
    if not isinstance(v, list):
        raise TopupError(f"{path}: field {key!r} is not a list of tiles")
    out = []
    for i, e in enumerate(v):
        if sub is not None:
            if not isinstance(e, dict) or sub not in e:
                raise TopupError(f"{path}: {key}[{i}] has no field {sub!r}")
            e = e[sub]
        out.append(_tile(e, f"{path}: {key}[{i}]"))
    return out


def _from_result(path: str, layout) -> list[tuple[int, int]]:
    try:
        d = json.loads(Path(path).read_text())
    except OSError as e:
        raise TopupReadError(f"--only-tiles: cannot read {path}: {e.strerror or e}") from None
    except ValueError as e:
        raise TopupError(f"--only-tiles: {path} is not JSON: {e}") from None
    if not isinstance(d, dict):
        raise TopupError(f"--only-tiles: {path} is not a fleet or merge result (a JSON object)")
    if d.get("layout") not in (None, layout.name):
        raise TopupError(f"--only-tiles: {path}: field 'layout' is {d['layout']!r}, "
                         f"not {layout.name!r}")
    if all(k in d for k in FLEET_KEYS):
        return (_tiles(d, "under_parked", path) + _tiles(d, "out_of_reach", path, sub="tile")
                + _tiles(d, "left_unscanned", path))
    if MERGE_KEY in d:
        return _tiles(d, MERGE_KEY, path)
    missing = [k for k in FLEET_KEYS if k not in d]
    raise TopupError(f"--only-tiles: {path} has no field {' or '.join(map(repr, missing))} "
                     f"(a fleet result) and no field {MERGE_KEY!r} (a merge result)")


def command(args, layout_name: str, robots, json_path: str | None, names: list[str]) -> str:
    """The top-up's command line: the same layout, link, clock, keys and timing as the run
    ``args``, the ``robots`` given, the tiles from its result file ``json_path`` (else by
    name), its own scan name (``NAME-topup``) and result file (``RESULT-topup.json``)."""
    argv = ["python", "-m", "host.rmmt", "fleet", args.layout]
    for r in robots:
        argv += ["--robot", str(r)]
    argv += ["--only-tiles", json_path if json_path else ",".join(names)]
    name = args.name or layout_name
    argv += ["--name", name if name.endswith("-topup") else name + "-topup"]
    argv += ["--settle", f"{args.settle:g}", "--trigger", f"{args.trigger:g}",
             "--dead-after", f"{args.dead_after:g}"]
    if json_path:
        p = Path(json_path)
        argv += ["--json", str(p.with_name(p.stem + "-topup" + p.suffix))]
    for opt, val in (("--sender", args.sender), ("--key-file", args.key_file),
                     ("--lcm-url", args.lcm_url), ("--time-source", args.time_source),
                     ("--time-scale", args.time_scale)):
        if val:
            argv += [opt, f"{val:g}" if isinstance(val, float) else str(val)]
    if args.insecure:
        argv.append("--insecure")
    return shlex.join(argv)
