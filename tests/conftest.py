"""Suite-wide fixtures.

`make test` runs pytest inside ``sim.isolate`` (a private network namespace), so
LCM_DEFAULT_URL points at a udpm group that cannot leave the machine. Run bare
(``pytest`` without the harness), the suite falls back to the ttl=0 simulation URL
so multicast still stays on this host.
"""
from __future__ import annotations

import os
import re
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

import bytecache  # noqa: E402
import cpureport  # noqa: E402
from mrobot_common.isolation import worker_url  # noqa: E402
from mrobot_common.lcmbus import SIM_FALLBACK_URL  # noqa: E402

if not os.environ.get("MROBOT_ISOLATION"):
    os.environ["LCM_DEFAULT_URL"] = SIM_FALLBACK_URL
    os.environ["MROBOT_ISOLATION"] = "ttl0"


# pytest-xdist runs tests side by side in one namespace: each worker its own udpm port
os.environ["LCM_DEFAULT_URL"] = worker_url(os.environ["LCM_DEFAULT_URL"],
                                           os.environ.get("PYTEST_XDIST_WORKER", ""))


def pytest_addoption(parser):
    parser.addoption("--hardware-port", default=None, metavar="URL",
                     help="run the hardware tier (tests/hardware) against a real robot "
                          "controller on this serial device or pyserial URL")
    cpureport.add_option(parser)


# What marks a test ``multiprocess``: a fixture that only a test starting other processes
# asks for (a child's environment, the namespace's udpm bus), or a module whose source
# starts processes (a subprocess, a browser, the multi-process rigs).
PROCESS_FIXTURES = {"py_env", "udpm_url"}
_SPAWNS = re.compile(r"\b(subprocess|multiprocessing|playwright|console_browser|team_rig|"
                     r"os\.fork|LCM_DEFAULT_URL)\b")
_module_spawns: dict = {}


def _module_starts_processes(path) -> bool:
    if path not in _module_spawns:
        try:
            _module_spawns[path] = bool(_SPAWNS.search(Path(path).read_text(encoding="utf-8")))
        except OSError:
            _module_spawns[path] = False
    return _module_spawns[path]


# In-process tests that run minutes of simulated scan or deployment (the slowest of a
# `--durations` run): `make test` runs them, `make test-fast` leaves them out.
SLOW_TESTS = {
    "test_rmmt_autoscan.py::test_the_lab_scanned_autonomously_around_two_obstacles",
    "test_rmmt_scan.py::test_serpentine_every_tile_once_and_the_box_agrees_with_every_sample",
    "test_rmmt_scan.py::test_a_reading_before_the_settle_time_is_flagged_and_measurably_off",
    "test_rmmt_scan.py::test_nudges_pause_resume_and_stop",
    "test_plan_live.py::test_ch433_team_converges_to_13m_without_collisions",
    "test_plan_live.py::test_message_loss_is_counted_and_tolerated",
    "test_plan_live.py::test_asynchronous_state_rates",
    "test_calib_procedure.py::test_thesis_case_from_scripted_operator_answers",
    "test_calib_procedure.py::test_seeded_robots_from_ground_truth",
    "test_rmmt_report.py::test_maps_png_and_csv_with_missing_tiles",
    "test_rmmt_obstacles.py::test_a_blocked_tile_stops_the_move_the_cart_goes_back_and_the_queue_is_dropped",
    "test_rmmt_obstacles.py::test_a_turn_that_swings_the_cart_into_an_obstacle_is_undone",
    "test_replay_process.py::test_replay_matches_reference",
    "test_loc_error_analysis.py::test_tables_and_plots",
    "test_cam_fusion.py::test_fused_error_bounded_while_odometry_drifts",
    "test_rmmt_correct.py::test_a_corrected_layout_is_written_when_the_room_differs_from_its_file",
    "test_loc_team.py::test_robot_that_never_sees_a_board_is_localised_through_the_others",
    "test_loc_team.py::test_sighting_covariance_matches_its_errors",
    "test_rmmt_coverage_front.py::test_the_lab_has_no_path_in_the_goal_box_and_its_plan_drives_least",
}


# The modules that take longest (wall time in `make test`, longest first): they run first,
# each on its own worker (`make test` hands out whole modules, in collection order:
# `--dist loadfile --no-loadscope-reorder`), then the other modules that start processes,
# then the in-process ones. Longest first keeps the end of the run to short modules, and
# a module's fixtures are set up once.
LONG_MODULES = ("test_multi_fleet.py", "test_rmmt_demo.py", "test_multi_fleet_demo.py",
                "test_rmmt_processes.py", "test_scanner_browser.py",
                "test_safe_faults.py", "test_safe_rogue.py", "test_demo_deployment.py",
                "test_calib_cli_e2e.py", "test_rmmt_autoscan.py", "test_rmmt_correct.py",
                "test_console_browser.py", "test_console_access_browser.py",
                "test_safe_identity_procs.py", "test_scanner_carts_stack_browser.py",
                "test_rmmt_coverage_front.py")


def _run_rank(item) -> int:
    if item.path.name in LONG_MODULES:
        return LONG_MODULES.index(item.path.name)
    return len(LONG_MODULES) + (0 if item.get_closest_marker("multiprocess") else 1)


