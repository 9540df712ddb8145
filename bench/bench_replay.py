"""Replay benchmark: decoding speed, ``metrics`` of a long team run, and peak memory on a
1 GB log, each beside lcm.EventLog iteration and lcm-logplayer measured in the same run.

    python -m bench.bench_replay [--quick] [--json OUT.json] [--keep DIR]

Logs (synthetic, written in the LCM log format; the message mix of ``make demo``):

- a 10-minute run of 10 robots: per robot R<id>_STATE at 10 Hz (8 sonars),
  R<id>_MOTION_CMD and R<id>_LAYER_DEPTH at 5 Hz, R<id>_LINK at 1 Hz, SIM_GROUND_TRUTH at
  10 Hz, PROCESS_STATUS; the robots spread out on spirals (``--quick``: 1 minute);
- a 1 GB log: that mix plus one robot's 640x480 JPEG camera frames at 10 Hz
  (``--quick``: 100 MB).

Figures:

1. decoding: ``logread.events`` (read, resynchronise, decode every message with its
   registry type) in events/s; baselines: ``lcm.EventLog`` iteration (C reader, no
   decoding), ``lcm.EventLog`` + the generated ``decode``, and ``lcm-logplayer`` publishing
   the log on ``memq://`` as fast as it can (C reader + publish). Goal >= 200k events/s.
2. ``metrics`` of the 10-minute log (``python -m host.replay metrics``, a process, wall
   time), beside the same baselines' time over the same file. Goal <= 5 s.
3. peak memory (max RSS of the process) of ``info``, ``metrics``, ``export`` (CSV, Parquet,
   MCAP) and ``plot`` on the 1 GB log, beside a Python loop over ``lcm.EventLog`` and
   ``lcm-logplayer`` on the same file. Goal < 200 MB for the streaming commands
   (info, metrics, export); ``plot`` holds the series it draws and is reported.
"""
from __future__ import annotations

import argparse
import json
import math
import shutil
import struct
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
T0 = 1_750_000_000_000_000
_HDR = struct.Struct(">IqqII")
SYNC = 0xEDA1DA01


def _messages(n_robots: int, seconds: float, camera_frame: bytes | None = None):
    """(utime, channel, bytes) of a team run in time order."""
    import lcmtypes
    rid_list = list(range(n_robots))
    steps = int(seconds * 10)
    for k in range(steps + 1):
        t = k * 0.1
        ut = T0 + k * 100_000
        ang = [2 * math.pi * i / n_robots + 0.05 * t for i in rid_list]
        rad = [0.5 + 1.5 * (1 - math.exp(-t / 60.0)) + 0.05 * i for i in rid_list]
        xs = [r * math.cos(a) for r, a in zip(rad, ang)]
        ys = [r * math.sin(a) for r, a in zip(rad, ang)]
        g = lcmtypes.sim_ground_truth_t()
        g.utime, g.seq, g.sim_time_s, g.n = ut, k, t, n_robots
        g.robot_id, g.x_m, g.y_m = rid_list, xs, ys
        g.theta_rad = [a + math.pi / 2 for a in ang]
        g.v_mps, g.omega_radps = [0.1] * n_robots, [0.05] * n_robots
        g.radius_m = [0.3 if i % 2 == 0 else 0.1 for i in rid_list]
        yield ut + 200, "SIM_GROUND_TRUTH", g.encode()
        for i in rid_list:
            s = lcmtypes.robot_state_t()
            s.utime, s.seq, s.robot_id = ut + 10 * i, k, i
            s.x_m, s.y_m, s.theta_rad = xs[i] - xs[i] * 0.01, ys[i], g.theta_rad[i]
            s.fw_x_m, s.fw_y_m, s.fw_theta_rad = s.x_m, s.y_m, s.theta_rad
            s.v_mps, s.omega_radps, s.battery_v, s.motors_enabled = 0.1, 0.05, 12.6, True
            s.left_ticks, s.right_ticks = 1000 * k, 1010 * k
            s.n_sonar, s.sonar_id, s.sonar_range_m = 8, list(range(8)), [2.5] * 8
            yield ut + 500 + 10 * i, f"R{i}_STATE", s.encode()
        if k % 2 == 0:
            for i in rid_list:
                c = lcmtypes.motion_cmd_t()
                c.utime, c.seq, c.robot_id, c.mode = ut + 900, k // 2, i, c.MODE_ACCEL
                c.auth = lcmtypes.auth_t()
                c.auth.sender_id = "planner@base"
                c.accel_mps2, c.alpha_radps2, c.max_v_mps, c.valid_for_s = 0.01, 0.0, 0.4, 0.6
                yield ut + 1000 + i, f"R{i}_MOTION_CMD", c.encode()
                d = lcmtypes.layer_depth_t()
                d.utime, d.seq, d.robot_id, d.depth, d.released = ut + 900, k // 2, i, 0, True
                d.n_neighbours, d.neighbour_id = 2, [(i + 1) % n_robots, (i - 1) % n_robots]
                yield ut + 1100 + i, f"R{i}_LAYER_DEPTH", d.encode()
        if k % 10 == 0:
            for i in rid_list:
                ln = lcmtypes.link_status_t()
                ln.utime, ln.seq, ln.robot_id, ln.state = ut, k // 10, i, ln.STATE_UP
                ln.link_name, ln.url, ln.last_error = "arcos", f"socket://127.0.0.1:{8101 + i}", ""
                yield ut + 1200 + i, f"R{i}_LINK", ln.encode()
        if camera_frame is not None:
            f = lcmtypes.camera_frame_t()
            f.utime, f.seq, f.robot_id, f.camera_id, f.intrinsics_id = ut, k, 0, "sim0", "thesis"
            f.format, f.width_px, f.height_px = "jpeg", 640, 480
            f.data, f.nbytes = camera_frame, len(camera_frame)
            yield ut + 1300, "R0_CAMERA_FRAME", f.encode()


