"""Where the true motion of a calibration run comes from.

* :class:`OperatorReference`: a person measures on the floor and types the numbers
  (validated; ``r`` redoes the run, ``q`` quits).
* :class:`TruthReference`: the simulator's ground truth (``SIM_GROUND_TRUTH``).
* :class:`CameraReference`: the localiser's camera fixes, ``R<id>_CAMERA_POSE``
  through the camera mount (the localiser's rig file) averaged at rest, or its
  odometry + camera filter ``R<id>_FUSED_POSE``.

Each reference is asked twice per run, with the robot at rest: :meth:`start` before
the run and :meth:`finish` after it, which returns the true displacement as a
:class:`onboard.calib_math.Delta` in the frame of the start pose, or ``REDO``.
"""
from __future__ import annotations

import math

import numpy as np

import lcmtypes
from mrobot_common import channels
from onboard.calib_math import Delta, relative

REDO = "redo"
STRAIGHT, TURN = "straight", "turn"


class OperatorQuit(Exception):
    """The operator ended the calibration."""


class TruthReference:
    name = "truth"

    def __init__(self, client, sim_index: int, timeout_s: float = 3.0):
        self.client, self.sim_index, self.timeout_s = client, sim_index, timeout_s
        self.latest = None
        client.bus.subscribe(channels.channel("SIM_GROUND_TRUTH"), self._on_truth,
                             lcmtypes.sim_ground_truth_t)

    def _on_truth(self, ch, m):
        ids = list(m.robot_id)
        if self.sim_index in ids:
            k = ids.index(self.sim_index)
            self.latest = (m.utime, m.x_m[k] * 1000.0, m.y_m[k] * 1000.0, m.theta_rad[k])

    def pose(self, after_utime: int):
        self.client.wait_for(lambda: self.latest is not None and self.latest[0] >= after_utime,
                             self.timeout_s, f"SIM_GROUND_TRUTH for simulated robot "
                             f"{self.sim_index} (is the simulator publishing ground truth?)")
        return self.latest[1:]

    def start(self, kind, label, rest_utime):
        return self.pose(rest_utime)

    def finish(self, kind, token, odo: Delta, rest_utime):
        return relative(token, self.pose(rest_utime))


class CameraReference:
    """Camera fixes averaged at rest. ``source`` "pose": ``R<id>_CAMERA_POSE`` turned
    into the robot's floor pose by the rig (camera mount and board placement); "fused":
    ``R<id>_FUSED_POSE`` once ``fixes`` new camera updates went into it."""

    name = "camera"

    def __init__(self, client, rig=None, source: str = "pose", fixes: int = 10,
                 timeout_s: float = 10.0):
        self.client, self.rig, self.source = client, rig, source
        self.fixes, self.timeout_s = fixes, timeout_s
        self.samples = []
        self.fused = None
        self.rejected = 0
        rid = client.robot_id
        if source == "pose":
            if rig is None:
                from mrobot_common.camera_rig import Rig
                self.rig = Rig()
            client.bus.subscribe(channels.channel("CAMERA_POSE", rid), self._on_pose,
                                 lcmtypes.camera_pose_t)
        else:
            client.bus.subscribe(channels.channel("FUSED_POSE", rid),
                                 lambda c, m: setattr(self, "fused", m), lcmtypes.fused_pose_t)

    def _on_pose(self, ch, m):
        if not m.ok:
            self.rejected += 1
            return
        R = np.asarray(m.rotation, float).reshape(3, 3)
        C_mm = np.asarray(m.position_m, float) * 1000.0
        pose, _, _ = self.rig.robot_pose(R, C_mm)
        self.samples.append((m.utime, pose[0] * 1000.0, pose[1] * 1000.0, float(pose[2])))
        del self.samples[:-200]

    def pose(self, after_utime: int):
        what = (f"{self.fixes} camera fixes on {channels.channel('CAMERA_POSE', self.client.robot_id)}"
                if self.source == "pose" else
                f"{self.fixes} camera updates in {channels.channel('FUSED_POSE', self.client.robot_id)}")
        if self.source == "pose":
            fresh = lambda: [s for s in self.samples if s[0] >= after_utime]  # noqa: E731
            self.client.wait_for(lambda: len(fresh()) >= self.fixes, self.timeout_s,
                                 what + " (is the localiser running?)")
            pts = np.array(fresh()[:self.fixes])
            th = math.atan2(np.sin(pts[:, 3]).mean(), np.cos(pts[:, 3]).mean())
            return float(pts[:, 1].mean()), float(pts[:, 2].mean()), th
        base = [None]

        def ready():
            f = self.fused
            if f is None or f.utime < after_utime:
                return False
            if base[0] is None:
                base[0] = f.camera_updates
            return f.camera_updates - base[0] >= self.fixes
        self.client.wait_for(ready, self.timeout_s, what + " (is the localiser running?)")
        f = self.fused
        return f.x_m * 1000.0, f.y_m * 1000.0, f.theta_rad

    def start(self, kind, label, rest_utime):
        return self.pose(rest_utime)

    def finish(self, kind, token, odo: Delta, rest_utime):
        return relative(token, self.pose(rest_utime))


