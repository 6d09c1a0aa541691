"""Rig types: the parameterisation surfaces (plane, sphere) and the rig that holds cameras and one surface.

Also the parts of a rig JSON that every rig kind shares (intrinsics, the rig pose) and the
typical camera spacing. Builders of each rig kind live in ``rig.py`` (planar) and
``sphere_rig.py`` (sphere).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

import lfplay.validate as V
from lfplay.errors import Error
from lfplay.geometry.camera import Camera, Intrinsics
from lfplay.geometry.pose import Pose


@dataclass(frozen=True)
class PlaneSurface:
    """The rig plane (the seed's UV plane).

    Attributes:
        origin: (3,) a point on the plane (the rig centre).
        normal: (3,) unit normal, pointing back from the scene towards the viewer
            (cameras look along -normal).
        u_axis: (3,) unit in-plane axis (the rig's right).
        v_axis: (3,) unit in-plane axis (the rig's up).
    """

    origin: np.ndarray
    normal: np.ndarray
    u_axis: np.ndarray
    v_axis: np.ndarray

    kind = "plane"

    def to_plane_coords(self, p: np.ndarray) -> np.ndarray:
        """(..., 3) world points to (..., 2) in-plane coordinates (u, v)."""
        d = np.asarray(p, float) - self.origin
        return np.stack([d @ self.u_axis, d @ self.v_axis], axis=-1)

    def to_json(self) -> dict:
        return {
            "kind": "plane",
            "origin": self.origin.tolist(),
            "normal": self.normal.tolist(),
            "u_axis": self.u_axis.tolist(),
            "v_axis": self.v_axis.tolist(),
        }


@dataclass(frozen=True)
class SphereSurface:
    """A sphere of cameras.

    Attributes:
        center: (3,) sphere centre.
        radius: sphere radius (> 0).
        facing: "in" (cameras look at the centre) or "out" (cameras look away).
    """

    center: np.ndarray
    radius: float
    facing: str

    kind = "sphere"

    def to_json(self) -> dict:
        return {"kind": "sphere", "center": self.center.tolist(), "radius": float(self.radius), "facing": self.facing}


@dataclass
class Rig:
    """Cameras plus the surface they parameterise.

    Attributes:
        kind: "planar" or "sphere".
        cameras: the capture cameras, in atlas order.
        surface: the parameterisation surface (PlaneSurface or SphereSurface).
        spacing: typical distance between neighbouring cameras (world units).
        spec: the rig JSON dict it was built from (kept in the manifest).
    """

    kind: str
    cameras: list[Camera]
    surface: PlaneSurface | SphereSurface
    spacing: float
    spec: dict = field(default_factory=dict)

    def __len__(self) -> int:
        return len(self.cameras)



def rig_pose(spec: dict, where="rig") -> Pose:
    """The rig's own ``world_from_rig`` pose from position + look_at/up or orientation."""
    pos = V.vector_field(spec, "position", 3, where)
    if "orientation" in spec:
        return Pose(pos, V.vector_field(spec, "orientation", 4, where))
    target = V.vector_field(spec, "look_at", 3, where, default=pos - np.array([0.0, 0.0, 1.0]))
    up = V.vector_field(spec, "up", 3, where, default=(0.0, 1.0, 0.0))
    try:
        return Pose.look_at(pos, target, up)
    except Error as e:
        raise Error(f"{where}: {e}") from None


def intrinsics_from_spec(spec: dict, where="rig") -> Intrinsics:
    w, h = V.pair_field(spec, "resolution", where, integer=True)
    if "focal_length_mm" in spec or "film_gate_mm" in spec:
        fl = V.number_field(spec, "focal_length_mm", where, positive=True)
        gate = V.pair_field(spec, "film_gate_mm", where)
        return Intrinsics.from_film(w, h, fl, gate)
    return Intrinsics.from_fov(w, h, V.number_field(spec, "fov_y_deg", where, default=40.0, positive=True))



def typical_spacing(points: np.ndarray) -> float:
    """Median nearest-neighbour distance of (N, 3) points (1.0 for a single point)."""
    pts = np.asarray(points, float)
    if len(pts) < 2:
        return 1.0
    best = np.full(len(pts), np.inf)
    for i in range(0, len(pts), 512):  # chunked: O(N^2) time, bounded memory
        d = np.linalg.norm(pts[i : i + 512, None, :] - pts[None, :, :], axis=-1)
        idx = np.arange(i, min(i + 512, len(pts)))
        d[idx - i, idx] = np.inf
        best[idx] = d.min(axis=1)
    m = float(np.median(best[np.isfinite(best)])) if np.isfinite(best).any() else 1.0
    return m if m > 0 else 1.0
