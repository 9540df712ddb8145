"""The vision window: the latest frame of each robot's camera (``R<id>_CAMERA_FRAME``),
kept as JPEG for the page's MJPEG stream (``/video/<id>.mjpeg``).

JPEG frames are passed on as they are; PNG frames are re-encoded once (OpenCV). A frame
that does not decode is dropped and counted.
"""
from __future__ import annotations

from mrobot_common import channels


class CameraView:
    def __init__(self, bus, clock):
        self.clock = clock
        self.frames: dict[int, dict] = {}
        self.bad = 0
        bus.subscribe(channels.get("CAMERA_FRAME").regex(), self._on_frame)

    def _on_frame(self, ch, m):
        entry = channels.lookup(ch)
        rid = entry[1] if entry else None
        if rid is None or rid != m.robot_id or not m.data:
            self.bad += 1
            return
        data = bytes(m.data)
        if m.format.lower() in ("jpeg", "jpg"):
            if not data.startswith(b"\xff\xd8"):
                self.bad += 1
                return
        else:
            data = self._to_jpeg(data)
            if data is None:
                self.bad += 1
                return
        f = self.frames.setdefault(rid, {"n": 0})
        f.update(jpeg=data, width=m.width_px, height=m.height_px, utime=m.utime,
                 camera=m.camera_id, seen=self.clock.monotonic())
        f["n"] += 1

    @staticmethod
    def _to_jpeg(data: bytes):
        import cv2
        import numpy as np
        img = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED)
        if img is None:
            return None
        ok, buf = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, 85])
        return buf.tobytes() if ok else None

    def latest(self, rid: int):
        return self.frames.get(rid)

    def snapshot(self) -> dict:
        now = self.clock.monotonic()
        return {str(r): {"frames": f["n"], "width": f["width"], "height": f["height"],
                         "age": round(now - f["seen"], 2), "camera": f["camera"]}
                for r, f in sorted(self.frames.items())}
