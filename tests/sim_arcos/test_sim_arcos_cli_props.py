"""``python -m sim.arcos``: every bad value is a usage error naming it (exit 2), never a
traceback, never silently another meaning; bad world files name file:line:field."""
from __future__ import annotations

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from cli_props import (BAD_NUMBERS, check_usage_error, negative_numbers, out_of_port_range,
                       refuse_to_serve)
from sim.arcos.cli import main

FLOAT_OPTS = ["--sip-cycle", "--physics-hz", "--gt-rate", "--watchdog", "--latency", "--jitter",
              "--slip-noise", "--byte-loss", "--corrupt", "--drop-link-at", "--restore-after"]

never_serve = refuse_to_serve("sim.arcos.simulator", "Simulator")


@settings(max_examples=60, deadline=None)
@given(st.sampled_from(FLOAT_OPTS), BAD_NUMBERS)
def test_non_numbers_and_nan_rejected(opt, text):
    check_usage_error(main, [f"{opt}={text}"], names=[opt])


@settings(max_examples=60, deadline=None)
@given(st.sampled_from(FLOAT_OPTS), negative_numbers())
def test_negative_values_rejected(opt, text):
    check_usage_error(main, [f"{opt}={text}"], names=[opt])


@settings(max_examples=40, deadline=None)
@given(out_of_port_range().filter(lambda t: t != "0"))
def test_tcp_port_out_of_range(text):
    check_usage_error(main, [f"--tcp-port={text}"], names=["--tcp-port"])


@pytest.mark.parametrize("argv,name", [
    (["--startup-delay", "nan"], "--startup-delay"), (["--startup-delay", "2-1"], "--startup-delay"),
    (["--startup-delay", "inf"], "--startup-delay"), (["--robots", "0"], "--robots"),
    (["--robots", "2.5"], "--robots"), (["--tcp-port", "65535", "--robots", "2"], "65536"),
    (["--physics-hz", "1e9"], "--physics-hz"), (["--no-pty", "--no-tcp"], "nothing to serve"),
    (["--seed", "-1"], "--seed"), (["--start", "0,0,nan"], "--start"),
])
def test_named_usage_errors(argv, name):
    check_usage_error(main, argv, names=[name])


@pytest.mark.parametrize("body,expect", [
    ('[[robot]]\nname = "a"\nmodel = 5\n', ":3:robot[0].model"),
    ('[[robot]]\n[[robot]]\nmodel = "roomba"\n', ":3:robot[1].model"),
    ('[defaults]\nslip_noise = nan\n', ":2:defaults.slip_noise"),
    ('[[robot]]\nstart = [1, "x"]\n', ":2:robot[0].start"),
    ('[[robot]]\nmobilesim = 1\n', ":2:robot[0].mobilesim"),
    ('[[robot]]\nradius_m = true\n', ":2:robot[0].radius_m"),
    ('[world]\nwalls = [[0, 0, 1]]\n', ":2:world.walls"),
    (b'[[robot]]\nname = "\xe9t\xe9"\n', ":2: world file is not UTF-8"),
])
def test_bad_world_files_name_file_line_field(tmp_path, body, expect):
    w = tmp_path / "w.toml"
    (w.write_bytes if isinstance(body, bytes) else w.write_text)(body)
    err = check_usage_error(main, ["--world", str(w)])
    assert f"{w}{expect}" in err, err


def test_default_start_poses_side_by_side_facing_forward():
    from sim.arcos import build_config
    cfg = build_config(n_robots=3)
    assert [r.start for r in cfg.robots] == [(0.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 2.0, 0.0)]
    # driving straight ahead, no robot is in another's way (discs 0.6 m, 1 m apart)
    from sim.arcos.world import World
    import numpy as np
    y = np.array([r.start[1] for r in cfg.robots])
    rad = np.array([r.radius for r in cfg.robots])
    x0 = np.zeros(3)
    assert not World().blocked(x0, y, x0 + 5.0, y, rad).any()
