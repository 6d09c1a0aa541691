"""Playback state for planar assets (Cordingley 2017, sections 7.3-7.6): the rig plane's camera grid, the
refocus fast path, and the launches of the planar kernels.

What is planar here is the camera lookup (a uniform grid of cells over the rig plane) and
the refocus path; uploads, search settings and the launch are shared (``state.py``).
"""

from __future__ import annotations

import numpy as np

from lfplay.device import is_cpu
from lfplay.errors import Error
from lfplay.geometry.camera import Camera, Intrinsics
from lfplay.geometry.pose import Pose
from lfplay.geometry.surfaces import PlaneSurface, typical_spacing
from lfplay.kernels.reliability import NEAR_POWER
from lfplay.playback.aperture import aperture_weights
from lfplay.parallel import run_rows
from lfplay.playback.search_settings import SearchSettings
from lfplay.playback.state import EVEN_SPLIT, KernelState, sanitize_depth, warp


# pixels a thread of the focus-plane fast kernel renders (kernels/planar.py render_focus_fast),
# and of the depth kernel's run form (render_depth_runs)
FOCUS_SPAN = 64
DEPTH_SPAN = 32


class PlanarState(KernelState):
    """Everything the planar kernels read for one frame, uploaded once and reused.

    Args:
        surface: the rig plane.
        cameras: capture cameras, atlas order.
        colour: (C, H, W, 3) float32 tiles.
        depth: (C, H, W) float32 z-depth tiles or None.
        proxies: depth-proxy cameras (depth maps with no colour) or [].
        proxy_depth: (P, H', W') float32 or None.
        device: a Warp device name (see ``lfplay.device.resolve``).
    """

    def __init__(self, surface: PlaneSurface, cameras: list[Camera], colour: np.ndarray, depth, proxies=(), proxy_depth=None,
                 device: str = "cpu"):
        wp = warp()
        from lfplay.kernels import planar

        self.device = device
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
        x = np.concatenate([uv, np.zeros((len(uv), 1))], axis=1)  # surface coordinates (u, v, 0)
        rig.cams = self._rig_cameras(x, self.cell_start, self.cell_items, self.cell)
        rig.grid_origin = wp.vec2(*self.grid_origin.astype(np.float32))
        rig.cell = float(self.cell)
        rig.gnx, rig.gny = int(self.gnx), int(self.gny)
        self.parallel = _parallel_rig(surface, cameras, rel)
        _joint_view(rig, self.parallel, cameras, rel)
        self.rig = rig
        self.allow_refocus = True  # the refocus fast path where it applies (tests switch it off)
        # the run-of-pixels forms of the focus-plane and depth kernels on the CPU (a GPU keeps a
        # thread per pixel); tests compare them with the general ones
        self.run_form = is_cpu(device)
        self.proxies = list(proxies)
        if self.proxies:
            self.p_pos = wp.array((np.array([p.pose.position for p in self.proxies]) - self.origin).astype(np.float32), dtype=wp.vec3, device=self.device)
            self.p_rot = wp.array(np.array([p.pose.rotation.T for p in self.proxies], np.float32), dtype=wp.mat33, device=self.device)
            self.p_k = wp.array(np.array([p.intrinsics.vector() for p in self.proxies], np.float32), dtype=wp.vec4, device=self.device)
            self.p_dep = wp.array(sanitize_depth(proxy_depth), dtype=float, device=self.device)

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
        kp = self.kernels
        if focus == "depth":
            proxy = bool(self.proxies)
            if not proxy and not self.has_depth:
                raise Error("focus='depth': this asset has no depth; pass a focus distance instead")
            occ = bool(search.occlusion and self.has_depth)
            sargs = [self.p_pos, self.p_rot, self.p_k, self.p_dep] if proxy else [self.cam_pos, self.cam_rot, self.cam_k, self.depth]
            args = [self.rig, self.colour, self.depth, *sargs, self._search(search), float(alpha), float(s)]
            if self.run_form and not proxy:
                return self._launch(kp.render_depth_runs[occ], pose, k, args, threads, span=DEPTH_SPAN)
            return self._launch(kp.render_depth[(occ, proxy)], pose, k, args, threads)
        f = float(focus)
        shifts = self._refocus_shifts(pose, k, f, alpha, s) if self.allow_refocus else None
        if shifts is not None:
            out = self._outputs(k)
            self._refocus(pose, k, f, shifts, *out, threads)
            return self._finish(out, threads)
        args = [self.rig, self.colour, self.depth, f, float(alpha), float(s)]
        if self.run_form:
            return self._launch(kp.render_focus_fast, pose, k, args, threads, span=FOCUS_SPAN, split=EVEN_SPLIT)
        return self._launch(kp.render_focus, pose, k, args, threads, split=EVEN_SPLIT)

    # ------------------------------------------------------------------ refocus path
    def _refocus_shifts(self, pose: Pose, k: Intrinsics, focus: float, alpha: float, s: float):
        """Per-camera (order, du, dv, weight, near weight, aperture distance) when the
        refocus fast path applies, else None (the near weight and the distance: the reliability
        rule's, ``kernels/reliability.py``).

        It applies when the rig's cameras are parallel (one orientation, looking along
        -normal, centres on the plane, one focal length and size; shifted sensors allowed)
        and the viewer sits on the rig plane with that orientation, focal length and size:
        then the focus point of pixel (u, v) projects into camera c at (u + du_c, v + dv_c)
        for the whole frame, du_c = cx_c - cx - fx (a_c - a) / f and
        dv_c = cy_c - cy + fy (b_c - b) / f (the ratios of Cordingley 2017, section 7.4).
        """
        if self.parallel is None:
            return None
        rot0, k0, centres = self.parallel
        # (plain comparisons: np.allclose costs 20 us a call, a sixth of a refocus frame's host work)
        if float(np.abs(pose.rotation - rot0).max()) > 1e-9:
            return None
        if (k.width, k.height) != (k0.width, k0.height) or abs(k.fx - k0.fx) > 1e-9 * abs(k0.fx) or abs(k.fy - k0.fy) > 1e-9 * abs(k0.fy):
            return None
        o = pose.position - self.origin
        if abs(float(o @ self.surface.normal)) > 1e-9 * max(self.spacing, 1e-300):
            return None
        ab = np.array([o @ self.surface.u_axis, o @ self.surface.v_axis])
        dd = np.linalg.norm(self.cam_uv - ab, axis=1)
        order = np.lexsort((np.arange(len(dd)), dd))  # nearest first, ties by index (as the kernels)
        du = centres[:, 0] - k.cx - k.fx * (self.cam_uv[:, 0] - ab[0]) / focus
        dv = centres[:, 1] - k.cy + k.fy * (self.cam_uv[:, 1] - ab[1]) / focus
        inside, w = aperture_weights(dd, alpha, s)
        dmin = float(np.where(inside, dd, alpha).min())
        ratio = np.clip((alpha - dd) / max(alpha - dmin, 1e-30), 0.0, 1.0)
        near = np.where(w > 0, ratio ** NEAR_POWER, 0.0).astype(np.float32)
        return order, du, dv, w.astype(np.float32), near, dd

    def _refocus(self, pose, k, focus, shifts, out_rgb, out_depth, out_cov, threads):
        wp = warp()
        order, du, dv, w, near, dist = shifts
        h, wd = k.height, k.width
        active = order[w[order] > 0]
        dev = self.device
        args = [self.colour, wp.array(active.astype(np.int32), dtype=int, device=dev),
                wp.array(np.stack([du[active], dv[active], w[active]], 1).astype(np.float32), dtype=wp.vec3, device=dev),
                wp.array(np.stack([near[active], dist[active]], 1).astype(np.float32), dtype=wp.vec2, device=dev),
                wp.array(order.astype(np.int32), dtype=int, device=dev),
                wp.array(np.stack([du[order], dv[order]], 1).astype(np.float32), dtype=wp.vec2, device=dev),
                wp.vec3(*self.surface.normal.astype(np.float32)), float(focus),
                wp.empty((h, wd), dtype=wp.vec4, device=dev),  # each row's accumulators (a thread zeroes its own)
                wp.empty((h, wd), dtype=float, device=dev)]
        run_rows(lambda r0, step, block, n: wp.launch(self.kernels.refocus_rows, dim=(n, 1),
                                                      inputs=[self._view(pose, k, r0, step, block), *args],
                                                      outputs=[out_rgb, out_depth, out_cov], device=dev),
                 h, self._bands(threads), split=1)


