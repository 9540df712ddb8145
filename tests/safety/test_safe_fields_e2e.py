"""End to end, the real processes in the isolated network (sim.arcos, sim.rmmt,
onboard.arcosd, onboard.rmmt_daq, one scaled clock, the stack's key): NaN, +-inf and 1e308
in each numeric field of motion_cmd_t and of the RMMT operator command, and calibration
values the firmware cannot take, validly signed and sent over udpm. Ground truth
(SIM_GROUND_TRUTH) shows no motion and each daemon counts every rejection by reason on
its check channel (R0_ARCOS_CMD_CHECK, R0_DAQ_CMD_CHECK)."""
from __future__ import annotations

import math
import time
from pathlib import Path

import lcmtypes
from mrobot_common import channels, cmdcheck
from mrobot_common import layout as L
from mrobot_common.lcmbus import Bus, open_lcm
from mrobot_common.simtime import ScaledClock
from sim.rmmt.procs import Stack

REPO = Path(__file__).resolve().parents[2]
LAB = REPO / "layouts" / "lab.layout"
MC = lcmtypes.motion_cmd_t
C = lcmtypes.rmmt_cmd_t
BAD = (math.nan, math.inf, -math.inf, 1e308)
MOTION_MODE = {"v_mps": 1, "omega_radps": 1, "valid_for_s": 1, "left_mps": 3, "right_mps": 3}


class Watch:
    def __init__(self, stack):
        env = stack.env
        self.clock = ScaledClock(float(env["MROBOT_TIME_SCALE"]), float(env["MROBOT_TIME_ANCHOR"]))
        self.bus = Bus(open_lcm(None), self.clock.monotonic, self.clock.utime)
        self.signer = stack.signer("operator@e2e", self.clock)
        self.peak = [0.0, 0.0]
        self.truths = 0
        self.checks = {}
        self.status = None
        self.bus.subscribe("SIM_GROUND_TRUTH", self._on_truth, lcmtypes.sim_ground_truth_t)
        for key in ("ARCOS_CMD_CHECK", "DAQ_CMD_CHECK"):
            self.bus.subscribe(channels.channel(key, 0), self._on_check, lcmtypes.cmd_check_status_t)
        self.bus.subscribe(channels.channel("RMMT_STATUS", 0), self._on_status, lcmtypes.rmmt_status_t)

    def _on_truth(self, ch, m):
        self.truths += 1
        self.peak = [max(self.peak[0], abs(m.v_mps[0])), max(self.peak[1], abs(m.omega_radps[0]))]

    def _on_check(self, ch, m):
        self.checks[m.receiver] = dict(zip(m.reasons, m.counts))

    def _on_status(self, ch, m):
        self.status = m

    def pump(self, seconds):
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.bus.lc.handle_timeout(50)

    def until(self, cond, seconds) -> bool:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            if cond():
                return True
            self.bus.lc.handle_timeout(50)
        return cond()

    def send(self, key, msg, stamp_seq=True):
        ch = channels.channel(key, 0)
        msg.robot_id = 0
        if stamp_seq:
            self.signer.publish(self.bus, ch, msg)
        else:
            msg.utime = self.clock.utime()
            self.signer.sign(msg)
            self.bus.publish(ch, msg, stamp=False)


def motion_cases():
    out = []
    for field in cmdcheck.MOTION_FIELDS:
        mode = MOTION_MODE.get(field, MC.MODE_ACCEL)
        for bad in BAD:
            m = MC()
            m.mode = mode
            m.v_mps = 0.3 if field == "valid_for_s" else 0.0
            m.accel_mps2 = 0.5 if field == "max_v_mps" else 0.0
            setattr(m, field, bad)
            out.append(m)
    return out


def rmmt_cases(seq0):
    out = []
    for field, code in (("nudge_m", C.CMD_NUDGE_FORWARD), ("nudge_deg", C.CMD_NUDGE_LEFT)):
        for bad in BAD:
            m = C()
            m.command, m.seq = code, seq0 + len(out)
            setattr(m, field, bad)
            out.append(m)
    for field, bad in (("tile_x", 2**31 - 1), ("tile_y", -2**31), ("heading_deg", 32767)):
        m = C()
        m.command, m.seq = C.CMD_SET_TILE, seq0 + len(out)
        setattr(m, field, bad)
        out.append(m)
    return out


def test_bad_fields_through_the_running_stack_move_nothing_and_are_counted(tmp_path, udpm_url):
    stack = Stack(tmp_path, L.load(LAB), LAB, (2, 2, 0), scale=2.0, seed=1)
    try:
        stack.start_all()
        w = Watch(stack)
        assert w.until(lambda: w.status is not None and w.status.ready and w.truths > 5, 120), \
            "the stack did not come up"
        start = C()
        start.command, start.seq, start.argument = C.CMD_START, w.signer.next_counter(), "e2e"
        w.send("RMMT_CMD", start, stamp_seq=False)
        assert w.until(lambda: w.status.scan_open, 30)
        w.pump(1.0)
        base = {k: dict(v) for k, v in w.checks.items()}
        st0 = w.status
        w.peak = [0.0, 0.0]
        motions = motion_cases()
        for m in motions:
            w.send("MOTION_CMD", m)
            w.pump(0.05)
        calib = []
        for field, value in (("ticks_mm", 0), ("drift_factor", 2**31 - 1), ("rev_count", -2**31)):
            m = lcmtypes.calibration_write_t()
            setattr(m, "set_" + field, True)
            setattr(m, field, value)
            calib.append(m)
            w.send("CALIB_WRITE", m)
        ops = rmmt_cases(w.signer.next_counter() + 10)
        for m in ops:
            w.send("RMMT_CMD", m, stamp_seq=False)
            w.pump(0.05)
        want_a, want_d = len(motions) + len(calib), len(ops)

        def counted(name, n):
            got = w.checks.get(name, {})
            return sum(got.values()) - sum(base.get(name, {}).values()) == n
        all_counted = w.until(lambda: counted("arcosd", want_a) and counted("rmmt_daq", want_d), 20)
        w.pump(2.0)
        print(f"{want_a} commands to arcosd, {want_d} to rmmt_daq: peak |v| {w.peak[0]:.4f} m/s, "
              f"|omega| {w.peak[1]:.4f} rad/s over {w.truths} ground-truth messages")
        assert w.peak[0] < 0.02 and w.peak[1] < 0.05, w.peak
        assert all_counted, w.checks
        a = w.checks["arcosd"]
        for field in cmdcheck.MOTION_FIELDS:
            lo, hi = cmdcheck.MOTION_FIELDS[field]
            fin = a.get(f"motion_cmd_t.{field}: not finite", 0) - base.get("arcosd", {}).get(
                f"motion_cmd_t.{field}: not finite", 0)
            rng = a.get(f"motion_cmd_t.{field}: out of range {lo:g}..{hi:g}", 0) - base.get(
                "arcosd", {}).get(f"motion_cmd_t.{field}: out of range {lo:g}..{hi:g}", 0)
            assert (fin, rng) == (3, 1), field
        s = w.status
        assert (s.tile_x, s.tile_y, s.heading_deg) == (st0.tile_x, st0.tile_y, st0.heading_deg)
        assert s.cmds_rejected - st0.cmds_rejected == want_d
    finally:
        codes = stack.stop_all()
    assert codes["arcosd"] == 0 and codes["rmmt_daq"] == 0, codes
