"""Spherical rigs and their playback state (seed 9.1.4): cameras on a sphere facing in or out.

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

Playback conventions for sphere assets:

- Aperture radius ``alpha`` and ``spacing`` are chord distances on the rig sphere, in world
  units (``spacing``: the median nearest-neighbour chord).
- ``focus=float`` is the focus sphere's distance from the rig surface: the concentric focus
  sphere has radius ``radius - focus`` for inward rigs (at least 1 % of the radius) and
  ``radius + focus`` for outward rigs, so the Player's default focus distance (from the
  capture depth range) means the same as for a planar rig.
- ``depth_range`` (near, far) keeps its asset meaning, the z-depth range of the captures;
  the depth search brackets each ray from its rig crossing x: t in
  [t_x + near, t_x + far / cos(incidence)].
"""

from __future__ import annotations

import math

import numpy as np

from lfplay.geometry.camera import Camera, Intrinsics
from lfplay.errors import Error
from lfplay.playback.parallel import run_bands
from lfplay.geometry.pose import Pose
from lfplay.playback.state import KernelState, SearchSettings, register_state_builder, warp
from lfplay.geometry.rig import Rig, SphereSurface, _int, _num, _vec, intrinsics_from_spec, register_rig_kind, typical_spacing

LAYOUTS = ("fibonacci", "geodesic")
MAX_CAMERAS = 20000
FALLBACK_REACH = 2.0  # the fallback looks for a camera that sees the point within this many alphas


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
    lo, hi = _vec(spec, "band", 2, where=where)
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


def _frame_from_up(up: np.ndarray) -> np.ndarray:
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
    count = _int(spec, "count", where=where)
    if count > MAX_CAMERAS:
        raise Error(f"{where}: field 'count' must be at most {MAX_CAMERAS}, got {count}")
    radius = _num(spec, "radius", where=where)
    center = _vec(spec, "center", 3, default=(0.0, 0.0, 0.0), where=where)
    up = _vec(spec, "up", 3, default=(0.0, 1.0, 0.0), where=where)
    if not np.linalg.norm(up) > 1e-9:
        raise Error(f"{where}: field 'up' must not be the zero vector")
    layout = spec.get("layout", "fibonacci")
    if layout not in LAYOUTS:
        raise Error(f"{where}: field 'layout' must be one of {list(LAYOUTS)}, got {layout!r}")
    band = _band(spec, where)
    k = intrinsics_from_spec(spec, where)
    local = fibonacci_directions(count, band) if layout == "fibonacci" else geodesic_for_count(count, band)
    up = up / np.linalg.norm(up)
    dirs = local @ _frame_from_up(up).T
    cams = []
    for i, u in enumerate(dirs):
        pos = center + radius * u
        target = center if facing == "in" else pos + u
        cams.append(Camera(Pose.look_at(pos, target, up), k, f"cam_{i:04d}"))
    surface = SphereSurface(center.copy(), float(radius), facing)
    spacing = typical_spacing(np.array([c.pose.position for c in cams]))
    return Rig("sphere", cams, surface, float(spacing), dict(spec))


register_rig_kind("sphere", sphere_rig)


