"""Localiser daemon: camera frames -> landmarks -> camera pose; odometry + camera fusion.

Per robot R<id>:

* ``R<id>_CAMERA_FRAME`` (camera_frame_t, latest wins) -> decode -> detect markers ->
  identify -> publish ``R<id>_LANDMARKS`` -> solve the pose (prior: the last camera pose
  or the fused pose through the rig) -> publish ``R<id>_CAMERA_POSE`` -> fusion update;
* ``R<id>_STATE`` (robot_state_t) odometry -> fusion prediction -> publish
  ``R<id>_FUSED_POSE`` once per state message. The odometry is the pose the
  state names in ``pose_source`` (``mrobot_common.robot_pose``); a state with no
  pose is counted (``Track.states_without_pose``) and skipped, and a change of
  source starts a new odometry reference (no prediction across two frames).

The asymmetric checkerboard of ``board.py`` fixes the labelling from each image alone
(``Track.ident_by["checker"]``), so no initial pose is needed.  When it does not (the
checkerboard hardly visible, or a symmetric board), the identification falls back to
the predicted pixels of the fused / last camera pose (``"prior"``); if two labellings
remain (``"ambiguous"``, e.g. 180 deg apart) each is solved and the one whose robot pose
passes the fusion gate with the smaller Mahalanobis distance is used; with no fused
state yet the prior camera pose decides, else the first one.

    python -m host.localizer daemon --robot-id 1 --intrinsics cam.json [--rig rig.json]
"""
from __future__ import annotations

import argparse
import logging
import math
import sys
from dataclasses import dataclass, field

import cv2
import numpy as np

import lcmtypes
from mrobot_common import channels, cliargs
from mrobot_common.daemon import (EXIT_CODES_HELP, Clock, ConfigError, Loop, run_main,
                           setup_logging)
from mrobot_common.lcmbus import Bus, add_lcm_args, open_lcm
from mrobot_common.robot_pose import robot_pose
from host.localizer import intrinsics as intrinsics_mod
from host.localizer.board import THESIS_BOARD, Board
from host.localizer.detect import DetectParams, detect_markers
from host.localizer.fusion import FilterParams, PoseFilter, Rig, load_rig
from host.localizer.identify import identify
from host.localizer.solver import solve

log = logging.getLogger("host.localizer.daemon")


class IntrinsicsSource:
    """Intrinsics by id: one default (file or the thesis camera) plus a folder of <id>.json."""

    def __init__(self, default=None, folder=None):
        self.default = default or intrinsics_mod.THESIS_INTRINSICS
        self.folder = folder
        self.cache = {}

    def get(self, intr_id: str):
        if not intr_id or intr_id == self.default.id or self.folder is None:
            return self.default
        if intr_id not in self.cache:
            import os
            path = os.path.join(self.folder, f"{intr_id}.json")
            try:
                self.cache[intr_id] = intrinsics_mod.load(path)
            except intrinsics_mod.IntrinsicsError as e:
                log.warning("%s; using the default intrinsics", e)
                self.cache[intr_id] = self.default
        return self.cache[intr_id]


@dataclass
class Track:
    robot_id: int
    filt: PoseFilter
    pending_frame: object = None
    last_cam: tuple | None = None       # (utime, R, C mm)
    frames: int = 0
    frames_bad: int = 0
    poses_ok: int = 0
    # how the absolute labelling was fixed, per identified frame
    ident_by: dict = field(default_factory=lambda: {"checker": 0, "prior": 0, "ambiguous": 0})
    last_v: float = 0.0
    last_w: float = 0.0
    pose_source: int | None = None      # robot_state_t.POSE_* of the last state used
    states_without_pose: int = 0


