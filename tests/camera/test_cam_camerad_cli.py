"""onboard.camerad over memq:// from a folder of rendered images; CLIs of sim.camera,
host.localizer detect/daemon."""
import json
import subprocess
import sys

import cv2
import lcm
import numpy as np

import lcmtypes
from mrobot_common import channels
from mrobot_common.daemon import FakeClock
from mrobot_common.lcmbus import Bus
from host.localizer.daemon import LocalizerCore
from host.localizer.fusion import Rig
from host.localizer.intrinsics import THESIS_INTRINSICS as I
from onboard import camerad
from sim.camera.render import Pose, board_target, render


def test_camerad_folder_to_localizer(tmp_path):
    rig = Rig()
    poses = [(1.5, 0.0, np.pi / 2), (0.0, 1.5, np.pi), (-1.06, -1.06, -np.pi / 4)]
    imgs = []
    for k, p in enumerate(poses):
        R, C = rig.camera_pose(p)
        img = render(board_target(), I, Pose(R, C), blur_sigma=0.7, noise_sigma=2, rng=k)
        cv2.imwrite(str(tmp_path / f"f{k}.png"), img)
        imgs.append(img)
    (tmp_path / "zz_corrupt.png").write_bytes(b"not an image")
    (tmp_path / "notes.txt").write_text("ignored")
    lc = lcm.LCM("memq://")
    clock = FakeClock()
    got = []
    sub = Bus(lc)
    sub.subscribe(channels.channel("CAMERA_FRAME", 4), lambda ch, m: got.append(m), lcmtypes.camera_frame_t)
    args = camerad.build_parser().parse_args(["--robot-id", "4", "--source", str(tmp_path),
                                              "--fps", "200", "--format", "png", "--intrinsics-id",
                                              I.id])
    assert camerad.run(args, lc=lc) == 0
    sub.drain(0.0)
    assert len(got) == 3                                  # the corrupt file was skipped
    for m, img in zip(got, imgs):
        assert m.format == "png" and m.nbytes == len(m.data) and m.width_px == 640
        dec = cv2.imdecode(np.frombuffer(m.data, np.uint8), cv2.IMREAD_UNCHANGED)
        assert np.array_equal(dec, img)
    # the localiser turns each frame into a camera pose matching the rig pose
    bus = Bus(lc, clock.monotonic, clock.utime)
    core = LocalizerCore(bus, clock, robot_ids=[4])
    poses_out = []
    bus.subscribe(channels.channel("CAMERA_POSE", 4), lambda ch, m: poses_out.append(m),
                  lcmtypes.camera_pose_t)
    tr = core.track(4)
    for m, p in zip(got, poses):
        tr.filt.x = None                                  # no prior: each frame on its own
        tr.last_cam = None
        sol = core.process_frame(tr, m)
        assert sol is not None and sol.ok
        z, herr, _ = rig.robot_pose(sol.rotation, sol.position)
        assert np.hypot(*(z[:2] - p[:2])) < 0.03 and abs(herr) < 0.05
    assert tr.ident_by["checker"] == 3                     # the checkerboard fixed every labelling
    bus.drain(0.0)
    assert len(poses_out) == 3 and all(m.ok for m in poses_out)


def test_camerad_bad_source_exit_codes(tmp_path, py_env, repo_root):
    r = subprocess.run([sys.executable, "-m", "onboard.camerad", "--robot-id", "1", "--source",
                        str(tmp_path), "--lcm-url", "memq://"], capture_output=True, text=True,
                       env=py_env, cwd=repo_root, timeout=60)
    assert r.returncode == 2 and "no images" in r.stderr
    r = subprocess.run([sys.executable, "-m", "onboard.camerad", "--robot-id", "1", "--source",
                        str(tmp_path / "missing.avi"), "--lcm-url", "memq://"],
                       capture_output=True, text=True, env=py_env, cwd=repo_root, timeout=60)
    assert r.returncode == 1 and "cannot open" in r.stderr
    r = subprocess.run([sys.executable, "-m", "onboard.camerad", "--help"], capture_output=True,
                       text=True, env=py_env, cwd=repo_root, timeout=60)
    assert r.returncode == 0 and "exit codes" in r.stdout


def test_render_and_detect_cli(tmp_path, py_env, repo_root):
    out, truth = tmp_path / "b.png", tmp_path / "t.json"
    r = subprocess.run([sys.executable, "-m", "sim.camera", "render", "--thesis-pose", "2.5:3",
                        "--blur", "0.7", "--noise", "2", "--seed", "1", "--out", str(out),
                        "--truth", str(truth)], capture_output=True, text=True, env=py_env,
                       cwd=repo_root, timeout=60)
    assert r.returncode == 0, r.stderr
    r = subprocess.run([sys.executable, "-m", "host.localizer", "detect", "--json", str(out)],
                       capture_output=True, text=True, env=py_env, cwd=repo_root, timeout=60)
    assert r.returncode == 0, r.stderr
    rec = json.loads(r.stdout)[0]
    assert len(rec["landmarks"]) == 36
    t = json.loads(truth.read_text())["landmarks"]
    # the asymmetric checkerboard fixes the labelling from this one image
    assert rec["resolved_by"] == "checker" and not rec["ambiguous"]
    assert max(np.hypot(*np.subtract(p, t[l])) for l, p in rec["landmarks"].items()) < 0.3
    r = subprocess.run([sys.executable, "-m", "sim.camera", "render", "--pose", "1,2", "--out",
                        str(out)], capture_output=True, text=True, env=py_env, cwd=repo_root, timeout=60)
    assert r.returncode == 2 and "--pose" in r.stderr


