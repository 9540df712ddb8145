"""A 10-minute simulated run of the localiser's fusion with drifting odometry.

Used by tests/camera/test_cam_fusion.py and to produce the numbers in docs/localizer.md:
``python tests/camera/cam_fusion_sim.py``.
"""
from __future__ import annotations

import math
import sys
from pathlib import Path

import cv2
import lcm
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

import lcmtypes  # noqa: E402
from mrobot_common import channels  # noqa: E402
from mrobot_common.daemon import FakeClock  # noqa: E402
from mrobot_common.lcmbus import Bus  # noqa: E402
from host.localizer.board import THESIS_BOARD  # noqa: E402
from host.localizer.daemon import LocalizerCore  # noqa: E402
from host.localizer.fusion import Rig, compose, wrap  # noqa: E402
from host.localizer.intrinsics import THESIS_INTRINSICS  # noqa: E402
from sim.camera.render import Pose, board_target, render  # noqa: E402


def run(duration_s=600.0, rate_hz=10.0, fix_every_s=1.0, render_every_s=60.0,
        scale_err=0.03, heading_drift=0.003, pixel_noise=0.3, latency_s=0.15,
        gap_period_s=100.0, gap_len_s=15.0, outlier_every=25, seed=7):
    rng = np.random.default_rng(seed)
    intr, board, rig = THESIS_INTRINSICS, THESIS_BOARD, Rig()
    lc = lcm.LCM("memq://")
    clock = FakeClock()
    bus = Bus(lc, clock.monotonic, clock.utime)
    r0 = 1.5
    truth = np.array([r0, 0.0, math.pi / 2])          # on the circle, heading CCW
    init = truth + np.array([0.15, -0.1, math.radians(5)])
    core = LocalizerCore(bus, clock, robot_ids=[1], initial_pose=tuple(init), sigma_px=0.5)
    fused = []
    bus.subscribe(channels.channel("FUSED_POSE", 1), lambda ch, m: fused.append(m),
                  lcmtypes.fused_pose_t)
    ids = np.array(board.marker_ids())
    W = board.world(ids)
    target = board_target(board)
    odom = np.zeros(3)
    hist = []                                           # (utime, truth)
    log = {"t": [], "fused_err": [], "fused_dth": [], "odom_err": [], "cam_on": []}
    odom_to_world = truth.copy()                        # known start alignment for raw odom
    dt = 1.0 / rate_hz
    n = int(duration_s * rate_hz)
    next_fix, next_render, nfix, outliers, rendered_ok, rendered = 0.0, 5.0, 0, 0, 0, 0
    for k in range(n):
        t = k * dt
        v = 0.2 + 0.05 * math.sin(0.05 * t)
        phi = v * dt / r0                                # arc of the circle this step
        d_true = np.array([r0 * math.sin(phi), r0 * (1 - math.cos(phi)), phi])
        truth = compose(truth, d_true)
        dist = math.hypot(d_true[0], d_true[1]) * (1 + scale_err)
        head = d_true[2] + heading_drift * dt + rng.normal(0, 1e-4)
        odom = compose(odom, np.array([dist * math.cos(head / 2), dist * math.sin(head / 2), head]))
        clock.advance(dt)
        utime = clock.utime()
        hist.append((utime, truth.copy()))
        st = lcmtypes.robot_state_t()
        st.utime, st.robot_id = utime, 1
        st.x_m, st.y_m, st.theta_rad = (float(x) for x in odom)
        st.v_mps, st.omega_radps = v, v / r0
        bus.publish(channels.channel("STATE", 1), st)
        bus.drain(0.0)
        cam_on = (t % gap_period_s) < gap_period_s - gap_len_s
        if cam_on and t >= next_fix and len(hist) > 2:
            next_fix = t + fix_every_s
            lag = int(round(latency_s / dt))
            tf, true_f = hist[max(0, len(hist) - 1 - lag)]
            R, C = rig.camera_pose(true_f)
            if t >= next_render:                         # full pipeline on a rendered frame
                next_render = t + render_every_s
                img = render(target, intr, Pose(R, C), blur_sigma=0.7, noise_sigma=2.0, rng=rng)
                ok, buf = cv2.imencode(".png", img)
                fr = lcmtypes.camera_frame_t()
                fr.utime, fr.robot_id, fr.camera_id = tf, 1, "cam0"
                fr.intrinsics_id, fr.format = intr.id, "png"
                fr.width_px, fr.height_px = img.shape[1], img.shape[0]
                fr.data = buf.tobytes()
                fr.nbytes = len(fr.data)
                before = core.tracks[1].poses_ok
                bus.publish(channels.channel("CAMERA_FRAME", 1), fr)
                core.poll(0.0)
                rendered += 1
                rendered_ok += core.tracks[1].poses_ok - before
            else:
                px = intr.project((W - C) @ R.T)
                px = px + rng.normal(0, pixel_noise, px.shape)
                inside = np.all(np.isfinite(px), axis=1) & (px[:, 0] > 5) & (px[:, 0] < 635) & \
                    (px[:, 1] > 5) & (px[:, 1] < 475)
                lab_ids = ids[inside]
                nfix += 1
                if outlier_every and nfix % outlier_every == 0:
                    # wrong identification: the board's 180-degree twin labelling only
                    c, j = lab_ids // 100, lab_ids % 100
                    lab_ids = c * 100 + (j - 1 + 6) % 12 + 1
                    outliers += 1
                if inside.sum() >= 4:
                    core.process_observation(core.tracks[1], tf, [(px[inside], lab_ids)], intr)
        f = core.tracks[1].filt
        oworld = compose(odom_to_world, odom)
        log["t"].append(t)
        log["fused_err"].append(math.hypot(*(f.x[:2] - truth[:2])))
        log["fused_dth"].append(abs(wrap(f.x[2] - truth[2])))
        log["odom_err"].append(math.hypot(*(oworld[:2] - truth[:2])))
        log["cam_on"].append(cam_on)
    f = core.tracks[1].filt
    out = {k: np.array(v) for k, v in log.items()}
    out.update(camera_updates=f.camera_updates, camera_rejected=f.camera_rejected,
               outliers=outliers, rendered=rendered, rendered_ok=rendered_ok,
               fused_msgs=len(fused), last_fused=fused[-1] if fused else None)
    return out


def summary(r):
    t, fe, oe, on = r["t"], r["fused_err"], r["odom_err"], r["cam_on"]
    late = t > 20
    return {
        "fused_max_m": float(fe[late].max()),
        "fused_rms_cam_on_m": float(np.sqrt(np.mean(fe[late & on] ** 2))),
        "fused_heading_max_deg": float(np.degrees(r["fused_dth"][late].max())),
        "odom_err_end_m": float(oe[-1]),
        "odom_err_max_m": float(oe.max()),
        "fused_max_first_100s_m": float(fe[late & (t < 100)].max()),
        "fused_max_last_100s_m": float(fe[t > t[-1] - 100].max()),
        "camera_updates": r["camera_updates"], "camera_rejected": r["camera_rejected"],
        "outliers_injected": r["outliers"], "rendered": r["rendered"],
        "rendered_ok": r["rendered_ok"],
    }


if __name__ == "__main__":
    for k, v in summary(run()).items():
        print(f"{k:28s} {v:.4f}" if isinstance(v, float) else f"{k:28s} {v}")
