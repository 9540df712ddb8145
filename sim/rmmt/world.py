"""One simulated RMMT world: the cart behind the simulated robot, its sensors in the
thermal field, the interface box on a pty, the data board's CAN I/O node (SLCAN
adapter on a pty and/or an in-process virtual bus), and IBM's software's view of where
the cart is from the pulses.

The cart follows the robot: its pose is the robot's true pose from ``SIM_GROUND_TRUTH``
(``sim.arcos``) displaced along the heading by ``offset_m``; the field is sampled
where its 72 sensors are. Every scan the box latches is reported (``on_report`` and
optionally a JSON-lines file): the box's counts, the tile IBM's software reconstructs
from them, the cart's true tile, the decoder's phase and transition statistics.
"""
from __future__ import annotations

import json
import logging
import math

import numpy as np

from mrobot_common import layout as L
from sim.rmmt.box import BoxPort, InterfaceBox
from sim.rmmt.cart import CartSensors
from sim.rmmt.dio_node import DioNode
from sim.rmmt.field import ThermalField
from sim.rmmt.quadrature import QuadratureDecoder
from sim.rmmt.requirements import PHASE_LIMIT_DEG, count_mismatches, failures
from sim.rmmt.slcan import SlcanAdapter, VirtualCanPort
from sim.rmmt.tmapr import TmaprModel

log = logging.getLogger("sim.rmmt")


class SimRmmt:
    def __init__(self, layout: L.Layout, clock, *, offset_m: float = -0.75, seed: int = 0,
                 sim_robot: int = 0, start=None, tau_s: float = 2.6, bias_c: float = 2.2,
                 noise_c: float = 0.1, node_id: int = 16, slcan: bool = True,
                 virtual_channel: str | None = None, pty_dir: str | None = None,
                 report_path: str | None = None, field_params: dict | None = None,
                 keep_phases: bool = False):
        self.layout = layout
        self.clock = clock
        self.offset_m = offset_m
        self.sim_robot = sim_robot
        self.rng = np.random.default_rng(seed)
        self.field = ThermalField(layout, field_params)
        self.sensors = CartSensors(self.field, np.random.default_rng([seed, 1]), tau_s, bias_c, noise_c)
        self.decoder = QuadratureDecoder(keep_phases=keep_phases)
        self.box = InterfaceBox(self.sensors, self.decoder, np.random.default_rng([seed, 2]))
        self.box.on_scan = self._on_scan
        self.node = DioNode(node_id, on_words=self._on_words, on_trigger=self.box.on_trigger)
        start = start or layout.start or (0, 0, 0)
        self.sensors.rest_pose = (*layout.tile_center(*start[:2]), math.radians(start[2]))
        self.tmapr = TmaprModel(start[:2], start[2])
        self.box_port = BoxPort(self.box, f"{pty_dir}/box" if pty_dir else None)
        self.adapter = SlcanAdapter([self.node], f"{pty_dir}/dio" if pty_dir else None) if slcan else None
        self.vcan = VirtualCanPort([self.node], virtual_channel) if virtual_channel else None
        self.cart = None
        self.reports: list[dict] = []
        self.on_report = None
        self._report_file = open(report_path, "a", buffering=1) if report_path else None
        self.gt_received = 0
        self.bus = None
        self.broken: list[str] = []         # requirements broken so far (logged when first seen)
        self._checked = (0, 0, 0, False)

    # -- wiring ------------------------------------------------------------
    def endpoints(self) -> dict:
        out = {"box": self.box_port.path, "layout": self.layout.path}
        if self.adapter is not None:
            out["dio"] = self.adapter.path
            out["dio_url"] = f"slcan:{self.adapter.path}"
        if self.vcan is not None:
            out["dio_virtual"] = True
        return out

    def attach(self, loop, bus=None):
        now = self.clock.monotonic
        loop.add_reader(self.box_port.fileno(), lambda: self.box_port.on_readable(now()))
        if self.adapter is not None:
            loop.add_reader(self.adapter.fileno(), lambda: self.adapter.on_readable(now()))
        loop.call_every(0.02, self.tick)
        if bus is not None:
            self.bus = bus
            bus.subscribe("SIM_GROUND_TRUTH", self._on_truth)

    def tick(self):
        now = self.clock.monotonic()
        if self.adapter is not None:
            self.adapter.pump(now)
        if self.vcan is not None:
            self.vcan.poll(now)
        self.box.advance(now)
        d = self.decoder
        key = (self.node.underruns, d.left.illegal, d.right.illegal,
               max(d.left.max_phase_error_deg, d.right.max_phase_error_deg) >= PHASE_LIMIT_DEG)
        if key != self._checked:
            self._checked = key
            self._check()

    def _on_truth(self, ch, m):
        i = self.sim_robot
        if i >= m.n:
            return
        self.gt_received += 1
        self.set_robot_pose(m.x_m[i], m.y_m[i], m.theta_rad[i])

    def set_robot_pose(self, x: float, y: float, th: float):
        cx = x + self.offset_m * math.cos(th)
        cy = y + self.offset_m * math.sin(th)
        self.cart = (cx, cy, th)
        self.sensors.set_pose(self.cart, self.clock.monotonic())

    # -- lines and scans ---------------------------------------------------------
    def _on_words(self, words, times):
        self.decoder.feed(words, times)
        self.tmapr.update(self.decoder.counts)

    def _on_scan(self, scan: dict):
        tile = self.tmapr.snap()
        cart = self.cart or (math.nan, math.nan, math.nan)
        true_tile = self.layout.tile_at(cart[0], cart[1]) if self.cart else None
        rep = {"scan": scan["number"], "t": round(scan["t"], 4), "counts": list(scan["counts"]),
               "tmapr_tile": [tile[0], tile[1]], "tmapr_heading_deg": tile[2],
               "cart_m": [round(v, 4) for v in cart], "true_tile": list(true_tile) if true_tile else None,
               "open": scan["open"], "true_c": [round(v, 3) for v in scan["true_c"]],
               "air_c": [round(float(v), 3) for v in self.sensors.air()] if self.cart else None,
               "decoder": self.decoder.stats(), "underruns": self.node.underruns,
               "seq_errors": self.node.seq_errors, "glitches": self.box.glitches}
        self.reports.append(rep)
        self._check()
        if self._report_file:
            self._report_file.write(json.dumps(rep) + "\n")
        if self.on_report:
            self.on_report(rep)

    def _check(self):
        """Log a requirement the first time it breaks (the exit code says it at the end)."""
        for text in failures(self.summary(with_requirements=False)):
            what = text.split(":")[-1]
            if all(what != b.split(":")[-1] for b in self.broken):
                self.broken.append(text)
                log.error("REQUIREMENT BROKEN: %s", text)

    def summary(self, with_requirements: bool = True) -> dict:
        out = {"scans": len(self.reports), "decoder": self.decoder.stats(),
               "underruns": self.node.underruns, "underrun_at": self.node.underrun_at[:20],
               "seq_errors": self.node.seq_errors, "edges_played": self.node.edges_played,
               "segments_played": self.node.segments_played, "garbled": self.box.garbled,
               "box_commands": self.box.commands, "gt_received": self.gt_received,
               "count_mismatches": count_mismatches(self.reports)[:20]}
        if with_requirements:
            out["requirements_broken"] = failures(out)
        return out

    def close(self):
        self.box_port.close()
        if self.adapter is not None:
            self.adapter.close()
        if self.vcan is not None:
            self.vcan.close()
        if self._report_file:
            self._report_file.close()
