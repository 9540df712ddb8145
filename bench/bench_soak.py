"""Soak: the demo team for a long run (default 30 min) through the real launcher, and a
50-robot team for two minutes, with the planner's state loss measured against a baseline.

    python -m bench.bench_soak [--minutes 30] [--quick] [--robots50-s 120] [--json OUT]

Part 1 (the demo team, 10 robots, signed): every 10 s it samples the resident memory of
every process (from the PIDs the launcher publishes on PROCESS_STATUS), the UDP receive
queue of every process's LCM socket (/proc/net/udp, by socket inode), and the latency of
R<id>_STATE and R<id>_MOTION_CMD (receive time - utime, same clock). Reported per process:
memory first/last window and growth; latency p50/p99 per fifth of the run; queue maxima;
states lost per robot (the planner's own sequence-gap count). Goals: memory growth < 5 MB
per process after the first window, latency of the last fifth: p50 <= 1.5 x the first
+ 0.5 ms and p99 <= 2 x the first + 5 ms (the machine is shared: p99 is noisy),
no receive queue growing (last fifth max <= 2 x first fifth max + 64 KB), state loss < 1 %.

Part 2 (50 robots on this 2-core machine): the planner's lost states in the same run with
the old behaviour (``--state-queue 30 --drain-every 0``: LCM's default subscription queue
of 30 messages, which its receive thread fills and then drops from while a control cycle
runs; read only between cycles) and with the fix (a 2000-message queue for the one regex
subscription that carries every robot's state, read every 8 robots). Goal: loss < 1 %.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import re
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import lcm
import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

import lcmtypes  # noqa: E402
from mrobot_common import auth, cliargs  # noqa: E402
from mrobot_common.subproc import die_with_parent
from mrobot_common import isolation as isolate  # noqa: E402

SAMPLE_S = 10.0
BASELINE = "baseline (LCM's 30-message subscription queue, read between cycles)"
FIX = "fix (2000-message state queue, read every 8 robots)"


def team_file(tmp: Path, n: int, port_base: int, planner_args=()) -> Path:
    """The demo team (n = 10) or a larger one placed like it (Ch. 4.3.3 spacing)."""
    key = tmp / "team.key"
    auth.write_keyring(key, auth.Keyring(key, {1: os.urandom(32)}, 1))
    if n == 10:
        text = (ROOT / "teams" / "demo.toml").read_text()
        text = text.replace('log_dir = "out/demo"', f'log_dir = "{tmp / "out"}"')
        text = text.replace("[auth]\nephemeral = true", f'[auth]\nkey_file = "{key}"')
        for i in range(10):
            text = text.replace(f"127.0.0.1:{8101 + i}\"", f"127.0.0.1:{port_base + i}\"")
        if planner_args:
            text = text.replace('"--avoidance", "layered"]',
                                '"--avoidance", "layered", ' + ", ".join(json.dumps(a) for a in planner_args) + "]")
        path = tmp / "team.toml"
        path.write_text(text)
        return path
    from host.planner.placement import place
    models = ["p3dx-sh" if i % 2 == 0 else "amigo" for i in range(n)]
    radius = np.array([0.3 if m == "p3dx-sh" else 0.1 for m in models])
    pl = place(n, radius, math.sqrt(n) * 1.0, np.random.default_rng(7), max_gap=0.7)
    lines = ["[team]", 'name = "soak"', f'log_dir = "{tmp / "out"}"', "[auth]", f'key_file = "{key}"',
             "[sim]", 'daemons = ["sim_arcos"]', "[base]", 'daemons = ["planner", "logger"]',
             "[daemon.planner]",
             "args = " + json.dumps(["--desired-distance", "1.3", "--alert-distance", "0.9",
                                     "--avoidance", "layered", *planner_args]),
             "start_delay_s = 2.0"]
    for i in range(n):
        lines += ["[[robot]]", f"id = {i}", f'model = "{models[i]}"', f"radius_m = {radius[i]}",
                  "start = [%r, %r, %r]" % (float(pl.x[i]), float(pl.y[i]), math.degrees(pl.theta[i])),
                  'daemons = ["arcosd"]', f'links = {{ arcos = "socket://127.0.0.1:{port_base + i}" }}']
    path = tmp / "team.toml"
    path.write_text("\n".join(lines) + "\n")
    return path


def rss_kb(pid: int) -> int | None:
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1])
    except OSError:
        return None
    return None


def udp_queues() -> dict[int, int]:
    """Socket inode -> bytes waiting in its receive queue."""
    out = {}
    for f in ("/proc/net/udp", "/proc/net/udp6"):
        try:
            lines = Path(f).read_text().splitlines()[1:]
        except OSError:
            continue
        for line in lines:
            p = line.split()
            out[int(p[9])] = int(p[4].split(":")[1], 16)
    return out


def socket_inodes(pid: int) -> list[int]:
    inodes = []
    try:
        for fd in os.listdir(f"/proc/{pid}/fd"):
            try:
                link = os.readlink(f"/proc/{pid}/fd/{fd}")
            except OSError:
                continue
            m = re.match(r"socket:\[(\d+)\]", link)
            if m:
                inodes.append(int(m.group(1)))
    except OSError:
        pass
    return inodes


class Monitor:
    """Listens to the team's bus: PIDs, latencies; samples memory and queues."""

    def __init__(self, url):
        self.lc = lcm.LCM(url)
        self.pids: dict[str, int] = {}
        self.lat = {"STATE": [], "MOTION_CMD": []}     # (wall, latency_s)
        self.lc.subscribe("PROCESS_STATUS", self._proc)
        self.lc.subscribe("^R[0-9]+_STATE$", lambda c, d: self._lat("STATE", d, lcmtypes.robot_state_t))
        self.lc.subscribe("^R[0-9]+_MOTION_CMD$", lambda c, d: self._lat("MOTION_CMD", d, lcmtypes.motion_cmd_t))
        self.samples = []           # (t, {name: rss_kb}, {name: queue_bytes})
        self._stop = threading.Event()
        self.thread = threading.Thread(target=self._run, daemon=True)

    def _proc(self, ch, data):
        m = lcmtypes.process_status_t.decode(data)
        if m.pid > 0:
            self.pids[m.name] = m.pid

    def _lat(self, key, data, cls):
        now = time.time()
        self.lat[key].append((now, now - cls.decode(data).utime / 1e6))

    def _run(self):
        while not self._stop.is_set():
            self.lc.handle_timeout(50)

    def sample(self, t, launcher_pid):
        q = udp_queues()
        rss, queues = {}, {}
        for name, pid in list(self.pids.items()) + [("launcher", launcher_pid)]:
            r = rss_kb(pid)
            if r is not None:
                rss[name] = r
                queues[name] = sum(q.get(i, 0) for i in socket_inodes(pid))
        self.samples.append((t, rss, queues))

    def close(self):
        self._stop.set()
        self.thread.join(2)


