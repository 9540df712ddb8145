import os
import re
from pathlib import Path

import numpy as np
import pytest

from host.localizer import error_analysis as EA
from host.localizer import thesis_data as T
from host.localizer.board import THESIS_BOARD as B, group_frame_rotation
from host.localizer.refine import project_world


@pytest.mark.parametrize("dist", T.DISTANCES)
def test_table_rows_are_rotated_copies_of_row_one(dist):
    """Tables 3.1-3.5: group g's pose is row 1 rotated by -30 deg (g-1), which is how the
    analysis maps the board frame into each group's frame."""
    R, C = EA.true_pose(dist)
    for g, (label, pos, axis) in enumerate(T.POSES[dist], start=1):
        assert label.split(",")[0] == str(g)
        Rg = group_frame_rotation(g)
        assert np.allclose(Rg @ C, pos, atol=0.02)
        assert np.allclose(Rg @ np.array(T.POSES[dist][0][2]), axis, atol=2e-4)


def test_thesis_camera_sees_every_marker():
    for d in T.DISTANCES:
        R, C = EA.true_pose(d)
        px = project_world(EA.THESIS_INTRINSICS, B.world(B.marker_ids()), R, C)
        assert np.all((px > 0) & (px < [640, 480]))


def test_groups_and_board():
    assert B.group(1, 1, 3) == [101, 105, 109]
    assert B.group(2, 5, 3) == [205, 209, 201]
    assert B.group(3, 1, 4) == [301, 304, 307, 310]
    W = B.world(B.group(3, 1, 3))
    assert np.allclose(np.linalg.norm(W, axis=1), 341.6)
    assert len(B.markers()) == 36
    assert np.allclose(np.diff(np.sort(np.array(list(B.corners().values()))[:, 0]))[
        np.diff(np.sort(np.array(list(B.corners().values()))[:, 0])) > 0], 48.8)


def _seed_path() -> Path:
    """The dissertation's text: $MROBOT_SEED_TEXT, else shared/seed/dissertation.txt
    beside the checkout (or beside one of its parent folders)."""
    if os.environ.get("MROBOT_SEED_TEXT"):
        return Path(os.environ["MROBOT_SEED_TEXT"])
    for parent in Path(__file__).resolve().parents:
        cand = parent / "shared" / "seed" / "dissertation.txt"
        if cand.exists():
            return cand
    return Path("shared/seed/dissertation.txt")


SEED = _seed_path()


def _seed_table(number):
    """Rows (lists of cells) of Table 3.<number> as printed in the seed text: the body
    (not the list of tables), every tab-separated line whose first cell is a landmark
    group ("1,5,9") or a distance ("2.5"), up to the next caption."""
    lines = SEED.read_text(encoding="utf-8").splitlines()
    starts = [i for i, line in enumerate(lines) if line.startswith(f"Table 3.{number}:")]
    assert len(starts) == 2, f"Table 3.{number}: {len(starts)} captions"   # contents + body
    rows = []
    for line in lines[starts[1] + 1:]:
        if line.startswith(("Table ", "Figure ", "(a)")):
            break
        cells = [c.strip() for c in line.split("\t")]
        if re.fullmatch(r"\d+(,\d+)+|\d+(\.\d+)?", cells[0]) and len(cells) >= 5:
            rows.append(cells)
    return rows


def _num(text):
    return float(text.replace("\u2212", "-"))


@pytest.mark.skipif(not SEED.exists() and not os.environ.get("MROBOT_SEED_TEXT"),
                    reason=f"the dissertation text is not beside this checkout ({SEED}): "
                           "put shared/seed/dissertation.txt beside it or set MROBOT_SEED_TEXT")
