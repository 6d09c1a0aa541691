"""Error against run time: play an asset's reference views back and score them.

For each reference view (a held-out capture or a direct render) and each focus mode, the
view is rendered by light-field playback at the reference's own pose and intrinsics, and
PSNR and SSIM against the reference are printed next to the median ms per frame.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np

from lfplay.asset.images import write_png
from lfplay.errors import Error
from lfplay.eval.metrics import psnr, ssim
from lfplay.playback.player import Player
from lfplay.playback.player import open as open_asset


def _modes(player: Player, focus: str) -> list[str]:
    allowed = player.asset.focus_modes
    if focus == "all":
        return allowed
    if focus not in ("depth", "plane"):
        raise Error(f"focus: expected 'depth', 'plane' or 'all', got {focus!r}")
    if focus not in allowed:
        raise Error(f"focus={focus!r}: asset {player.asset.path} allows only {', '.join(allowed)}")
    return [focus]


def evaluate(asset, focus: str = "all", save=None, repeats: int = 3, border: int = 0, **render_kw) -> dict:
    """Score playback of every reference view of ``asset`` in each focus mode.

    Args:
        asset: an asset path or a Player.
        focus: "depth", "plane" or "all" (every mode the asset allows).
        save: a folder for ``<view>__reference.png`` and ``<view>__<mode>.png``.
        repeats: timed renders per view (the median is reported), after one warm-up.
        border: pixels left out on each side when scoring.
        render_kw: passed to ``Player.render`` (aperture_radius, iterations, ...).

    Returns:
        {"asset", "rows": [{"view", "mode", "psnr", "ssim", "ms", "coverage"}], "summary": {mode: {...}}}
    """
    player = asset if isinstance(asset, Player) else open_asset(asset)
    refs = player.asset.references
    if not refs:
        raise Error(f"{player.asset.path}: the asset has no reference views to evaluate (capture with references, or import with --holdout)")
    modes = _modes(player, focus)
    if save is not None:
        save = Path(save)
        save.mkdir(parents=True, exist_ok=True)
    rows = []
    for ref in refs:
        gt = ref.load()
        frame_t = float(ref_frame(player, ref)) / player.fps
        if save is not None:
            write_png(save / f"{ref.name}__reference.png", gt)
        for mode in modes:
            kw = dict(render_kw)
            f = "depth" if mode == "depth" else "plane"
            player.render(ref.camera.pose, intrinsics=ref.camera.intrinsics, focus=f, t=frame_t, **kw)  # warm-up
            times = []
            for _ in range(max(1, repeats)):
                t0 = time.perf_counter()
                fr = player.render(ref.camera.pose, intrinsics=ref.camera.intrinsics, focus=f, t=frame_t, **kw)
                times.append((time.perf_counter() - t0) * 1e3)
            rows.append({
                "view": ref.name,
                "mode": mode,
                "psnr": round(psnr(fr.rgb, gt, border), 3),
                "ssim": round(ssim(fr.rgb, gt, border), 4),
                "ms": round(float(np.median(times)), 3),
                "coverage": round(float(fr.coverage.mean()), 4),
            })
            if save is not None:
                write_png(save / f"{ref.name}__{mode}.png", fr.rgb)
    summary = {}
    for mode in modes:
        rs = [r for r in rows if r["mode"] == mode]
        summary[mode] = {
            "psnr_mean": round(float(np.mean([r["psnr"] for r in rs])), 3),
            "psnr_min": round(float(np.min([r["psnr"] for r in rs])), 3),
            "ssim_mean": round(float(np.mean([r["ssim"] for r in rs])), 4),
            "ms_median": round(float(np.median([r["ms"] for r in rs])), 3),
        }
    return {"asset": str(player.asset.path), "rows": rows, "summary": summary}


def ref_frame(player: Player, ref) -> int:
    f = ref.frame if hasattr(ref, "frame") else 0
    return int(f or 0)


def format_table(result: dict) -> str:
    """A text table of an ``evaluate`` result."""
    lines = [f"{'view':<16} {'mode':<6} {'PSNR dB':>8} {'SSIM':>7} {'ms/frame':>9} {'coverage':>9}"]
    for r in result["rows"]:
        lines.append(f"{r['view']:<16} {r['mode']:<6} {r['psnr']:>8.2f} {r['ssim']:>7.4f} {r['ms']:>9.2f} {r['coverage']:>9.3f}")
    for mode, s in result["summary"].items():
        lines.append(f"{'mean':<16} {mode:<6} {s['psnr_mean']:>8.2f} {s['ssim_mean']:>7.4f} {s['ms_median']:>9.2f}")
    return "\n".join(lines)


def write_json(result: dict, path) -> None:
    import os

    from lfplay.asset.images import atomic_path

    path = Path(path)
    tmp = atomic_path(path)
    tmp.write_text(json.dumps(result, indent=1))
    os.replace(tmp, path)
