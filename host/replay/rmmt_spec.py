"""Process replay of the RMMT acquisition controller (``onboard.rmmt_daq``).

**Core.** The daemon's injectable core, :class:`onboard.rmmt_daq.daemon.RmmtDaemon`,
whole: acceptance, scanner, motion controller, pulse mimicker, dataset (a fresh SQLite
file per replay), status publisher, its ``ScpiBox`` driver and its CAN board driver.
Its own timers (control tick, status, links, board poll, the tasks' sleeps and
timeouts) run on a :class:`mrobot_common.daemon.Loop` on the replay clock, each at its
deadline (the harness tells :mod:`host.replay.procreplay` its next one).

**Inputs** from the log: ``R<id>_STATE`` (arcosd's pose), ``R<id>_RMMT_CMD`` (operator
commands, bytes unchanged) and ``SIM_GROUND_TRUTH``.

**Hardware links: the simulated box and board, driven from the log's ground truth.**
The daemon's links are not recorded on the bus, and a replay must run the same driver
code the daemon runs. So the replay opens them as the in-process rig does
(``sim/rmmt/rig.py``): the simulated interface box of :mod:`sim.rmmt` on a pty, reached
through pyserial by the daemon's own ``open_box_link``, and the simulated CAN I/O node on
a python-can virtual bus, reached through the daemon's own ``virtual:`` board URL. The
cart's 72 sensors follow the robot's true pose from the log's ``SIM_GROUND_TRUTH``
(so the temperatures are the run's), and the box's counts are what the daemon's pulses
produce on the simulated lines (so a changed mimicker shows at the box and in the
samples). Same seed, layout and start as the recorded run (:data:`RUN`). Recorded
replies were the alternative; they would replay the box's side of one run only, and a
changed daemon asking other questions at other times would get wrong answers.

Determinism: the clock never moves while bytes are in flight on the pty. After every
input record and timer the harness runs the loop until everything the daemon wrote has
been read by the box and everything the box wrote has been read by the daemon (it counts
the bytes at both ends; the kernel hands pty bytes over asynchronously, so it waits for
them on the descriptors). The CAN virtual bus is synchronous. So a query and its reply
happen at one instant of log time, as they do in a replay of the same code on any
machine; the outputs are the same bit for bit.

**Outputs compared**: ``R<id>_MOTION_CMD``, ``R<id>_TILE_SAMPLE``, ``R<id>_RMMT_STATUS``,
``R<id>_DAQ_STATUS``, ``R<id>_QUAD_CYCLES``, publish times included. Ignored:
``dataset_path`` (a temporary file per replay) and the motion command's signature
fields. Tolerances: 1e-9 absolute and relative, 1e-4 degC on temperatures (the box
prints them with 8 digits of mantissa and ``tile_sample_t`` carries them as float32, so
a last-digit difference in the thermal field between numpy builds may flip a digit; the
sensor noise is 0.1 degC). ``R<id>_RMMT_LINK`` (pty path, link
counters) and ``R<id>_DAQ_AUTH`` (verifier counters) are bookkeeping, not behaviour.

The input log is one scan of ``layouts/lab.layout`` on the in-process rig
(:func:`record_input`, ``make replay-refs``): START, a serpentine of 3 x 2 tiles with
two U-turns, a re-scan of the last tile, a right turn and a step back onto a tile
already scanned, STOP.
"""
from __future__ import annotations

import itertools
import logging
import math
import os
import select
import shutil
import tempfile
from dataclasses import dataclass, replace
from pathlib import Path

from mrobot_common import channels
from mrobot_common import layout as layout_mod
from mrobot_common.daemon import Loop
from host.replay.procreplay import Spec

log = logging.getLogger("host.replay.rmmt")

REPO = Path(__file__).resolve().parents[2]
DATA = REPO / "tests" / "data" / "replay"
INPUT_LOG = DATA / "rmmt_scan.lcmlog"

