"""Light probes (seed 9.1.1): recorded at capture, stored in the asset, interpolated at play.

A real-time object inside a light field should take the scene's lighting. At capture the
path tracer records, at each probe point and frame, the incident radiance over the sphere
as order-2 real spherical harmonics (9 coefficients x RGB) and a small equirectangular
image (kernels/probes.py). At playback :class:`ProbeField` interpolates the harmonics:
trilinearly on a regular grid, barycentrically over a Delaunay tetrahedralisation of a
point list (the scheme of Unity's and Unreal's light probes); a point outside the probes'
hull takes the nearest point of the hull (the nearest face).

Manifest field ``probes`` (asset format v1; absent: no probes)::

    "probes": {
      "format": "lfplay.probes", "version": 1,
      "layout": "grid" | "points",
      "grid": {"shape": [NX, NY, NZ], "min": [x, y, z], "max": [x, y, z]},   # grid only
      "positions": [[x, y, z], ...],      # P probes, world metres; grid order x fastest
      "frames": F,                        # 1, or the asset's frame count (animated assets)
      "sh": {"file": "probes/sh.npy", "shape": [F, P, 9, 3], "basis": "real SH l<=2 ..."},
      "valid": {"file": "probes/valid.npy", "shape": [F, P]},  # false: inside an object
      "sun": {"direction": [...], "irradiance": [...],         # optional: the sun as a delta
              "visibility_file": "probes/sun_visibility.npy"}, # light, (F, P) in [0, 1]
      "equirect": {"width": W, "height": H, "columns": C, "space": "linear",
                   "files": ["probes/equirect_000000.exr", ...]},  # one atlas per frame
      "source": "lfplay path tracer" | "blender cycles", "spp": N
    }

The harmonics hold everything that reaches the probe, the sun included (a delta light
projects to ``E_sun Y(s)``). Where ``sun`` is given, :meth:`ProbeField.irradiance` takes
the sun out of the harmonics and adds it back exactly (``vis E_sun max(0, n.s)``), so the
order-2 truncation applies only to the smooth rest (sky, area lights, bounce light). The
equirectangular images hold surfaces and sky (a delta sun has no pixel), row 0 up (+y),
the centre column looking along -z; harmonics order Y00, Y1-1 (y), Y10 (z), Y11 (x),
Y2-2 (xy), Y2-1 (yz), Y20 (3z^2 - 1), Y21 (xz), Y22 (x^2 - y^2) in world axes.
"""

from __future__ import annotations

import json
import math
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .errors import Error

FORMAT = "lfplay.probes"
BASIS = "real spherical harmonics l<=2 (Y00, Y1-1=y, Y10=z, Y11=x, Y2-2=xy, Y2-1=yz, Y20, Y21=xz, Y22), world axes, incident radiance"
# Ramamoorthi & Hanrahan 2001: irradiance = sum_lm A_l L_lm Y_lm(n)
A_HAT = np.array([np.pi] + [2 * np.pi / 3] * 3 + [np.pi / 4] * 5)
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


def sh_basis(d: np.ndarray) -> np.ndarray:
    """(N, 3) unit directions -> (N, 9) real harmonics (the order above)."""
    d = np.asarray(d, np.float64)
    x, y, z = d[:, 0], d[:, 1], d[:, 2]
    return np.stack([
        np.full_like(x, 0.282095), 0.488603 * y, 0.488603 * z, 0.488603 * x,
        1.092548 * x * y, 1.092548 * y * z, 0.315392 * (3 * z * z - 1), 1.092548 * x * z, 0.546274 * (x * x - y * y),
    ], axis=1)


def sh_irradiance(sh: np.ndarray, normals: np.ndarray) -> np.ndarray:
    """(N, 9, 3) radiance harmonics, (N, 3) unit normals -> (N, 3) irradiance (clamped at 0)."""
    y = sh_basis(normals) * A_HAT
    return np.maximum(np.einsum("nk,nkc->nc", y, sh), 0.0)


