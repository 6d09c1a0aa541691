"""NumPy reference of the spherical kernels, and analytic scenes to test them against.

The reference visits every camera for every pixel (no cube map) and runs in float64; what is
spherical here is the surface, the rest is ``lfplay.reference.common``'s. The Warp kernels
in ``lfplay.kernels.sphere`` are held to it by the tests. The analytic scenes are ray-cast exactly in NumPy (textured spheres inside a textured box or in the void), so
ground truth has no Monte Carlo noise: colour depends only on the surface point (view
independent), and depth is exact z-depth (inf where nothing is hit).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from lfplay.geometry.camera import Camera, Intrinsics
from lfplay.geometry.pose import Pose
from lfplay.geometry.surfaces import SphereSurface
from lfplay.kernels.search import EXTRA_SEARCH
from lfplay.kernels.sphere import OUTSIDE
from lfplay.playback.search_settings import SearchSettings
from lfplay.reference.common import blend, finish, focus_depth, pixel_rays, relative, tiles


def render(surface: SphereSurface, cameras: list[Camera], colour: np.ndarray, depth, pose: Pose, k: Intrinsics, *,
           focus, alpha: float, s: float, search: SearchSettings | None = None):
    """Reference spherical render; same arguments and outputs as ``SphereState.render``."""
    centre = np.asarray(surface.center, np.float64)
    radius = float(surface.radius)
    cams = relative(cameras, centre)
    cam_dir = np.array([c.pose.position for c in cams])
    cam_dir /= np.linalg.norm(cam_dir, axis=1, keepdims=True)
    o, d = pixel_rays(pose, k, centre)
    colour, dep = tiles(colour, depth)
    inward = surface.facing == "in"
    t0, t1, hit = ray_sphere(o, d, np.zeros(3), radius)
    # a line that misses the sphere crosses it at its closest approach (kernels.sphere.surface)
    t_x = np.where(hit, np.where(inward, t0, t1), -np.sum(o * d, 1))
    xp = o + d * t_x[:, None]
    u = xp / np.maximum(np.linalg.norm(xp, axis=1, keepdims=True), 1e-300)
    x = radius * u
    if focus == "depth":
        cosg = np.maximum(np.abs(np.sum(d * u, 1)), 0.05)
        t_hi = t_x + search.far / cosg
        t_lo = np.maximum(t_x + search.near, t_hi * 1e-6)
        valid = (t_hi > t_lo) & (t_hi > 0)
        t_lo = np.where(valid, t_lo, 1.0)
        t_hi = np.where(valid, t_hi, 2.0)
        # kernels.sphere.foot_view: for a viewer outside an inward rig, the far side's cameras
        far_side = inward and float(np.linalg.norm(o[0])) > OUTSIDE * radius

        def foot_near(p):
            return radius * p / np.maximum(np.linalg.norm(p, axis=1, keepdims=True), 1e-300)

        def foot(p):
            return -foot_near(p) if far_side else foot_near(p)

        # kernels.sphere.extra_window: the cameras nearest the centre of the point's cube-map cell
        extra = ExtraLists(cam_dir)

        def candidates(xm):
            return extra.lists(xm)

        t_f = focus_depth(o, d, x, radius * cam_dir, t_lo, t_hi, search, cams, dep, foot=foot, across=far_side,
                          foot_near=foot_near, candidates=candidates)
        occlusion, tol, cubic = bool(search.occlusion), search.tol, search.cubic
    else:
        f = float(focus)
        fr = max(radius - f, 0.01 * radius) if inward else radius + f
        f0, f1, fhit = ray_sphere(o, d, np.zeros(3), fr)
        t_f = np.where(fhit, np.where(inward, f0, f1), -np.sum(o * d, 1))
        valid = t_f > 0
        occlusion, tol, cubic = False, 0.0, 0.0
    t_f = np.where(valid, t_f, 0.0)
    rgb, cov = blend(cams, colour, dep, o + d * t_f[:, None], x, radius * cam_dir, alpha, s, occlusion, tol, valid,
                     cubic, reliability=focus != "depth")
    return finish(rgb, cov, t_f, valid, k)


# ------------------------------------------------------------------------ sphere helpers
def ray_sphere(o: np.ndarray, d: np.ndarray, c, r: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Where rays o + t d (unit d) meet the sphere |p - c| = r: t0 <= t1 (inf on a miss) and
    hit (N,). The discriminant is taken as r^2 - |f - (d.f) d|^2, a product, and the roots as
    q and (|f|^2 - r^2) / q, so neither cancels for tangent rays or small spheres far away."""
    f = np.asarray(o, np.float64) - np.asarray(c, np.float64)
    d = np.asarray(d, np.float64)
    b = np.einsum("...i,...i->...", d, f)
    miss = np.linalg.norm(f - b[..., None] * d, axis=-1)  # the ray's closest approach to c
    disc = (r - miss) * (r + miss)
    hit = disc >= 0
    root = np.sqrt(np.where(hit, disc, 0.0))
    q = -(b + np.where(b >= 0, root, -root))
    dist = np.linalg.norm(f, axis=-1)
    other = np.where(q != 0, (dist - r) * (dist + r) / np.where(q != 0, q, 1.0), 0.0)
    t0 = np.where(hit, np.minimum(q, other), np.inf)
    t1 = np.where(hit, np.maximum(q, other), np.inf)
    return t0, t1, hit


