"""Sphere rigs (Cordingley 2017, section 9.1.4): camera layouts on a sphere, facing in or out.

Rig JSON (``"kind": "sphere"``)::

    {"kind": "sphere", "facing": "in",        # "in": look at the centre (objects);
                                               # "out": look away from it (6-DoF panoramas)
     "count": 200, "radius": 2.0, "center": [0, 0, 0],
     "resolution": [64, 64], "fov_y_deg": 50.0,   # or focal_length_mm + film_gate_mm
     "layout": "fibonacci",                    # or "geodesic" (icosahedral, 10 n^2 + 2 points)
     "band": [-30, 60],                        # optional latitude band in degrees, or
     "hemisphere": true,                       # the upper half (band [0, 90])
     "up": [0, 1, 0]}                          # the pole axis (latitude 90) and camera up

Placement is near-uniform for any count: Fibonacci places exactly ``count`` cameras on
equal-area latitude steps of the band; geodesic uses the frequency-n subdivision of an
icosahedron whose point count (inside the band) is nearest to ``count``. Cameras are
named ``cam_0000`` ... in a stable order (north to south).
"""

from __future__ import annotations

import math

import numpy as np

import lfplay.validate as V
from lfplay import limits
from lfplay.errors import Error
from lfplay.geometry.camera import Camera
from lfplay.geometry.pose import Pose
from lfplay.geometry.surfaces import (
    Rig,
    SphereSurface,
    intrinsics_from_spec,
    typical_spacing,
)

LAYOUTS = ("fibonacci", "geodesic")
MAX_CAMERAS = 20000


# ----------------------------------------------------------------------------- layouts
def _band(spec: dict, where: str) -> tuple[float, float]:
    """Latitude band (min, max) in degrees from ``band`` / ``hemisphere``."""
    if "band" in spec and spec.get("hemisphere"):
        raise Error(f"{where}: give either 'band' or 'hemisphere', not both")
    if spec.get("hemisphere") not in (None, False, True):
        raise Error(f"{where}: field 'hemisphere' must be true or false, got {spec['hemisphere']!r}")
    if spec.get("hemisphere"):
        return 0.0, 90.0
    if "band" not in spec or spec["band"] is None:
        return -90.0, 90.0
    lo, hi = V.vector_field(spec, "band", 2, where)
    if not (-90.0 <= lo < hi <= 90.0):
        raise Error(f"{where}: field 'band' must be [min_lat, max_lat] with -90 <= min < max <= 90 degrees, got {spec['band']!r}")
    return float(lo), float(hi)


def fibonacci_directions(count: int, band=(-90.0, 90.0)) -> np.ndarray:
    """(count, 3) unit directions, pole axis +z: a Fibonacci spiral on equal-area steps of
    the latitude band, north to south."""
    z1, z0 = math.sin(math.radians(band[1])), math.sin(math.radians(band[0]))
    i = np.arange(count, dtype=np.float64)
    z = z1 - (i + 0.5) / count * (z1 - z0)
    phi = i * math.pi * (3.0 - math.sqrt(5.0))
    rxy = np.sqrt(np.maximum(0.0, 1.0 - z * z))
    return np.stack([rxy * np.cos(phi), rxy * np.sin(phi), z], axis=1)


def _icosahedron():
    t = (1 + 5**0.5) / 2
    v = np.array([[-1, t, 0], [1, t, 0], [-1, -t, 0], [1, -t, 0], [0, -1, t], [0, 1, t], [0, -1, -t], [0, 1, -t],
                  [t, 0, -1], [t, 0, 1], [-t, 0, -1], [-t, 0, 1]], np.float64)
    f = [[0, 11, 5], [0, 5, 1], [0, 1, 7], [0, 7, 10], [0, 10, 11], [1, 5, 9], [5, 11, 4], [11, 10, 2],
         [10, 7, 6], [7, 1, 8], [3, 9, 4], [3, 4, 2], [3, 2, 6], [3, 6, 8], [3, 8, 9], [4, 9, 5],
         [2, 4, 11], [6, 2, 10], [8, 6, 7], [9, 8, 1]]
    # a vertex at each pole, so hemispheres and bands are symmetric
    v /= np.linalg.norm(v, axis=1, keepdims=True)
    a = v[0]
    axis = np.cross(a, [0.0, 0.0, 1.0])
    ang = math.acos(np.clip(a[2], -1, 1))
    axis /= np.linalg.norm(axis)
    kx = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    rot = np.eye(3) + math.sin(ang) * kx + (1 - math.cos(ang)) * kx @ kx
    return v @ rot.T, np.array(f)


