"""Spherical light fields: per-pixel cost against camera count, and error against ground truth.

``run(quick)`` returns a dict for the benchmark suite:

- ``camera_count_cost_ratio``: render time per pixel with 2,000 cameras divided by that
  with 200 (same scene, tile size, view and aperture = each rig's spacing); the cube-map
  lookup should keep it near 1 (the goal: within 20 %).
  ``camera_count_cost_ratio_focus_sphere`` is the same for focus-sphere renders (no depth
  search, no occlusion fallbacks: the lookup and blend alone).
- ``ms_per_frame`` / ``ms_per_frame_focus_sphere``: median single-thread render times.
- ``mean_list``: mean cube-map list length per camera count.
- ``psnr_inward_db`` / ``psnr_outward_db``: against exact analytic ground truth.
- ``psnr_pathtraced_object_db`` (full run only): the built-in path-traced ``object`` scene,
  captured at ``spp_capture`` and compared with direct renders at ``spp_reference``.
"""

from __future__ import annotations

import math
import statistics
import time

import numpy as np


def _psnr(a, b) -> float:
    e = float(np.mean((np.asarray(a, np.float64) - np.asarray(b, np.float64)) ** 2))
    return 10 * math.log10(1.0 / max(e, 1e-20))


def _state(count: int, res: int, facing: str = "in"):
    import lfplay.playback.sphere as S
    import lfplay.reference.sphere as R
    from lfplay.geometry.rig import load_rig
    from lfplay.playback.state import search_for_iterations

    if facing == "in":
        spec = {"kind": "sphere", "facing": "in", "count": count, "radius": 2.0, "resolution": [res, res], "fov_y_deg": 50.0}
        scene = R.object_scene()
    else:
        spec = {"kind": "sphere", "facing": "out", "count": count, "radius": 0.3, "resolution": [res, res], "fov_y_deg": 90.0}
        scene = R.room_scene()
    rig = load_rig(spec)
    colour, depth = scene.capture(rig.cameras)
    st = S.SphereState(rig.surface, rig.cameras, colour, depth)
    fin = depth[np.isfinite(depth)]
    return rig, scene, st, search_for_iterations(float(fin.min()), float(fin.max()), 16)


def _time(fn, repeats: int) -> float:
    fn()  # warm-up (compiles or loads the kernels, builds the lookup)
    ts = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t0)
    return statistics.median(ts)


