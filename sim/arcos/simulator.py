"""In-process simulator: N ARCOS controllers, one world, one select loop.

Usage from tests or other tools::

    sim = Simulator(build_config(n_robots=2, tcp_base=0))
    endpoints = sim.start()            # ptys and TCP ports are open now
    sim.start_thread()                 # real time in a background thread ...
    sim.stop()
    # ... or drive it synchronously with an injected clock:
    sim = Simulator(cfg, clock=FakeClock()); sim.start(); sim.advance(2.5)

Simulated time is the fleet's clock (``sim.t``): it advances in fixed physics
steps to follow ``clock.monotonic()``; with the default clock it equals wall
time since :meth:`start`.
"""
from __future__ import annotations

import logging
import math
import os
import select
import threading

import numpy as np

from mrobot_common.daemon import Clock, Loop
from sim.arcos import sipgen
from sim.arcos.faults import LinkFaults
from sim.arcos.firmware import Firmware
from sim.arcos.physics import Fleet
from sim.arcos.server import READ_SIZE, STALE_LIMIT, RobotLink, TcpPort
from sim.arcos.world import World, sonar_rays
from sim.ptyport import PtyPort

log = logging.getLogger(__name__)

MAX_CATCHUP_STEPS = 50      # after a longer stall simulated time skips ahead


