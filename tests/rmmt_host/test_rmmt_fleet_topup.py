"""The top-up: the tiles a dead scanner's cart left are scanned once the cart is moved.

A two-scanner fleet (host.rmmt.fleet with its real executors, plans and reservations)
against tile-level scanner daemons written from the rmmt_cmd_t / rmmt_status_t contract
(tile_cart.py), on the test's fake clock over memq://, each daemon writing its dataset in
the daemon's format. Robot 1's daemon goes silent after its 8th tile, written to its
dataset but never reported done (a kill -9 between the two). Checked from the carts' own
tiles (ground truth): the run leaves tiles, exactly those the result names (under and next
to the dead cart, and the one it registered unseen); then, with that cart removed from the
room, the top-up the result names (``--only-tiles RESULT.json``) acquires exactly those
tiles, none twice, the carts never on one tile; the merged datasets hold every free tile of
the room once, the tile in two datasets kept from the top-up (the later scan)."""
from __future__ import annotations

import contextlib
import io
import json
import shlex

import lcm
import pytest

import lcmtypes
from cli_props import check_usage_error
from host.console.commands import CommandPublisher
from host.rmmt import fleet_cli
from host.rmmt import fleet_topup as topup
from host.rmmt.cli import build_parser, main
from host.rmmt.fleet import Fleet
from host.rmmt.merge import merge
from mrobot_common import channels
from mrobot_common.daemon import FakeClock
from mrobot_common.layout import load, tile_name
from mrobot_common.lcmbus import Bus
from mrobot_common.rmmt_dataset import Dataset
from tile_cart import TileCart, drive

S = lcmtypes.rmmt_status_t
ROOM = """name = "aisles"
tile_ft = 2.0
---
.........
..^^^^...
.........
.........
..vvvv...
.........
.........
"""
DIES_AFTER = 8


def _run(lay, carts, clock, lc, **fleet_args):
    """The fleet over ``carts`` until it finishes (at most an hour of simulated time);
    (result, ticks on which two carts stood on one tile)."""
    bus = Bus(lc, clock.monotonic, clock.utime)
    fleet = Fleet(CommandPublisher(bus, clock, sender="fleet@test"), lay, clock,
                  [c.rid for c in carts], settle_s=1.5, trigger_s=2.0, detour_s=20.0,
                  dead_s=15.0, **fleet_args)
    for c in carts:
        bus.subscribe(channels.channel("RMMT_STATUS", c.rid), fleet.on_status, S)
    meets, took = drive(fleet, carts, lc, clock)
    assert fleet.finished, f"not finished after {took:.0f} s"
    for c in carts:
        c.close()
    return fleet.result(), meets


@pytest.fixture(scope="module")
def first(tmp_path_factory):
    """The first run: robot 1 silent after DIES_AFTER tiles; its result JSON written as
    ``fleet --json`` writes it (with the top-up's command line)."""
    d = tmp_path_factory.mktemp("topup")
    (d / "aisles.layout").write_text(ROOM)
    lay = load(d / "aisles.layout")
    clock, lc = FakeClock(1_700_000_000.0), lcm.LCM("memq://")
    carts = [TileCart(lc, clock, 0, (0, 0), 90, d / "r0.sqlite", layout=lay.name),
             TileCart(lc, clock, 1, (8, 6), 270, d / "r1.sqlite", DIES_AFTER, lay.name)]
    res, meets = _run(lay, carts, clock, lc, name="aisles-auto")
    args = build_parser().parse_args(["fleet", str(d / "aisles.layout"), "--robot", "0",
                                      "--robot", "1", "--json", str(d / "fleet.json")])
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = fleet_cli.report(args, lay, res)
    res = json.loads((d / "fleet.json").read_text())
    return dict(dir=d, lay=lay, clock=clock, carts=carts, res=res, meets=meets, code=code,
                out=out.getvalue(), err=err.getvalue())


