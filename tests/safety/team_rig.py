"""A simulated team run for the safety tests: the real launcher, firmware simulator,
one onboard.arcosd per robot and the live planner, in the isolated network of
`make test`, with an LCM listener in the test process (process status, ground truth,
auth status) and the recorded log analysed afterwards from the simulator's ground
truth (never from what the stack believes).

``TeamRun(..., time_source="bus")`` runs the team on the simulated clock (the launcher's
``--time-source bus``): ``run.clock`` is then a follower of that clock in the test process
(it never holds time), the listener's waits count simulated seconds, and instants the
test takes with ``run.clock.time()`` are on the ground truth's own timeline."""
from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import lcm

import lcmtypes
from mrobot_common import auth
from mrobot_common.daemon import Clock

REPO = Path(__file__).resolve().parents[2]
DEMO_TEAM = REPO / "teams" / "demo.toml"

# start poses of the demo team (Ch. 4.3.3), robots 0..9
DEMO_STARTS = [(0, "p3dx-sh", 0.3, (0.312, 0.414, -172.8)), (1, "amigo", 0.1, (1.127, 0.457, -99.1)),
               (2, "p3dx-sh", 0.3, (1.92, 0.431, -28.8)), (3, "amigo", 0.1, (2.696, 0.486, 141.1)),
               (4, "p3dx-sh", 0.3, (0.682, 1.132, -28.1)), (5, "amigo", 0.1, (1.46, 1.135, 162.6)),
               (6, "p3dx-sh", 0.3, (2.327, 1.153, -5.2)), (7, "amigo", 0.1, (0.336, 1.857, 159.4)),
               (8, "p3dx-sh", 0.3, (1.14, 1.813, -137.3)), (9, "amigo", 0.1, (1.921, 1.82, -56.9))]


def make_key(path: Path) -> Path:
    auth.write_keyring(path, auth.Keyring(path, {1: os.urandom(32)}, 1))
    return path


def team_env() -> dict:
    """The environment of a team's processes for a module-scoped run: the repository on
    PYTHONPATH, this test's isolated udpm bus (what the ``py_env`` and ``udpm_url`` fixtures
    give a single test)."""
    env = dict(os.environ)
    env["PYTHONPATH"] = str(REPO) + os.pathsep + env.get("PYTHONPATH", "")
    env.setdefault("PYTHONUNBUFFERED", "1")
    url = env["LCM_DEFAULT_URL"]
    assert url.startswith("udpm://239.") and "ttl=0" in url, url
    return env


def write_team(tmp: Path, *, port_base: int = 0, n: int = 10, key_file: Path | None = None,
               planner_args=(), sim_args=(), arcosd_args=(), extra="", pty: bool = False) -> Path:
    """The demo team (first ``n`` robots) with its own ports (or ptys: links that behave
    like serial ports), log folder and key."""
    lines = ["[team]", 'name = "safety"', f'log_dir = "{tmp / "out"}"', "",
             "[auth]", f'key_file = "{key_file}"' if key_file else "insecure = true", "",
             "[sim]", 'daemons = ["sim_arcos"]', "", "[base]", 'daemons = ["planner", "logger"]', "",
             "[daemon.planner]",
             "args = " + json.dumps(["--desired-distance", "1.3", "--alert-distance", "0.9",
                                     "--avoidance", "layered", *planner_args]),
             "start_delay_s = 1.0", ""]
    if sim_args:
        lines += ["[daemon.sim_arcos]", "args = " + json.dumps(list(sim_args)), ""]
    if arcosd_args:
        lines += ["[daemon.arcosd]", "args = " + json.dumps(list(arcosd_args)), ""]
    for rid, model, radius, start in DEMO_STARTS[:n]:
        link = f"{tmp / 'pty'}/robot{rid}" if pty else f"socket://127.0.0.1:{port_base + rid}"
        lines += ["[[robot]]", f"id = {rid}", f'model = "{model}"', f"radius_m = {radius}",
                  "start = [%r, %r, %r]" % start, 'daemons = ["arcosd"]',
                  f'links = {{ arcos = "{link}" }}', ""]
    path = tmp / "team.toml"
    path.write_text("\n".join(lines) + extra)
    return path


#: On the simulated clock, how many wall seconds per simulated second of a wait before it
#: counts as stuck (the lock-step clock ran at 0.3x real time at load 20-30 here).
WALL_BACKSTOP = 20.0


