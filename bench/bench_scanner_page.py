"""Scanner page benchmark: the cost of the page with 4 carts against the same page with 1
cart (the baseline, same run), in headless Chromium on the Southbury layout.

    python -m bench.bench_scanner_page [--quick] [--carts N] [--seconds S]

Runs inside the isolated network (``make bench``): a publisher process plays N
acquisition daemons at the registry's rates (``R<id>_RMMT_STATUS`` 2 Hz, ``R<id>_STATE``
and SIM_GROUND_TRUTH 10 Hz) and the room scanned at one rate whatever N: a tile sample
every 0.5 s from the fleet (each cart one every 0.5 N s, on its own part of the room;
ten times a real cart's rate), and the console process. Measured in the page: the time of one map draw (``Heatmap.draw``: the
layout, the merged map of every cart's samples, every cart), of one status refresh
(the panels and the table, 4 Hz) and the frame rate; and the console process's CPU
(user + system, /proc/PID/stat) over the same window, as a share of one core. On a
loaded machine a timing inside the window includes the renderer's preemption, so after
the window the page's own draw and status refresh are also timed as the best of 7
batches, and the two pages are measured ``--rounds`` times alternately (each figure the
best of its rounds). Goals with 4 carts: a map draw (best batch) and the page's script time per
second at most 1.5x the 1-cart page's, the frame rate at least 0.9x; the status refresh
(a panel per cart) is reported.
"""
from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
import urllib.request

from bench.bench_console import REPO, child_env, cpu_s
from mrobot_common.subproc import die_with_parent

SOUTHBURY = REPO / "layouts" / "southbury.layout"


