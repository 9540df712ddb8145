"""Helpers of the console's browser tests: headless Chromium (Debian's ``chromium``
driven by Playwright), a page opener that records the page's script errors, the
simulator's ground truth as an independent observer, and polling waits (:func:`wait_js`
for a condition in the page, :func:`wait_until` for one in the test).

Never ``playwright install``: the browser is the system's (``make sysdeps``
installs it; CI's ``.ci/run`` does the same). A missing browser fails the test
with that instruction, it is not skipped.
"""
from __future__ import annotations

import contextlib
import os
import shutil
import socket
import tempfile
import threading
import time

import lcm

import lcmtypes

CHROMIUM = os.environ.get("MROBOT_CHROMIUM", "/usr/bin/chromium")
#: the control token the tests give the console (``--token-file``)
TOKEN = "browser-test-token-0123456789abcdef"
FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
         "--disable-background-networking", "--disable-component-update", "--disable-sync",
         # two pages of one test are both "in front": a background tab's timers run at
         # 1 Hz, slower than the dead-man allows (docs/console.md)
         "--disable-background-timer-throttling", "--disable-renderer-backgrounding",
         "--disable-backgrounding-occluded-windows"]


def require_chromium() -> str:
    if not (os.path.isfile(CHROMIUM) and os.access(CHROMIUM, os.X_OK)):
        raise AssertionError(f"{CHROMIUM} not found: install the browser tests' Debian packages "
                             f"with `make sysdeps` (apt-get install chromium)")
    return CHROMIUM


@contextlib.contextmanager
def browser():
    """One headless Chromium for a module's tests; each test takes a fresh context of it
    (``browser.new_context()``: its own cookies and storage, milliseconds to make)."""
    from playwright.sync_api import sync_playwright
    exe = require_chromium()
    with sync_playwright() as pw:
        b = pw.chromium.launch(executable_path=exe, headless=True, args=FLAGS)
        try:
            yield b
        finally:
            b.close()


@contextlib.contextmanager
def context(browser_, viewport=(1280, 900), timeout_ms: float | None = None):
    """A fresh context of ``browser_`` (closed afterwards): what :func:`chromium` gives,
    without starting a browser. ``timeout_ms``: how long its clicks and presses may wait
    for a starved page (Playwright's default 30 s)."""
    ctx = browser_.new_context(viewport={"width": viewport[0], "height": viewport[1]})
    if timeout_ms is not None:
        ctx.set_default_timeout(timeout_ms)
    try:
        yield ctx
    finally:
        ctx.close()


@contextlib.contextmanager
def chromium(viewport=(1280, 900)):
    """A fresh browser context (its own --user-data-dir, removed afterwards)."""
    from playwright.sync_api import sync_playwright
    exe = require_chromium()
    profile = tempfile.mkdtemp(prefix="mrobot-chromium-")
    try:
        with sync_playwright() as pw:
            ctx = pw.chromium.launch_persistent_context(
                profile, executable_path=exe, headless=True, args=FLAGS,
                viewport={"width": viewport[0], "height": viewport[1]})
            try:
                yield ctx
            finally:
                ctx.close()
    finally:
        shutil.rmtree(profile, ignore_errors=True)


def open_page(ctx, url, ready: str, timeout_ms: int):
    """A new page at ``url``, once the JavaScript expression ``ready`` holds; the page's
    uncaught script errors collect in ``page.errors``."""
    page = ctx.new_page()
    errors = []
    page.on("pageerror", lambda e: errors.append(str(e)))
    page.goto(url)
    wait_js(page, ready, timeout=timeout_ms)
    page.errors = errors
    return page


#: how often :func:`wait_js` evaluates its condition (ms). Playwright's default polls on
#: every animation frame, so the page renders 60 frames a second while a test waits; what
#: the tests wait on changes with a message or the pages' 250 ms status render.
POLL_MS = 100


def wait_js(page, expression: str, timeout: float, arg=None):
    """``page.wait_for_function(expression, arg=arg, timeout=timeout)``, evaluated every
    :data:`POLL_MS` ms rather than every animation frame; its first truthy value."""
    return page.wait_for_function(expression, arg=arg, timeout=timeout, polling=POLL_MS)


def require_isolation(what: str) -> None:
    if os.environ.get("MROBOT_ISOLATION") != "netns":
        raise AssertionError(f"the browser tests run {what} inside the isolated network: "
                             "run them through `make test` or `python -m sim.isolate -- pytest`")


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def wait_until(pred, timeout, what, interval=0.1):
    """``pred()``'s first true value; an OSError (a server not up yet) counts as false."""
    end = time.monotonic() + timeout
    last = None
    while time.monotonic() < end:
        try:
            last = pred()
            if last:
                return last
        except OSError:
            pass
        time.sleep(interval)
    raise AssertionError(f"timed out waiting for {what} (last: {last!r})")


