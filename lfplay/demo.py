"""``lfplay demo``: build a small scene, capture it, play it back along a camera path.

It captures the default built-in scene through its suggested rig with the Warp path
tracer, prints the error against direct renders beside the run time for every focus
mode, and renders a short camera path through poses that no camera had into an MP4.
Run again, it reuses the asset it already built.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np

from .asset import MANIFEST
from .errors import Error
from .pose import Pose

DEFAULT_SCENE = "occlusion"


def demo_path(player, n: int) -> list[Pose]:
    """A smooth loop of ``n`` poses inside the planar rig's viewing volume, looking at the scene."""
    s = player.asset.surface
    if s.kind != "plane":
        return [player.default_pose] * n
    ext = 0.5 * float(np.ptp([s.to_plane_coords(c.pose.position) for c in player.asset.cameras], axis=0).max())
    target = s.origin - s.normal * player.focus_distance
    poses = []
    for i in range(n):
        a = 2 * np.pi * i / n
        p = s.origin + s.u_axis * (0.8 * ext * np.cos(a)) + s.v_axis * (0.5 * ext * np.sin(2 * a)) + s.normal * (0.1 * player.focus_distance * np.sin(a))
        poses.append(Pose.look_at(p, target, s.v_axis))
    return poses


def _stamp(scene: str, spp: int, rig) -> dict:
    return {"scene": scene, "spp": spp, "rig": rig}


def run(out="lfplay-demo", scene: str = DEFAULT_SCENE, spp: int = 64, frames: int = 48, size: int = 256,
        progress: bool = True, echo=print) -> dict:
    """Run the demo into folder ``out``; returns the evaluation result plus playback timings."""
    from . import open as open_asset
    from .capture import capture
    from .evaluate import evaluate, format_table
    from . import scenes
    from .video_out import open_output

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    asset = out / f"{scene}.lf"
    sc = scenes.get(scene)
    stamp = _stamp(scene, spp, sc.suggested_rig)
    stamp_file = out / f"{scene}.stamp.json"
    reuse = (asset / MANIFEST).is_file() and stamp_file.is_file() and _read_json(stamp_file) == stamp
    if reuse:
        echo(f"reusing {asset}")
    else:
        t0 = time.perf_counter()
        rig = sc.suggested_rig
        echo(f"capturing {scene!r} through a {rig.get('nx', '?')}x{rig.get('ny', '?')} rig at {spp} spp ...")
        capture(scene, out=asset, spp=spp, progress=progress)
        stamp_file.write_text(json.dumps(stamp))
        echo(f"captured in {time.perf_counter() - t0:.1f} s -> {asset}")
    player = open_asset(asset)
    result = evaluate(player, focus="all", save=out / "eval")
    echo("error against direct path-traced renders at held-out poses:")
    echo(format_table(result))
    # playback along a camera path
    poses = demo_path(player, frames)
    player.render(poses[0], size, size, 40.0, focus="depth")  # warm-up: kernels load outside the timing
    times = []
    video = out / "demo.mp4"
    with open_output(video, fps=24) as writer:
        for p in poses:
            f = player.render(p, size, size, 40.0, focus="depth")
            writer.write(f.rgb)
            times.append(f.ms)
    ms = float(np.median(times))
    echo(f"played {frames} frames at {size}x{size} along a camera path: {ms:.2f} ms per frame (median) -> {video}")
    result["playback_ms_median"] = ms
    result["video"] = str(video)
    return result


def _read_json(p: Path):
    try:
        return json.loads(p.read_text())
    except (OSError, ValueError):
        return None