def publish(n: int) -> None:
    """N carts' daemons (and their robots' states and truth), until killed."""
    import math

    import lcm

    import lcmtypes
    from mrobot_common import layout as L
    lay = L.load(SOUTHBURY)
    free = [(x, y) for y in range(lay.ny) for x in range(lay.nx) if lay.is_free(x, y)]
    part = [free[i * len(free) // n:(i + 1) * len(free) // n] for i in range(n)]
    lc = lcm.LCM()
    t0, k = time.monotonic(), 0
    while True:
        gt = lcmtypes.sim_ground_truth_t()
        gt.n, gt.robot_id = n, list(range(n))
        gt.x_m, gt.y_m, gt.theta_rad, gt.radius_m = [], [], [], []
        for i in range(n):
            x, y = part[i][(k // (5 * n)) % len(part[i])]      # a new tile every 0.5 * n s
            cx, cy = lay.tile_center(x, y)
            gt.x_m.append(cx + 0.75); gt.y_m.append(cy); gt.theta_rad.append(0.0)
            gt.radius_m.append(0.3)
            st = lcmtypes.robot_state_t()
            st.robot_id, st.x_m, st.y_m, st.link_state, st.battery_v = i, cx + 0.75, cy, 2, 25.0
            lc.publish(f"R{i}_STATE", st.encode())
            if k % 5 == 0:                                      # status 2 Hz
                s = lcmtypes.rmmt_status_t()
                s.robot_id, s.ready, s.state, s.scan_open, s.scan_name = i, True, s.STATE_READY, True, "bench"
                s.tile_x, s.tile_y, s.tile_id, s.pose_known = x, y, L.tile_name(x, y), True
                s.cart_x_m, s.cart_y_m = cx, cy
                s.tiles_registered, s.tiles_total = k // (5 * n), len(free)
                s.box_state = s.dio_state = s.robot_state = 2
                s.last_sample_mean_c = s.last_sample_min_c = s.last_sample_max_c = math.nan
                lc.publish(f"R{i}_RMMT_STATUS", s.encode())
            if k % 5 == 0 and (k // 5) % n == i:               # the fleet: a sample every 0.5 s
                m = lcmtypes.tile_sample_t()
                m.utime, m.robot_id, m.tile_col, m.tile_row = int(time.time() * 1e6), i, x, y
                m.tile_id = L.tile_name(x, y)
                m.temperature_c = [18.0 + 0.1 * ((x + y + j) % 60) for j in range(72)]
                lc.publish(f"R{i}_TILE_SAMPLE", m.encode())
        gt.v_mps, gt.omega_radps = [0.0] * n, [0.0] * n
        lc.publish("SIM_GROUND_TRUTH", gt.encode())
        k += 1
        time.sleep(max(0.0, t0 + k * 0.1 - time.monotonic()))


# timing hooks put into the page: every map draw and status refresh, every frame
HOOKS = """() => {
  const T = window.__bench = {draw: [], status: [], frames: 0};
  const d = Heatmap.draw;
  Heatmap.draw = function (...a) { const t = performance.now(); d.apply(this, a); T.draw.push(performance.now() - t); };
  const r = renderStatus;          // the page calls it by name every 250 ms
  renderStatus = function () { const t = performance.now(); r(); T.status.push(performance.now() - t); };
  const f = () => { T.frames++; requestAnimationFrame(f); }; requestAnimationFrame(f);
}"""
RESULT = """() => { const T = window.__bench, dt = (performance.now() - window.__t0) / 1000;
  const q = (l, p) => { const s = l.slice().sort((a, b) => a - b); return s.length ? s[Math.floor(s.length * p)] : null; };
  const sum = (l) => l.reduce((a, v) => a + v, 0);
  return {fps: T.frames / dt, draw50: q(T.draw, 0.5), draw95: q(T.draw, 0.95), draws: T.draw.length / dt,
          busy: (sum(T.draw) + sum(T.status)) / dt / 10,
          status50: q(T.status, 0.5), status95: q(T.status, 0.95),
          carts: document.querySelectorAll('#carts .cartpanel').length,
          samples: Object.values(st.samples).reduce((a, l) => a + l.length, 0)}; }"""


# the same work repeated on the page's state after the window: the best of 7 batches (a
# batch preempted by the loaded machine does not count); a refresh with every age changed
MICRO = """() => {
  const best = (fn, k) => { let b = Infinity;
    for (let j = 0; j < 7; j++) { const t = performance.now(); for (let i = 0; i < k; i++) fn();
                                  b = Math.min(b, (performance.now() - t) / k); }
    return b; };
  return {drawBest: best(() => draw(), 10),
          statusBest: best(() => { session.snapAt -= 1000; renderStatus(); }, 20)}; }"""


def measure(n: int, seconds: float, env: dict) -> dict:
    from console_browser import chromium, free_port
    port = free_port()
    procs = [subprocess.Popen([sys.executable, "-m", "host.console", "--port", str(port),
                               "--layout", str(SOUTHBURY)], env=env, stdout=subprocess.DEVNULL,
                              stderr=subprocess.DEVNULL, preexec_fn=die_with_parent),
             subprocess.Popen([sys.executable, "-m", "bench.bench_scanner_page", "--publish", str(n)],
                              env=env, cwd=REPO, preexec_fn=die_with_parent)]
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
            page.goto(f"http://127.0.0.1:{port}/scanner")
            page.wait_for_function(f"document.querySelectorAll('#carts .cartpanel').length >= {n} "
                                   f"&& scannerStats.samples >= 4", timeout=30000)
            page.evaluate(HOOKS)
            page.wait_for_timeout(1000)
            page.evaluate("Object.assign(window.__bench, {draw: [], status: [], frames: 0}); "
                          "window.__t0 = performance.now()")
            c0, w0 = cpu_s(procs[0].pid), time.monotonic()
            page.wait_for_timeout(int(seconds * 1000))
            r = page.evaluate(RESULT)
            r.update(page.evaluate(MICRO))
            r["cpu"] = (cpu_s(procs[0].pid) - c0) / (time.monotonic() - w0)
            return r
    finally:
        for p in procs:
            p.terminate()
            p.wait(10)


def best(rs: list[dict]) -> dict:
    """The least disturbed of several measurements, figure by figure: the highest frame
    rate and draw rate, the lowest times and CPU."""
    hi = {"fps", "draws", "carts", "samples"}
    return {k: (max if k in hi else min)(r[k] for r in rs if r[k] is not None) for k in rs[0]}


def report(n: int, base: dict, load: dict) -> None:
    print(f"{'':10s} {'fps':>6s} {'draws/s':>8s} {'map draw p50/p95 ms':>20s} "
          f"{'status p50/p95 ms':>18s} {'page script %':>14s} {'best draw ms':>13s} "
          f"{'best status ms':>15s} {'samples':>8s} {'console CPU %':>14s}")
    for name, r in (("1 cart", base), (f"{n} carts", load)):
        print(f"{name:10s} {r['fps']:6.1f} {r['draws']:8.1f} {r['draw50']:9.2f} / {r['draw95']:6.2f}  "
              f"{r['status50']:8.2f} / {r['status95']:6.2f}  {r['busy']:14.1f} {r['drawBest']:13.2f} "
              f"{r['statusBest']:15.3f} {r['samples']:8d} {100 * r['cpu']:14.1f}")
    checks = [("map draw (best batch)", load["drawBest"] / base["drawBest"], 1.5, "<="),
              ("page script time (map draws + status refreshes per second)",
               load["busy"] / base["busy"], 1.5, "<="),
              ("frame rate", load["fps"] / base["fps"], 0.9, ">=")]
    for what, ratio, goal, op in checks:
        ok = ratio <= goal if op == "<=" else ratio >= goal
        print(f"{what} with {n} carts: x{ratio:.2f} of 1 cart's (goal {op} {goal}): "
              f"{'PASS' if ok else 'FAIL'}")
    print(f"status refresh (best batch, a panel per cart): {load['statusBest']:.2f} ms with {n} carts, "
          f"x{load['statusBest'] / base['statusBest']:.2f} of 1 cart's {base['statusBest']:.2f} ms")
    print(f"console CPU: {100 * load['cpu']:.1f} % of a core with {n} carts, "
          f"x{load['cpu'] / max(base['cpu'], 1e-6):.2f} of 1 cart's {100 * base['cpu']:.1f} %")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m bench.bench_scanner_page",
                                 description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="5 s windows instead of 15 s")
    ap.add_argument("--carts", type=int, default=4, help="carts against the 1-cart baseline (default 4)")
    ap.add_argument("--seconds", type=float, default=None)
    ap.add_argument("--rounds", type=int, default=2, help="measurements of each, alternated (default 2)")
    ap.add_argument("--publish", type=int, default=None, metavar="N", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.publish is not None:           # the publisher process of a measurement
        publish(args.publish)
        return 0
    secs = args.seconds or (5.0 if args.quick else 15.0)
    sys.path.insert(0, str(REPO / "tests" / "console"))
    with tempfile.TemporaryDirectory() as tmp:
        env = child_env("bench_scanner_page", tmp)
        if env is None:
            return 1
        runs = {1: [], args.carts: []}
        for _ in range(args.rounds):            # alternated: the machine's load drifts
            for n in runs:
                runs[n].append(measure(n, secs, env))
    report(args.carts, best(runs[1]), best(runs[args.carts]))
    return 0


if __name__ == "__main__":
    sys.exit(main())