class LocalizerCore:
    def __init__(self, bus: Bus, clock: Clock, intr_source: IntrinsicsSource | None = None,
                 board: Board = THESIS_BOARD, rig: Rig | None = None,
                 filter_params: FilterParams | None = None, robot_ids=None,
                 detect_params: DetectParams | None = None, sigma_px: float = 0.5,
                 initial_pose=None, max_height_err_m: float = 0.15,
                 max_tilt_err_deg: float = 10.0):
        self.bus, self.clock = bus, clock
        self.intr = intr_source or IntrinsicsSource()
        self.board, self.rig = board, rig or Rig()
        self.fp = filter_params or FilterParams()
        self.dp = detect_params or DetectParams()
        self.sigma_px = sigma_px
        self.initial_pose = initial_pose
        self.max_height_err_m = max_height_err_m
        self.max_tilt_err = math.radians(max_tilt_err_deg)
        self.robot_ids = None if robot_ids is None else set(robot_ids)
        self.tracks: dict[int, Track] = {}
        if self.robot_ids is None:
            bus.subscribe(channels.get("CAMERA_FRAME").regex(), self.on_frame, lcmtypes.camera_frame_t)
            bus.subscribe(channels.get("STATE").regex(), self.on_state, lcmtypes.robot_state_t)
        else:
            for rid in sorted(self.robot_ids):
                bus.subscribe(channels.channel("CAMERA_FRAME", rid), self.on_frame, lcmtypes.camera_frame_t)
                bus.subscribe(channels.channel("STATE", rid), self.on_state, lcmtypes.robot_state_t)

    # ---------------------------------------------------------------- tracks
    def track(self, rid: int) -> Track:
        t = self.tracks.get(rid)
        if t is None:
            t = self.tracks[rid] = Track(rid, PoseFilter(self.fp))
            if self.initial_pose is not None:
                t.filt.initialise(self.initial_pose)
        return t

    @staticmethod
    def _rid(ch):
        entry = channels.lookup(ch)
        return None if entry is None else entry[1]

    # ---------------------------------------------------------------- inputs
    def on_frame(self, ch, msg):
        rid = self._rid(ch)
        if rid is None:
            return
        tr = self.track(rid)
        tr.pending_frame = msg                 # latest wins

    def on_state(self, ch, msg):
        rid = self._rid(ch)
        if rid is None:
            return
        tr = self.track(rid)
        pose = robot_pose(msg)
        if pose is None:
            tr.states_without_pose += 1
            return
        if pose[3] != tr.pose_source:
            tr.pose_source = pose[3]
            tr.filt.last_odom = None            # another frame: no delta across it
        tr.filt.odometry(int(msg.utime), pose[:3])
        tr.last_v, tr.last_w = msg.v_mps, msg.omega_radps
        self.publish_fused(tr, int(msg.utime))

    def process_pending(self):
        for tr in list(self.tracks.values()):
            msg, tr.pending_frame = tr.pending_frame, None
            if msg is not None:
                self.process_frame(tr, msg)

    def poll(self, timeout_s=0.0):
        n = self.bus.drain(timeout_s)
        self.process_pending()
        return n

    # ---------------------------------------------------------------- frames
    def process_frame(self, tr: Track, msg):
        tr.frames += 1
        buf = np.frombuffer(bytes(msg.data), np.uint8)
        img = cv2.imdecode(buf, cv2.IMREAD_GRAYSCALE) if buf.size else None
        if img is None:
            tr.frames_bad += 1
            self._publish_pose_fail(tr, msg, "frame does not decode as an image")
            return None
        intr = self.intr.get(msg.intrinsics_id)
        det = detect_markers(img, self.dp)
        prior_px = self._prior_pixels(tr, intr)
        ident = identify(det.centres, intr, img, self.board, prior_px=prior_px)
        if not ident.ok:
            self._publish_pose_fail(tr, msg, f"identification: {ident.error}")
            return None
        tr.ident_by[ident.resolved_by] = tr.ident_by.get(ident.resolved_by, 0) + 1
        if ident.resolved_by != "checker":
            log.debug("R%d frame %d: checkerboard did not fix the labelling (%s, margin %.2f)",
                      tr.robot_id, int(msg.seq), ident.resolved_by, ident.checker_margin)
        labs = [(det.centres[lab.index], lab.ids) for lab in ident.labellings]
        return self.process_observation(tr, int(msg.utime), labs, intr, camera_id=msg.camera_id,
                                        frame_seq=int(msg.seq), intrinsics_id=msg.intrinsics_id)

    def _prior_camera(self, tr: Track):
        if tr.filt.initialised:
            R, C = self.rig.camera_pose(tr.filt.x)
            return {"position": C, "rotation": R, "sigma_mm": 300.0, "sigma_deg": 20.0}
        if tr.last_cam is not None:
            return {"position": tr.last_cam[2], "rotation": tr.last_cam[1]}
        return None

    def _prior_pixels(self, tr: Track, intr):
        pr = self._prior_camera(tr)
        if pr is None:
            return None
        ids = self.board.marker_ids()
        X = (self.board.world(ids) - pr["position"]) @ np.asarray(pr["rotation"]).T
        px = intr.project(X)
        return {i: p for i, p in zip(ids, px) if np.all(np.isfinite(p))}

    def process_observation(self, tr: Track, utime: int, labellings, intr, camera_id="",
                            frame_seq=-1, intrinsics_id=""):
        """labellings: [(pixels [k,2], ids [k])] best first.  Returns the chosen Solution."""
        prior = self._prior_camera(tr)
        best = None
        for pixels, ids in labellings:
            world = self.board.world(ids)
            sol = solve(intr, world, pixels, prior=prior, sigma_px=self.sigma_px)
            if not sol.ok:
                continue
            z, herr, tilt = self.rig.robot_pose(sol.rotation, sol.position)
            Rz = self._fix_cov(sol)
            inn = tr.filt.innovation(utime, z, Rz) if tr.filt.initialised else None
            d2 = inn[4] if inn is not None else float("inf")
            plausible = abs(herr) <= self.max_height_err_m and tilt <= self.max_tilt_err
            key = (not plausible, d2 if tr.filt.initialised else 0.0)
            if best is None or key < best[0]:
                best = (key, sol, pixels, ids, z, Rz, plausible)
        if best is None:
            self._publish_pose_fail_raw(tr, utime, camera_id, frame_seq, "solver: no valid pose")
            return None
        _, sol, pixels, ids, z, Rz, plausible = best
        self._publish_landmarks(tr, utime, camera_id, frame_seq, intrinsics_id, pixels, ids)
        self._publish_pose(tr, utime, camera_id, frame_seq, sol)
        tr.poses_ok += 1
        tr.last_cam = (utime, sol.rotation, sol.position)
        if plausible:
            tr.filt.correct(utime, z, Rz)
        else:
            tr.filt.camera_rejected += 1
        return sol

    def _fix_cov(self, sol):
        """Robot-pose covariance [m, m, rad] from the solver's (mm, rad) covariance."""
        cov = sol.covariance
        if cov is None or not np.all(np.isfinite(cov)):
            return np.diag([0.05 ** 2, 0.05 ** 2, math.radians(2.0) ** 2])
        return self.rig.fix_covariance(sol.rotation, sol.position, cov)

    # ---------------------------------------------------------------- outputs
    def _publish_landmarks(self, tr, utime, camera_id, frame_seq, intrinsics_id, pixels, ids):
        m = lcmtypes.landmark_obs_t()
        m.utime, m.robot_id, m.camera_id = utime, tr.robot_id, camera_id or ""
        m.frame_seq, m.intrinsics_id = frame_seq, intrinsics_id or ""
        w = self.board.world(ids)
        m.n = len(ids)
        m.landmark_id = [int(i) for i in ids]
        m.u_px = [float(p[0]) for p in pixels]
        m.v_px = [float(p[1]) for p in pixels]
        m.x_mm, m.y_mm, m.z_mm = (w[:, 0].tolist(), w[:, 1].tolist(), w[:, 2].tolist())
        self.bus.publish(channels.channel("LANDMARKS", tr.robot_id), m)

    def _pose_msg(self, tr, utime, camera_id, frame_seq):
        m = lcmtypes.camera_pose_t()
        m.utime, m.robot_id, m.camera_id, m.frame_seq = utime, tr.robot_id, camera_id or "", frame_seq
        m.position_m, m.rotation, m.axis = [0.0] * 3, [0.0] * 9, [0.0] * 3
        m.covariance = [0.0] * 36
        m.reprojection_px = float("nan")
        m.selected_by = lcmtypes.camera_pose_t.SELECT_AMBIGUOUS
        m.error = ""
        return m

    def _publish_pose(self, tr, utime, camera_id, frame_seq, sol):
        m = self._pose_msg(tr, utime, camera_id, frame_seq)
        m.ok = True
        m.position_m = (np.asarray(sol.position) / 1000.0).tolist()
        m.rotation = np.asarray(sol.rotation).reshape(-1).tolist()
        m.axis = np.asarray(sol.axis).tolist()
        if sol.covariance is not None and np.all(np.isfinite(sol.covariance)):
            S = np.diag([1e-3, 1e-3, 1e-3, 1.0, 1.0, 1.0])
            m.covariance = (S @ np.asarray(sol.covariance) @ S).reshape(-1).tolist()
        m.reprojection_px = float(sol.reprojection_px)
        m.n_landmarks = int(sol.n_landmarks)
        m.n_candidates = len(sol.candidates)
        m.selected_by = max(0, int(sol.selected_by_code))
        self.bus.publish(channels.channel("CAMERA_POSE", tr.robot_id), m)

    def _publish_pose_fail(self, tr, frame, error):
        self._publish_pose_fail_raw(tr, int(frame.utime), frame.camera_id, int(frame.seq), error)

    def _publish_pose_fail_raw(self, tr, utime, camera_id, frame_seq, error):
        m = self._pose_msg(tr, utime, camera_id, frame_seq)
        m.ok = False
        m.error = error
        self.bus.publish(channels.channel("CAMERA_POSE", tr.robot_id), m)

    def publish_fused(self, tr: Track, utime: int):
        f = tr.filt
        if not f.initialised:
            return
        m = lcmtypes.fused_pose_t()
        m.utime, m.robot_id = utime, tr.robot_id
        m.x_m, m.y_m, m.theta_rad = (float(v) for v in f.x)
        m.v_mps, m.omega_radps = float(tr.last_v), float(tr.last_w)
        m.covariance = f.P.reshape(-1).tolist()
        m.camera_updates, m.camera_rejected = f.camera_updates, f.camera_rejected
        m.last_camera_age_s = (utime - f.last_camera_us) * 1e-6 if f.last_camera_us else -1.0
        self.bus.publish(channels.channel("FUSED_POSE", tr.robot_id), m)


