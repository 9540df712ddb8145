"""Benchmark: CPU use of the ARCOS firmware simulator serving many robots.

Starts ``python -m sim.arcos`` as a child process, connects one TCP client per
robot from this process (handshake, OPEN, ENABLE, ENCODER stream, VEL/RVEL
every 0.5 s, every packet read and checksum-verified), and measures the child's
CPU time (user + system from /proc) over a window of wall time.

Cases (same run): idle (50 robots, no clients), 10 robots streaming, 50 robots
streaming. Goal: 50 robots at 10 Hz SIPs under 50 % of one core.

    python -m bench.bench_sim_arcos [--quick] [--robots 50] [--seconds 10]
"""
from __future__ import annotations

import argparse
import json
import os
import select
import socket
import subprocess
import sys
import time

from mrobot_common.subproc import die_with_parent
from onboard.drivers.arcos_packet import PacketReader, command

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
GOAL = 0.5


def _cpu_seconds(pid: int) -> float:
    with open(f"/proc/{pid}/stat") as fh:
        fields = fh.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _start_sim(n: int):
    env = dict(os.environ)
    env["PYTHONPATH"] = ROOT + os.pathsep + env.get("PYTHONPATH", "")
    env.pop("LCM_DEFAULT_URL", None)
    proc = subprocess.Popen(
        [sys.executable, "-m", "sim.arcos", "--robots", str(n), "--tcp-port", "0",
         "--startup-delay", "0"],
        cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True,
        preexec_fn=die_with_parent)
    eps = []
    while True:
        line = proc.stdout.readline()
        if not line:
            raise RuntimeError("simulator exited before 'ready'")
        if line.strip() == "ready":
            return proc, eps
        eps.append(json.loads(line))


class Client:
    def __init__(self, port: int, k: int):
        self.sock = socket.create_connection(("127.0.0.1", port))
        self.sock.setblocking(False)
        self.reader = PacketReader()
        self.k = k
        self.packets = 0

    def send(self, cmd, arg=None):
        self.sock.sendall(command(cmd, arg))

    def pump(self):
        try:
            data = self.sock.recv(65536)
        except BlockingIOError:
            return
        self.packets += len(self.reader.feed(data))


def _pump_all(clients, seconds, drive=False):
    by_fd = {c.sock.fileno(): c for c in clients}
    end = time.monotonic() + seconds
    next_cmd = time.monotonic()
    while True:
        now = time.monotonic()
        if now >= end:
            break
        if drive and now >= next_cmd:
            next_cmd += 0.5
            for c in clients:
                c.send(11, 150 + (c.k % 5) * 20)
                c.send(21, (c.k % 7) - 3)
        ready, _, _ = select.select(list(by_fd), [], [], min(0.05, end - now))
        for fd in ready:
            by_fd[fd].pump()


def measure(n: int, seconds: float, connect: bool) -> dict:
    proc, eps = _start_sim(n)
    clients = []
    try:
        if connect:
            clients = [Client(ep["tcp_port"], k) for k, ep in enumerate(eps)]
            for c in clients:
                for s in (0, 1, 2):
                    c.send(s)
            _pump_all(clients, 0.5)
            for c in clients:
                c.send(1)
                c.send(4, 1)
                c.send(19, 2)
            _pump_all(clients, 1.0, drive=True)
        else:
            time.sleep(1.0)
        for c in clients:
            c.packets = 0
        cpu0, t0 = _cpu_seconds(proc.pid), time.monotonic()
        if connect:
            _pump_all(clients, seconds, drive=True)
        else:
            time.sleep(seconds)
        cpu1, t1 = _cpu_seconds(proc.pid), time.monotonic()
        bad = sum(c.reader.packets_bad for c in clients)
        pkts = sum(c.packets for c in clients)
        return {"robots": n, "clients": len(clients), "wall_s": t1 - t0,
                "cpu_s": cpu1 - cpu0, "core_fraction": (cpu1 - cpu0) / (t1 - t0),
                "packets_per_s": pkts / (t1 - t0), "bad_packets": bad}
    finally:
        for c in clients:
            c.sock.close()
        proc.terminate()
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--robots", type=int, default=50)
    p.add_argument("--baseline-robots", type=int, default=10)
    p.add_argument("--seconds", type=float, default=10.0)
    p.add_argument("--quick", action="store_true", help="3 s windows")
    args = p.parse_args(argv)
    secs = 3.0 if args.quick else args.seconds
    print(f"sim.arcos CPU benchmark: {secs:.0f} s windows, SIP cycle 100 ms, "
          f"ENCODERpac streaming, physics 100 Hz")
    idle = measure(args.robots, secs, connect=False)
    base = measure(args.baseline_robots, secs, connect=True)
    full = measure(args.robots, secs, connect=True)
    for name, r in (("idle (no clients)", idle), ("baseline", base), ("target", full)):
        print(f"  {name:18s} robots={r['robots']:3d} clients={r['clients']:3d} "
              f"cpu={100 * r['core_fraction']:5.1f}% of one core  "
              f"packets/s={r['packets_per_s']:7.1f}  bad={r['bad_packets']}")
    ratio = full["core_fraction"] / max(base["core_fraction"], 1e-9)
    per_robot = (full["core_fraction"] - idle["core_fraction"]) / max(args.robots, 1)
    print(f"  ratio target/baseline = {ratio:.2f} for {args.robots / args.baseline_robots:.1f}x "
          f"the robots; streaming cost per robot = {100 * per_robot:.2f}% of a core")
    ok = full["core_fraction"] < GOAL
    print(f"  goal: {args.robots} robots under {100 * GOAL:.0f}% of one core: "
          f"{'MET' if ok else 'NOT MET'} ({100 * full['core_fraction']:.1f}%)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
