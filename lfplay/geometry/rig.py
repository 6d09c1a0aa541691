"""Camera rigs: the cameras and the parameterisation surface that the renderer intersects.

A rig is data. It is built from a rig JSON dict (a preset in ``rigs/`` or a user file):

planar (seed 7.3: nx by ny cameras, spacing, focal length and film gate, resolution)::

    {"kind": "planar", "nx": 5, "ny": 5, "spacing": [0.1, 0.1], "resolution": [128, 128],
     "fov_y_deg": 40.0,                       # or "focal_length_mm" + "film_gate_mm"
     "position": [0, 0, 3],                   # centre of the rig plane, world units
     "look_at": [0, 0, 0], "up": [0, 1, 0]}   # or "orientation": [qw, qx, qy, qz]

All cameras of a planar rig share the rig's orientation; they look along the rig's
forward axis (-z of the rig frame) and sit on the rig plane at grid offsets.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from lfplay.geometry.camera import Camera, Intrinsics
from lfplay.errors import Error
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


# ----------------------------------------------------------------------------- helpers
def _vec(spec: dict, key: str, n: int, default=None, where="rig") -> np.ndarray:
    if key not in spec:
        if default is None:
            raise Error(f"{where}: missing field {key!r}")
        return np.asarray(default, dtype=np.float64)
    v = spec[key]
    if not isinstance(v, (list, tuple)) or len(v) != n or not all(
        isinstance(x, (int, float)) and not isinstance(x, bool) for x in v
    ):
        raise Error(f"{where}: field {key!r} must be a list of {n} numbers, got {v!r}")
    a = np.asarray(v, dtype=np.float64)
    if not np.all(np.isfinite(a)):
        raise Error(f"{where}: field {key!r} must be finite, got {v!r}")
    return a


def _num(spec: dict, key: str, default=None, where="rig", positive=True) -> float:
    if key not in spec:
        if default is None:
            raise Error(f"{where}: missing field {key!r}")
        return float(default)
    v = spec[key]
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or (positive and v <= 0):
        raise Error(f"{where}: field {key!r} must be a {'positive ' if positive else ''}finite number, got {v!r}")
    return float(v)


def _int(spec: dict, key: str, default=None, where="rig") -> int:
    if key not in spec:
        if default is None:
            raise Error(f"{where}: missing field {key!r}")
        return int(default)
    v = spec[key]
    if isinstance(v, bool) or not isinstance(v, int) or v <= 0:
        raise Error(f"{where}: field {key!r} must be a positive integer, got {v!r}")
    return v


def _pair(spec: dict, key: str, default=None, where="rig", integer=False):
    v = spec.get(key, default)
    if v is None:
        raise Error(f"{where}: missing field {key!r}")
    if isinstance(v, (int, float)) and not isinstance(v, bool):
        v = [v, v]
    if not isinstance(v, (list, tuple)) or len(v) != 2:
        raise Error(f"{where}: field {key!r} must be a number or a pair of numbers, got {v!r}")
    out = []
    for x in v:
        if isinstance(x, bool) or not isinstance(x, (int, float)) or not math.isfinite(x) or x <= 0:
            raise Error(f"{where}: field {key!r} must hold positive finite numbers, got {v!r}")
        if integer and int(x) != x:
            raise Error(f"{where}: field {key!r} must hold integers, got {v!r}")
        out.append(int(x) if integer else float(x))
    return tuple(out)


def rig_pose(spec: dict, where="rig") -> Pose:
    """The rig's own ``world_from_rig`` pose from position + look_at/up or orientation."""
    pos = _vec(spec, "position", 3, where=where)
    if "orientation" in spec:
        return Pose(pos, _vec(spec, "orientation", 4, where=where))
    target = _vec(spec, "look_at", 3, default=pos - np.array([0.0, 0.0, 1.0]), where=where)
    up = _vec(spec, "up", 3, default=(0.0, 1.0, 0.0), where=where)
    try:
        return Pose.look_at(pos, target, up)
    except Error as e:
        raise Error(f"{where}: {e}") from None


def intrinsics_from_spec(spec: dict, where="rig") -> Intrinsics:
    w, h = _pair(spec, "resolution", where=where, integer=True)
    if "focal_length_mm" in spec or "film_gate_mm" in spec:
        fl = _num(spec, "focal_length_mm", where=where)
        gate = _pair(spec, "film_gate_mm", where=where)
        return Intrinsics.from_film(w, h, fl, gate)
    return Intrinsics.from_fov(w, h, _num(spec, "fov_y_deg", default=40.0, where=where))


