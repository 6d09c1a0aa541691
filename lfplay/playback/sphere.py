"""Playback state for sphere assets (Cordingley 2017, section 9.1.4): the cube-map camera lookup and the launch.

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

from lfplay.errors import Error
from lfplay.kernels.search import EXTRA_SEARCH
from lfplay.geometry.camera import Camera, Intrinsics
from lfplay.geometry.pose import Pose
from lfplay.geometry.sphere_rig import frame_from_up
from lfplay.geometry.surfaces import SphereSurface, typical_spacing
from lfplay.playback.search_settings import SearchSettings
from lfplay.playback.state import EVEN_SPLIT, KernelState

FALLBACK_REACH = 2.0  # the fallback looks for a camera that sees the point within this many alphas


# ------------------------------------------------------------------------ cube-map lookup
def _face_dirs(face: int, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Directions on cube face ``face`` at face coordinates (a, b) (the inverse of ``kernels.sphere.cell_of``)."""
    one = np.ones_like(a)
    s = 1.0 if face % 2 == 0 else -1.0
    if face < 2:
        v = np.stack([s * one, a, b], -1)
    elif face < 4:
        v = np.stack([b, s * one, a], -1)
    else:
        v = np.stack([a, b, s * one], -1)
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


class SphereLookup:
    """Cube map over directions: per cell, the cameras that a query in the cell may need.

    A cell with centre direction m and angular radius rho lists every camera within
    max(d2 + 2 rho, rho + A) of m, where d2 is the angle from m to its second-nearest
    camera and A the angle of the fallback reach (2 alpha as a chord). So for any query in
    the cell the list holds its two nearest cameras and every camera within 2 alpha.

    A second list per cell holds only the cameras within rho + A_alpha of m (A_alpha: the
    angle of alpha as a chord): every camera inside the aperture of any query in the cell.
    The blend walks that one (about a third as many cameras). A third holds the cameras of
    the first within d4 + 2 rho of m, d4 the angle from m to its fourth-nearest camera of that
    list: every query in the cell has four of them within d4 + rho, so its four nearest of the
    first list are among them (what the k-nearest search takes). These three keep the cameras
    in index order, so a walk visits the same cameras in the same order from either. A fourth
    holds the EXTRA_SEARCH cameras nearest to m, nearest first (ties: index): the depth
    search's extra cameras for a query in the cell, in the order it tries them
    (``kernels.common``'s EXTRA_SEARCH; one list a cell, no sort per pixel).

    Attributes:
        grid: cells per face edge (6 grid^2 cells); cell_start (6 grid^2 + 1,), cell_items (M,) int32;
        cell_start_a, cell_items_a: the aperture lists; cell_start_k, cell_items_k: the k-nearest
        lists; cell_start_x, cell_items_x: the extra search's, the same layout.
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
        a_alpha = 2 * math.asin(min(alpha / (2 * radius), 1.0)) + 1e-6
        starts, items = [0], []
        starts_a, items_a = [0], []
        starts_k, items_k = [0], []
        starts_x, items_x = [0], []
        n_x = min(EXTRA_SEARCH, n)
        for i in range(0, len(centres), 256):
            ang = np.arccos(np.clip(centres[i : i + 256] @ cam_dir.T, -1, 1))  # (cells, C)
            # the extra search's: the n_x nearest of each cell's centre, nearest first (ties: index)
            near_x = np.argpartition(ang, n_x - 1, axis=1)[:, :n_x] if n_x < n else np.tile(np.arange(n), (len(ang), 1))
            near_x = np.take_along_axis(near_x, np.lexsort((near_x, np.take_along_axis(ang, near_x, 1)), axis=1), 1)
            if n >= 2:
                d2 = np.partition(ang, 1, axis=1)[:, 1]
            else:
                d2 = ang[:, 0]
            lim = np.maximum(d2 + 2 * rho[i : i + 256], rho[i : i + 256] + a_reach) + 1e-6
            lim_a = rho[i : i + 256] + a_alpha + 1e-6
            for row, li, la, rh, xs in zip(ang, lim, lim_a, rho[i : i + 256], near_x):
                items_x.append(xs)
                starts_x.append(starts_x[-1] + len(xs))
                sel = np.flatnonzero(row <= li)
                items.append(sel)
                starts.append(starts[-1] + len(sel))
                ks = sel
                if len(sel) > 4:
                    d4 = np.partition(row[sel], 3)[3]
                    ks = sel[row[sel] <= d4 + 2 * rh + 1e-5]
                items_k.append(ks)
                starts_k.append(starts_k[-1] + len(ks))
                sel = np.flatnonzero(row <= la)
                items_a.append(sel)
                starts_a.append(starts_a[-1] + len(sel))
        self.cell_start = np.asarray(starts, np.int32)
        self.cell_items = np.concatenate(items).astype(np.int32) if items else np.zeros(0, np.int32)
        self.cell_start_a = np.asarray(starts_a, np.int32)
        self.cell_items_a = np.concatenate(items_a).astype(np.int32) if items_a else np.zeros(0, np.int32)
        self.cell_start_x = np.asarray(starts_x, np.int32)
        self.cell_items_x = np.concatenate(items_x).astype(np.int32) if items_x else np.zeros(0, np.int32)
        self.cell_start_k = np.asarray(starts_k, np.int32)
        self.cell_items_k = np.concatenate(items_k).astype(np.int32) if items_k else np.zeros(0, np.int32)

    @property
    def mean_list(self) -> float:
        return float(len(self.cell_items)) / (len(self.cell_start) - 1)

    @property
    def mean_list_aperture(self) -> float:
        return float(len(self.cell_items_a)) / (len(self.cell_start_a) - 1)


def _nn_angles(dirs: np.ndarray) -> np.ndarray:
    best = np.full(len(dirs), math.pi)
    for i in range(0, len(dirs), 512):
        dots = dirs[i : i + 512] @ dirs.T
        idx = np.arange(i, min(i + 512, len(dirs)))
        dots[idx - i, idx] = -2.0
        best[idx] = np.arccos(np.clip(dots.max(axis=1), -1, 1))
    return best


# ------------------------------------------------------------------------------ the state
class SphereState(KernelState):
    """Everything the spherical kernels read for one frame, uploaded once and reused.

    Args:
        surface: the rig sphere.
        cameras: capture cameras, atlas order.
        colour: (C, H, W, 3) float32 tiles.
        depth: (C, H, W) float32 z-depth tiles or None.

    Attributes:
        spacing: median nearest-neighbour chord between cameras (the default aperture radius).
    """

    def __init__(self, surface: SphereSurface, cameras: list[Camera], colour: np.ndarray, depth, device: str = "cpu"):
        from lfplay.kernels import sphere as ks

        self.device = device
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

    def lookup(self, alpha: float) -> tuple[SphereLookup, object]:
        """The cube-map lookup for aperture ``alpha`` and its kernel struct (cached per alpha)."""
        key = float(alpha)
        if key not in self._lookups:
            lk = SphereLookup(self.cam_dir, self.radius, key, self._grid)
            self._grid = lk.grid
            rig = self.kernels.SphereRig()
            rig.radius = self.radius
            rig.facing = 1.0 if self.surface.facing == "in" else -1.0
            rig.grid = lk.grid
            rig.reach = FALLBACK_REACH * key
            rig.reach_a = key
            # the cube map's lists, one more that lists every camera (windows past the reach),
            # then the aperture lists (cells from aperture_cells on), the k-nearest lists and the
            # extra search's
            n = len(self.cam_dir)
            cells = len(lk.cell_start) - 1
            rig.aperture_cells = cells + 1
            rig.k_cells = 2 * cells + 1
            rig.x_cells = 3 * cells + 1
            e0 = lk.cell_start[-1] + n
            e1 = e0 + lk.cell_start_a[-1]
            e2 = e1 + lk.cell_start_k[-1]
            starts = np.concatenate([lk.cell_start, [e0], lk.cell_start_a[1:] + e0, lk.cell_start_k[1:] + e1,
                                     lk.cell_start_x[1:] + e2])
            items = np.concatenate([lk.cell_items, np.arange(n), lk.cell_items_a, lk.cell_items_k, lk.cell_items_x])
            rig.cams = self._rig_cameras(self.cam_dir * self.radius, starts, items, rig.reach)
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
        if not (math.isfinite(alpha) and alpha > 0):
            raise Error(f"aperture_radius: expected a positive finite number, got {alpha!r}")
        kp = self.kernels
        _, rig = self.lookup(alpha)
        if focus == "depth":
            if not self.has_depth:
                raise Error("focus='depth': this asset has no depth; pass a focus distance instead")
            if search is None:
                raise Error("focus='depth': search settings are required")
            return self._launch(kp.render_depth[(bool(search.occlusion), False)], pose, k,
                                [rig, self.colour, self.depth, self.cam_pos, self.cam_rot, self.cam_k, self.depth,
                                 self._search(search), float(alpha), float(s)], threads)
        fr = float(self.focus_radius(float(focus)))
        return self._launch(kp.render_focus, pose, k, [rig, self.colour, self.depth, fr, float(alpha), float(s)], threads,
                            split=EVEN_SPLIT)




# ------------------------------------------------------------------------------ helpers
def default_pose(asset) -> Pose:
    """A good first pose for a sphere asset: inward rigs, outside the sphere (1.3 radii from
    the centre) looking at the centre, from the direction of the camera nearest to 'front,
    a little above'; outward rigs, at the centre looking that way."""
    s = asset.surface
    up = asset.up  # the manifest's, else the rig's, else the cameras' mean up
    front = -frame_from_up(up)[:, 1]  # +z for the default up (0, 1, 0)
    want = front + 0.35 * up
    dirs = np.array([c.pose.position for c in asset.cameras]) - s.center
    dirs /= np.maximum(np.linalg.norm(dirs, axis=1, keepdims=True), 1e-300)
    u = dirs[int(np.argmax(dirs @ (want / np.linalg.norm(want))))]
    if s.facing == "in":
        return Pose.look_at(s.center + 1.3 * s.radius * u, s.center, up)
    return Pose.look_at(s.center, s.center + u, up)