def write_log(path: Path, records, limit_bytes: int | None = None) -> tuple[int, int]:
    """Write records in the LCM log format; returns (events, bytes)."""
    n = size = 0
    with open(path, "wb", buffering=1 << 20) as f:
        for ut, ch, data in records:
            cb = ch.encode()
            rec = _HDR.pack(SYNC, n, ut, len(cb), len(data)) + cb + data
            f.write(rec)
            n += 1
            size += len(rec)
            if limit_bytes and size >= limit_bytes:
                break
    return n, size


def camera_jpeg() -> bytes:
    import cv2
    import numpy as np
    rng = np.random.default_rng(1)
    img = (rng.random((480, 640)) * 40 + np.linspace(60, 200, 640)[None, :]).astype(np.uint8)
    ok, buf = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, 90])
    return buf.tobytes()


#: forks and execs its arguments, then reports the child's max RSS. A child's max RSS
#: counts what it inherited at fork, so the launcher is a bare ``python -S`` (a few MB,
#: reported as "launcher alone") instead of this benchmark process.
LAUNCHER = ("import os, sys\npid = os.fork()\nif pid == 0:\n    os.execvp(sys.argv[1], "
            "sys.argv[1:])\n_, st, ru = os.wait4(pid, 0)\nsys.stderr.write('\\nMAXRSS_KB %d\\n' "
            "% ru.ru_maxrss)\nsys.exit(os.waitstatus_to_exitcode(st))\n")


def _child(argv, env=None):
    """Run a process; (wall seconds, max RSS bytes, returncode, stderr tail)."""
    t = time.perf_counter()
    p = subprocess.run([sys.executable, "-S", "-c", LAUNCHER, *argv], stdout=subprocess.DEVNULL,
                       stderr=subprocess.PIPE, env=env, cwd=REPO)
    wall = time.perf_counter() - t
    err = p.stderr.decode(errors="replace")
    rss = 0
    for line in err.splitlines()[::-1]:
        if line.startswith("MAXRSS_KB "):
            rss = int(line.split()[1]) * 1024
            break
    return wall, rss, p.returncode, err.replace("MAXRSS_KB", "")[-400:]