# ------------------------------------------------------------------------------ spec
@dataclass
class ProbeLayout:
    """Where the probes are: ``kind`` "grid" (shape, lo, hi) or "points"."""

    kind: str
    positions: np.ndarray  # (P, 3) float64
    shape: tuple | None = None
    lo: np.ndarray | None = None
    hi: np.ndarray | None = None

    def to_json(self) -> dict:
        d = {"layout": self.kind, "positions": [[float(v) for v in p] for p in self.positions]}
        if self.kind == "grid":
            d["grid"] = {"shape": list(self.shape), "min": [float(v) for v in self.lo], "max": [float(v) for v in self.hi]}
        return d


def grid_layout(shape, lo, hi) -> ProbeLayout:
    shape = tuple(int(n) for n in shape)
    lo, hi = np.asarray(lo, np.float64), np.asarray(hi, np.float64)
    axes = [np.linspace(lo[a], hi[a], shape[a]) if shape[a] > 1 else np.array([0.5 * (lo[a] + hi[a])]) for a in range(3)]
    z, y, x = np.meshgrid(axes[2], axes[1], axes[0], indexing="ij")
    pos = np.stack([x.ravel(), y.ravel(), z.ravel()], axis=1)  # x fastest
    return ProbeLayout("grid", pos, shape, lo, hi)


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
        return _points_layout(spec, "probes")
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
    return _points_layout(pts, where)


def _points_layout(pts, where: str) -> ProbeLayout:
    if not isinstance(pts, (list, tuple, np.ndarray)) or len(pts) == 0:
        raise Error(f"{where}: expected a non-empty list of [x, y, z] points")
    out = []
    for i, p in enumerate(pts):
        ok = isinstance(p, (list, tuple, np.ndarray)) and len(p) == 3 and all(
            isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, bool) and math.isfinite(float(v)) for v in p)
        if not ok:
            raise Error(f"{where}[{i}]: expected [x, y, z] (3 finite numbers), got {p!r}")
        out.append([float(v) for v in p])
    pos = np.asarray(out, np.float64)
    if len(pos) > 4096:
        raise Error(f"{where}: at most 4096 probes, got {len(pos)}")
    if len(pos) >= 2 and len(np.unique(pos, axis=0)) < len(pos):
        raise Error(f"{where}: two probes at the same point")
    if 2 <= len(pos) and np.linalg.matrix_rank(pos - pos.mean(0), tol=1e-9 * max(1.0, np.ptp(pos))) < 3:
        raise Error(f"{where}: {len(pos)} points in one plane or line do not span a volume; give at least 4 points "
                    "around the volume (or a grid NXxNYxNZ)")
    return ProbeLayout("points", pos)