# how far a rig may be from parallel and still count as parallel: the rounding of a rig stored
# in single precision (a Blender capture's camera axis and its fitted plane's normal differ by
# 1.4e-7; with 1e-9 no tilted capture counted, and its views lost the joint-view tests). The
# joint view's slack (1e-4 of its size, ``kernels/planar.py`` in_view) covers far more.
PARALLEL_TOL = 1e-6


def _parallel_rig(surface: PlaneSurface, cameras: list[Camera], rel: np.ndarray):
    """(rotation, intrinsics, principal points (C, 2)) of a parallel planar rig, else None:
    one orientation looking along -normal, centres on the plane, one focal length and size
    (to ``PARALLEL_TOL``)."""
    rot0 = cameras[0].pose.rotation
    k0 = cameras[0].intrinsics
    if not np.allclose(rot0[:, 2], surface.normal, atol=PARALLEL_TOL, rtol=0):
        return None
    scale = max(float(np.abs(rel).max()), 1e-300)
    # every camera at once (np.allclose's tests, a NaN failing them)
    rots = np.array([cam.pose.rotation for cam in cameras])
    ks = np.array([(c.intrinsics.width, c.intrinsics.height, c.intrinsics.fx, c.intrinsics.fy) for c in cameras],
                  np.float64)
    if not (np.all(np.abs(rots - rot0) <= PARALLEL_TOL) and np.all(ks[:, :2] == (k0.width, k0.height))
            and np.all(np.abs(ks[:, 2:] - (k0.fx, k0.fy)) <= PARALLEL_TOL * np.abs((k0.fx, k0.fy)))
            and np.all(np.abs(np.asarray(rel, np.float64) @ surface.normal) <= PARALLEL_TOL * scale)):
        return None
    return rot0, k0, np.array([[c.intrinsics.cx, c.intrinsics.cy] for c in cameras])