def cube_cell(u: np.ndarray, g: int) -> np.ndarray:
    """Cube-map cell of each direction (N, 3): face 0..5 (+x, -x, +y, -y, +z, -z) by the
    largest component, then an equi-angular g x g grid on the face: column from a, row from b,
    where (a, b) = (y, z), (z, x) or (x, y) over the largest component."""
    u = np.asarray(u, np.float64)
    out = np.empty(len(u), np.int64)
    ax = np.abs(u)
    for i, (v, m) in enumerate(zip(u, ax)):
        if m[0] >= m[1] and m[0] >= m[2]:
            face, a, b = (0 if v[0] > 0 else 1), v[1] / m[0], v[2] / m[0]
        elif m[1] >= m[2]:
            face, a, b = (2 if v[1] > 0 else 3), v[2] / m[1], v[0] / m[1]
        else:
            face, a, b = (4 if v[2] > 0 else 5), v[0] / m[2], v[1] / m[2]

        def column(t):
            return min(max(int(np.floor((np.arctan(t) / (np.pi / 4) + 1.0) * 0.5 * g)), 0), g - 1)

        out[i] = (face * g + column(b)) * g + column(a)
    return out


def cube_grid(cam_dir: np.ndarray) -> int:
    """Cells per cube-face edge for a rig: about 2.2 cells per median angle between a camera
    and its nearest neighbour, 1 to 96."""
    if len(cam_dir) < 2:
        theta = np.pi
    else:
        cos = cam_dir @ cam_dir.T
        np.fill_diagonal(cos, -2.0)
        theta = float(np.median(np.arccos(np.clip(cos.max(axis=1), -1.0, 1.0))))
    return int(np.clip(np.ceil(2.2 / max(theta, 1e-6)), 1, 96))


def cell_centre(cell: int, g: int) -> np.ndarray:
    """Unit direction through the middle of a cube-map cell (the inverse of :func:`cube_cell`)."""
    face, rest = divmod(int(cell), g * g)
    row, col = divmod(rest, g)
    mids = np.linspace(-1.0, 1.0, g + 1)
    mids = 0.5 * (mids[:-1] + mids[1:])
    a, b = np.tan(mids[col] * np.pi / 4), np.tan(mids[row] * np.pi / 4)
    s = 1.0 if face % 2 == 0 else -1.0
    v = np.array([s, a, b]) if face < 2 else np.array([b, s, a]) if face < 4 else np.array([a, b, s])
    return v / np.linalg.norm(v)


class ExtraLists:
    """The depth search's extra cameras for a point on the rig sphere: the EXTRA_SEARCH cameras
    nearest (by angle) to the centre of the point's cube-map cell, nearest first, ties by
    index (one list a cell, as the kernels read them)."""

    def __init__(self, cam_dir: np.ndarray):
        self.cam_dir = np.asarray(cam_dir, np.float64)
        self.grid = cube_grid(self.cam_dir)
        self._cells: dict[int, np.ndarray] = {}

    def of_cell(self, cell: int) -> np.ndarray:
        if cell not in self._cells:
            ang = np.arccos(np.clip(self.cam_dir @ cell_centre(cell, self.grid), -1.0, 1.0))
            order = np.lexsort((np.arange(len(ang)), ang))
            self._cells[cell] = order[: min(EXTRA_SEARCH, len(ang))]
        return self._cells[cell]

    def lists(self, xm: np.ndarray) -> np.ndarray:
        """(N, K) camera indices per point (-1 pads a shorter list)."""
        cells = cube_cell(xm, self.grid)
        rows = [self.of_cell(c) for c in cells]
        out = np.full((len(xm), max((len(r) for r in rows), default=0)), -1)
        for i, r in enumerate(rows):
            out[i, : len(r)] = r
        return out


# ------------------------------------------------------------------------ analytic scenes
@dataclass
class Ball:
    """A textured sphere: colour = 0.5 + 0.4 sin(freq . p + phase) per channel."""

    center: tuple
    radius: float
    freq: tuple = (6.0, 5.0, 7.0)
    phase: tuple = (0.0, 2.0, 4.0)
    base: tuple = (0.55, 0.5, 0.45)


