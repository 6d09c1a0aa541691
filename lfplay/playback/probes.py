"""Light probes (Cordingley 2017, section 9.1.1): the asset's probes, interpolated at play (recorded by
:mod:`lfplay.capture.probes`).

A real-time object inside a light field should take the scene's lighting. At capture the
path tracer records, at each probe point and frame, the incident radiance over the sphere
as order-2 real spherical harmonics (9 coefficients x RGB) and a small equirectangular
image (kernels/probes.py). At playback :class:`ProbeField` interpolates the harmonics:
trilinearly on a regular grid, barycentrically over a Delaunay tetrahedralisation of a
point list (the scheme of Unity's and Unreal's light probes); a point outside the probes'
hull takes the nearest point of the hull (the nearest face).

The manifest field and the harmonics' basis are :mod:`lfplay.probe_format`'s. Where the
field gives ``sun``, :meth:`ProbeField.irradiance` takes the sun out of the harmonics and adds
it back exactly (``vis E_sun max(0, n.s)``), so the order-2 truncation applies only to the
smooth rest (sky, area lights, bounce light).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

import lfplay.validate as V
from lfplay.asset.manifest import safe_path
from lfplay.errors import Error
from lfplay.probe_format import FORMAT, points_layout, sh_basis, sh_irradiance, sh_irradiance_signed


# ------------------------------------------------------------------------------ read
class ProbeField:
    """Probes of an asset, interpolated (see the module docstring).

    Attributes:
        positions: (P, 3) float64; layout: "grid" or "points"; frames: probe frame count.
    """

    def __init__(self, root: Path, d: dict, where: str = "lightfield.json.probes"):
        self.root = Path(root)
        if V.typed(d, "format", str, where) != FORMAT:
            raise Error(f"{where}.format: expected {FORMAT!r}, got {d.get('format')!r}")
        self.layout = V.typed(d, "layout", str, where)
        if self.layout not in ("grid", "points"):
            raise Error(f"{where}.layout: expected 'grid' or 'points', got {self.layout!r}")
        pos = V.typed(d, "positions", list, where)
        lay = points_layout(pos, f"{where}.positions") if self.layout == "points" or len(pos) < 2 else None
        self.positions = lay.positions if lay is not None else np.asarray(pos, np.float64)
        if self.positions.ndim != 2 or self.positions.shape[1] != 3 or not np.all(np.isfinite(self.positions)):
            raise Error(f"{where}.positions: expected a list of [x, y, z] points")
        p = len(self.positions)
        if self.layout == "grid":
            gr = V.typed(d, "grid", dict, where)
            shape = V.typed(gr, "shape", list, f"{where}.grid")
            if len(shape) != 3 or not all(isinstance(n, int) and n >= 1 for n in shape) or math.prod(shape) != p:
                raise Error(f"{where}.grid.shape: expected 3 positive integers with product {p}, got {shape!r}")
            self.shape = tuple(shape)
            self.lo = V.vector_field(gr, "min", 3, f"{where}.grid")
            self.hi = V.vector_field(gr, "max", 3, f"{where}.grid")
        self.frames = V.int_field(d, "frames", where, lo=1)
        shd = V.typed(d, "sh", dict, where)
        self.sh_path = safe_path(self.root, shd.get("file"), f"{where}.sh.file")
        vd = d.get("valid")
        self.valid_path = safe_path(self.root, vd.get("file"), f"{where}.valid.file") if isinstance(vd, dict) else None
        self.sun = None
        sd = d.get("sun")
        if isinstance(sd, dict):
            self.sun = (np.asarray(sd["direction"], np.float64), np.asarray(sd["irradiance"], np.float64),
                        safe_path(self.root, sd.get("visibility_file"), f"{where}.sun.visibility_file"))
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
        from lfplay.asset.images import read_exr, unpack_atlas

        eq = self.equirect
        if not isinstance(eq, dict):
            raise Error(f"{self.where}: no equirect images")
        files = eq.get("files") or []
        f = self.frame_of(frame)
        path = safe_path(self.root, files[f] if f < len(files) else None, f"{self.where}.equirect.files[{f}]")
        return unpack_atlas(read_exr(path, "RGB"), len(self.positions), int(eq["columns"]), int(eq["height"]), int(eq["width"]), str(path))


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

# ------------------------------------------------------------------ player hooks
def field_of(asset) -> ProbeField | None:
    """The asset's ProbeField (parsed once per asset), or None without probes."""
    cache = asset._readers  # the asset's per-instance cache of lazily opened readers
    if "probes" not in cache:
        d = asset.manifest.get("probes")
        cache["probes"] = None if d is None else ProbeField(asset.path, d)
    return cache["probes"]


def query(asset, what: str, points, normals, frame: int) -> np.ndarray:
    from lfplay.playback.geometry_query import _vectors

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
