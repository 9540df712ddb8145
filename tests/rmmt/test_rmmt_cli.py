"""Command lines of the scanner: bad values exit 2 naming the option, never a traceback."""
from __future__ import annotations

from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from cli_props import BAD_NUMBERS, check_usage_error, negative_numbers, with_option
from onboard.rmmt_daq.__main__ import main as daq_main
from sim.rmmt.cli import main as sim_main
from sim.rmmt.demo import main as demo_main

REPO = Path(__file__).resolve().parents[2]
DAQ = ["--robot-id", "0", "--box", "/dev/null", "--dio", "virtual:cli", "--dataset", "/tmp/cli.sqlite",
       "--insecure"]
SEND = ["send", "--robot-id", "0", "f"]
SIM = ["--layout", str(REPO / "layouts" / "lab.layout")]

DAQ_NUMBERS = ["--settle", "--trigger", "--speed", "--accel", "--turn-rate", "--turn-accel",
               "--nudge-distance", "--nudge-angle", "--queue", "--cmd-freshness", "--box-timeout",
               "--box-retries", "--cart-offset", "--box-baud", "--robot-id", "--time-scale", "--time-anchor"]
DAQ_NONNEG = ["--settle", "--trigger", "--speed", "--queue", "--cmd-freshness", "--box-timeout",
              "--box-retries", "--box-baud", "--robot-id", "--time-scale", "--time-anchor"]
SIM_NUMBERS = ["--tau", "--bias", "--noise", "--open-prob", "--garble", "--cart-offset", "--node",
               "--seed", "--robot", "--time-scale"]
SEND_NUMBERS = ["--timeout", "--resend", "--retry-errors", "--robot-id"]
DEMO_NUMBERS = ["--tiles", "--lane-length", "--time-scale", "--garble", "--seed", "--settle",
                "--trigger"]


@settings(max_examples=40, deadline=None)
@given(st.sampled_from(DAQ_NUMBERS), BAD_NUMBERS)
def test_daemon_rejects_bad_numbers(opt, text):
    check_usage_error(daq_main, with_option(DAQ, opt, text), names=[opt])


@settings(max_examples=30, deadline=None)
@given(st.sampled_from(DAQ_NONNEG), negative_numbers())
def test_daemon_rejects_negative_numbers(opt, text):
    check_usage_error(daq_main, with_option(DAQ, opt, text), names=[opt])


@settings(max_examples=30, deadline=None)
@given(st.sampled_from(SIM_NUMBERS), BAD_NUMBERS)
def test_simulator_rejects_bad_numbers(opt, text):
    check_usage_error(sim_main, with_option(SIM, opt, text), names=[opt])


@settings(max_examples=20, deadline=None)
@given(st.sampled_from(SEND_NUMBERS), st.one_of(BAD_NUMBERS, negative_numbers()))
def test_sender_rejects_bad_numbers(opt, text):
    check_usage_error(daq_main, SEND[:1] + with_option(SEND[1:], opt, text), names=[opt])


@settings(max_examples=20, deadline=None)
@given(st.sampled_from(DEMO_NUMBERS), st.one_of(BAD_NUMBERS, negative_numbers()))
def test_demo_rejects_bad_numbers(opt, text):
    check_usage_error(demo_main, [f"{opt}={text}"], names=[opt])


@pytest.mark.parametrize("argv,needle", [
    (DAQ + ["--time-scale", "5"], "--time-anchor"),
    (DAQ + ["--start-tile", "1,2"], "--start-tile"),
    (DAQ + ["--start-tile", "1,1,45"], "heading 0, 90, 180 or 270"),
    (with_option(DAQ, "--dio", "nocolon"), "--dio"),
    (DAQ + ["--layout", str(REPO / "layouts" / "lab.layout"), "--start-tile", "3,4,0"], "not free floor"),
    (DAQ + ["--layout", "/nonexistent.layout"], "cannot read layout"),
    (SEND + ["bogus"], "unknown command 'bogus'"),
    (["send", "--robot-id", "0", "--script", "/nonexistent"], "--script"),
    (["send", "--robot-id", "0"], "no commands"),
    (SIM + ["--open-sensors", "3,99"], "--open-sensors"),
    (SIM + ["--start-tile", "3,4,0"], "--start-tile"),
])
def test_configuration_errors_exit_2(argv, needle):
    check_usage_error(daq_main if argv[:1] != ["--layout"] else sim_main, argv, names=[needle])


def test_a_bad_layout_file_names_line_and_column(tmp_path):
    bad = tmp_path / "bad.layout"
    bad.write_text('name = "b"\n---\n###\n#Z#\n###\n')
    err = check_usage_error(daq_main, DAQ + ["--layout", str(bad)])
    assert f"{bad}:4:2: unknown tile character 'Z'" in err


def test_an_unwritable_dataset_is_an_io_error(tmp_path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    rc = daq_main(with_option(DAQ, "--dataset", str(blocker / "sub" / "d.sqlite")))
    assert rc == 1
    assert "Traceback" not in capsys.readouterr().err


def test_script_parsing(tmp_path):
    from mrobot_common import rmmt_commands as cm
    from onboard.rmmt_daq.send import parse_script
    C = cm.C
    cmds = parse_script("start southbury\nacquire  # the first tile\nf*3\n\nl\nset-tile 1 2 90\n"
                        "nudge-forward 0.02\n", "s.txt")
    assert [c for c, _ in cmds] == [C.CMD_START, C.CMD_ACQUIRE, C.CMD_FORWARD, C.CMD_FORWARD,
                                    C.CMD_FORWARD, C.CMD_TURN_LEFT, C.CMD_SET_TILE, C.CMD_NUDGE_FORWARD]
    assert cmds[0][1] == {"argument": "southbury"} and cmds[6][1]["heading_deg"] == 90
    assert cmds[7][1] == {"nudge_m": 0.02}
    from mrobot_common.daemon import ConfigError
    for bad, where in [("f*0", "s.txt:1:"), ("jump", "s.txt:1:"), ("ok\nf x", "s.txt:1:"),
                       ("set-tile 1 2", "s.txt:1:"), ("acquire\nnudge-left -3", "s.txt:2:")]:
        with pytest.raises(ConfigError, match=where):
            parse_script(bad, "s.txt")


def test_demo_blocked_tiles_are_checked():
    check_usage_error(demo_main, ["--block", "abc"], names=["--block"])
    err = check_usage_error(demo_main, ["--layout", str(REPO / "layouts" / "lab.layout"),
                                        "--block", "0,0"])
    assert "not a free tile" in err