class Simulator:
    def __init__(self, config, clock: Clock | None = None, lcm=None):
        self.cfg = config
        self.clock = clock or Clock()
        self.rng = np.random.default_rng(config.seed)
        self.world = World(config.walls, getattr(config, "cart_obstacles", None))
        self.fleet = Fleet(config.robots, rng=np.random.default_rng(config.seed + 1))
        self.fleet.world = self.world
        cart = getattr(config, "cart", None)
        if cart is not None:
            self.fleet.tow_offset[:] = float(cart[0])
            self.fleet.tow_radius[:] = float(cart[1])
        self.dt = 1.0 / float(config.physics_hz)
        self.firmwares = []
        for i, spec in enumerate(config.robots):
            lo, hi = spec.startup_delay_s
            draw = (lambda lo=lo, hi=hi: float(self.rng.uniform(lo, hi)) if hi > lo else lo)
            self.firmwares.append(Firmware(
                i, spec, self.fleet, emit=self._emitter(i), sip_cycle_s=config.sip_cycle_s,
                watchdog_s=config.watchdog_s, draw_delay=draw,
                watchdog_resume=config.watchdog_resume))
        self.links: list[RobotLink] = []
        self.endpoints: list[dict] = []
        self._fd_handlers: dict[int, callable] = {}
        self._t0 = None
        self._next_gt = 0.0
        self._next_stale = 1.0
        self.lcm = lcm
        self.bus = None
        self.gt_published = 0
        self.loop: Loop | None = None
        self._thread = None
        self._lock = threading.RLock()

    # ------------------------------------------------------------------
    @property
    def t(self) -> float:
        return self.fleet.t

    @property
    def n(self) -> int:
        return self.fleet.n

    def _emitter(self, i):
        def emit(packet: bytes):
            if i < len(self.links):
                self.links[i].send(packet, self.fleet.t)
        return emit

    def start(self) -> list[dict]:
        """Open every robot's pty and TCP port; returns one endpoint dict per robot."""
        cfg = self.cfg
        try:
            for i, fw in enumerate(self.firmwares):
                faults = LinkFaults(np.random.default_rng([cfg.seed, 7, i]),
                                    **fw.spec.faults)
                pty = None
                if cfg.pty:
                    link_name = (os.path.join(cfg.pty_dir, f"robot{i}") if cfg.pty_dir else None)
                    pty = PtyPort(link_name, read_size=READ_SIZE)
                tcp = None
                if cfg.tcp_base is not None:
                    tcp = TcpPort(cfg.tcp_host, 0 if cfg.tcp_base == 0 else cfg.tcp_base + i)
                link = RobotLink(fw, faults, pty, tcp)
                self.links.append(link)
                ep = {"robot": i, "name": fw.name, "model": fw.model.key,
                      "class": fw.model.robot_class, "subclass": fw.model.subclass,
                      "pty": pty.path if pty else None,
                      "pty_link": pty.link_name if pty else None,
                      "tcp_host": tcp.host if tcp else None, "tcp_port": tcp.port if tcp else None,
                      "url": f"socket://{tcp.host}:{tcp.port}" if tcp else pty.path}
                self.endpoints.append(ep)
                if pty:
                    self._fd_handlers[pty.fileno()] = (
                        lambda link=link: link.on_pty_readable(self.fleet.t))
                if tcp:
                    self._fd_handlers[tcp.listener.fileno()] = (
                        lambda link=link: self._on_accept(link))
        except Exception:
            self.close()
            raise
        if self.lcm is None and cfg.lcm_url:
            from mrobot_common.lcmbus import open_lcm
            self.lcm = open_lcm(cfg.lcm_url)
        if self.lcm is not None:
            from mrobot_common.lcmbus import Bus
            self.bus = Bus(self.lcm, clock=self.clock.monotonic, utime=self._utime)
        self._t0 = self.clock.monotonic()
        return self.endpoints

    def _utime(self) -> int:
        return int(self.clock.time() * 1e6)

    def _on_accept(self, link: RobotLink):
        if link.on_tcp_accept(self.fleet.t):
            fd = link.tcp.conn.fileno()

            def readable(link=link, fd=fd):
                if not link.on_tcp_readable(self.fleet.t):
                    self._fd_handlers.pop(fd, None)
                    if self.loop is not None:
                        self.loop.remove_reader(fd)
            self._fd_handlers[fd] = readable
            if self.loop is not None:
                self.loop.add_reader(fd, readable)

    # ------------------------------------------------------------------
    def poll(self, timeout: float = 0.0) -> int:
        """Handle readable fds once (for synchronous use); returns how many."""
        fds = list(self._fd_handlers)
        if not fds:
            return 0
        ready, _, _ = select.select(fds, [], [], timeout)
        for fd in ready:
            cb = self._fd_handlers.get(fd)
            if cb:
                cb()
        return len(ready)

    def tick(self):
        """Advance simulated time to the clock, emitting what falls due."""
        with self._lock:
            target = self.clock.monotonic() - self._t0
            steps = int((target - self.fleet.t) / self.dt + 1e-9)
            if steps > MAX_CATCHUP_STEPS:
                self._t0 += (steps - MAX_CATCHUP_STEPS) * self.dt
                steps = MAX_CATCHUP_STEPS
            for _ in range(steps):
                self._step()

    def _step(self):
        f = self.fleet
        f.step(self.dt)
        self.world.update_contacts(f.x, f.y, f.radius)
        now = f.t
        due = []
        for fw in self.firmwares:
            if fw.state == "OPEN":
                fw.check_watchdog(now)
                if now >= fw.next_sip:
                    due.append(fw)
        if due:
            self._send_sips(due, now)
        for link in self.links:
            if link.faults.pending:
                link.flush_due(now)
        if now >= self._next_stale:
            self._next_stale = now + 1.0
            for link in self.links:
                if link.pty is not None and (link.tcp is None or link.tcp.conn is None):
                    link.stale_flushed += link.pty.flush_stale(STALE_LIMIT)
        if self.bus is not None and now >= self._next_gt:
            self._next_gt = now + 1.0 / self.cfg.gt_hz
            self.publish_ground_truth()

    def _send_sips(self, due, now):
        f = self.fleet
        batches, ox, oy, ang, owner = [], [], [], [], []
        for fw in due:
            nums = fw.sonar_batch()
            batches.append(nums)
            if nums:
                sx, sy, sa = sonar_rays(f.x[fw.i], f.y[fw.i], f.th[fw.i],
                                        [fw.model.sonars[k] for k in nums])
                ox.append(sx)
                oy.append(sy)
                ang.append(sa)
                owner.append(np.full(len(nums), fw.i))
        ranges = None
        if ox:
            maxr = np.concatenate([np.full(len(b), due[k].model.sonar_max_mm / 1000.0)
                                   for k, b in enumerate(batches) if b])
            ranges = self.world.ray_ranges(np.concatenate(ox), np.concatenate(oy),
                                           np.concatenate(ang), np.concatenate(owner),
                                           f.x, f.y, f.radius, maxr)
        scans = laser_scans(f, self.world, [fw for fw in due if fw.sim_devices.laser_on])
        pos = 0
        for fw, nums in zip(due, batches):
            readings = []
            if nums:
                r = ranges[pos:pos + len(nums)]
                pos += len(nums)
                readings = [(k, int(round(v * 1000.0))) for k, v in zip(nums, r)]
            out = fw.build_sip(now, readings)
            if fw.i in scans:
                m = fw.model
                pose = (int(round(f.odo_x[fw.i] / m.dist_conv)), int(round(f.odo_y[fw.i] / m.dist_conv)),
                        int(round(f.odo_th[fw.i] / m.angle_conv)))
                out += sipgen.laser_packets(scans[fw.i], fw.sim_devices.laser_extended, pose)
            if fw.sim_devices.simstat_mode:
                out += fw.sim_devices.simstat_packet(f, fw.i, fw.sip_cycle_s)
            self.links[fw.i].send(out, now)

    def publish_ground_truth(self):
        import lcmtypes
        f = self.fleet
        msg = lcmtypes.sim_ground_truth_t()
        msg.utime = self._utime()
        msg.sim_time_s = f.t
        msg.n = f.n
        msg.robot_id = list(range(f.n))
        msg.x_m = f.x.tolist()
        msg.y_m = f.y.tolist()
        msg.theta_rad = f.th.tolist()
        msg.v_mps = (f.v_true / 1000.0).tolist()
        msg.omega_radps = f.w_true.tolist()
        msg.radius_m = f.radius.tolist()
        msg.collisions_now = self.world.collisions_now
        msg.contact_events = self.world.contact_events
        self.bus.publish("SIM_GROUND_TRUTH", msg)
        self.gt_published += 1

    # ------------------------------------------------------------------
    def advance(self, seconds: float):
        """Synchronous use with a :class:`FakeClock`: advance it step by step, doing I/O."""
        steps = int(round(seconds / self.dt))
        for _ in range(steps):
            self.poll(0.0)
            self.clock.advance(self.dt)
            self.tick()
        self.poll(0.0)

    def run_for(self, seconds: float):
        """Synchronous use with a real clock: serve for ``seconds`` in this thread."""
        if self.loop is None:
            self.attach(Loop(self.clock))
        end = self.clock.monotonic() + seconds
        self.loop.run(until=lambda: self.clock.monotonic() >= end, max_wait=self.dt)

    def attach(self, loop: Loop):
        """Register fds and the physics timer on a :class:`Loop`."""
        self.loop = loop
        for fd, cb in list(self._fd_handlers.items()):
            loop.add_reader(fd, lambda fd=fd: self._fd_handlers.get(fd, lambda: None)())
        loop.call_every(self.dt, self.tick)

    def run(self, loop: Loop | None = None):
        loop = loop or Loop(self.clock)
        self.attach(loop)
        loop.run(max_wait=self.dt)
        return loop

    def start_thread(self):
        """Run the loop in a background thread (tests); :meth:`stop` ends it."""
        self.loop = Loop(self.clock)
        self.attach(self.loop)
        self._thread = threading.Thread(target=self.loop.run, kwargs={"max_wait": self.dt},
                                        name="sim-arcos", daemon=True)
        self._thread.start()
        return self

    def stop(self):
        if self.loop is not None:
            self.loop.stop("simulator stop")
        if self._thread is not None:
            self._thread.join(5.0)
            self._thread = None
        self.close()

    def close(self):
        for link in self.links:
            link.close()
        self.links = []
        self._fd_handlers.clear()
        if self.loop is not None:
            self.loop.close()
            self.loop = None

    # -- programmatic fault API ------------------------------------------
    def drop_link(self, i: int, duration: float | None = None):
        self.links[i].faults.drop(self.fleet.t, duration)

    def restore_link(self, i: int):
        self.links[i].faults.restore(self.fleet.t)

    def truth(self, i: int) -> dict:
        f = self.fleet
        return {"x_m": float(f.x[i]), "y_m": float(f.y[i]), "theta_rad": float(f.th[i]),
                "v_mps": float(f.v_true[i] / 1000.0), "omega_radps": float(f.w_true[i])}

    def set_pose(self, i: int, x: float, y: float, th_rad: float):
        with self._lock:
            self.fleet.x[i], self.fleet.y[i], self.fleet.th[i] = x, y, math.remainder(th_rad, 2 * math.pi)


def laser_scans(f, world, fws) -> dict:
    """Simulated laser ranges (mm) of the firmwares ``fws`` from the walls and the other
    robots of fleet ``f`` in ``world``, per robot."""
    if not fws:
        return {}
    ox, oy, ang, owner, spans = [], [], [], [], []
    for fw in fws:
        i = fw.i
        deg = np.radians(np.asarray(fw.sim_devices.laser_angles(), float))
        lx = fw.model.laser_x_mm / 1000.0
        ox.append(np.full(len(deg), f.x[i] + lx * math.cos(f.th[i])))
        oy.append(np.full(len(deg), f.y[i] + lx * math.sin(f.th[i])))
        ang.append(f.th[i] + deg)
        owner.append(np.full(len(deg), i))
        spans.append((i, len(deg), fw.model.laser_max_mm / 1000.0))
    maxr = np.concatenate([np.full(n, mx) for _, n, mx in spans])
    r = world.ray_ranges(np.concatenate(ox), np.concatenate(oy), np.concatenate(ang),
                         np.concatenate(owner), f.x, f.y, f.radius, maxr)
    out, pos = {}, 0
    for i, n, _ in spans:
        out[i] = [int(round(v * 1000.0)) for v in r[pos:pos + n]]
        pos += n
    return out