# ------------------------------------------------------------------------------ builders
def planar_rig(spec: dict) -> Rig:
    """Build a planar rig from its JSON dict (see module docstring)."""
    where = "rig (planar)"
    nx = _int(spec, "nx", where=where)
    ny = _int(spec, "ny", where=where)
    sx, sy = _pair(spec, "spacing", where=where)
    k = intrinsics_from_spec(spec, where)
    base = rig_pose(spec, where)
    r = base.rotation
    cams = []
    for row in range(ny):
        for col in range(nx):
            off = np.array([(col - (nx - 1) / 2) * sx, ((ny - 1) / 2 - row) * sy, 0.0])
            cams.append(Camera(Pose(base.position + r @ off, base.orientation), k, f"cam_{row:02d}_{col:02d}"))
    surface = PlaneSurface(base.position.copy(), r[:, 2].copy(), r[:, 0].copy(), r[:, 1].copy())
    spacing = min(sx if nx > 1 else math.inf, sy if ny > 1 else math.inf)
    if not math.isfinite(spacing):
        spacing = max(sx, sy)
    return Rig("planar", cams, surface, float(spacing), dict(spec))


_BUILDERS = {"planar": planar_rig}


def register_rig_kind(kind: str, builder) -> None:
    """Register a builder ``builder(spec) -> Rig`` for rig JSON of ``"kind": kind``."""
    _BUILDERS[kind] = builder


def rig_from_spec(spec) -> Rig:
    """Build a rig from a rig JSON dict."""
    if not isinstance(spec, dict):
        raise Error(f"rig: expected a JSON object, got {type(spec).__name__}")
    kind = spec.get("kind")
    if kind == "sphere" and kind not in _BUILDERS:
        import lfplay.playback.sphere  # noqa: F401  (registers the sphere builder)
    if kind not in _BUILDERS:
        raise Error(f"rig: field 'kind' must be one of {sorted(_BUILDERS)}, got {kind!r}")
    return _BUILDERS[kind](spec)


def load_rig(ref) -> Rig:
    """A rig from a dict, a path to a rig JSON file, or a preset name from ``rigs/``."""
    if isinstance(ref, Rig):
        return ref
    if isinstance(ref, dict):
        return rig_from_spec(ref)
    ref = str(ref)
    p = Path(ref)
    if p.suffix == ".json" or p.exists():
        try:
            spec = json.loads(p.read_text())
        except FileNotFoundError:
            raise Error(f"rig file {ref}: not found") from None
        except (OSError, UnicodeDecodeError) as e:
            raise Error(f"rig file {ref}: cannot read ({e})") from None
        except json.JSONDecodeError as e:
            raise Error(f"rig file {ref}: invalid JSON ({e.msg} at line {e.lineno})") from None
        try:
            return rig_from_spec(spec)
        except Error as e:
            raise Error(f"rig file {ref}: {e}") from None
    from lfplay.rigs import preset

    return rig_from_spec(preset(ref))


def plane_from_cameras(cameras: list[Camera]) -> tuple[PlaneSurface, float]:
    """Fit the rig plane to camera centres (least squares); returns (plane, RMS residual).

    The normal is oriented against the mean viewing direction, so cameras look along -normal.
    """
    c = np.array([cam.pose.position for cam in cameras])
    fwd = np.mean([cam.pose.forward for cam in cameras], axis=0)
    centre = c.mean(axis=0)
    if len(cameras) >= 3:
        _, s, vt = np.linalg.svd(c - centre)
        n = vt[2]
        resid = float(s[2] / math.sqrt(len(cameras)))
        if s[1] < 1e-9 * max(s[0], 1e-300):  # collinear: choose the normal from the view direction
            n = -fwd / np.linalg.norm(fwd)
    else:
        n = -fwd / np.linalg.norm(fwd)
        resid = 0.0
    if np.dot(n, fwd) > 0:
        n = -n
    n = n / np.linalg.norm(n)
    # In-plane axes from the first camera's right vector, projected into the plane.
    r0 = cameras[0].pose.right
    u = r0 - np.dot(r0, n) * n
    if np.linalg.norm(u) < 1e-6:
        u = np.cross(cameras[0].pose.up, n)
    u = u / np.linalg.norm(u)
    v = np.cross(n, u)
    return PlaneSurface(centre, n, u, v), resid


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