# ------------------------------------------------------------------------------ record
def record(scene, layout: ProbeLayout, frame: int = 0, *, spp: int = 16, size=(32, 16), light_samples: int = 1024,
           seed: int = 0, bounces: int = 3, clamp_indirect: float = 4.0, threads: int | None = None) -> dict:
    """Path-trace the probes of one frame: {"sh": (P, 9, 3), "image": (P, H, W, 3), "valid": (P,),
    "sun_visibility": (P,)} (linear radiance)."""
    import warp as wp

    from . import scenes
    from .kernels import pathtrace, probes as kp
    from .parallel import run_bands

    scenes._ensure_loaded()
    wp.load_module(kp, device="cpu")
    g = scene.geometry(frame)
    geo, mat = g.structs()
    lt = scenes.lights_struct(scene.lighting)
    smp = scenes.sampling_struct(spp, bounces, seed, clamp_indirect)
    w, h = int(size[0]), int(size[1])
    pts = np.ascontiguousarray(layout.positions, np.float32)
    n = len(pts)
    pts_wp = wp.array(pts, dtype=wp.vec3, device="cpu")
    img = wp.zeros((n, h, w), dtype=wp.vec3, device="cpu")
    shs = wp.zeros((n, h, w, 9), dtype=wp.vec3, device="cpu")
    inside = wp.zeros((n, h, w), dtype=float, device="cpu")
    sh_l = wp.zeros((n, 9), dtype=wp.vec3, device="cpu")
    vis = wp.zeros(n, dtype=float, device="cpu")
    wp.launch(kp.probe_lights, dim=n, inputs=[pts_wp, geo, lt, int(light_samples), int(seed) & 0x7FFFFFFF],
              outputs=[sh_l, vis], device="cpu")

    def band(a, b):
        for r0 in range(a, b):  # one image row of every probe per launch, rows split over threads
            wp.launch(_row_kernel(), dim=(n, w), inputs=[pts_wp, geo, mat, lt, smp, w, h, r0],
                      outputs=[img, shs, inside], device="cpu")

    run_bands(band, h, threads)
    sh = shs.numpy().astype(np.float64).sum(axis=(1, 2)) + sh_l.numpy().astype(np.float64)
    sun_vis = vis.numpy().astype(np.float64)
    L = scene.lighting
    if np.linalg.norm(L.sun_irradiance) > 0:
        s = np.asarray(L.sun_direction, np.float64)
        s = s / np.linalg.norm(s)
        sh += sun_vis[:, None, None] * sh_basis(s[None])[0][None, :, None] * np.asarray(L.sun_irradiance)[None, None, :]
    valid = inside.numpy().mean(axis=(1, 2)) < INSIDE_FRACTION
    del pathtrace
    return {"sh": sh.astype(np.float32), "image": img.numpy().reshape(n, h, w, 3).astype(np.float32),
            "valid": valid, "sun_visibility": sun_vis.astype(np.float32)}


_ROW_KERNEL = None


def _row_kernel():
    """probe_image restricted to one row (so rows can be split over threads)."""
    global _ROW_KERNEL
    if _ROW_KERNEL is None:
        from .kernels import probes as kp

        _ROW_KERNEL = kp.probe_image_row
    return _ROW_KERNEL


def write(tmp: Path, layout: ProbeLayout, frames: list[dict], *, sun=None, source: str = "lfplay path tracer",
          spp: int | None = None) -> dict:
    """Write recorded frames into the asset folder being written; returns the manifest field."""
    from .imageio_utils import pack_atlas, write_exr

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
                   threads: int | None = None, progress=None) -> None:
    """The capture hook: record ``spec``'s probes for ``frames`` frames into an open AssetWriter."""
    layout = parse_spec(spec, scene)
    recs = []
    for f in range(frames):
        recs.append(record(scene, layout, f, spp=spp, size=size, seed=seed, threads=threads))
        if progress is not None:
            progress(1)
    L = scene.lighting
    sun = None
    if np.linalg.norm(L.sun_irradiance) > 0:
        s = np.asarray(L.sun_direction, np.float64)
        sun = (s / np.linalg.norm(s), np.asarray(L.sun_irradiance, np.float64))
    writer.extra["probes"] = write(writer.tmp, layout, recs, sun=sun, spp=spp)


