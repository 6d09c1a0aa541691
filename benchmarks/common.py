"""Shared building blocks of the benchmark suite: timing, machine, metrics, Pareto front, asset cache."""

from __future__ import annotations

import hashlib
import json
import os
import platform
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
DATA = REPO.parent / "shared" / "data"


# ----------------------------------------------------------------------------- machine
def machine_info() -> dict:
    """The machine in words: CPU model (from /proc/cpuinfo), core count (nproc), memory, versions."""
    model = platform.processor() or "unknown"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    mem_gb = None
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemTotal"):
                mem_gb = round(int(line.split()[1]) / 2**20, 1)
    except OSError:
        pass
    try:
        load = os.getloadavg()
    except OSError:
        load = None
    vers = {"python": platform.python_version(), "numpy": np.__version__}
    for mod in ("warp", "av", "matplotlib"):
        try:
            vers[mod] = __import__(mod).__version__
        except Exception:  # noqa: BLE001 - optional
            vers[mod] = None
    return {"cpu": model, "nproc": os.cpu_count(), "affinity": len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else None,
            "mem_gb": mem_gb, "loadavg_at_start": [round(x, 2) for x in load] if load else None, "versions": vers,
            "platform": platform.platform()}


# ------------------------------------------------------------------------------ timing
def timeit(fn, repeats: int = 5, warmup: int = 1, budget_s: float = 6.0) -> dict:
    """Median wall time of ``fn()`` over ``repeats`` runs after ``warmup`` runs (ms).

    ``fn`` must return only when its work is done (the Warp CPU launches are synchronous).
    Slow cases run fewer repeats (at least 3, when there was a warm-up) so that one
    measurement stays near ``budget_s``.
    """
    t_warm = None
    for _ in range(max(0, warmup)):
        t0 = time.perf_counter()
        fn()
        t_warm = time.perf_counter() - t0
    if t_warm is not None and t_warm * repeats > budget_s:
        repeats = max(min(3, repeats), int(budget_s / max(t_warm, 1e-9)))
    runs = []
    for _ in range(max(1, repeats)):
        t0 = time.perf_counter()
        fn()
        runs.append((time.perf_counter() - t0) * 1e3)
    return {"ms": float(np.median(runs)), "min_ms": float(np.min(runs)), "runs": len(runs)}


def paired(fns: dict, repeats: int = 9, warmup: int = 1) -> dict:
    """Interleaved timing of several functions (A B C A B C ...): medians (ms) per name.

    Interleaving makes ratios between them robust to load that comes and goes on a shared
    machine; ``ratios_to_first`` are medians of the per-round ratios to the first function.
    """
    names = list(fns)
    for _ in range(max(0, warmup)):
        for n in names:
            fns[n]()
    runs = {n: [] for n in names}
    for _ in range(max(1, repeats)):
        for n in names:
            t0 = time.perf_counter()
            fns[n]()
            runs[n].append((time.perf_counter() - t0) * 1e3)
    first = np.asarray(runs[names[0]])
    return {"ms": {n: float(np.median(v)) for n, v in runs.items()},
            "ratios_to_first": {n: float(np.median(np.asarray(v) / first)) for n, v in runs.items()}, "rounds": repeats}


def ratio(a: float | None, b: float | None) -> float | None:
    """a / b, or None when either is missing or b is 0."""
    if a is None or b is None or not b:
        return None
    return float(a) / float(b)


# ----------------------------------------------------------------------------- metrics
def psnr(a, b, border: int = 0) -> float:
    """PSNR in dB of two images in [0, 1] (lfplay.eval.metrics: 100 dB cap for identical images)."""
    from lfplay.eval.metrics import psnr as _psnr

    return _psnr(a, b, border)


def ssim(a, b, border: int = 0) -> float:
    """Mean SSIM (Gaussian window, sigma 1.5) of two images in [0, 1]."""
    from lfplay.eval.metrics import ssim as _ssim

    return _ssim(a, b, border)


