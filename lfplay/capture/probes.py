"""Light probes at capture (Cordingley 2017, section 9.1.1): ``capture --probes SPEC`` records, at each probe
and frame, the path tracer's incident radiance (kernels/probes.py), writes it into the
asset (the manifest field is documented in :mod:`lfplay.probe_format`), and
``lfplay pack`` carries probes rendered by Blender. Also the path tracer's own irradiance,
the ground truth the probes are tested against.
"""

from __future__ import annotations

import json
import math
import re
from pathlib import Path

import numpy as np

from lfplay.device import resolve as resolve_device
from lfplay.errors import Error
from lfplay.parallel import run_bands
from lfplay.probe_format import (
    BASIS,
    FORMAT,
    ProbeLayout,
    grid_layout,
    points_layout,
    sh_basis,
    sh_from_equirect,
)

INSIDE_FRACTION = 0.7  # a probe whose rays mostly meet back faces is inside a closed object (a box on
# the ground meets the ground, not its own bottom, looking down; the room's outward walls give < 0.6)

# Where a regular grid goes in each built-in scene (inside the space the rig looks into,
# above the floor); other scenes: the mesh's bounding box, shrunk by 2 %.
SCENE_VOLUMES = {
    "occlusion": ((-1.6, -0.45, -2.4), (1.6, 1.0, 1.6)),
    "plane": ((-1.2, -1.2, 0.05), (1.2, 1.2, 1.8)),
    "animated": ((-1.6, -0.45, -2.0), (1.6, 1.4, 1.4)),
    "object": ((-0.8, -0.45, -0.8), (0.8, 0.8, 0.8)),
    "room": ((-1.85, -1.15, -1.85), (1.85, 1.5, 1.85)),
}

def scene_volume(scene) -> tuple[np.ndarray, np.ndarray]:
    if scene.name in SCENE_VOLUMES:
        lo, hi = SCENE_VOLUMES[scene.name]
        return np.asarray(lo, np.float64), np.asarray(hi, np.float64)
    pts = scene.geometry(0).arrays[0].numpy().astype(np.float64)
    lo, hi = pts.min(0), pts.max(0)
    c, h = 0.5 * (lo + hi), 0.49 * (hi - lo)
    return c - h, c + h


_GRID = re.compile(r"^\s*(\d+)\s*x\s*(\d+)\s*x\s*(\d+)\s*$", re.I)


def parse_spec(spec, scene=None) -> ProbeLayout:
    """``--probes`` SPEC: "NXxNYxNZ" (a grid over the scene's volume), a JSON list of points
    (inline, or a .json file holding one), or a ProbeLayout."""
    if isinstance(spec, ProbeLayout):
        return spec
    if isinstance(spec, (list, tuple, np.ndarray)):
        return points_layout(spec, "probes")
    if not isinstance(spec, str):
        raise Error(f"probes: expected 'NXxNYxNZ' or a JSON list of points, got {spec!r}")
    m = _GRID.match(spec)
    if m:
        shape = tuple(int(g) for g in m.groups())
        if not all(1 <= n <= 64 for n in shape) or math.prod(shape) > 4096:
            raise Error(f"probes: grid {spec!r}: each size must be 1-64 and at most 4096 probes in all")
        if scene is None:
            raise Error("probes: a grid needs a scene for its bounds")
        lo, hi = scene_volume(scene)
        return grid_layout(shape, lo, hi)
    text = spec.strip()
    where = "probes"
    if not text.startswith("["):
        p = Path(spec)
        if not p.is_file():
            raise Error(f"probes: {spec!r} is neither 'NXxNYxNZ', a JSON list of points, nor a file")
        try:
            text = p.read_text(encoding="utf-8")
        except (OSError, UnicodeDecodeError) as e:
            raise Error(f"probes: {p}: cannot read ({e})") from None
        where = str(p)
    try:
        pts = json.loads(text)
    except json.JSONDecodeError as e:
        raise Error(f"{where}: invalid JSON ({e.msg} at line {e.lineno} column {e.colno})") from None
    return points_layout(pts, where)

