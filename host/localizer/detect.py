"""Circular-marker detection with subpixel centres (OpenCV).

Pipeline for one grey image:

1. binarise dark-on-light (adaptive mean threshold, or Otsu);
2. connected components with stats (BBDT); vectorised pre-filter on area, bounding box and
   fill ratio;
3. per candidate, in a small window: an ellipse test on the component boundary (the
   Mahalanobis radius of every boundary pixel under the component's second moments is
   close to constant for an ellipse, not for a square or a merged blob), then an
   intensity-weighted centroid: weights ``clip((bg - I) / (bg - fg), 0, 1)`` over the
   component dilated by two pixels, ``bg``/``fg`` taken locally.  For a disc imaged through
   a symmetric blur this is the centroid of the imaged ellipse, free of threshold bias.

Identification (which landmark is which) is in :mod:`host.localizer.identify`.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np

from . import gn_native

__all__ = ["DetectParams", "Detections", "detect_markers", "to_gray"]


@dataclass
class DetectParams:
    threshold: str = "adaptive"     # "adaptive" or "otsu"
    block_px: int = 41              # adaptive threshold window (odd)
    offset: float = 12.0            # adaptive threshold: darker than local mean by this
    min_area_px: int = 4
    max_area_px: int = 4000
    min_fill: float = 0.30          # area / bounding-box area
    max_aspect: float = 8.0         # bounding box long / short side
    max_shape_spread: float = 0.12  # std / mean of boundary Mahalanobis radius
    min_contrast: float = 25.0      # bg - fg grey levels
    shape_test_min_area: int = 100  # ellipse test for blobs at least this large [px]


@dataclass
class Detections:
    centres: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))  # (u, v) px
    areas: np.ndarray = field(default_factory=lambda: np.zeros(0))          # weighted px
    axes: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))      # semi-axes px
    angles: np.ndarray = field(default_factory=lambda: np.zeros(0))         # rad
    contrast: np.ndarray = field(default_factory=lambda: np.zeros(0))
    n_components: int = 0          # connected components before filtering
    n_rejected_shape: int = 0

    def __len__(self):
        return len(self.centres)


def to_gray(img: np.ndarray) -> np.ndarray:
    if img.ndim == 3:
        if img.shape[2] == 4:
            return cv2.cvtColor(img, cv2.COLOR_BGRA2GRAY)
        return cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
    return img


def _binarise(gray: np.ndarray, p: DetectParams) -> np.ndarray:
    if p.threshold == "otsu":
        _, b = cv2.threshold(gray, 0, 255, cv2.THRESH_BINARY_INV | cv2.THRESH_OTSU)
        return b
    if p.threshold != "adaptive":
        raise ValueError(f"threshold: expected 'adaptive' or 'otsu', got {p.threshold!r}")
    block = p.block_px | 1
    return cv2.adaptiveThreshold(gray, 255, cv2.ADAPTIVE_THRESH_MEAN_C, cv2.THRESH_BINARY_INV,
                                 block, p.offset)


_K5 = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (5, 5))


def _gray(img) -> np.ndarray:
    gray = to_gray(np.asarray(img))
    if gray.dtype != np.uint8:
        raise ValueError(f"image must be 8-bit, got {gray.dtype}")
    return np.ascontiguousarray(gray)


def _components(binary: np.ndarray):
    """(n, labels, stats) of the 8-connected components.  BBDT explicitly: with one
    OpenCV thread the default algorithm takes ~1.4 ms on a 640x480 frame, BBDT ~0.57 ms,
    same labels (bench_detect)."""
    n, labels, stats, _ = cv2.connectedComponentsWithStatsWithAlgorithm(
        binary, 8, cv2.CV_32S, cv2.CCL_BBDT)
    return n, labels, stats


def _candidates(stats: np.ndarray, shape, p: DetectParams) -> np.ndarray:
    """Indices (into stats[1:]) of the components passing the vectorised pre-filter:
    area, aspect, fill ratio, not touching the border."""
    h, w = shape
    st = stats[1:]
    bw, bh, area = st[:, 2], st[:, 3], st[:, 4]
    long_, short = np.maximum(bw, bh), np.maximum(np.minimum(bw, bh), 1)
    keep = ((area >= p.min_area_px) & (area <= p.max_area_px) & (long_ / short <= p.max_aspect)
            & (area >= p.min_fill * bw * bh) & (bw >= 2) & (bh >= 2)
            & (st[:, 0] > 0) & (st[:, 1] > 0) & (st[:, 0] + bw < w) & (st[:, 1] + bh < h))
    return np.nonzero(keep)[0]


def detect_markers(img: np.ndarray, params: DetectParams | None = None,
                   native: bool = True) -> Detections:
    """Dark elliptical blobs in ``img`` (grey or BGR) with subpixel centres.

    native: refine the candidate blobs in the C kernel (``_detect_kernel.c``, the same
    steps) when it is available; False forces the numpy / OpenCV reference below."""
    p = params or DetectParams()
    gray = _gray(img)
    h, w = gray.shape
    n, labels, stats = _components(_binarise(gray, p))
    out = Detections(n_components=max(0, n - 1))
    if n <= 1:
        return out
    st = stats[1:]
    cand = _candidates(stats, gray.shape, p)
    fn = gn_native.kernel() if native else None
    if fn is not None:
        return _refine_native(fn, gray, labels, stats, cand, p, out)
    res = []
    g = gray.astype(np.float32)
    for ci in cand:
        x, y, bw_, bh_, _ = st[ci]
        m = int(max(3, 0.6 * max(bw_, bh_)))
        x0, y0 = max(x - m, 0), max(y - m, 0)
        x1, y1 = min(x + bw_ + m, w), min(y + bh_ + m, h)
        lab = (labels[y0:y1, x0:x1] == ci + 1).view(np.uint8)
        win = g[y0:y1, x0:x1]
        r = _refine(win, lab, p, int(st[ci, 4]))
        if r is None:
            out.n_rejected_shape += 1
            continue
        cu, cv_, wsum, ax, ang, con = r
        res.append((cu + x0, cv_ + y0, wsum, ax[0], ax[1], ang, con))
    if res:
        a = np.array(res, dtype=float)
        out.centres = a[:, :2]
        out.areas = a[:, 2]
        out.axes = a[:, 3:5]
        out.angles = a[:, 5]
        out.contrast = a[:, 6]
    return out


def _refine_native(fn, gray, labels, stats, cand, p, out):
    h, w = gray.shape
    st = np.ascontiguousarray(stats[1:], dtype=np.int32)
    ci = np.ascontiguousarray(cand, dtype=np.int32)
    labels = np.ascontiguousarray(labels, dtype=np.int32)
    prm = np.array([p.min_area_px, p.shape_test_min_area, p.max_shape_spread, p.min_contrast],
                   dtype=float)
    r = np.empty((len(ci), fn.det_layout))
    if len(ci):
        rc = fn.detect(gray.ctypes.data, h, w, gray.strides[0], labels.ctypes.data,
                       labels.strides[0] // 4, st.ctypes.data, ci.ctypes.data, len(ci),
                       prm.ctypes.data, r.ctypes.data)
        if rc != 0:
            raise MemoryError("native detector: out of memory")
    acc = r[:, 0] != 0
    out.n_rejected_shape = int(np.sum(~acc))
    a = r[acc]
    if len(a):
        out.centres = a[:, 1:3].copy()
        out.areas = a[:, 3].copy()
        out.axes = a[:, 4:6].copy()
        out.angles = a[:, 6].copy()
        out.contrast = a[:, 7].copy()
    return out


def _refine(win: np.ndarray, lab8: np.ndarray, p: DetectParams, area: int):
    if area < p.min_area_px:
        return None
    # ---- shape test on the binary component (large blobs only: small ones are left to
    # the identification's geometric checks, where pixelisation would swamp the test)
    if area >= p.shape_test_min_area:
        mb = cv2.moments(lab8, binaryImage=True)
        n = mb["m00"]
        mx, my = mb["m10"] / n, mb["m01"] / n
        sxx, syy, sxy = mb["mu20"] / n + 1 / 12, mb["mu02"] / n + 1 / 12, mb["mu11"] / n
        det = sxx * syy - sxy * sxy
        if det <= 0:
            return None
        inner = cv2.erode(lab8, None, borderType=cv2.BORDER_CONSTANT, borderValue=0)
        by, bx = np.nonzero(lab8 - inner)
        ex, ey = bx - mx, by - my
        md = np.sqrt((syy * ex * ex - 2 * sxy * ex * ey + sxx * ey * ey) / det)
        lmin = 0.5 * (sxx + syy) - np.sqrt(0.25 * (sxx - syy) ** 2 + sxy * sxy)
        tol = p.max_shape_spread + 0.35 / (2.0 * np.sqrt(max(lmin, 1e-6)))
        if md.std() / (md.mean() + 1e-9) > tol:
            return None
    # ---- intensity-weighted centroid
    region = cv2.dilate(lab8, _K5, borderType=cv2.BORDER_CONSTANT, borderValue=0)
    outside = 1 - region
    if cv2.countNonZero(outside) < 4:
        return None
    fg = float(cv2.minMaxLoc(win, lab8)[0])
    # background: mean of the surrounding pixels, then again over the brighter ones only
    # (robust to a neighbouring mark entering the window, cheaper than a median)
    m1 = cv2.mean(win, outside)[0]
    bright = cv2.bitwise_and(outside, (win > m1 - 0.25 * (m1 - fg)).view(np.uint8))
    bg = cv2.mean(win, bright)[0] if cv2.countNonZero(bright) >= 4 else m1
    contrast = bg - fg
    if contrast < p.min_contrast:
        return None
    wgt = np.clip((bg - win) * (1.0 / contrast), 0.0, 1.0)
    wgt *= region
    m = cv2.moments(wgt)
    wsum = m["m00"]
    if wsum <= 0:
        return None
    cu, cv_ = m["m10"] / wsum, m["m01"] / wsum
    cxx, cyy, cxy = m["mu20"] / wsum, m["mu02"] / wsum, m["mu11"] / wsum
    half_tr, disc = 0.5 * (cxx + cyy), np.sqrt(0.25 * (cxx - cyy) ** 2 + cxy * cxy)
    semi = (2.0 * np.sqrt(half_tr + disc), 2.0 * np.sqrt(max(half_tr - disc, 0.0)))
    ang = 0.5 * float(np.arctan2(2 * cxy, cxx - cyy))
    return cu, cv_, wsum, semi, ang, contrast


# -------------------------------------------------------------------- CLI
def _run(a) -> int:
    import json
    import sys

    from host.localizer import intrinsics as im
    from host.localizer.identify import identify
    intr = None
    if a.intrinsics:
        try:
            intr = im.THESIS_INTRINSICS if a.intrinsics == "thesis" else im.load(a.intrinsics)
        except im.IntrinsicsError as e:
            print(f"error: {e}", file=sys.stderr)
            return 2
    rc = 0
    out = []
    for path in a.images:
        img = cv2.imread(path, cv2.IMREAD_GRAYSCALE)
        if img is None:
            print(f"error: cannot read image {path}", file=sys.stderr)
            rc = 1
            continue
        det = detect_markers(img, DetectParams(threshold=a.threshold))
        rec = {"image": path, "blobs": len(det), "landmarks": {}}
        res = identify(det.centres, intr, img) if len(det) else None
        if res is not None and res.ok:
            lab = res.labellings[0]
            rec["landmarks"] = {int(l): det.centres[i].round(3).tolist() for l, i in zip(lab.ids, lab.index)}
            rec["ambiguous"] = res.ambiguous
            rec["resolved_by"] = res.resolved_by
            rec["rejected"] = len(res.rejected)
        else:
            rec["error"] = res.error if res is not None else "no blobs"
        out.append(rec)
        if not a.json:
            print(f"{path}: {len(det)} blobs, {len(rec['landmarks'])} landmarks identified"
                  + (" (ambiguous: the checkerboard does not fix the rotation)"
                     if rec.get("ambiguous") else "")
                  + (f"; {rec['error']}" if "error" in rec else ""))
            for lid, px in sorted(rec["landmarks"].items()):
                print(f"  {lid:4d}  u={px[0]:9.3f}  v={px[1]:9.3f}")
    if a.json:
        print(json.dumps(out, indent=1))
    return rc


def register(subparsers):
    import argparse
    p = subparsers.add_parser("detect", help="detect and identify board landmarks in images",
                              description="Detect the circular markers (subpixel centres) and "
                                          "identify them on the Fig. 3.2 board.",
                              epilog="exit codes: 0 all images read, 1 an image could not be "
                                     "read, 2 usage error",
                              formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("images", nargs="+")
    p.add_argument("--intrinsics", default="thesis",
                   help="intrinsics JSON or 'thesis' (used to undistort for identification)")
    p.add_argument("--threshold", choices=("adaptive", "otsu"), default="adaptive")
    p.add_argument("--json", action="store_true", help="print JSON")
    p.set_defaults(func=_run)