def geodesic_directions(freq: int) -> np.ndarray:
    """(10 freq^2 + 2, 3) unit directions: the frequency-``freq`` icosahedral geodesic grid."""
    v, faces = _icosahedron()
    n = int(freq)
    pts = [v]
    edges = sorted({tuple(sorted((int(f[a]), int(f[(a + 1) % 3])))) for f in faces for a in range(3)})
    k = np.arange(1, n)[:, None] / n
    for a, b in edges:
        pts.append((1 - k) * v[a] + k * v[b])
    for f in faces:
        for i in range(1, n):
            for j in range(1, n - i):
                pts.append(((i * v[f[0]] + j * v[f[1]] + (n - i - j) * v[f[2]]) / n)[None])
    p = np.concatenate(pts)
    return p / np.linalg.norm(p, axis=1, keepdims=True)


def _in_band(dirs: np.ndarray, band) -> np.ndarray:
    lat = np.degrees(np.arcsin(np.clip(dirs[:, 2], -1, 1)))
    return (lat >= band[0] - 1e-9) & (lat <= band[1] + 1e-9)


def _north_to_south(dirs: np.ndarray) -> np.ndarray:
    """Stable order: by latitude (north first), then longitude."""
    lat = np.round(dirs[:, 2], 9)
    lon = np.round(np.arctan2(dirs[:, 1], dirs[:, 0]), 9)
    return dirs[np.lexsort((lon, -lat))]


def geodesic_for_count(count: int, band=(-90.0, 90.0)) -> np.ndarray:
    """The geodesic grid (inside ``band``) whose point count is nearest to ``count``."""
    frac = max((math.sin(math.radians(band[1])) - math.sin(math.radians(band[0]))) / 2, 1e-6)
    n0 = max(1, round(math.sqrt(max(count / frac - 2, 0) / 10)))
    best = None
    for n in range(max(1, n0 - 2), n0 + 3):
        d = geodesic_directions(n)
        d = d[_in_band(d, band)]
        if len(d) and (best is None or abs(len(d) - count) < abs(len(best) - count)):
            best = d
    if best is None:
        raise Error(f"rig (sphere): no geodesic point lies in the band {list(band)}; use a wider band or 'fibonacci'")
    return _north_to_south(best)


def frame_from_up(up: np.ndarray) -> np.ndarray:
    """(3, 3) world_from_layout: layout +z is ``up``."""
    z = up / np.linalg.norm(up)
    ref = np.array([0.0, 0.0, 1.0]) if abs(z[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
    x = np.cross(z, ref)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    return np.stack([x, y, z], axis=1)


def sphere_rig(spec: dict) -> Rig:
    """Build a sphere rig from its JSON dict (see the module docstring)."""
    where = "rig (sphere)"
    facing = spec.get("facing")
    if facing not in ("in", "out"):
        raise Error(f"{where}: field 'facing' must be 'in' or 'out', got {facing!r}")
    count = V.int_field(spec, "count", where, lo=1)
    limits.check("cameras", count, f"{where}.count")
    if count > MAX_CAMERAS:
        raise Error(f"{where}: field 'count' must be at most {MAX_CAMERAS}, got {count}")
    radius = V.number_field(spec, "radius", where, positive=True)
    center = V.vector_field(spec, "center", 3, where, default=(0.0, 0.0, 0.0))
    up = V.vector_field(spec, "up", 3, where, default=(0.0, 1.0, 0.0))
    if not np.linalg.norm(up) > 1e-9:
        raise Error(f"{where}: field 'up' must not be the zero vector")
    layout = spec.get("layout", "fibonacci")
    if layout not in LAYOUTS:
        raise Error(f"{where}: field 'layout' must be one of {list(LAYOUTS)}, got {layout!r}")
    band = _band(spec, where)
    k = intrinsics_from_spec(spec, where)
    local = fibonacci_directions(count, band) if layout == "fibonacci" else geodesic_for_count(count, band)
    up = up / np.linalg.norm(up)
    dirs = local @ frame_from_up(up).T
    cams = []
    for i, u in enumerate(dirs):
        pos = center + radius * u
        target = center if facing == "in" else pos + u
        cams.append(Camera(Pose.look_at(pos, target, up), k, f"cam_{i:04d}"))
    surface = SphereSurface(center.copy(), float(radius), facing)
    spacing = typical_spacing(np.array([c.pose.position for c in cams]))
    return Rig("sphere", cams, surface, float(spacing), dict(spec))


