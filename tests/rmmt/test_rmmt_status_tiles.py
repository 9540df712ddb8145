"""The status message's ``tiles_total`` (free tiles of the daemon's layout) is counted once
per layout, and again when the daemon is given another layout or other rows."""
from __future__ import annotations

import dataclasses
from pathlib import Path
from types import SimpleNamespace

from mrobot_common import layout as L
from onboard.rmmt_daq.status import StatusPublisher

LAB = Path(__file__).resolve().parents[2] / "layouts" / "lab.layout"


def test_free_tiles_counted_once_and_again_when_the_layout_changes(monkeypatch):
    lay = L.load(LAB)
    calls = []
    real = L.Layout.free_tiles
    monkeypatch.setattr(L.Layout, "free_tiles", lambda self: calls.append(1) or real(self))
    d = SimpleNamespace(cfg=SimpleNamespace(layout=lay))
    pub = StatusPublisher(d)
    n = len(real(lay))
    assert [pub._free_tiles() for _ in range(5)] == [n] * 5 and len(calls) == 1
    rows = list(lay.rows)
    rows[1] = rows[1][:3] + "#" + rows[1][4:]                  # one more wall tile
    smaller = dataclasses.replace(lay, rows=tuple(rows))
    d.cfg.layout = smaller
    assert lay.is_free(3, lay.ny - 2)                           # (a floor tile of the lab)
    assert pub._free_tiles() == len(real(smaller)) == n - 1
    lay.rows = tuple(rows)                                     # rows replaced in place
    d.cfg.layout = lay
    assert pub._free_tiles() == len(real(smaller))
    d.cfg.layout = None
    assert pub._free_tiles() == 0