class GroundTruth:
    """The simulator's SIM_GROUND_TRUTH over LCM, read on a thread of its own: an observer
    independent of the console and the daemons.  ``speeds`` holds (``clock.monotonic()``
    at receipt, :meth:`speed`) per message that has robots in it; ``clock`` is the
    simulation's (a stack on the simulated clock: ``Stack.clock()``), else the wall clock;
    subclasses keep more in :meth:`record`."""

    def __init__(self, url: str | None = None, clock=None):
        self.speeds: list[tuple[float, float]] = []
        #: (the message's own stamp ``utime`` in s, :meth:`speed`): the simulator's time of
        #: each state, whenever this thread got to read it
        self.stamped: list[tuple[float, float]] = []
        self.now = clock.monotonic if clock is not None else time.monotonic
        self.lc = lcm.LCM(url or os.environ["LCM_DEFAULT_URL"])
        self.lc.subscribe("SIM_GROUND_TRUTH", self._on)
        self.subscribe(self.lc)
        self.stop = False
        self.t = threading.Thread(target=self._run, daemon=True)
        self.t.start()

    def _on(self, ch, data):
        m = lcmtypes.sim_ground_truth_t.decode(data)
        if m.n:
            self.record(m)
            v = self.speed(m)
            self.speeds.append((self.now(), v))
            self.stamped.append((m.utime / 1e6, v))

    def record(self, m) -> None:
        pass

    def subscribe(self, lc) -> None:
        """More channels for a subclass to read on the same thread."""

    def speed(self, m) -> float:
        """The fastest robot's speed (m/s)."""
        return max(abs(v) for v in m.v_mps)

    def _run(self):
        while not self.stop:
            self.lc.handle_timeout(100)

    def max_speed(self, since: float, until: float | None = None) -> float:
        vals = [v for t, v in self.speeds if t >= since and (until is None or t <= until)]
        assert vals, "no ground truth in the window"
        return max(vals)

    def max_speed_stamped(self, since: float, until: float) -> float:
        """The fastest speed in the states the simulator stamped ``since`` .. ``until``
        (``utime`` in s), once it has published past ``until``."""
        wait_until(lambda: self.stamped and self.stamped[-1][0] > until, 120,
                   f"ground truth stamped past {until:.1f}")
        vals = [v for t, v in self.stamped if since <= t <= until]
        assert vals, "no ground truth in the window"
        return max(vals)

    def moving(self, window_s: float = 0.5, v_mps: float = 0.05) -> bool:
        """A robot faster than ``v_mps`` in the last ``window_s`` (of the truth's clock)."""
        since = self.now() - window_s
        return any(v > v_mps for t, v in self.speeds if t >= since)

    def close(self):
        self.stop = True
        self.t.join(2)


class CommandObserver:
    """Every robot command on the bus (``R<id>_MOTION_CMD``, ``R<id>_RMMT_CMD``), read on a
    thread of its own: what actually went out, whatever the console says."""

    def __init__(self, url: str | None = None):
        self.motion: list[tuple[float, str, int]] = []     # (time, channel, mode)
        self.scanner: list[tuple[float, str, int]] = []    # (time, channel, command)
        self.lc = lcm.LCM(url or os.environ["LCM_DEFAULT_URL"])
        self.lc.subscribe("^R[0-9]+_MOTION_CMD$", self._on_motion)
        self.lc.subscribe("^R[0-9]+_RMMT_CMD$", self._on_rmmt)
        self.stop = False
        self.t = threading.Thread(target=self._run, daemon=True)
        self.t.start()

    def _on_motion(self, ch, data):
        self.motion.append((time.monotonic(), ch, lcmtypes.motion_cmd_t.decode(data).mode))

    def _on_rmmt(self, ch, data):
        self.scanner.append((time.monotonic(), ch, lcmtypes.rmmt_cmd_t.decode(data).command))

    def _run(self):
        while not self.stop:
            self.lc.handle_timeout(100)

    def count(self) -> int:
        return len(self.motion) + len(self.scanner)

    def rmmt(self) -> int:
        return len(self.scanner)

    def close(self):
        self.stop = True
        self.t.join(2)


def publish_robots(ids, url: str | None = None) -> None:
    """One ``R<id>_STATE`` and ``R<id>_RMMT_STATUS`` (a cart, ready) per robot: the
    console then knows them."""
    lc = lcm.LCM(url or os.environ["LCM_DEFAULT_URL"])
    for rid in ids:
        m = lcmtypes.robot_state_t()
        m.robot_id = rid
        lc.publish(f"R{rid}_STATE", m.encode())
        s = lcmtypes.rmmt_status_t()
        s.robot_id, s.ready, s.state = rid, True, s.STATE_READY
        lc.publish(f"R{rid}_RMMT_STATUS", s.encode())


def start_console(d, port: int, extra=(), name: str = "console", key: bool = True):
    """``python -m host.console`` on 127.0.0.1:``port``, signing with a fresh key in ``d``
    (``key`` False: no key given)."""
    import secrets
    import subprocess
    import sys
    from pathlib import Path

    from mrobot_common import auth
    key_args = []
    if key:
        kf = Path(d) / "console.key"
        if not kf.exists():
            auth.write_keyring(kf, auth.Keyring(kf, {1: secrets.token_bytes(auth.KEY_BYTES)}, 1))
        key_args = ["--key-file", str(kf)]
    repo = str(Path(__file__).resolve().parents[2])
    env = dict(os.environ, PYTHONUNBUFFERED="1",
               PYTHONPATH=repo + os.pathsep + os.environ.get("PYTHONPATH", ""))
    if not key:
        env.pop(auth.ENV_KEY_FILE, None)
    return subprocess.Popen([sys.executable, "-m", "host.console", "--port", str(port),
                             *key_args, *extra], env=env, cwd=repo,
                            stdout=open(Path(d) / f"{name}.out", "a"),
                            stderr=open(Path(d) / f"{name}.log", "a"))


def stop_procs(procs) -> None:
    for p in procs:
        if p.poll() is None:
            p.terminate()
            try:
                p.wait(10)
            except Exception:
                p.kill()
                p.wait()


def write_token(path, token: str = TOKEN):
    """A ``--token-file`` holding ``token`` (mode 0600); returns the path."""
    from pathlib import Path
    p = Path(path)
    p.write_text(token + "\n")
    p.chmod(0o600)
    return p