def _is_slow(item) -> bool:
    return f"{item.path.name}::{item.originalname}" in SLOW_TESTS


def _starts_processes(item) -> bool:
    if PROCESS_FIXTURES & set(getattr(item, "fixturenames", ())):
        return True
    return (item.get_closest_marker("multiprocess") is not None
            or _module_starts_processes(item.path))


def pytest_configure(config):
    bytecache.compile_project(config)
    cpureport.register(config)
    config.addinivalue_line(
        "markers", "multiprocess: starts other processes (daemons, simulators, a browser); "
                   "`make test-fast` leaves these out")
    config.addinivalue_line(
        "markers", "slow: an in-process test of minutes of simulated time; `make test-fast` "
                   "leaves these out")


def pytest_collection_modifyitems(config, items):
    """Tests that start processes get the ``multiprocess`` marker, the slowest in-process
    ones ``slow`` (``make test-fast`` runs ``-m 'not multiprocess and not slow'``); the
    longest modules are put first (:data:`LONG_MODULES`; a stable sort keeps each module's
    tests together and in order). Hardware tests are deselected (not skipped) unless
    --hardware-port is given."""
    for item in items:
        if _starts_processes(item) and item.get_closest_marker("multiprocess") is None:
            item.add_marker(pytest.mark.multiprocess)
        if _is_slow(item):
            item.add_marker(pytest.mark.slow)
    items.sort(key=_run_rank)
    if config.getoption("--hardware-port"):
        return
    keep, drop = [], []
    for item in items:
        (drop if item.get_closest_marker("hardware") else keep).append(item)
    if drop:
        config.hook.pytest_deselected(items=drop)
        items[:] = keep


@pytest.fixture
def hardware_port(request) -> str:
    return request.config.getoption("--hardware-port")


@pytest.fixture
def udpm_url() -> str:
    """LCM URL for multi-process tests (isolated namespace, or ttl=0 fallback)."""
    url = os.environ["LCM_DEFAULT_URL"]
    assert url.startswith("udpm://239.") and ("ttl=0" in url), url
    return url


@pytest.fixture
def memq_lcm():
    import lcm
    return lcm.LCM("memq://")


@pytest.fixture
def repo_root() -> Path:
    return REPO


@pytest.fixture
def py_env() -> dict:
    """Environment for child Python processes that import the project."""
    return _py_env()


def _py_env() -> dict:
    env = dict(os.environ)
    env["PYTHONPATH"] = str(REPO) + os.pathsep + env.get("PYTHONPATH", "")
    env.setdefault("PYTHONUNBUFFERED", "1")
    return env


class SimClockMaster:
    """A ``python -m sim.clock`` child for a test, and the environment that makes the
    test's child processes follow it (``env``: ``MROBOT_TIME_SOURCE=bus``)."""

    def __init__(self, env: dict, args, log_path: Path):
        import json
        import subprocess
        from mrobot_common.simtime import bus_env
        from mrobot_common.subproc import die_with_parent
        self.env = bus_env(env)
        self.log = open(log_path, "a")
        self.proc = subprocess.Popen([sys.executable, "-m", "sim.clock", *map(str, args)],
                                     env=self.env, cwd=REPO, stdout=subprocess.PIPE,
                                     stderr=self.log, text=True, preexec_fn=die_with_parent)
        self.info = json.loads(self.proc.stdout.readline() or "null")
        assert self.proc.stdout.readline().strip() == "ready", f"sim.clock did not start; {log_path}"
        self._clock = None
        self.summary = None

    @property
    def clock(self):
        """A :class:`BusClock` in the test process (follows time, never holds it)."""
        if self._clock is None:
            from mrobot_common.busclock import BusClock
            self._clock = BusClock(self.env["LCM_DEFAULT_URL"], "test")
        return self._clock

    def stop(self) -> dict:
        import json
        import signal
        if self.summary is None and self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
            out, _ = self.proc.communicate(timeout=10)
            self.summary = json.loads(out.strip().splitlines()[-1])
        if self._clock is not None:
            self._clock.close()
        self.log.close()
        return self.summary


def _clock_masters(env: dict, log_dir: Path):
    """Start clock masters on ``env``'s bus, ``start(*args, lcm_url=None)``; stop them all
    with the generator's end."""
    started = []

    def start(*args, lcm_url: str | None = None) -> SimClockMaster:
        e = env if lcm_url is None else dict(env, LCM_DEFAULT_URL=lcm_url)
        m = SimClockMaster(e, args, log_dir / f"sim_clock{len(started)}.log")
        started.append(m)
        return m

    yield start
    for m in started:
        try:
            m.stop()
        except Exception:
            m.proc.kill()


@pytest.fixture
def sim_clock(py_env, udpm_url, tmp_path):
    """Factory: ``sim_clock("--scale", 20)`` starts a clock master; stopped at teardown."""
    yield from _clock_masters(py_env, tmp_path)


@pytest.fixture(scope="module")
def module_sim_clock(tmp_path_factory):
    """:func:`sim_clock` for module-scoped stacks; ``lcm_url=`` a bus of the module's own
    (the clock's ports are beside it)."""
    yield from _clock_masters(_py_env(), tmp_path_factory.mktemp("sim_clock"))