# -------------------------------------------------------------------- CLI
def _floats(text, n, name):
    try:
        v = [float(x) for x in text.split(",")]
    except ValueError:
        raise ConfigError(f"{name}: expected {n} comma-separated numbers, got {text!r}") from None
    if len(v) != n or not all(math.isfinite(x) for x in v):
        raise ConfigError(f"{name}: expected {n} comma-separated numbers, got {text!r}")
    return v


def add_arguments(p: argparse.ArgumentParser):
    p.add_argument("--robot-id", type=cliargs.int_range(0, channels.MAX_ROBOT_ID),
                   action="append", default=None,
                   help="robot to serve (repeatable; default: every R<id>_ channel seen)")
    p.add_argument("--intrinsics", default="thesis",
                   help="intrinsics JSON file, or 'thesis' for the dissertation's camera")
    p.add_argument("--intrinsics-dir", default=None,
                   help="folder of <intrinsics_id>.json files for frames naming other cameras")
    p.add_argument("--rig", default=None, help="rig JSON (board placement, camera mount)")
    p.add_argument("--initial-pose", default=None, metavar="X,Y,THETA",
                   help="initial fused pose [m, m, rad] (optional; default: the first camera "
                        "fix, whose labelling the asymmetric checkerboard fixes)")
    p.add_argument("--sigma-px", type=cliargs.positive_float, default=0.5,
                   help="detection noise for covariances [px, > 0]")
    p.add_argument("--gate", type=cliargs.positive_float, default=FilterParams.gate,
                   help="Mahalanobis gate (chi-square, 3 dof; default %(default)s)")
    p.add_argument("--threshold", choices=("adaptive", "otsu"), default="adaptive")
    add_lcm_args(p)
    p.add_argument("-v", "--verbose", action="count", default=0)


