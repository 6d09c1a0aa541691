"""Import light fields made elsewhere into lfplay assets (``lfplay import FORMAT SRC``).

Formats:

- ``transforms``: a NeRF-style ``transforms.json`` (nerfstudio / instant-ngp conventions).
- ``hci``: a scene folder of the HCI 4D Light Field Benchmark (9x9 shifted-sensor cameras).
- ``stanford``: a folder of the Stanford (New) Light Field Archive (``out_RR_CC_Y_X.png|jpg``).

Each importer returns an :class:`ImportReport` (cameras, surface fit, residual, notes), also
stored in the manifest under ``"import"``. ``holdout`` keeps chosen cameras out of the light
field and stores them as reference views, so ``lfplay eval`` can score playback against
real images.
"""

from __future__ import annotations

import configparser
import json
import math
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from lfplay.asset.writer import AssetWriter
from lfplay.geometry.camera import Camera, Intrinsics
from lfplay.errors import Error
from lfplay.asset.images import read_exr, read_image
from lfplay.geometry.pose import Pose, matrix_to_quat
from lfplay.geometry.rig import SphereSurface, plane_from_cameras, typical_spacing

FORMATS = ("transforms", "hci", "stanford")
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
def _euler_xyz(rx: float, ry: float, rz: float) -> np.ndarray:
    """Blender XYZ Euler angles -> rotation matrix (R = Rz @ Ry @ Rx)."""
    cx, sx, cy, sy, cz, sz = math.cos(rx), math.sin(rx), math.cos(ry), math.sin(ry), math.cos(rz), math.sin(rz)
    rxm = np.array([[1, 0, 0], [0, cx, -sx], [0, sx, cx]])
    rym = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
    rzm = np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]])
    return rzm @ rym @ rxm