# ------------------------------------------------------------------------------ read
class ProbeField:
    """Probes of an asset, interpolated (see the module docstring).

    Attributes:
        positions: (P, 3) float64; layout: "grid" or "points"; frames: probe frame count.
    """

    def __init__(self, root: Path, d: dict, where: str = "lightfield.json.probes"):
        from .asset import _field, _safe_path

        self.root = Path(root)
        if _field(d, "format", str, where) != FORMAT:
            raise Error(f"{where}.format: expected {FORMAT!r}, got {d.get('format')!r}")
        self.layout = _field(d, "layout", str, where)
        if self.layout not in ("grid", "points"):
            raise Error(f"{where}.layout: expected 'grid' or 'points', got {self.layout!r}")
        pos = _field(d, "positions", list, where)
        lay = _points_layout(pos, f"{where}.positions") if self.layout == "points" or len(pos) < 2 else None
        self.positions = lay.positions if lay is not None else np.asarray(pos, np.float64)
        if self.positions.ndim != 2 or self.positions.shape[1] != 3 or not np.all(np.isfinite(self.positions)):
            raise Error(f"{where}.positions: expected a list of [x, y, z] points")
        p = len(self.positions)
        if self.layout == "grid":
            gr = _field(d, "grid", dict, where)
            shape = _field(gr, "shape", list, f"{where}.grid")
            if len(shape) != 3 or not all(isinstance(n, int) and n >= 1 for n in shape) or math.prod(shape) != p:
                raise Error(f"{where}.grid.shape: expected 3 positive integers with product {p}, got {shape!r}")
            self.shape = tuple(shape)
            self.lo = np.asarray(_field(gr, "min", list, f"{where}.grid"), np.float64)
            self.hi = np.asarray(_field(gr, "max", list, f"{where}.grid"), np.float64)
        self.frames = _field(d, "frames", int, where)
        shd = _field(d, "sh", dict, where)
        self.sh_path = _safe_path(self.root, shd.get("file"), f"{where}.sh.file")
        vd = d.get("valid")
        self.valid_path = _safe_path(self.root, vd.get("file"), f"{where}.valid.file") if isinstance(vd, dict) else None
        self.sun = None
        sd = d.get("sun")
        if isinstance(sd, dict):
            self.sun = (np.asarray(sd["direction"], np.float64), np.asarray(sd["irradiance"], np.float64),
                        _safe_path(self.root, sd.get("visibility_file"), f"{where}.sun.visibility_file"))
        self.equirect = d.get("equirect")
        self._sh = self._valid = self._vis = None
        self._tets: dict = {}
        self.where = where

    def _load(self):
        if self._sh is None:
            sh = _load_npy(self.sh_path, (self.frames, len(self.positions), 9, 3), f"{self.where}.sh")
            self._sh = np.nan_to_num(sh.astype(np.float64), nan=0.0, posinf=0.0, neginf=0.0)
            self._valid = (_load_npy(self.valid_path, (self.frames, len(self.positions)), f"{self.where}.valid").astype(bool)
                           if self.valid_path is not None else np.ones((self.frames, len(self.positions)), bool))
            if self.sun is not None:
                self._vis = _load_npy(self.sun[2], (self.frames, len(self.positions)), f"{self.where}.sun").astype(np.float64)

    def frame_of(self, frame: int) -> int:
        return min(int(frame), self.frames - 1)

    def weights(self, points: np.ndarray, frame: int) -> tuple[np.ndarray, np.ndarray]:
        """(indices (N, K), weights (N, K)) of the probes that interpolate each point."""
        self._load()
        f = self.frame_of(frame)
        valid = self._valid[f]
        if not valid.any():
            valid = np.ones_like(valid)
        if self.layout == "grid":
            return grid_weights(points, self.shape, self.lo, self.hi, valid, self.positions)
        key = valid.tobytes()
        if key not in self._tets:
            idx = np.flatnonzero(valid)
            self._tets[key] = (idx, Tetrahedralisation(self.positions[idx]))
        idx, tets = self._tets[key]
        i, w = tets.weights(points)
        return idx[i], w

    def radiance_sh(self, points: np.ndarray, frame: int) -> np.ndarray:
        i, w = self.weights(points, frame)
        return np.einsum("nk,nkcd->ncd", w, self._sh[self.frame_of(frame)][i])

    def irradiance(self, points: np.ndarray, normals: np.ndarray, frame: int) -> np.ndarray:
        i, w = self.weights(points, frame)
        f = self.frame_of(frame)
        sh = np.einsum("nk,nkcd->ncd", w, self._sh[f][i])
        if self.sun is None:
            return sh_irradiance(sh, normals)
        s, e, _ = self.sun
        vis = np.einsum("nk,nk->n", w, self._vis[f][i])
        ys = sh_basis(s[None])[0]
        sh = sh - vis[:, None, None] * ys[None, :, None] * e[None, None, :]
        return np.maximum(sh_irradiance_signed(sh, normals) + vis[:, None] * np.maximum(normals @ s, 0.0)[:, None] * e[None, :], 0.0)

    def image(self, frame: int) -> np.ndarray:
        """(P, H, W, 3) linear equirectangular images of ``frame``."""
        from .imageio_utils import read_exr, unpack_atlas
        from .asset import _safe_path

        eq = self.equirect
        if not isinstance(eq, dict):
            raise Error(f"{self.where}: no equirect images")
        files = eq.get("files") or []
        f = self.frame_of(frame)
        path = _safe_path(self.root, files[f] if f < len(files) else None, f"{self.where}.equirect.files[{f}]")
        return unpack_atlas(read_exr(path, "RGB"), len(self.positions), int(eq["columns"]), int(eq["height"]), int(eq["width"]), str(path))


