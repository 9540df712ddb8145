import json
import subprocess
import sys

import numpy as np
import pytest

from host.localizer import __main__ as loc_main
from host.localizer import intrinsics as I
from host.localizer.board import THESIS_BOARD as B
from host.localizer.error_analysis import true_pose
from host.localizer.refine import project_world

T = I.THESIS_INTRINSICS


def _line(dist=2.0, n=4, prior=None, **extra):
    R, C = true_pose(dist)
    W = B.world(B.group(2, 1, n))
    px = project_world(T, W, R, C)
    obj = {"fc": list(T.fc), "cc": list(T.cc), "kc": list(T.kc), "world": W.tolist(),
           "pixels": px.tolist()}
    if prior is not None:
        obj["prior"] = prior
    obj.update(extra)
    return json.dumps(obj), R, C


def test_cli_round_trip_with_bad_lines(py_env, repo_root):
    good, R, C = _line(id="frame-7")
    three, R3, C3 = _line(2.5, 3, prior={"position": (true_pose(2.5)[1] + 100).tolist()})
    amb, _, _ = _line(3.0, 3)
    lines = [good, "{not json", json.dumps({"fc": [1, 1]}), "", three,
             json.dumps({"fc": [1600, 1600], "cc": [320, 240], "world": [[0, 0, 0]] * 3,
                         "pixels": [[1, 2]] * 3}),
             json.dumps({"fc": [1600, 1600], "cc": [320, 240], "kc": [1, 2],
                         "world": [[0, 0, 0]] * 3, "pixels": [[1, 2]] * 3}),
             amb, "[1, 2]"]
    res = subprocess.run([sys.executable, "-m", "host.localizer", "solve"],
                         input="\n".join(lines) + "\n", capture_output=True, text=True,
                         env=py_env, cwd=repo_root, timeout=60)
    assert res.returncode == 0, res.stderr
    out = [json.loads(x) for x in res.stdout.splitlines()]
    assert len(out) == 8                     # the empty line is skipped, nothing else lost
    o = out[0]
    assert o["ok"] and o["id"] == "frame-7" and o["line"] == 1
    assert np.allclose(o["position"], C, atol=1e-6)
    assert np.allclose(o["rotation"], R, atol=1e-9)
    assert np.allclose(o["axis"], R[2], atol=1e-9)
    assert len(o["candidates"]) >= 1 and 0 <= o["chosen"] < len(o["candidates"])
    assert np.array(o["covariance"]).shape == (6, 6)
    assert o["reprojection_px"] < 1e-6
    assert not out[1]["ok"] and "invalid JSON" in out[1]["error"]
    assert not out[2]["ok"] and "'cc'" in out[2]["error"]
    assert out[3]["ok"] and out[3]["selected_by"] in ("prior", "unique")
    assert np.allclose(out[3]["position"], C3, atol=1e-6)
    assert not out[4]["ok"] and "collinear" in out[4]["error"]
    assert not out[5]["ok"] and "'kc'" in out[5]["error"]
    assert not out[6]["ok"] and out[6]["selected_by"] == "ambiguous"
    assert len(out[6]["candidates"]) >= 2
    assert not out[7]["ok"] and "object" in out[7]["error"]
    assert "6 of 8 lines gave no pose" in res.stderr


def test_cli_intrinsics_file_and_input_file(tmp_path, capsys):
    cam = tmp_path / "cam.json"
    I.save(T, cam)
    good, R, C = _line()
    obj = json.loads(good)
    for k in ("fc", "cc", "kc"):
        del obj[k]
    f = tmp_path / "obs.jsonl"
    f.write_text(json.dumps(obj) + "\n")
    rc = loc_main.main(["solve", "--intrinsics", str(cam), str(f)])
    assert rc == 0
    o = json.loads(capsys.readouterr().out.splitlines()[0])
    assert o["ok"] and np.allclose(o["position"], C, atol=1e-6)


def test_cli_bad_intrinsics_file_exit_2(tmp_path, capsys):
    cam = tmp_path / "cam.json"
    cam.write_text('{"fc": [1, 2, 3], "cc": [1, 2]}')
    assert loc_main.main(["solve", "--intrinsics", str(cam)]) == 2
    assert "'fc'" in capsys.readouterr().err
    assert loc_main.main(["solve", str(tmp_path / "nope.jsonl")]) == 1     # I/O error


def test_help_lists_subcommands(capsys):
    with pytest.raises(SystemExit) as e:
        loc_main.main(["--help"])
    assert e.value.code == 0
    out = capsys.readouterr().out
    assert "solve" in out and "tables" in out
    with pytest.raises(SystemExit):
        loc_main.main(["solve", "--help"])
    out = capsys.readouterr().out
    assert "examples" in out and "exit codes" in out


def test_help_example_is_correct(monkeypatch, capsys):
    """The example line in `solve --help` really gives the Table 3.1 position."""
    from host.localizer import cli_solve
    line = cli_solve.EPILOG.split("echo '")[1].split("' |")[0]
    o = cli_solve.solve_line(line)
    assert o["ok"]
    assert np.allclose(o["position"], true_pose(2.0)[1], atol=1.0)
