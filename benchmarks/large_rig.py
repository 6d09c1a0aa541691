"""Large rigs: playback cost of a camera-grouped asset against a small rig on the same path.

Builds (cached) two animated assets of the same synthetic scene (``tests/synthetic.py``'s
textured plane and card, moving) and the same cameras: an N x N planar rig, written as
camera groups, and the central 4 x 4 of it, one stream. Plays one head path (1 m/s, turning
90 deg/s) through both and reports:

- ``large_rig_cost_ratio``: wall time per frame (decode + render) of the large rig over the
  small one, offline (every group the view reaches decoded);
- ``large_rig_decode_realtime_factor``: frames per second the decoders deliver for the
  groups the path needs, over 30 fps;
- ``large_rig_peak_mb``: peak resident memory of the process after playback;
- ``large_rig_missing_group_frames``: frames past the first second with a missing group when
  the path is played in real time at 30 fps (renders at a small size, the same field of view:
  what groups a view needs depends on its rays, not its pixel count);
- ``large_rig_seek_identical``: 20 random seeks give the frames sequential playback gave.

Full size (16 x 16 rig of 512 x 512 cameras, 60 frames, 512 x 512 view)::

    python benchmarks/large_rig.py --full --out DIR

The suite's default is smaller (benchmarks on 2 cores must finish in minutes).
"""

from __future__ import annotations

import argparse
import json
import math
import resource
import sys
import time
from pathlib import Path

import numpy as np

if __package__ in (None, ""):
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from lfplay.asset.reader import read_asset  # noqa: E402
from lfplay.asset.writer import AssetWriter  # noqa: E402
from lfplay.geometry.pose import Pose  # noqa: E402
from lfplay.geometry.rig import load_rig  # noqa: E402
from lfplay.playback.player import Player  # noqa: E402

FPS = 30.0
SPACING = 0.05


def _rig(n: int, res: int):
    return load_rig({"kind": "planar", "nx": n, "ny": n, "spacing": SPACING, "resolution": [res, res],
                     "fov_y_deg": 40, "position": [0, 0, 3], "look_at": [0, 0, 0], "up": [0, 1, 0]})


def _build(path: Path, n: int, res: int, frames: int, log, side=None) -> Path:
    if (path / "lightfield.json").exists():
        return path
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
    import synthetic

    r = _rig(n, res)
    log(f"  building {n}x{n} rig of {res}px cameras, {frames} frames")
    with AssetWriter(path, r.cameras, r.surface, rig_spec=r.spec, fps=FPS, color_encoding="video", codec="h264",
                     crf=20, depth_encoding="ffv1", depth_range=(1.5, 3.5), gop=15, preset="veryfast",
                     group_side=side) as w:
        for i in range(frames):
            m = np.eye(4)
            m[0, 3] = 0.02 * math.sin(i / 10)  # the scene slides: every frame differs
            c, d = synthetic.capture(r, m)
            w.add_frame(c, d)
    return path


def head_path(frames: int, speed: float = 1.0, turn_deg: float = 90.0):
    """Poses at 30 fps: moving at ``speed`` m/s and turning at ``turn_deg`` deg/s, back and
    forth over the rig's centre (bounded to its central area), 0.05 m in front of it."""
    poses = []
    for i in range(frames):
        t = i / FPS
        x = 0.1 * math.sin(speed * t / 0.1)  # |dx/dt| peaks at `speed`
        yaw = math.radians(20.0) * math.sin(math.radians(turn_deg) * t / math.radians(20.0))
        eye = np.array([x, 0.02 * math.cos(t), 2.95])
        target = eye + np.array([math.sin(yaw), 0.0, -math.cos(yaw)])
        poses.append(Pose.look_at(eye, target, [0, 1, 0]))
    return poses


def _play(asset, poses, size, **kw):
    p = Player(asset, **kw)
    try:
        p.render(poses[0], size, size, focus="depth", t=0.0)  # warm: kernels, one-off choices
        t0 = time.perf_counter()
        frames = [p.render(q, size, size, focus="depth", t=i / FPS) for i, q in enumerate(poses)]
        dt = (time.perf_counter() - t0) / len(poses)
        stats = p._grouped.stream if p._grouped is not None else None
        return frames, dt, stats
    finally:
        p.close()