def sh_irradiance_signed(sh: np.ndarray, normals: np.ndarray) -> np.ndarray:
    return np.einsum("nk,nkc->nc", sh_basis(normals) * A_HAT, sh)


def _load_npy(path: Path, shape: tuple, where: str) -> np.ndarray:
    try:
        a = np.load(path, allow_pickle=False)
    except (OSError, ValueError) as e:
        raise Error(f"{path}: cannot read {where} ({e})") from None
    if a.shape != shape:
        raise Error(f"{path}: {where}: expected shape {list(shape)}, got {list(a.shape)}")
    return a


# ------------------------------------------------------------------------ interpolation
def grid_weights(points, shape, lo, hi, valid=None, positions=None):
    """Trilinear weights on a regular grid (x fastest); points outside are clamped to the box
    (its nearest face). Invalid corners are left out and the rest renormalised; where all
    eight are invalid, the nearest valid probe."""
    p = np.asarray(points, np.float64)
    shape = np.asarray(shape)
    span = np.where(shape > 1, (hi - lo) / np.maximum(shape - 1, 1), 1.0)
    g = np.where(shape > 1, (np.clip(p, lo, hi) - lo) / span, 0.0)
    i0 = np.clip(np.floor(g).astype(int), 0, np.maximum(shape - 2, 0))
    f = np.where(shape > 1, g - i0, 0.0)
    idx = np.empty((len(p), 8), np.int64)
    w = np.empty((len(p), 8))
    k = 0
    for dz in (0, 1):
        for dy in (0, 1):
            for dx in (0, 1):
                d = np.array([dx, dy, dz])
                ii = np.minimum(i0 + d, shape - 1)
                idx[:, k] = (ii[:, 2] * shape[1] + ii[:, 1]) * shape[0] + ii[:, 0]
                w[:, k] = np.prod(np.where(d == 1, f, 1.0 - f), axis=1)
                k += 1
    if valid is not None and not valid.all():
        w = w * valid[idx]
        s = w.sum(1)
        bad = s <= 1e-12
        w[~bad] /= s[~bad, None]
        if bad.any():
            vi = np.flatnonzero(valid)
            dd = ((p[bad, None, :] - positions[None, vi, :]) ** 2).sum(-1)
            idx[bad] = vi[np.argmin(dd, axis=1)][:, None]
            w[bad] = 0.0
            w[bad, 0] = 1.0
    return idx, w