def run_team(team: Path, seconds: float, env: dict, progress: str, sample: bool) -> tuple:
    mon = Monitor(env["LCM_DEFAULT_URL"])
    mon.thread.start()
    proc = subprocess.Popen([sys.executable, "-m", "mrobot_launch", str(team), "--duration", str(seconds)],
                            env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                            start_new_session=True, preexec_fn=die_with_parent)
    t0 = time.monotonic()
    try:
        next_sample = t0 + SAMPLE_S
        while proc.poll() is None:
            time.sleep(0.5)
            now = time.monotonic()
            if sample and now >= next_sample:
                mon.sample(now - t0, proc.pid)
                next_sample += SAMPLE_S
                print(f"  {progress}: {now - t0:6.0f} / {seconds:.0f} s", flush=True)
        err = proc.stderr.read()
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGTERM)
            proc.wait(30)
        mon.close()
    plog = (team.parent / "out" / "planner.log").read_text()
    tail = plog.rsplit("planner stopped; ", 1)[-1]
    counters = dict(kv.rsplit(" ", 1) for kv in tail.splitlines()[0].strip().split(", "))
    m = re.findall(r"planner lost states per robot: (\{.*\})", plog)
    lost = {int(k): v for k, v in json.loads(m[-1]).items()} if m else {}
    return mon, {k: int(float(v)) for k, v in counters.items()}, lost, proc.returncode, err


def pct(xs, q):
    xs = sorted(xs)
    return xs[min(len(xs) - 1, int(q * len(xs)))] if xs else math.nan


