"""One simulated robot, the real arcosd core and a tool's ArcosClient in one process on
one fake clock: the simulator's firmware on a real pty, arcosd reading it through
pyserial, LCM on memq://. Each pump advances simulated time by one physics step, so
a 25 s motion program takes well under a second of CPU and timing is exact.
"""
from __future__ import annotations

import lcm

from mrobot_common.daemon import FakeClock
from mrobot_common.lcmbus import Bus
from onboard.arcos_client import ArcosClient
from onboard.arcosd import ArcosDaemon, Settings
from sim.arcos import Simulator, build_config


class SimRig:
    def __init__(self, robot: dict | None = None, robot_id: int = 0, calib_dir=None,
                 seed: int = 0, truth_errors: bool = True, standing_command: bool = True,
                 sip_cycle_s: float = 0.1, clock=None, lc=None):
        self.clock = clock or FakeClock()
        self.lc = lc or lcm.LCM("memq://")
        entry = {"start": [0.0, 0.0, 0.0], "startup_delay_s": 0.0}
        entry.update(robot or {})
        self.cfg = build_config(n_robots=1, world={"robot": [entry]}, seed=seed,
                                truth_errors=truth_errors, tcp_base=None, pty=True,
                                sip_cycle_s=sip_cycle_s)
        self.robot_id = robot_id
        self.calib_dir = calib_dir
        self.standing_command = standing_command
        self.hooks = []
        self.sim = None
        self.daemon = None
        self.start_sim()
        self.start_daemon()
        self.client = ArcosClient(Bus(self.lc, self.clock.monotonic, self.clock.utime), robot_id,
                                  self.clock, pump=self.pump)

    # -- parts -----------------------------------------------------------------
    def start_sim(self):
        self.sim = Simulator(self.cfg, clock=self.clock, lcm=self.lc)
        self.endpoints = self.sim.start()
        if self.daemon is not None:
            self.daemon.url = self.endpoints[0]["pty"]

    def stop_sim(self):
        self.sim.close()

    def start_daemon(self):
        settings = Settings(calib_dir=None if self.calib_dir is None else str(self.calib_dir),
                            standing_command=self.standing_command, reconnect_delay_s=0.2,
                            sync_timeout_s=0.5, max_sync_attempts=1000)
        self.daemon = ArcosDaemon(Bus(self.lc, self.clock.monotonic, self.clock.utime),
                                  self.robot_id, self.endpoints[0]["pty"], clock=self.clock,
                                  settings=settings)
        self.daemon.start()

    def stop_daemon(self):
        self.daemon.shutdown()
        self.daemon.loop.close()
        for _ in range(5):            # let the simulator see ENABLE 0 / CLOSE
            self.clock.advance(self.sim.dt)
            self.sim.tick()
            self.sim.poll(0)

    # -- time -------------------------------------------------------------------
    def pump(self, timeout: float = 0.0):
        self.clock.advance(self.sim.dt)
        self.sim.tick()
        self.sim.poll(0)
        self.daemon.loop.run_once(0)
        for h in self.hooks:
            h()

    def run_for(self, seconds: float):
        end = self.clock.monotonic() + seconds
        while self.clock.monotonic() < end:
            self.pump()

    def run_until(self, cond, seconds: float) -> bool:
        end = self.clock.monotonic() + seconds
        while self.clock.monotonic() < end:
            self.pump()
            if cond():
                return True
        return False

    def up(self, seconds: float = 5.0) -> bool:
        c = self.client
        return self.run_until(lambda: c.state is not None and c.config is not None
                              and self.daemon.link is not None and self.daemon.link.up, seconds)

    @property
    def fleet(self):
        return self.sim.fleet

    def close(self):
        try:
            self.daemon.shutdown()
            self.daemon.loop.close()
        finally:
            self.sim.close()