#: channels kept in the input log: the replay's inputs, and what the daemon published
#: that people look at (tile samples, status), for checks of the replay against the run
RECORDED = ("SIM_GROUND_TRUTH|R0_STATE|R0_FW_CONFIG|R0_RMMT_CMD|R0_TILE_SAMPLE|"
            "R0_RMMT_STATUS|R0_DAQ_STATUS")
PTY_WAIT_S = 10.0           # wall time the kernel gets to hand pty bytes over (a busy machine)


@dataclass(frozen=True)
class Run:
    """The recorded run: what the rig and the replay's simulated links share."""
    layout: str = "lab.layout"
    robot_id: int = 0
    offset_m: float = -0.75
    seed: int = 0
    lanes: int = 2
    length: int = 3
    scan_name: str = "replay"

    def layout_obj(self):
        return layout_mod.load(REPO / "layouts" / self.layout)

    def commands(self):
        import lcmtypes
        from sim.rmmt.script import serpentine
        C = lcmtypes.rmmt_cmd_t
        lay = self.layout_obj()
        cmds, _ = serpentine(lay, lay.start, self.length, self.lanes, first_turn="left")
        # a repeat (the same tile again), then a revisit (back onto a tile scanned before)
        return cmds + [(C.CMD_ACQUIRE, {}), (C.CMD_TURN_RIGHT, {}), (C.CMD_BACKWARD, {})]


RUN = Run()


def record_input(path=INPUT_LOG, workdir=None, run: Run = RUN) -> dict:
    """Record the input log: the scan of :data:`RUN` on the in-process rig (the real
    arcosd, firmware simulator, acquisition daemon, simulated box and board)."""
    from sim.rmmt.riglog import record_scan
    tmp = tempfile.mkdtemp(prefix="rmmt-rec-") if workdir is None else workdir
    try:
        return record_scan(tmp, path, run.commands(), channels=RECORDED, scan_name=run.scan_name,
                           layout=run.layout, offset_m=run.offset_m, seed=run.seed,
                           robot_id=run.robot_id)
    finally:
        if workdir is None:
            shutil.rmtree(tmp, ignore_errors=True)


# ---------------------------------------------------------------------- byte counting
@dataclass
class _Tally:
    daq_tx: int = 0
    box_rx: int = 0
    box_tx: int = 0
    daq_rx: int = 0

    def in_flight(self) -> bool:
        return self.daq_tx != self.box_rx or self.box_tx != self.daq_rx


class _CountingPort:
    """Wraps a byte port (the daemon's pyserial port or the box's pty master) and
    counts what passes; everything else goes to the port."""

    def __init__(self, port, tally: _Tally, side: str):
        self._port, self._tally, self._side = port, tally, side

    def read(self, *a):
        data = self._port.read(*a)
        if self._side == "daq":
            self._tally.daq_rx += len(data)
        else:
            self._tally.box_rx += len(data)
        return data

    def write(self, data):
        r = self._port.write(data)
        if self._side == "daq":                 # pyserial: bytes written
            self._tally.daq_tx += len(data) if r is None else r
        else:                                   # sim.rmmt's PtyPort: bytes dropped
            self._tally.box_tx += len(data) - r
        return r

    def __getattr__(self, name):
        return getattr(self._port, name)


_channel_ids = itertools.count()


