"""What every importer shares: the import report, hold-out parsing, PFM reading, the
surface fit (plane or sphere) and the asset write."""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from lfplay.asset.writer import AssetWriter
from lfplay.errors import Error
from lfplay.geometry.camera import Camera
from lfplay.geometry.rig import SphereSurface, plane_from_cameras

SURFACES = ("auto", "plane", "sphere-in", "sphere-out")


@dataclass
class ImportReport:
    """What an importer did.

    Attributes:
        format: the source format.
        source: the source file or folder.
        cameras: number of cameras in the light field (hold-outs excluded).
        holdout: names of the cameras stored as reference views.
        surface: "plane", "sphere-in" or "sphere-out".
        fit: the fit of each candidate surface: {"plane": {"rms": ..}, "sphere": {"center":.., "radius":.., "rms":..}}.
        residual: RMS distance of camera centres from the chosen surface (world units).
        depth: "per-camera", "proxy" or "none".
        notes: assumptions and warnings worth reading.
    """

    format: str
    source: str
    cameras: int = 0
    holdout: list = field(default_factory=list)
    surface: str = "plane"
    fit: dict = field(default_factory=dict)
    residual: float = 0.0
    depth: str = "none"
    depth_range: list | None = None
    notes: list = field(default_factory=list)

    def to_json(self) -> dict:
        return {
            "format": self.format, "source": self.source, "cameras": self.cameras, "holdout": list(self.holdout),
            "surface": self.surface, "fit": self.fit, "residual": float(self.residual), "depth": self.depth,
            "depth_range": self.depth_range, "notes": list(self.notes),
        }

    def summary(self) -> str:
        lines = [f"imported {self.format} {self.source}: {self.cameras} cameras"
                 + (f", {len(self.holdout)} held out ({', '.join(self.holdout)})" if self.holdout else "")]
        pf = self.fit.get("plane")
        sf = self.fit.get("sphere")
        if pf is not None:
            lines.append(f"  plane fit: rms residual {pf['rms']:.4g}")
        if sf is not None:
            lines.append(f"  sphere fit: centre {np.round(sf['center'], 4).tolist()}, radius {sf['radius']:.4g}, "
                         f"rms residual {sf['rms']:.4g}, facing {sf['facing']}")
        lines.append(f"  surface: {self.surface} (residual {self.residual:.4g}); depth: {self.depth}")
        for n in self.notes:
            lines.append(f"  note: {n}")
        return "\n".join(lines)


# ------------------------------------------------------------------------------ helpers
def read_pfm(path) -> np.ndarray:
    """Read a PFM image as float32 (H, W) or (H, W, 3), top row first.

    PFM stores rows bottom-up; a negative scale means little-endian.
    """
    path = Path(path)
    try:
        data = path.read_bytes()
    except OSError as e:
        raise Error(f"{path}: cannot read ({e})") from None
    # header "Pf\nW H\nscale\n" (whitespace separated), then W*H*channels float32, bottom row first
    m = re.match(rb"(P[fF])\s+(\d+)\s+(\d+)\s+(\S+)\s", data[:256])
    if m is None:
        raise Error(f"{path}: not a PFM file (bad header)")
    kind = m.group(1).decode("ascii")
    w, h = int(m.group(2)), int(m.group(3))
    try:
        scale = float(m.group(4))
    except ValueError:
        raise Error(f"{path}: not a PFM file (bad scale {m.group(4)!r})") from None
    if w <= 0 or h <= 0 or scale == 0 or not math.isfinite(scale):
        raise Error(f"{path}: not a PFM file (header {kind} {w} {h} {scale})")
    ch = 3 if kind == "PF" else 1
    n = w * h * ch * 4
    body = data[m.end() : m.end() + n]
    if len(body) != n:
        raise Error(f"{path}: truncated PFM (expected {n} bytes of {w}x{h}x{ch} float32, got {len(body)})")
    a = np.frombuffer(body, dtype="<f4" if scale < 0 else ">f4").astype(np.float32)
    a = a.reshape(h, w, ch)[::-1]
    return np.ascontiguousarray(a[..., 0] if ch == 1 else a)


def parse_holdout(specs, names: list[str], grid: dict | None = None) -> list[int]:
    """Camera indices for ``--holdout`` values.

    Each spec is ``"R,C"`` (grid row, column; needs ``grid`` {(r, c): index}), a camera
    name, or a camera index; a string may hold several separated by ``;`` or spaces.
    """
    out: list[int] = []
    for spec in specs or []:
        for s in re.split(r"[;\s]+", str(spec).strip()):
            if not s:
                continue
            idx = None
            m = re.fullmatch(r"(\d+),(\d+)", s)
            if m and grid is not None:
                rc = (int(m.group(1)), int(m.group(2)))
                if rc not in grid:
                    raise Error(f"--holdout {s}: no camera at grid row {rc[0]}, column {rc[1]}")
                idx = grid[rc]
            elif s in names:
                idx = names.index(s)
            elif re.fullmatch(r"\d+", s):
                idx = int(s)
                if idx >= len(names):
                    raise Error(f"--holdout {s}: camera index out of range (0..{len(names) - 1})")
            else:
                hint = "grid 'row,col', " if grid is not None else ""
                raise Error(f"--holdout {s!r}: expected {hint}a camera name or an index (e.g. {names[0]!r} or 0)")
            if idx not in out:
                out.append(idx)
    if len(out) >= len(names):
        raise Error("--holdout: cannot hold out every camera")
    return out


