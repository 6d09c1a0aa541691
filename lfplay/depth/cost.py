"""What a depth estimate of a capture would cost here, and whether its views overlap enough to
match: the two questions ``--depth auto`` asks of data that holds no depth
(``lfplay.importers.common.auto_depth``).

The cost is measured, not modelled from constants: the estimate itself
(:func:`lfplay.depth.estimate.estimate_depth`, the same settings) runs on a small sample of
the capture, the central camera and its nearest neighbours on views downscaled to about
``CALIBRATION_SIZE`` pixels, timing its two stages (the full sweep of a first camera, the band
of each camera propagated from its neighbours), its full sweep over as many planes as the
whole capture's would sweep. Both stages then cost in proportion to the pixels matched, so the
prediction scales each stage's time by the pixel ratio and by the number of
cameras that :func:`lfplay.depth.propagate.propagation_order` gives each stage in the whole
capture, and adds the bracket's coarse sweep where the data states no depth range. Fixed
per-launch costs weigh more on the small sample than at full size, so the prediction errs
long.

The overlap is geometric: the fraction of the central camera's view, taken at the scene's
typical depth, that at least two of its nearest neighbours also see (inside their image, in
front of them). Matching needs each point in two other views; a capture whose cameras look
apart (a turntable with few views, a panorama of single shots) has little.
"""

from __future__ import annotations

import time
from dataclasses import replace

import numpy as np

from lfplay.depth.estimate import StageProgress, default_bracket, estimate_depth
from lfplay.depth.match import level_neighbours
from lfplay.depth.propagate import propagation_order
from lfplay.depth.settings import EstimateSettings
from lfplay.depth.views import central_camera, downscale, plane_count, scaled_cameras
from lfplay.geometry.camera import Camera

CALIBRATION_CAMERAS = 9  # the central camera and its nearest neighbours
CALIBRATION_SIZE = 96  # px: the sample's views downscaled to about this shorter side
BRACKET_SIZE = 128  # px: the views of ``auto_bracket``'s coarse sweep (its ``coarse_inverse_depth`` size)
OVERLAP_NEIGHBOURS = 4  # the central camera's neighbours the overlap looks into
OVERLAP_RAYS = 16  # a grid of this many rays a side of the central camera's view


class _Stages(StageProgress):
    """A silent StageProgress that keeps each finished stage's seconds, in order."""

    def __init__(self):
        super().__init__(enabled=False)
        self.seconds: list[float] = []

    def finish(self) -> None:
        self.seconds.append(time.perf_counter() - self._t0)
        super().finish()


def _nearest(cameras: list[Camera], i: int, n: int) -> list[int]:
    p = np.array([c.pose.position for c in cameras], np.float64)
    return [int(j) for j in np.argsort(np.linalg.norm(p - p[i], axis=1), kind="stable")[:n]]