class Tetrahedralisation:
    """Delaunay tetrahedralisation of a few thousand points at most (Bowyer-Watson, NumPy),
    point location by barycentric coordinates, and the nearest hull face outside."""

    def __init__(self, points: np.ndarray):
        pts = np.asarray(points, np.float64)
        self.points = pts
        n = len(pts)
        if n < 4:
            self.tets = np.zeros((0, 4), np.int64)
            return
        scale = max(float(np.ptp(pts, axis=0).max()), 1e-9)
        rng = np.random.default_rng(12345)
        jit = pts + rng.normal(size=pts.shape) * (1e-7 * scale)  # breaks ties of cospherical grids
        c = jit.mean(0)
        big = 1e3 * scale
        sup = c + big * np.array([[1, 1, 1], [1, -1, -1], [-1, 1, -1], [-1, -1, 1]], np.float64)
        v = np.concatenate([jit, sup])
        tets = np.array([[n, n + 1, n + 2, n + 3]], np.int64)
        cc, r2 = _circumspheres(v, tets)
        for i in range(n):
            p = v[i]
            bad = ((cc - p) ** 2).sum(1) < r2
            faces = np.concatenate([tets[bad][:, [1, 2, 3]], tets[bad][:, [0, 2, 3]], tets[bad][:, [0, 1, 3]], tets[bad][:, [0, 1, 2]]])
            fs = np.sort(faces, axis=1)
            _, inv, cnt = np.unique(fs, axis=0, return_inverse=True, return_counts=True)
            boundary = faces[cnt[inv.ravel()] == 1]
            new = np.concatenate([boundary, np.full((len(boundary), 1), i)], axis=1)
            ncc, nr2 = _circumspheres(v, new)
            tets = np.concatenate([tets[~bad], new])
            cc = np.concatenate([cc[~bad], ncc])
            r2 = np.concatenate([r2[~bad], nr2])
        tets = tets[(tets < n).all(1)]
        a = pts[tets[:, 0]]
        m = np.stack([pts[tets[:, 1]] - a, pts[tets[:, 2]] - a, pts[tets[:, 3]] - a], axis=2)  # columns
        vol = np.linalg.det(m)
        keep = np.abs(vol) > 1e-9 * scale ** 3
        self.tets = tets[keep]
        self._a = a[keep]
        self._minv = np.linalg.inv(m[keep])
        faces = np.concatenate([self.tets[:, [1, 2, 3]], self.tets[:, [0, 2, 3]], self.tets[:, [0, 1, 3]], self.tets[:, [0, 1, 2]]])
        fs = np.sort(faces, axis=1)
        uniq, cnt = np.unique(fs, axis=0, return_counts=True)
        self.hull = uniq[cnt == 1]

    def weights(self, points: np.ndarray, chunk: int = 512):
        """(indices (N, 4), weights (N, 4)): barycentric in the containing tetrahedron, or on
        the nearest hull face (three weights, the fourth 0) outside the hull."""
        q = np.atleast_2d(np.asarray(points, np.float64))
        n = len(q)
        idx = np.zeros((n, 4), np.int64)
        w = np.zeros((n, 4))
        if len(self.points) < 4 or len(self.tets) == 0:  # too few: the nearest probe
            d = ((q[:, None, :] - self.points[None]) ** 2).sum(-1)
            idx[:, 0] = np.argmin(d, 1)
            w[:, 0] = 1.0
            return idx, w
        for s in range(0, n, chunk):
            qq = q[s:s + chunk]
            lam = np.einsum("tij,ntj->nti", self._minv, qq[:, None, :] - self._a[None])  # (n, T, 3)
            l0 = 1.0 - lam.sum(-1)
            mins = np.minimum(l0, lam.min(-1))
            best = np.argmax(mins, axis=1)
            inside = mins[np.arange(len(qq)), best] >= -1e-9
            bl = lam[np.arange(len(qq)), best]
            bw = np.concatenate([(1.0 - bl.sum(-1))[:, None], bl], axis=1)
            bw = np.clip(bw, 0.0, None)
            bw /= bw.sum(1, keepdims=True)
            idx[s:s + chunk] = self.tets[best]
            w[s:s + chunk] = bw
            out = np.flatnonzero(~inside)
            if len(out):
                fi, fw = _nearest_face(qq[out], self.points, self.hull)
                idx[s + out, :3] = fi
                idx[s + out, 3] = fi[:, 0]
                w[s + out, :3] = fw
                w[s + out, 3] = 0.0
        return idx, w


def _circumspheres(v: np.ndarray, tets: np.ndarray):
    a = v[tets[:, 0]]
    m = np.stack([v[tets[:, 1]] - a, v[tets[:, 2]] - a, v[tets[:, 3]] - a], axis=1)  # rows
    rhs = 0.5 * (m ** 2).sum(-1)
    det = np.linalg.det(m)
    ok = np.abs(det) > 1e-300
    x = np.zeros_like(a)
    if ok.any():
        x[ok] = np.linalg.solve(m[ok], rhs[ok][..., None])[..., 0]
    r2 = (x ** 2).sum(1)
    r2[~ok] = np.inf  # degenerate: always 'bad', so it is replaced
    return a + x, r2


