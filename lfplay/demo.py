"""``lfplay demo``: build small scenes, capture them, play them back along a camera path.

1. Captures the default static scene (``occlusion``) through its suggested 5x5 rig with the
   Warp path tracer and prints the error against direct renders at held-out poses beside
   the run time, for every focus mode.
2. Captures 24 frames of the ``animated`` scene through a 3x3 rig, packed as H.264 video
   (depth in 16-bit FFV1), and plays a camera path through time into ``demo.mp4``.
3. With ``--composite``: throws a ball into the static scene (lfplay.demo_objects): it
   bounces off the light field's depth, takes the light probes' lighting and hides behind
   the scene's objects, into ``composite.mp4``.

Run again, it reuses the assets it already built.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np

from lfplay.asset.reader import MANIFEST
from lfplay.errors import Error
from lfplay.geometry.pose import Pose

DEFAULT_SCENE = "occlusion"
PROBES = "4x3x4"  # light probes recorded with the static scene (lit the ball of --composite)
ANIMATED_SCENE = "animated"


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
        p = (s.origin + s.u_axis * (0.8 * ext * np.cos(a)) + s.v_axis * (0.5 * ext * np.sin(2 * a))
             + s.normal * (0.1 * player.focus_distance * np.sin(a)))
        poses.append(Pose.look_at(p, target, s.v_axis))
    return poses


def own_folder(out) -> Path:
    """The demo's folder ``out`` (its real path), made and marked as lfplay's if new or empty.

    The demo writes files into it, so it must be its own: a new or empty folder, or one an
    earlier demo made (it holds ``lfplay.asset.outputs.MARK``); anything else is an Error."""
    from lfplay.asset.outputs import MARK, real_target, what_is_there

    out = real_target(out)
    there = what_is_there(out)
    if there in ("absent", "empty"):
        out.mkdir(parents=True, exist_ok=True)
        (out / MARK).write_text("written by lfplay demo; lfplay may write into and replace what it made here\n")
    elif there != "marked":
        raise Error(f"--out {out}: exists and is not a folder lfplay demo made (no {MARK} in it); the demo writes "
                    "only into a new or empty folder, or its own: choose a new path")
    return out


def _read_json(p: Path):
    try:
        return json.loads(p.read_text())
    except (OSError, ValueError):
        return None


def _ensure(asset: Path, stamp: dict, build, echo) -> None:
    """Build ``asset`` unless it exists with the same settings (kept in a stamp file beside it)."""
    stamp_file = asset.with_name(asset.name + ".stamp.json")
    if (asset / MANIFEST).is_file() and _read_json(stamp_file) == stamp:
        echo(f"reusing {asset}")
        return
    t0 = time.perf_counter()
    build()
    stamp_file.write_text(json.dumps(stamp))
    echo(f"  done in {time.perf_counter() - t0:.1f} s -> {asset}")


def run(out="lfplay-demo", scene: str = DEFAULT_SCENE, spp: int = 64, frames: int = 48, size: int = 256,
        anim_frames: int = 24, progress: bool = True, echo=print, composite: bool = False,
        device: str | None = None) -> dict:
    """Run the demo into folder ``out``; returns the evaluation result plus playback timings.

    ``device``: where capture and playback run ("cpu", "cuda", "cuda:N" or "auto")."""
    from lfplay import open as open_asset
    from lfplay.capture import scenes
    from lfplay.capture.rig_capture import capture
    from lfplay.eval.evaluate import evaluate, format_table
    from lfplay.playback.output import open_output
    from lfplay.playback.player import tune_focus

    from lfplay.device import resolve as resolve_device

    device = resolve_device(device)
    out = own_folder(out)
    # every kernel compiled ahead, on all cores, so that no step below stalls on a compile
    from lfplay.warmup import warmup

    warmup(device, progress=lambda line: echo(f"warmup: {line}"))

    # 1. static scene: quality against direct renders
    sc = scenes.get(scene)
    static = out / f"{scene}.lf"
    rig = sc.suggested_rig

    def build_static():
        echo(f"capturing {scene!r} through a {rig.get('nx', '?')}x{rig.get('ny', '?')} rig at {spp} spp ...")
        capture(scene, rig, static, spp=spp, progress=progress, probes=PROBES, device=device)
        tune_focus(static, device=device, focus=False)  # the depth-mode aperture, stored: playback searches none

    _ensure(static, {"scene": scene, "spp": spp, "rig": rig, "probes": PROBES}, build_static, echo)
    player = open_asset(static, device=device)
    result = evaluate(player, focus="all", save=out / "eval")
    echo("error against direct path-traced renders at held-out poses:")
    echo(format_table(result))

    # 2. animated scene: packed as video, played through time along a camera path
    anim = out / f"{ANIMATED_SCENE}.lf"
    arig = dict(scenes.get(ANIMATED_SCENE).suggested_rig, nx=3, ny=3, spacing=[0.15, 0.15], resolution=[96, 96])
    aspp = max(1, spp // 3)

    def build_anim():
        echo(f"capturing {anim_frames} frames of {ANIMATED_SCENE!r} through a 3x3 rig at {aspp} spp, packed as H.264 ...")
        capture(ANIMATED_SCENE, arig, anim, spp=aspp, frames=anim_frames, references=False, progress=progress,
                codec="h264", crf=18, pix_fmt="yuv444p", device=device)
        tune_focus(anim, device=device, focus=False)

    _ensure(anim, {"scene": ANIMATED_SCENE, "spp": aspp, "rig": arig, "frames": anim_frames, "codec": "h264"},
            build_anim, echo)
    ap = open_asset(anim, device=device)
    poses = demo_path(ap, frames)
    ap.render(poses[0], size, size, 34.0, focus="depth", t=0.0)  # warm-up: kernels load outside the timing
    times = []
    video = out / "demo.mp4"
    from lfplay.asset.outputs import permit

    with permit(video), open_output(video, fps=ap.fps) as writer:  # the demo's own file in its own folder
        for i, p in enumerate(poses):
            f = ap.render(p, size, size, 34.0, focus="depth", t=i / ap.fps)
            writer.write(f.rgb)
            times.append(f.ms)
    ap.close()
    ms = float(np.median(times))
    echo(f"played {frames} frames of a {ap.frames}-frame animated light field at {size}x{size} along a camera path "
         f"(looping): {ms:.1f} ms per frame (median, with video decode) -> {video}")
    result["playback_ms_median"] = ms
    result["video"] = str(video)

    # 3. (--composite) a ball thrown into the static scene: collisions, probe lighting, depth compositing
    if composite:
        from lfplay.demo_objects import run as throw_ball

        result["composite"] = throw_ball(out, static, size=size, poses=demo_path(player, 72), echo=echo,
                                         device=device)["video"]
    return result
