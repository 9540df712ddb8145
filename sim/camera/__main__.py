"""``python -m sim.camera``: render synthetic camera images, or publish them over LCM.

    python -m sim.camera render --pose -132.9,-1493.7,1549.3,0.0604,0.6932,-0.7182 --out f.png
    python -m sim.camera render --thesis-pose 2.5:1 --blur 0.7 --noise 2 --out f.png
    python -m sim.camera render --target checker --squares 9x7 --square-mm 30 \\
        --pose 100,80,600,0,0,-1 --out c.png
    python -m sim.camera publish --robot-id 1 --lcm-url "udpm://239.255.76.67:7667?ttl=0" --rate 5
    python -m sim.camera tables --trials 20     # Ch. 3.2 analysis from rendered images
"""
from __future__ import annotations

import argparse
import json
import sys

import cv2

from mrobot_common.daemon import EXIT_CODES_HELP, ConfigError, run_main

EPILOG = EXIT_CODES_HELP + """

--pose X,Y,Z,DX,DY,DZ[,ROLL]: camera centre [mm, board frame] and optical-axis direction
(roll 0 = image x axis horizontal).  --thesis-pose D:G: Tables 3.1-3.5, distance D m,
row of landmark group starting at G (1..12).  --robot-pose X,Y,THETA [m, rad]: robot on
the floor, camera through the rig (default rig, or --rig FILE)."""


def _floats(text, name, n=None):
    try:
        v = [float(x) for x in text.split(",")]
    except ValueError:
        raise ConfigError(f"{name}: expected comma-separated numbers, got {text!r}") from None
    if n is not None and len(v) not in (n if isinstance(n, tuple) else (n,)):
        raise ConfigError(f"{name}: expected {n} numbers, got {len(v)}")
    return v


def load_intrinsics(spec):
    from host.localizer import intrinsics as im
    if spec in (None, "thesis"):
        return im.THESIS_INTRINSICS
    try:
        return im.load(spec)
    except im.IntrinsicsError as e:
        raise ConfigError(str(e)) from None


def load_rig(path):
    from host.localizer.fusion import Rig, load_rig as _load
    if not path:
        return Rig()
    try:
        return _load(path)
    except (OSError, ValueError) as e:
        raise ConfigError(f"--rig: {e}") from None


def pose_from_args(a):
    from sim.camera.render import Pose, pose_from_axis
    given = [x for x in (a.pose, a.thesis_pose, a.robot_pose) if x]
    if len(given) != 1:
        raise ConfigError("give exactly one of --pose, --thesis-pose, --robot-pose")
    if a.pose:
        v = _floats(a.pose, "--pose", (6, 7))
        return pose_from_axis(v[:3], v[3:6], v[6] if len(v) == 7 else 0.0)
    if a.thesis_pose:
        from host.localizer import thesis_data
        try:
            d, g = a.thesis_pose.split(":")
            row = thesis_data.POSES[float(d)][int(g) - 1]
        except (ValueError, KeyError, IndexError):
            raise ConfigError(f"--thesis-pose: expected D:G with D in {thesis_data.DISTANCES} "
                              f"and G in 1..12, got {a.thesis_pose!r}") from None
        return pose_from_axis(row[1], row[2])
    v = _floats(a.robot_pose, "--robot-pose", 3)
    R, C = load_rig(a.rig).camera_pose(v)
    return Pose(R=R, C=C)


def target_from_args(a):
    from sim.camera.render import board_target, checkerboard_target
    if a.target == "board":
        return board_target()
    try:
        cols, rows = (int(x) for x in a.squares.lower().split("x"))
    except ValueError:
        raise ConfigError(f"--squares: expected COLSxROWS, got {a.squares!r}") from None
    return checkerboard_target((cols, rows), a.square_mm)


def _add_render_args(p):
    p.add_argument("--pose", help="X,Y,Z,DX,DY,DZ[,ROLL_DEG] camera centre mm + axis")
    p.add_argument("--thesis-pose", help="D:G pose of Tables 3.1-3.5")
    p.add_argument("--robot-pose", help="X,Y,THETA robot pose on the floor (through --rig)")
    p.add_argument("--rig", help="rig JSON (see docs/localizer.md)")
    p.add_argument("--intrinsics", default="thesis", help="intrinsics JSON or 'thesis'")
    p.add_argument("--target", choices=("board", "checker"), default="board")
    p.add_argument("--squares", default="9x7", help="checker squares COLSxROWS (--target checker)")
    p.add_argument("--square-mm", type=float, default=30.0)
    p.add_argument("--blur", type=float, default=0.0, help="Gaussian blur sigma [px]")
    p.add_argument("--noise", type=float, default=0.0, help="Gaussian noise sigma [grey levels]")
    p.add_argument("--seed", type=int, default=None)


def cmd_render(a):
    from sim.camera.render import project_world, render
    intr = load_intrinsics(a.intrinsics)
    pose = pose_from_args(a)
    img = render(target_from_args(a), intr, pose, blur_sigma=a.blur, noise_sigma=a.noise, rng=a.seed)
    ok = cv2.imwrite(a.out, img, [cv2.IMWRITE_JPEG_QUALITY, a.quality])
    if not ok:
        raise OSError(f"cannot write {a.out} (unknown extension or unwritable path)")
    if a.truth:
        from host.localizer.board import THESIS_BOARD as B
        ids = B.marker_ids()
        px = project_world(intr, pose, B.world(ids))
        with open(a.truth, "w") as f:
            json.dump({"rotation": pose.R.tolist(), "position_mm": pose.C.tolist(),
                       "landmarks": {str(i): p.tolist() for i, p in zip(ids, px)}}, f, indent=1)
    print(f"wrote {a.out} ({img.shape[1]}x{img.shape[0]})")
    return 0


def build_parser():
    p = argparse.ArgumentParser(prog="python -m sim.camera", description=__doc__, epilog=EPILOG,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="command", metavar="<command>")
    r = sub.add_parser("render", help="render one image to a file", epilog=EPILOG,
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    _add_render_args(r)
    r.add_argument("--out", required=True, help="output .png or .jpg")
    r.add_argument("--quality", type=int, default=95, help="JPEG quality")
    r.add_argument("--truth", help="also write the true pose and landmark pixels as JSON")
    r.set_defaults(func=cmd_render)
    from sim.camera import error_provider, publish
    publish.register(sub)
    error_provider.register(sub)
    return p


def main(argv=None) -> int:
    p = build_parser()
    a = p.parse_args(argv)
    if not getattr(a, "func", None):
        p.print_help()
        return 2
    return run_main(lambda: a.func(a))


if __name__ == "__main__":
    sys.exit(main())
