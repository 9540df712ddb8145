"""Team page benchmark: frames per second, update latency and the console's CPU in
headless Chromium with 50 simulated robots publishing at the registry's nominal rates
(state, fused pose and ground truth 10 Hz, commands and layer depths 5 Hz, links 1 Hz,
process status), beside the same page with no robot (the baseline, same run).

    python -m bench.bench_console [--quick] [--robots N] [--seconds S]

Runs inside the isolated network (``make bench``): a publisher process and the
console process talk udpm; the browser measures in the page (requestAnimationFrame
count; latency = draw time - time the console built the snapshot, and the age of
the newest robot state at draw time); the console process's CPU time (user + system,
/proc/PID/stat) over the same window, as a share of one core. Goals: >= 90 % of the
baseline frame rate, a 95th-percentile snapshot latency <= 100 ms and the console under
10 % of a core with 50 robots and the page open.
"""
from __future__ import annotations

import argparse
import os
import secrets
import subprocess
import sys
import tempfile
import time
import urllib.request
from pathlib import Path

from mrobot_common import auth
from mrobot_common.subproc import die_with_parent

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO / "tests" / "console"))

PUBLISHER = r'''
import math, sys, time
import lcm, lcmtypes
from mrobot_common.lcmbus import Bus
n = int(sys.argv[1]); lc = lcm.LCM(); bus = Bus(lc)
t0 = time.monotonic(); k = 0
while True:
    t = time.monotonic() - t0
    gt = lcmtypes.sim_ground_truth_t(); gt.n = n; gt.sim_time_s = t
    xs = [3.0 * math.cos(0.05 * t + i) + (i % 10) * 1.5 for i in range(n)]
    ys = [3.0 * math.sin(0.05 * t + i) + (i // 10) * 1.5 for i in range(n)]
    for i in range(n):
        m = lcmtypes.robot_state_t(); m.robot_id = i; m.x_m, m.y_m = xs[i], ys[i]
        m.theta_rad = 0.05 * t + i + math.pi / 2; m.v_mps = 0.15; m.link_state = 2
        bus.publish(f"R{i}_STATE", m)
        f = lcmtypes.fused_pose_t(); f.robot_id = i; f.x_m, f.y_m = xs[i] + 0.02, ys[i]
        bus.publish(f"R{i}_FUSED_POSE", f)
        if k % 2 == 0:
            c = lcmtypes.motion_cmd_t(); c.robot_id = i; c.mode = 2; c.accel_mps2 = 0.1
            c.auth.mac = bytes(32); bus.publish(f"R{i}_MOTION_CMD", c)
            d = lcmtypes.layer_depth_t(); d.robot_id = i; d.depth = i % 4
            d.neighbour_id = [(i + j) % n for j in (1, 2, 3, 10)]; d.n_neighbours = 4
            bus.publish(f"R{i}_LAYER_DEPTH", d)
        if k % 10 == 0:
            l = lcmtypes.link_status_t(); l.robot_id = i; l.link_name = "arcos"; l.state = 2
            bus.publish(f"R{i}_LINK", l)
            p = lcmtypes.process_status_t(); p.host = "sim"; p.name = f"arcosd@r{i}"; p.state = 1
            bus.publish("PROCESS_STATUS", p)
    gt.robot_id = list(range(n)); gt.x_m = xs; gt.y_m = ys; gt.theta_rad = [0.0] * n
    gt.v_mps = [0.15] * n; gt.omega_radps = [0.0] * n; gt.radius_m = [0.3] * n
    bus.publish("SIM_GROUND_TRUTH", gt)
    k += 1
    time.sleep(max(0.0, t0 + k * 0.1 - time.monotonic()))
'''


