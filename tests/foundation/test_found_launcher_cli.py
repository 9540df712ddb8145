"""The launcher's and the demo's command lines as a new user types them: NaN, negative
and out-of-range durations, an unknown name in --only, team files that are not UTF-8,
the auth choices; and a property test of both parsers (tests/cli_props.py)."""
from __future__ import annotations

import os
import subprocess
import sys
import textwrap
import time

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import cli_props
from mrobot_common.daemon import ConfigError
from mrobot_launch import __main__ as launcher
from mrobot_launch import demo
from mrobot_launch import team as team_mod
from mrobot_launch.table import DAEMONS


def team(tmp_path, body=None):
    p = tmp_path / "team.toml"
    p.write_text(textwrap.dedent(body or f"""
        [team]
        name = "t"
        log_dir = "{tmp_path / 'logs'}"
        [[process]]
        name = "sleeper"
        cmd = ["{{python}}", "-c", "import time; time.sleep(60)"]
    """))
    return p


@pytest.mark.parametrize("opt,value", [("--duration", "nan"), ("--duration", "inf"),
                                       ("--duration", "-5"), ("--duration", "0"),
                                       ("--grace", "-1"), ("--grace", "nan"),
                                       ("--backoff-max", "-3"), ("--backoff-max", "0.1"),
                                       ("--backoff-max", "nan")])
def test_bad_numbers_exit_2_naming_option_and_value(tmp_path, opt, value):
    err = cli_props.check_usage_error(launcher.main, [str(team(tmp_path)), opt, value],
                                      names=(opt, value))
    assert "error:" in err


def test_duration_is_honoured(tmp_path, py_env):
    t0 = time.monotonic()
    res = subprocess.run([sys.executable, "-m", "mrobot_launch", str(team(tmp_path)),
                          "--duration", "1.5", "--grace", "1"], capture_output=True, text=True,
                         env=py_env, timeout=30)
    assert res.returncode == 0, res.stderr
    assert "duration reached" in res.stderr and time.monotonic() - t0 < 20


def test_unknown_name_in_only_is_an_error_naming_it(tmp_path, capsys):
    path = team(tmp_path)
    assert launcher.main([str(path), "--only", "sleeper,planer", "--dry-run"]) == 2
    err = capsys.readouterr().err
    assert "'planer'" in err and "sleeper" in err and str(path) in err
    assert launcher.main([str(path), "--only", ",", "--dry-run"]) == 2
    assert launcher.main([str(path), "--only", "sleeper", "--dry-run"]) == 0


@pytest.mark.parametrize("where,data", [
    ("name", b'[team]\nname = "caf\xe9"\n'),                 # latin-1, not UTF-8
    ("comment", b'# \xff\xfe\n[team]\nname = "x"\n'),
])
def test_non_utf8_team_file_is_a_config_error_with_line(tmp_path, where, data):
    p = tmp_path / "team.toml"
    p.write_bytes(data)
    with pytest.raises(ConfigError) as e:
        team_mod.load(p, known_daemons=DAEMONS)
    line = data[:data.index(b"\xe9" if where == "name" else b"\xff")].count(b"\n") + 1
    assert str(e.value).startswith(f"{p}:{line}: team file is not UTF-8")
    for main in (launcher.main, lambda argv: demo.main(["--team", *argv])):
        cli_props.check_usage_error(main, [str(p)], names=(str(p), "not UTF-8"))


def test_daemons_that_sign_or_verify_need_an_explicit_choice(tmp_path, capsys):
    body = """
        [[robot]]
        id = 1
        model = "amigo"
        daemons = ["arcosd"]
        links = { arcos = "/dev/ttyS0" }
    """
    path = team(tmp_path, body)
    assert launcher.main([str(path), "--dry-run"]) == 2
    err = capsys.readouterr().err
    assert "verifies commands but no key file" in err and "insecure = true" in err
    assert launcher.main([str(path), "--dry-run", "--insecure"]) == 0
    assert "--insecure" in capsys.readouterr().out
    path.write_text(textwrap.dedent(body) + '\n[auth]\nkey_file = "/etc/k"\ninsecur = true\n')
    assert launcher.main([str(path), "--dry-run"]) == 2
    assert "auth.insecur: unknown field" in capsys.readouterr().err


def test_bad_key_file_is_refused_once_by_the_launcher(tmp_path, capsys):
    key = tmp_path / "team.key"
    key.write_text("active = 1\n[keys]\n1 = \"" + "ab" * 32 + "\"\n")
    key.chmod(0o644)
    path = team(tmp_path, f"""
        [team]
        log_dir = "{tmp_path / 'logs'}"
        [auth]
        key_file = "{key}"
        [[robot]]
        id = 1
        model = "amigo"
        daemons = ["arcosd"]
        links = {{ arcos = "/dev/ttyS0" }}
    """)
    assert launcher.main([str(path), "--duration", "5"]) == 2
    err = capsys.readouterr().err
    assert f"{key}: key file is accessible by group or others (mode 0644)" in err