def _nearest_face(q: np.ndarray, pts: np.ndarray, faces: np.ndarray):
    """Per query, the nearest hull triangle's vertex indices and barycentric weights of the
    closest point on it (Ericson, Real-Time Collision Detection 5.1.5), vectorised."""
    a, b, c = pts[faces[:, 0]][None], pts[faces[:, 1]][None], pts[faces[:, 2]][None]
    p = q[:, None, :]
    ab, ac, ap = b - a, c - a, p - a
    d1, d2 = (ab * ap).sum(-1), (ac * ap).sum(-1)
    bp = p - b
    d3, d4 = (ab * bp).sum(-1), (ac * bp).sum(-1)
    cp = p - c
    d5, d6 = (ab * cp).sum(-1), (ac * cp).sum(-1)
    va = d3 * d6 - d5 * d4
    vb = d5 * d2 - d1 * d6
    vc = d1 * d4 - d3 * d2
    with np.errstate(divide="ignore", invalid="ignore"):
        den = va + vb + vc
        v = np.where(den != 0, vb / den, 0.0)
        w = np.where(den != 0, vc / den, 0.0)
        u = 1.0 - v - w
        # regions, checked in Ericson's order (later assignments win where they apply)
        t_ab = np.clip(np.where(d1 - d3 != 0, d1 / (d1 - d3), 0.0), 0, 1)
        t_ac = np.clip(np.where(d2 - d6 != 0, d2 / (d2 - d6), 0.0), 0, 1)
        t_bc = np.clip(np.where((d4 - d3) + (d5 - d6) != 0, (d4 - d3) / ((d4 - d3) + (d5 - d6)), 0.0), 0, 1)
    bary = np.stack([u, v, w], -1)
    regions = [
        ((va <= 0) & (d4 - d3 >= 0) & (d5 - d6 >= 0), np.stack([np.zeros_like(t_bc), 1 - t_bc, t_bc], -1)),
        ((vb <= 0) & (d2 >= 0) & (d6 <= 0), np.stack([1 - t_ac, np.zeros_like(t_ac), t_ac], -1)),
        ((vc <= 0) & (d1 >= 0) & (d3 <= 0), np.stack([1 - t_ab, t_ab, np.zeros_like(t_ab)], -1)),
        ((d6 >= 0) & (d5 <= d6), np.broadcast_to(np.array([0.0, 0.0, 1.0]), bary.shape)),
        ((d3 >= 0) & (d4 <= d3), np.broadcast_to(np.array([0.0, 1.0, 0.0]), bary.shape)),
        ((d1 <= 0) & (d2 <= 0), np.broadcast_to(np.array([1.0, 0.0, 0.0]), bary.shape)),
    ]
    for m, val in regions:
        bary = np.where(m[..., None], val, bary)
    cpt = bary[..., 0:1] * a + bary[..., 1:2] * b + bary[..., 2:3] * c
    dist = ((cpt - p) ** 2).sum(-1)
    best = np.argmin(dist, axis=1)
    r = np.arange(len(q))
    return faces[best], bary[r, best]


# ------------------------------------------------------------------- ground truth
def path_traced_irradiance(scene, points, normals, frame: int = 0, *, spp: int = 256, seed: int = 1, bounces: int = 3,
                           clamp_indirect: float = 4.0, threads: int | None = None):
    """The path tracer's own irradiance at free-space points on planes with unit normals:
    (mean (N, 3), standard error of the mean (N, 3)). The ground truth for the probes."""
    import warp as wp

    from . import scenes
    from .kernels import probes as kp
    from .parallel import run_bands

    scenes._ensure_loaded()
    wp.load_module(kp, device="cpu")
    g = scene.geometry(frame)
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
        o = wp.zeros(b - a, dtype=wp.vec3, device="cpu")
        v = wp.zeros(b - a, dtype=wp.vec3, device="cpu")
        wp.launch(kp.irradiance_mc, dim=b - a, inputs=[wp.array(p[a:b], dtype=wp.vec3, device="cpu"),
                                                       wp.array(nn[a:b], dtype=wp.vec3, device="cpu"), geo, mat, lt, smp],
                  outputs=[o, v], device="cpu")
        out[a:b] = o.numpy()
        var[a:b] = v.numpy()

    run_bands(band, n, threads)
    return out.astype(np.float64), np.sqrt(np.maximum(var.astype(np.float64), 0.0) / spp)


