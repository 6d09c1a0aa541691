"""Typed wrappers over the planar Warp kernels: check shapes, build structs, launch in bands.

Users call ``Player.render``; this module is the layer between it and ``lfplay.kernels``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .camera import Camera, Intrinsics
from .errors import Error
from .parallel import run_bands
from .pose import Pose
from .rig import PlaneSurface

_WP = None


def warp():
    """Import and initialise Warp once, quietly, on first use."""
    global _WP
    if _WP is None:
        import warp as wp

        import lfplay.kernels  # noqa: F401  (sets Warp's log level before init)

        wp.init()
        _WP = wp
    return _WP


def device() -> str:
    return "cpu"


@dataclass
class SearchSettings:
    """Depth-search knobs (seed 7.6.1 and its extension).

    Attributes:
        near, far: plane-depth bracket of the scene (world units, 0 < near < far).
        steps: coarse disparity-march steps before bisection (0: the seed's pure bisection).
        bisect: bisection steps.
        cams: nearest cameras the search consults, 1 to 4 (1: the seed's nearest camera).
        tol: relative depth tolerance for edge and occlusion tests.
        occlusion: leave out cameras whose own depth shows an occluder.
    """

    near: float
    far: float
    steps: int = 8
    bisect: int = 8
    cams: int = 4
    tol: float = 0.03
    occlusion: bool = True


def search_for_iterations(near: float, far: float, iterations: int, method: str = "march", **kw) -> SearchSettings:
    """Split an iteration budget: ``bisect`` spends all of it on bisection (the seed);
    ``march`` spends half on a disparity march that finds the first surface, half refining."""
    if isinstance(iterations, bool) or not isinstance(iterations, (int, np.integer)) or not 1 <= iterations <= 64:
        raise Error(f"iterations: expected an integer from 1 to 64, got {iterations!r}")
    iterations = int(iterations)
    if method == "bisect":
        return SearchSettings(near, far, steps=0, bisect=iterations, cams=1, **kw)
    if method != "march":
        raise Error(f"search: expected 'march' or 'bisect', got {method!r}")
    steps = max(1, (iterations + 1) // 2)
    return SearchSettings(near, far, steps=steps, bisect=iterations - steps, **kw)


class PlanarGPUState:
    """Everything the planar kernels read for one frame, uploaded once and reused.

    Args:
        surface: the rig plane.
        cameras: capture cameras, atlas order.
        colour: (C, H, W, 3) float32 tiles.
        depth: (C, H, W) float32 z-depth tiles or None.
        proxies: depth-proxy cameras (depth maps with no colour) or [].
        proxy_depth: (P, H', W') float32 or None.
    """

    def __init__(self, surface: PlaneSurface, cameras: list[Camera], colour: np.ndarray, depth, proxies=(), proxy_depth=None):
        wp = warp()
        from lfplay.kernels import planar

        self.kernels = planar
        c = len(cameras)
        if colour.ndim != 4 or colour.shape[0] != c or colour.shape[3] != 3:
            raise Error(f"colour atlas: expected shape ({c}, H, W, 3), got {colour.shape}")
        if colour.shape[1] * colour.shape[2] * 12 >= 2**31:
            raise Error(f"colour atlas: a {colour.shape[2]}x{colour.shape[1]} tile is too large (per-tile offsets are 32-bit)")
        self.origin = surface.origin.astype(np.float64)  # everything relative to the rig origin
        self.surface = surface
        self.cameras = cameras
        rel = np.array([cam.pose.position for cam in cameras]) - self.origin
        uv = np.stack([rel @ surface.u_axis, rel @ surface.v_axis], axis=-1)
        self.cam_uv = uv
        self.spacing = _spacing(uv)
        self._build_grid(uv)
        rig = planar.PlanarRig()
        rig.n = wp.vec3(*surface.normal.astype(np.float32))
        rig.u_axis = wp.vec3(*surface.u_axis.astype(np.float32))
        rig.v_axis = wp.vec3(*surface.v_axis.astype(np.float32))
        self.cam_pos = wp.array(rel.astype(np.float32), dtype=wp.vec3)
        self.cam_rot = wp.array(np.array([cam.pose.rotation.T for cam in cameras], np.float32), dtype=wp.mat33)
        self.cam_k = wp.array(np.array([cam.intrinsics.vector() for cam in cameras], np.float32), dtype=wp.vec4)
        rig.cam_pos, rig.cam_rot, rig.cam_k = self.cam_pos, self.cam_rot, self.cam_k
        rig.cam_uv = wp.array(uv.astype(np.float32), dtype=wp.vec2)
        rig.grid_origin = wp.vec2(*self.grid_origin.astype(np.float32))
        rig.cell = float(self.cell)
        rig.gnx, rig.gny = int(self.gnx), int(self.gny)
        rig.cell_start = wp.array(self.cell_start, dtype=int)
        rig.cell_items = wp.array(self.cell_items, dtype=int)
        self.rig = rig
        self.colour = wp.array(np.ascontiguousarray(colour, np.float32), dtype=wp.vec3)
        self.has_depth = depth is not None
        if depth is not None:
            if depth.shape != colour.shape[:3]:
                raise Error(f"depth atlas: expected shape {colour.shape[:3]} to match colour, got {depth.shape}")
            self.depth = wp.array(sanitize_depth(depth), dtype=float)
        else:
            self.depth = wp.zeros((1, 1, 1), dtype=float)
        self.proxies = list(proxies)
        if self.proxies:
            self.p_pos = wp.array((np.array([p.pose.position for p in self.proxies]) - self.origin).astype(np.float32), dtype=wp.vec3)
            self.p_rot = wp.array(np.array([p.pose.rotation.T for p in self.proxies], np.float32), dtype=wp.mat33)
            self.p_k = wp.array(np.array([p.intrinsics.vector() for p in self.proxies], np.float32), dtype=wp.vec4)
            self.p_dep = wp.array(sanitize_depth(proxy_depth), dtype=float)

    def _build_grid(self, uv: np.ndarray) -> None:
        """CSR lists of cameras per cell of a uniform grid over the rig plane."""
        cell = self.spacing
        lo = uv.min(axis=0) - 0.5 * cell
        hi = uv.max(axis=0) + 0.5 * cell
        n = np.maximum(1, np.ceil((hi - lo) / cell).astype(int))
        # keep the grid bounded for sparse, wide layouts
        while n[0] * n[1] > 4 * len(uv) + 64:
            cell *= 1.5
            n = np.maximum(1, np.ceil((hi - lo) / cell).astype(int))
        ij = np.clip(np.floor((uv - lo) / cell).astype(int), 0, n - 1)
        flat = ij[:, 1] * n[0] + ij[:, 0]
        order = np.argsort(flat, kind="stable")
        counts = np.bincount(flat, minlength=n[0] * n[1])
        self.cell_start = np.concatenate([[0], np.cumsum(counts)]).astype(np.int32)
        self.cell_items = order.astype(np.int32)
        self.grid_origin = lo
        self.cell = float(cell)
        self.gnx, self.gny = int(n[0]), int(n[1])

    # ------------------------------------------------------------------------ launches
    def _view(self, pose: Pose, k: Intrinsics, row0: int):
        wp = warp()
        v = self.kernels.View()
        v.origin = wp.vec3(*(pose.position - self.origin).astype(np.float32))
        v.rot = wp.mat33(*pose.rotation.astype(np.float32).reshape(-1))
        v.k = wp.vec4(*k.vector().astype(np.float32))
        v.row0 = int(row0)
        return v

    def render(self, pose: Pose, k: Intrinsics, *, focus, alpha: float, s: float, search: SearchSettings | None = None, threads=None):
        """Render one view. ``focus``: a plane distance (float) or "depth" (with ``search``).

        Returns:
            rgb (H, W, 3) float32, depth (H, W) float32 along the ray, coverage (H, W) float32.
        """
        wp = warp()
        h, w = k.height, k.width
        out_rgb = wp.empty((h, w), dtype=wp.vec3)
        out_depth = wp.empty((h, w), dtype=float)
        out_cov = wp.empty((h, w), dtype=float)
        kp = self.kernels
        if focus == "depth":
            sp = kp.Search()
            sp.near, sp.far = float(search.near), float(search.far)
            sp.steps, sp.bisect, sp.cams = int(search.steps), int(search.bisect), int(search.cams)
            sp.tol = float(search.tol)
            proxy = bool(self.proxies)
            occ = bool(search.occlusion and self.has_depth)
            kernel = kp.render_depth[(occ, proxy)]
            if proxy:
                sargs = [self.p_pos, self.p_rot, self.p_k, self.p_dep]
            else:
                if not self.has_depth:
                    raise Error("focus='depth': this asset has no depth; pass a focus distance instead")
                sargs = [self.cam_pos, self.cam_rot, self.cam_k, self.depth]

            def band(r0, r1):
                wp.launch(kernel, dim=(r1 - r0, w), inputs=[self._view(pose, k, r0), self.rig, self.colour, self.depth, *sargs, sp, float(alpha), float(s)],
                          outputs=[out_rgb, out_depth, out_cov], device="cpu")
        else:
            f = float(focus)

            def band(r0, r1):
                wp.launch(kp.render_focus_plane, dim=(r1 - r0, w), inputs=[self._view(pose, k, r0), self.rig, self.colour, self.depth, f, float(alpha), float(s)],
                          outputs=[out_rgb, out_depth, out_cov], device="cpu")

        run_bands(band, h, threads)
        rgb = out_rgb.numpy()
        return np.clip(rgb, 0.0, 1.0, out=rgb), out_depth.numpy(), out_cov.numpy()


def sanitize_depth(depth: np.ndarray) -> np.ndarray:
    """Depth tiles for the kernels: float32, with 0, negative, NaN and Inf as 'nothing there'."""
    d = np.array(depth, dtype=np.float32, copy=True)
    bad = ~np.isfinite(d) | (d <= 0)
    d[bad] = 1.0e30
    return np.ascontiguousarray(np.minimum(d, 1.0e30))


def _spacing(uv: np.ndarray) -> float:
    from .rig import typical_spacing

    pts = np.concatenate([uv, np.zeros((len(uv), 1))], axis=1)
    return typical_spacing(pts)


_STATE_BUILDERS = {}


def register_state_builder(surface_kind: str, builder) -> None:
    """Register ``builder(asset, colour, depth) -> state`` for assets of a surface kind.

    A state has ``spacing`` (typical camera spacing, the default aperture radius) and
    ``render(pose, k, focus=, alpha=, s=, search=, threads=) -> (rgb, depth, coverage)``.
    """
    _STATE_BUILDERS[surface_kind] = builder


def make_state(asset, colour: np.ndarray, depth):
    """Upload one frame of ``asset`` for the kernels of its parameterisation."""
    kind = asset.surface.kind
    if kind not in _STATE_BUILDERS and kind == "sphere":
        try:  # the spherical kernels register themselves on import
            import lfplay.sphere  # noqa: F401
        except ImportError:
            pass
    if kind not in _STATE_BUILDERS:
        raise Error(f"{asset.path}: parameterisation {kind!r} is not supported")
    return _STATE_BUILDERS[kind](asset, colour, depth)


register_state_builder(
    "plane",
    lambda asset, colour, depth: PlanarGPUState(asset.surface, asset.cameras, colour, depth, asset.proxies, asset.load_proxy_depth()),
)