def test_daemon_help_and_config_errors(tmp_path, py_env, repo_root):
    r = subprocess.run([sys.executable, "-m", "host.localizer", "daemon", "--help"],
                       capture_output=True, text=True, env=py_env, cwd=repo_root, timeout=60)
    assert r.returncode == 0 and "exit codes" in r.stdout and "CAMERA_FRAME" in r.stdout
    bad = tmp_path / "rig.json"
    bad.write_text('{"mount_yaw_deg": "left"}')
    r = subprocess.run([sys.executable, "-m", "host.localizer.daemon", "--rig", str(bad),
                        "--lcm-url", "memq://"], capture_output=True, text=True, env=py_env,
                       cwd=repo_root, timeout=60)
    assert r.returncode == 2 and "mount_yaw_deg" in r.stderr
    r = subprocess.run([sys.executable, "-m", "host.localizer.daemon", "--intrinsics",
                        str(tmp_path / "none.json"), "--lcm-url", "memq://"], capture_output=True,
                       text=True, env=py_env, cwd=repo_root, timeout=60)
    assert r.returncode == 2 and "none.json" in r.stderr


def test_daemon_survives_garbage_frames():
    lc = lcm.LCM("memq://")
    clock = FakeClock()
    bus = Bus(lc, clock.monotonic, clock.utime)
    core = LocalizerCore(bus, clock, robot_ids=[2])
    out = []
    bus.subscribe(channels.channel("CAMERA_POSE", 2), lambda ch, m: out.append(m), lcmtypes.camera_pose_t)
    m = lcmtypes.camera_frame_t()
    m.format, m.data, m.nbytes = "jpeg", b"\xff\xd8garbage", 9
    bus.publish(channels.channel("CAMERA_FRAME", 2), m)
    lc.publish(channels.channel("CAMERA_FRAME", 2), b"not lcm at all")
    blank = cv2.imencode(".png", np.full((480, 640), 200, np.uint8))[1].tobytes()
    core.poll(0.0)
    m2 = lcmtypes.camera_frame_t()
    m2.format, m2.data, m2.nbytes = "png", blank, len(blank)
    bus.publish(channels.channel("CAMERA_FRAME", 2), m2)
    core.poll(0.0)
    bus.drain(0.0)
    assert len(out) == 2 and not any(p.ok for p in out)
    assert "decode" in out[0].error and "identification" in out[1].error
    assert bus.stats(channels.channel("CAMERA_FRAME", 2)).decode_errors == 1


def test_daemon_loop_over_memq():
    """The daemon body (argument parsing, select loop) turns a frame + states into outputs."""
    from host.localizer import daemon
    lc = lcm.LCM("memq://")
    bus = Bus(lc)
    fused, poses, marks = [], [], []
    bus.subscribe(channels.channel("FUSED_POSE", 5), lambda ch, m: fused.append(m), lcmtypes.fused_pose_t)
    bus.subscribe(channels.channel("CAMERA_POSE", 5), lambda ch, m: poses.append(m), lcmtypes.camera_pose_t)
    bus.subscribe(channels.channel("LANDMARKS", 5), lambda ch, m: marks.append(m), lcmtypes.landmark_obs_t)
    args = daemon.build_parser().parse_args(["--robot-id", "5", "--initial-pose", "1.5,0,1.5708"])
    rig = Rig()
    R, C = rig.camera_pose((1.5, 0.0, np.pi / 2))
    img = render(board_target(), I, Pose(R, C), blur_sigma=0.7, noise_sigma=2, rng=0)
    fr = lcmtypes.camera_frame_t()
    fr.utime, fr.robot_id, fr.format = 1_700_000_000_050_000, 5, "jpeg"
    fr.data = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, 95])[1].tobytes()
    fr.nbytes = len(fr.data)
    sent = []

    def feed_then_check():
        # called by the loop before each iteration: publish once the daemon has subscribed
        if not sent:
            for k, t in enumerate((1_700_000_000_000_000, 1_700_000_000_100_000)):
                st = lcmtypes.robot_state_t()
                st.utime, st.robot_id = t, 5
                st.x_m = 0.01 * k
                bus.publish(channels.channel("STATE", 5), st)
                if k == 0:
                    bus.publish(channels.channel("CAMERA_FRAME", 5), fr)
            sent.append(1)
        if poses and len(sent) == 1:             # after the fix: one more odometry step
            st = lcmtypes.robot_state_t()
            st.utime, st.robot_id, st.x_m = 1_700_000_000_200_000, 5, 0.02
            bus.publish(channels.channel("STATE", 5), st)
            sent.append(2)
        return len(sent) == 2 and len(fused) >= 3
    rc = daemon._body(args, lc=lc, until=feed_then_check)
    assert rc == 0
    assert poses[0].ok and poses[0].n_landmarks == 36
    assert marks and marks[0].n == 36 and len(marks[0].u_px) == 36
    assert np.linalg.norm(np.array(poses[0].position_m) - C / 1000.0) < 0.02
    assert fused[-1].camera_updates == 1 and abs(fused[-1].x_m - 1.5) < 0.05
