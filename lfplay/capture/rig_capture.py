"""Capture: render a built-in scene through a rig with the Warp path tracer into an asset.

The stand-in for the seed's Maya + RenderMan capture (Cordingley 2017, sections 7.1 and 7.2): every camera of the
rig, every frame, colour and z-depth; plus reference views rendered directly at held-out
poses (behind, in front of and on the rig surface, between cameras), the ground truth that
``lfplay eval`` scores playback against.
"""

from __future__ import annotations

import contextlib
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from lfplay.asset.writer import AssetWriter
from lfplay.errors import Error
from lfplay.geometry.camera import Camera, Intrinsics
from lfplay.geometry.pose import Pose, matrix_to_quat
from lfplay.geometry.rig import Rig, load_rig


def reference_views(rig: Rig, target_distance: float) -> list[Camera]:
    """Held-out views (pose and intrinsics) that no capture camera has, inside the volume of
    rays that the rig captured.

    Planar rigs: between cameras on the rig plane, behind the plane, in front of it, and
    off-axis looking at the scene, a little narrower than the cameras (a turned view of the
    same field would see rays that no camera saw). Inward spheres: outside the sphere at
    three distances looking at the centre, with the field of view that stays inside the
    cameras' fields (sin(half-fov) <= R sin(camera half-fov) / distance). Outward spheres:
    inside at 0-50 % of the radius, looking in random directions.
    """
    k0 = rig.cameras[0].intrinsics
    narrow = Intrinsics(k0.width, k0.height, k0.fx * 1.25, k0.fy * 1.25, k0.cx, k0.cy)
    views = []
    for name, pose in reference_poses(rig, target_distance):
        k = narrow
        s = rig.surface
        if s.kind == "sphere" and s.facing == "in":
            dist = float(np.linalg.norm(pose.position - s.center))
            half_cam = math.atan(0.5 * k0.height / k0.fy)
            half = 0.9 * math.asin(min(1.0, s.radius * math.sin(half_cam) / dist))
            f = 0.5 * k0.height / math.tan(half)
            k = Intrinsics(k0.width, k0.height, f * k0.fx / k0.fy, f, k0.cx, k0.cy)
        elif s.kind == "sphere":
            k = k0
        views.append(Camera(pose, k, name))
    return views


def reference_poses(rig: Rig, target_distance: float) -> list[tuple[str, Pose]]:
    """The poses of ``reference_views``."""
    s = rig.surface
    out = []
    if s.kind == "plane":
        sp = rig.spacing
        ext = 0.5 * max(np.ptp([s.to_plane_coords(c.pose.position) for c in rig.cameras], axis=0).max(), sp)
        rot = np.stack([s.u_axis, s.v_axis, s.normal], axis=1)
        q = matrix_to_quat(rot)
        target = s.origin - s.normal * target_distance

        def at(a, b, z):
            return s.origin + a * s.u_axis + b * s.v_axis + z * s.normal

        d = target_distance
        out.append(("between", Pose(at(0.5 * sp, 0.5 * sp, 0.0), q)))
        out.append(("between_off", Pose(at(-0.45 * ext, 0.3 * sp, 0.0), q)))
        out.append(("behind", Pose(at(0.3 * sp, -0.2 * sp, 0.15 * d), q)))
        out.append(("front", Pose(at(-0.25 * sp, 0.35 * sp, -0.1 * d), q)))
        out.append(("turned", Pose.look_at(at(0.4 * ext, 0.25 * ext, 0.05 * d), target, s.v_axis)))
    else:
        c, r = s.center, s.radius
        rng = np.random.default_rng(7)
        if s.facing == "in":
            for i, dist in enumerate((1.15, 1.4, 1.8)):
                v = rng.normal(size=3)
                v /= np.linalg.norm(v)
                out.append((f"outside_{i}", Pose.look_at(c + v * r * dist, c, (0, 1, 0))))
        else:
            for i, frac in enumerate((0.0, 0.3, 0.5)):
                p = rng.normal(size=3)
                p = c + p / np.linalg.norm(p) * r * frac
                look = rng.normal(size=3)
                out.append((f"inside_{i}", Pose.look_at(p, p + look, (0, 1, 0))))
    return out


