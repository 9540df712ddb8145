"""`python -m host.localizer solve`: bad input, the batched stream against the per-line
reference, streaming, and the property tests of every host.localizer parser."""
import json
import os
import select
import subprocess
import sys

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from cli_props import BAD_NUMBERS, check_usage_error, negative_numbers
from host.localizer import __main__ as loc_main
from host.localizer import cli_solve, gn_native
from host.localizer import intrinsics as I
from host.localizer.solver import solve

from loc_synth import noisy_views

T = I.THESIS_INTRINSICS
CAM = {"fc": list(T.fc), "cc": list(T.cc), "kc": list(T.kc)}


def _obj(W, P, **extra):
    d = dict(CAM, world=np.asarray(W).tolist(), pixels=np.asarray(P).tolist())
    d.update(extra)
    return d


def _run(data: bytes, *args, env):
    return subprocess.run([sys.executable, "-m", "host.localizer", "solve", *args],
                          input=data, capture_output=True, env=env, timeout=120)


@pytest.fixture(scope="module")
def views():
    return noisy_views(T, 40, 5, 21, 0.0, 0.0)


# ------------------------------------------------------------------ bad input
def test_non_utf8_input_stops_with_exit_2_after_the_lines_before(views, py_env, repo_root):
    W, P = views[:2]
    good = json.dumps(_obj(W[0, :4], P[0, :4])).encode()
    data = good + b"\n" + good + b"\n{\"id\": \"caf\xe9\"}\n" + good + b"\n"
    res = _run(data, env=py_env)
    err = res.stderr.decode()
    assert res.returncode == 2, err
    assert "Traceback" not in err
    assert "<stdin>:3: not UTF-8 text (byte 0xe9 at column 12)" in err
    out = res.stdout.decode().splitlines()
    assert [json.loads(x)["line"] for x in out] == [1, 2]      # nothing after it
    # a binary file (e.g. an image given by mistake)
    res = _run(b"\x89PNG\r\n\x1a\n\x00\x00\xff\xd8", env=py_env)
    assert res.returncode == 2 and b"not UTF-8" in res.stderr and res.stdout == b""


@pytest.mark.parametrize("field, value, name", [
    ("world", [[True, 0, 0], [0, 244, 0], [-244, 0, 0], [0, -244, 0]], "'world'"),
    ("pixels", [[150.4, 257.0], [346.8, False], [515.7, 234.1], [314.4, 102.7]], "'pixels'"),
    ("fc", [True, True], "'fc'"),
    ("cc", [333.9, False], "'cc'"),
    ("kc", [True, 0, 0, 0, 0], "'kc'"),
    ("alpha_c", False, "'alpha_c'"),
    ("prior", {"position": [True, 0, 1500]}, "'prior.position'"),
    ("prior", {"position": [0, 0, 1500], "sigma_mm": True}, "'prior.sigma_mm'"),
])
def test_booleans_are_not_numbers(views, field, value, name):
    W, P = views[:2]
    cache = {}
    ok_line = json.dumps(_obj(W[1, :4], P[1, :4], fc=[1, 1] if field == "fc" else T.fc))
    d = _obj(W[0, :4], P[0, :4])
    d[field] = value
    lines = [ok_line.encode(), json.dumps(d).encode()]
    res, _, stop = cli_solve.solve_lines(lines, None, 1.0, True, cache, gn_native.kernel())
    assert stop is None and isinstance(res[0], bytes)     # the good line was solved
    assert isinstance(res[1], dict) and res[1]["ok"] is False and name in res[1]["error"], res[1]
    # and the per-line reference agrees
    o = cli_solve.solve_line(json.dumps(d))
    assert o["ok"] is False and name in o["error"]


def test_boolean_intrinsics_in_a_file_are_rejected(tmp_path):
    f = tmp_path / "cam.json"
    f.write_text(json.dumps({"fc": [1600, True], "cc": [320, 240]}))
    with pytest.raises(I.IntrinsicsError, match="'fc'.*boolean"):
        I.load(f)
    f.write_text(json.dumps({"fc": [1600, 1600], "cc": [320, 240], "width": True}))
    with pytest.raises(I.IntrinsicsError, match="'width'"):
        I.load(f)


def test_missing_input_file_is_an_io_error(tmp_path, capsys):
    assert loc_main.main(["solve", str(tmp_path / "nope.jsonl")]) == 1
    assert "cannot open" in capsys.readouterr().err