class RmmtHarness:
    """The daemon and the simulated box and board on one loop and the replay clock."""

    def __init__(self, bus, clock, run: Run, scan, limits, workdir=None):
        from onboard.drivers.mmt_box import open_box_link
        from onboard.rmmt_daq.daemon import RmmtDaemon, Settings
        from sim.rmmt.world import SimRmmt
        self.clock = clock
        self.loop = Loop(clock)
        self._tmp = None if workdir else tempfile.mkdtemp(prefix="rmmt-replay-")
        self.workdir = Path(workdir or self._tmp)
        lay = run.layout_obj()
        chan = f"rmmt-replay-{os.getpid()}-{next(_channel_ids)}"
        self.world = SimRmmt(lay, clock, offset_m=run.offset_m, seed=run.seed, start=lay.start,
                             slcan=False, virtual_channel=chan)   # the log's only robot
        self.tally = _Tally()
        self.world.box_port.port = _CountingPort(self.world.box_port.port, self.tally, "box")
        self.world.attach(self.loop, bus)
        self.dataset_path = str(self.workdir / "scan.sqlite")
        settings = Settings(robot_id=run.robot_id, box_url=self.world.box_port.path,
                            dio_url=f"virtual:{chan}?fd=1", dataset=self.dataset_path, layout=lay,
                            start_tile=lay.start, offset_m=run.offset_m)

        def open_box(url):
            link = open_box_link(url, settings.box_baud)
            link.port = _CountingPort(link.port, self.tally, "daq")
            return link
        self.daq = RmmtDaemon(bus, settings, scan, limits, clock, loop=self.loop, box_opener=open_box)
        self.daq.start()
        self.settle()

    # -- what procreplay drives -------------------------------------------------
    def next_due_us(self) -> int | None:
        """Log time of the loop's next timer (whole microseconds, never before it)."""
        d = min((e[0] for e in self.loop._timers if e[4]), default=None)
        if d is None:
            return None
        k = max(0, math.ceil(d * 1e6))
        while k / 1e6 < d:
            k += 1
        return self.clock.t0_us + k

    def run_due(self):
        self.settle()

    def after_input(self):
        self.daq.runner.kick()              # what the daemon's LCM reader does after a drain
        self.settle()

    def settle(self):
        """Run the loop at this instant until no byte is in flight on the box's pty."""
        fds = None
        while True:
            self.loop.run_once(0.0)
            if not self.tally.in_flight():
                return
            link = self.daq.box_link
            fds = [self.world.box_port.fileno()] + ([link.fileno()] if link is not None else [])
            if not select.select(fds, [], [], PTY_WAIT_S)[0]:
                # bytes lost on a closed or full line: nothing more will come
                log.warning("box line: %s never arrived; counting them lost", self.tally)
                t = self.tally
                t.box_rx, t.daq_rx = t.daq_tx, t.box_tx
                return

    def close(self):
        try:
            self.daq.shutdown()
        finally:
            self.world.close()
            self.loop.close()
            if self._tmp:
                shutil.rmtree(self._tmp, ignore_errors=True)


def rmmt_daq(scan_overrides: dict | None = None, limit_overrides: dict | None = None,
             run: Run = RUN, workdir=None, harnesses: list | None = None) -> Spec:
    """``scan_overrides`` / ``limit_overrides``: ScanSettings / MotionLimits fields to
    change (the settle time...), for the tests that prove the replay notices;
    ``workdir`` keeps the replay's dataset there; ``harnesses`` (a list) receives the
    harness built, to look at its dataset."""
    from onboard.rmmt_daq.motion import MotionLimits
    from onboard.rmmt_daq.scanner import ScanSettings
    scan = replace(ScanSettings(), **(scan_overrides or {}))
    limits = replace(MotionLimits(), **(limit_overrides or {}))

    def build(bus, clock):
        h = RmmtHarness(bus, clock, run, scan, limits, workdir=workdir)
        if harnesses is not None:
            harnesses.append(h)
        return h
    key = lambda k: channels.get(k).regex().strip("^$")   # noqa: E731
    outs = [key(k) for k in ("MOTION_CMD", "TILE_SAMPLE", "RMMT_STATUS", "DAQ_STATUS", "QUAD_CYCLES")]
    ins = ["SIM_GROUND_TRUTH"] + [key(k) for k in ("STATE", "RMMT_CMD")]
    return Spec("rmmt_daq", inputs="|".join(ins), outputs="|".join(outs), build=build,
                ignore={"RMMT_STATUS": ("dataset_path",), "DAQ_STATUS": ("dataset_path",),
                        "MOTION_CMD": ("auth_mac", "auth_counter", "auth_key_id")},
                tolerance={"*": 1e-9, "temperature_c_*": 1e-4, "last_sample_m*_c": 1e-4},
                rel_tol=1e-9, input_log=INPUT_LOG)
