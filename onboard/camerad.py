"""Camera daemon: captures with OpenCV and publishes ``R<id>_CAMERA_FRAME`` (camera_frame_t).

    python -m onboard.camerad --robot-id 1 --source /dev/video0 --fps 10
    python -m onboard.camerad --robot-id 1 --source run.mp4 --format png
    python -m onboard.camerad --robot-id 1 --source frames/ --fps 2 --loop

``--source``: a device path or index (``/dev/video0``, ``0``), a stream URL or video file
(anything ``cv2.VideoCapture`` opens), or a folder of images (.png/.jpg/.jpeg/.bmp,
sorted by name).  Frames are stamped with the capture time and encoded as JPEG or PNG.
A frame that cannot be read or encoded is counted and skipped; a source that ends stops
the daemon (exit 0), unless ``--loop`` (folders and files) starts it again.
"""
from __future__ import annotations

import argparse
import logging
import os
import sys

import cv2
import numpy as np

import lcmtypes
from mrobot_common import channels
from mrobot_common.daemon import (EXIT_CODES_HELP, Clock, ConfigError, LinkError, Loop, run_main,
                           setup_logging)
from mrobot_common.lcmbus import Bus, add_lcm_args, open_lcm

log = logging.getLogger("onboard.camerad")
IMAGE_EXT = (".png", ".jpg", ".jpeg", ".bmp", ".pgm", ".ppm", ".tif", ".tiff")


class FolderSource:
    def __init__(self, path, loop=False):
        self.files = sorted(os.path.join(path, f) for f in os.listdir(path)
                            if f.lower().endswith(IMAGE_EXT))
        if not self.files:
            raise ConfigError(f"--source: no images in folder {path}")
        self.loop, self.i = loop, 0

    def read(self):
        """(ok, image or None); ok False = end of source."""
        if self.i >= len(self.files):
            if not self.loop:
                return False, None
            self.i = 0
        f = self.files[self.i]
        self.i += 1
        return True, cv2.imread(f, cv2.IMREAD_UNCHANGED)

    def close(self):
        pass


class CaptureSource:
    def __init__(self, spec, loop=False):
        arg = int(spec) if spec.isdigit() else spec
        self.cap = cv2.VideoCapture(arg)
        if not self.cap.isOpened():
            raise LinkError(f"--source: cannot open {spec!r} with OpenCV")
        self.loop = loop and not isinstance(arg, int) and os.path.isfile(spec)

    def read(self):
        ok, img = self.cap.read()
        if not ok and self.loop:
            self.cap.set(cv2.CAP_PROP_POS_FRAMES, 0)
            ok, img = self.cap.read()
        return (True, img) if ok else (False, None)

    def close(self):
        self.cap.release()


def open_source(spec: str, loop=False):
    if os.path.isdir(spec):
        return FolderSource(spec, loop)
    return CaptureSource(spec, loop)


class Camerad:
    def __init__(self, bus: Bus, source, robot_id: int, clock: Clock, fmt="jpeg", quality=90,
                 camera_id="cam0", intrinsics_id=""):
        self.bus, self.source, self.robot_id, self.clock = bus, source, robot_id, clock
        self.fmt, self.quality = fmt, quality
        self.camera_id, self.intrinsics_id = camera_id, intrinsics_id
        self.channel = channels.channel("CAMERA_FRAME", robot_id)
        self.published = 0
        self.bad_frames = 0
        self.ended = False

    def tick(self):
        t = self.clock.utime()
        ok, img = self.source.read()
        if not ok:
            self.ended = True
            return
        if img is None or not isinstance(img, np.ndarray) or img.size == 0:
            self.bad_frames += 1
            return
        if img.dtype != np.uint8:
            img = cv2.convertScaleAbs(img, alpha=255.0 / max(float(img.max()), 1.0))
        ext, params = ((".png", []) if self.fmt == "png"
                       else (".jpg", [cv2.IMWRITE_JPEG_QUALITY, self.quality]))
        ok, buf = cv2.imencode(ext, img, params)
        if not ok:
            self.bad_frames += 1
            return
        m = lcmtypes.camera_frame_t()
        m.utime, m.robot_id, m.camera_id, m.intrinsics_id = t, self.robot_id, self.camera_id, self.intrinsics_id
        m.format, m.width_px, m.height_px = self.fmt, img.shape[1], img.shape[0]
        m.data = buf.tobytes()
        m.nbytes = len(m.data)
        self.bus.publish(self.channel, m)
        self.published += 1


def build_parser():
    p = argparse.ArgumentParser(prog="python -m onboard.camerad", description=__doc__,
                                epilog=EXIT_CODES_HELP,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--robot-id", type=int, required=True)
    p.add_argument("--source", required=True, help="device, URL, video file or image folder")
    p.add_argument("--fps", type=float, default=10.0)
    p.add_argument("--format", choices=("jpeg", "png"), default="jpeg")
    p.add_argument("--quality", type=int, default=90, help="JPEG quality 1..100")
    p.add_argument("--camera-id", default="cam0")
    p.add_argument("--intrinsics-id", default="", help="key of this camera's intrinsics file")
    p.add_argument("--loop", action="store_true", help="restart a folder or video at its end")
    p.add_argument("--count", type=int, default=0, help="stop after N frames (0 = no limit)")
    add_lcm_args(p)
    p.add_argument("-v", "--verbose", action="count", default=0)
    return p


def run(a, lc=None, clock=None) -> int:
    setup_logging(a.verbose, "camerad")
    try:
        channels.check_robot_id(a.robot_id)
    except ValueError as e:
        raise ConfigError(f"--robot-id: {e}") from None
    if not a.fps > 0:
        raise ConfigError("--fps: must be positive")
    if not 1 <= a.quality <= 100:
        raise ConfigError("--quality: must be in 1..100")
    source = open_source(a.source, a.loop)
    clock = clock or Clock()
    lc = lc or open_lcm(a.lcm_url, a.lcm_recv_buf)
    bus = Bus(lc, clock.monotonic, clock.utime)
    cam = Camerad(bus, source, a.robot_id, clock, a.format, a.quality, a.camera_id, a.intrinsics_id)
    loop = Loop(clock)

    def tick():
        cam.tick()
        if cam.ended or (a.count and cam.published >= a.count):
            loop.stop("source ended" if cam.ended else "count reached")
    loop.call_every(1.0 / a.fps, tick, first_delay=0.0)
    loop.install_signal_handlers()
    try:
        loop.run()
    finally:
        loop.close()
        source.close()
    log.info("published %d frames (%d bad): %s", cam.published, cam.bad_frames, loop.stop_reason)
    return 0


def main(argv=None) -> int:
    a = build_parser().parse_args(argv)
    return run_main(lambda: run(a))


if __name__ == "__main__":
    sys.exit(main())