def _py(*args):
    return [sys.executable, *args]


def logplayer_cmd(path):
    exe = Path(sys.executable).parent / "lcm-logplayer"
    return [str(exe if exe.exists() else shutil.which("lcm-logplayer")), "-s", "1000000",
            "-l", "memq://", str(path)]


EVENTLOG_LOOP = ("import lcm,sys\nn=0\nfor e in lcm.EventLog(sys.argv[1]): n+=1\n")
EVENTLOG_DECODE = ("import sys; sys.path.insert(0, %r)\nimport lcm\nfrom mrobot_common import "
                   "channels\nn=0\nfor e in lcm.EventLog(sys.argv[1]):\n    h=channels.lookup("
                   "e.channel)\n    h and h[0].type.decode(e.data)\n" % str(REPO))


def bench_decode(path: Path, n_events: int, repeat: int) -> dict:
    sys.path.insert(0, str(REPO))
    import lcm
    from host.replay import logread
    from mrobot_common import channels

    def best(fn):
        times = []
        for _ in range(repeat):
            t = time.perf_counter()
            n = fn()
            times.append(time.perf_counter() - t)
        assert n == n_events, (n, n_events)
        return min(times)
    sum(1 for _ in logread.events(path))            # warm the imports and the page cache
    ours = best(lambda: sum(1 for ev in logread.events(path) if ev.msg is not None))
    raw = best(lambda: sum(1 for _ in lcm.EventLog(str(path))))

    def evlog_decode():
        n = 0
        for e in lcm.EventLog(str(path)):
            h = channels.lookup(e.channel)
            h[0].type.decode(e.data)
            n += 1
        return n
    dec = best(evlog_decode)
    player = min(_child(logplayer_cmd(path))[0] for _ in range(repeat))
    return {"events": n_events, "ours_s": ours, "eventlog_s": raw, "eventlog_decode_s": dec,
            "logplayer_s": player}


def bench_metrics(path: Path, repeat: int) -> dict:
    walls = []
    for _ in range(repeat):
        wall, rss, rc, err = _child(_py("-m", "host.replay", "metrics", str(path), "--json"))
        assert rc == 0, err
        walls.append(wall)
    ev = min(_child(_py("-c", EVENTLOG_LOOP, str(path)))[0] for _ in range(repeat))
    player = min(_child(logplayer_cmd(path))[0] for _ in range(repeat))
    return {"metrics_s": min(walls), "eventlog_process_s": ev, "logplayer_s": player}


def bench_memory(path: Path, tmp: Path) -> dict:
    out = {}
    cmds = {
        "info": _py("-m", "host.replay", "info", str(path)),
        "metrics": _py("-m", "host.replay", "metrics", str(path)),
        "export csv": _py("-m", "host.replay", "export", str(path), "--out", str(tmp / "csv"),
                          "--quiet"),
        "export parquet": _py("-m", "host.replay", "export", str(path), "--out",
                              str(tmp / "pq"), "--format", "parquet", "--quiet"),
        "export mcap": _py("-m", "host.replay", "export", str(path), "--out", str(tmp / "mcap"),
                           "--format", "mcap", "--quiet"),
        "plot": _py("-m", "host.replay", "plot", str(path), "--out", str(tmp / "plots")),
        "baseline: python loop over lcm.EventLog": _py("-c", EVENTLOG_LOOP, str(path)),
        "baseline: lcm-logplayer": logplayer_cmd(path),
        "launcher alone (true)": ["true"],
    }
    for name, argv in cmds.items():
        wall, rss, rc, err = _child(argv)
        out[name] = {"peak_rss_mb": rss / 1e6, "wall_s": wall, "rc": rc}
        if rc != 0:
            out[name]["error"] = err
        print(f"  {name:42s} peak {rss / 1e6:7.1f} MB  {wall:6.1f} s"
              + ("" if rc == 0 else f"  (exit {rc}: {err.strip()[-120:]})"), flush=True)
        shutil.rmtree(tmp / "csv", ignore_errors=True)
        shutil.rmtree(tmp / "pq", ignore_errors=True)
        shutil.rmtree(tmp / "mcap", ignore_errors=True)
    return out


