"""What every importer shares: the import report, hold-out parsing, PFM reading, the
surface fit (plane or sphere) and the asset write."""

from __future__ import annotations

import math
import re
import time
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from lfplay import limits
from lfplay.asset.depth import check_depth, clean_depth, no_surface, surface_range
from lfplay.asset.reader import mean_up
from lfplay.asset.writer import AssetWriter
from lfplay.depth.estimate import StageProgress, auto_bracket, default_bracket, estimate_depth, estimate_stages
from lfplay.depth.exposure import apply_gains, exposure_gains
from lfplay.depth.focus import photo_consistent_focus
from lfplay.depth.settings import EstimateSettings
from lfplay.depth.views import central_camera
from lfplay.errors import Error
from lfplay.geometry.camera import Camera
from lfplay.geometry.rig import SphereSurface, plane_from_cameras, typical_spacing

SURFACES = ("auto", "plane", "sphere-in", "sphere-out")
EXPOSURE_SIZE = 32  # views (their shorter side, about) of the coarse depth the exposure gains are found on
EXPOSURE_CHECK = 24  # photos whose gains are checked first (``exposure_for_import``)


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
    depth_stats: dict | None = None  # the "no surface" rule's counts over the source depth (lfplay.asset.depth)
    surface_reason: str = ""  # why this surface (coverage of the cameras' views, or the user's choice)
    focus: dict | None = None  # the default focus distance and how it was chosen
    estimate: dict | None = None  # --depth estimate: bracket, settings, time
    exposure: dict | None = None  # with an estimate: the photos' exposure gains, and whether corrected
    depth_auto: dict | None = None  # --depth auto on data with no depth: the prediction and the decision

    def to_json(self) -> dict:
        return {
            "format": self.format, "source": self.source, "cameras": self.cameras, "holdout": list(self.holdout),
            "surface": self.surface, "fit": self.fit, "residual": float(self.residual), "depth": self.depth,
            "depth_range": self.depth_range, "notes": list(self.notes), "depth_stats": self.depth_stats,
            "surface_reason": self.surface_reason, "focus": self.focus, "estimate": self.estimate,
            "exposure": self.exposure, "depth_auto": self.depth_auto,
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
        if self.surface_reason:
            lines.append(f"  surface choice: {self.surface_reason}")
        if self.depth_stats is not None:
            st = self.depth_stats
            lines.append(f"  depth texels: {st['sky']} of {st['texels']} sky ({100 * st['sky_fraction']:.3g} %), "
                         f"{st['invalid']} invalid ({100 * st['invalid_fraction']:.3g} %): nothing there")
        if self.depth_range is not None:
            lines.append(f"  depth range (real surfaces): {self.depth_range[0]:.4g} .. {self.depth_range[1]:.4g}")
        if self.focus is not None:
            lines.append(f"  default focus: {self.focus['distance']:.4g} ({self.focus['criterion']})")
        for n in self.notes:
            lines.append(f"  note: {n}")
        return "\n".join(lines)


# ------------------------------------------------------------------------------ helpers

# ``--depth auto`` on data that holds no depth (``auto_depth``) estimates it where the estimate is
# predicted to take at most AUTO_ESTIMATE_S seconds here and the views overlap enough to match
# (MIN_OVERLAP of the central camera's view seen by two neighbours); else it says what the
# estimate would take
AUTO_ESTIMATE_S = 60.0
MIN_OVERLAP = 0.5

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
    limits.check_pixels(w, h, str(path))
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
    ``none`` holds nothing out (``lfplay import hci --holdout none`` keeps all 81 views).
    """
    out: list[int] = []
    for spec in specs or []:
        for s in re.split(r"[;\s]+", str(spec).strip()):
            if not s or (s.lower() == "none" and s not in names):  # "--holdout none": keep every camera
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
            elif re.fullmatch(r"#\d+", s):
                idx = int(s[1:])
                if idx >= len(names):
                    raise Error(f"--holdout {s}: camera index out of range (#0..#{len(names) - 1})")
            elif re.fullmatch(r"\d+", s):
                idx = int(s)
                numbered = [i for i, n in enumerate(names) if _trailing_number(n) == idx]
                if numbered and idx not in numbered:
                    at = repr(names[idx]) if idx < len(names) else "out of range"
                    raise Error(f"--holdout {s}: ambiguous: camera index {idx} is {at} but camera "
                                f"{names[numbered[0]]!r} has the number {idx}; "
                                f"write --holdout {names[numbered[0]]} for that camera, or #{idx} for the index")
                if idx >= len(names):
                    raise Error(f"--holdout {s}: camera index out of range (0..{len(names) - 1}); cameras are named "
                                f"{names[0]!r} .. {names[-1]!r}")
            else:
                hint = "grid 'row,col', " if grid is not None else ""
                raise Error(f"--holdout {s!r}: expected {hint}a camera name or an index (e.g. {names[0]!r} or 0)")
            if idx not in out:
                out.append(idx)
    if len(out) >= len(names):
        raise Error("--holdout: cannot hold out every camera")
    return out


def _trailing_number(name: str):
    m = re.search(r"(\d+)$", name)
    return int(m.group(1)) if m else None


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


def typical_depth(cameras: list[Camera]) -> float:
    """A scene depth from the rig alone: the z-depth of the point nearest every optical axis
    when the cameras converge on it, else 10 camera spacings."""
    pts = np.array([c.pose.position for c in cameras])
    fwd = np.array([c.pose.forward for c in cameras])
    sp = typical_spacing(pts)
    a = np.zeros((3, 3))
    b = np.zeros(3)
    for p, f in zip(pts, fwd):
        m = np.eye(3) - np.outer(f, f)
        a += m
        b += m @ p
    w = np.linalg.eigvalsh(a)
    if w[0] > 1e-3 * len(cameras):
        x = np.linalg.solve(a, b)
        zd = np.einsum("ij,ij->i", x - pts, fwd)
        if np.median(zd) > 0:
            return float(np.median(zd[zd > 0]))
    return 10.0 * sp


def view_coverage(cameras: list[Camera], surface, depth: float, *, aperture: float = 1.5, rays: int = 8,
                  max_viewers: int = 48) -> float:
    """How well a surface covers the cameras' own views, leave-one-out: the fraction of view
    rays of each camera (a ``rays`` x ``rays`` grid) for which another camera within the
    aperture (``aperture`` camera spacings of the ray's point on the surface) sees the ray's
    point on the focus surface ``depth`` from the rig surface (a plane parallel to the rig
    plane, met in front of the viewer; a concentric sphere, or the point at z-depth
    ``depth`` where the ray misses it). 1: every ray of every view is played from cameras
    that saw it; a plane the views run along (an arc of cameras) scores low."""
    pts = np.array([c.pose.position for c in cameras])
    n = len(cameras)
    alpha = aperture * typical_spacing(pts)
    if surface.kind == "plane":
        cam_s = surface.to_plane_coords(pts)
    else:
        cdir = pts - surface.center
        cdir /= np.maximum(np.linalg.norm(cdir, axis=1, keepdims=True), 1e-300)
    viewers = np.unique(np.linspace(0, n - 1, min(n, max_viewers)).round().astype(int))
    total = 0.0
    for i in viewers:
        cam = cameras[i]
        k = cam.intrinsics
        uu, vv = np.meshgrid((np.arange(rays) + 0.5) * k.width / rays, (np.arange(rays) + 0.5) * k.height / rays)
        d = np.stack([(uu - k.cx) / k.fx, -(vv - k.cy) / k.fy, -np.ones_like(uu)], -1).reshape(-1, 3)
        d = d @ cam.pose.rotation.T
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        o = cam.pose.position
        if surface.kind == "plane":
            den = d @ surface.normal
            with np.errstate(divide="ignore", invalid="ignore"):
                t = ((surface.origin - o) @ surface.normal) / den
            ok = np.abs(den) > 1e-6
            x = o + d * np.where(ok, t, 0.0)[:, None]
            dist = np.linalg.norm(surface.to_plane_coords(x)[:, None, :] - cam_s[None], axis=-1)
        else:
            oc = o - surface.center
            bq = d @ oc
            disc = bq * bq - (oc @ oc - surface.radius ** 2)
            ok = disc >= 0
            sq = np.sqrt(np.maximum(disc, 0.0))
            t = -bq - sq if surface.facing == "in" else -bq + sq
            x = o + d * t[:, None]
            xd = x - surface.center
            xd /= np.maximum(np.linalg.norm(xd, axis=1, keepdims=True), 1e-300)
            dist = surface.radius * np.arccos(np.clip(xd @ cdir.T, -1.0, 1.0))
        # the ray's point on the focus surface (what focus-surface playback shows there)
        if surface.kind == "plane":
            fn = surface.normal
            den = d @ fn
            with np.errstate(divide="ignore", invalid="ignore"):
                tf = ((surface.origin - fn * depth - o) @ fn) / den
            ok &= np.isfinite(tf) & (tf > 0)
            pnt = o + d * np.where(ok, tf, 0.0)[:, None]
        else:  # the concentric focus sphere; where the ray misses it, the point at that depth
            rf = max(surface.radius - depth, 0.01 * surface.radius) if surface.facing == "in" else surface.radius + depth
            oc = o - surface.center
            bq = d @ oc
            disc = bq * bq - (oc @ oc - rf ** 2)
            sq = np.sqrt(np.maximum(disc, 0.0))
            tf = -bq - sq if surface.facing == "in" else -bq + sq
            hit = (disc >= 0) & (tf > 0)
            tz = depth / np.maximum(d @ cam.pose.forward, 1e-3)
            pnt = o + d * np.where(hit, tf, tz)[:, None]
        within = (dist < alpha) & ok[:, None]
        within[:, i] = False
        sees = np.zeros_like(within)
        for j in np.flatnonzero(within.any(axis=0)):
            uv, z = cameras[j].project(pnt)
            kj = cameras[j].intrinsics
            sees[:, j] = (z > 0) & (uv[:, 0] >= 0) & (uv[:, 0] <= kj.width) & (uv[:, 1] >= 0) & (uv[:, 1] <= kj.height)
        total += float(np.mean((within & sees).any(axis=1)))
    return total / len(viewers)


def fit_surface(cameras: list[Camera], choice: str = "auto", *, depth: float | None = None):
    """Fit the parameterisation surface to camera centres.

    Returns (surface, name, residual, fit) with name one of "plane", "sphere-in", "sphere-out".
    ``auto`` takes the surface that covers the cameras' views better (:func:`view_coverage`,
    leave-one-out, with the scene at z-depth ``depth``, default :func:`typical_depth`); on a
    tie (within 2 %), the sphere where the cameras lie clearly better on it (plane residual
    above 5 % of the rig's extent and twice the sphere's), else the plane. The sphere faces
    in when the cameras look towards its centre on average.
    ``fit["reason"]`` says why.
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
    sphere_ok = math.isfinite(r) and r < 1e3 * extent
    if math.isfinite(r):
        fit["sphere"] = {"center": c.tolist(), "radius": float(r), "rms": float(srms), "facing": facing,
                         "mean_cos_towards_centre": facing_score}
    if choice == "auto":
        if not sphere_ok or len(cameras) < 4:
            choice = "plane"
            fit["reason"] = "plane: the camera centres determine no sphere"
        else:
            z = typical_depth(cameras) if depth is None else float(depth)
            sph = SphereSurface(np.asarray(c, np.float64), float(r), facing)
            cov = {"plane": view_coverage(cameras, plane, z), f"sphere-{facing}": view_coverage(cameras, sph, z)}
            fit["coverage"] = cov
            cs, cp = cov[f"sphere-{facing}"], cov["plane"]
            numbers = (f"leave-one-out rays seen by a camera in a 1.5-spacing aperture, scene at depth {z:.3g}: "
                       f"plane {100 * cp:.0f} %, sphere-{facing} {100 * cs:.0f} %")
            if abs(cs - cp) > 0.02:
                choice = f"sphere-{facing}" if cs > cp else "plane"
                fit["reason"] = f"{choice}: it covers the cameras' views better ({numbers})"
            else:  # as good as each other: the surface the cameras lie on (clearly) better
                sphere_better = prms > 0.05 * extent and srms * 2 < prms
                choice = f"sphere-{facing}" if sphere_better else "plane"
                fit["reason"] = (f"{choice}: both cover the cameras' views alike ({numbers}); the camera centres lie "
                                 f"{'better on the sphere' if sphere_better else 'on the plane as well'} "
                                 f"(rms {srms:.3g} vs {prms:.3g})")
    else:
        fit.setdefault("reason", f"{choice}: chosen by the user or the format")
    if choice == "plane":
        return plane, "plane", float(prms), fit
    if not math.isfinite(r):
        raise Error(f"--surface {choice}: the cameras do not determine a sphere (need 4 or more non-coplanar centres)")
    want = choice.split("-")[1]
    return SphereSurface(np.asarray(c, np.float64), float(r), want), choice, float(srms), fit


def read_depth_maps(maps, files, report: ImportReport, where: str):
    """The data's own depth through the one "no surface" rule: cleaned maps (inf where
    nothing is there), counts in the report; refused when no texel is a surface."""
    stats = check_depth(maps, files, where)
    report.depth_stats = stats.to_json()
    if stats.sky or stats.invalid:
        report.notes.append(stats.summary())
    return [clean_depth(m) for m in maps]


def estimate_for_import(cameras: list[Camera], images, hold, report: ImportReport, bracket=None,
                        settings: EstimateSettings | None = None, progress: bool = False) -> list:
    """``--depth estimate``: per-camera depth of every kept camera from its kept neighbours
    (a held-out camera is never used); None for the held-out ones."""
    keep = [i for i in range(len(cameras)) if i not in hold]
    kc = [cameras[i] for i in keep]
    ki = [images[i] for i in keep]
    t0 = time.perf_counter()
    src = "the format's disparity range"
    prog = StageProgress(progress)  # a line per stage: the bracket's, the exposure's and the estimate's
    # counted from the first line
    exposure = len(kc) >= 3  # the exposure check needs a neighbourhood
    prog.plan((bracket is None) + exposure + estimate_stages(kc, settings))
    if bracket is None:
        prog.start("bracket")
        bracket = auto_bracket(kc, ki)
        prog.finish()
        src = "a coarse sweep of the central camera"
    near, far = float(bracket[0]), float(bracket[1])
    s = settings or EstimateSettings()
    if exposure:
        # a photo exposed unlike its neighbours is brought to theirs before the estimate (its
        # matching cost compares colours); held-out photos stay as they are
        prog.start("exposure")
        exposure_for_import(kc, ki, keep, images, near, far, s, report)
        prog.finish()
    est = estimate_depth(kc, ki, near, far, s, progress=prog)
    out = [None] * len(cameras)
    for n, i in enumerate(keep):
        out[i] = est[n]
    report.depth = "per-camera (estimated: plane sweep over each camera's neighbours)"
    report.estimate = {"near": near, "far": far, "bracket_from": src, "neighbours": s.neighbours,
                       "seconds": time.perf_counter() - t0}
    report.notes.append(f"depth estimated from the views (bracket {near:.4g} .. {far:.4g} from {src}, "
                        f"{s.neighbours} neighbours per camera, {time.perf_counter() - t0:.1f} s)")
    return out


def exposure_for_import(kc: list[Camera], ki: list, keep: list[int], images: list, near: float, far: float,
                        s: EstimateSettings, report: ImportReport) -> None:
    """Per-photo exposure gains (``lfplay.depth.exposure``) of the kept photos ``ki`` from a
    coarse estimate of their depth (views at ``EXPOSURE_SIZE`` px: the gains are medians over
    many pixels, and a coarse depth finds enough co-visible ones), checked first on
    ``EXPOSURE_CHECK`` photos spread over the set and their neighbours; where the photos' exposures
    differ, each kept photo is corrected in ``ki`` and in ``images`` (at ``keep``). The
    report's ``exposure`` says what was found and done."""
    cs = replace(s, max_size=EXPOSURE_SIZE)
    some = sorted({int(round(q)) for q in np.linspace(0, len(kc) - 1, min(len(kc), EXPOSURE_CHECK))})
    coarse = estimate_depth(kc, ki, near, far, cs, which=some)  # a sample first: most sets are consistent
    gains, info = exposure_gains(kc, ki, [coarse.get(n) for n in range(len(kc))])
    if info["apply"] and len(some) < len(kc):  # they are not: every photo's gain, from every photo's depth
        coarse = estimate_depth(kc, ki, near, far, cs)
        gains, info = exposure_gains(kc, ki, [coarse[n] for n in range(len(kc))])
    report.exposure = {"gain_rms": round(info["rms"], 4), "drift_rms": round(info["drift_rms"], 4),
                       "pairs": info["pairs"], "corrected": info["apply"]}
    if not info["apply"]:
        return
    for n, i in enumerate(keep):
        images[i] = ki[n] = apply_gains(ki[n], gains[n])
    lo, hi = float(gains.mean(axis=1).min()), float(gains.mean(axis=1).max())
    report.exposure.update(gain_min=round(lo, 4), gain_max=round(hi, 4))
    report.notes.append(f"exposure varies from photo to photo (gains {lo:.3f} .. {hi:.3f} of their neighbours', "
                        f"from {info['pairs']} overlapping pairs): each photo brought to its neighbours' exposure")


def auto_depth(cameras: list[Camera], images, hold, report: ImportReport, bracket=None,
               progress: bool = False, settings: EstimateSettings | None = None) -> list | None:
    """``--depth auto`` where the data holds no depth: the estimate (``estimate_for_import``)
    where it is predicted to take at most ``AUTO_ESTIMATE_S`` here
    (``lfplay.depth.cost.predict_seconds``, a timed estimate of a small sample) and the views
    overlap enough to match (``lfplay.depth.cost.view_overlap`` at least ``MIN_OVERLAP``, at the
    middle of ``bracket`` where the data states one, else the rig's ``typical_depth``); else
    None, and a note says what ``--depth estimate`` would take. ``report.depth_auto`` keeps
    the prediction, the overlap and the decision."""
    from lfplay.depth.cost import predict_seconds, view_overlap

    keep = [i for i in range(len(cameras)) if i not in hold]
    kc, ki = [cameras[i] for i in keep], [images[i] for i in keep]
    if len(kc) < 3:
        report.notes.append("no depth: focus-plane playback only (fewer than three cameras to estimate depth from)")
        report.depth_auto = {"estimated": False, "reason": "fewer than three cameras"}
        return None
    z = 2.0 * bracket[0] * bracket[1] / (bracket[0] + bracket[1]) if bracket is not None else typical_depth(kc)
    overlap = view_overlap(kc, z)
    try:
        secs = predict_seconds(kc, ki, settings, bracket=bracket)
    except Error as e:  # the views cannot be matched (no neighbour looking the same way, ...)
        report.notes.append(f"no depth: focus-plane playback only (--depth auto: no estimate: {e})")
        report.depth_auto = {"estimated": False, "reason": str(e), "overlap": round(overlap, 3)}
        return None
    go = secs <= AUTO_ESTIMATE_S and overlap >= MIN_OVERLAP
    took = f"{secs:.1f}" if secs < 10 else f"{secs:.0f}"
    report.depth_auto = {"estimated": go, "predicted_s": round(secs, 2), "overlap": round(overlap, 3),
                         "max_s": AUTO_ESTIMATE_S, "min_overlap": MIN_OVERLAP}
    if go:
        report.notes.append(f"no depth in the data: estimated from the views (--depth auto: predicted about "
                            f"{took} s here, {100 * overlap:.0f} % of the central view seen by two neighbours; "
                            "--depth none skips it)")
        try:
            return estimate_for_import(cameras, images, hold, report, bracket=bracket, settings=settings,
                                       progress=progress)
        except Error as e:  # auto never fails an import the data itself allows: colour only, said so
            report.notes.append(f"no depth: focus-plane playback only (--depth auto: the estimate failed: {e})")
            report.depth_auto.update(estimated=False, reason=str(e))
            report.depth, report.estimate = "none", None
            return None
    why = (f"only {100 * overlap:.0f} % of the central view is seen by two neighbours" if overlap < MIN_OVERLAP
           else f"more than --depth auto's {AUTO_ESTIMATE_S:.0f} s")
    report.notes.append(f"this capture has no depth: focus-plane playback only; --depth estimate takes about {took} s "
                        f"here ({why}) and usually gains most on photo sets")
    return None


def focus_depth(cameras: list[Camera], images, depths, hold, report: ImportReport, bracket=None) -> float:
    """The scene's typical z-depth from the central kept camera, recorded in ``report.focus``
    (:func:`focus_on_surface` turns it into the default focus distance).

    With depth: the median inverse depth of the central kept camera's real surfaces. Without:
    :func:`photo_consistent_focus` over the kept views (a held-out view is never used)."""
    keep = [i for i in range(len(cameras)) if i not in hold]
    kc = [cameras[i] for i in keep]
    c = central_camera(kc)
    if depths is not None and depths[keep[c]] is not None:
        d = np.asarray(depths[keep[c]])
        real = d[~no_surface(d)]
        z = 1.0 / float(np.median(1.0 / real)) if real.size else typical_depth(kc)
        how = {"criterion": f"median inverse depth of {kc[c].name}'s real surfaces", "camera": kc[c].name}
    else:
        near, far = bracket if bracket is not None else default_bracket(kc)
        z, how = photo_consistent_focus(kc, [images[i] for i in keep], near, far)
        how["criterion"] = f"photo-consistent, {how['criterion']}"
    report.focus = {"z_depth": float(z), **how}
    return float(z)


def focus_on_surface(report: ImportReport, cameras: list[Camera], surface) -> float:
    """``report.focus``'s z-depth (seen from its camera) as a focus distance from the rig surface."""
    cam = next(c for c in cameras if c.name == report.focus["camera"])
    z = report.focus["z_depth"]
    if surface.kind == "plane":
        off = float((cam.pose.position - surface.origin) @ surface.normal)
        dist = z * abs(float(cam.pose.forward @ surface.normal)) + off
    else:  # inward: towards the centre; outward: away from it (lfplay.playback.sphere)
        dist = z
    dist = float(max(dist, 1e-6))
    report.focus["distance"] = dist
    return dist


def _write(out, report: ImportReport, cameras, surface, images, depths, hold, rig_spec, *, proxies=(),
           depth_range=None, extra=None, fps=24.0, focus=None):
    """Write the asset: kept cameras as the light field, ``hold`` as references.

    Records the capture's up (the kept cameras' mean up axis, unless ``extra`` gives one) and
    ``focus`` (the default focus distance) in the manifest."""
    keep = [i for i in range(len(cameras)) if i not in hold]
    report.cameras = len(keep)
    report.holdout = [cameras[i].name for i in hold]
    colour = np.stack([images[i] for i in keep]).astype(np.float32)
    depth = None
    if depths is not None:
        depth = np.stack([clean_depth(depths[i]) for i in keep])
        if depth_range is None:
            depth_range = surface_range(depth, 0.02)
    extra = dict(extra or {})
    extra.setdefault("up", mean_up([cameras[i] for i in keep]).tolist())
    if focus is not None:
        extra["focus_distance"] = float(focus)
    with AssetWriter(out, [cameras[i] for i in keep], surface, rig_spec=rig_spec, fps=fps) as w:
        w.add_frame(colour, depth)
        for i in hold:
            w.add_reference(cameras[i].name, cameras[i], images[i],
                            None if depths is None or depths[i] is None else depths[i])
        for name, cam, d in proxies:
            w.add_depth_proxy(name, cam, d)
        if depth_range is not None:
            w.depth_range_override = depth_range
        report.depth_range = None if depth_range is None else [float(v) for v in depth_range]
        w.extra["import"] = report.to_json()
        w.extra.update(extra)
    return report


def _margin_range(d: np.ndarray, margin: float = 0.05):
    """(near, far) of the real surfaces in ``d`` (lfplay.asset.depth's rule), widened by ``margin``."""
    return surface_range(d, margin)