def cpu_s(pid: int) -> float:
    """CPU seconds (user + system) a process has used so far."""
    with open(f"/proc/{pid}/stat") as f:
        fields = f.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def measure(n: int, seconds: float, env: dict) -> dict:
    import socket

    from console_browser import chromium
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    procs = [subprocess.Popen([sys.executable, "-m", "host.console", "--port", str(port)],
                              env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                              preexec_fn=die_with_parent)]
    if n:
        procs.append(subprocess.Popen([sys.executable, "-c", PUBLISHER, str(n)], env=env,
                                      preexec_fn=die_with_parent))
    try:
        t = time.monotonic() + 20
        while True:
            try:
                urllib.request.urlopen(f"http://127.0.0.1:{port}/api/snapshot", timeout=1).read()
                break
            except OSError:
                if time.monotonic() > t:
                    raise
                time.sleep(0.2)
        with chromium() as ctx:
            page = ctx.new_page()
            page.goto(f"http://127.0.0.1:{port}/team")
            page.wait_for_function(f"consoleStats.snapshots > 5 && consoleStats.robots >= {n}",
                                   timeout=20000)
            page.wait_for_timeout(1000)
            page.evaluate("consoleStats.latencyMs = []; window.__f0 = consoleStats.frames; "
                          "window.__d0 = consoleStats.drawn; window.__t0 = performance.now()")
            c0, w0 = cpu_s(procs[0].pid), time.monotonic()
            page.wait_for_timeout(int(seconds * 1000))
            cpu = (cpu_s(procs[0].pid) - c0) / (time.monotonic() - w0)
            r = page.evaluate("""() => { const dt = (performance.now() - window.__t0) / 1000;
                const l = consoleStats.latencyMs.slice().sort((a, b) => a - b);
                return {fps: (consoleStats.frames - window.__f0) / dt,
                        draws: (consoleStats.drawn - window.__d0) / dt,
                        p50: l[Math.floor(l.length * 0.5)], p95: l[Math.floor(l.length * 0.95)],
                        robots: consoleStats.robots}; }""")
            r["cpu"] = cpu
            return r
    finally:
        for p in procs:
            p.terminate()
            p.wait(10)


def window_args(name: str, doc: str, argv) -> tuple[argparse.Namespace, float]:
    """The command line both console-side benchmarks share: --quick, --robots, --seconds;
    the measuring window in seconds."""
    ap = argparse.ArgumentParser(prog=f"python -m bench.{name}", description=doc.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="5 s windows instead of 15 s")
    ap.add_argument("--robots", type=int, default=50)
    ap.add_argument("--seconds", type=float, default=None)
    args = ap.parse_args(argv)
    return args, args.seconds or (5.0 if args.quick else 15.0)


def child_env(name: str, tmp: str) -> dict | None:
    """The environment of the processes measured: the project on PYTHONPATH and a signing
    key made in ``tmp`` unless one is given (the console signs its commands,
    docs/safety.md). None, said on stderr, outside the isolated network."""
    if os.environ.get("MROBOT_ISOLATION") != "netns":
        print(f"{name}: run inside the isolated network (make bench, or python -m "
              f"sim.isolate -- python -m bench {name})", file=sys.stderr)
        return None
    env = dict(os.environ, PYTHONPATH=str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    if "MROBOT_KEY_FILE" not in env:
        key = Path(tmp) / "bench.key"
        auth.write_keyring(key, auth.Keyring(key, {1: secrets.token_bytes(auth.KEY_BYTES)}, 1))
        env["MROBOT_KEY_FILE"] = str(key)
    return env


def main(argv=None) -> int:
    args, secs = window_args("bench_console", __doc__, argv)
    with tempfile.TemporaryDirectory() as tmp:
        env = child_env("bench_console", tmp)
        if env is None:
            return 1
        base = measure(0, secs, env)
        load = measure(args.robots, secs, env)
    print(f"{'':22s} {'fps':>6s} {'snapshots drawn/s':>18s} {'latency p50 ms':>15s} {'p95 ms':>8s} "
          f"{'console CPU % of a core':>24s}")
    for name, r in (("baseline: no robots", base), (f"{args.robots} robots", load)):
        p50 = "-" if r["p50"] is None else f"{r['p50']:.1f}"
        p95 = "-" if r["p95"] is None else f"{r['p95']:.1f}"
        print(f"{name:22s} {r['fps']:6.1f} {r['draws']:18.1f} {p50:>15s} {p95:>8s} "
              f"{100 * r['cpu']:24.1f}")
    ratio = load["fps"] / base["fps"]
    fps_ok = ratio >= 0.9
    lat_ok = load["p95"] is not None and load["p95"] <= 100.0
    print(f"frame rate with {args.robots} robots: x{ratio:.2f} of the baseline (goal >= 0.90): "
          f"{'PASS' if fps_ok else 'FAIL'}")
    print(f"p95 snapshot latency {load['p95']:.1f} ms (goal <= 100 ms): {'PASS' if lat_ok else 'FAIL'}")
    cpu_ok = load["cpu"] < 0.10
    print(f"console CPU with {args.robots} robots and the page open: {100 * load['cpu']:.1f} % of a "
          f"core, x{load['cpu'] / max(base['cpu'], 1e-6):.1f} of the baseline's "
          f"{100 * base['cpu']:.1f} % (goal < 10 %): {'PASS' if cpu_ok else 'FAIL'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