def test_thesis_data_transcription():
    """Every number of thesis_data against the tables parsed from the dissertation text
    (skipped, with the reason, on a clone that has no copy of it; CI has one)."""
    assert SEED.exists(), f"dissertation text not found ({SEED}); set MROBOT_SEED_TEXT"
    for j, d in enumerate(T.DISTANCES):
        rows = _seed_table(1 + j)                                   # Tables 3.1-3.5
        assert [r[0] for r in rows] == [p[0] for p in T.POSES[d]]
        for r, (lab, pos, ax) in zip(rows, T.POSES[d]):
            assert tuple(_num(x) for x in r[1:4]) == pos, (d, lab)
            assert tuple(_num(x) for x in r[4].strip("[]").split(",")) == ax, (d, lab)
        for first, table in ((6, T.ERRORS_3), (12, T.ERRORS_4)):  # 3.6-3.10, 3.12-3.16
            rows = _seed_table(first + j)
            assert len(rows) == 12 and len(table[d]) == 12
            for r, (lab, vals) in zip(rows, table[d]):
                assert r[0] == lab and len(r) == 13
                assert tuple(_num(x) for x in r[1:]) == vals, (first + j, lab)
    for number, table in ((11, T.STD_3), (17, T.STD_4)):          # Tables 3.11, 3.17
        rows = _seed_table(number)
        assert [float(r[0]) for r in rows] == list(T.DISTANCES)
        for r in rows:
            assert tuple(_num(x) for x in r[1:]) == table[float(r[0])], (number, r[0])
    # Table 3.6: E_z, E_theta identical for the same landmark set in another order
    for dist in T.DISTANCES:
        rows = dict(T.ERRORS_3[dist])
        assert rows["1,5,9"][2:4] == rows["5,9,1"][2:4] == rows["9,1,5"][2:4]


def test_analysis_noise_free_is_exact():
    res = EA.run_analysis(sigma_px=1e-9, trials=2, n_landmarks=(3, 4))
    for key, e in res.errors.items():
        assert np.isfinite(e).all(), key
        assert np.abs(e[..., :3]).max() < 1e-3 and e[..., 3].max() < 1e-4
    assert sum(res.failures.values()) == 0


def test_analysis_std_tracks_cramer_rao():
    res = EA.run_analysis(sigma_px=0.5, trials=40, seed=3, n_landmarks=(4,), distances=(3.0,))
    for c in (1, 2, 3):
        ratio = res.std(4, 3.0, c)[:3] / res.crb[(4, 3.0, c)][:3]
        assert np.all((ratio > 0.8) & (ratio < 1.25)), ratio


def test_pixels_provider_is_used(tmp_path):
    seen = []

    def provider(case):
        seen.append((case.distance_m, case.circle, case.group, case.n_landmarks))
        px = project_world(case.intrinsics, case.world, case.R, case.C)
        if case.group == 3:
            return None                       # "not detected"
        shift = np.zeros_like(px)
        shift[:, 0] = 1.0                     # every detection 1 px to the right
        return px + shift

    res = EA.run_analysis(sigma_px=0.5, trials=1, provider=provider, n_landmarks=(4,),
                          distances=(2.0,))
    assert len(seen) == 36
    e = res.errors[(4, 2.0, 1)]
    assert np.isnan(e[2]).all() and np.isfinite(e[0]).all()
    assert e[0, 0, 3] > 0.02                 # the 1 px bias tilts the axis (1/1628 rad)
    # only what was asked for is analysed, and the report shows just that
    assert sorted(res.errors) == [(4, 2.0, 1), (4, 2.0, 2), (4, 2.0, 3)]
    text = EA.format_tables(res)
    assert "Table 3.12: 2 meters away, 4 landmarks" in text and "Table 3.17:" in text
    assert "Table 3.6:" not in text and "Table 3.13:" not in text
    assert "2 m: " in text and "2.5 m: " not in text
    # group 3 was "not detected": its rows are NaN in the per-row table, the others not
    tab = res.first_trial_table(4, 2.0)
    assert np.isnan(tab[2]).all() and np.isfinite(np.delete(tab, 2, axis=0)).all()


def test_tables_and_plots(tmp_path, capsys):
    from host.localizer.__main__ import main
    assert main(["tables", "--quick", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    for n in list(range(6, 18)):
        assert f"Table 3.{n}:" in out
    assert "thesis" in out and "CRB" in out
    for name in ("fig_3_6_std_3_landmarks.png", "fig_3_7_std_4_landmarks.png"):
        data = (tmp_path / name).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 10000
    assert (tmp_path / "summary.json").exists()