def test_simulated_team_refuses_the_robots_network(tmp_path, capsys, monkeypatch):
    """A team with [sim] never runs on a URL that can reach robots: not in the namespace,
    the team URL (ttl=1) and ttl=0 on the robots' port are refused; no URL = fallback."""
    monkeypatch.setenv("MROBOT_ISOLATION", "ttl0")
    monkeypatch.delenv("LCM_DEFAULT_URL", raising=False)
    path = team(tmp_path, f"""
        [team]
        log_dir = "{tmp_path / 'logs'}"
        [auth]
        ephemeral = true
        [sim]
        daemons = ["sim_arcos"]
        [[robot]]
        id = 0
        model = "amigo"
        daemons = ["arcosd"]
        links = {{ arcos = "socket://127.0.0.1:8555" }}
    """)
    for url in ("udpm://239.255.76.67:7667?ttl=1", "udpm://239.255.76.67:7667?ttl=0",
                "udpm://239.255.76.67:7667", "udpm://239.255.76.68:7668?ttl=1"):
        assert launcher.main([str(path), "--dry-run", "--lcm-url", url]) == 2
        err = capsys.readouterr().err
        assert f"refusing to run simulated robots on LCM {url}" in err and "sim.isolate" in err
    assert launcher.main([str(path), "--dry-run"]) == 0
    err = capsys.readouterr().err
    assert "ttl=0 fallback udpm://239.255.76.68:7668?ttl=0" in err
    assert launcher.main([str(path), "--dry-run", "--lcm-url", "udpm://239.255.76.68:7700?ttl=0"]) == 0
    assert "NOT in a private network namespace; ttl=0 fallback" in capsys.readouterr().err


def test_simulated_team_inside_the_namespace_says_so(tmp_path, capsys):
    from mrobot_common import isolation as isolate
    if isolate.check_isolated():
        if os.environ.get("CI"):
            pytest.fail(f"CI runs the suite in the namespace of `make test`: {isolate.check_isolated()}")
        pytest.skip("needs the namespace of `make test` (sim.isolate); the fallback cases "
                    "are tested above")
    url, note = isolate.sim_lcm_url(None)
    assert note.startswith("simulated robots: isolated (private network namespace)")


# -- property tests -----------------------------------------------------------

NUM_OPTS = ("--duration", "--grace", "--backoff-max")


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(opt=st.sampled_from(NUM_OPTS), value=st.one_of(cli_props.non_finite_or_text(),
                                                      cli_props.negative_numbers()))
def test_property_launcher_rejects_bad_numbers(tmp_path, opt, value):
    path = team(tmp_path)
    cli_props.check_usage_error(launcher.main, [str(path), opt + "=" + value, "--dry-run"],
                                names=(opt,))


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(names=st.lists(st.text("abcdefghijklmnopqrstuvwxyz_-", min_size=1, max_size=12),
                      min_size=1, max_size=4))
def test_property_launcher_only_never_ignores_a_name(tmp_path, names):
    path = team(tmp_path)
    argv = [str(path), "--only=" + ",".join(names), "--dry-run"]
    if set(names) <= {"sleeper"}:
        assert launcher.main(argv) == 0
    else:
        cli_props.check_usage_error(launcher.main, argv,
                                    names=[repr(n) for n in sorted(set(names) - {"sleeper"})][:1])


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(value=st.one_of(cli_props.non_finite_or_text(), cli_props.negative_numbers(),
                       st.just("0")))
def test_property_demo_rejects_bad_durations(tmp_path, value):
    cli_props.check_usage_error(demo.main, ["--team", str(team(tmp_path)), "--duration=" + value,
                                            "--out", str(tmp_path / "o")], names=("--duration",))


def test_demo_run_directly_still_runs_its_team_isolated(tmp_path, py_env):
    """`python -m mrobot_launch.demo` started outside `sim.isolate` (no MROBOT_ISOLATION):
    its launcher still runs in a private namespace, or on the ttl=0 fallback, and says so."""
    path = team(tmp_path, f"""
        [team]
        log_dir = "{tmp_path / 'out'}"
        [sim]
        daemons = ["sim_arcos"]
        [base]
        daemons = ["logger"]
        [[robot]]
        id = 0
        model = "amigo"
        links = {{ arcos = "socket://127.0.0.1:8561" }}
    """)
    env = {k: v for k, v in py_env.items() if k not in ("MROBOT_ISOLATION", "LCM_DEFAULT_URL")}
    res = subprocess.run([sys.executable, "-m", "mrobot_launch.demo", "--team", str(path),
                          "--duration", "2", "--out", str(tmp_path / "out")],
                         capture_output=True, text=True, env=env, timeout=120)
    assert res.returncode == 0, res.stdout[-2000:] + res.stderr[-2000:]
    from mrobot_common import isolation as isolate
    if isolate.can_isolate()[0]:
        assert "isolation=netns" in res.stdout
        assert "launch: simulated robots: isolated (private network namespace)" in res.stderr
    else:
        assert "isolation=ttl0" in res.stdout and "ttl=0 fallback" in res.stderr