# ------------------------------------------------------------------------------ record
def record(scene, layout: ProbeLayout, frame: int = 0, *, spp: int = 16, size=(32, 16), light_samples: int = 1024,
           seed: int = 0, bounces: int = 3, clamp_indirect: float = 4.0, threads: int | None = None,
           device: str | None = None) -> dict:
    """Path-trace the probes of one frame: {"sh": (P, 9, 3), "image": (P, H, W, 3), "valid": (P,),
    "sun_visibility": (P,)} (linear radiance). ``device``: "cpu" (default), "cuda", "cuda:N" or
    "auto" (``lfplay.device.resolve``); on a GPU the rows launch one after another (no bands)."""
    import warp as wp

    from lfplay.capture import scenes
    from lfplay.kernels import probes as kp
    device = resolve_device(device)
    scenes._ensure_loaded(device)
    wp.load_module(kp, device=device)
    g = scene.geometry(frame, device)
    geo, mat = g.structs()
    lt = scenes.lights_struct(scene.lighting)
    smp = scenes.sampling_struct(spp, bounces, seed, clamp_indirect)
    w, h = int(size[0]), int(size[1])
    pts = np.ascontiguousarray(layout.positions, np.float32)
    n = len(pts)
    pts_wp = wp.array(pts, dtype=wp.vec3, device=device)
    img = wp.zeros((n, h, w), dtype=wp.vec3, device=device)
    shs = wp.zeros((n, h, w, 9), dtype=wp.vec3, device=device)
    inside = wp.zeros((n, h, w), dtype=float, device=device)
    sh_l = wp.zeros((n, 9), dtype=wp.vec3, device=device)
    vis = wp.zeros(n, dtype=float, device=device)
    wp.launch(kp.probe_lights, dim=n, inputs=[pts_wp, geo, lt, int(light_samples), int(seed) & 0x7FFFFFFF],
              outputs=[sh_l, vis], device=device)

    def band(a, b):
        for r0 in range(a, b):  # one image row of every probe per launch, rows split over threads
            wp.launch(_row_kernel(), dim=(n, w), inputs=[pts_wp, geo, mat, lt, smp, w, h, r0],
                      outputs=[img, shs, inside], device=device)

    run_bands(band, h, _bands(threads, device))
    sh = shs.numpy().astype(np.float64).sum(axis=(1, 2)) + sh_l.numpy().astype(np.float64)
    sun_vis = vis.numpy().astype(np.float64)
    L = scene.lighting
    if np.linalg.norm(L.sun_irradiance) > 0:
        s = np.asarray(L.sun_direction, np.float64)
        s = s / np.linalg.norm(s)
        sh += sun_vis[:, None, None] * sh_basis(s[None])[0][None, :, None] * np.asarray(L.sun_irradiance)[None, None, :]
    valid = inside.numpy().mean(axis=(1, 2)) < INSIDE_FRACTION
    return {"sh": sh.astype(np.float32), "image": img.numpy().reshape(n, h, w, 3).astype(np.float32),
            "valid": valid, "sun_visibility": sun_vis.astype(np.float32)}


def _bands(threads: int | None, device: str) -> int | None:
    """Row bands for ``run_bands``: ``threads`` on the CPU; one on a GPU (a launch there already
    covers the rows in parallel)."""
    return threads if device == "cpu" else 1


_ROW_KERNEL = None


def _row_kernel():
    """probe_image restricted to one row (so rows can be split over threads)."""
    global _ROW_KERNEL
    if _ROW_KERNEL is None:
        from lfplay.kernels import probes as kp

        _ROW_KERNEL = kp.probe_image_row
    return _ROW_KERNEL


def write(tmp: Path, layout: ProbeLayout, frames: list[dict], *, sun=None, source: str = "lfplay path tracer",
          spp: int | None = None) -> dict:
    """Write recorded frames into the asset folder being written; returns the manifest field."""
    from lfplay.asset.images import pack_atlas, write_exr

    tmp = Path(tmp)
    (tmp / "probes").mkdir(parents=True, exist_ok=True)
    f = len(frames)
    p = len(layout.positions)
    sh = np.stack([fr["sh"] for fr in frames]).astype(np.float32)
    valid = np.stack([np.asarray(fr.get("valid", np.ones(p, bool)), bool) for fr in frames])
    np.save(tmp / "probes/sh.npy", sh)
    np.save(tmp / "probes/valid.npy", valid)
    d = {"format": FORMAT, "version": 1, **layout.to_json(), "frames": f,
         "sh": {"file": "probes/sh.npy", "shape": list(sh.shape), "basis": BASIS},
         "valid": {"file": "probes/valid.npy", "shape": [f, p]}, "source": source}
    if spp is not None:
        d["spp"] = int(spp)
    if frames[0].get("image") is not None:
        h, w = frames[0]["image"].shape[1:3]
        cols = max(1, math.ceil(math.sqrt(p)))
        files = []
        for i, fr in enumerate(frames):
            name = f"probes/equirect_{i:06d}.exr"
            write_exr(tmp / name, {"RGB": pack_atlas(np.asarray(fr["image"], np.float32), cols)})
            files.append(name)
        d["equirect"] = {"width": int(w), "height": int(h), "columns": cols, "space": "linear", "files": files}
    if sun is not None:
        np.save(tmp / "probes/sun_visibility.npy", np.stack([fr["sun_visibility"] for fr in frames]).astype(np.float32))
        d["sun"] = {"direction": [float(v) for v in sun[0]], "irradiance": [float(v) for v in sun[1]],
                    "visibility_file": "probes/sun_visibility.npy"}
    return d