# ------------------------------------------------------------------ player hooks
def field_of(asset) -> ProbeField | None:
    """The asset's ProbeField (parsed once per asset), or None without probes."""
    cache = asset._readers  # the asset's per-instance cache of lazily opened readers
    if "probes" not in cache:
        d = asset.manifest.get("probes")
        cache["probes"] = None if d is None else ProbeField(asset.path, d)
    return cache["probes"]


def query(asset, what: str, points, normals, frame: int) -> np.ndarray:
    from .geometry_query import _vectors

    f = field_of(asset)
    if f is None:
        raise Error(f"{asset.path}: the asset has no light probes (capture with --probes)")
    p = _vectors("points", points)
    if what == "radiance_sh":
        return f.radiance_sh(p, frame)
    n = np.broadcast_to(_vectors("normals", normals, len(p)), p.shape)
    ln = np.linalg.norm(n, axis=1, keepdims=True)
    if np.any(ln <= 0):
        raise Error("normals: expected non-zero vectors")
    return f.irradiance(p, n / ln, frame)


# ------------------------------------------------------------------ Blender probes
def sh_from_equirect(img: np.ndarray) -> np.ndarray:
    """(P, H, W, 3) linear equirectangular radiance (the layout above) -> (P, 9, 3) harmonics,
    integrating over pixel centres with their solid angles."""
    p, h, w, _ = img.shape
    theta = (np.arange(h) + 0.5) * np.pi / h
    phi = -np.pi + (np.arange(w) + 0.5) * 2 * np.pi / w
    th, ph = np.meshgrid(theta, phi, indexing="ij")
    d = np.stack([np.sin(th) * np.sin(ph), np.cos(th), -np.sin(th) * np.cos(ph)], -1).reshape(-1, 3)
    dw = (np.sin(th) * (np.pi / h) * (2 * np.pi / w)).reshape(-1)
    y = sh_basis(d) * dw[:, None]  # (HW, 9)
    return np.einsum("hk,phc->pkc", y, img.reshape(p, -1, 3).astype(np.float64))


def pack_blender_probes(writer, src: Path, capture_file: str) -> None:
    """The pack hook: probes of a Blender capture folder (``capture.json["probes"]``) into the
    asset being written (harmonics from the panoramas; no sun split: Cycles' lights are
    whatever the scene holds)."""
    from .asset import _safe_path
    from .imageio_utils import read_exr

    plan = json.loads((Path(src) / capture_file).read_text(encoding="utf-8"))
    d = plan.get("probes")
    if d is None:
        return
    where = f"{capture_file}.probes"
    if not isinstance(d, dict):
        raise Error(f"{where}: expected a JSON object")
    lay = _points_layout(d.get("positions"), f"{where}.positions") if d.get("layout") == "points" else None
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
            path = _safe_path(Path(src), name, f"{where}.files[{f}][{i}]")
            img = read_exr(path, "RGB")
            if img.shape != (h, w, 3):
                raise Error(f"{path}: expected a {w}x{h} RGB panorama, got shape {img.shape}")
            imgs.append(np.nan_to_num(np.maximum(img, 0.0), nan=0.0, posinf=0.0))
        img = np.stack(imgs).astype(np.float32)
        recs.append({"sh": sh_from_equirect(img).astype(np.float32), "image": img})
    writer.extra["probes"] = write(writer.tmp, lay, recs, source="blender cycles", spp=plan.get("samples"))


def writer_frames(writer) -> int:
    return len(writer.color_files)