def build_parser():
    p = argparse.ArgumentParser(prog="python -m host.localizer daemon", description=__doc__,
                                epilog=EXIT_CODES_HELP,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    add_arguments(p)
    return p


def register(subparsers):
    p = subparsers.add_parser("daemon", help="localiser daemon (frames -> poses, fusion)",
                              description=__doc__, epilog=EXIT_CODES_HELP,
                              formatter_class=argparse.RawDescriptionHelpFormatter)
    add_arguments(p)
    p.set_defaults(func=lambda a: run_main(lambda: _body(a)))


def _settings(a):
    if a.intrinsics == "thesis":
        intr = intrinsics_mod.THESIS_INTRINSICS
    else:
        try:
            intr = intrinsics_mod.load(a.intrinsics)
        except intrinsics_mod.IntrinsicsError as e:
            raise ConfigError(str(e)) from None
    rig = Rig()
    if a.rig:
        try:
            rig = load_rig(a.rig)
        except (OSError, ValueError) as e:
            raise ConfigError(f"--rig: {e}") from None
    for rid in a.robot_id or []:
        try:
            channels.check_robot_id(rid)
        except ValueError as e:
            raise ConfigError(f"--robot-id: {e}") from None
    init = _floats(a.initial_pose, 3, "--initial-pose") if a.initial_pose is not None else None
    if a.sigma_px <= 0:
        raise ConfigError("--sigma-px: must be positive")
    fp = FilterParams(gate=a.gate)
    return IntrinsicsSource(intr, a.intrinsics_dir), rig, init, fp


def _body(a, lc=None, clock=None, until=None):
    setup_logging(a.verbose, "localizer")
    src, rig, init, fp = _settings(a)
    lc = lc or open_lcm(a.lcm_url, a.lcm_recv_buf)
    clock = clock or Clock()
    bus = Bus(lc, clock.monotonic, clock.utime)
    core = LocalizerCore(bus, clock, src, rig=rig, filter_params=fp, robot_ids=a.robot_id,
                         detect_params=DetectParams(threshold=a.threshold),
                         sigma_px=a.sigma_px, initial_pose=init)
    loop = Loop(clock)
    loop.add_reader(bus.fileno(), lambda: core.poll(0.0))
    loop.install_signal_handlers()
    log.info("localiser running")
    try:
        loop.run(until=until)
    finally:
        loop.close()
    return 0


def main(argv=None) -> int:
    a = build_parser().parse_args(argv)
    return run_main(lambda: _body(a))


if __name__ == "__main__":
    sys.exit(main())
