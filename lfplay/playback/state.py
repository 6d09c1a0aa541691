"""Typed wrappers over the planar Warp kernels: check shapes, build structs, launch in bands.

Users call ``Player.render``; this module is the layer between it and ``lfplay.kernels``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from lfplay.geometry.camera import Camera, Intrinsics
from lfplay.errors import Error
from lfplay.playback.parallel import run_bands
from lfplay.geometry.pose import Pose
from lfplay.geometry.rig import PlaneSurface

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


class KernelState:
    """What every kernel family uploads for one frame: cameras relative to ``self.origin``
    (set by the subclass first: the host subtracts it in float64), colour and depth tiles,
    and the per-view struct. Subclasses set ``self.kernels`` to their kernel module."""

    def _upload(self, cameras: list[Camera], colour: np.ndarray, depth) -> np.ndarray:
        """Check and upload tiles and cameras; returns camera centres relative to the origin (C, 3)."""
        wp = warp()
        c = len(cameras)
        if colour.ndim != 4 or colour.shape[0] != c or colour.shape[3] != 3:
            raise Error(f"colour atlas: expected shape ({c}, H, W, 3), got {colour.shape}")
        if colour.shape[1] * colour.shape[2] * 12 >= 2**31:
            raise Error(f"colour atlas: a {colour.shape[2]}x{colour.shape[1]} tile is too large (per-tile offsets are 32-bit)")
        if depth is not None and depth.shape != colour.shape[:3]:
            raise Error(f"depth atlas: expected shape {colour.shape[:3]} to match colour, got {depth.shape}")
        rel = np.array([cam.pose.position for cam in cameras], np.float64) - self.origin
        self.cam_pos = wp.array(rel.astype(np.float32), dtype=wp.vec3)
        self.cam_rot = wp.array(np.array([cam.pose.rotation.T for cam in cameras], np.float32), dtype=wp.mat33)
        self.cam_k = wp.array(np.array([cam.intrinsics.vector() for cam in cameras], np.float32), dtype=wp.vec4)
        self.colour = wp.array(np.ascontiguousarray(colour, np.float32), dtype=wp.vec3)
        self.has_depth = depth is not None
        self.depth = wp.array(sanitize_depth(depth), dtype=float) if depth is not None else wp.zeros((1, 1, 1), dtype=float)
        return rel

    def _view(self, pose: Pose, k: Intrinsics, row0: int):
        wp = warp()
        v = self.kernels.View()
        v.origin = wp.vec3(*(pose.position - self.origin).astype(np.float32))
        v.rot = wp.mat33(*pose.rotation.astype(np.float32).reshape(-1))
        v.k = wp.vec4(*k.vector().astype(np.float32))
        v.row0 = int(row0)
        return v


class PlanarGPUState(KernelState):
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
        self.origin = surface.origin.astype(np.float64)  # everything relative to the rig origin
        self.surface = surface
        self.cameras = cameras
        rel = self._upload(cameras, colour, depth)
        uv = np.stack([rel @ surface.u_axis, rel @ surface.v_axis], axis=-1)
        self.cam_uv = uv
        self.spacing = _spacing(uv)
        self._build_grid(uv)
        rig = planar.PlanarRig()
        rig.n = wp.vec3(*surface.normal.astype(np.float32))
        rig.u_axis = wp.vec3(*surface.u_axis.astype(np.float32))
        rig.v_axis = wp.vec3(*surface.v_axis.astype(np.float32))
        rig.cam_pos, rig.cam_rot, rig.cam_k = self.cam_pos, self.cam_rot, self.cam_k
        rig.cam_uv = wp.array(uv.astype(np.float32), dtype=wp.vec2)
        rig.grid_origin = wp.vec2(*self.grid_origin.astype(np.float32))
        rig.cell = float(self.cell)
        rig.gnx, rig.gny = int(self.gnx), int(self.gny)
        rig.cell_start = wp.array(self.cell_start, dtype=int)
        rig.cell_items = wp.array(self.cell_items, dtype=int)
        self.rig = rig
        self.parallel = _parallel_rig(surface, cameras, rel)
        self.allow_refocus = True  # the refocus fast path where it applies (tests switch it off)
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
            shifts = self._refocus_shifts(pose, k, f, alpha, s) if self.allow_refocus else None
            if shifts is not None:
                self._refocus(pose, k, f, shifts, out_rgb, out_depth, out_cov, threads)
                rgb = out_rgb.numpy()
                return np.clip(rgb, 0.0, 1.0, out=rgb), out_depth.numpy(), out_cov.numpy()

            def band(r0, r1):
                wp.launch(kp.render_focus_plane, dim=(r1 - r0, w), inputs=[self._view(pose, k, r0), self.rig, self.colour, self.depth, f, float(alpha), float(s)],
                          outputs=[out_rgb, out_depth, out_cov], device="cpu")

        run_bands(band, h, threads)
        rgb = out_rgb.numpy()
        return np.clip(rgb, 0.0, 1.0, out=rgb), out_depth.numpy(), out_cov.numpy()


    # ------------------------------------------------------------------ refocus path
    def _refocus_shifts(self, pose: Pose, k: Intrinsics, focus: float, alpha: float, s: float):
        """Per-camera (index, du, dv, weight) when the refocus fast path applies, else None.

        It applies when the rig's cameras are parallel (one orientation, looking along
        -normal, centres on the plane, one focal length and size; shifted sensors allowed)
        and the viewer sits on the rig plane with that orientation, focal length and size:
        then the focus point of pixel (u, v) projects into camera c at (u + du_c, v + dv_c)
        for the whole frame, du_c = cx_c - cx - fx (a_c - a) / f and
        dv_c = cy_c - cy + fy (b_c - b) / f (seed 7.4's ratios).
        """
        if self.parallel is None:
            return None
        rot0, k0, centres = self.parallel
        if not np.allclose(pose.rotation, rot0, atol=1e-9, rtol=0):
            return None
        if (k.width, k.height) != (k0.width, k0.height) or not np.allclose([k.fx, k.fy], [k0.fx, k0.fy], rtol=1e-9, atol=0):
            return None
        o = pose.position - self.origin
        if abs(float(o @ self.surface.normal)) > 1e-9 * max(self.spacing, 1e-300):
            return None
        ab = np.array([o @ self.surface.u_axis, o @ self.surface.v_axis])
        dd = np.linalg.norm(self.cam_uv - ab, axis=1)
        order = np.lexsort((np.arange(len(dd)), dd))  # nearest first, ties by index (as the kernels)
        du = centres[:, 0] - k.cx - k.fx * (self.cam_uv[:, 0] - ab[0]) / focus
        dv = centres[:, 1] - k.cy + k.fy * (self.cam_uv[:, 1] - ab[1]) / focus
        inside = dd < alpha
        w = np.zeros(len(dd))
        if inside.any():
            for norm in (0.0, dd[inside].min()):  # the kernels' normalisation, see aperture_weight
                r = np.clip((alpha - dd) / max(alpha - norm, 1e-30), 0.0, 1.0)
                w = np.where(inside, 1.0 if s == 0 else np.where(r > 0, r ** s, 0.0), 0.0).astype(np.float32)
                if w.sum() >= 1e-30:
                    break
        return order, du, dv, w

    def _refocus(self, pose, k, focus, shifts, out_rgb, out_depth, out_cov, threads):
        wp = warp()
        kp = self.kernels
        order, du, dv, w = shifts
        h, wd = k.height, k.width
        acc = wp.zeros((h, wd), dtype=wp.vec4)
        acc_np = acc.numpy()  # a view of the same memory on the CPU
        wall = float(w.astype(np.float64).sum())
        active = [c for c in order if w[c] > 0]
        cams = wp.array(np.array(active, np.int32), dtype=int)
        params = wp.array(np.array([[du[c], dv[c], w[c]] for c in active], np.float32).reshape(-1, 3), dtype=wp.vec3)
        n = wp.vec3(*self.surface.normal.astype(np.float32))

        def band(r0, r1):
            dim = (r1 - r0, wd)
            # a thread per row: long runs amortise the per-thread cost best here
            wp.launch(kp.refocus_accumulate, dim=(r1 - r0, 1), inputs=[self.colour, cams, params, r0, wd],
                      outputs=[acc], device="cpu")
            if (acc_np[r0:r1, :, 3] == 0).any():
                for c in order:  # nobody in the aperture saw these pixels: the nearest camera that does
                    wp.launch(kp.refocus_fallback, dim=dim, inputs=[self.colour, int(c), float(du[c]), float(dv[c]), r0],
                              outputs=[acc], device="cpu")
                    if not (acc_np[r0:r1, :, 3] == 0).any():
                        break
            wp.launch(kp.refocus_finalize, dim=dim, inputs=[acc, wall, self._view(pose, k, r0), n, float(focus)],
                      outputs=[out_rgb, out_depth, out_cov], device="cpu")

        run_bands(band, h, threads)


def _parallel_rig(surface: PlaneSurface, cameras: list[Camera], rel: np.ndarray):
    """(rotation, intrinsics, principal points (C, 2)) of a parallel planar rig, else None:
    one orientation looking along -normal, centres on the plane, one focal length and size."""
    rot0 = cameras[0].pose.rotation
    k0 = cameras[0].intrinsics
    if not np.allclose(rot0[:, 2], surface.normal, atol=1e-9, rtol=0):
        return None
    scale = max(float(np.abs(rel).max()), 1e-300)
    for cam, p in zip(cameras, rel):
        k = cam.intrinsics
        if not np.allclose(cam.pose.rotation, rot0, atol=1e-9, rtol=0):
            return None
        if (k.width, k.height, k.fx, k.fy) != (k0.width, k0.height, k0.fx, k0.fy):
            return None
        if abs(float(p @ surface.normal)) > 1e-9 * scale:
            return None
    return rot0, k0, np.array([[c.intrinsics.cx, c.intrinsics.cy] for c in cameras])


def sanitize_depth(depth: np.ndarray) -> np.ndarray:
    """Depth tiles for the kernels: float32, with 0, negative, NaN and Inf as 'nothing there'."""
    d = np.array(depth, dtype=np.float32, copy=True)
    bad = ~np.isfinite(d) | (d <= 0)
    d[bad] = 1.0e30
    return np.ascontiguousarray(np.minimum(d, 1.0e30))


def _spacing(uv: np.ndarray) -> float:
    from lfplay.geometry.rig import typical_spacing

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
            import lfplay.playback.sphere  # noqa: F401
        except ImportError:
            pass
    if kind not in _STATE_BUILDERS:
        raise Error(f"{asset.path}: parameterisation {kind!r} is not supported")
    return _STATE_BUILDERS[kind](asset, colour, depth)


register_state_builder(
    "plane",
    lambda asset, colour, depth: PlanarGPUState(asset.surface, asset.cameras, colour, depth, asset.proxies, asset.load_proxy_depth()),
)
