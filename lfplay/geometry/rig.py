"""Camera rigs: the cameras and the parameterisation surface that the renderer intersects.

A rig is data. It is built from a rig JSON dict (a preset in ``rigs/`` or a user file):

planar (Cordingley 2017, section 7.3: nx by ny cameras, spacing, focal length and film gate, resolution)::

    {"kind": "planar", "nx": 5, "ny": 5, "spacing": [0.1, 0.1], "resolution": [128, 128],
     "fov_y_deg": 40.0,                       # or "focal_length_mm" + "film_gate_mm"
     "position": [0, 0, 3],                   # centre of the rig plane, world units
     "look_at": [0, 0, 0], "up": [0, 1, 0]}   # or "orientation": [qw, qx, qy, qz]

All cameras of a planar rig share the rig's orientation; they look along the rig's
forward axis (-z of the rig frame) and sit on the rig plane at grid offsets.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

import lfplay.validate as V
from lfplay import limits
from lfplay.errors import Error
from lfplay.limits import check_pixels
from lfplay.geometry.camera import Camera
from lfplay.geometry.pose import Pose
from lfplay.geometry.sphere_rig import sphere_rig
from lfplay.geometry.surfaces import (  # noqa: F401  (the rig types, re-exported)
    PlaneSurface,
    Rig,
    SphereSurface,
    intrinsics_from_spec,
    rig_pose,
    typical_spacing,
)


# ------------------------------------------------------------------------------ builders
def planar_rig(spec: dict) -> Rig:
    """Build a planar rig from its JSON dict (see module docstring)."""
    where = "rig (planar)"
    nx = V.int_field(spec, "nx", where, lo=1)
    ny = V.int_field(spec, "ny", where, lo=1)
    limits.check("cameras", nx * ny, f"{where}: nx x ny = {nx} x {ny} cameras")
    sx, sy = V.pair_field(spec, "spacing", where)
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


# rig JSON "kind" -> builder(spec) -> Rig; a new rig kind is one entry here
BUILDERS = {"planar": planar_rig, "sphere": sphere_rig}


def rig_from_spec(spec) -> Rig:
    """Build a rig from a rig JSON dict."""
    if not isinstance(spec, dict):
        raise Error(f"rig: expected a JSON object, got {type(spec).__name__}")
    kind = spec.get("kind")
    if kind not in BUILDERS:
        raise Error(f"rig: field 'kind' must be one of {sorted(BUILDERS)}, got {kind!r}")
    res = spec.get("resolution")
    if isinstance(res, (list, tuple)) and len(res) == 2 and all(isinstance(x, int) and x > 0 for x in res):
        check_pixels(res[0], res[1], f"rig ({kind}).resolution")  # before any camera or image is made
    rig = BUILDERS[kind](spec)
    if rig.cameras:  # the capture's colour atlas: every camera's tile in one image
        k = rig.cameras[0].intrinsics
        check_pixels(k.width, k.height * len(rig.cameras),
                     f"rig ({kind}).resolution: {len(rig.cameras)} cameras of {k.width}x{k.height} px in one atlas")
    return rig


def load_rig(ref) -> Rig:
    """A rig from a dict, a path to a rig JSON file, or a preset name from ``rigs/``."""
    if isinstance(ref, Rig):
        return ref
    if isinstance(ref, dict):
        return rig_from_spec(ref)
    ref = str(ref)
    p = Path(ref)
    if p.suffix == ".json" or p.exists():
        spec = V.read_json(p, f"rig file {ref}")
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