def soak(minutes: float, env: dict, out: dict) -> bool:
    seconds = minutes * 60
    with tempfile.TemporaryDirectory(prefix="soak10-") as d:
        team = team_file(Path(d), 10, 8901)
        mon, counters, lost, rc, err = run_team(team, seconds, env, "demo team", True)
    ok = rc == 0
    print(f"demo team, {minutes:g} min: launcher exit {rc}")
    samples = mon.samples
    if len(samples) < 3:
        print("FAIL: too few samples")
        return False
    first, last = samples[0], samples[-1]
    mem = {}
    print(f"{'process':<14} {'RSS first MB':>12} {'RSS last MB':>12} {'growth MB':>10} {'queue max KB first/last fifth':>32}")
    k = max(1, len(samples) // 5)
    for name in sorted(last[1]):
        if name not in first[1]:
            continue
        g = (last[1][name] - first[1][name]) / 1024
        q1 = max(s[2].get(name, 0) for s in samples[:k]) / 1024
        q5 = max(s[2].get(name, 0) for s in samples[-k:]) / 1024
        mem[name] = dict(first_mb=first[1][name] / 1024, last_mb=last[1][name] / 1024, growth_mb=g,
                         queue_first_kb=q1, queue_last_kb=q5)
        flag = "" if g < 5 and q5 <= 2 * q1 + 64 else "  <-- FAIL"
        ok &= not flag
        print(f"{name:<14} {first[1][name] / 1024:12.1f} {last[1][name] / 1024:12.1f} {g:10.2f} "
              f"{q1:15.1f} / {q5:<14.1f}{flag}")
    lat_rows = {}
    for key, xs in mon.lat.items():
        if not xs:
            continue
        t0 = xs[0][0]
        span = (xs[-1][0] - t0) / 5
        rows = []
        for i in range(5):
            w = [l for t, l in xs if t0 + i * span <= t < t0 + (i + 1) * span]
            rows.append((pct(w, .5) * 1e3, pct(w, .99) * 1e3, len(w)))
        lat_rows[key] = rows
        good = rows[-1][0] <= 1.5 * rows[0][0] + 0.5 and rows[-1][1] <= 2 * rows[0][1] + 5
        ok &= good
        print(f"latency {key:<10} p50/p99 ms per fifth: " +
              "  ".join(f"{a:.2f}/{b:.2f}" for a, b, _ in rows) + ("" if good else "  <-- FAIL"))
    total = counters.get("states", 0) + counters.get("lost_states", 0)
    loss = counters.get("lost_states", 0) / total if total else math.nan
    ok &= loss < 0.01
    print(f"planner states {counters.get('states')} lost {counters.get('lost_states')} "
          f"({100 * loss:.3f} %); per robot: {lost}")
    out["soak"] = dict(minutes=minutes, memory=mem, latency_ms=lat_rows, planner=counters,
                       lost_per_robot=lost, state_loss_pct=100 * loss, samples=len(samples))
    print(f"soak: {'PASS' if ok else 'FAIL'}")
    return ok


def fifty(seconds: float, env: dict, out: dict) -> bool:
    res = {}
    for label, args in ((BASELINE, ["--drain-every", "0", "--state-queue", "30"]),
                        (FIX, ["--drain-every", "8", "--state-queue", "2000"])):
        with tempfile.TemporaryDirectory(prefix="soak50-") as d:
            team = team_file(Path(d), 50, 9001, args)
            mon, counters, lost, rc, err = run_team(team, seconds, env, f"50 robots, {label}", False)
        total = counters.get("states", 0) + counters.get("lost_states", 0)
        res[label] = dict(states=counters.get("states"), lost=counters.get("lost_states"),
                          total=total, loss_pct=100 * counters.get("lost_states", 0) / max(total, 1),
                          cycles=counters.get("cycles"), worst_robot=max(lost.values()) if lost else None,
                          launcher_exit=rc)
        print(f"50 robots, {seconds:.0f} s, {label}: states received {counters.get('states')}, "
              f"lost {counters.get('lost_states')} of {total} ({res[label]['loss_pct']:.2f} %), "
              f"control cycles {counters.get('cycles')}, worst robot {res[label]['worst_robot']}")
    b, f = res[BASELINE], res[FIX]
    ok = f["loss_pct"] < 1.0
    versus = (f"x{b['lost'] / f['lost']:.1f} fewer" if f["lost"] else "none")
    print(f"50 robots: lost {f['lost']} states ({f['loss_pct']:.2f} %) against {b['lost']} "
          f"({b['loss_pct']:.2f} %) for the baseline in the same run ({versus}); "
          f"goal < 1 %: {'PASS' if ok else 'FAIL'}")
    out["fifty"] = res
    return ok


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m bench.bench_soak", description=__doc__.splitlines()[0])
    p.add_argument("--minutes", type=cliargs.positive_float, default=30.0,
                   help="length of the demo-team soak (default %(default)s)")
    p.add_argument("--robots50-s", type=cliargs.positive_float, default=120.0, metavar="S",
                   help="length of each 50-robot run (default %(default)s)")
    p.add_argument("--quick", action="store_true", help="1 minute soak, 40 s 50-robot runs")
    p.add_argument("--skip-50", action="store_true", help="only the demo-team soak")
    p.add_argument("--only-50", action="store_true", help="only the 50-robot runs")
    p.add_argument("--json", type=Path, default=None, help="write the figures here")
    a = p.parse_args(argv)
    if a.quick:
        a.minutes, a.robots50_s = min(a.minutes, 1.0), min(a.robots50_s, 40.0)
    if os.environ.get(isolate.ENV_FLAG) != "netns":
        argv2, env, mode = isolate.isolated_command([sys.executable, "-m", "bench.bench_soak",
                                                     *(argv if argv is not None else sys.argv[1:])])
        if mode == "netns":
            return subprocess.run(argv2, env=env, cwd=ROOT).returncode
        os.environ.update(env)           # the ttl=0 fallback (isolated_command said so)
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(143))     # stop the team on the way out
    out = {}
    ok = True if a.only_50 else soak(a.minutes, env, out)
    if not a.skip_50:
        ok &= fifty(a.robots50_s, env, out)
    if a.json:
        a.json.write_text(json.dumps(out, indent=1, default=float))
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
