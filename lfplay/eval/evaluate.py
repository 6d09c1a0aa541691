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

import lfplay.validate as V
from lfplay.asset.images import write_png
from lfplay.errors import Error
from lfplay.eval.metrics import psnr, ssim
from lfplay.playback.player import Player
from lfplay.playback.player import open as open_asset


# a view whose mean coverage is below these is flagged: NO_COVERAGE leaves its scores out
NO_COVERAGE = 0.01
LOW_COVERAGE = 0.9


def _modes(player: Player, focus) -> list:
    allowed = player.asset.focus_modes
    if focus == "all":
        return allowed
    if not isinstance(focus, str):  # a focus-plane distance
        return [V.number(focus, "focus", lo=0.0, lo_open=True)]
    if focus not in ("depth", "plane"):
        raise Error(f"focus: expected 'depth', 'plane', 'all' or a distance, got {focus!r}")
    if focus not in allowed:
        raise Error(f"focus={focus!r}: asset {player.asset.path} allows only {', '.join(allowed)}")
    return [focus]


def _mode_name(mode) -> str:
    return mode if isinstance(mode, str) else f"{mode:g}m"


def _resample(img: np.ndarray, w: int, h: int) -> np.ndarray:
    """(H, W, 3) float image -> (h, w, 3), box-filtered (area average) when shrinking."""
    from PIL import Image

    chans = [np.asarray(Image.fromarray(np.ascontiguousarray(img[..., c], np.float32), mode="F")
                        .resize((w, h), Image.Resampling.BOX if w <= img.shape[1] else Image.Resampling.BILINEAR))
             for c in range(img.shape[2])]
    return np.clip(np.stack(chans, axis=-1), 0.0, 1.0).astype(np.float32)


def evaluate(asset, focus="all", save=None, repeats: int = 3, border: int = 0, size=None, **render_kw) -> dict:
    """Score playback of every reference view of ``asset`` in each focus mode.

    Args:
        asset: an asset path or a Player.
        focus: "depth", "plane", "all" (every mode the asset allows) or a focus-plane distance.
        save: a folder for ``<view>__reference.png`` and ``<view>__<mode>.png`` (names are checked:
            nothing is written outside it).
        size: (width, height) to render and score at (references resampled); None: their own.
        repeats: timed renders per view (the median is reported), after one warm-up.
        border: pixels left out on each side when scoring.
        render_kw: passed to ``Player.render`` (aperture_radius, iterations, ...).

    Returns:
        {"asset", "rows": [{"view", "mode", "psnr", "ssim", "ms", "coverage", "flag"}], "summary": {mode: {...}}}
        ``flag`` is None, "low coverage" (below LOW_COVERAGE) or "no coverage" (below NO_COVERAGE:
        psnr and ssim are None and the view is left out of the summary).
    """
    if size is not None:
        size = (V.size(size[0], "size width"), V.size(size[1], "size height"))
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
        k = ref.camera.intrinsics
        if size is not None and size != (k.width, k.height):
            k = k.scaled(*size)
            gt = _resample(gt, *size)
        frame_t = float(ref_frame(player, ref)) / player.fps
        if save is not None:
            write_png(_inside(save, f"{ref.name}__reference.png"), gt)
        for mode in modes:
            kw = dict(render_kw)
            f = mode if not isinstance(mode, str) else ("depth" if mode == "depth" else "plane")
            player.render(ref.camera.pose, intrinsics=k, focus=f, t=frame_t, **kw)  # warm-up
            times = []
            for _ in range(max(1, repeats)):
                t0 = time.perf_counter()
                fr = player.render(ref.camera.pose, intrinsics=k, focus=f, t=frame_t, **kw)
                times.append((time.perf_counter() - t0) * 1e3)
            cov = float(fr.coverage.mean())
            flag = "no coverage" if cov < NO_COVERAGE else "low coverage" if cov < LOW_COVERAGE else None
            rows.append({
                "view": ref.name,
                "mode": _mode_name(mode),
                "psnr": None if flag == "no coverage" else round(psnr(fr.rgb, gt, border), 3),
                "ssim": None if flag == "no coverage" else round(ssim(fr.rgb, gt, border), 4),
                "ms": round(float(np.median(times)), 3),
                "coverage": round(cov, 4),
                "flag": flag,
            })
            if save is not None:
                write_png(_inside(save, f"{ref.name}__{_mode_name(mode)}.png"), fr.rgb)
    summary = {}
    for mode in map(_mode_name, modes):
        rs = [r for r in rows if r["mode"] == mode]
        scored = [r for r in rs if r["psnr"] is not None]
        summary[mode] = {
            "psnr_mean": round(float(np.mean([r["psnr"] for r in scored])), 3) if scored else None,
            "psnr_min": round(float(np.min([r["psnr"] for r in scored])), 3) if scored else None,
            "ssim_mean": round(float(np.mean([r["ssim"] for r in scored])), 4) if scored else None,
            "ms_median": round(float(np.median([r["ms"] for r in rs])), 3),
            "views": len(scored),
            "no_coverage": len(rs) - len(scored),
            "low_coverage": sum(r["flag"] == "low coverage" for r in rs),
        }
    return {"asset": str(player.asset.path), "rows": rows, "summary": summary}


def _inside(folder: Path, name: str) -> Path:
    """``folder / name`` for a file name made from a reference view's name: refused (Error)
    unless it is one plain component, so nothing is written outside ``folder``."""
    V.file_name(name, f"--save file name {name!r}")
    p = folder / name
    if p.parent != folder:
        raise Error(f"--save: {name!r} would be written outside {folder}")
    return p


def ref_frame(player: Player, ref) -> int:
    f = ref.frame if hasattr(ref, "frame") else 0
    return int(f or 0)


def format_table(result: dict) -> str:
    """A text table of an ``evaluate`` result."""
    def num(v, spec):
        return f"{'--':>{spec.split('.')[0]}}" if v is None else format(v, spec)

    lines = [f"{'view':<16} {'mode':<6} {'PSNR dB':>8} {'SSIM':>7} {'ms/frame':>9} {'coverage':>9}"]
    for r in result["rows"]:
        flag = r.get("flag")
        lines.append(f"{r['view']:<16} {r['mode']:<6} {num(r['psnr'], '8.2f')} {num(r['ssim'], '7.4f')} "
                     f"{r['ms']:>9.2f} {r['coverage']:>9.3f}" + (f"  ! {flag}" if flag else ""))
    for mode, s in result["summary"].items():
        note = ""
        if s.get("no_coverage"):
            note = f"  ({s['no_coverage']} view(s) with no coverage left out)"
        elif s.get("low_coverage"):
            note = f"  ({s['low_coverage']} view(s) with low coverage)"
        lines.append(f"{'mean':<16} {mode:<6} {num(s['psnr_mean'], '8.2f')} {num(s['ssim_mean'], '7.4f')} "
                     f"{s['ms_median']:>9.2f}" + note)
    return "\n".join(lines)


def write_json(result: dict, path) -> None:
    import os

    from lfplay.asset.images import atomic_path

    path = Path(path)
    tmp = atomic_path(path)
    tmp.write_text(json.dumps(result, indent=1))
    os.replace(tmp, path)