def test_other_bad_values_per_line(views):
    W, P = views[:2]
    cases = [
        (dict(_obj(W[0, :4], P[0, :4]), world=[[None, 0, 0]] * 4), "got null"),
        (dict(_obj(W[0, :4], P[0, :4]), world=[["1", 0, 0]] * 4), "'world'"),
        (dict(_obj(W[0, :4], P[0, :4]), pixels=[[1, 2, 3]] * 4), "'pixels'"),
        (dict(_obj(W[0, :4], P[0, :3])), "pixels 3"),
        (dict(_obj(W[0, :2], P[0, :2])), "at least 3"),
    ]
    lines = [json.dumps(c).encode() for c, _ in cases] + [b"[NaN]", b"{\"world\": 1e400}"]
    res, _, _ = cli_solve.solve_lines(lines, None, 1.0, True, {}, gn_native.kernel())
    for (c, text), r in zip(cases, res):
        assert r["ok"] is False and text in r["error"], (text, r)
    assert "invalid JSON" in res[-2]["error"] and "invalid JSON" in res[-1]["error"]


# ----------------------------------------------- batched stream = reference
def _mixed_lines(views):
    W, P, _, _, Rt, Ct = views
    rng = np.random.default_rng(5)
    lines = []
    for i in range(len(W)):
        k = (3, 4, 5)[i % 3]
        extra = {"id": f"f{i}"} if i % 4 else {}
        if k == 3 or i % 5 == 0:
            extra["prior"] = {"position": (Ct[i] + rng.normal(size=3) * 50).tolist()}
            if i % 2:
                extra["prior"]["rotation"] = Rt[i].tolist()
                extra["prior"]["sigma_deg"] = 3
        lines.append(json.dumps(_obj(W[i, :k], P[i, :k], **extra)))
        if i % 7 == 3:
            lines.append('{"fc": [1, 1], "cc": [0, 0], "world": [[0, 0, 0]], "pixels": [[1, 1]]}')
        if i % 11 == 5:
            lines.append("{broken")
    return lines


def test_batched_stream_equals_the_per_line_path(views, py_env):
    lines = _mixed_lines(views)
    res = _run(("\n".join(lines) + "\n").encode(), "--sigma-px", "0.5", env=py_env)
    assert res.returncode == 0, res.stderr
    out = [json.loads(x) for x in res.stdout.decode().splitlines()]
    assert len(out) == len(lines)
    for n, (line, o) in enumerate(zip(lines, out), 1):
        ref = cli_solve.solve_line(line, sigma_px=0.5)
        ref["line"] = n
        assert o == json.loads(json.dumps(ref)), n          # the same C kernel: identical
    assert sum(o["ok"] for o in out) >= 30


def test_stream_agrees_with_the_numpy_reference(views):
    lines = _mixed_lines(views)[:25]
    res, _, _ = cli_solve.solve_lines([x.encode() for x in lines], None, 0.5, True, {},
                                      gn_native.kernel())
    for line, r in zip(lines, res):
        o = json.loads(r + b"}") if isinstance(r, bytes) else r
        d = json.loads(line) if line.startswith("{\"fc") else None
        if d is None or "world" not in d or len(d["world"]) < 3:
            continue
        prior = d.get("prior")
        if prior:
            prior = dict(prior)
        ref = solve(T, np.array(d["world"]), np.array(d["pixels"]), prior=prior,
                    sigma_px=0.5, native=False).to_dict()
        assert o["ok"] == ref["ok"] and o["selected_by"] == ref["selected_by"]
        assert o["chosen"] == ref["chosen"] and len(o["candidates"]) == len(ref["candidates"])
        if ref["ok"]:
            assert np.allclose(o["position"], ref["position"], atol=1e-3)
            assert np.allclose(o["covariance"], ref["covariance"],
                               atol=1e-4 * np.abs(ref["covariance"]).max())