def test_a_dead_scanner_leaves_the_tiles_under_and_next_to_its_cart_and_the_result_names_them(first):
    res, carts, lay = first["res"], first["carts"], first["lay"]
    assert carts[1].dead and list(res["dead"]) == ["1"] and first["meets"] == 0
    free = set(lay.free_tiles())
    truth = set(carts[0].acquired) | set(carts[1].acquired)
    left = {tuple(t) for t in res["left_unscanned"]}
    assert free - truth, "the dead cart left no tile: the room does not test the top-up"
    last = carts[1].acquired[-1]              # written by the daemon, never reported done
    assert left == (free - truth) | {last}
    assert last in {tuple(t) for t in res["under_parked"]}
    assert {tuple(t) for t in res["under_parked"]} <= left
    assert {tuple(o["tile"]) for o in res["out_of_reach"]} <= left
    assert res["topup"]["tiles"] == [tile_name(*t) for t in sorted(left)]
    assert res["topup"]["robots"] == [0]      # the live one; the dead one's daemon is gone
    cmd = shlex.split(res["topup"]["command"])
    assert cmd[:4] == ["python", "-m", "host.rmmt", "fleet"]
    again = build_parser().parse_args(cmd[3:])
    assert again.robot == [0] and again.only_tiles == str(first["dir"] / "fleet.json")
    assert again.name == "aisles-topup" and again.json == str(first["dir"] / "fleet-topup.json")
    assert (again.settle, again.trigger, again.dead_after) == (3.0, 2.0, 30.0)
    # the operator's report: the tiles, why, and the same command
    assert first["code"] == 0 and json.loads(first["out"])["topup"]["command"] == res["topup"]["command"]
    note = first["err"]
    assert f"{len(left)} tile(s) not scanned: {', '.join(res['topup']['tiles'])}" in note
    under = [tile_name(*xy) for xy in res["under_parked"]]
    assert tile_name(*last) in under
    assert "robot 1 dead" in note and f"under or next to its cart: {', '.join(under)}" in note
    assert res["topup"]["command"] in note and "once the cart is moved away" in note


@pytest.mark.parametrize("robots", [[0], [0, 1]], ids=["the-live-one", "with-the-dead-one-restarted"])
def test_the_top_up_acquires_exactly_the_tiles_left_and_the_merge_completes_the_room(first, robots, tmp_path):
    lay, d, res0 = first["lay"], first["dir"], first["res"]
    only = topup.only_tiles(str(d / "fleet.json"), lay)
    assert sorted(only) == sorted(tuple(t) for t in res0["left_unscanned"])
    # the dead cart pushed away: robot 0 where it stopped (its daemon and dataset go on),
    # robot 1, its daemon restarted on a new dataset, at the far corner from robot 0
    r0 = first["carts"][0]
    clock, lc = FakeClock(first["clock"].time() + 600.0), lcm.LCM("memq://")
    r0_db = tmp_path / "r0.sqlite"
    r0_db.write_bytes((d / "r0.sqlite").read_bytes())
    carts = [TileCart(lc, clock, 0, r0.tile, r0.heading, r0_db, layout=lay.name)]
    if 1 in robots:
        far = max((t for t in lay.free_tiles() if lay.is_free(t[0], t[1] + 1)),
                  key=lambda t: abs(t[0] - r0.tile[0]) + abs(t[1] - r0.tile[1]))
        carts.append(TileCart(lc, clock, 1, far, 90, tmp_path / "r1-topup.sqlite", layout=lay.name))
    res, meets = _run(lay, carts, clock, lc, only=only, name="aisles-topup")
    assert res["ok"] and not res["dead"] and meets == 0
    got = [t for c in carts for t in c.acquired]
    assert sorted(got) == sorted(only) and len(got) == len(set(got))
    assert res["left_unscanned"] == [] and res["topup"] is None
    assert res["only_tiles"] == [tile_name(*t) for t in only]
    sources = [r0_db, d / "r1.sqlite"] + ([tmp_path / "r1-topup.sqlite"] if 1 in robots else [])
    m = merge(sources, tmp_path / "merged.sqlite", lay)
    assert m["missing"] == [] and m["tiles"] == m["free_tiles"] == len(lay.free_tiles())
    ds = Dataset(tmp_path / "merged.sqlite", create=False)
    rows = ds.samples(current_only=False)
    ds.close()
    tiles = [(r["tile_x"], r["tile_y"]) for r in rows]
    assert sorted(tiles) == sorted(lay.free_tiles())                   # every free tile once
    last = first["carts"][1].acquired[-1]
    [dup] = m["duplicates"]                                            # the tile seen by no host
    assert tuple(dup["tile"]) == last and dup["kept"]["scan"] == "aisles-topup"
    assert [e["scan"] for e in dup["dropped"]] == ["aisles-auto"]
    assert dup["kept"]["utime"] > dup["dropped"][0]["utime"]
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        assert main(["merge", str(tmp_path / "m2.sqlite"), *map(str, sources),
                     "--layout", str(d / "aisles.layout")]) == 0
    name, src = tile_name(*last), d / "r1.sqlite"
    assert "0 missing" in out.getvalue() and f"(latest kept: {name})" in out.getvalue()
    [by] = [c.rid for c in carts if last in c.acquired]
    kept = tmp_path / "r1-topup.sqlite" if by == 1 else r0_db
    assert (f"merge: {name}: kept R{by} aisles-topup ({kept}), the later; "
            f"dropped R1 aisles-auto ({src})") in out.getvalue()


