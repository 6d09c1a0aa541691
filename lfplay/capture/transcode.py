"""Transcode an asset: PNG/EXR atlases into video-packed colour (H.264, H.265, AV1) and
lossless 16-bit depth, with a report of size and quality against the source."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from lfplay.asset.reader import read_asset
from lfplay.asset.video import psnr
from lfplay.asset.writer import AssetWriter
from lfplay.errors import Error

_WRITER_KEYS = ("format", "version", "rig", "parameterisation", "cameras", "tile", "atlas", "color", "depth", "frames",
                "scene", "references", "depth_proxies", "depth_range")


def pack_asset(src, out, codec: str = "h264", crf: int | None = None, pix_fmt: str | None = None, depth: str = "ffv1",
               gop: int = 12, preset: str | None = None, level=None) -> dict:
    """Convert a PNG/EXR asset into a video-packed one (colour video, depth FFV1 or EXR).

    Args:
        src: asset folder to read; out: asset folder to write (atomically).
        codec, crf, pix_fmt, gop, preset: colour stream settings (see ``VideoWriter``).
        depth: "ffv1" (16-bit inverse-depth video between the asset's depth range) or "exr".
        level: the decoder level each stream must fit (``lfplay.asset.groups.LEVELS``; default
            h264-5.1): a rig past it is written as camera groups, each its own streams.

    Returns:
        A report: raw and packed bytes, ``ratio`` (raw 8-bit RGB atlases / colour video
        bytes), per-frame colour PSNR against the source (``psnr_db`` mean, ``psnr_min_db``),
        and the depth error (``depth_max_rel_error`` measured, ``depth_bound`` promised).
    """
    if depth not in ("ffv1", "exr"):
        raise Error(f"depth: expected 'ffv1' or 'exr', got {depth!r}")
    a = read_asset(src)
    out = Path(out)
    if out.resolve() == a.path.resolve():
        raise Error(f"{out}: the packed asset must not replace its source")
    denc = "ffv1-gray16" if depth == "ffv1" else "exr"
    with AssetWriter(out, a.cameras, a.surface, rig_spec=a.rig_spec, fps=a.fps, color_encoding="video",
                     color_space=a.color_space, scene=a.scene, codec=codec, crf=crf, pix_fmt=pix_fmt, gop=gop,
                     preset=preset, depth_encoding=denc, depth_range=a.depth_range, level=level) as w:
        w.depth_range_override = a.depth_range
        for i in range(a.frames):
            w.add_frame(a.load_color(i), a.load_depth(i))
        for r in a.references:
            w.add_reference(r.name, r.camera, r.load(), r.load_depth())
        if a.proxies:
            pd = a.load_proxy_depth()
            for j, (cam, d) in enumerate(zip(a.proxies, pd)):
                w.add_depth_proxy(cam.name or f"proxy{j}", cam, d)
        w.extra.update({k: v for k, v in a.manifest.items() if k not in _WRITER_KEYS})
    b = read_asset(out)
    ps, derr = [], 0.0
    for i in range(a.frames):
        ps.append(psnr(a.load_color(i), b.load_color(i)))
        if a.depth_files is not None and depth == "ffv1":
            z0, z1 = a.load_depth(i), b.load_depth(i)
            fin = np.isfinite(z0) & (z0 > 0)
            if fin.any():
                derr = max(derr, float(np.max(np.abs(z1[fin] - z0[fin]) / z0[fin])))
    w_, h_ = b.tile
    raw = a.frames * len(a.cameras) * w_ * h_ * 3
    cbytes = sum(f.stat().st_size for f in b.color_files)
    rep = {
        "codec": codec, "pix_fmt": b.color_video["pix_fmt"], "crf": b.color_video.get("crf"), "frames": a.frames,
        "raw_bytes": raw, "color_bytes": cbytes, "ratio": raw / cbytes,
        "psnr_db": float(np.mean([p for p in ps if math.isfinite(p)])) if any(math.isfinite(p) for p in ps) else math.inf,
        "psnr_min_db": float(min(ps)), "groups": len(b.groups) if b.groups is not None else 1,
    }
    if b.depth_files is not None:
        rep["depth_bytes"] = sum(f.stat().st_size for f in set(b.depth_files))
        if b.depth_video is not None:
            rep["depth_max_rel_error"] = derr
            rep["depth_bound"] = b.depth_video["quantisation"]["max_rel_error"]
    return rep
