"""``python -m host.console``: --help, bad values (property test), bad team file,
a port in use, and a clean SIGTERM shutdown of the real process."""
import signal
import socket
import subprocess
import sys
import time
import urllib.request

from hypothesis import given, settings, strategies as st

from cli_props import BAD_NUMBERS, check_usage_error, negative_numbers, out_of_port_range
from host.console.__main__ import main

NUMERIC = ["--snapshot-hz", "--heartbeat", "--deadman-timeout", "--stop-repeat-hz",
           "--stale-after"]


def test_help_names_every_option_and_the_exit_codes(capsys):
    try:
        main(["--help"])
    except SystemExit as e:
        assert e.code == 0
    out = capsys.readouterr().out
    for opt in ["--bind", "--port", "--team", "--lcm-url"] + NUMERIC:
        assert opt in out
    assert "127.0.0.1" in out and "exit codes" in out


@settings(max_examples=40, deadline=None)
@given(st.sampled_from(NUMERIC), st.one_of(BAD_NUMBERS, negative_numbers()))
def test_bad_numbers_exit_2_naming_the_option(opt, value):
    check_usage_error(main, [opt, value], names=(opt,))


@settings(max_examples=20, deadline=None)
@given(st.one_of(out_of_port_range().filter(lambda v: v != "0"), BAD_NUMBERS))
def test_bad_port_exits_2(value):
    check_usage_error(main, ["--port", value], names=("--port",))


def test_deadman_timeout_must_exceed_the_heartbeat():
    err = check_usage_error(main, ["--heartbeat", "1", "--deadman-timeout", "0.5",
                                   "--lcm-url", "memq://"])
    assert "--deadman-timeout" in err


def test_bad_team_file_names_the_field(tmp_path):
    f = tmp_path / "team.toml"
    f.write_text("[[robot]]\nid = 1\nmodel = \"roomba\"\n")
    err = check_usage_error(main, ["--team", str(f), "--lcm-url", "memq://"])
    assert str(f) in err and "model" in err


def test_port_in_use_is_a_link_error(py_env, capsys):
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    s.listen()
    try:
        rc = main(["--port", str(s.getsockname()[1]), "--lcm-url", "memq://", "--insecure"])
    finally:
        s.close()
    assert rc == 1
    assert "error:" in capsys.readouterr().err


def test_real_process_serves_and_stops_cleanly_on_sigterm(py_env):
    p = subprocess.Popen([sys.executable, "-m", "host.console", "--port", "0",
                          "--lcm-url", "memq://", "--insecure"], env=py_env, stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, text=True)
    try:
        line = p.stdout.readline()
        assert "scanner page http://127.0.0.1:" in line and line.rstrip().endswith("/scanner"), line
        line = p.stdout.readline()
        assert "serving http://127.0.0.1:" in line, line + p.stderr.read()
        url = line.split()[-1]
        with urllib.request.urlopen(url, timeout=5) as r:
            assert b"STOP ALL" in r.read()
        line = p.stdout.readline()                 # the address with the control token
        assert "to control" in line and "/team?token=" in line, line
        with urllib.request.urlopen(line.split()[-1], timeout=5) as r:    # via the redirect
            assert b"STOP ALL" in r.read() and r.url == url
        t = time.monotonic()
        p.send_signal(signal.SIGTERM)
        assert p.wait(10) == 0
        assert time.monotonic() - t < 5
        assert "Traceback" not in p.stderr.read()
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()


def test_a_network_address_needs_https_or_insecure(tmp_path):
    err = check_usage_error(main, ["--bind", "0.0.0.0", "--lcm-url", "memq://",
                                   "--key-file", str(tmp_path / "none.key")])
    assert "--cert" in err and "--insecure" in err
    err = check_usage_error(main, ["--cert", str(tmp_path / "c.pem"), "--lcm-url", "memq://",
                                   "--insecure"])
    assert "--key" in err
    err = check_usage_error(main, ["--cert", str(tmp_path / "c.pem"), "--key",
                                   str(tmp_path / "k.pem"), "--lcm-url", "memq://", "--insecure"])
    assert "cannot load" in err


def test_a_bad_token_file_is_named(tmp_path):
    f = tmp_path / "token"
    f.write_text("short\n")
    f.chmod(0o600)
    assert "--token-file" in check_usage_error(main, ["--token-file", str(f), "--insecure",
                                                      "--lcm-url", "memq://"])
    f.write_text("a-long-enough-token-but-world-readable\n")
    f.chmod(0o644)
    assert "chmod 600" in check_usage_error(main, ["--token-file", str(f), "--insecure",
                                                   "--lcm-url", "memq://"])