@dataclass
class AnalyticScene:
    """Balls, optionally inside an axis-aligned box room (walls seen from inside).

    Attributes:
        balls: the spheres.
        box: ((xmin, ymin, zmin), (xmax, ymax, zmax)) or None (a black void beyond the balls).
        wall_freq: spatial frequency (radians per metre) of the wall texture.
    """

    balls: list = field(default_factory=list)
    box: tuple | None = None
    wall_freq: float = 4.0
    background: tuple = (0.0, 0.0, 0.0)

    def render(self, camera: Camera, ss: int = 2) -> tuple[np.ndarray, np.ndarray]:
        """rgb (H, W, 3) float32 in [0, 1], box-filtered over ss x ss samples per pixel (a
        camera's pixel integrates its footprint, so silhouettes are antialiased), and the
        pixel-centre z-depth (H, W) float32 (inf: nothing hit)."""
        rgb, z = self._cast(camera)
        if ss > 1:
            k = camera.intrinsics
            big, _ = self._cast(Camera(camera.pose, k.scaled(k.width * ss, k.height * ss)))
            rgb = big.reshape(k.height, ss, k.width, ss, 3).mean(axis=(1, 3)).astype(np.float32)
        return rgb, z

    def _cast(self, camera: Camera) -> tuple[np.ndarray, np.ndarray]:
        o, d = camera.rays()
        h, w = o.shape[:2]
        o = o.reshape(-1, 3)
        d = d.reshape(-1, 3)
        n = len(o)
        t_best = np.full(n, np.inf)
        rgb = np.tile(np.asarray(self.background, np.float64), (n, 1))
        if self.box is not None:
            lo, hi = (np.asarray(v, np.float64) for v in self.box)
            with np.errstate(divide="ignore", invalid="ignore"):
                ta = (lo - o) / d
                tb = (hi - o) / d
            t_exit = np.min(np.where(np.isfinite(np.maximum(ta, tb)), np.maximum(ta, tb), np.inf), axis=1)
            p = o + d * t_exit[:, None]
            t_best = np.where(t_exit > 0, t_exit, np.inf)
            f = self.wall_freq
            g = p - lo
            rgb = np.stack([0.5 + 0.25 * np.sin(f * g[:, 0] + 0.7 * f * g[:, 1]) + 0.15 * np.cos(1.3 * f * g[:, 2]),
                            0.45 + 0.2 * np.sin(0.8 * f * g[:, 1] + 1.1) + 0.2 * np.cos(0.9 * f * (g[:, 0] - g[:, 2])),
                            0.4 + 0.25 * np.sin(1.2 * f * g[:, 2] - 0.6 * f * g[:, 0] + 2.0)], axis=1)
        for b in self.balls:
            t0, t1, hit = ray_sphere(o, d, np.asarray(b.center, np.float64), b.radius)
            t = np.where(t0 > 0, t0, t1)
            m = hit & (t > 0) & (t < t_best)
            if not m.any():
                continue
            t_best[m] = t[m]
            p = o[m] + d[m] * t[m, None] - np.asarray(b.center)
            ph = p @ np.diag(b.freq)
            rgb[m] = np.asarray(b.base) + 0.35 * np.sin(ph + np.asarray(b.phase)) * np.array([1.0, 0.9, 0.8])
        z = t_best * (d @ camera.pose.forward)
        z = np.where(np.isfinite(t_best), z, np.inf)
        return np.clip(rgb, 0, 1).reshape(h, w, 3).astype(np.float32), z.reshape(h, w).astype(np.float32)

    def capture(self, cameras: list[Camera]) -> tuple[np.ndarray, np.ndarray]:
        """colour (C, H, W, 3) and depth (C, H, W) float32 for a rig's cameras."""
        out = [self.render(c) for c in cameras]
        return np.stack([a for a, _ in out]), np.stack([b for _, b in out])


def object_scene() -> AnalyticScene:
    """An 'object' for inward rigs of radius ~2: a textured ball with a smaller one in front
    of it and one beside it (occlusion), within 0.7 m of the origin, against a grey void."""
    return AnalyticScene(background=(0.35, 0.35, 0.4), balls=[
        Ball((0.0, 0.0, 0.0), 0.45, (7.0, 6.0, 8.0)),
        Ball((0.3, 0.15, 0.45), 0.18, (14.0, 12.0, 10.0), (1.0, 3.0, 5.0), (0.6, 0.35, 0.3)),
        Ball((-0.45, -0.3, -0.2), 0.16, (12.0, 15.0, 11.0), (0.5, 1.5, 2.5), (0.3, 0.5, 0.6)),
    ])


def room_scene() -> AnalyticScene:
    """A 'room' for outward rigs of radius ~0.3: a textured 4 x 2.8 x 4 m box with balls."""
    return AnalyticScene(
        balls=[Ball((0.9, -0.8, 1.1), 0.35, (5.0, 6.0, 4.0)),
               Ball((-1.0, 0.2, -1.2), 0.4, (6.0, 4.0, 5.0), (1.0, 2.0, 0.5), (0.4, 0.5, 0.6)),
               Ball((0.6, 0.5, -0.9), 0.2, (9.0, 8.0, 7.0), (2.0, 0.3, 1.0), (0.6, 0.45, 0.3))],
        box=((-2.0, -1.2, -2.0), (2.0, 1.6, 2.0)),
        wall_freq=3.0,
    )


def floor_scene() -> AnalyticScene:
    """``object_scene``'s balls in a large textured box (a floor 1 m below the centre, walls
    6 m out): for inward rigs of radius ~2, the floor runs on past the rig sphere."""
    return AnalyticScene(balls=object_scene().balls, box=((-6.0, -1.0, -6.0), (6.0, 7.0, 6.0)), wall_freq=1.0)