def capture_probes(writer, scene, spec, frames: int, *, spp: int = 16, size=(32, 16), seed: int = 0,
                   threads: int | None = None, progress=None, device: str | None = None) -> None:
    """The capture hook: record ``spec``'s probes for ``frames`` frames into an open AssetWriter
    (on ``device``, as ``record``)."""
    layout = parse_spec(spec, scene)
    recs = []
    for f in range(frames):
        recs.append(record(scene, layout, f, spp=spp, size=size, seed=seed, threads=threads, device=device))
        if progress is not None:
            progress(1)
    L = scene.lighting
    sun = None
    if np.linalg.norm(L.sun_irradiance) > 0:
        s = np.asarray(L.sun_direction, np.float64)
        sun = (s / np.linalg.norm(s), np.asarray(L.sun_irradiance, np.float64))
    writer.extra["probes"] = write(writer.tmp, layout, recs, sun=sun, spp=spp)

# ------------------------------------------------------------------- ground truth
def path_traced_irradiance(scene, points, normals, frame: int = 0, *, spp: int = 256, seed: int = 1, bounces: int = 3,
                           clamp_indirect: float = 4.0, threads: int | None = None, device: str | None = None):
    """The path tracer's own irradiance at free-space points on planes with unit normals:
    (mean (N, 3), standard error of the mean (N, 3)). The ground truth for the probes.
    ``device`` as ``record``'s."""
    import warp as wp

    from lfplay.capture import scenes
    from lfplay.kernels import probes as kp
    device = resolve_device(device)
    scenes._ensure_loaded(device)
    wp.load_module(kp, device=device)
    g = scene.geometry(frame, device)
    geo, mat = g.structs()
    lt = scenes.lights_struct(scene.lighting)
    smp = scenes.sampling_struct(spp, bounces, seed, clamp_indirect)
    p = np.ascontiguousarray(points, np.float32)
    nn = np.asarray(normals, np.float64)
    nn = np.ascontiguousarray(nn / np.linalg.norm(nn, axis=1, keepdims=True), np.float32)
    n = len(p)
    out = np.zeros((n, 3), np.float32)
    var = np.zeros((n, 3), np.float32)

    def band(a, b):
        o = wp.zeros(b - a, dtype=wp.vec3, device=device)
        v = wp.zeros(b - a, dtype=wp.vec3, device=device)
        wp.launch(kp.irradiance_mc, dim=b - a, inputs=[wp.array(p[a:b], dtype=wp.vec3, device=device),
                                                       wp.array(nn[a:b], dtype=wp.vec3, device=device), geo, mat, lt, smp],
                  outputs=[o, v], device=device)
        out[a:b] = o.numpy()
        var[a:b] = v.numpy()

    run_bands(band, n, _bands(threads, device))
    return out.astype(np.float64), np.sqrt(np.maximum(var.astype(np.float64), 0.0) / spp)

def pack_blender_probes(writer, src: Path, capture_file: str) -> None:
    """The pack hook: probes of a Blender capture folder (``capture.json["probes"]``) into the
    asset being written (harmonics from the panoramas; no sun split: Cycles' lights are
    whatever the scene holds)."""
    from lfplay.asset.images import read_exr
    from lfplay.asset.manifest import safe_path

    plan = json.loads((Path(src) / capture_file).read_text(encoding="utf-8"))
    d = plan.get("probes")
    if d is None:
        return
    where = f"{capture_file}.probes"
    if not isinstance(d, dict):
        raise Error(f"{where}: expected a JSON object")
    lay = points_layout(d.get("positions"), f"{where}.positions") if d.get("layout") == "points" else None
    if d.get("layout") == "grid":
        g = d.get("grid") or {}
        try:
            lay = grid_layout(g["shape"], g["min"], g["max"])
        except (KeyError, TypeError, ValueError):
            raise Error(f"{where}.grid: expected shape, min and max") from None
        if not np.allclose(lay.positions, np.asarray(d.get("positions"), np.float64), atol=1e-6):
            raise Error(f"{where}.positions: do not match the grid")
    if lay is None:
        raise Error(f"{where}.layout: expected 'grid' or 'points', got {d.get('layout')!r}")
    files = d.get("files")
    w, h = d.get("width"), d.get("height")
    if not isinstance(files, list) or len(files) != writer_frames(writer):
        raise Error(f"{where}.files: expected one list per frame ({writer_frames(writer)}), got {files!r:.80}")
    recs = []
    for f, names in enumerate(files):
        if not isinstance(names, list) or len(names) != len(lay.positions):
            raise Error(f"{where}.files[{f}]: expected {len(lay.positions)} files")
        imgs = []
        for i, name in enumerate(names):
            path = safe_path(Path(src), name, f"{where}.files[{f}][{i}]")
            img = read_exr(path, "RGB")
            if img.shape != (h, w, 3):
                raise Error(f"{path}: expected a {w}x{h} RGB panorama, got shape {img.shape}")
            imgs.append(np.nan_to_num(np.maximum(img, 0.0), nan=0.0, posinf=0.0))
        img = np.stack(imgs).astype(np.float32)
        recs.append({"sh": sh_from_equirect(img).astype(np.float32), "image": img})
    writer.extra["probes"] = write(writer.tmp, lay, recs, source="blender cycles", spp=plan.get("samples"))


def writer_frames(writer) -> int:
    return len(writer.color_files)