def test_answers_stream_before_the_input_ends(views, py_env):
    """A live producer gets each answer without closing its end of the pipe."""
    W, P = views[:2]
    p = subprocess.Popen([sys.executable, "-m", "host.localizer", "solve"],
                         stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                         env=py_env)
    try:
        for i in range(3):
            p.stdin.write(json.dumps(_obj(W[i, :4], P[i, :4], id=i)).encode() + b"\n")
            p.stdin.flush()
            ready, _, _ = select.select([p.stdout], [], [], 60)
            assert ready, "no answer while the input stays open"
            o = json.loads(p.stdout.readline())
            assert o["id"] == i and o["ok"] and o["line"] == i + 1
    finally:
        p.stdin.close()
        p.wait(timeout=60)
    assert p.returncode == 0


def test_last_line_without_newline_and_crlf(views, py_env):
    W, P = views[:2]
    a = json.dumps(_obj(W[0, :4], P[0, :4])).encode()
    res = _run(a + b"\r\n\r\n" + a, env=py_env)
    out = [json.loads(x) for x in res.stdout.decode().splitlines()]
    assert res.returncode == 0 and [o["line"] for o in out] == [1, 3]
    assert all(o["ok"] for o in out)


# ------------------------------------------------- property tests per parser
def _loc(argv):
    return loc_main.main(argv)


@given(st.one_of(BAD_NUMBERS, negative_numbers(), st.just("0"), st.just("-0")))
@settings(max_examples=40, deadline=None)
def test_solve_sigma_px_rejected(text):
    err = check_usage_error(_loc, ["solve", "--sigma-px=" + text, os.devnull],
                            names=["--sigma-px"])
    assert repr(text) in err


@given(st.one_of(BAD_NUMBERS, negative_numbers(), st.just("0")),
       st.sampled_from(["--sigma-px", "--trials", "--seed"]))
@settings(max_examples=40, deadline=None)
def test_tables_numbers_rejected(text, opt):
    if opt == "--seed" and text == "0":
        text = "-1"
    check_usage_error(_loc, ["tables", f"{opt}={text}"], names=[opt])


@given(st.one_of(BAD_NUMBERS, negative_numbers(), st.just("0")))
@settings(max_examples=30, deadline=None)
def test_calibrate_square_mm_rejected(text):
    check_usage_error(_loc, ["calibrate", "--square-mm=" + text, "--out", os.devnull, "x.png"],
                      names=["--square-mm"])


@given(st.one_of(BAD_NUMBERS, negative_numbers(), st.just("0")),
       st.sampled_from(["--sigma-px", "--gate", "--robot-id"]))
@settings(max_examples=40, deadline=None)
def test_daemon_numbers_rejected(text, opt):
    if opt == "--robot-id" and text == "0":
        text = "1000000"
    check_usage_error(_loc, ["daemon", f"{opt}={text}"], names=[opt])


@given(st.lists(st.sampled_from(["nan", "inf", "1", "x", ""]), min_size=1, max_size=4))
@settings(max_examples=30, deadline=None)
def test_daemon_initial_pose_rejected(parts):
    text = ",".join(parts)
    if len(parts) == 3 and all(p == "1" for p in parts):
        return                                           # a valid pose
    check_usage_error(_loc, ["daemon", "--initial-pose", text, "--lcm-url", "memq://"],
                      names=["--initial-pose"])


@given(st.sampled_from(["--threshold=bogus", "--bogus", "--json=1"]))
@settings(max_examples=5, deadline=None)
def test_detect_bad_options_rejected(arg):
    check_usage_error(_loc, ["detect", arg, "x.png"], names=[arg.split("=")[0]])


@given(st.text(alphabet="-bdilu", min_size=3, max_size=8).filter(lambda t: t != "--build"))
@settings(max_examples=20, deadline=None)
def test_gn_native_unknown_options_rejected(arg):
    if not arg.startswith("--") or arg in ("--b", "--bu", "--bui", "--buil", "--build"):
        arg = "--x" + arg
    check_usage_error(gn_native.main, [arg], names=[arg])


# ----------------------------------------------------------- gn_native --build
def test_gn_native_build_flag_does_what_it_says(monkeypatch, tmp_path, capsys):
    monkeypatch.setenv("MROBOT_NATIVE_DIR", str(tmp_path))
    assert gn_native.main([]) == 1                      # report only: nothing built
    assert list(tmp_path.iterdir()) == []
    assert "not built" in capsys.readouterr().err
    assert gn_native.main(["--build"]) == 0
    assert gn_native.library_path(tmp_path).exists()
    assert gn_native.main([]) == 0                      # now it is there
    assert str(gn_native.library_path(tmp_path)) in capsys.readouterr().out
