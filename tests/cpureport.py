"""``--cpu-top N``: the N tests that cost the most CPU, with the total.

Wall time (``--durations``) on a shared 2-core machine counts other processes' share too;
CPU time is what a test costs wherever it runs. Each test's cost is its process's user +
system time plus that of the child processes it reaped (daemons, simulators, tools),
measured from set-up to teardown. Under pytest-xdist the workers send their figures to
the controller on the test reports (``user_properties``), which prints the table and the
totals per directory.
"""
from __future__ import annotations

import resource
from collections import defaultdict

import pytest

KEY = "cpu_s"


def _cpu_now() -> float:
    total = 0.0
    for who in (resource.RUSAGE_SELF, resource.RUSAGE_CHILDREN):
        r = resource.getrusage(who)
        total += r.ru_utime + r.ru_stime
    return total


class CpuReport:
    def __init__(self, top: int):
        self.top = top
        self.start: dict[str, float] = {}
        self.cost: dict[str, float] = {}

    @pytest.hookimpl(tryfirst=True)
    def pytest_runtest_setup(self, item):
        self.start[item.nodeid] = _cpu_now()

    @pytest.hookimpl(hookwrapper=True)
    def pytest_runtest_makereport(self, item, call):
        outcome = yield
        report = outcome.get_result()
        if call.when == "teardown" and item.nodeid in self.start:
            report.user_properties.append((KEY, _cpu_now() - self.start.pop(item.nodeid)))

    def pytest_runtest_logreport(self, report):
        if report.when != "teardown":
            return
        for key, value in report.user_properties:
            if key == KEY:
                self.cost[report.nodeid] = float(value)

    def pytest_terminal_summary(self, terminalreporter):
        if not self.cost:
            return
        tr = terminalreporter
        total = sum(self.cost.values())
        tr.write_sep("=", f"{self.top} most CPU-costly tests (this process + reaped children)")
        for nodeid, cpu in sorted(self.cost.items(), key=lambda kv: -kv[1])[:self.top]:
            tr.write_line(f"{cpu:8.1f} s  {nodeid}")
        per_dir: dict[str, float] = defaultdict(float)
        for nodeid, cpu in self.cost.items():
            per_dir[nodeid.split("::")[0].rsplit("/", 1)[0]] += cpu
        tr.write_line("CPU per directory: " + ", ".join(
            f"{d} {c:.0f} s" for d, c in sorted(per_dir.items(), key=lambda kv: -kv[1])))
        tr.write_line(f"CPU in all: {total:.0f} s over {len(self.cost)} tests")


def add_option(parser):
    parser.addoption("--cpu-top", type=int, default=0, metavar="N",
                     help="print the N tests that cost the most CPU time (with children)")


def register(config):
    top = config.getoption("--cpu-top")
    if top > 0:
        config.pluginmanager.register(CpuReport(top), "mrobot-cpu-report")
