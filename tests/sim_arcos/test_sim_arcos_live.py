"""Real-time runs: several robots on separate TCP ports and ptys, and the CLI as a process."""
from __future__ import annotations

import json
import math
import os
import signal
import socket
import subprocess
import sys

import pytest

from onboard.drivers.arcos_packet import command
from onboard.drivers.arcos_sip import decode_sip, decode_sync2
from sim.arcos import Simulator

from sim_arcos_helpers import CONFIG, ENABLE, OPEN, SYNC0, SYNC1, SYNC2, VEL, LiveClient, make_config


def sync(client):
    replies = []
    for n in (SYNC0, SYNC1, SYNC2):
        client.send(n)
        p, _ = client.wait_for(lambda p, n=n: p[0] == n, timeout=10.0)
        replies.append(p)
    return replies


def test_multi_robot_separate_ports_mixed_models():
    cfg = make_config(3, models=["p3dx-sh", "amigo", "patrolbot"])
    sim = Simulator(cfg)
    eps = sim.start()
    sim.start_thread()
    clients = []
    try:
        assert len({ep["tcp_port"] for ep in eps}) == 3
        assert len({ep["pty"] for ep in eps}) == 3
        # robots 0 and 1 over TCP, robot 2 over its pty
        urls = [eps[0]["url"], eps[1]["url"], eps[2]["pty"]]
        clients = [LiveClient(u) for u in urls]
        subs = []
        for c in clients:
            replies = sync(c)
            assert None not in replies
            subs.append(decode_sync2(replies[2]).subclass)
        assert subs == ["p3dx-sh", "amigo", "patrolbot-sh"]
        clients[1].send(OPEN)
        clients[1].send(ENABLE, 1)
        clients[1].send(VEL, 200)
        clients[1].send(CONFIG, 1)
        got = clients[1].read_for(1.0)
        types = [p[0] for _, p in got]
        assert 0x20 in types and types.count(0x32) + types.count(0x33) >= 7
        sips = [decode_sip(p) for _, p in got if p[0] in (0x32, 0x33)]
        assert len(sips[-1].sonars) == 4                   # amigo: 8 sonars, 4 per SIP
        # only robot 1 was opened: the others stream nothing
        assert clients[0].read_for(0.3) == [] and clients[2].read_for(0.3) == []
        assert sim.fleet.v_true[1] > 0 and sim.fleet.v_true[0] == 0
    finally:
        for c in clients:
            c.close()
        sim.stop()


def test_second_tcp_client_is_refused():
    sim = Simulator(make_config(1))
    eps = sim.start()
    sim.start_thread()
    a = b = None
    try:
        a = LiveClient(eps[0]["url"])
        assert None not in sync(a)
        b = socket.create_connection(("127.0.0.1", eps[0]["tcp_port"]))
        b.settimeout(3.0)
        try:
            b.sendall(command(SYNC0))
            assert b.recv(100) == b""                      # closed by the simulator
        except ConnectionResetError:
            pass
        assert sim.links[0].tcp.refused == 1
        a.send(OPEN)
        assert a.read_for(0.3)                             # first session unaffected
    finally:
        for c in (a, b):
            if c:
                c.close()
        sim.stop()


def _env():
    root = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    env = dict(os.environ)
    env["PYTHONPATH"] = root + os.pathsep + env.get("PYTHONPATH", "")
    env.pop("LCM_DEFAULT_URL", None)
    return env, root


def test_cli_help_documents_exit_codes():
    env, root = _env()
    out = subprocess.run([sys.executable, "-m", "sim.arcos", "--help"], cwd=root, env=env,
                         capture_output=True, text=True, timeout=30)
    assert out.returncode == 0
    for word in ("--robots", "--models", "--tcp-port", "--pty-dir", "--world", "--start",
                 "--byte-loss", "--corrupt", "--drop-link-at", "--restore-after", "exit codes"):
        assert word in out.stdout, word


@pytest.mark.parametrize("args,needle", [
    (["--models", "r2d2"], "unknown robot model"),
    (["--byte-loss", "1.5"], "--byte-loss"),
    (["--start", "1,2,x"], "--start"),
    (["--world", "/nonexistent/w.toml"], "world file"),
])
def test_cli_bad_arguments_exit_2(args, needle):
    env, root = _env()
    out = subprocess.run([sys.executable, "-m", "sim.arcos", "--tcp-port", "0", *args],
                         cwd=root, env=env, capture_output=True, text=True, timeout=30)
    assert out.returncode == 2
    assert needle in out.stderr