def fit_sphere(points: np.ndarray) -> tuple[np.ndarray, float, float]:
    """Least-squares sphere through (N, 3) points: (centre, radius, RMS residual)."""
    p = np.asarray(points, np.float64)
    if len(p) < 4:
        return p.mean(axis=0), float("inf"), float("inf")
    a = np.concatenate([2 * p, np.ones((len(p), 1))], axis=1)
    b = (p * p).sum(axis=1)
    sol, *_ = np.linalg.lstsq(a, b, rcond=None)
    c = sol[:3]
    r2 = sol[3] + c @ c
    if not (np.isfinite(r2) and r2 > 0):
        return c, float("inf"), float("inf")
    r = math.sqrt(r2)
    res = float(np.sqrt(np.mean((np.linalg.norm(p - c, axis=1) - r) ** 2)))
    return c, r, res


def fit_surface(cameras: list[Camera], choice: str = "auto"):
    """Fit the parameterisation surface to camera centres.

    Returns (surface, name, residual, fit) with name one of "plane", "sphere-in", "sphere-out".
    ``auto`` takes the plane unless the cameras lie clearly better on a sphere (plane residual
    above 5% of the rig's extent and at least twice the sphere's); the sphere faces in when
    the cameras look towards its centre on average.
    """
    if choice not in SURFACES:
        raise Error(f"--surface: expected one of {', '.join(SURFACES)}, got {choice!r}")
    pts = np.array([c.pose.position for c in cameras])
    plane, prms = plane_from_cameras(cameras)
    extent = float(np.sqrt(np.mean(np.sum((pts - pts.mean(axis=0)) ** 2, axis=1)))) or 1.0
    c, r, srms = fit_sphere(pts)
    fwd = np.array([cam.pose.forward for cam in cameras])
    to_c = c - pts
    facing_score = float(np.mean(np.sum(fwd * to_c, axis=1) / np.maximum(np.linalg.norm(to_c, axis=1), 1e-12)))
    facing = "in" if facing_score > 0 else "out"
    fit = {"plane": {"rms": float(prms), "origin": plane.origin.tolist(), "normal": plane.normal.tolist()}}
    if math.isfinite(r):
        fit["sphere"] = {"center": c.tolist(), "radius": float(r), "rms": float(srms), "facing": facing,
                         "mean_cos_towards_centre": facing_score}
    if choice == "auto":
        sphere_better = math.isfinite(r) and prms > 0.05 * extent and srms * 2 < prms and r < 1e3 * extent
        choice = f"sphere-{facing}" if sphere_better else "plane"
    if choice == "plane":
        return plane, "plane", float(prms), fit
    if not math.isfinite(r):
        raise Error(f"--surface {choice}: the cameras do not determine a sphere (need 4 or more non-coplanar centres)")
    want = choice.split("-")[1]
    return SphereSurface(np.asarray(c, np.float64), float(r), want), choice, float(srms), fit


def _write(out, report: ImportReport, cameras, surface, images, depths, hold, rig_spec, *, proxies=(),
           depth_range=None, extra=None, fps=24.0):
    """Write the asset: kept cameras as the light field, ``hold`` as references."""
    keep = [i for i in range(len(cameras)) if i not in hold]
    report.cameras = len(keep)
    report.holdout = [cameras[i].name for i in hold]
    colour = np.stack([images[i] for i in keep]).astype(np.float32)
    depth = None
    if depths is not None:
        depth = np.stack([depths[i] for i in keep]).astype(np.float32)
    with AssetWriter(out, [cameras[i] for i in keep], surface, rig_spec=rig_spec, fps=fps) as w:
        w.add_frame(colour, depth)
        for i in hold:
            w.add_reference(cameras[i].name, cameras[i], images[i], None if depths is None else depths[i])
        for name, cam, d in proxies:
            w.add_depth_proxy(name, cam, d)
        if depth_range is not None:
            w.depth_range_override = depth_range
        report.depth_range = None if depth_range is None else [float(v) for v in depth_range]
        w.extra["import"] = report.to_json()
        if extra:
            w.extra.update(extra)
    return report


def _margin_range(d: np.ndarray, margin: float = 0.05):
    fin = d[np.isfinite(d) & (d > 0) & (d < 1e29)]
    if not fin.size:
        return None
    lo, hi = float(fin.min()), float(fin.max())
    return (lo * (1 - margin), max(hi * (1 + margin), lo * (1 + margin) + 1e-6))


# --------------------------------------------------------------------------------- HCI
