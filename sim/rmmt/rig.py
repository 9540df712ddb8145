"""In-process rig: the real daemons and simulators on one select loop and one clock
(tests and ``bench/bench_rmmt.py``).

sim.arcos (a PatrolBot) <-pty-> onboard.arcosd <-memq LCM-> onboard.rmmt_daq
<-pty (SCPI)-> simulated interface box, <-CAN (virtual bus or SLCAN on a pty)->
simulated I/O node; the box's sensors follow the robot's ground truth. With a
FakeClock the rig steps simulated time from timer to timer (tests wait on simulated
time, not wall time) as fast as the processor allows, whatever the load.
"""
from __future__ import annotations

import math
import uuid
from pathlib import Path

import lcm

import lcmtypes
from mrobot_common import auth, channels
from mrobot_common import layout as L
from mrobot_common.daemon import FakeClock, Loop
from mrobot_common.lcmbus import Bus
from onboard.arcosd import ArcosDaemon
from onboard.arcosd import Settings as ArcosSettings
from mrobot_common import rmmt_commands as cm
from onboard.rmmt_daq.daemon import RmmtDaemon, Settings
from onboard.rmmt_daq.motion import MotionLimits
from onboard.rmmt_daq.scanner import ScanSettings
from sim.arcos import Simulator, build_config
from sim.rmmt.obstacles import CART_CONTACT_M, tile_boxes
from sim.rmmt.world import SimRmmt

C = lcmtypes.rmmt_cmd_t
S = lcmtypes.rmmt_status_t
REPO_LAYOUTS = Path(__file__).resolve().parents[2] / "layouts"


def robot_start(layout, tile, heading_deg, offset_m):
    cx, cy = layout.tile_center(*tile)
    th = math.radians(heading_deg)
    return (cx - offset_m * math.cos(th), cy - offset_m * math.sin(th), heading_deg)


