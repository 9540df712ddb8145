"""MobileSim's extensions of one emulated controller (ARIA ArCommands; AMRISim
EmulatePioneer): the simulated laser (on, extended, field of view, increment), SIMSTAT
packets and the simulator commands that set them."""
from __future__ import annotations

import math

from sim.arcos import sipgen
from sim.arcos.physics import DEG, wrap_pi

SIM_SET_POSE = 224          # three int32 LE (x mm, y mm, th deg)
# the SRISim-era laser commands 35-38 (what ARIA's ArSimulatedLaser sends) and
# their SIM_LRF_* successors 230-233 (an int, then a laser index byte)
OLD_LRF_ENABLE, OLD_LRF_START, OLD_LRF_END, OLD_LRF_INC = 35, 36, 37, 38
SIM_RESET, SIM_LRF_ENABLE, SIM_LRF_START, SIM_LRF_END, SIM_LRF_RES = 225, 230, 231, 232, 233
SIM_CTRL, SIM_STAT, SIM_MESSAGE, SIM_EXIT = 236, 237, 238, 239
LASER_CMDS = {OLD_LRF_ENABLE: "enable", OLD_LRF_START: "start", OLD_LRF_END: "end",
              OLD_LRF_INC: "inc", SIM_LRF_ENABLE: "enable", SIM_LRF_START: "start",
              SIM_LRF_END: "end", SIM_LRF_RES: "inc"}


class MobileSimDevices:
    def __init__(self):
        self.reset()

    def reset(self):
        """Back to the power-on state (laser off, no SIMSTAT)."""
        self.laser_on = False
        self.laser_extended = False
        self.laser_fov = [-90.0, 90.0]        # degrees, ARIA's LMS2xx default
        self.laser_inc = 1.0                  # degrees
        self.simstat_mode = 0                 # 0 off, 1 one packet, 2 every SIP
        self.sim_messages = 0

    def laser_angles(self):
        """Reading directions (degrees, robot frame), first to last."""
        lo, hi = min(self.laser_fov), max(self.laser_fov)
        inc = self.laser_inc if self.laser_inc > 0 else 1.0
        n = int(math.floor((hi - lo) / inc + 1e-9)) + 1
        return [lo + k * inc for k in range(n)]

    def command(self, fw, cmd, iv) -> bool:
        """A simulator command to controller ``fw``; True when ``cmd`` was one of them."""
        if cmd in LASER_CMDS:
            if iv is None:
                fw.counts["bad_args"] += 1
                return True
            what = LASER_CMDS[cmd]
            if what == "enable":
                self.laser_on = bool(iv)
                self.laser_extended = iv == 2
            elif what == "start":
                self.laser_fov[0] = float(iv)
            elif what == "end":
                self.laser_fov[1] = float(iv)
            elif iv > 0:
                self.laser_inc = iv / 100.0
            else:
                fw.counts["bad_args"] += 1
            return True
        if cmd == SIM_RESET:
            f, i, st = fw.fleet, fw.i, fw.spec.start
            f.stop(i)
            f.reset_odometry(i)
            f.x[i], f.y[i], f.th[i] = st[0], st[1], wrap_pi(st[2] * DEG)
            return True
        if cmd == SIM_STAT:
            self.simstat_mode = 0 if not iv else (1 if iv == 1 else 2)
            return True
        if cmd in (SIM_CTRL, SIM_EXIT, SIM_MESSAGE):
            # map loading, exit and log messages have no counterpart here: counted only
            self.sim_messages += 1
            return True
        return False

    def simstat_packet(self, fleet, i: int, sip_cycle_s: float) -> bytes:
        """The SIMSTAT packet of robot ``i`` (true pose); a one-shot request is used up."""
        f = fleet
        if self.simstat_mode == 1:
            self.simstat_mode = 0
        ms = int(round(sip_cycle_s * 1000))
        return sipgen.frame(sipgen.simstat_payload(
            ms, ms, ms, (round(f.x[i] * 1000), round(f.y[i] * 1000),
                         round(math.degrees(f.th[i])))))