def test_cli_serves_and_exits_cleanly_on_sigterm(tmp_path):
    env, root = _env()
    world = tmp_path / "w.toml"
    world.write_text('[world]\nwalls = [[3, -3, 3, 3]]\n[[robot]]\nmodel = "p3dx-sh"\n'
                     '[[robot]]\nmodel = "amigo"\nradius_m = 0.1\nstart = [1, 1, 0]\n')
    proc = subprocess.Popen(
        [sys.executable, "-m", "sim.arcos", "--world", str(world), "--tcp-port", "0",
         "--pty-dir", str(tmp_path / "pty")], cwd=root, env=env,
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        lines = [proc.stdout.readline().strip() for _ in range(3)]
        assert lines[2] == "ready", lines
        eps = [json.loads(s) for s in lines[:2]]
        assert [e["model"] for e in eps] == ["p3dx-sh", "amigo"]
        assert os.path.realpath(tmp_path / "pty" / "robot1") == eps[1]["pty"]
        c = LiveClient(str(tmp_path / "pty" / "robot1"))
        try:
            replies = sync(c)
            assert decode_sync2(replies[2]).subclass == "amigo"
        finally:
            c.close()
        c = LiveClient(eps[0]["url"])
        try:
            assert None not in sync(c)
            c.send(OPEN)
            assert any(p[0] == 0x32 for _, p in c.read_for(0.4))
        finally:
            c.close()
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(timeout=10) == 0
        assert not os.path.lexists(tmp_path / "pty" / "robot0")
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


def test_cli_publishes_ground_truth_on_udpm(udpm_url):
    import lcm

    import lcmtypes
    env, root = _env()
    lc = lcm.LCM(udpm_url)
    got = []

    def on_gt(ch, data):
        m = lcmtypes.sim_ground_truth_t.decode(data)
        # the ttl=0 fallback group may be shared with other runs on this host:
        # keep only our simulator's messages (unusual start pose)
        if m.n == 2 and abs(m.x_m[1] - 1.2345) < 1e-9:
            got.append(m)
    lc.subscribe("SIM_GROUND_TRUTH", on_gt)
    proc = subprocess.Popen(
        [sys.executable, "-m", "sim.arcos", "--robots", "2", "--tcp-port", "0", "--no-pty",
         "--start", "0,0,0;1.2345,-1,45", "--lcm-url", udpm_url],
        cwd=root, env=env, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    try:
        lines = [proc.stdout.readline().strip() for _ in range(3)]
        assert lines[2] == "ready"
        for _ in range(40):
            lc.handle_timeout(100)
            if len(got) >= 5:
                break
        assert len(got) >= 5
        m = got[-1]
        assert abs(m.y_m[1] + 1.0) < 1e-9 and abs(m.theta_rad[1] - math.pi / 4) < 1e-9
        assert all(b.seq == a.seq + 1 for a, b in zip(got, got[1:]))
        proc.send_signal(signal.SIGINT)
        assert proc.wait(timeout=10) == 0
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


def test_cli_bad_world_key_and_port_in_use(tmp_path):
    env, root = _env()
    world = tmp_path / "w.toml"
    world.write_text('[[robot]]\nmodel = "p3dx-sh"\nwheel_size = 3\n')
    out = subprocess.run([sys.executable, "-m", "sim.arcos", "--world", str(world),
                          "--tcp-port", "0"], cwd=root, env=env, capture_output=True,
                         text=True, timeout=30)
    assert out.returncode == 2 and "wheel_size" in out.stderr
    busy = socket.socket()
    busy.bind(("127.0.0.1", 0))
    busy.listen(1)
    try:
        port = busy.getsockname()[1]
        out = subprocess.run([sys.executable, "-m", "sim.arcos", "--tcp-port", str(port)],
                             cwd=root, env=env, capture_output=True, text=True, timeout=30)
        assert out.returncode == 1 and str(port) in out.stderr
    finally:
        busy.close()


def test_run_for_serves_in_the_calling_thread():
    sim = Simulator(make_config(1, tcp_base=None))
    eps = sim.start()
    c = LiveClient(eps[0]["pty"], timeout=0)
    try:
        c.send(SYNC0)
        sim.run_for(0.2)
        assert [p[0] for p in c.reader.feed(c.ser.read(4096))] == [0]
        assert 0.15 < sim.t < 0.5
    finally:
        c.close()
        sim.close()