@dataclass
class Listener:
    """Background LCM listener: process status, auth status, ground truth (with the
    wall time each arrived)."""
    url: str
    procs: dict = field(default_factory=dict)      # name -> last process_status_t
    auth: dict = field(default_factory=dict)       # robot id -> last auth_status_t
    truth: list = field(default_factory=list)      # (wall_s, sim_ground_truth_t)
    links: dict = field(default_factory=dict)      # robot id -> last link_status_t
    clock: Clock = field(default_factory=Clock)    # what the waits count (simulated or wall)

    def __post_init__(self):
        self.lc = lcm.LCM(self.url)
        self.lc.subscribe("PROCESS_STATUS", self._proc)
        self.lc.subscribe("^R[0-9]+_ARCOS_AUTH$", self._auth)
        self.lc.subscribe("^R[0-9]+_LINK$", self._link)
        self.lc.subscribe("SIM_GROUND_TRUTH", self._gt)
        self._stop = False
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _proc(self, ch, data):
        m = lcmtypes.process_status_t.decode(data)
        self.procs[m.name] = m

    def _auth(self, ch, data):
        m = lcmtypes.auth_status_t.decode(data)
        self.auth[m.robot_id] = m

    def _link(self, ch, data):
        m = lcmtypes.link_status_t.decode(data)
        self.links[m.robot_id] = m

    def _gt(self, ch, data):
        self.truth.append((time.time(), lcmtypes.sim_ground_truth_t.decode(data)))

    def _run(self):
        while not self._stop:
            self.lc.handle_timeout(50)

    def close(self):
        self._stop = True
        self.thread.join(2)

    def pid(self, name: str, timeout=20.0) -> int:
        def running():
            m = self.procs.get(name)
            return m is not None and m.pid > 0 and m.state == lcmtypes.process_status_t.STATE_RUNNING
        if not self._until(running, timeout):
            raise AssertionError(f"{name} never reported running: {self.procs.get(name)}")
        return self.procs[name].pid

    def wait(self, pred, timeout, what):
        if not self._until(pred, timeout):
            raise AssertionError(f"timed out after {timeout} s ({self._kind()}) waiting for {what}")

    def _kind(self) -> str:
        return "simulated" if type(self.clock) is not Clock else "wall"

    def _until(self, pred, timeout) -> bool:
        """True once ``pred()``; False after ``timeout`` seconds of the clock (on the
        simulated clock also after WALL_BACKSTOP times that in wall seconds: time stuck)."""
        end = self.clock.monotonic() + timeout
        wall_end = time.monotonic() + timeout * WALL_BACKSTOP
        while self.clock.monotonic() < end and time.monotonic() < wall_end:
            if pred():
                return True
            time.sleep(0.05)
        return pred()

    def sim_time_at(self, wall: float) -> float:
        """Simulated time at a wall-clock instant (from the ground-truth stamps)."""
        prev = None
        for t, m in self.truth:
            w = m.utime / 1e6
            if w >= wall:
                if prev is None:
                    return m.sim_time_s
                (w0, s0) = prev
                return s0 + (wall - w0) * (m.sim_time_s - s0) / max(w - w0, 1e-9)
            prev = (w, m.sim_time_s)
        raise AssertionError(f"no ground truth after wall time {wall}")


#: a team run ends once the team has been in the band the checks ask for (the mean
#: Gabriel-neighbour distance of the ground truth within 5 % of 1.3 m, as
#: ``host.replay metrics`` computes it) for this long (simulated s) after its last fault,
#: at the latest at the end of its 45 s (a team that never converges runs them all, and
#: fails the checks as it did): the checks look at the spreading, the faults and the
#: convergence, and the 10-20 s of a converged team after them added nothing to them
CONVERGED_S = 5.0
DESIRED_M, BAND = 1.3, 0.05


def end_once_converged(run, after_s: float, until_s: float = math.inf) -> float | None:
    """End ``run`` (as its ``--duration`` would) once the ground truth after ``after_s``
    (simulated s) has been in the band for :data:`CONVERGED_S`, or at ``until_s``; the
    simulated time it ended at once converged, None when it ended at ``until_s`` or by
    itself first. Sampled every 0.2 s, as the metrics are."""
    import numpy as np
    from host.replay.metrics import average_distance
    seen, since, last = 0, None, -math.inf
    while run.proc.poll() is None:
        new = run.listener.truth[seen:]
        seen += len(new)
        for _, m in new:
            t = m.sim_time_s
            if t >= until_s:
                run.end()
                return None
            if t < after_s or t < last + 0.2:
                continue
            last = t
            d = average_distance(np.array([m.x_m[:m.n]]), np.array([m.y_m[:m.n]]))[0]
            since = (t if since is None else since) if abs(d - DESIRED_M) <= BAND * DESIRED_M else None
            if since is not None and t - since >= CONVERGED_S:
                run.end()
                return t
        time.sleep(0.1)
    return None



