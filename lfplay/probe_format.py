"""The light-probe data format that capture writes and playback reads: where the probes are
(:class:`ProbeLayout`), the order-2 real spherical-harmonic basis they are stored in, and the
harmonics of an equirectangular image.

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
projects to ``E_sun Y(s)``). The equirectangular images hold surfaces and sky (a delta sun has
no pixel), row 0 up (+y), the centre column looking along -z; harmonics order Y00, Y1-1 (y),
Y10 (z), Y11 (x), Y2-2 (xy), Y2-1 (yz), Y20 (3z^2 - 1), Y21 (xz), Y22 (x^2 - y^2) in world axes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from lfplay.errors import Error

FORMAT = "lfplay.probes"
BASIS = "real spherical harmonics l<=2 (Y00, Y1-1=y, Y10=z, Y11=x, Y2-2=xy, Y2-1=yz, Y20, Y21=xz, Y22), world axes, incident radiance"
# Ramamoorthi & Hanrahan 2001: irradiance = sum_lm A_l L_lm Y_lm(n)
A_HAT = np.array([np.pi] + [2 * np.pi / 3] * 3 + [np.pi / 4] * 5)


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


def sh_irradiance_signed(sh: np.ndarray, normals: np.ndarray) -> np.ndarray:
    """:func:`sh_irradiance` without the clamp at 0 (for harmonics a delta light was taken out of)."""
    return np.einsum("nk,nkc->nc", sh_basis(normals) * A_HAT, sh)


# ------------------------------------------------------------------------------ layout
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
    """A regular NX x NY x NZ grid of probes from ``lo`` to ``hi`` (an axis of one probe: its middle)."""
    shape = tuple(int(n) for n in shape)
    lo, hi = np.asarray(lo, np.float64), np.asarray(hi, np.float64)
    axes = [np.linspace(lo[a], hi[a], shape[a]) if shape[a] > 1 else np.array([0.5 * (lo[a] + hi[a])]) for a in range(3)]
    z, y, x = np.meshgrid(axes[2], axes[1], axes[0], indexing="ij")
    pos = np.stack([x.ravel(), y.ravel(), z.ravel()], axis=1)  # x fastest
    return ProbeLayout("grid", pos, shape, lo, hi)

def points_layout(pts, where: str) -> ProbeLayout:
    """A list of probe points, checked: finite, distinct, at most 4096, spanning a volume
    (``where`` names the value in errors)."""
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


# ------------------------------------------------------------------ equirect images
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
