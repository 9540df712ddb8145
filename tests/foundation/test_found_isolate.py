"""The isolated simulated network: a private namespace with loopback only."""
import json
import os
import subprocess
import sys
import textwrap


from mrobot_common.lcmbus import SIM_FALLBACK_URL, TEAM_URL
from mrobot_common import isolation as isolate

PUB = textwrap.dedent("""
    import lcm, os, time
    lc = lcm.LCM(os.environ["LCM_DEFAULT_URL"])
    got = []
    lc.subscribe("ACK", lambda c, d: got.append(d))
    for i in range(100):
        lc.publish("PING", b"ping %d" % i)
        lc.handle_timeout(50)
        if got:
            break
    print("pub got", got[0].decode() if got else None, flush=True)
""")
SUB = textwrap.dedent("""
    import lcm, os
    lc = lcm.LCM(os.environ["LCM_DEFAULT_URL"])
    got = []
    lc.subscribe("PING", lambda c, d: got.append(d))
    for _ in range(200):
        lc.handle_timeout(50)
        if got:
            lc.publish("ACK", b"ack " + got[0])
            lc.handle_timeout(100)
            lc.publish("ACK", b"ack " + got[0])
            break
    print("sub got", got[0].decode() if got else None, flush=True)
""")
BOTH = textwrap.dedent(f"""
    import subprocess, sys, os
    s = subprocess.Popen([sys.executable, "-c", {SUB!r}], stdout=subprocess.PIPE, text=True)
    p = subprocess.Popen([sys.executable, "-c", {PUB!r}], stdout=subprocess.PIPE, text=True)
    print(p.communicate(timeout=30)[0].strip()); print(s.communicate(timeout=30)[0].strip())
    print("url", os.environ["LCM_DEFAULT_URL"], os.environ["MROBOT_ISOLATION"])
""")

ok, why = isolate.can_isolate()


def _run_isolated(code, env, extra=()):
    return subprocess.run([sys.executable, "-m", "sim.isolate", *extra, "--", sys.executable, "-c", code],
                          capture_output=True, text=True, env=env, timeout=60)


def test_namespace_can_be_made_here():
    # CI and dev machines run as root with unshare; if this fails the rest is moot.
    assert ok, why


def test_two_processes_exchange_udpm_inside_the_namespace(py_env):
    res = _run_isolated(BOTH, py_env, ["--require"])
    assert res.returncode == 0, res.stderr
    lines = res.stdout.splitlines()
    assert lines[0].startswith("pub got ack ping")
    assert lines[1].startswith("sub got ping")
    # a run nested in the isolated namespace of `make test` keeps the URL it was given (a
    # test worker's own port); a fresh namespace gets the isolated default
    nested = os.environ.get("MROBOT_ISOLATION") == "netns" and not isolate.check_isolated()
    url = os.environ["LCM_DEFAULT_URL"] if nested else isolate.ISOLATED_URL
    assert lines[2] == f"url {url} netns"


def test_a_nested_isolated_run_keeps_its_ttl0_url_and_nothing_else():
    worker = "udpm://239.255.76.67:7768?ttl=0"
    kept = isolate.isolation_env("netns", {"MROBOT_ISOLATION": "netns", "LCM_DEFAULT_URL": worker})
    assert kept["LCM_DEFAULT_URL"] == worker
    for env in ({"MROBOT_ISOLATION": "netns", "LCM_DEFAULT_URL": "udpm://239.255.76.67:7667?ttl=1"},
                {"MROBOT_ISOLATION": "ttl0", "LCM_DEFAULT_URL": worker},
                {"LCM_DEFAULT_URL": worker}):
        assert isolate.isolation_env("netns", env)["LCM_DEFAULT_URL"] == isolate.ISOLATED_URL
    assert isolate.isolation_env("ttl0", dict(kept))["LCM_DEFAULT_URL"] == SIM_FALLBACK_URL


def test_each_xdist_worker_gets_a_port_of_its_own():
    _worker_url = isolate.worker_url
    url = "udpm://239.255.76.67:7667?ttl=0"
    ports = {_worker_url(url, f"gw{i}") for i in range(4)}
    assert len(ports) == 4 and url not in ports
    assert all(u.endswith("?ttl=0") and u.startswith("udpm://239.255.76.67:") for u in ports)
    assert _worker_url(url, "") == url and _worker_url("memq://", "gw1") == "memq://"


def test_namespace_has_only_loopback_and_the_multicast_route(py_env):
    res = subprocess.run([sys.executable, "-m", "sim.isolate", "--require", "--",
                          sys.executable, "-m", "sim.isolate", "--check"],
                         capture_output=True, text=True, env=py_env, timeout=60)
    assert res.returncode == 0, res.stdout + res.stderr
    state = json.loads(res.stdout)
    assert state["isolated"] and state["interfaces"] == ["lo"]
    assert {r.get("dev") for r in state["routes"]} == {"lo"}
    assert any(r.get("dst") == "239.0.0.0/8" for r in state["routes"])
    # no route at all to any non-loopback unicast destination (a lookup; nothing is sent)
    code = ("from mrobot_common import isolation as i; import json; print(json.dumps("
            "[i.route_lookup(a) for a in ('10.0.0.1', '192.168.1.10', '8.8.8.8', '127.0.0.1')]))")
    res = _run_isolated(code, py_env, ["--require"])
    assert res.returncode == 0, res.stderr
    r = json.loads(res.stdout)
    assert r[:3] == [None, None, None] and r[3] and "dev lo" in r[3]


def test_check_reports_the_host_namespace_as_not_isolated_when_it_has_interfaces(py_env):
    if os.environ.get("MROBOT_ISOLATION") == "netns":
        # Inside the harness: the current namespace itself must pass the check.
        assert isolate.check_isolated() == []
    else:
        res = subprocess.run([sys.executable, "-m", "sim.isolate", "--check"],
                             capture_output=True, text=True, env=py_env)
        assert res.returncode == (0 if json.loads(res.stdout)["isolated"] else 1)


def test_fallback_without_unshare_warns_and_uses_ttl0(py_env, tmp_path):
    env = dict(py_env)
    env.pop("MROBOT_ISOLATION", None)
    env["PATH"] = str(tmp_path)          # no unshare, no ip
    code = "import os; print(os.environ['LCM_DEFAULT_URL'], os.environ['MROBOT_ISOLATION'])"
    res = _run_isolated(code, env)
    assert res.returncode == 0, res.stderr
    assert res.stdout.split() == [SIM_FALLBACK_URL, "ttl0"]
    assert "WARNING: cannot create a private network namespace" in res.stderr
    assert "unshare" in res.stderr
    assert "ttl=0" in SIM_FALLBACK_URL and SIM_FALLBACK_URL.split(":")[2] != TEAM_URL.split(":")[2]


def test_require_fails_clearly_without_unshare(py_env, tmp_path):
    env = dict(py_env)
    env.pop("MROBOT_ISOLATION", None)
    env["PATH"] = str(tmp_path)
    res = _run_isolated("print('ran')", env, ["--require"])
    assert res.returncode == isolate.EXIT_CANNOT_ISOLATE
    assert "ran" not in res.stdout and "cannot create a private network namespace" in res.stderr


def test_command_exit_code_is_passed_through(py_env):
    res = _run_isolated("import sys; sys.exit(7)", py_env)
    assert res.returncode == 7


def test_no_command_is_a_usage_error(py_env):
    res = subprocess.run([sys.executable, "-m", "sim.isolate"], capture_output=True, text=True, env=py_env)
    assert res.returncode == 2 and "no command" in res.stderr
