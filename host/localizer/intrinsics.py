"""Camera intrinsics with the Bouguet (Caltech toolbox) 5-coefficient distortion model.

Model (normalised coordinates x = X/Z, y = Y/Z, r^2 = x^2 + y^2):

    radial = 1 + kc1 r^2 + kc2 r^4 + kc5 r^6
    xd = radial * x + 2 kc3 x y + kc4 (r^2 + 2 x^2)
    yd = radial * y + kc3 (r^2 + 2 y^2) + 2 kc4 x y
    u  = fc1 (xd + alpha_c yd) + cc1
    v  = fc2 yd + cc2

OpenCV's (k1, k2, p1, p2, k3) is the same vector as kc, and its camera matrix is
[[fc1, alpha_c fc1, cc1], [0, fc2, cc2], [0, 0, 1]].  Note: cv2.projectPoints and
cv2.undistortPoints ignore the skew entry K[0,1], so the OpenCV round trip is exact only
for alpha_c = 0 (the thesis camera has alpha_c = 0).
"""
from __future__ import annotations

import dataclasses
import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

__all__ = [
    "Intrinsics", "IntrinsicsError", "THESIS_INTRINSICS", "load", "save",
    "from_dict", "to_dict", "from_opencv",
]


class IntrinsicsError(ValueError):
    """Bad intrinsics data; the message names the offending field."""


def _is_bool(v) -> bool:
    return isinstance(v, (bool, np.bool_))


