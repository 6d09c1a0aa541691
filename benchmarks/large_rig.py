"""Large rigs: playback cost of a camera-grouped asset against a small rig on the same path.

Builds (cached) two animated assets of the same synthetic scene (``tests/synthetic.py``'s
textured plane and card, moving) and the same cameras: an N x N planar rig, written as
camera groups, and the central 4 x 4 of it, one stream. Plays one head path (1 m/s, turning
90 deg/s) through both and reports:

- ``large_rig_cost_ratio``: wall time per frame (decode + render) of the large rig over the
  small one, offline (every group the view reaches decoded);
- ``large_rig_decode_realtime_factor``: frames per second the decoders (two worker threads)
  deliver for the groups each frame's render reads, the next frames' asked for behind them
  as the player's prefetch does, over 30 fps (stream opening not counted);
- ``large_rig_peak_mb``: peak resident memory of playback alone above its baseline: a child
  process that only opens the built asset and plays the path (the baseline: its resident set
  with the imports loaded, before the asset is opened): the stream's cache (``group_cache_mb``:
  decoded tiles and open decoders) plus the frame's kernel state (its tiles) and the kernels'
  runtime (both assets store their one-off choices, noise and depth aperture, as ``lfplay
  pack`` stores them, so playback makes none);
  ``large_rig_peak_mb_quarter_cache`` the same with a quarter of the cache, and
  ``stream_held_peak_mb`` the most the stream counted itself as holding;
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

from benchmarks.common import store_choices  # noqa: E402
from lfplay.asset.reader import read_asset  # noqa: E402
from lfplay.asset.writer import AssetWriter  # noqa: E402
from lfplay.geometry.pose import Pose  # noqa: E402
from lfplay.geometry.rig import load_rig  # noqa: E402
from lfplay.playback.player import Player  # noqa: E402

FPS = 30.0
SPACING = 0.05
ASSET_VERSION = 2  # in the cached assets' names: raised when the writer's streams change (group streams without B-frames)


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


def _play(asset, poses, size, keep=True, **kw):
    """(the frames (``keep``; else None), seconds per frame, the player's GroupStream or None)."""
    p = Player(asset, **kw)
    try:
        p.render(poses[0], size, size, focus="depth", t=0.0)  # warm: kernels, one-off choices
        t0 = time.perf_counter()
        frames = [p.render(q, size, size, focus="depth", t=i / FPS) for i, q in enumerate(poses)]
        if not keep:
            frames = None
        dt = (time.perf_counter() - t0) / len(poses)
        stats = p._grouped.stream if p._grouped is not None else None
        return frames, dt, stats
    finally:
        p.close()


def run(n: int, res: int, frames: int, view: int, cache: Path, log=print) -> dict:
    # the blocks the default split gives 512 px cameras (2 x 2), at every camera size: the same
    # geometry of groups for a smaller run
    paths = (_build(cache / f"large_{n}x{n}_{res}_{frames}_{ASSET_VERSION}", n, res, frames, log, side=2),
             _build(cache / f"large_4x4_{res}_{frames}_{ASSET_VERSION}", 4, res, frames, log))
    for q in paths:  # the one-off choices, stored as `lfplay pack` stores them: playback makes none
        store_choices(q)
    big, small = (read_asset(q) for q in paths)
    poses = head_path(frames)
    fb, tb, sb = _play(big, poses, view)
    fs, ts, _ = _play(small, poses, view)
    dec_fps, need = _decode_rate(big, poses, view)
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
    peak = _playback_peak(big.path, frames, view)
    quarter = _playback_peak(big.path, frames, view, peak["cache_mb"] / 4)
    return {"rig": f"{n}x{n}", "camera_px": res, "frames": frames, "view_px": view, "groups": len(big.groups or [1]),
            "ms_per_frame_large": round(tb * 1e3, 1), "ms_per_frame_4x4": round(ts * 1e3, 1),
            "large_rig_cost_ratio": round(tb / ts, 3), "large_rig_decode_realtime_factor": round(dec_fps / FPS, 2),
            "large_rig_peak_mb": round(peak["above_baseline_mb"], 1), "playback_peak_rss_mb": round(peak["peak_mb"], 1),
            "group_cache_mb": peak["cache_mb"], "tile_cache_peak_mb": round(peak["tile_cache_peak_mb"], 1),
            "stream_held_peak_mb": round(peak["held_peak_mb"], 1),
            "large_rig_peak_mb_quarter_cache": round(quarter["above_baseline_mb"], 1),
            "stream_held_peak_mb_quarter_cache": round(quarter["held_peak_mb"], 1),
            "large_rig_missing_group_frames": missing, "large_rig_seek_identical": bool(same),
            "mean_groups_per_frame": round(float(np.mean([len(f.groups) for f in fb])), 2),
            "mean_groups_decoded_per_frame": round(float(np.mean([len(g) for g in need])), 2)}


def _decode_rate(big, poses, view, workers: int = 2):
    """(frames per second the decoders deliver, the groups of each frame): per frame, the
    groups the render of that pose reads (``GroupedFrames.needed``, depth mode, the
    default aperture) asked for at once, and the next frames' groups behind them as the
    player's prefetch asks (``prefetch_s`` ahead); the clock runs from frame 1 (frame 0
    opens the streams) until the last frame's groups are all decoded."""
    from lfplay.asset.group_stream import GroupStream
    from lfplay.geometry.camera import Intrinsics

    p = Player(big)
    gf = p._groups()
    alpha = p.depth_aperture["radius"] * gf.spacing
    k = Intrinsics.from_fov(view, view, 40.0)
    zs = gf.depths(True)
    need = [gf.needed(q, k, alpha, zs) for q in poses]
    ahead = int(math.ceil(gf.prefetch_s * FPS))
    p.close()
    s = GroupStream(big, depth=True, workers=workers)
    try:
        t0 = None
        for i, g in enumerate(need):
            req = {(q, i): 0 for q in g}
            for j in range(1, ahead + 1):
                if i + j < len(need):
                    req.update({(q, i + j): j for q in need[i + j] if (q, i + j) not in req})
            s.want(req, i)
            s.get(i, g, None)
            if t0 is None:
                t0 = time.perf_counter()
        return (len(need) - 1) / (time.perf_counter() - t0), need
    finally:
        s.close()


def _playback_peak(asset_path, frames: int, view: int, cache_mb: float | None = None) -> dict:
    """Peak memory of playback alone: a child process that only reads the built asset and
    plays the path offline (``--play-peak``) with a ``cache_mb`` group cache (None: the
    default); its resident set before the asset is opened (imports loaded) is the baseline."""
    import subprocess

    cmd = [sys.executable, str(Path(__file__).resolve()), "--play-peak", str(asset_path), "--frames", str(frames),
           "--view", str(view)] + ([] if cache_mb is None else ["--group-cache-mb", str(cache_mb)])
    out = subprocess.run(cmd, capture_output=True, text=True, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def _rss_mb() -> float:
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * resource.getpagesize() / 2**20


def _hwm_mb() -> float:
    """This process's peak resident set (VmHWM: its own address space's, from exec on;
    ru_maxrss would also count the parent's resident set at the fork)."""
    with open("/proc/self/status") as f:
        return next(int(line.split()[1]) for line in f if line.startswith("VmHWM:")) / 1024.0


def play_peak(asset_path, frames: int, view: int, cache_mb: float | None = None) -> dict:
    """The child's side of ``_playback_peak``: {"baseline_mb", "peak_mb", "above_baseline_mb",
    "cache_mb", "tile_cache_peak_mb", "held_peak_mb"} (the frames rendered are not kept)."""
    from lfplay.asset.group_stream import DEFAULT_GROUP_CACHE_MB

    import lfplay.playback.groups  # noqa: F401 - the imports playback needs, before the baseline

    base = _rss_mb()
    a = read_asset(asset_path)
    cache_mb = DEFAULT_GROUP_CACHE_MB if cache_mb is None else cache_mb
    _, _, stream = _play(a, head_path(frames), view, keep=False, group_cache_mb=cache_mb)
    peak = _hwm_mb()
    return {"baseline_mb": base, "peak_mb": peak, "above_baseline_mb": peak - base, "cache_mb": cache_mb,
            "tile_cache_peak_mb": (stream.peak_bytes if stream is not None else 0) / 2**20,
            "held_peak_mb": (stream.peak_held if stream is not None else 0) / 2**20}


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
    ap.add_argument("--play-peak", default=None, help=argparse.SUPPRESS)  # the child of _playback_peak
    ap.add_argument("--group-cache-mb", type=float, default=None, help=argparse.SUPPRESS)
    a = ap.parse_args(argv)
    if a.play_peak:
        print(json.dumps(play_peak(a.play_peak, a.frames, a.view, a.group_cache_mb)))
        return 0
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
