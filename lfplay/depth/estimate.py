"""Per-camera depth estimated from the views themselves (``--depth estimate``): the public
API of ``lfplay.depth`` (:func:`estimate_depth`, :func:`estimate_camera`,
:func:`auto_bracket`, :class:`StageProgress`), used by ``lfplay.importers.common`` and
``lfplay.capture.pack``.

For one camera (the reference), a plane sweep over its neighbours
(:mod:`lfplay.depth.sweep`), every cost slice filtered edge-aware and the least cost taken
per pixel (:mod:`lfplay.depth.filter`; the step is :func:`lfplay.depth.match.camera_level`).

For all the cameras of a capture (:func:`estimate_depth`), only the first camera (the one
nearest the centroid, and any camera far from every camera estimated before it) pays for
the whole sweep: the others are taken in
:func:`~lfplay.depth.propagate.propagation_order`, each seeded with its two nearest
estimated cameras' depth forward-warped into it, and matched on only ``band`` planes per
pixel around that seed (:mod:`lfplay.depth.propagate`). The band's planes are relative to
each pixel's seed; the guided filter then averages a correction over its window, so a
seed's own noise at the scale of that window passes through: a warped full-resolution
depth has little, an upsampled coarse one much (which is why the pyramid below smooths its
seed first).

``coarse_size`` > 0 adds a resolution pyramid to the full sweep (for large views): the sweep
on views halved while their shorter side stays at least ``coarse_size``, then at each finer
level a band around the coarser estimate, smoothed and split at its edges
(:func:`~lfplay.depth.match.band_planes`).

The bracket ``(near, far)`` is the importer's where the data states one (the HCI
benchmark's disparity range), else :func:`auto_bracket` finds it with a coarse sweep over a
wide range on downscaled views.
"""

from __future__ import annotations

import math
import time
from concurrent.futures import ThreadPoolExecutor

import numpy as np

from lfplay.depth.match import camera_level, level_neighbours, pyramid_factors
from lfplay.depth.propagate import from_sources, propagation_order, waves
from lfplay.depth.settings import EstimateSettings
from lfplay.depth.views import Pyramid, central_camera, downscale, neighbours, scaled_cameras, upsample_inv
from lfplay.errors import Error
from lfplay.geometry.camera import Camera


class StageProgress:
    """A progress line per stage of the estimate on stderr: on a terminal one line that counts
    the cameras as they finish, elsewhere (a log, a pipe) one plain line per finished stage,
    ``depth estimate: stage N/M NAME ... S s``. Stages are added as a caller plans them
    (:func:`estimate_depth` adds its own to those its caller added)."""

    def __init__(self, enabled: bool = True, stream=None):
        import sys

        self.enabled = bool(enabled)
        self.stream = stream if stream is not None else sys.stderr
        self.total = 0
        self.done = 0
        try:
            self.tty = bool(self.stream.isatty())
        except (AttributeError, ValueError):
            self.tty = False
        self._name, self._t0 = "", 0.0

    def plan(self, n: int) -> None:
        """``n`` more stages (a caller's own, such as the bracket)."""
        self.total += int(n)

    def plan_rest(self, n: int) -> None:
        """At least ``n`` stages after those done: what :func:`estimate_depth` plans, so that a
        caller that planned them ahead (:func:`estimate_stages`, for a first line that counts
        every stage) does not count them twice."""
        self.total = max(self.total, self.done + int(n))

    def start(self, name: str) -> None:
        self._name, self._t0 = name, time.perf_counter()
        self.tick(0, 0)

    def tick(self, k: int, n: int) -> None:
        if self.enabled and self.tty:
            count = f", {k}/{n} cameras" if n else ""
            print(f"\r\x1b[Kdepth estimate: stage {self.done + 1}/{self.total} {self._name}{count}, "
                  f"{time.perf_counter() - self._t0:.1f} s", end="", file=self.stream, flush=True)

    def finish(self) -> None:
        self.done += 1
        if self.enabled:
            line = (f"depth estimate: stage {self.done}/{self.total} {self._name} ... "
                    f"{time.perf_counter() - self._t0:.1f} s")
            print(("\r\x1b[K" if self.tty else "") + line, file=self.stream, flush=True)


