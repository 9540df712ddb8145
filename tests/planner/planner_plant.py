"""Kinematic test plant for the live planner: N differential-drive robots whose
onboard side integrates MODE_ACCEL commands into velocity set-points (like the
onboard daemon's VEL/RVEL), publishing robot_state_t over a real LCM bus."""
from __future__ import annotations

import math

import numpy as np

import lcmtypes
from mrobot_common import channels


class Plant:
    def __init__(self, bus, clock, ids, x, y, th, radius, lag_s=0.0, drop=None, rng=None):
        self.bus, self.clock = bus, clock
        self.ids = list(ids)
        self.x, self.y, self.th = (np.array(a, dtype=float) for a in (x, y, th))
        self.radius = np.asarray(radius, dtype=float)
        n = len(self.ids)
        self.v = np.zeros(n)
        self.om = np.zeros(n)
        self.vset = np.zeros(n)
        self.omset = np.zeros(n)
        self.cmd = [None] * n
        self.cmd_at = [None] * n
        self.lag_s = lag_s
        self.drop = drop            # probability of losing a state message
        self.rng = rng or np.random.default_rng(0)
        self.silent = set()         # robots that publish nothing
        self.every = [1] * len(self.ids)   # publish every k-th call (asynchrony)
        self.phase = [0] * len(self.ids)
        self.calls = 0
        self.seq = {}
        self.received = 0
        self.max_contacts = 0
        self.min_gap = math.inf
        self.history = []
        self.index = {rid: k for k, rid in enumerate(self.ids)}
        bus.subscribe(channels.get("MOTION_CMD").regex(), self._on_cmd)

    def _on_cmd(self, ch, msg):
        k = self.index.get(msg.robot_id)
        if k is None:
            return
        self.received += 1
        self.cmd[k] = msg
        self.cmd_at[k] = self.clock.monotonic()

    def step(self, dt):
        now = self.clock.monotonic()
        for k in range(len(self.ids)):
            m = self.cmd[k]
            fresh = m is not None and now - self.cmd_at[k] <= (m.valid_for_s or 0.5)
            if fresh and m.mode == lcmtypes.motion_cmd_t.MODE_ACCEL:
                vmax = m.max_v_mps or 0.4
                wmax = m.max_omega_radps or 0.5
                self.vset[k] = float(np.clip(self.vset[k] + m.accel_mps2 * dt, -vmax, vmax))
                self.omset[k] = float(np.clip(self.omset[k] + m.alpha_radps2 * dt, -wmax, wmax))
            else:  # stop / stale: brake to zero
                self.vset[k] = math.copysign(max(abs(self.vset[k]) - 0.3 * dt, 0.0), self.vset[k])
                self.omset[k] = math.copysign(max(abs(self.omset[k]) - 0.5 * dt, 0.0), self.omset[k])
        if self.lag_s > 0:
            g = min(1.0, dt / self.lag_s)
            self.v += g * (self.vset - self.v)
            self.om += g * (self.omset - self.om)
        else:
            self.v, self.om = self.vset.copy(), self.omset.copy()
        self.th = self.th + self.om * dt
        self.x = self.x + self.v * np.cos(self.th) * dt
        self.y = self.y + self.v * np.sin(self.th) * dt
        d = np.hypot(self.x[:, None] - self.x[None, :], self.y[:, None] - self.y[None, :])
        g = d - self.radius[:, None] - self.radius[None, :]
        np.fill_diagonal(g, np.inf)
        self.min_gap = min(self.min_gap, float(g.min()))
        self.max_contacts = max(self.max_contacts, int(np.count_nonzero(g < 0) // 2))

    def publish(self):
        self.calls += 1
        for k, rid in enumerate(self.ids):
            if rid in self.silent or (self.calls + self.phase[k]) % self.every[k]:
                continue
            ch = channels.channel("STATE", rid)
            s = self.seq.get(ch, -1) + 1
            self.seq[ch] = s
            if self.drop and self.rng.random() < self.drop:
                continue        # lost on the way (sequence number consumed)
            m = lcmtypes.robot_state_t()
            m.utime = self.clock.utime()
            m.seq = s
            m.robot_id = rid
            m.x_m, m.y_m, m.theta_rad = float(self.x[k]), float(self.y[k]), float(self.th[k])
            m.v_mps, m.omega_radps = float(self.v[k]), float(self.om[k])
            self.bus.publish(ch, m, stamp=False)

    def gabriel_mean(self):
        from host.planner.metrics import average_neighbour_distance
        return float(average_neighbour_distance(self.x[None], self.y[None], "gabriel", 1e9)[0])


def run_closed_loop(core, plant, bus, clock, seconds, plant_dt=0.1, period=0.2, record=None):
    """Advance simulated time: plant every plant_dt, planner every period."""
    steps = int(round(seconds / plant_dt))
    every = int(round(period / plant_dt))
    for k in range(steps):
        plant.publish()
        bus.drain(0.0)
        if k % every == 0:
            core.tick()
            bus.drain(0.0)
        plant.step(plant_dt)
        clock.advance(plant_dt)
        if record is not None and k % every == 0:
            record.append(plant.gabriel_mean())