def _vec(name: str, value: Any, n: int) -> tuple:
    if _is_bool(value) or (isinstance(value, (list, tuple))
                           and any(_is_bool(v) for v in value)):
        raise IntrinsicsError(f"field '{name}': expected {n} numbers, got a boolean in {value!r}")
    try:
        arr = np.asarray(value, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        raise IntrinsicsError(f"field '{name}': expected {n} numbers, got {value!r}") from None
    if arr.size != n:
        raise IntrinsicsError(f"field '{name}': expected {n} numbers, got {arr.size}")
    if not np.all(np.isfinite(arr)):
        raise IntrinsicsError(f"field '{name}': values must be finite, got {value!r}")
    return tuple(float(a) for a in arr)


def _num(name: str, value: Any) -> float:
    if _is_bool(value):
        raise IntrinsicsError(f"field '{name}': expected a number, got {value!r}")
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise IntrinsicsError(f"field '{name}': expected a number, got {value!r}") from None
    if not math.isfinite(v):
        raise IntrinsicsError(f"field '{name}': must be finite, got {value!r}")
    return v


@dataclass(frozen=True)
class Intrinsics:
    """Pinhole camera with Bouguet distortion. Pixels, normalised units as in the toolbox."""

    fc: tuple = (1.0, 1.0)
    cc: tuple = (0.0, 0.0)
    alpha_c: float = 0.0
    kc: tuple = (0.0, 0.0, 0.0, 0.0, 0.0)
    width: int = 640
    height: int = 480
    fc_error: tuple = (0.0, 0.0)
    cc_error: tuple = (0.0, 0.0)
    alpha_c_error: float = 0.0
    kc_error: tuple = (0.0, 0.0, 0.0, 0.0, 0.0)
    id: str = ""

    def __post_init__(self):
        set_ = object.__setattr__
        set_(self, "fc", _vec("fc", self.fc, 2))
        set_(self, "cc", _vec("cc", self.cc, 2))
        set_(self, "kc", _vec("kc", self.kc, 5))
        set_(self, "alpha_c", _num("alpha_c", self.alpha_c))
        set_(self, "fc_error", _vec("fc_error", self.fc_error, 2))
        set_(self, "cc_error", _vec("cc_error", self.cc_error, 2))
        set_(self, "kc_error", _vec("kc_error", self.kc_error, 5))
        set_(self, "alpha_c_error", _num("alpha_c_error", self.alpha_c_error))
        for name in ("width", "height"):
            v = getattr(self, name)
            if _is_bool(v):
                raise IntrinsicsError(f"field '{name}': expected a positive integer, got {v!r}")
            try:
                iv = int(v)
            except (TypeError, ValueError):
                raise IntrinsicsError(f"field '{name}': expected an integer, got {v!r}") from None
            if iv <= 0 or iv != v:
                raise IntrinsicsError(f"field '{name}': expected a positive integer, got {v!r}")
            set_(self, name, iv)
        if self.fc[0] <= 0 or self.fc[1] <= 0:
            raise IntrinsicsError(f"field 'fc': focal lengths must be positive, got {self.fc}")
        if not isinstance(self.id, str):
            raise IntrinsicsError(f"field 'id': expected a string, got {self.id!r}")

    # ---------------------------------------------------------------- matrices
    @property
    def K(self) -> np.ndarray:
        """3x3 camera matrix (OpenCV convention, skew = alpha_c * fc1)."""
        fx, fy = self.fc
        return np.array([[fx, self.alpha_c * fx, self.cc[0]], [0.0, fy, self.cc[1]], [0.0, 0.0, 1.0]])

    def opencv(self) -> tuple[np.ndarray, np.ndarray]:
        """(camera_matrix 3x3, dist_coeffs 5) for OpenCV; kc order equals (k1,k2,p1,p2,k3)."""
        return self.K, np.array(self.kc, dtype=float)

    def with_kc(self, kc) -> "Intrinsics":
        return dataclasses.replace(self, kc=tuple(kc))

    def undistorted(self) -> "Intrinsics":
        """Same camera with zero distortion (for pixels that were already undistorted)."""
        return dataclasses.replace(self, kc=(0.0,) * 5, kc_error=(0.0,) * 5)

    @property
    def has_distortion(self) -> bool:
        return any(k != 0.0 for k in self.kc)

    # ------------------------------------------------------------- distortion
    def distort_normalized(self, xn: np.ndarray) -> np.ndarray:
        """Apply distortion to normalised coordinates [..., 2] (NaN propagates)."""
        with np.errstate(invalid="ignore", over="ignore"):
            return self._distort(np.asarray(xn, dtype=float))

    def _distort(self, xn: np.ndarray) -> np.ndarray:
        k1, k2, p1, p2, k3 = self.kc
        x, y = xn[..., 0], xn[..., 1]
        r2 = x * x + y * y
        radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
        xd = radial * x + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x)
        yd = radial * y + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y
        return np.stack([xd, yd], axis=-1)

    def distort_jacobian(self, xn: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Distorted coordinates [..., 2] and their Jacobian d xd / d xn [..., 2, 2]."""
        with np.errstate(invalid="ignore", over="ignore"):
            return self._distort_jacobian(np.asarray(xn, dtype=float))

    def _distort_jacobian(self, xn: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        k1, k2, p1, p2, k3 = self.kc
        x, y = xn[..., 0], xn[..., 1]
        r2 = x * x + y * y
        radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
        drad = k1 + r2 * (2.0 * k2 + 3.0 * k3 * r2)  # d radial / d r2
        xd = radial * x + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x)
        yd = radial * y + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y
        j = np.empty(xn.shape[:-1] + (2, 2))
        j[..., 0, 0] = radial + 2 * x * x * drad + 2 * p1 * y + 6 * p2 * x
        j[..., 0, 1] = 2 * x * y * drad + 2 * p1 * x + 2 * p2 * y
        j[..., 1, 0] = j[..., 0, 1]
        j[..., 1, 1] = radial + 2 * y * y * drad + 6 * p1 * y + 2 * p2 * x
        return np.stack([xd, yd], axis=-1), j

    @property
    def pixel_matrix(self) -> np.ndarray:
        """2x2 linear part of normalised -> pixel (d pixel / d xd)."""
        return np.array([[self.fc[0], self.fc[0] * self.alpha_c], [0.0, self.fc[1]]])

    def normalized_to_pixels(self, xd: np.ndarray) -> np.ndarray:
        xd = np.asarray(xd, dtype=float)
        with np.errstate(invalid="ignore", over="ignore"):
            return self._to_pixels(xd)

    def _to_pixels(self, xd: np.ndarray) -> np.ndarray:
        u = self.fc[0] * (xd[..., 0] + self.alpha_c * xd[..., 1]) + self.cc[0]
        v = self.fc[1] * xd[..., 1] + self.cc[1]
        return np.stack([u, v], axis=-1)

    def pixels_to_normalized(self, px: np.ndarray) -> np.ndarray:
        """Inverse of the linear part only (result is still distorted)."""
        px = np.asarray(px, dtype=float)
        yd = (px[..., 1] - self.cc[1]) / self.fc[1]
        xd = (px[..., 0] - self.cc[0]) / self.fc[0] - self.alpha_c * yd
        return np.stack([xd, yd], axis=-1)

    def project(self, points_cam: np.ndarray) -> np.ndarray:
        """Project camera-frame points [..., 3] (Z forward) to distorted pixels [..., 2].

        Points with Z <= 0 give NaN pixels.
        """
        p = np.asarray(points_cam, dtype=float)
        z = p[..., 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            zz = np.where(z > 0, z, np.nan)
            xn = np.stack([p[..., 0] / zz, p[..., 1] / zz], axis=-1)
        return self.normalized_to_pixels(self.distort_normalized(xn))

    def undistort_normalized(self, xd: np.ndarray, iterations: int = 20) -> np.ndarray:
        """Invert the distortion on normalised coordinates [..., 2] (Newton, vectorised,
        on the x and y components as separate arrays)."""
        xd = np.asarray(xd, dtype=float)
        if not self.has_distortion:
            return xd.copy()
        k1, k2, p1, p2, k3 = self.kc
        ux, uy = xd[..., 0], xd[..., 1]
        x, y = ux.copy(), uy.copy()

        def forward(x, y, jac):
            xx, yy, xy = x * x, y * y, x * y
            r2 = xx + yy
            radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
            fx = radial * x + 2.0 * p1 * xy + p2 * (r2 + 2.0 * xx)
            fy = radial * y + p1 * (r2 + 2.0 * yy) + 2.0 * p2 * xy
            if not jac:
                return fx, fy
            drad2 = 2.0 * (k1 + r2 * (2.0 * k2 + 3.0 * k3 * r2))
            j00 = radial + xx * drad2 + 2.0 * p1 * y + 6.0 * p2 * x
            j01 = xy * drad2 + 2.0 * p1 * x + 2.0 * p2 * y
            j11 = radial + yy * drad2 + 6.0 * p1 * y + 2.0 * p2 * x
            return fx, fy, j00, j01, j11

        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            for _ in range(iterations):
                fx, fy, j00, j01, j11 = forward(x, y, True)
                fx -= ux
                fy -= uy
                det = j00 * j11 - j01 * j01
                dx = (j11 * fx - j01 * fy) / det
                dy = (j00 * fy - j01 * fx) / det
                x = x - dx
                y = y - dy
                step = np.maximum(np.abs(dx), np.abs(dy))
                step = step[np.isfinite(step)]
                if step.size == 0 or step.max() < 1e-15:
                    break
            # Points where the inverse did not converge (far outside the valid field) -> NaN.
            fx, fy = forward(x, y, False)
            bad = ~(np.maximum(np.abs(fx - ux), np.abs(fy - uy)) < 1e-10)
        out = np.stack([x, y], axis=-1)
        if np.any(bad):
            out[bad] = np.nan
        return out

    def undistort_points(self, pixels: np.ndarray) -> np.ndarray:
        """Distorted pixels [..., 2] -> undistorted pixels [..., 2] (same K, no distortion)."""
        xn = self.undistort_normalized(self.pixels_to_normalized(pixels))
        return self.normalized_to_pixels(xn)

    def bearings(self, pixels: np.ndarray) -> np.ndarray:
        """Distorted pixels [..., 2] -> unit bearing vectors [..., 3] in the camera frame."""
        xn = self.undistort_normalized(self.pixels_to_normalized(pixels))
        b = np.concatenate([xn, np.ones(xn.shape[:-1] + (1,))], axis=-1)
        return b / np.linalg.norm(b, axis=-1, keepdims=True)


# ----------------------------------------------------------------- JSON I/O
_FIELDS = [f.name for f in dataclasses.fields(Intrinsics)]


def to_dict(intr: Intrinsics) -> dict:
    d = {}
    for name in _FIELDS:
        v = getattr(intr, name)
        d[name] = list(v) if isinstance(v, tuple) else v
    return d


def from_dict(d: Any) -> Intrinsics:
    """Build from a dict; fc and cc are required, the rest default. Errors name the field."""
    if not isinstance(d, dict):
        raise IntrinsicsError(f"intrinsics: expected a JSON object, got {type(d).__name__}")
    unknown = sorted(set(d) - set(_FIELDS))
    if unknown:
        raise IntrinsicsError(f"field '{unknown[0]}': unknown intrinsics field")
    for req in ("fc", "cc"):
        if req not in d:
            raise IntrinsicsError(f"field '{req}': missing")
    return Intrinsics(**d)


def from_opencv(camera_matrix, dist_coeffs, width=640, height=480, id="") -> Intrinsics:
    K = np.asarray(camera_matrix, dtype=float).reshape(3, 3)
    dist = np.zeros(5)
    dc = np.asarray(dist_coeffs, dtype=float).reshape(-1)
    if dc.size > 5 and np.any(dc[5:] != 0):
        raise IntrinsicsError("field 'kc': OpenCV coefficients beyond k3 are not supported")
    dist[: min(5, dc.size)] = dc[:5]
    return Intrinsics(fc=(K[0, 0], K[1, 1]), cc=(K[0, 2], K[1, 2]), alpha_c=K[0, 1] / K[0, 0],
                      kc=tuple(dist), width=width, height=height, id=id)


def load(path: str | Path) -> Intrinsics:
    p = Path(path)
    try:
        text = p.read_text()
    except OSError as e:
        raise IntrinsicsError(f"intrinsics file {p}: {e.strerror or e}") from None
    try:
        d = json.loads(text)
    except json.JSONDecodeError as e:
        raise IntrinsicsError(f"intrinsics file {p}: invalid JSON ({e})") from None
    try:
        return from_dict(d)
    except IntrinsicsError as e:
        raise IntrinsicsError(f"intrinsics file {p}: {e}") from None


def save(intr: Intrinsics, path: str | Path) -> None:
    Path(path).write_text(json.dumps(to_dict(intr), indent=2) + "\n")


# Dissertation Sec. 3.2.1 (Matlab calibration toolbox, 40 images, BlueFox camera).
THESIS_INTRINSICS = Intrinsics(
    fc=(1627.6, 1629.9),
    cc=(333.9088, 246.3799),
    alpha_c=0.0,
    kc=(-0.3350, -0.2882, 0.0007, -0.0012, 0.0),
    width=640,
    height=480,
    fc_error=(1.1486, 1.1069),
    cc_error=(1.9374, 1.5782),
    alpha_c_error=0.0,
    kc_error=(0.0084, 0.1936, 0.0002, 0.0002, 0.0),
    id="thesis-bluefox",
)