def test_a_top_up_of_fewer_tiles_than_scanners_goes_to_the_nearest(room):
    lay = load(room)
    clock, lc = FakeClock(1_700_000_000.0), lcm.LCM("memq://")
    carts = [TileCart(lc, clock, 0, (0, 0), 90), TileCart(lc, clock, 1, (8, 6), 270)]
    res, meets = _run(lay, carts, clock, lc, only=[(7, 4)])          # H5: robot 1's side
    assert res["ok"] and meets == 0 and res["left_unscanned"] == []
    assert carts[0].acquired == [] and carts[1].acquired == [(7, 4)]
    assert [p["tiles"] for p in res["parts"]] == [0, 1]


def test_a_top_up_tile_no_cart_can_reach_is_left_and_named(tmp_path):
    (tmp_path / "pocket.layout").write_text('name = "pocket"\n---\n.......\n.###...\n.#.#...\n'
                                            '.###...\n.......\n')
    lay = load(tmp_path / "pocket.layout")
    clock, lc = FakeClock(1_700_000_000.0), lcm.LCM("memq://")
    carts = [TileCart(lc, clock, 0, (0, 0), 90)]
    res, meets = _run(lay, carts, clock, lc, only=[(2, 2), (5, 0)])   # C3 walled in
    assert carts[0].acquired == [(5, 0)] and res["left_unscanned"] == [[2, 2]]
    args = build_parser().parse_args(["fleet", str(tmp_path / "pocket.layout"), "--robot", "0",
                                      "--only-tiles", "C3,F1", "-q"])
    err = io.StringIO()
    with contextlib.redirect_stderr(err):
        fleet_cli.report(args, lay, res)
    assert "1 tile(s) not scanned: C3 (not reached" in err.getvalue()
    assert "--only-tiles C3 --name pocket-topup" in err.getvalue()


def test_the_merge_of_the_first_run_names_the_missing_tiles_and_its_json_feeds_the_top_up(
        first, tmp_path, capsys):
    d, lay, carts = first["dir"], first["lay"], first["carts"]
    argv = ["merge", str(tmp_path / "m.sqlite"), str(d / "r0.sqlite"), str(d / "r1.sqlite"),
            "--layout", str(d / "aisles.layout"), "--json", str(tmp_path / "m.json")]
    assert main(argv) == 0
    out = capsys.readouterr().out
    missing = set(lay.free_tiles()) - set(carts[0].acquired) - set(carts[1].acquired)
    names = ", ".join(tile_name(*t) for t in sorted(missing, key=lambda t: (t[1], t[0])))
    assert f"merge: missing {names}; scan them with" in out
    assert f"--only-tiles {tmp_path / 'm.json'}" in out
    assert set(topup.only_tiles(str(tmp_path / "m.json"), lay)) == missing