def _level_name(f: int, first: bool) -> str:
    res = "full resolution" if f == 1 else f"1/{f} resolution"
    return f"{'sweep' if first else 'refine'} at {res}"


def _propagate(cameras, pyr: Pyramid, factors, which, nbs, near, far, s: EstimateSettings, impl, threads,
               prog: StageProgress | None) -> dict:
    """Every camera of ``which``: a full estimate where :func:`propagation_order` starts afresh,
    else the band of ``s.band`` planes at full resolution around its sources' depth warped into
    it (:func:`warp_inverse_depth`, holes :func:`fill_background`), matched against its own
    neighbours. A camera whose neighbours have been estimated already knows its depth within a
    pixel or two nearly everywhere, so a narrow band finds it; only the first cameras pay for
    the whole sweep."""
    order = propagation_order(cameras, which, s.reach, s.lanes)
    fresh = [i for i, src in order if not src]
    if prog is not None:
        prog.plan_rest(2)
        prog.start(f"full sweep ({len(fresh)} camera{'s' if len(fresh) != 1 else ''})")
    inv: dict = {}
    for n, i in enumerate(fresh):
        prev = None
        for L, f in enumerate(factors):
            prev = camera_level(pyr, f, i, nbs[i][0 if L == 0 else 1], prev, near, far, s, impl, threads)
        inv[i] = prev
        if prog is not None:
            prog.tick(n + 1, len(fresh))
    for f in factors[:-1]:
        pyr.release(f)
    if prog is not None:
        prog.finish()
        prog.start(f"band around the neighbours' depth ({len(order) - len(fresh)} cameras)")
    n = 0

    def one(entry):
        i, src = entry
        return i, from_sources(pyr, i, {j: inv[j] for j in src}, nbs[i][1], near, far, s, impl, threads)

    # a wave's cameras on threads of their own: their launches share the row-band pool, so one
    # camera's host steps (seed, planes, picking) run while another's kernels do
    with ThreadPoolExecutor(max(1, int(s.lanes)), thread_name_prefix="lfplay-depth") as ex:
        for wave in waves(order, s.lanes):
            for i, d in (ex.map(one, wave) if len(wave) > 1 else map(one, wave)):
                inv[i] = d
            n += len(wave)
            if prog is not None:
                prog.tick(n, len(order) - len(fresh))
    if prog is not None:
        prog.finish()
    return inv


def _estimate(cameras: list[Camera], images, which, near: float, far: float, s: EstimateSettings, impl: str,
              threads, prog: StageProgress | None) -> dict[int, np.ndarray]:
    """{i: (H, W) inverse depth} at the views' own size, level by level over all of ``which``."""
    which = list(which)
    k = cameras[0].intrinsics
    factors = pyramid_factors(k.height, k.width, s.coarse_size)
    pyr = Pyramid(cameras, images, factors)
    for i in which:
        if not neighbours(cameras, i, 1, 0.0):
            raise Error(f"depth estimate: camera {cameras[i].name!r} has no neighbour looking the same way")
    nbs = {i: (level_neighbours(cameras, i, s, True), level_neighbours(cameras, i, s, False)) for i in which}
    if s.propagate and len(which) > 1:
        return _propagate(cameras, pyr, factors, which, nbs, near, far, s, impl, threads, prog)
    if prog is not None:
        prog.plan_rest(len(factors))
    inv: dict = {}
    for L, f in enumerate(factors):
        if prog is not None:
            prog.start(_level_name(f, L == 0))
        for n, i in enumerate(which):
            inv[i] = camera_level(pyr, f, i, nbs[i][0 if L == 0 else 1], inv.get(i), near, far, s, impl, threads)
            if prog is not None:
                prog.tick(n + 1, len(which))
        pyr.release(f)
        if prog is not None:
            prog.finish()
    return inv


def estimate_camera(i: int, cameras: list[Camera], images, near: float, far: float,
                    s: EstimateSettings | None = None, *, impl: str = "warp", threads=None) -> np.ndarray:
    """(H, W) float32 z-depth of camera i from its neighbours (module docstring), at the views'
    own size (no ``max_size`` downscale: :func:`estimate_depth` applies that)."""
    s = s or EstimateSettings()
    inv = _estimate(cameras, images, [i], near, far, s, impl, threads, None)[i]
    return (1.0 / inv).astype(np.float32)