def _pixels(cameras: list[Camera], s: EstimateSettings) -> float:
    """Pixels a view of these cameras is matched at (the estimate's own ``max_size`` downscale)."""
    k = cameras[0].intrinsics
    f = max(1, min(k.width, k.height) // max(int(s.max_size), 1))
    return float((k.width // f) * (k.height // f))


def _full_planes(cameras: list[Camera], s: EstimateSettings, bracket) -> int:
    """The full sweep's plane count of the central camera at the size the estimate matches
    (``plane_count`` grows with the disparity span in pixels, which the sample's downscale
    would shrink): the settings' own, else from ``bracket`` or the rig's wide default."""
    if s.planes:
        return int(s.planes)
    k = cameras[0].intrinsics
    f = max(1, min(k.width, k.height) // max(int(s.max_size), 1))
    cams = scaled_cameras(cameras, f) if f > 1 else cameras
    c0 = central_camera(cams)
    near, far = bracket if bracket is not None else default_bracket(cams)
    return plane_count(cams[c0], [cams[j] for j in level_neighbours(cams, c0, s, True)], near, far)


def predict_seconds(cameras: list[Camera], images, s: EstimateSettings | None = None, *,
                    bracket=None) -> float:
    """Seconds :func:`lfplay.depth.estimate.estimate_depth` would take here for every one of
    ``cameras`` (the kept ones) with settings ``s``, plus the bracket's coarse sweep where
    ``bracket`` ((near, far) the data states) is None (module docstring). Runs a timed estimate
    of a small sample (about a second or less)."""
    s = s or EstimateSettings()
    n = len(cameras)
    c0 = central_camera(cameras)
    sample = _nearest(cameras, c0, min(CALIBRATION_CAMERAS, n))
    k = cameras[0].intrinsics
    f = max(1, min(k.width, k.height) // CALIBRATION_SIZE)
    cams = scaled_cameras([cameras[i] for i in sample], f)
    ims = [downscale(np.asarray(images[i], np.float32), f) if f > 1 else np.asarray(images[i], np.float32)
           for i in sample]
    near, far = default_bracket(cams)
    stages = _Stages()
    estimate_depth(cams, ims, near, far, replace(s, planes=_full_planes(cameras, s, bracket)), progress=stages)
    px_cal = _pixels(cams, s)
    scale = _pixels(cameras, s) / max(px_cal, 1.0)
    order = propagation_order(cameras, range(n), s.reach, s.lanes)
    fresh = sum(1 for _, src in order if not src)
    sample_order = propagation_order(cams, range(len(cams)), s.reach, s.lanes)
    s_fresh = max(1, sum(1 for _, src in sample_order if not src))
    s_band = len(cams) - s_fresh
    t_fresh = stages.seconds[0] if stages.seconds else 0.0
    t_band = stages.seconds[1] if len(stages.seconds) > 1 else 0.0
    per_fresh = t_fresh / s_fresh
    per_band = t_band / s_band if s_band else per_fresh
    total = scale * (per_fresh * fresh + per_band * (n - fresh))
    if bracket is None:  # auto_bracket: one coarse sweep of the central camera on small views
        fb = max(1, min(k.width, k.height) // BRACKET_SIZE)
        total += per_fresh * (k.width // fb) * (k.height // fb) / max(px_cal, 1.0)
    return float(total)


def view_overlap(cameras: list[Camera], depth: float) -> float:
    """The fraction of the central camera's view (an ``OVERLAP_RAYS`` grid of rays to z-depth
    ``depth``) that at least two of its ``OVERLAP_NEIGHBOURS`` nearest cameras also see; 0 with
    fewer than three cameras."""
    if len(cameras) < 3 or not np.isfinite(depth) or depth <= 0:
        return 0.0
    c0 = central_camera(cameras)
    cam = cameras[c0]
    k = cam.intrinsics
    u = (np.arange(OVERLAP_RAYS) + 0.5) * k.width / OVERLAP_RAYS
    v = (np.arange(OVERLAP_RAYS) + 0.5) * k.height / OVERLAP_RAYS
    uu, vv = np.meshgrid(u, v)
    d = np.stack([(uu - k.cx) / k.fx, -(vv - k.cy) / k.fy, -np.ones_like(uu)], -1).reshape(-1, 3)
    pts = cam.pose.position + depth * (d @ cam.pose.rotation.T)  # z-depth ``depth`` in front of it
    seen = np.zeros(len(pts), int)
    for j in _nearest(cameras, c0, OVERLAP_NEIGHBOURS + 1)[1:]:
        kj = cameras[j].intrinsics
        q = (pts - cameras[j].pose.position) @ cameras[j].pose.rotation
        z = -q[:, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            x = kj.fx * q[:, 0] / z + kj.cx
            y = kj.cy - kj.fy * q[:, 1] / z
        seen += ((z > 0) & (x >= 0) & (x <= kj.width) & (y >= 0) & (y <= kj.height)).astype(int)
    return float(np.mean(seen >= 2))
