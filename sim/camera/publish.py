"""``python -m sim.camera publish``: a simulated onboard camera.

Follows ``SIM_GROUND_TRUTH`` (or a fixed ``--robot-pose``) for robot ``--robot-id``,
renders the landmark board through the rig at ``--rate`` Hz and publishes
``R<id>_CAMERA_FRAME`` (camera_frame_t, JPEG or PNG), stamped with the ground-truth time.
With ``--layout`` it renders instead what the RMMT cart's camera sees in that data centre
(floor tiles, racks, walls, the ceiling board; :mod:`sim.camera.cartview`) from the cart
towed ``--cart-offset`` m along the robot's heading.
"""
from __future__ import annotations

import argparse
import logging
import math

import cv2
import numpy as np

import lcmtypes
from mrobot_common import channels
from mrobot_common.daemon import EXIT_CODES_HELP, Clock, ConfigError, Loop, setup_logging
from mrobot_common.lcmbus import Bus, add_lcm_args, open_lcm

log = logging.getLogger("sim.camera.publish")


class CameraSim:
    def __init__(self, bus: Bus, robot_id: int, intr, rig, fmt="jpeg", quality=90, blur=0.7,
                 noise=2.0, seed=None, fixed_pose=None, clock: Clock | None = None,
                 cartview=None, cart_offset_m: float = -0.75):
        from sim.camera.render import board_target
        self.bus, self.robot_id, self.intr, self.rig = bus, robot_id, intr, rig
        self.fmt, self.quality, self.blur, self.noise = fmt, quality, blur, noise
        self.rng = np.random.default_rng(seed)
        self.target = board_target()
        self.clock = clock or Clock()
        self.pose, self.pose_utime = fixed_pose, None
        self.published = 0
        self.cartview, self.cart_offset_m = cartview, cart_offset_m
        if fixed_pose is None:
            bus.subscribe(channels.channel("SIM_GROUND_TRUTH"), self.on_truth,
                          lcmtypes.sim_ground_truth_t)

    def on_truth(self, ch, m):
        for i in range(m.n):
            if m.robot_id[i] == self.robot_id:
                self.pose = (m.x_m[i], m.y_m[i], m.theta_rad[i])
                self.pose_utime = int(m.utime)

    def frame(self):
        """Render and encode the current view; None if no pose yet."""
        from sim.camera.render import Pose, render
        if self.pose is None:
            return None
        if self.cartview is not None:
            x, y, th = self.pose
            d = self.cart_offset_m
            img = self.cartview.render((x + d * math.cos(th), y + d * math.sin(th), th))
        else:
            R, C = self.rig.camera_pose(self.pose)
            img = render(self.target, self.intr, Pose(R, C), blur_sigma=self.blur,
                         noise_sigma=self.noise, rng=self.rng)
        ext, params = (".png", []) if self.fmt == "png" else (".jpg", [cv2.IMWRITE_JPEG_QUALITY, self.quality])
        ok, buf = cv2.imencode(ext, img, params)
        m = lcmtypes.camera_frame_t()
        m.utime = self.pose_utime or self.clock.utime()
        m.robot_id, m.intrinsics_id = self.robot_id, self.intr.id
        m.camera_id = "cart0" if self.cartview is not None else "sim0"
        m.format, m.width_px, m.height_px = self.fmt, img.shape[1], img.shape[0]
        m.data = buf.tobytes()
        m.nbytes = len(m.data)
        return m

    def tick(self):
        m = self.frame()
        if m is not None:
            self.bus.publish(channels.channel("CAMERA_FRAME", self.robot_id), m)
            self.published += 1


def register(sub):
    p = sub.add_parser("publish", help="publish rendered frames following the ground truth",
                       description=__doc__, epilog=EXIT_CODES_HELP,
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--robot-id", type=int, required=True)
    p.add_argument("--rate", type=float, default=5.0, help="frames per second")
    p.add_argument("--format", choices=("jpeg", "png"), default="jpeg")
    p.add_argument("--quality", type=int, default=90)
    p.add_argument("--intrinsics", default="thesis")
    p.add_argument("--rig", default=None)
    p.add_argument("--robot-pose", default=None, help="fixed X,Y,THETA instead of the ground truth")
    p.add_argument("--blur", type=float, default=0.7)
    p.add_argument("--noise", type=float, default=2.0)
    p.add_argument("--seed", type=int, default=None)
    p.add_argument("--layout", default=None, metavar="FILE.layout",
                   help="render what the RMMT cart's camera sees in this data centre instead of "
                        "the landmark board")
    p.add_argument("--cart-offset", type=float, default=-0.75, metavar="M",
                   help="--layout: the cart's centre along the robot's heading (default "
                        "%(default)s: towed behind, as rmmt_daq's --cart-offset)")
    p.add_argument("--count", type=int, default=0, help="stop after this many frames (0 = run)")
    add_lcm_args(p)
    p.add_argument("-v", "--verbose", action="count", default=0)
    p.set_defaults(func=_body)


def _body(a):
    from sim.camera.__main__ import _floats, load_intrinsics, load_rig
    setup_logging(a.verbose, "sim.camera")
    if a.rate <= 0:
        raise ConfigError("--rate: must be positive")
    intr, rig = load_intrinsics(a.intrinsics), load_rig(a.rig)
    fixed = _floats(a.robot_pose, "--robot-pose", 3) if a.robot_pose else None
    channels.check_robot_id(a.robot_id)
    bus = Bus(open_lcm(a.lcm_url, a.lcm_recv_buf))
    view = None
    if a.layout:
        from mrobot_common import layout as layout_mod
        from sim.camera.cartview import CartView
        try:
            view = CartView(layout_mod.load(a.layout), board_xyz=rig.board_xyz_m)
        except (OSError, ValueError) as e:
            raise ConfigError(f"--layout: {e}") from None
    cam = CameraSim(bus, a.robot_id, intr, rig, a.format, a.quality, a.blur, a.noise, a.seed, fixed,
                    cartview=view, cart_offset_m=a.cart_offset)
    loop = Loop()
    loop.add_reader(bus.fileno(), lambda: bus.drain(0.0))

    def tick():
        cam.tick()
        if a.count and cam.published >= a.count:
            loop.stop("count reached")
    loop.call_every(1.0 / a.rate, tick, first_delay=0.0)
    loop.install_signal_handlers()
    try:
        loop.run()
    finally:
        loop.close()
    return 0
