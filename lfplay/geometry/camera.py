"""Pinhole cameras: intrinsics in pixels plus a ``world_from_camera`` pose.

Pixel (row i, column j) has its centre at image coordinates (u, v) = (j + 0.5, i + 0.5);
row 0 is the top of the image. A camera-space direction is
``((u - cx) / fx, -(v - cy) / fy, -1)`` (x right, y up, looking down -z).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

import lfplay.validate as V
from lfplay.errors import Error
from lfplay.geometry.pose import Pose


def _finite(name: str, v) -> float:
    try:
        f = float(v)
    except (TypeError, ValueError):
        raise Error(f"{name}: expected a number, got {v!r}") from None
    if not math.isfinite(f):
        raise Error(f"{name}: expected a finite number, got {v!r}")
    return f


def _size(name: str, v) -> int:
    if isinstance(v, bool) or not isinstance(v, (int, np.integer)) and not (isinstance(v, float) and v.is_integer()):
        raise Error(f"{name}: expected a positive integer, got {v!r}")
    i = int(v)
    if i <= 0:
        raise Error(f"{name}: expected a positive integer, got {v!r}")
    return i


@dataclass(frozen=True)
class Intrinsics:
    """Pinhole intrinsics in pixels.

    Attributes:
        width: image width in pixels.
        height: image height in pixels.
        fx: focal length in pixels along x.
        fy: focal length in pixels along y.
        cx: principal point x in pixels (width / 2 for a centred sensor).
        cy: principal point y in pixels, measured from the top.
    """

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float

    def __post_init__(self):
        object.__setattr__(self, "width", _size("width", self.width))
        object.__setattr__(self, "height", _size("height", self.height))
        object.__setattr__(self, "fx", V.number(self.fx, "fx", positive=True))
        object.__setattr__(self, "fy", V.number(self.fy, "fy", positive=True))
        object.__setattr__(self, "cx", _finite("cx", self.cx))
        object.__setattr__(self, "cy", _finite("cy", self.cy))

    @classmethod
    def from_fov(cls, width: int, height: int, fov_y_deg: float) -> "Intrinsics":
        """Square pixels, centred principal point, vertical field of view in degrees."""
        width = _size("width", width)
        height = _size("height", height)
        fov = V.number(fov_y_deg, "fov_y_deg", positive=True)
        if not fov < 179.0:
            raise Error(f"fov_y_deg: expected a field of view below 179 degrees, got {fov_y_deg!r}")
        f = 0.5 * height / math.tan(math.radians(fov) / 2)
        return cls(width, height, f, f, width / 2, height / 2)

    @classmethod
    def from_film(cls, width: int, height: int, focal_length_mm: float, film_gate_mm) -> "Intrinsics":
        """From a focal length and film gate (width, height) in millimetres (Cordingley 2017, section 7.3)."""
        fl = V.number(focal_length_mm, "focal_length_mm", positive=True)
        gw, gh = (V.number(g, "film_gate_mm", positive=True) for g in film_gate_mm)
        return cls(width, height, fl * width / gw, fl * height / gh, width / 2, height / 2)

    @property
    def fov_y_deg(self) -> float:
        return math.degrees(2 * math.atan(0.5 * self.height / self.fy))

    def scaled(self, width: int, height: int) -> "Intrinsics":
        sx, sy = width / self.width, height / self.height
        return Intrinsics(width, height, self.fx * sx, self.fy * sy, self.cx * sx, self.cy * sy)

    def to_json(self) -> dict:
        return {"width": self.width, "height": self.height, "fx": self.fx, "fy": self.fy, "cx": self.cx, "cy": self.cy}

    def vector(self) -> np.ndarray:
        return np.array([self.fx, self.fy, self.cx, self.cy], dtype=np.float64)


@dataclass(frozen=True)
class Camera:
    """A posed pinhole camera.

    Attributes:
        pose: ``world_from_camera``.
        intrinsics: pinhole intrinsics in pixels.
        name: a label (for example ``cam_03_04``).
    """

    pose: Pose
    intrinsics: Intrinsics
    name: str = ""

    def rays(self) -> tuple[np.ndarray, np.ndarray]:
        """World-space rays through pixel centres.

        Returns:
            origins: (H, W, 3) float64.
            directions: (H, W, 3) float64, unit length.
        """
        k = self.intrinsics
        u = np.arange(k.width) + 0.5
        v = np.arange(k.height) + 0.5
        uu, vv = np.meshgrid(u, v)
        d = np.stack([(uu - k.cx) / k.fx, -(vv - k.cy) / k.fy, -np.ones_like(uu)], axis=-1)
        d = d @ self.pose.rotation.T
        d /= np.linalg.norm(d, axis=-1, keepdims=True)
        o = np.broadcast_to(self.pose.position, d.shape).copy()
        return o, d

    def project(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Project world points (..., 3) to pixel coordinates (..., 2) and z-depth (...,) (>0 in front)."""
        pc = (np.asarray(points, float) - self.pose.position) @ self.pose.rotation
        z = -pc[..., 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            u = self.intrinsics.fx * pc[..., 0] / z + self.intrinsics.cx
            v = self.intrinsics.cy - self.intrinsics.fy * pc[..., 1] / z
        return np.stack([u, v], axis=-1), z

    def to_json(self) -> dict:
        return {"name": self.name, **self.pose.to_json(), **self.intrinsics.to_json()}