@dataclass
class HCIScene:
    """The camera model of an HCI 4D benchmark scene (from ``parameters.cfg``).

    Cameras are parallel, on a grid in the centre camera's x-y plane: column c moves along
    the camera's +x by ``baseline`` per step, row r along -y (row 0 at the top). Sensors are
    shifted so that disparity 0 lies at ``focus_distance``: camera (r, c) has principal point
    (cx0 + f b (c-4) / F, cy0 + f b (r-4) / F). Then a point at z-depth Z seen by the centre at
    pixel (x, y) appears in view (r, c) at (x - d (c-4), y - d (r-4)) with disparity
    d = f b (1/Z - 1/F) pixels per camera step, as the benchmark's README states.
    """

    nx: int
    ny: int
    width: int
    height: int
    focal_px: float
    baseline: float
    focus_distance: float
    center_pose: Pose
    cfg: dict

    @property
    def centre(self) -> tuple[int, int]:
        return (self.ny // 2, self.nx // 2)

    def camera(self, r: int, c: int) -> Camera:
        r0, c0 = self.centre
        f, b, fd = self.focal_px, self.baseline, self.focus_distance
        k = Intrinsics(self.width, self.height, f, f,
                       self.width / 2 + f * b * (c - c0) / fd, self.height / 2 + f * b * (r - r0) / fd)
        pose = self.center_pose.translated((b * (c - c0), -b * (r - r0), 0.0))
        return Camera(pose, k, f"cam_{r:02d}_{c:02d}")

    def cameras(self) -> list[Camera]:
        return [self.camera(r, c) for r in range(self.ny) for c in range(self.nx)]

    def depth_from_disparity(self, disp: np.ndarray) -> np.ndarray:
        """Metric z-depth from disparity in pixels per camera step: 1/Z = d/(f b) + 1/F."""
        inv = np.asarray(disp, np.float64) / (self.focal_px * self.baseline) + 1.0 / self.focus_distance
        with np.errstate(divide="ignore"):
            z = np.where(inv > 0, 1.0 / np.where(inv > 0, inv, 1.0), np.inf)
        return z.astype(np.float32)

    def disparity_from_depth(self, z: np.ndarray) -> np.ndarray:
        return self.focal_px * self.baseline * (1.0 / np.asarray(z, np.float64) - 1.0 / self.focus_distance)


def read_hci_config(folder) -> HCIScene:
    folder = Path(folder)
    cfgp = folder / "parameters.cfg"
    if not cfgp.is_file():
        raise Error(f"{folder}: not an HCI scene folder (no parameters.cfg)")
    cp = configparser.ConfigParser()
    try:
        cp.read_string(cfgp.read_text(encoding="utf-8"))
    except (configparser.Error, UnicodeDecodeError, OSError) as e:
        raise Error(f"{cfgp}: cannot parse ({e})") from None

    def num(section, key, default=None):
        try:
            v = cp.get(section, key)
        except (configparser.NoSectionError, configparser.NoOptionError):
            if default is None:
                raise Error(f"{cfgp}: missing [{section}] {key}") from None
            return default
        try:
            f = float(v)
        except ValueError:
            raise Error(f"{cfgp}: [{section}] {key}: expected a number, got {v!r}") from None
        if not math.isfinite(f):
            raise Error(f"{cfgp}: [{section}] {key}: expected a finite number, got {v!r}")
        return f

    w = int(num("intrinsics", "image_resolution_x_px"))
    h = int(num("intrinsics", "image_resolution_y_px"))
    fl = num("intrinsics", "focal_length_mm")
    sensor = num("intrinsics", "sensor_size_mm")
    nx = int(num("extrinsics", "num_cams_x"))
    ny = int(num("extrinsics", "num_cams_y"))
    b = num("extrinsics", "baseline_mm") / 1000.0
    fd = num("extrinsics", "focus_distance_m")
    for name, v in (("image size", min(w, h)), ("focal_length_mm", fl), ("sensor_size_mm", sensor),
                    ("camera count", min(nx, ny)), ("baseline_mm", b), ("focus_distance_m", fd)):
        if not v > 0:
            raise Error(f"{cfgp}: {name} must be positive, got {v}")
    pos = [num("extrinsics", f"center_cam_{a}_m", 0.0) for a in "xyz"]
    rot = _euler_xyz(*(num("extrinsics", f"center_cam_r{a}_rad", 0.0) for a in "xyz"))
    # the sensor size is the larger image side (Blender's sensor fit "auto")
    f_px = fl / sensor * max(w, h)
    cfg = {s: dict(cp.items(s)) for s in cp.sections()}
    return HCIScene(nx, ny, w, h, f_px, b, fd, Pose(pos, matrix_to_quat(rot)), cfg)


def depth_from_proxy(cameras: list[Camera], proxy: Camera, proxy_depth: np.ndarray, splat: int = 2) -> np.ndarray:
    """Per-camera z-depth maps (C, H, W) by forward-warping a depth proxy into each camera.

    The proxy's pixels are back-projected to points and splatted (a ``splat`` x ``splat``
    footprint, nearest wins) into each camera; holes (parts of a camera's view the proxy does
    not see) are filled from the nearest valid texel along the row, far side first, which is
    what a disoccluded background usually is. Used for occlusion-aware blending.
    """
    k = proxy.intrinsics
    hh, ww = proxy_depth.shape
    jj, ii = np.meshgrid(np.arange(ww) + 0.5, np.arange(hh) + 0.5)
    z = np.asarray(proxy_depth, np.float64)
    ok = np.isfinite(z) & (z > 0) & (z < 1e29)
    x = (jj - k.cx) / k.fx * z
    y = -(ii - k.cy) / k.fy * z
    pc = np.stack([x, y, -z], axis=-1)[ok]
    pw = pc @ proxy.pose.rotation.T + proxy.pose.position
    out = []
    for cam in cameras:
        ck = cam.intrinsics
        uv, zc = cam.project(pw)
        dmap = np.full((ck.height, ck.width), np.inf)
        for dy in range(splat):
            for dx in range(splat):
                u = np.floor(uv[:, 0] - 0.5 + dx).astype(np.int64)
                v = np.floor(uv[:, 1] - 0.5 + dy).astype(np.int64)
                m = (u >= 0) & (v >= 0) & (u < ck.width) & (v < ck.height) & (zc > 0)
                np.minimum.at(dmap, (v[m], u[m]), zc[m])
        out.append(_fill_holes(dmap))
    return np.stack(out).astype(np.float32)


def _fill_holes(d: np.ndarray) -> np.ndarray:
    """Fill inf holes with the larger (farther) of the nearest valid values left and right."""
    d = d.copy()
    h, w = d.shape
    bad = ~np.isfinite(d)
    if not bad.any():
        return d
    idx = np.where(~bad, np.arange(w)[None, :], -1)
    left = np.maximum.accumulate(idx, axis=1)
    idx2 = np.where(~bad, np.arange(w)[None, :], w)
    right = np.minimum.accumulate(idx2[:, ::-1], axis=1)[:, ::-1]
    rows = np.arange(h)[:, None].repeat(w, axis=1)
    lv = np.where(left >= 0, d[rows, np.clip(left, 0, w - 1)], -np.inf)
    rv = np.where(right < w, d[rows, np.clip(right, 0, w - 1)], -np.inf)
    fill = np.maximum(lv, rv)
    d[bad] = fill[bad]
    return d


def _shift(img: np.ndarray, dx: float, dy: float) -> np.ndarray:
    """img sampled at (x + dx, y + dy), bilinear, clamped at the borders."""
    h, w = img.shape[:2]
    x = np.arange(w) + dx
    y = np.arange(h) + dy
    x0 = np.floor(x).astype(int)
    y0 = np.floor(y).astype(int)
    fx = (x - x0)[None, :, None]
    fy = (y - y0)[:, None, None]
    xa, xb = np.clip(x0, 0, w - 1), np.clip(x0 + 1, 0, w - 1)
    ya, yb = np.clip(y0, 0, h - 1), np.clip(y0 + 1, 0, h - 1)
    top = img[ya][:, xa] * (1 - fx) + img[ya][:, xb] * fx
    bot = img[yb][:, xa] * (1 - fx) + img[yb][:, xb] * fx
    return top * (1 - fy) + bot * fy


def sweep_disparity(sc: HCIScene, images, hold, lo: float, hi: float) -> float:
    """The disparity (pixels per step) of the most photo-consistent plane seen from the centre.

    A plane sweep over [lo, hi]: the centre's four grid neighbours (those not held out) are
    warped to the centre for each candidate disparity, and the candidate with the least
    variance across them wins (coarse 0.25 px steps, then 0.05 px), at half resolution. It
    uses the input views only, never a held-out one.
    """
    r0, c0 = sc.centre
    nbs = [(r0, c0 - 1), (r0, c0 + 1), (r0 - 1, c0), (r0 + 1, c0), (r0 - 1, c0 - 1), (r0 + 1, c0 + 1)]
    use = [(r, c) for r, c in nbs if 0 <= r < sc.ny and 0 <= c < sc.nx and r * sc.nx + c not in hold][:4]
    if len(use) < 2:
        return 0.0
    small = {rc: images[rc[0] * sc.nx + rc[1]][::2, ::2].astype(np.float32) for rc in use}
    b = max(2, min(sc.width, sc.height) // 32)

    def cost(d):
        # view (r, c) at centre pixel x is sampled at x - d (c - c0); half resolution halves d
        ws = [_shift(small[(r, c)], -0.5 * d * (c - c0), -0.5 * d * (r - r0))[b:-b, b:-b] for r, c in use]
        return float(np.mean(np.var(np.stack(ws), axis=0)))

    cands = np.arange(lo, hi + 1e-9, 0.25)
    best = float(cands[int(np.argmin([cost(d) for d in cands]))])
    fine = np.arange(best - 0.25, best + 0.25 + 1e-9, 0.05)
    return float(fine[int(np.argmin([cost(d) for d in fine]))])


def import_hci(src, out, holdout=("4,4",), *, camera_depth: bool = True) -> ImportReport:
    """Import an HCI 4D benchmark scene folder.

    Args:
        src: the scene folder (``parameters.cfg``, ``input_CamNNN.png``, optional
            ``gt_disp_lowres.pfm``).
        out: the asset folder to write.
        holdout: cameras to keep as reference views (default the centre, ``"4,4"``).
        camera_depth: also store per-camera depth warped from the proxy (for occlusion-aware
            blending); the proxy itself is always stored.
    """
    src = Path(src)
    sc = read_hci_config(src)
    cams = sc.cameras()
    grid = {(r, c): r * sc.nx + c for r in range(sc.ny) for c in range(sc.nx)}
    hold = parse_holdout(holdout, [c.name for c in cams], grid)
    images = []
    for i, cam in enumerate(cams):
        f = src / f"input_Cam{i:03d}.png"
        img = read_image(f)
        if img.shape[:2] != (sc.height, sc.width):
            raise Error(f"{f}: expected {sc.width}x{sc.height} (parameters.cfg), got {img.shape[1]}x{img.shape[0]}")
        images.append(img)
    report = ImportReport("hci", str(src))
    keep = [i for i in range(len(cams)) if i not in hold]
    surface, _, resid, fit = fit_surface([cams[i] for i in keep], "plane")
    report.surface, report.residual, report.fit = "plane", resid, fit
    report.notes.append(f"shifted-sensor cameras: focal {sc.focal_px:.6g} px, baseline {sc.baseline:g} m, "
                        f"disparity 0 at {sc.focus_distance:g} m")
    proxies, depths, dr = [], None, None
    dfile = next((src / n for n in ("gt_disp_lowres.pfm", "gt_disp_highres.pfm") if (src / n).is_file()), None)
    extra = {"focus_distance": sc.focus_distance, "hci": {"focal_px": sc.focal_px, "baseline_m": sc.baseline,
                                                          "focus_distance_m": sc.focus_distance, "grid": [sc.ny, sc.nx]}}
    if dfile is not None:
        disp = read_pfm(dfile)
        if disp.ndim != 2:
            raise Error(f"{dfile}: expected a single-channel disparity map, got shape {disp.shape}")
        centre = sc.camera(*sc.centre)
        k = centre.intrinsics
        if disp.shape != (sc.height, sc.width):
            # a high-resolution map: its own intrinsics, scaled from the centre camera's
            k = k.scaled(disp.shape[1], disp.shape[0])
            centre = Camera(centre.pose, k, centre.name)
        z = sc.depth_from_disparity(disp)
        proxies.append(("centre_gt", Camera(centre.pose, k, "centre_gt"), z))
        dr = _margin_range(z, 0.03)
        med = float(np.median(disp[np.isfinite(disp)]))
        extra["hci"]["median_disparity"] = med
        extra["hci"]["median_depth"] = float(sc.depth_from_disparity(np.array([med]))[0])
        report.depth = "proxy"
        report.notes.append(f"depth proxy from {dfile.name} at the centre view's pose (median disparity {med:.3g} px, "
                            f"{extra['hci']['median_depth']:.4g} m)")
        if camera_depth:
            depths = depth_from_proxy(cams, proxies[0][1], z)
            report.depth = "proxy+per-camera (warped from the proxy)"
    else:
        report.notes.append("no gt_disp*.pfm: focus-plane playback only")
    # default focus plane: the most photo-consistent plane seen from the centre (inputs only)
    lo = float(sc.cfg.get("meta", {}).get("frustum_disp_min", -3.0))
    hi = float(sc.cfg.get("meta", {}).get("frustum_disp_max", 3.0))
    d_best = sweep_disparity(sc, images, hold, lo, hi)
    extra["focus_distance"] = float(sc.depth_from_disparity(np.array([d_best]))[0])
    extra["hci"]["focus_disparity"] = d_best
    report.notes.append(f"default focus plane {extra['focus_distance']:.4g} m (disparity {d_best:.2f} px, "
                        "most photo-consistent plane of the views around the centre)")
    spec = {"kind": "imported", "format": "hci", "nx": sc.nx, "ny": sc.ny, "spacing": [sc.baseline, sc.baseline],
            "resolution": [sc.width, sc.height]}
    return _write(out, report, cams, surface, images, depths, hold, spec, proxies=proxies, depth_range=dr, extra=extra)


# ---------------------------------------------------------------------------- Stanford
_STANFORD_NAME = re.compile(r"out_(\d+)_(\d+)_(-?[0-9.]+)_(-?[0-9.]+)\.(png|jpe?g)$", re.IGNORECASE)

# Assumptions for the Stanford archive, which records neither focal length nor units:
STANFORD_UNIT_M = 0.001  # gantry coordinates taken as millimetres
STANFORD_FOV_Y_DEG = 40.0  # a plausible field of view for the gantry's camera (override with fov_y_deg)
STANFORD_PLANE_M = 0.5  # distance of the plane the archive's images were rectified to (zero disparity)


def import_stanford(src, out, holdout=(), *, fov_y_deg: float | None = None, unit_m: float = STANFORD_UNIT_M,
                    plane_m: float = STANFORD_PLANE_M) -> ImportReport:
    """Import a Stanford (New) Light Field Archive folder of ``out_RR_CC_Y_X.png|jpg``.

    The archive gives each camera's gantry position (Y, X) in its file name but no focal
    length, units or depth, and its images are rectified so that one plane has zero
    disparity. The importer assumes (and records in the manifest under ``"import"``):

    - gantry units are millimetres (``unit_m``); the camera x axis runs with the column
      index and y against the row index (images ordered left to right, top to bottom as
      seen from the camera), so the gantry's X axis runs right to left;
    - a vertical field of view of ``fov_y_deg`` (default 40 degrees);
    - the rectification plane lies ``plane_m`` in front of the rig: cameras are parallel with
      shifted sensors (as in the HCI benchmark), so disparity 0 lies there.

    Playback is focus-plane only (no depth); the default focus distance is that plane.
    """
    src = Path(src)
    if not src.is_dir():
        raise Error(f"{src}: not a folder")
    entries = []
    for f in sorted(src.iterdir()):
        m = _STANFORD_NAME.fullmatch(f.name)
        if m:
            entries.append((int(m.group(1)), int(m.group(2)), float(m.group(3)), float(m.group(4)), f))
    if not entries:
        raise Error(f"{src}: no Stanford archive images (expected files named out_RR_CC_Y_X.png or .jpg)")
    rows = sorted({e[0] for e in entries})
    cols = sorted({e[1] for e in entries})
    grid_seen = {(e[0], e[1]) for e in entries}
    if len(grid_seen) != len(entries):
        raise Error(f"{src}: two images share a grid position")
    missing = [(r, c) for r in rows for c in cols if (r, c) not in grid_seen]
    if missing:
        raise Error(f"{src}: incomplete grid, no image for row {missing[0][0]}, column {missing[0][1]}")
    entries.sort(key=lambda e: (e[0], e[1]))
    images = []
    for e in entries:
        img = read_image(e[4])
        if images and img.shape != images[0].shape:
            raise Error(f"{e[4]}: size {img.shape[1]}x{img.shape[0]} differs from {entries[0][4].name}'s "
                        f"{images[0].shape[1]}x{images[0].shape[0]}; all images must share one size")
        images.append(img)
    h, w = images[0].shape[:2]
    fov = STANFORD_FOV_Y_DEG if fov_y_deg is None else fov_y_deg
    k0 = Intrinsics.from_fov(w, h, fov)
    ys = np.array([e[2] for e in entries]) * unit_m
    xs = np.array([e[3] for e in entries]) * unit_m
    px = -(xs - xs.mean())
    py = ys - ys.mean()
    cams = []
    for (r, c, *_), x, y in zip(entries, px, py):
        k = Intrinsics(w, h, k0.fx, k0.fy, k0.cx + k0.fx * x / plane_m, k0.cy - k0.fy * y / plane_m)
        cams.append(Camera(Pose((x, y, 0.0)), k, f"cam_{r:02d}_{c:02d}"))
    grid = {(e[0], e[1]): i for i, e in enumerate(entries)}
    hold = parse_holdout(holdout, [c.name for c in cams], grid)
    keep = [i for i in range(len(cams)) if i not in hold]
    surface, name, resid, fit = fit_surface([cams[i] for i in keep], "plane")
    report = ImportReport("stanford", str(src), surface=name, residual=resid, fit=fit)
    report.notes += [
        f"gantry units taken as {unit_m:g} m; camera x runs with the column index (gantry X reversed)",
        f"assumed vertical field of view {fov:g} degrees (focal {k0.fy:.4g} px); the archive records none",
        f"images rectified to a plane taken {plane_m:g} m in front of the rig (shifted sensors); "
        "no depth: focus-plane playback only",
    ]
    spec = {"kind": "imported", "format": "stanford", "nx": len(cols), "ny": len(rows),
            "spacing": [float(typical_spacing(np.stack([px, py, 0 * px], 1)))] * 2, "resolution": [w, h]}
    extra = {"focus_distance": float(plane_m)}
    return _write(out, report, cams, surface, images, None, hold, spec, extra=extra)


# -------------------------------------------------------------------------- transforms
_IMAGE_EXTS = (".png", ".jpg", ".jpeg", ".exr", ".PNG", ".JPG", ".JPEG")


def _resolve_image(root: Path, rel, where: str) -> Path:
    if not isinstance(rel, str) or not rel:
        raise Error(f"{where}: expected a file path, got {rel!r}")
    p = (root / rel) if not Path(rel).is_absolute() else Path(rel)
    if p.is_file():
        return p
    for ext in _IMAGE_EXTS:
        q = p.with_name(p.name + ext)
        if q.is_file():
            return q
    raise Error(f"{where}: image {rel!r} not found (looked in {root}, with and without an extension)")


def _read_depth_file(path: Path, scale: float) -> np.ndarray:
    """Metric z-depth (H, W) from a float EXR (channel Z or the only one) or a 16-bit PNG * scale."""
    if path.suffix.lower() == ".exr":
        d = read_exr(path, None)
        if d.ndim == 3:
            d = d[..., 0]
        return d.astype(np.float32)
    if path.suffix.lower() == ".npy":
        try:
            return np.load(path).astype(np.float32)
        except (OSError, ValueError) as e:
            raise Error(f"{path}: cannot read ({e})") from None
    import imageio.v3 as iio

    try:
        a = iio.imread(path)
    except Exception as e:
        raise Error(f"{path}: cannot decode depth image ({type(e).__name__}: {e})") from None
    if a.ndim == 3:
        a = a[..., 0]
    if a.dtype != np.uint16:
        raise Error(f"{path}: expected a 16-bit PNG depth map, got {a.dtype}")
    d = a.astype(np.float32) * scale
    d[a == 0] = np.inf  # 0 is 'no depth'
    return d


def _num_field(d: dict, key: str, where: str, required=True, default=None):
    if key not in d:
        if required:
            raise Error(f"{where}: missing field {key!r}")
        return default
    v = d[key]
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise Error(f"{where}.{key}: expected a finite number, got {v!r}")
    return float(v)


def import_transforms(src, out, holdout=(), *, surface: str = "auto") -> ImportReport:
    """Import a NeRF-style ``transforms.json`` (nerfstudio / instant-ngp conventions).

    Per frame: ``transform_matrix`` (4x4 camera-to-world, OpenGL camera axes), ``file_path``
    (relative to the JSON, with or without extension), optional ``depth_file_path`` (float
    EXR z-depth in metres, channel Z or the only one, or a 16-bit PNG times
    ``depth_unit_scale_factor``, default 0.001). Intrinsics ``fl_x``, ``fl_y``, ``cx``, ``cy``,
    ``w``, ``h`` at the top level or per frame (``camera_angle_x`` is accepted for ``fl_x``).
    Every camera must share one resolution. Lens distortion is ignored (noted in the report).
    """
    src = Path(src)
    jpath = src / "transforms.json" if src.is_dir() else src
    if not jpath.is_file():
        raise Error(f"{jpath}: not found")
    try:
        data = json.loads(jpath.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError) as e:
        raise Error(f"{jpath}: cannot read ({e})") from None
    except json.JSONDecodeError as e:
        raise Error(f"{jpath}: invalid JSON ({e.msg} at line {e.lineno} column {e.colno})") from None
    where = jpath.name
    if not isinstance(data, dict) or not isinstance(data.get("frames"), list) or not data["frames"]:
        raise Error(f"{where}: expected an object with a non-empty 'frames' list")
    root = jpath.parent
    scale = _num_field(data, "depth_unit_scale_factor", where, required=False, default=1e-3)
    cams, images, depths, notes = [], [], [], []
    size0 = None
    any_depth = None
    for i, fr in enumerate(data["frames"]):
        fw = f"{where}.frames[{i}]"
        if not isinstance(fr, dict):
            raise Error(f"{fw}: expected an object")
        if "transform_matrix" not in fr:
            raise Error(f"{fw}: missing field 'transform_matrix'")
        try:
            pose = Pose.from_matrix(fr["transform_matrix"])
        except Error as e:
            raise Error(f"{fw}.transform_matrix: {e}") from None
        ipath = _resolve_image(root, fr.get("file_path"), f"{fw}.file_path")
        img = read_exr(ipath, "RGB") if ipath.suffix.lower() == ".exr" else read_image(ipath)
        h, w = img.shape[:2]

        def get(key, default=None, required=False):
            if key in fr:
                return _num_field(fr, key, fw)
            return _num_field(data, key, where, required=required, default=default)

        fw_, fh_ = get("w", w), get("h", h)
        if (int(fw_), int(fh_)) != (w, h):
            raise Error(f"{fw}: image {ipath.name} is {w}x{h} but the json says {int(fw_)}x{int(fh_)}")
        if size0 is None:
            size0 = (w, h, ipath.name)
        elif (w, h) != size0[:2]:
            raise Error(f"{fw}: image {ipath.name} is {w}x{h}, but {size0[2]} is {size0[0]}x{size0[1]}; "
                        "all cameras must share one resolution")
        flx = get("fl_x")
        if flx is None:
            ang = get("camera_angle_x")
            if ang is None:
                raise Error(f"{fw}: missing focal length (fl_x or camera_angle_x, per frame or at the top level)")
            flx = 0.5 * w / math.tan(0.5 * ang)
        fly = get("fl_y", flx)
        if fly is None and get("camera_angle_y") is not None:
            fly = 0.5 * h / math.tan(0.5 * get("camera_angle_y"))
        cx, cy = get("cx", w / 2), get("cy", h / 2)
        if any(abs(get(kk, 0.0) or 0.0) > 0 for kk in ("k1", "k2", "k3", "p1", "p2")) and not notes:
            notes.append("lens distortion coefficients ignored (images are used as pinhole images)")
        try:
            k = Intrinsics(w, h, flx, fly, cx, cy)
        except Error as e:
            raise Error(f"{fw}: {e}") from None
        name = Path(str(fr.get("file_path"))).stem or f"frame_{i:04d}"
        cams.append(Camera(pose, k, name))
        images.append(img)
        dp = fr.get("depth_file_path")
        if any_depth is None:
            any_depth = dp is not None
        elif any_depth != (dp is not None):
            raise Error(f"{fw}: depth_file_path must be given for every frame or for none")
        if dp is not None:
            dpath = _resolve_image(root, dp, f"{fw}.depth_file_path")
            d = _read_depth_file(dpath, scale)
            if d.shape != (h, w):
                raise Error(f"{fw}.depth_file_path: {dpath.name} is {d.shape[1]}x{d.shape[0]}, expected {w}x{h}")
            depths.append(d)
    names = [c.name for c in cams]
    if len(set(names)) != len(names):
        names = [f"{n}_{i}" for i, n in enumerate(names)]
        cams = [Camera(c.pose, c.intrinsics, n) for c, n in zip(cams, names)]
    hold = parse_holdout(holdout, names)
    keep = [i for i in range(len(cams)) if i not in hold]
    surf, sname, resid, fit = fit_surface([cams[i] for i in keep], surface)
    report = ImportReport("transforms", str(jpath), surface=sname, residual=resid, fit=fit, notes=notes)
    report.depth = "per-camera" if any_depth else "none"
    dstack = np.stack(depths) if any_depth else None
    dr = _margin_range(dstack[keep], 0.02) if dstack is not None else None
    spec = {"kind": "imported", "format": "transforms", "surface": sname}
    return _write(out, report, cams, surf, images, dstack, hold, spec, depth_range=dr)


def import_light_field(fmt: str, src, out, holdout=(), **kw) -> ImportReport:
    """Dispatch to the importer of ``fmt`` (one of FORMATS)."""
    if fmt == "transforms":
        return import_transforms(src, out, holdout, surface=kw.get("surface") or "auto")
    if kw.get("surface") not in (None, "auto", "plane"):
        raise Error(f"--surface {kw['surface']}: the {fmt} format is always planar")
    if fmt == "hci":
        return import_hci(src, out, ("4,4",) if holdout is None else holdout)
    if fmt == "stanford":
        return import_stanford(src, out, holdout or (), fov_y_deg=kw.get("fov_y_deg"))
    raise Error(f"import format: expected one of {', '.join(FORMATS)}, got {fmt!r}")