class TeamRun:
    """``python -m mrobot_launch TEAM --duration S`` as a child process (own session, so
    the test can always clean up exactly what it started)."""

    def __init__(self, team: Path, duration: float, env: dict, extra_args=(),
                 time_source: str = "wall"):
        self.team = team
        self.out = team.parent / "out"
        self.url = env["LCM_DEFAULT_URL"]
        self.time_source = time_source
        self.listener = Listener(self.url)
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "mrobot_launch", str(team), "--duration", str(duration),
             "--grace", "3", "--time-source", time_source, *extra_args], env=env,
            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, start_new_session=True)
        self.clock = Clock()
        if time_source == "bus":       # the launcher starts the master first thing
            from mrobot_common.busclock import BusClock
            try:
                self.clock = BusClock(self.url, "test", wait_s=60.0)
            except BaseException:
                self.stop()
                raise
            self.listener.clock = self.clock

    @property
    def clock_summary(self) -> dict:
        """The clock master's summary (simulated and wall seconds, ratio, who was dropped)."""
        return json.loads((self.out / "sim_clock_summary.json").read_text())

    def wait(self, timeout: float) -> str:
        try:
            out, _ = self.proc.communicate(timeout=timeout)
        finally:
            self.stop()
        return out

    def end(self):
        """Stop the team now, as at the end of ``--duration`` (SIGTERM to the launcher: it
        stops its processes and exits 0); for a test whose checks are done before then."""
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)

    def stop(self):
        if self.proc.poll() is None:
            os.killpg(self.proc.pid, signal.SIGTERM)
            try:
                self.proc.wait(15)
            except subprocess.TimeoutExpired:
                os.killpg(self.proc.pid, signal.SIGKILL)
                self.proc.wait()
        self.listener.close()
        if hasattr(self.clock, "close"):
            self.clock.close()

    @property
    def log(self) -> Path:
        return self.out / "run.lcmlog"


def metrics(log: Path, env: dict) -> dict:
    res = subprocess.run([sys.executable, "-m", "host.replay", "metrics", str(log), "--json",
                          "--desired-distance", "1.3"], capture_output=True, text=True, env=env,
                         timeout=120)
    assert res.returncode == 0, res.stderr[-2000:]
    return json.loads(res.stdout)


def truth_samples(log: Path):
    from host.replay.logread import events
    return [e.msg for e in events(log, only={"SIM_GROUND_TRUTH"})]


def no_collisions(samples) -> tuple[int, float]:
    """(contact events, closest gap in m) over ground-truth samples, computed here from
    the true poses and radii (not trusting a single counter)."""
    closest = math.inf
    for m in samples:
        for i in range(m.n):
            for j in range(i + 1, m.n):
                gap = math.hypot(m.x_m[i] - m.x_m[j], m.y_m[i] - m.y_m[j]) - m.radius_m[i] - m.radius_m[j]
                closest = min(closest, gap)
    return (samples[-1].contact_events if samples else 0), closest


def first_at_rest(samples, t_from: float, v_eps=0.01, w_eps=0.02, robots=None):
    """Simulated time of the first ground-truth sample at or after ``t_from`` at which
    every robot (or those in ``robots``) is at rest."""
    for m in samples:
        if m.sim_time_s < t_from:
            continue
        idx = [k for k in range(m.n) if robots is None or m.robot_id[k] in robots]
        if all(abs(m.v_mps[k]) < v_eps and abs(m.omega_radps[k]) < w_eps for k in idx):
            return m.sim_time_s
    return None


NFT_TABLE = "mrobot_loss"


def nft_available() -> str | None:
    """None when datagram loss can be injected here, else why not."""
    import shutil
    from mrobot_common import isolation as isolate
    if shutil.which("nft") is None:
        return ("nftables is not installed (`nft` missing): install Debian's nftables "
                "(`make netfilter` or .ci/run does)")
    if os.environ.get(isolate.ENV_FLAG) != "netns" or isolate.check_isolated():
        return "not inside the private network namespace of `make test` (sim.isolate)"
    res = subprocess.run(["nft", "list", "tables"], capture_output=True, text=True)
    if res.returncode != 0:
        return f"nft cannot run here: {res.stderr.strip()}"
    return None


class DatagramLoss:
    """Drop ``percent`` % of the UDP datagrams to ``port`` on this namespace's loopback
    (nftables ``numgen random``; the kernel here has no netem qdisc)."""

    def __init__(self, percent: int, port: int):
        self.percent, self.port = int(percent), int(port)

    def _nft(self, *args):
        subprocess.run(["nft", *args], check=True, capture_output=True, text=True)

    def __enter__(self):
        self._nft("add", "table", "inet", NFT_TABLE)
        self._nft("add", "chain", "inet", NFT_TABLE, "in",
                  "{ type filter hook input priority 0; policy accept; }")
        self._nft("add", "rule", "inet", NFT_TABLE, "in", "udp", "dport", str(self.port),
                  "numgen", "random", "mod", "100", "<", str(self.percent), "counter", "drop")
        return self

    def counters(self) -> tuple[int, int]:
        """(datagrams dropped, bytes dropped) so far."""
        out = subprocess.run(["nft", "list", "table", "inet", NFT_TABLE], capture_output=True,
                             text=True, check=True).stdout
        import re
        m = re.search(r"counter packets (\d+) bytes (\d+)", out)
        return (int(m.group(1)), int(m.group(2))) if m else (0, 0)

    def __exit__(self, *exc):
        subprocess.run(["nft", "delete", "table", "inet", NFT_TABLE], capture_output=True)