class Rig:
    def __init__(self, workdir, layout="lab.layout", start=None, offset_m=-0.75, via="virtual",
                 scan: ScanSettings | None = None, seed=0, sim_kw=None, truth_errors=False,
                 dataset=None, key_file=None, robot_id=0, settings_kw=None, blocked=(),
                 dio_query="fd=1", limits: MotionLimits | None = None):
        self.clock = FakeClock()
        self.loop = Loop(self.clock)
        self.lc = lcm.LCM("memq://")
        self.layout = L.load(REPO_LAYOUTS / layout) if isinstance(layout, str) else layout
        start = start or self.layout.start
        self.start = start
        self.robot_id = robot_id
        rs = robot_start(self.layout, start[:2], start[2], offset_m)
        self.blocked = [tuple(t) for t in blocked]
        cfg = build_config(n_robots=1, models=["patrolbot"], starts=[rs], tcp_base=None,
                           truth_errors=truth_errors, seed=seed, physics_hz=50.0,
                           defaults={"startup_delay_s": (0.0, 0.0)}, lcm_url=None,
                           cart=(offset_m, CART_CONTACT_M),
                           cart_obstacles=tile_boxes(self.layout, self.blocked))
        self.sim = Simulator(cfg, clock=self.clock, lcm=self.lc)
        eps = self.sim.start()
        self.sim.attach(self.loop)
        self.arcos = ArcosDaemon(self._bus(), robot_id, eps[0]["pty"], clock=self.clock,
                                 settings=ArcosSettings(), loop=self.loop)
        self.arcos.start()
        chan = f"rmmt-{uuid.uuid4().hex[:8]}"
        self.world = SimRmmt(self.layout, self.clock, offset_m=offset_m, seed=seed, start=start,
                             slcan=(via == "slcan"), virtual_channel=chan if via == "virtual" else None,
                             **(sim_kw or {}))
        self.world.attach(self.loop, self._bus())
        dio = (f"virtual:{chan}" if via == "virtual" else f"slcan:{self.world.adapter.path}") + f"?{dio_query}"
        self.dataset_path = str(dataset or (Path(workdir) / "scan.sqlite"))
        self.settings = Settings(robot_id=robot_id, box_url=self.world.box_port.path, dio_url=dio,
                                 dataset=self.dataset_path, layout=self.layout, start_tile=start,
                                 offset_m=offset_m, **(settings_kw or {}))
        self.scan_settings = scan or ScanSettings()
        self.limits = limits or MotionLimits()
        # with a key file the daemon verifies operator commands and the rig signs them;
        # without one both run unsigned (the daemon's default, insecure verifier)
        keys = auth.KeySource(key_file, self.clock.monotonic) if key_file else None
        self.key_source = keys
        self.signer = auth.Signer("test", keys, wall=self.clock.time, mono=self.clock.monotonic)
        self.daq = None
        self.boot()
        self.op_bus = self._bus()
        self.status = None
        self.samples = []
        self.op_bus.subscribe(channels.channel("RMMT_STATUS", robot_id), self._on_status, S)
        self.op_bus.subscribe(channels.channel("TILE_SAMPLE", robot_id), self._on_sample,
                              lcmtypes.tile_sample_t)
        self.seq = 1000

    def _bus(self):
        return Bus(self.lc, self.clock.monotonic, self.clock.utime)

    def boot(self):
        """Start (or restart) the acquisition daemon, on a loop of its own."""
        self.daq_loop = Loop(self.clock)
        verifier = None
        if self.key_source is not None:        # a fresh verifier per boot, as a restarted process
            verifier = auth.Verifier(self.key_source, clock=self.clock.monotonic, window_s=2.0,
                                     name="rmmt_daq")
        self.daq = RmmtDaemon(self._bus(), self.settings, self.scan_settings, self.limits,
                              self.clock, loop=self.daq_loop, verifier=verifier)
        self.daq.start()

    def crash(self):
        """The daemon disappears at once, as under kill -9: its loop never runs again, its
        descriptors close, nothing is flushed or stopped."""
        d = self.daq
        for s in list(d.bus._subs):
            try:
                self.lc.unsubscribe(s)
            except Exception:
                pass
        if d.box_link is not None:
            d.box_link.port.close()
        if d.board is not None:
            d.board.bus.shutdown()
        d.dataset.db.close()
        self.daq_loop = None
        self.daq = None

    def _on_status(self, ch, m):
        self.status = m

    def _on_sample(self, ch, m):
        self.samples.append(m)

    # -- running ------------------------------------------------------------
    def step(self, dt_max=0.005):
        loops = [self.loop] + ([self.daq_loop] if self.daq_loop is not None else [])
        for lp in loops:
            lp.run_once(0.0)
        now = self.clock.monotonic()
        nxt = min((lp._timers[0][0] for lp in loops if lp._timers), default=now + dt_max)
        self.clock.advance(max(0.0, min(nxt - now, dt_max)) or 1e-4)

    def run(self, seconds):
        end = self.clock.monotonic() + seconds
        while self.clock.monotonic() < end:
            self.step()

    def run_until(self, pred, timeout, what="condition"):
        end = self.clock.monotonic() + timeout
        while not pred():
            if self.clock.monotonic() > end:
                raise AssertionError(f"{what} not reached in {timeout} simulated s; status: "
                                     f"{status_text(self.status)}")
            self.step()

    def wait_ready(self, timeout=30.0):
        self.run_until(lambda: self.daq.ready and self.status is not None, timeout, "daemon ready")

    # -- operator ---------------------------------------------------------------
    def send(self, command, **fields):
        self.seq += 1
        m = cm.make(command, self.robot_id, self.seq, sender="test", utime=self.clock.utime(), **fields)
        self.signer.sign(m)
        self.op_bus.publish(channels.channel("RMMT_CMD", self.robot_id), m, stamp=False)
        return self.seq

    def do(self, command, timeout=60.0, **fields):
        """Send a command and wait until the daemon reports it done."""
        seq = self.send(command, **fields)
        self.run_until(lambda: self.status is not None and self.status.last_done_seq >= seq
                       and self.status.current_cmd_seq != seq, timeout,
                       f"{cm.name(command)} seq {seq} done")
        return seq

    def close(self):
        if self.daq is not None:
            self.daq.shutdown()
            self.daq_loop.close()
        self.world.close()
        self.sim.close()


def status_text(m) -> str:
    if m is None:
        return "(no status)"
    return (f"state {m.state} mode {m.mode} tile ({m.tile_x},{m.tile_y}) h {m.heading_deg} "
            f"last_done {m.last_done_seq} cur {m.current_cmd_seq} queue {m.queue_depth} "
            f"rejected {m.cmds_rejected} ({m.last_reject_reason}) err {m.last_error!r} "
            f"box {m.box_state} dio {m.dio_state}")