def _joint_view(rig, parallel, cameras: list[Camera], rel: np.ndarray) -> None:
    """Set the planar kernels' joint field of view of a parallel rig (``kernels/planar.py``
    ``in_view``); any other rig gets no test (view_ok = 0)."""
    wp = warp()
    rig.view_ok = 0
    rig.view_x, rig.view_y = wp.vec3(1.0, 0.0, 0.0), wp.vec3(0.0, 1.0, 0.0)
    rig.view_ab, rig.view_slope = wp.vec4(0.0), wp.vec4(0.0)
    if parallel is None:
        return
    rot0, k0, centres = parallel
    a, b = rel @ rot0[:, 0], rel @ rot0[:, 1]
    cx, cy = centres[:, 0], centres[:, 1]
    rig.view_ok = 1
    rig.view_x, rig.view_y = wp.vec3(*rot0[:, 0].astype(np.float32)), wp.vec3(*rot0[:, 1].astype(np.float32))
    rig.view_ab = wp.vec4(float(a.min()), float(a.max()), float(b.min()), float(b.max()))
    rig.view_slope = wp.vec4(float(cx.max() / k0.fx), float((k0.width - cx.min()) / k0.fx),
                             float((k0.height - cy.min()) / k0.fy), float(cy.max() / k0.fy))


def _spacing(uv: np.ndarray) -> float:
    pts = np.concatenate([uv, np.zeros((len(uv), 1))], axis=1)
    return typical_spacing(pts)