# ------------------------------------------------------------------------ cube-map lookup
def _face_dirs(face: int, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Directions on cube face ``face`` at face coordinates (a, b) (inverse of cell_index)."""
    one = np.ones_like(a)
    s = 1.0 if face % 2 == 0 else -1.0
    if face < 2:
        v = np.stack([s * one, a, b], -1)
    elif face < 4:
        v = np.stack([b, s * one, a], -1)
    else:
        v = np.stack([a, b, s * one], -1)
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def cell_index(u: np.ndarray, g: int) -> np.ndarray:
    """NumPy twin of kernels.sphere.cell_of: (N, 3) directions -> (N,) cube-map cells."""
    u = np.asarray(u, np.float64)
    ab = np.abs(u)
    fx = (ab[:, 0] >= ab[:, 1]) & (ab[:, 0] >= ab[:, 2])
    fy = ~fx & (ab[:, 1] >= ab[:, 2])
    face = np.where(fx, np.where(u[:, 0] > 0, 0, 1), np.where(fy, np.where(u[:, 1] > 0, 2, 3), np.where(u[:, 2] > 0, 4, 5)))
    m = np.where(fx, ab[:, 0], np.where(fy, ab[:, 1], ab[:, 2]))
    a = np.where(fx, u[:, 1], np.where(fy, u[:, 2], u[:, 0])) / m
    b = np.where(fx, u[:, 2], np.where(fy, u[:, 0], u[:, 1])) / m

    def col(x):
        return np.clip(np.floor((np.arctan(x) * 4 / math.pi + 1) * 0.5 * g).astype(int), 0, g - 1)

    return (face * g + col(b)) * g + col(a)


class SphereLookup:
    """Cube map over directions: per cell, the cameras that a query in the cell may need.

    A cell with centre direction m and angular radius rho lists every camera within
    max(d2 + 2 rho, rho + A) of m, where d2 is the angle from m to its second-nearest
    camera and A the angle of the fallback reach (2 alpha as a chord). So for any query in
    the cell the list holds its two nearest cameras and every camera within 2 alpha.

    Attributes:
        grid: cells per face edge (6 grid^2 cells); cell_start (6 grid^2 + 1,), cell_items (M,) int32.
    """

    def __init__(self, cam_dir: np.ndarray, radius: float, alpha: float, grid: int | None = None):
        n = len(cam_dir)
        if grid is None:
            ang = _nn_angles(cam_dir)
            theta = float(np.median(ang)) if n > 1 else math.pi
            grid = int(np.clip(math.ceil(2.2 / max(theta, 1e-6)), 1, 96))
        g = self.grid = int(grid)
        edges = np.linspace(-1.0, 1.0, g + 1)
        mids = 0.5 * (edges[:-1] + edges[1:])
        t = lambda f: np.tan(f * math.pi / 4)  # noqa: E731
        bb, aa = np.meshgrid(mids, mids, indexing="ij")  # row index = b cell, column = a cell
        b0, a0 = np.meshgrid(edges[:-1], edges[:-1], indexing="ij")
        b1, a1 = np.meshgrid(edges[1:], edges[1:], indexing="ij")
        centres, rho = [], []
        for face in range(6):
            c = _face_dirs(face, t(aa), t(bb)).reshape(-1, 3)
            r = np.zeros(len(c))
            for ca, cb in ((a0, b0), (a1, b0), (a0, b1), (a1, b1)):
                k = _face_dirs(face, t(ca), t(cb)).reshape(-1, 3)
                r = np.maximum(r, np.arccos(np.clip(np.sum(c * k, -1), -1, 1)))
            centres.append(c)
            rho.append(r)
        centres = np.concatenate(centres)
        rho = np.concatenate(rho) + 1e-6  # float32 slack in the kernel's cell test
        reach = min(FALLBACK_REACH * alpha / (2 * radius), 1.0)
        a_reach = 2 * math.asin(reach) + 1e-6
        starts, items = [0], []
        for i in range(0, len(centres), 256):
            ang = np.arccos(np.clip(centres[i : i + 256] @ cam_dir.T, -1, 1))  # (cells, C)
            if n >= 2:
                d2 = np.partition(ang, 1, axis=1)[:, 1]
            else:
                d2 = ang[:, 0]
            lim = np.maximum(d2 + 2 * rho[i : i + 256], rho[i : i + 256] + a_reach) + 1e-6
            for row, li in zip(ang, lim):
                sel = np.flatnonzero(row <= li)
                items.append(sel)
                starts.append(starts[-1] + len(sel))
        self.cell_start = np.asarray(starts, np.int32)
        self.cell_items = np.concatenate(items).astype(np.int32) if items else np.zeros(0, np.int32)

    @property
    def mean_list(self) -> float:
        return float(len(self.cell_items)) / (len(self.cell_start) - 1)


def _nn_angles(dirs: np.ndarray) -> np.ndarray:
    best = np.full(len(dirs), math.pi)
    for i in range(0, len(dirs), 512):
        dots = dirs[i : i + 512] @ dirs.T
        idx = np.arange(i, min(i + 512, len(dirs)))
        dots[idx - i, idx] = -2.0
        best[idx] = np.arccos(np.clip(dots.max(axis=1), -1, 1))
    return best


# ------------------------------------------------------------------------------ the state
class SphereGPUState(KernelState):
    """Everything the spherical kernels read for one frame, uploaded once and reused.

    Args:
        surface: the rig sphere.
        cameras: capture cameras, atlas order.
        colour: (C, H, W, 3) float32 tiles.
        depth: (C, H, W) float32 z-depth tiles or None.

    Attributes:
        spacing: median nearest-neighbour chord between cameras (the default aperture radius).
    """

    def __init__(self, surface: SphereSurface, cameras: list[Camera], colour: np.ndarray, depth):
        wp = warp()
        from lfplay.kernels import sphere as ks

        self.kernels = ks
        self.surface = surface
        self.cameras = cameras
        self.origin = np.asarray(surface.center, np.float64)
        self.radius = float(surface.radius)
        rel = self._upload(cameras, colour, depth)
        norm = np.linalg.norm(rel, axis=1)
        if not np.all(norm > 1e-9 * self.radius):
            raise Error("sphere rig: a camera sits at the sphere centre")
        self.cam_dir = rel / norm[:, None]
        self.spacing = typical_spacing(self.cam_dir * self.radius)
        self._grid = None
        self._lookups: dict[float, tuple[SphereLookup, object]] = {}
        self.cam_dir_wp = wp.array(self.cam_dir.astype(np.float32), dtype=wp.vec3)

    def lookup(self, alpha: float) -> tuple[SphereLookup, object]:
        """The cube-map lookup for aperture ``alpha`` and its kernel struct (cached per alpha)."""
        key = float(alpha)
        if key not in self._lookups:
            wp = warp()
            lk = SphereLookup(self.cam_dir, self.radius, key, self._grid)
            self._grid = lk.grid
            rig = self.kernels.SphereRig()
            rig.radius = self.radius
            rig.facing = 1.0 if self.surface.facing == "in" else -1.0
            rig.cam_pos, rig.cam_rot, rig.cam_k, rig.cam_dir = self.cam_pos, self.cam_rot, self.cam_k, self.cam_dir_wp
            rig.grid = lk.grid
            rig.cell_start = wp.array(lk.cell_start, dtype=int)
            rig.cell_items = wp.array(lk.cell_items, dtype=int)
            if len(self._lookups) >= 8:
                self._lookups.pop(next(iter(self._lookups)))
            self._lookups[key] = (lk, rig)
        return self._lookups[key]

    def focus_radius(self, focus: float) -> float:
        """Focus-sphere radius for a focus distance from the rig surface (module docstring)."""
        if self.surface.facing == "in":
            return max(self.radius - focus, 0.01 * self.radius)
        return self.radius + focus

    def render(self, pose: Pose, k: Intrinsics, *, focus, alpha: float, s: float, search: SearchSettings | None = None,
               threads=None):
        """Render one view. ``focus``: a focus-sphere distance from the rig (float) or "depth".

        Returns:
            rgb (H, W, 3) float32, depth (H, W) float32 along the ray, coverage (H, W) float32.
        """
        wp = warp()
        if not (math.isfinite(alpha) and alpha > 0):
            raise Error(f"aperture_radius: expected a positive finite number, got {alpha!r}")
        h, w = k.height, k.width
        out_rgb = wp.empty((h, w), dtype=wp.vec3)
        out_depth = wp.empty((h, w), dtype=float)
        out_cov = wp.empty((h, w), dtype=float)
        kp = self.kernels
        _, rig = self.lookup(alpha)
        if focus == "depth":
            if not self.has_depth:
                raise Error("focus='depth': this asset has no depth; pass a focus distance instead")
            if search is None:
                raise Error("focus='depth': search settings are required")
            sp = kp.Search()
            sp.near, sp.far = float(search.near), float(search.far)
            sp.steps, sp.bisect, sp.cams = int(search.steps), int(search.bisect), int(search.cams)
            sp.tol = float(search.tol)
            kernel = kp.render_depth[bool(search.occlusion)]

            def band(r0, r1):
                wp.launch(kernel, dim=(r1 - r0, w), inputs=[self._view(pose, k, r0), rig, self.colour, self.depth, sp,
                                                             float(alpha), float(s)],
                          outputs=[out_rgb, out_depth, out_cov], device="cpu")
        else:
            fr = float(self.focus_radius(float(focus)))

            def band(r0, r1):
                wp.launch(kp.render_focus_sphere, dim=(r1 - r0, w),
                          inputs=[self._view(pose, k, r0), rig, self.colour, self.depth, fr, float(alpha), float(s)],
                          outputs=[out_rgb, out_depth, out_cov], device="cpu")

        run_bands(band, h, threads)
        rgb = out_rgb.numpy()
        return np.clip(rgb, 0.0, 1.0, out=rgb), out_depth.numpy(), out_cov.numpy()


register_state_builder("sphere", lambda asset, colour, depth: SphereGPUState(asset.surface, asset.cameras, colour, depth))


# ------------------------------------------------------------------------------ helpers
def ray_sphere(o: np.ndarray, d: np.ndarray, c, r: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """NumPy twin of kernels.common.ray_sphere: (N, 3) origins and unit directions ->
    t0, t1 (N,) with t0 <= t1 (inf on a miss), hit (N,) bool; same stable form."""
    f = np.asarray(o, np.float64) - np.asarray(c, np.float64)
    d = np.asarray(d, np.float64)
    b = np.sum(d * f, -1)
    lp = np.linalg.norm(f - d * b[..., None], axis=-1)
    disc = (r - lp) * (r + lp)
    hit = disc >= 0
    fl = np.linalg.norm(f, axis=-1)
    cc = (fl - r) * (fl + r)
    q = -(b + np.where(b >= 0, 1.0, -1.0) * np.sqrt(np.maximum(disc, 0)))
    qs = np.where(q == 0, 1.0, q)
    ta = np.where(q == 0, 0.0, cc / qs)
    t0 = np.where(hit, np.minimum(ta, q), np.inf)
    t1 = np.where(hit, np.maximum(ta, q), np.inf)
    return t0, t1, hit


def default_pose(asset) -> Pose:
    """A good first pose for a sphere asset: inward rigs, outside the sphere (1.3 radii from
    the centre) looking at the centre, from the direction of the camera nearest to 'front,
    a little above'; outward rigs, at the centre looking that way."""
    s = asset.surface
    up = np.asarray(asset.rig_spec.get("up", (0.0, 1.0, 0.0)), np.float64) if isinstance(asset.rig_spec, dict) else None
    if up is None or up.shape != (3,) or not np.all(np.isfinite(up)) or not np.linalg.norm(up) > 0:
        up = np.array([0.0, 1.0, 0.0])
    up = up / np.linalg.norm(up)
    front = -_frame_from_up(up)[:, 1]  # +z for the default up (0, 1, 0)
    want = front + 0.35 * up
    dirs = np.array([c.pose.position for c in asset.cameras]) - s.center
    dirs /= np.maximum(np.linalg.norm(dirs, axis=1, keepdims=True), 1e-300)
    u = dirs[int(np.argmax(dirs @ (want / np.linalg.norm(want))))]
    if s.facing == "in":
        return Pose.look_at(s.center + 1.3 * s.radius * u, s.center, up)
    return Pose.look_at(s.center, s.center + u, up)
