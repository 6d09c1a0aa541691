"""What every kernel family shares on the host: Warp's start-up, the depth-search settings,
the upload of cameras and tiles, and one launch path (output arrays, row bands, the
extension of uncovered pixels, clipping).

Users call ``Player.render``; ``planar.py`` and ``sphere.py`` subclass :class:`KernelState`
with what differs (the surface's camera lookup and the kernels they launch).
"""

from __future__ import annotations

import numpy as np

from lfplay import kernel_cache
from lfplay.asset.depth import KernelDepth, no_surface
from lfplay.device import DEFAULT_DEVICE, is_cpu
from lfplay.device import _warp as warp  # noqa: F401  (Warp, initialised once; lfplay.playback.state.warp)
from lfplay.errors import Error
from lfplay.geometry.camera import Camera, Intrinsics
from lfplay.geometry.pose import Pose
from lfplay.parallel import SPLIT, bands, default_threads, run_rows, run_tasks
from lfplay.playback.search_settings import SearchSettings
from lfplay.playback.settings import check_iterations, check_search


def search_for_iterations(near: float, far: float, iterations: int, method: str = "march", **kw) -> SearchSettings:
    """Split an iteration budget: ``bisect`` spends all of it on bisection (the seed);
    ``march`` spends half on a disparity march that finds the first surface, half refining."""
    iterations = check_iterations(iterations)  # the checks of RenderSettings' fields
    if check_search(method) == "bisect":
        return SearchSettings(near, far, steps=0, bisect=iterations, cams=1, **kw)
    steps = max(1, (iterations + 1) // 2)
    return SearchSettings(near, far, steps=steps, bisect=iterations - steps, **kw)


# bands per thread for the focus-plane kernels (planar or sphere): one, each of blocks of rows
# from all down the frame. Their pixels all cost about the same (one blend), so more bands only
# add launches and waits; the depth kernels keep SPLIT (their rows cost unevenly, and a core that
# comes back late then holds up less of the frame).
EVEN_SPLIT = 1
# kernel modules of capture stages, left out of playback's compile notice
CAPTURE_MODULES = ("pathtrace", "probes", "depth_estimate")


class KernelState:
    """What every kernel family uploads for one frame: cameras relative to ``self.origin``
    (set by the subclass first: the host subtracts it in float64), colour and depth tiles,
    and the per-view struct. Subclasses set ``self.kernels`` to their kernel module."""

    def _upload(self, cameras: list[Camera], colour, depth) -> np.ndarray:
        """Check and upload tiles and cameras; returns camera centres relative to the origin (C, 3).
        ``colour``: (C, H, W, 3) float tiles, or a ``lfplay.asset.images.ColourAtlas`` (8-bit,
        read in place by the kernels on the CPU: a video frame needs no float32 conversion)."""
        wp = warp()
        # before the first launch: say so if the kernels must compile (once per process: kernel_cache)
        kernel_cache.notice(self.device, "playback", exclude=CAPTURE_MODULES)
        from lfplay.asset.images import ColourAtlas
        c = len(cameras)
        eight = isinstance(colour, ColourAtlas)
        shape = colour.shape if eight else np.shape(colour)
        if len(shape) != 4 or shape[0] != c or shape[3] != 3:
            raise Error(f"colour atlas: expected shape ({c}, H, W, 3), got {tuple(shape)}")
        if shape[1] * shape[2] * 12 >= 2**31 or (eight and colour.atlas.size >= 2**31):
            raise Error(f"colour atlas: a {shape[2]}x{shape[1]} tile is too large (per-tile offsets are 32-bit)")
        if depth is not None and tuple(depth.shape) != tuple(shape[:3]):
            raise Error(f"depth atlas: expected shape {tuple(shape[:3])} to match colour, got {depth.shape}")
        rel = np.array([cam.pose.position for cam in cameras], np.float64) - self.origin
        self.cam_pos = wp.array(rel.astype(np.float32), dtype=wp.vec3, device=self.device)
        self.cam_rot = wp.array(np.array([cam.pose.rotation.T for cam in cameras], np.float32), dtype=wp.mat33, device=self.device)
        self.cam_k = wp.array(np.array([cam.intrinsics.vector() for cam in cameras], np.float32), dtype=wp.vec4, device=self.device)
        t = upload_colour(colour, self.device)
        self._colour_atlas = colour if eight else None
        self.colour = t  # the kernels' ``Tiles``
        self.has_depth = depth is not None
        if depth is None:
            self.depth = wp.zeros((1, 1, 1), dtype=float, device=self.device)
        elif isinstance(depth, KernelDepth):  # a decoded video frame, already in the kernels' form: read in place
            self.depth = wp.array(depth.tiles, dtype=float, device=self.device, copy=not is_cpu(self.device))
        else:
            self.depth = wp.array(sanitize_depth(depth), dtype=float, device=self.device)
        return rel

    def colour_tiles(self) -> np.ndarray:
        """The uploaded colour as (C, H, W, 3) float32 NumPy tiles (for host code; 8-bit
        atlases are converted here)."""
        if self._colour_atlas is not None:
            return self._colour_atlas.tiles()
        return self.colour.f.numpy()

    device = DEFAULT_DEVICE  # a Warp device name (lfplay.device.resolve); subclasses set it before _upload
    _colour_atlas = None  # the ColourAtlas the kernels read, where the colour came as one
    extend = True  # fill coverage-0 pixels from the nearest covered ones (lfplay.kernels.fill)

    def _rig_cameras(self, x: np.ndarray, cell_start: np.ndarray, cell_items: np.ndarray, near: float):
        """The kernels' ``RigCameras``: the uploaded cameras, their surface coordinates x (C, 3)
        and the rig's lookup lists (see ``lfplay.kernels.common.RigCameras``)."""
        wp = warp()
        from lfplay.kernels.lookup import RigCameras

        rc = RigCameras()
        rc.pos, rc.rot, rc.k = self.cam_pos, self.cam_rot, self.cam_k
        rc.x = wp.array(np.asarray(x, np.float32), dtype=wp.vec3, device=self.device)
        rc.cell_start = wp.array(np.asarray(cell_start, np.int32), dtype=int, device=self.device)
        rc.cell_items = wp.array(np.asarray(cell_items, np.int32), dtype=int, device=self.device)
        rc.near = float(near)
        return rc

    def _bands(self, threads):
        """Row bands per frame: several per thread on the CPU, one launch for the whole frame on a GPU."""
        return threads if is_cpu(self.device) else 1

    def _threads(self, threads) -> int:
        """How many threads a frame's launches use: ``threads`` (default ``default_threads()``) on
        the CPU, 1 on a GPU."""
        n = self._bands(threads)
        return default_threads() if n is None else max(1, int(n))

    def _view(self, pose: Pose, k: Intrinsics, row0: int, row_step: int = 1, row_block: int = 1):
        """The kernels' View for the band of rows ``band_row`` gives (default: from row0 on)."""
        wp = warp()
        v = self.kernels.View()
        v.origin = wp.vec3(*(pose.position - self.origin).astype(np.float32))
        v.rot = wp.mat33(*pose.rotation.astype(np.float32).reshape(-1))
        v.k = wp.vec4(*k.vector().astype(np.float32))
        v.row0 = int(row0)
        v.row_step = int(row_step)
        v.row_block = int(row_block)
        return v

    def _search(self, search: SearchSettings):
        """The kernels' ``Search`` struct for host-side settings."""
        sp = self.kernels.Search()
        sp.near, sp.far = float(search.near), float(search.far)
        sp.steps, sp.bisect, sp.cams = int(search.steps), int(search.bisect), int(search.cams)
        sp.tol = float(search.tol)
        sp.cubic = float(search.cubic)
        return sp

    def _outputs(self, k: Intrinsics):
        """Fresh (rgb, depth, coverage) output arrays for one view."""
        wp = warp()
        h, w = k.height, k.width
        return (wp.empty((h, w), dtype=wp.vec3, device=self.device), wp.empty((h, w), dtype=float, device=self.device),
                wp.empty((h, w), dtype=float, device=self.device))

    def _launch(self, kernel, pose: Pose, k: Intrinsics, args: list, threads=None, out=None, span: int = 1,
                split: int = SPLIT, finish: bool = True):
        """The one launch path of every kernel family: ``kernel(view, *args, rgb, depth, coverage)``
        over the frame's rows in bands (``split`` per thread, each of blocks of rows dealt out in
        turn, see ``run_rows``); returns the frame as NumPy (rgb in [0, 1]). ``span`` > 1: a thread renders that many pixels
        of a row, and the kernel takes ``span`` as its last input. ``EVEN_SPLIT`` suits kernels
        whose rows cost alike (focus plane or sphere). ``finish=False``: a first pass that a
        second launch into the same ``out`` completes; returns None."""
        wp = warp()
        out = out or self._outputs(k)
        cols, extra = (k.width, []) if span <= 1 else (-(-k.width // span), [int(span)])

        def band(r0, step, block, n):
            wp.launch(kernel, dim=(n, cols), inputs=[self._view(pose, k, r0, step, block), *args, *extra],
                      outputs=list(out), device=self.device)

        run_rows(band, k.height, self._bands(threads), split=split)
        return self._finish(out, threads) if finish else None

    def _finish(self, out, threads=None):
        """The frame as NumPy: uncovered pixels extended (``extend``, on ``threads`` as the frame's
        launches); rgb in [0, 1] (the kernels clamp)."""
        cov = out[2].numpy()
        todo = cov <= 0  # this round's pixels to fill
        if self.extend and todo.any() and not todo.all():
            wp = warp()
            from lfplay.kernels import fill

            h, w = cov.shape
            n_threads = self._threads(threads)
            n_bands = 2 * n_threads if n_threads > 1 else 1
            near = wp.empty((h, w, 4), dtype=int, device=self.device)
            src = out[2]
            gap = wp.zeros((h, w), dtype=float, device=self.device)
            filled = None  # every pixel to fill (the first round's), flat indices

            def tasks(fn, n):  # on the pool; with one thread (a GPU: one launch each) from this one
                if n_threads > 1:
                    run_tasks(fn, n, n_threads)
                else:
                    for q in range(n):
                        fn(q)

            def by_list(kernel, idx, inputs, outputs):
                """``kernel`` over the pixels of the flat index list ``idx`` in bands (a thread each)."""
                spans = bands(idx.shape[0], n_bands)
                tasks(lambda q: wp.launch(kernel, dim=spans[q][1] - spans[q][0], inputs=[*inputs, idx, spans[q][0]],
                                          outputs=outputs, device=self.device), len(spans))

            for _ in range(2):  # the second round fills rows and columns with no covered pixel
                # the next round's sources and gaps: this round's, and what extend fills
                nxt, gap_nxt = wp.clone(src), wp.clone(gap)
                # the row and column scans in bands at once, only of the rows (and, in blocks, the
                # columns of the box) that hold a pixel to fill, then the extension of those pixels
                rows, (b0, b1, c0, c1) = _box(todo)
                idx = wp.array(np.flatnonzero(todo).astype(np.int32), dtype=int, device=self.device)
                if filled is None:
                    filled = idx
                rows = wp.array(rows, dtype=int, device=self.device)
                # rows: a thread each; columns: a thread per block of adjacent ones (contiguous access)
                blocks = -(-(c1 - c0) // fill.COLUMN_BLOCK)
                scans = ([(0, q0, q1) for q0, q1 in bands(rows.shape[0], n_bands)]
                         + [(1, q0, q1) for q0, q1 in bands(blocks, n_bands)])

                def scan(q, src=src, rows=rows, box=(b0, b1, c0, c1)):
                    a, q0, q1 = scans[q]
                    if a == 0:
                        wp.launch(fill.nearest_covered, dim=q1 - q0, inputs=[src, rows, q0, box[2], box[3]],
                                  outputs=[near], device=self.device)
                    else:
                        wp.launch(fill.nearest_covered_columns, dim=q1 - q0,
                                  inputs=[src, box[2] + q0 * fill.COLUMN_BLOCK, box[3], box[0], box[1]], outputs=[near],
                                  device=self.device)

                tasks(scan, len(scans))
                by_list(fill.extend, idx, [src, out[1], near, gap], [out[0], nxt, gap_nxt])
                src, gap = nxt, gap_nxt
                todo = nxt.numpy() <= 0
                if not todo.any():
                    break
            # filled pixels: the local mean of the border, along rows (into a scratch frame), then
            # along columns (back into the frame)
            tmp = wp.empty((h, w), dtype=wp.vec3, device=self.device)
            by_list(fill.smooth, filled, [out[2], gap, out[0], 0], [tmp])
            by_list(fill.smooth, filled, [out[2], gap, tmp, 1], [out[0]])
        # rgb is in [0, 1] already: the kernels clamp what they write (kernels.common.put), and
        # the extension and smoothing only mix such values
        return out[0].numpy(), out[1].numpy(), cov


def _box(mask: np.ndarray):
    """(the rows that hold a True (int32), (row0, row1, col0, col1): the bounding box, half-open)
    of a non-empty boolean mask."""
    rows, cols = np.flatnonzero(mask.any(axis=1)).astype(np.int32), np.flatnonzero(mask.any(axis=0))
    return rows, (int(rows[0]), int(rows[-1]) + 1, int(cols[0]), int(cols[-1]) + 1)


def sanitize_depth(depth: np.ndarray) -> np.ndarray:
    """Depth tiles for the kernels: float32, with 0, negative, NaN and Inf as 'nothing there'."""
    d = np.array(depth, dtype=np.float32, copy=True)
    bad = no_surface(d)  # lfplay.asset.depth's rule (sky >= 1e9 included)
    d[bad] = 1.0e30
    return np.ascontiguousarray(np.minimum(d, 1.0e30))




def upload_colour(colour, device: str = DEFAULT_DEVICE):
    """The kernels' ``lfplay.kernels.common.Tiles`` for (C, H, W, 3) float tiles or an 8-bit
    ``ColourAtlas``: read in place on the CPU (no copy of C-contiguous float32 tiles or of
    the atlas), copied to a GPU."""
    wp = warp()
    from lfplay.asset.images import ColourAtlas
    from lfplay.kernels.sampling import Tiles

    t = Tiles()
    copy = not is_cpu(device)
    if isinstance(colour, ColourAtlas):
        t.h, t.w = colour.h, colour.w
        t.f = wp.zeros((1, 1, 1), dtype=wp.vec3, device=device)
        t.b = wp.array(colour.atlas, dtype=wp.vec3ub, device=device, copy=copy)
        t.cols, t.is8 = colour.columns, 1
    else:
        a = np.ascontiguousarray(colour, np.float32)
        t.h, t.w = int(a.shape[1]), int(a.shape[2])
        t.f = wp.array(a, dtype=wp.vec3, device=device, copy=copy)
        t.b = wp.zeros((1, 1), dtype=wp.vec3ub, device=device)
        t.cols, t.is8 = 1, 0
    return t
