"""Camera calibration from checkerboard images (OpenCV), written in the thesis's terms.

    python -m host.localizer calibrate --squares 9x7 --square-mm 30 --out cam.json img/*.png

Corners: ``cv2.findChessboardCorners`` then ``cv2.cornerSubPix``; intrinsics:
``cv2.calibrateCameraExtended`` with zero skew and, by default, kc5 = k3 = 0 as in the
thesis (Sec. 3.2.1).  The file holds fc, cc, alpha_c, kc and their uncertainties
``fc_error``, ``cc_error``, ``kc_error``: three times OpenCV's standard deviations, the
convention of the Caltech toolbox the thesis used.
"""
from __future__ import annotations

import argparse
import glob
import sys
from dataclasses import dataclass

import cv2
import numpy as np

from host.localizer import intrinsics as intrinsics_mod
from mrobot_common import cliargs

__all__ = ["find_corners", "calibrate", "CalibrationResult", "object_points"]

SUBPIX_CRITERIA = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_MAX_ITER, 50, 1e-4)


def object_points(pattern, square_mm):
    """Inner corners (OpenCV order) on Z = 0, corner (0, 0) at (square, square)."""
    nc, nr = pattern
    return np.array([[(i + 1) * square_mm, (j + 1) * square_mm, 0.0]
                     for j in range(nr) for i in range(nc)], np.float32)


def find_corners(gray, pattern, subpix_win: int = 5):
    """Subpixel inner corners [n, 2] or None if the pattern is not found."""
    if gray.ndim == 3:
        gray = cv2.cvtColor(gray, cv2.COLOR_BGR2GRAY)
    flags = cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE
    found, corners = cv2.findChessboardCorners(gray, tuple(pattern), flags=flags)
    if not found:
        return None
    corners = cv2.cornerSubPix(gray, corners, (subpix_win, subpix_win), (-1, -1), SUBPIX_CRITERIA)
    return corners.reshape(-1, 2).astype(np.float64)


@dataclass
class CalibrationResult:
    intrinsics: intrinsics_mod.Intrinsics
    rms_px: float
    per_view_px: np.ndarray
    used: list
    skipped: list


def calibrate(images, pattern, square_mm, *, fix_k3=True, intr_id="", names=None):
    """Calibrate from grey images; returns :class:`CalibrationResult`. ValueError if < 3 views."""
    names = names or [f"image {i}" for i in range(len(images))]
    obj = object_points(pattern, square_mm)
    objs, imgs, used, skipped = [], [], [], []
    size = None
    for img, name in zip(images, names):
        if img is None:
            skipped.append((name, "unreadable"))
            continue
        if size is None:
            size = img.shape[1], img.shape[0]
        elif (img.shape[1], img.shape[0]) != size:
            skipped.append((name, f"size {img.shape[1]}x{img.shape[0]} differs from {size}"))
            continue
        c = find_corners(img, pattern)
        if c is None:
            skipped.append((name, "checkerboard not found"))
            continue
        objs.append(obj)
        imgs.append(c.astype(np.float32).reshape(-1, 1, 2))
        used.append(name)
    if len(objs) < 3:
        raise ValueError(f"need at least 3 views with the checkerboard, got {len(objs)}")
    flags = cv2.CALIB_FIX_K3 if fix_k3 else 0
    w, h = size
    K0 = np.array([[w, 0, w / 2], [0, w, h / 2], [0, 0, 1]], float)
    rms, K, dist, _, _, std_in, _, per_view = cv2.calibrateCameraExtended(
        objs, imgs, size, K0, np.zeros(5), flags=flags)
    std = np.asarray(std_in, float).reshape(-1)
    dist = np.asarray(dist, float).reshape(-1)[:5]
    kc_err = np.zeros(5)
    kc_err[:5] = 3 * std[4:9]
    intr = intrinsics_mod.Intrinsics(
        fc=(K[0, 0], K[1, 1]), cc=(K[0, 2], K[1, 2]), alpha_c=0.0, kc=tuple(dist),
        width=w, height=h, fc_error=tuple(3 * std[0:2]), cc_error=tuple(3 * std[2:4]),
        alpha_c_error=0.0, kc_error=tuple(kc_err), id=intr_id)
    return CalibrationResult(intr, float(rms), np.asarray(per_view).reshape(-1), used, skipped)


# -------------------------------------------------------------------- CLI
def _add_args(p):
    p.add_argument("images", nargs="+", help="image files or glob patterns")
    p.add_argument("--squares", default="9x7", help="checker squares COLSxROWS (default %(default)s)")
    p.add_argument("--square-mm", type=cliargs.positive_float, required=True,
                   help="square size [mm, > 0]")
    p.add_argument("--out", required=True, help="intrinsics JSON to write")
    p.add_argument("--id", default="", help="intrinsics id stored in the file")
    p.add_argument("--free-k3", action="store_true", help="estimate kc5 (k3) too")


def _run(a) -> int:
    try:
        cols, rows = (int(x) for x in a.squares.lower().split("x"))
    except ValueError:
        print(f"error: --squares: expected COLSxROWS, got {a.squares!r}", file=sys.stderr)
        return 2
    if cols < 3 or rows < 3 or a.square_mm <= 0:
        print("error: --squares needs at least 3x3 squares and --square-mm > 0", file=sys.stderr)
        return 2
    files = []
    for pat in a.images:
        hits = sorted(glob.glob(pat))
        files.extend(hits if hits else [pat])
    imgs = [cv2.imread(f, cv2.IMREAD_GRAYSCALE) for f in files]
    try:
        res = calibrate(imgs, (cols - 1, rows - 1), a.square_mm, fix_k3=not a.free_k3,
                        intr_id=a.id, names=files)
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        return 1
    intrinsics_mod.save(res.intrinsics, a.out)
    i = res.intrinsics
    print(f"views used {len(res.used)}, skipped {len(res.skipped)}; RMS reprojection {res.rms_px:.3f} px")
    for name, why in res.skipped:
        print(f"  skipped {name}: {why}")
    print(f"fc = [{i.fc[0]:.4f}, {i.fc[1]:.4f}] +/- [{i.fc_error[0]:.4f}, {i.fc_error[1]:.4f}]")
    print(f"cc = [{i.cc[0]:.4f}, {i.cc[1]:.4f}] +/- [{i.cc_error[0]:.4f}, {i.cc_error[1]:.4f}]")
    print("kc = [" + ", ".join(f"{k:.4f}" for k in i.kc) + "] +/- ["
          + ", ".join(f"{k:.4f}" for k in i.kc_error) + "]")
    print(f"wrote {a.out}")
    return 0


def register(subparsers):
    p = subparsers.add_parser("calibrate", help="calibrate a camera from checkerboard images",
                              description=__doc__,
                              epilog="exit codes: 0 written, 1 too few usable views, 2 usage error",
                              formatter_class=argparse.RawDescriptionHelpFormatter)
    _add_args(p)
    p.set_defaults(func=_run)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m host.localizer.calibrate", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    _add_args(p)
    return _run(p.parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