def run(n: int, res: int, frames: int, view: int, cache: Path, log=print) -> dict:
    # the blocks the default split gives 512 px cameras (2 x 2), at every camera size: the same
    # geometry of groups for a smaller run
    big = read_asset(_build(cache / f"large_{n}x{n}_{res}_{frames}", n, res, frames, log, side=2))
    small = read_asset(_build(cache / f"large_4x4_{res}_{frames}", 4, res, frames, log))
    poses = head_path(frames)
    fb, tb, sb = _play(big, poses, view)
    fs, ts, _ = _play(small, poses, view)
    # decode alone: the groups the path needs, frame after frame
    from lfplay.asset.stream import GroupStream

    p = Player(big)
    gf = p._groups()
    alpha = p.depth_aperture["radius"] * gf.spacing
    k = __import__("lfplay.geometry.camera", fromlist=["Intrinsics"]).Intrinsics.from_fov(view, view, 40.0)
    need = [gf.needed(q, k, alpha) for q in poses]
    p.close()
    s = GroupStream(big, depth=True, workers=2)
    t0 = time.perf_counter()
    for i, g in enumerate(need):
        s.want({(q, i): 0 for q in g} | {(q, min(i + 1, frames - 1)): 1 for q in g}, i)
        s.get(i, g, None)
    dec_fps = frames / (time.perf_counter() - t0)
    s.close()
    # real time: paced at 30 fps, small renders of the same rays
    p = Player(big, realtime=True)
    p.render(poses[0], 64, 64, focus="depth", t=0.0)
    missing, start = 0, time.perf_counter()
    for i, q in enumerate(poses):
        due = start + i / FPS
        if due > time.perf_counter():
            time.sleep(due - time.perf_counter())
        f = p.render(q, 64, 64, focus="depth", t=i / FPS)
        missing += int(bool(f.missing_groups) and i >= FPS)
    p.close()
    # seeks
    rng = np.random.default_rng(0)
    p = Player(big)
    p.render(poses[0], view, view, focus="depth", t=0.0)
    same = all(np.array_equal(p.render(poses[i], view, view, focus="depth", t=i / FPS).rgb, fb[i].rgb)
               for i in rng.integers(0, frames, 20))
    p.close()
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    return {"rig": f"{n}x{n}", "camera_px": res, "frames": frames, "view_px": view, "groups": len(big.groups or [1]),
            "ms_per_frame_large": round(tb * 1e3, 1), "ms_per_frame_4x4": round(ts * 1e3, 1),
            "large_rig_cost_ratio": round(tb / ts, 3), "large_rig_decode_realtime_factor": round(dec_fps / FPS, 2),
            "large_rig_peak_mb": round(peak, 1), "large_rig_missing_group_frames": missing,
            "large_rig_seek_identical": bool(same),
            "mean_groups_per_frame": round(float(np.mean([len(f.groups) for f in fb])), 2)}


def section(ctx) -> dict:
    """The suite's large-rig section (benchmarks/run.py): a smaller rig by default."""
    if ctx.quick:
        return run(8, 128, 30, 128, ctx.cache, ctx.log)
    return run(16, 256, 60, 256, ctx.cache, ctx.log)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--full", action="store_true", help="16x16 rig of 512x512 cameras, 60 frames, 512x512 view")
    ap.add_argument("--rig", type=int, default=8)
    ap.add_argument("--res", type=int, default=128)
    ap.add_argument("--frames", type=int, default=30)
    ap.add_argument("--view", type=int, default=128)
    ap.add_argument("--cache", default=str(Path.home() / ".cache" / "lfplay-bench"))
    ap.add_argument("--out", default=None)
    a = ap.parse_args(argv)
    cache = Path(a.cache)
    cache.mkdir(parents=True, exist_ok=True)
    r = run(16, 512, 60, 512, cache) if a.full else run(a.rig, a.res, a.frames, a.view, cache)
    print(json.dumps(r, indent=1))
    if a.out:
        Path(a.out).mkdir(parents=True, exist_ok=True)
        (Path(a.out) / "large_rig.json").write_text(json.dumps(r, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
