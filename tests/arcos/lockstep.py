"""arcosd and a firmware peer on one FakeClock, connected by a real pty or TCP socket.

Each :meth:`Lockstep.step` advances the shared clock by ``dt``, lets the peer
answer and emit what falls due, and runs the daemon's loop on what arrived, so
timing is exact simulated time and a test of minutes of protocol takes
milliseconds of wall time.
"""
from __future__ import annotations

import lcm

import lcmtypes
from mrobot_common.daemon import FakeClock, Loop
from mrobot_common.lcmbus import Bus
from onboard.arcosd import ArcosDaemon, Settings

MC = lcmtypes.motion_cmd_t


class Lockstep:
    def __init__(self, url, pump, clock: FakeClock, robot_id=1, dt=0.01, **settings):
        self.clock, self.dt, self.pump, self.robot_id = clock, dt, pump, robot_id
        self.lc = lcm.LCM("memq://")
        self.bus = Bus(self.lc, clock.monotonic, clock.utime)
        self.d = ArcosDaemon(self.bus, robot_id, url, clock=clock, loop=Loop(clock),
                             settings=Settings(**settings))
        self.states, self.configs = [], []
        self.bus.subscribe(f"R{robot_id}_STATE", lambda c, m: self.states.append(m),
                           lcmtypes.robot_state_t)
        self.bus.subscribe(f"R{robot_id}_FW_CONFIG", lambda c, m: self.configs.append(m),
                           lcmtypes.firmware_config_t)
        self.seq = 0
        self.d.start()

    def step(self):
        self.clock.advance(self.dt)
        self.pump()
        for _ in range(3):                     # bytes the peer just wrote, and replies
            self.d.loop.run_once(0)
            self.pump()

    def run(self, seconds):
        for _ in range(int(round(seconds / self.dt))):
            self.step()

    def run_until(self, cond, seconds):
        for _ in range(int(round(seconds / self.dt))):
            self.step()
            if cond():
                return True
        return False

    def command(self, mode=MC.MODE_VELOCITY, **fields):
        m = MC()
        self.seq += 1
        m.seq, m.utime, m.robot_id, m.mode = self.seq, self.clock.utime(), self.robot_id, mode
        for k, v in fields.items():
            setattr(m, k, v)
        self.lc.publish(f"R{self.robot_id}_MOTION_CMD", m.encode())

    def drive(self, seconds, period=0.1, **fields):
        t = 0.0
        while t < seconds - 1e-9:
            self.command(**fields)
            self.run(period)
            t += period

    def close(self):
        self.d.shutdown()
        self.d.loop.close()