def verdict(ok: bool) -> str:
    return "PASS" if ok else "FAIL"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m bench.bench_replay", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="1-minute run, 100 MB log")
    ap.add_argument("--json", metavar="OUT.json")
    ap.add_argument("--keep", metavar="DIR", help="write the logs here and keep them")
    a = ap.parse_args(argv)
    minutes, big = (1.0, 100e6) if a.quick else (10.0, 1e9)
    repeat = 2 if a.quick else 3
    tmp = Path(a.keep or tempfile.mkdtemp(prefix="bench_replay_"))
    tmp.mkdir(parents=True, exist_ok=True)
    results = {"quick": a.quick}
    failed = False
    try:
        run = tmp / "team10.lcmlog"
        t = time.perf_counter()
        n, size = write_log(run, _messages(10, minutes * 60))
        print(f"{minutes:g}-minute 10-robot log: {n} events, {size / 1e6:.1f} MB "
              f"(written in {time.perf_counter() - t:.1f} s)", flush=True)

        d = bench_decode(run, n, repeat)
        rate = n / d["ours_s"]
        goal = rate >= 200_000
        failed |= not goal
        print("\n1. decoding (best of %d)" % repeat)
        print(f"  host.replay logread.events (decoded)   {rate / 1e3:8.0f} k events/s")
        for key, label in (("eventlog_s", "lcm.EventLog iteration (no decoding)"),
                           ("eventlog_decode_s", "lcm.EventLog + generated decode"),
                           ("logplayer_s", "lcm-logplayer to memq:// (process)")):
            print(f"  {label:38s} {n / d[key] / 1e3:8.0f} k events/s   "
                  f"(ours x{d[key] / d['ours_s']:.2f} its speed)")
        print(f"  goal >= 200 k events/s: {verdict(goal)}")
        results["decode"] = {**d, "events_per_s": rate, "pass": goal}

        m = bench_metrics(run, repeat)
        goal = m["metrics_s"] <= 5.0
        failed |= not goal
        print(f"\n2. metrics of the {minutes:g}-minute 10-robot log (process wall time, best of "
              f"{repeat})")
        print(f"  python -m host.replay metrics          {m['metrics_s']:8.2f} s")
        print(f"  python loop over lcm.EventLog          {m['eventlog_process_s']:8.2f} s")
        print(f"  lcm-logplayer to memq://               {m['logplayer_s']:8.2f} s")
        print(f"  goal <= 5 s{' (for 10 minutes; quick run)' if a.quick else ''}: "
              f"{verdict(goal)}")
        results["metrics"] = {**m, "pass": goal}

        bigp = tmp / "big.lcmlog"
        t = time.perf_counter()
        frame = camera_jpeg()
        nb, sb = write_log(bigp, _messages(10, 1e9, frame), limit_bytes=int(big))
        print(f"\n3. peak memory on a {sb / 1e9:.2f} GB log ({nb} events, camera frames of "
              f"{len(frame) / 1e3:.0f} kB; written in {time.perf_counter() - t:.1f} s)", flush=True)
        mem = bench_memory(bigp, tmp)
        streaming = ("info", "metrics", "export csv", "export parquet", "export mcap")
        goal = all(mem[k]["rc"] == 0 and mem[k]["peak_rss_mb"] < 200 for k in streaming)
        failed |= not goal
        worst = max(mem[k]["peak_rss_mb"] for k in streaming)
        print(f"  goal < 200 MB for {', '.join(streaming)} (worst {worst:.0f} MB): {verdict(goal)}")
        results["memory"] = {"log_bytes": sb, "events": nb, "commands": mem, "pass": goal}
    finally:
        if not a.keep:
            shutil.rmtree(tmp, ignore_errors=True)
    results["pass"] = not failed
    print(f"\nbench_replay: {verdict(not failed)}")
    if a.json:
        with open(a.json, "w") as f:
            json.dump(results, f, indent=1)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