def capture(scene, rig=None, out=None, *, spp: int = 64, frames: int | None = None, references: bool = True,
            seed: int = 0, color_encoding: str = "png", progress: bool = True, threads: int | None = None,
            reference_spp: int | None = None, codec: str | None = None, crf: int | None = None,
            pix_fmt: str | None = None, probes=None, probe_spp: int = 16, workers: int | None = None,
            scheduler: str | None = None, batch: int = 1, device: str | None = None) -> Path:
    """Render ``scene`` through ``rig`` into the asset folder ``out``.

    Args:
        scene: a built-in scene name (``lfplay scenes``) or a Scene.
        rig: a rig dict, rig JSON path or preset name; default: the scene's suggested rig.
        out: the asset folder to write (replaced atomically when the capture completes).
        spp: samples per pixel of every capture camera.
        frames: how many frames to capture (default: all of the scene's).
        references: also render reference views directly at held-out poses.
        reference_spp: samples per pixel for the references (default: ``spp``).
        codec: pack the frames as video ("h264", "h265", "av1", "ffv1") with depth in 16-bit
            FFV1 (quantised in inverse depth), instead of PNG/EXR atlases; crf, pix_fmt: its
            quality and pixel format.
        probes: light probes to record per frame (lfplay.capture.probes: "NXxNYxNZ" over the
            scene's volume, or a JSON list of points); probe_spp: their samples per pixel.
        workers: render on a local Dask cluster of this many single-threaded worker
            processes; scheduler: on the Dask cluster at this address instead (both need the
            ``cluster`` extra, see :mod:`lfplay.capture.cluster`). The asset is the same bit for bit;
            a capture stopped part-way resumes from its staging folder beside ``out``.
        batch: views per cluster task (views of one frame).
        device: where the path tracer runs here: "cpu" (default), "cuda", "cuda:N" or "auto"
            (the camera and reference renders; light probes and cluster workers trace on their CPU).

    Returns:
        The asset path.
    """
    from lfplay.capture import scenes
    from lfplay.device import resolve as resolve_device

    device = resolve_device(device)

    sc = scenes.get(scene) if isinstance(scene, str) else scene
    if out is None:
        raise Error("capture: an output folder is required")
    r = load_rig(rig if rig is not None else sc.suggested_rig)
    n = sc.frames if frames is None else frames
    if isinstance(n, bool) or not isinstance(n, int) or not 1 <= n <= sc.frames:
        raise Error(f"frames: expected an integer from 1 to {sc.frames} for scene {sc.name!r}, got {frames!r}")
    if isinstance(spp, bool) or not isinstance(spp, int) or spp < 1:
        raise Error(f"spp: expected a positive integer, got {spp!r}")
    refs = reference_views(r, sc.plane_distance or _target_distance(r, sc)) if references else []
    total = n * len(r.cameras) + len(refs)
    bar = _progress(total, f"capture {sc.name}", progress)
    k0 = r.cameras[0].intrinsics
    scene_info = {"name": sc.name, "source": "builtin", "spp": spp, "description": sc.description}
    # every view, in the order the writer takes them: frame-major capture cameras, then references
    jobs = [ViewJob(f, cam, spp, seed) for f in range(n) for cam in r.cameras]
    jobs += [ViewJob(0, cam, reference_spp or spp, seed + 1) for cam in refs]
    try:
        video = {}
        if codec is not None:
            video = dict(color_encoding="video", codec=codec, crf=crf, pix_fmt=pix_fmt, depth_encoding="ffv1")
        else:
            video = dict(color_encoding=color_encoding)
        if workers is None and scheduler is None:
            source = contextlib.nullcontext(_render_in_process(sc, jobs, threads, bar, device))
        else:
            from lfplay.capture.cluster import cluster_views

            source = cluster_views(sc, jobs, out, workers=workers, scheduler=scheduler, batch=batch, bar=bar,
                                   log=_stderr if progress else None)
        # the scene's fade, in proportion to the frames captured (none for a short excerpt)
        loop_blend = None if sc.loop_blend is None or n < 2 else min(round(sc.loop_blend * n / sc.frames), n - 1)
        with source as views, AssetWriter(out, r.cameras, r.surface, rig_spec=r.spec, fps=sc.fps, scene=scene_info,
                                          loop_blend=loop_blend, **video) as w:
            for f in range(n):
                colour = np.empty((len(r.cameras), k0.height, k0.width, 3), np.float32)
                depth = np.empty((len(r.cameras), k0.height, k0.width), np.float32)
                for i in range(len(r.cameras)):
                    colour[i], depth[i] = next(views)
                w.add_frame(colour, depth)
            for cam in refs:
                rgb, dep = next(views)
                w.add_reference(cam.name, cam, rgb)
            if probes is not None:
                from .probes import capture_probes

                capture_probes(w, sc, probes, n, spp=probe_spp, seed=seed, threads=threads, device=device)
            if sc.plane_distance:
                w.extra["focus_distance"] = float(sc.plane_distance)
            w.extra["default_pose"] = sc.default_view.to_json()
    finally:
        bar.close()
    return Path(out)


@dataclass(frozen=True)
class ViewJob:
    """One view to path-trace: camera ``camera`` at scene frame ``frame`` with ``spp`` and ``seed``."""

    frame: int
    camera: Camera
    spp: int
    seed: int


def _render_in_process(sc, jobs: list[ViewJob], threads, bar, device=None):
    """(rgb, depth) of each job in order, rendered here (the band threads of lfplay.parallel,
    or one launch a view on a GPU ``device``)."""
    from . import scenes

    for job in jobs:
        out = scenes.render(sc, job.camera, spp=job.spp, frame=job.frame, seed=job.seed, threads=threads,
                            device=device)
        bar.update(1)
        yield out


def _stderr(msg: str) -> None:
    import sys

    print(msg, file=sys.stderr, flush=True)


def _target_distance(r: Rig, sc) -> float:
    near, far = sc.depth_range
    return 2 * near * far / (near + far)


class _NoBar:
    def update(self, n=1):
        pass

    def close(self):
        pass


def _progress(total: int, desc: str, enabled: bool):
    if not enabled:
        return _NoBar()
    try:
        from tqdm import tqdm
    except ImportError:
        return _NoBar()
    return tqdm(total=total, desc=desc, unit="view", leave=False, dynamic_ncols=True)
