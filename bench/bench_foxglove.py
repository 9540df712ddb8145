"""Foxglove bridge benchmark: CPU of ``python -m host.foxglove`` with 50 simulated robots
publishing at the registry's nominal rates (the console benchmark's publisher: state,
fused pose and ground truth 10 Hz, commands and layer depths 5 Hz, links and process
status 1 Hz) and one WebSocket client subscribed to every channel, beside, in the same
run, the bridge with no robot (the baseline) and the web console's process on the same
50 robots (no page open: its LCM side only).

    python -m bench.bench_foxglove [--quick] [--robots N] [--seconds S]

Runs inside the isolated network (``make bench``). CPU is the process's user + system
time (``/proc/PID/stat``) over the window, in % of one core; the client counts the
Message Data frames it gets. Goal: the bridge with 50 robots below 50 % of one core.
"""
from __future__ import annotations

import asyncio
import json
import os
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from mrobot_common.subproc import die_with_parent

from bench.bench_console import PUBLISHER, child_env, window_args

REPO = Path(__file__).resolve().parent.parent
TICK = os.sysconf("SC_CLK_TCK")


def _cpu_s(pid: int) -> float:
    f = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(f[11]) + int(f[12])) / TICK          # utime + stime


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


async def _client(port: int, seconds: float, warmup: float) -> dict:
    """Subscribe to every advertised channel; count frames after the warm-up."""
    import aiohttp
    n = nbytes = 0
    subs = 0
    async with aiohttp.ClientSession() as s:
        async with s.ws_connect(f"ws://127.0.0.1:{port}", max_msg_size=0,
                                protocols=["foxglove.websocket.v1", "foxglove.sdk.v1"]) as ws:
            t_start = time.monotonic() + warmup
            end = t_start + seconds
            while time.monotonic() < end:
                try:
                    f = await ws.receive(timeout=max(end - time.monotonic(), 0.01))
                except asyncio.TimeoutError:
                    break
                if f.type == aiohttp.WSMsgType.TEXT:
                    m = json.loads(f.data)
                    if m["op"] == "advertise":
                        sub = [{"id": subs + k, "channelId": c["id"]}
                               for k, c in enumerate(m["channels"])]
                        subs += len(sub)
                        await ws.send_str(json.dumps({"op": "subscribe", "subscriptions": sub}))
                elif f.type == aiohttp.WSMsgType.BINARY and time.monotonic() >= t_start:
                    n += 1
                    nbytes += len(f.data)
                elif f.type not in (aiohttp.WSMsgType.TEXT, aiohttp.WSMsgType.BINARY):
                    raise RuntimeError(f"bridge connection ended: {f}")
    return {"msgs_s": n / seconds, "kib_s": nbytes / 1024 / seconds, "channels": subs}


def measure(what: str, n: int, seconds: float, env: dict, warmup: float = 3.0) -> dict:
    port = _free_port()
    cmd = {"bridge": [sys.executable, "-m", "host.foxglove", "--port", str(port)],
           "console": [sys.executable, "-m", "host.console", "--port", str(port)]}[what]
    server = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL,
                              stderr=subprocess.DEVNULL, preexec_fn=die_with_parent)
    procs = [server]
    if n:
        procs.append(subprocess.Popen([sys.executable, "-c", PUBLISHER, str(n)], env=env,
                                      preexec_fn=die_with_parent))
    try:
        end = time.monotonic() + 30
        while True:
            try:
                socket.create_connection(("127.0.0.1", port), timeout=1).close()
                break
            except OSError:
                if time.monotonic() > end or server.poll() is not None:
                    raise RuntimeError(f"{what} did not start on port {port}")
                time.sleep(0.2)
        if what == "bridge":
            async def run():
                task = asyncio.create_task(_client(port, seconds, warmup))
                await asyncio.sleep(warmup)
                c0, t0 = _cpu_s(server.pid), time.monotonic()
                r = await task
                r["cpu_pct"] = 100 * (_cpu_s(server.pid) - c0) / (time.monotonic() - t0)
                return r
            return asyncio.run(run())
        time.sleep(warmup)
        c0, t0 = _cpu_s(server.pid), time.monotonic()
        time.sleep(seconds)
        return {"cpu_pct": 100 * (_cpu_s(server.pid) - c0) / (time.monotonic() - t0),
                "msgs_s": None, "kib_s": None, "channels": None}
    finally:
        for p in procs:
            p.terminate()
            p.wait(10)


def main(argv=None) -> int:
    args, secs = window_args("bench_foxglove", __doc__, argv)
    with tempfile.TemporaryDirectory() as tmp:
        env = child_env("bench_foxglove", tmp)
        if env is None:
            return 1
        rows = [("baseline: bridge, no robots", measure("bridge", 0, secs, env)),
                (f"bridge, {args.robots} robots", measure("bridge", args.robots, secs, env)),
                (f"console, {args.robots} robots", measure("console", args.robots, secs, env))]
    print(f"{'':28s} {'CPU % of a core':>16s} {'frames/s to client':>19s} {'KiB/s':>8s} "
          f"{'channels':>9s}")
    for name, r in rows:
        f = "-" if r["msgs_s"] is None else f"{r['msgs_s']:.0f}"
        k = "-" if r["kib_s"] is None else f"{r['kib_s']:.0f}"
        c = "-" if r["channels"] is None else str(r["channels"])
        print(f"{name:28s} {r['cpu_pct']:16.1f} {f:>19s} {k:>8s} {c:>9s}")
    base, load, console = (r for _, r in rows)
    print(f"bridge CPU with {args.robots} robots: {load['cpu_pct'] - base['cpu_pct']:.1f} % "
          f"above the idle baseline; x{load['cpu_pct'] / max(console['cpu_pct'], 0.1):.2f} of "
          f"the console's process on the same robots")
    ok = load["cpu_pct"] < 50.0
    print(f"bridge CPU {load['cpu_pct']:.1f} % of one core (goal < 50 %): "
          f"{'PASS' if ok else 'FAIL'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