def run(quick: bool = True) -> dict:
    from lfplay.geometry.camera import Camera, Intrinsics
    from lfplay.geometry.pose import Pose

    size = 96 if quick else 192
    repeats = 9 if quick else 25
    k = Intrinsics.from_fov(size, size, math.degrees(2 * math.atan(0.7 / 3.0)))
    poses = [Pose.look_at(np.array(e) / np.linalg.norm(e) * 3.0, (0, 0, 0)) for e in ((0.3, 0.5, 1.0), (-1, -0.2, 0.3))]
    out: dict = {"ms_per_frame": {}, "mean_list": {}, "output": [size, size], "tile": [24, 24], "threads": 1}
    states = {count: _state(count, 24) for count in (200, 2000)}
    frames = {}
    for count, (rig, scene, st, sp) in states.items():
        lk, _ = st.lookup(st.spacing)
        out["mean_list"][count] = lk.mean_list
        frames[count] = (
            lambda st=st, sp=sp: [st.render(p, k, focus="depth", alpha=st.spacing, s=1.0, search=sp, threads=1) for p in poses],
            lambda st=st: [st.render(p, k, focus=1.5, alpha=st.spacing, s=1.0, threads=1) for p in poses],
        )
    # interleaved repeats, so that load from other processes hits both camera counts alike
    times = {(c, m): [] for c in states for m in (0, 1)}
    for key in times:
        frames[key[0]][key[1]]()  # warm-up: kernels loaded, lookups built
    for _ in range(repeats):
        for key in times:
            t0 = time.perf_counter()
            frames[key[0]][key[1]]()
            times[key].append((time.perf_counter() - t0) / len(poses))
    per_px = {c: statistics.median(times[(c, 0)]) / (size * size) for c in states}
    per_px_fs = {c: statistics.median(times[(c, 1)]) / (size * size) for c in states}
    out["ms_per_frame"] = {c: statistics.median(times[(c, 0)]) * 1e3 for c in states}
    out["ms_per_frame_focus_sphere"] = {c: statistics.median(times[(c, 1)]) * 1e3 for c in states}
    psnr_in = {}
    for count, (rig, scene, st, sp) in states.items():
        rgb, _, _ = st.render(poses[0], k, focus="depth", alpha=st.spacing, s=1.0, search=sp)
        psnr_in[count] = _psnr(rgb, scene.render(Camera(poses[0], k))[0])
    out["camera_count_cost_ratio"] = per_px[2000] / per_px[200]
    out["camera_count_cost_ratio_focus_sphere"] = per_px_fs[2000] / per_px_fs[200]
    out["psnr_inward_24px_tiles_db"] = psnr_in

    rig, scene, st, sp = _state(200, 48, "out")
    kk = Intrinsics.from_fov(64, 64, 60.0)
    rng = np.random.default_rng(0)
    vals = []
    for _ in range(4 if quick else 12):
        h = rng.normal(size=3)
        h *= 0.6 * 0.3 * rng.uniform(0.2, 1.0) / np.linalg.norm(h)
        q = rng.normal(size=4)
        pose = Pose(h, q / np.linalg.norm(q))
        rgb, _, _ = st.render(pose, kk, focus="depth", alpha=st.spacing, s=1.0, search=sp)
        vals.append(_psnr(rgb, scene.render(Camera(pose, kk))[0]))
    out["psnr_outward_db"] = {"min": min(vals), "median": statistics.median(vals)}

    if not quick:
        out.update(_pathtraced_object())
    return out


def _pathtraced_object(spp_capture: int = 64, spp_reference: int = 256) -> dict:
    """The built-in ``object`` scene through its suggested 200-camera inward rig."""
    import lfplay.playback.sphere as S
    from lfplay.capture import scenes
    from lfplay.geometry.camera import Camera, Intrinsics
    from lfplay.geometry.pose import Pose
    from lfplay.geometry.rig import load_rig
    from lfplay.playback.state import search_for_iterations

    sc = scenes.get("object")
    rig = load_rig(sc.suggested_rig)
    caps = [scenes.render(sc, c, spp=spp_capture, seed=i) for i, c in enumerate(rig.cameras)]
    colour = np.stack([c[0] for c in caps])
    depth = np.stack([c[1] for c in caps])
    st = S.SphereState(rig.surface, rig.cameras, colour, depth)
    fin = depth[np.isfinite(depth)]
    sp = search_for_iterations(float(fin.min()), float(fin.max()), 16)
    vals = []
    for dist, eye in ((2.6, (0.2, 0.3, 1.0)), (3.5, (-1.0, 0.4, 0.5)), (3.0, (0.6, -0.2, -1.0))):
        e = np.array(eye) / np.linalg.norm(eye) * dist
        k = Intrinsics.from_fov(64, 64, math.degrees(2 * math.atan(0.65 / dist)))
        pose = Pose.look_at(e, (0, 0, 0))
        rgb, _, _ = st.render(pose, k, focus="depth", alpha=st.spacing, s=1.0, search=sp)
        gt, _ = scenes.render(sc, Camera(pose, k), spp=spp_reference, seed=999)
        vals.append(_psnr(rgb, gt))
    return {"psnr_pathtraced_object_db": vals, "spp_capture": spp_capture, "spp_reference": spp_reference}


if __name__ == "__main__":
    import json
    import sys

    print(json.dumps(run(quick="--full" not in sys.argv), indent=1, default=float))