def estimate_depth(cameras: list[Camera], images, near: float, far: float, s: EstimateSettings | None = None, *,
                   which=None, impl: str = "warp", progress=False) -> dict[int, np.ndarray]:
    """{camera index: (H, W) z-depth} for the cameras in ``which`` (default all), each from its
    neighbours among ``cameras`` (pass only the cameras that may be used: never a hold-out).

    ``progress``: True for a line per stage on stderr, or a :class:`StageProgress` that the
    caller has planned its own stages on."""
    which = list(range(len(cameras))) if which is None else list(which)
    s = s or EstimateSettings()
    prog = progress if isinstance(progress, StageProgress) else (StageProgress() if progress else None)
    k0 = cameras[0].intrinsics
    f = max(1, min(k0.width, k0.height) // max(int(s.max_size), 1))
    full = (k0.height, k0.width)
    if f > 1:
        images = [downscale(im, f) for im in images]
        cameras = scaled_cameras(cameras, f)
    inv = _estimate(cameras, images, which, near, far, s, impl, None, prog)
    out = {}
    for i in which:
        z = (1.0 / inv[i]).astype(np.float32)
        out[i] = z if f == 1 else _upsample_depth(z, full)
    return out


def estimate_stages(cameras: list[Camera], s: EstimateSettings | None = None, which=None) -> int:
    """The stages :func:`estimate_depth` reports for these arguments: the full sweep and the
    band (``propagate``, more than one camera), else one per pyramid level."""
    s = s or EstimateSettings()
    n = len(cameras) if which is None else len(list(which))
    if s.propagate and n > 1:
        return 2
    k = cameras[0].intrinsics
    f = max(1, min(k.width, k.height) // max(int(s.max_size), 1))
    return len(pyramid_factors(k.height // f, k.width // f, s.coarse_size))


def _upsample_depth(z: np.ndarray, shape) -> np.ndarray:
    """(h, w) z-depth -> ``shape`` (H, W), bilinear in inverse depth (pixel centres aligned)."""
    inv = upsample_inv(1.0 / z.astype(np.float64), shape)
    return (1.0 / inv).astype(np.float32)


def coarse_inverse_depth(cameras, images, near: float, far: float, refs=None, size: int = 128,
                         s: EstimateSettings | None = None) -> np.ndarray:
    """Per-pixel inverse depths (flattened, all ``refs``) of a coarse sweep on views downscaled to ~``size`` px."""
    k = cameras[0].intrinsics
    f = max(1, min(k.width, k.height) // size)
    small = [downscale(im, f) for im in images]
    cams = scaled_cameras(cameras, f)
    s = s or EstimateSettings(neighbours=4, planes=48)
    refs = [central_camera(cameras)] if refs is None else refs
    vals = []
    for i in refs:
        z = estimate_camera(i, cams, small, near, far, s)
        b = max(1, min(z.shape) // 16)
        vals.append((1.0 / z[b:-b, b:-b]).ravel())
    return np.concatenate(vals)


def default_bracket(cameras: list[Camera]) -> tuple[float, float]:
    """A wide bracket from the rig alone: disparities of W/4 .. 0.25 px at the typical neighbour spacing."""
    p = np.array([c.pose.position for c in cameras])
    dd = np.linalg.norm(p[:, None] - p[None], axis=-1)
    dd[dd == 0] = np.inf
    b = float(np.median(dd.min(axis=1)))
    if not math.isfinite(b) or b <= 0:
        raise Error("depth estimate: the cameras share one centre; no baseline to match over")
    k = cameras[0].intrinsics
    fb = max(k.fx, k.fy) * b
    return fb / (0.25 * k.width), fb / 0.25


def auto_bracket(cameras: list[Camera], images) -> tuple[float, float]:
    """(near, far) of the scene from a coarse sweep over :func:`default_bracket` (2nd..98th
    percentile of the central camera's inverse depth, widened)."""
    near, far = default_bracket(cameras)
    inv = coarse_inverse_depth(cameras, images, near, far)
    lo, hi = np.percentile(inv, [2, 98])
    span = max(hi - lo, 0.05 * hi)
    lo, hi = max(lo - 0.25 * span, 1.0 / far), min(hi + 0.25 * span, 1.0 / near)
    return 1.0 / hi, 1.0 / lo