def test_the_merge_refuses_one_dataset_given_twice(first, tmp_path):
    d = first["dir"]
    err = check_usage_error(main, ["merge", str(tmp_path / "m.sqlite"), str(d / "r0.sqlite"),
                                   str(d / "r1.sqlite"), str(d / "r0.sqlite"),
                                   "--layout", str(d / "aisles.layout")], names=["given twice"])
    assert "r0.sqlite" in err and not (tmp_path / "m.sqlite").exists()


# -- --only-tiles errors: exit 2 naming the tile or the field (before any bus is opened) --

def _fleet(layout, only):
    return ["fleet", str(layout), "--robot", "0", "--only-tiles", only, "--lcm-url", "memq://"]


@pytest.fixture
def room(tmp_path):
    (tmp_path / "aisles.layout").write_text(ROOM)
    return tmp_path / "aisles.layout"


@pytest.mark.parametrize("only,names", [
    ("A1,J3", ["J3", "not in layout 'aisles'"]),             # 9 columns: A to I
    ("A1,C6", ["C6", "rack"]),                               # a rack of the top row
    ("", ["no tiles"]),
    (" , ", ["no tiles"]),
    ("A1,3B", ["'3B'", "not a tile name"]),
    ("A0", ["'A0'", "not a tile name"]),
])
def test_only_tiles_names_a_bad_tile(room, only, names):
    check_usage_error(main, _fleet(room, only), names=names)


@pytest.mark.parametrize("content,names", [
    ({"layout": "aisles", "acquired": 3}, ["'under_parked'", "'out_of_reach'", "'missing'"]),
    ({"layout": "aisles", "under_parked": []}, ["'out_of_reach'"]),
    ({"layout": "lab", "missing": [[0, 0]]}, ["'layout'", "'lab'"]),
    ({"under_parked": [[0, 0]], "out_of_reach": [{"robot": 1}]}, ["out_of_reach[0]", "'tile'"]),
    ({"under_parked": [[0, "x"]], "out_of_reach": []}, ["under_parked[0]"]),
    ({"under_parked": [], "out_of_reach": []}, ["no tiles"]),
    ({"missing": [[3, 5]]}, ["D6", "rack"]),
    ([1, 2], ["not a fleet or merge result"]),
])
def test_only_tiles_names_what_a_result_file_lacks(room, tmp_path, content, names):
    f = tmp_path / "res.json"
    f.write_text(json.dumps(content))
    check_usage_error(main, _fleet(room, str(f)), names=names)


def test_only_tiles_of_a_file_that_cannot_be_read_is_an_io_error(room, tmp_path, capsys):
    assert main(_fleet(room, str(tmp_path / "none.json"))) == 1
    err = capsys.readouterr().err
    assert "cannot read" in err and "none.json" in err and "Traceback" not in err


def test_only_tiles_reads_names_a_fleet_result_and_a_merge_result(room, tmp_path):
    lay = load(room)
    assert topup.only_tiles("b1, A2,B1", lay) == [(1, 0), (0, 1)]      # each once, in order
    (tmp_path / "f.json").write_text(json.dumps({
        "layout": "aisles", "under_parked": [[4, 3]], "out_of_reach": [{"robot": 0, "tile": [5, 3]}],
        "left_unscanned": [[4, 3], [5, 3], [8, 0]]}))
    assert topup.only_tiles(str(tmp_path / "f.json"), lay) == [(4, 3), (5, 3), (8, 0)]
    (tmp_path / "m.json").write_text(json.dumps({"layout": "aisles", "missing": [[0, 6]]}))
    assert topup.only_tiles(str(tmp_path / "m.json"), lay) == [(0, 6)]