class OperatorReference:
    """Measurements typed by the operator. ``ask(prompt) -> str`` and ``say(text)`` are
    injectable (a test scripts the answers); end of input quits."""

    name = "operator"

    def __init__(self, ask=None, say=None):
        self._ask = ask or input
        self.say = say or (lambda text: print(text, flush=True))

    def ask(self, prompt: str) -> str:
        try:
            return self._ask(prompt).strip()
        except EOFError:
            raise OperatorQuit("end of input") from None

    def start(self, kind, label, rest_utime):
        what = ("the point between the drive wheels and the robot's heading (a line along "
                "its side)" if kind == STRAIGHT else "the robot's heading (a line along its side)")
        while True:
            a = self.ask(f"  mark {what} on the floor, then press Enter (q = quit): ")
            if a.lower() in ("q", "quit"):
                raise OperatorQuit("quit by the operator")
            if a == "":
                return None
            self.say("  press Enter when marked, or q to quit")

    def number(self, prompt: str, lo: float, hi: float):
        """A finite number in [lo, hi], REDO, or OperatorQuit; asks again on bad input."""
        while True:
            a = self.ask(prompt)
            low = a.lower()
            if low in ("q", "quit"):
                raise OperatorQuit("quit by the operator")
            if low in ("r", "redo"):
                return REDO
            try:
                v = float(a.replace(",", "."))
            except ValueError:
                self.say(f"  {a!r} is not a number: type the measurement, r to redo the run, "
                         f"q to quit")
                continue
            if not math.isfinite(v):
                self.say(f"  {a!r} is not a finite number")
                continue
            if not lo <= v <= hi:
                self.say(f"  {v:g} is not plausible for this run (expected {lo:.0f} .. {hi:.0f}); "
                         f"measure again, or r to redo the run")
                continue
            return v

    def finish(self, kind, token, odo: Delta, rest_utime):
        if kind == STRAIGHT:
            s = odo.path_mm()
            self.say(f"  odometry: {s:.1f} mm forward, {math.degrees(odo.heading()):+.2f} deg")
            x = self.number("  distance travelled along the start heading, mm (r = redo, q = quit): ",
                            0.5 * s, 1.5 * s)
            if x == REDO:
                return REDO
            y = self.number("  sideways offset from the start line, mm, + = left (r = redo, q = quit): ",
                            -0.25 * s, 0.25 * s)
            if y == REDO:
                return REDO
            return Delta(x, y, None)
        deg = math.degrees(odo.th_rad)
        self.say(f"  odometry: turned {deg:+.2f} deg")
        lo, hi = sorted((0.5 * deg, 1.5 * deg))
        a = self.number("  angle turned, deg, + = counter-clockwise (r = redo, q = quit): ", lo, hi)
        if a == REDO:
            return REDO
        return Delta(0.0, 0.0, math.radians(a))