def pareto_front(rows: list[dict], x: str = "ms", y: str = "psnr") -> list[dict]:
    """Rows not dominated in (lower ``x``, higher ``y``), sorted by ``x``.

    A row is dominated when another is at least as fast and at least as good, and strictly
    better in one of the two. Rows with a missing or non-finite x or y are left out.
    """
    pts = [r for r in rows if r.get(x) is not None and r.get(y) is not None
           and np.isfinite(r[x]) and np.isfinite(r[y])]
    pts = sorted(pts, key=lambda r: (r[x], -r[y]))
    front, best = [], -np.inf
    for r in pts:
        if r[y] > best:
            front.append(r)
            best = r[y]
    return front


# -------------------------------------------------------------------------- asset cache
def cache_key(**kw) -> str:
    s = json.dumps(kw, sort_keys=True, default=str)
    return hashlib.sha1(s.encode()).hexdigest()[:10]


def store_choices(path) -> None:
    """Store the depth-mode aperture and the colour's noise estimate in a cached capture that
    has not both (what ``lfplay capture`` does after capturing: ``tune_focus(..., focus=False)``),
    so that playback timings include neither cross-validation nor the estimate."""
    from lfplay.playback.player import tune_focus

    m = json.loads((Path(path) / "lightfield.json").read_text(encoding="utf-8"))
    if "depth_aperture" not in m or "noise_sigma" not in m:
        tune_focus(path, focus=False)


def captured_asset(cache: Path, scene: str, res: int, spp: int, ref_spp: int, frames: int = 1, log=print) -> tuple[Path, dict]:
    """A planar capture of a built-in scene (its suggested rig at ``res`` x ``res`` tiles) with
    reference views, from the cache folder or captured now. Returns (path, info)."""
    from lfplay.capture import scenes
    from lfplay.capture.rig_capture import capture

    sc = scenes.get(scene)
    rig = dict(sc.suggested_rig)
    rig["resolution"] = [res, res]
    key = cache_key(scene=scene, rig=rig, spp=spp, ref_spp=ref_spp, frames=frames, v=1)
    out = cache / f"{scene}_{rig.get('kind')}_{res}px_{spp}spp_{key}"
    info = {"scene": scene, "rig": rig.get("kind"), "res": res, "spp": spp, "ref_spp": ref_spp, "frames": frames,
            "cached": out.is_dir()}
    if not out.is_dir():
        t0 = time.perf_counter()
        capture(scene, rig, out, spp=spp, frames=frames, reference_spp=ref_spp, progress=False)
        info["capture_s"] = round(time.perf_counter() - t0, 2)
        log(f"  captured {out.name} in {info['capture_s']} s")
    return out, info


def transcoded_asset(cache: Path, src: Path, codec: str, crf: int, log=print) -> Path:
    """The asset ``src`` re-encoded with a video codec at ``crf`` (colour only; depth stays EXR)."""
    from lfplay.asset.reader import read_asset
    from lfplay.asset.writer import AssetWriter

    out = cache / f"{src.name}__{codec}_crf{crf}"
    if out.is_dir():
        return out
    a = read_asset(src)
    with AssetWriter(out, a.cameras, a.surface, rig_spec=a.rig_spec, fps=a.fps, color_encoding="video",
                     codec=codec, crf=int(crf), scene=a.scene) as w:
        for f in range(a.frames):
            w.add_frame(a.load_color(f), a.load_depth(f))
        for ref in a.references:
            w.add_reference(ref.name, ref.camera, ref.load())
        for key in ("focus_distance", "default_pose"):
            if key in a.manifest:
                w.extra[key] = a.manifest[key]
        if a.depth_range:
            w.depth_range_override = a.depth_range
    log(f"  transcoded {out.name}")
    return out


def finite(*arrays) -> bool:
    return all(bool(np.isfinite(np.asarray(a)).all()) for a in arrays)
