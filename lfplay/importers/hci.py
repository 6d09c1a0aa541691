"""HCI 4D Light Field Benchmark scenes (9x9 shifted-sensor cameras, ``parameters.cfg``,
optional ground-truth disparity as PFM)."""

from __future__ import annotations

import configparser
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

import lfplay.validate as V
from lfplay import limits
from lfplay.asset.images import read_images
from lfplay.errors import Error
from lfplay.geometry.camera import Camera, Intrinsics
from lfplay.geometry.pose import Pose, matrix_to_quat
from lfplay.asset.depth import depth_mode, surface_range
from lfplay.importers.common import (
    ImportReport,
    _write,
    auto_depth,
    estimate_for_import,
    fit_surface,
    focus_depth,
    focus_on_surface,
    parse_holdout,
    read_depth_maps,
    read_pfm,
)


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
            z = np.where(inv > 0, 1.0 / np.where(inv > 0, inv, 1.0), np.inf)  # at or beyond infinity: sky
        z = np.where(np.isnan(inv), np.nan, z)  # no disparity: invalid (lfplay.asset.depth counts both)
        return z.astype(np.float32)

    def disparity_from_depth(self, z: np.ndarray) -> np.ndarray:
        return self.focal_px * self.baseline * (1.0 / np.asarray(z, np.float64) - 1.0 / self.focus_distance)


def read_hci_config(folder) -> HCIScene:
    folder = Path(folder)
    cfgp = folder / "parameters.cfg"
    if not cfgp.is_file():
        hint = ("; its views without calibration (EPINET's format): lfplay import grid"
                if folder.is_dir() and any(folder.glob("input_Cam*.png")) else "")
        raise Error(f"{folder}: not an HCI scene folder (no parameters.cfg){hint}")
    cp = configparser.ConfigParser()
    try:
        cp.read_string(V.read_text(cfgp, kind="config"))  # size checked first (lfplay.limits)
    except configparser.Error as e:
        raise Error(f"{cfgp}: cannot parse ({str(e).splitlines()[0]})") from None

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
        return V.number(f, f"{cfgp}: [{section}] {key}")

    def count(section, key):
        v = num(section, key)
        if v != int(v) or v < 1:
            raise Error(f"{cfgp}: [{section}] {key}: expected a positive integer, got {cp.get(section, key)!r}")
        return int(v)

    w = count("intrinsics", "image_resolution_x_px")
    h = count("intrinsics", "image_resolution_y_px")
    limits.check_pixels(w, h, f"{cfgp}: image_resolution")
    fl = num("intrinsics", "focal_length_mm")
    sensor = num("intrinsics", "sensor_size_mm")
    nx = count("extrinsics", "num_cams_x")
    ny = count("extrinsics", "num_cams_y")
    limits.check("cameras", nx * ny, f"{cfgp}: num_cams_x x num_cams_y = {nx} x {ny} cameras")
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
    # the plane sweep's disparity range: numbers, lo < hi, within half the image (else the sweep
    # would run for minutes over shifts that leave no overlap)
    lo = num("meta", "frustum_disp_min", -3.0) if cp.has_section("meta") else -3.0
    hi = num("meta", "frustum_disp_max", 3.0) if cp.has_section("meta") else 3.0
    lim = max(w, h) / 2
    if not (-lim <= lo < hi <= lim):
        raise Error(f"{cfgp}: [meta] frustum_disp_min/max: expected min < max within +-{lim:g} px (half the "
                    f"image), got {lo:g} and {hi:g}")
    cfg.setdefault("meta", {}).update({"frustum_disp_min": lo, "frustum_disp_max": hi})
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


def hci_bracket(sc: HCIScene, margin_px: float = 0.3) -> tuple[float, float]:
    """(near, far) z-depth of the scene's stated disparity range (``[meta] frustum_disp_min/max``,
    default -3..3 px) widened by ``margin_px``."""
    meta = sc.cfg.get("meta", {})
    try:
        lo = float(meta.get("frustum_disp_min", meta.get("disp_min", -3.0)))
        hi = float(meta.get("frustum_disp_max", meta.get("disp_max", 3.0)))
    except ValueError:
        lo, hi = -3.0, 3.0
    z = sc.depth_from_disparity(np.array([hi + margin_px, lo - margin_px]))
    near, far = float(z[0]), float(z[1])
    if not (0 < near < far and math.isfinite(far)):
        far = 1e3 * near if 0 < near and math.isfinite(near) else sc.focus_distance * 10
        near = min(near, 0.5 * far) if near > 0 else 0.1 * sc.focus_distance
    return near, far


def import_hci(src, out, holdout=("4,4",), *, camera_depth: bool = True, depth: str = "auto",
               progress: bool = False) -> ImportReport:
    """Import an HCI 4D benchmark scene folder.

    Args:
        src: the scene folder (``parameters.cfg``, ``input_CamNNN.png``, optional
            ``gt_disp_lowres.pfm``).
        out: the asset folder to write.
        holdout: cameras to keep as reference views (default the centre, ``"4,4"``).
        camera_depth: also store per-camera depth warped from the proxy (for occlusion-aware
            blending); the proxy itself is always stored.
        depth: "auto" (the ground-truth disparity as a depth proxy where the folder has one,
            else ``common.auto_depth``'s estimate where it is quick), "none" (colour only) or "estimate" (per-camera depth estimated from the views over
            the scene's disparity range; the ground truth is ignored).

    The default focus distance is photo-consistent: the median of the per-pixel most
    photo-consistent depths seen from the central kept camera (inputs only).
    """
    mode = depth_mode(depth)
    src = Path(src)
    sc = read_hci_config(src)
    cams = sc.cameras()
    grid = {(r, c): r * sc.nx + c for r in range(sc.ny) for c in range(sc.nx)}
    hold = parse_holdout(holdout, [c.name for c in cams], grid)
    missing = [f"input_Cam{i:03d}.png" for i in range(len(cams)) if not (src / f"input_Cam{i:03d}.png").is_file()]
    if missing:
        raise Error(f"{src}: the HCI importer needs all {len(cams)} views input_Cam000.png .. "
                    f"input_Cam{len(cams) - 1:03d}.png ({sc.ny}x{sc.nx} in parameters.cfg); {len(missing)} missing: "
                    f"{', '.join(missing[:4])}{', ...' if len(missing) > 4 else ''}")
    files = [src / f"input_Cam{i:03d}.png" for i in range(len(cams))]
    images = read_images(files, expect=(sc.width, sc.height))
    for f, img in zip(files, images):
        if img.shape[:2] != (sc.height, sc.width):
            raise Error(f"{f}: expected {sc.width}x{sc.height} (parameters.cfg), got {img.shape[1]}x{img.shape[0]}")
    report = ImportReport("hci", str(src))
    keep = [i for i in range(len(cams)) if i not in hold]
    surface, _, resid, fit = fit_surface([cams[i] for i in keep], "plane")
    report.surface, report.residual, report.fit = "plane", resid, fit
    report.surface_reason = "plane: the HCI benchmark's cameras are a planar grid"
    report.notes.append(f"shifted-sensor cameras: focal {sc.focal_px:.6g} px, baseline {sc.baseline:g} m, "
                        f"disparity 0 at {sc.focus_distance:g} m")
    proxies, depths, dr = [], None, None
    dfile = next((src / n for n in ("gt_disp_lowres.pfm", "gt_disp_highres.pfm") if (src / n).is_file()), None)
    extra = {"focus_distance": sc.focus_distance, "hci": {"focal_px": sc.focal_px, "baseline_m": sc.baseline,
                                                          "focus_distance_m": sc.focus_distance, "grid": [sc.ny, sc.nx]}}
    bracket = hci_bracket(sc)
    extra["focus_range"] = [float(v) for v in bracket]  # the scene's disparity range: the focus search's
    if dfile is not None and mode == "auto":
        disp = read_pfm(dfile)
        if disp.ndim != 2:
            raise Error(f"{dfile}: expected a single-channel disparity map, got shape {disp.shape}")
        centre = sc.camera(*sc.centre)
        k = centre.intrinsics
        if disp.shape != (sc.height, sc.width):
            # a high-resolution map: its own intrinsics, scaled from the centre camera's
            k = k.scaled(disp.shape[1], disp.shape[0])
            centre = Camera(centre.pose, k, centre.name)
        (z,) = read_depth_maps([sc.depth_from_disparity(disp)], [dfile], report, str(dfile))
        proxies.append(("centre_gt", Camera(centre.pose, k, "centre_gt"), z))
        dr = surface_range(z, 0.03)
        med = float(np.median(disp[np.isfinite(disp)]))
        extra["hci"]["median_disparity"] = med
        extra["hci"]["median_depth"] = float(sc.depth_from_disparity(np.array([med]))[0])
        report.depth = "proxy"
        report.notes.append(f"depth proxy from {dfile.name} at the centre view's pose (median disparity {med:.3g} px, "
                            f"{extra['hci']['median_depth']:.4g} m)")
        if camera_depth:
            depths = depth_from_proxy(cams, proxies[0][1], z)
            report.depth = "proxy+per-camera (warped from the proxy)"
    elif mode == "estimate":
        depths = estimate_for_import(cams, images, hold, report, bracket=bracket, progress=progress)
        if dfile is not None:
            report.notes.append(f"{dfile.name} ignored (--depth estimate)")
    elif dfile is not None:
        report.notes.append(f"--depth none: {dfile.name} not used; focus-plane playback only")
    elif mode == "auto":
        depths = auto_depth(cams, images, hold, report, bracket=bracket, progress=progress)
    else:
        report.notes.append("--depth none: focus-plane playback only")
    # default focus plane: photo-consistent, from the inputs only (never a held-out view)
    focus_depth(cams, images, None, hold, report, bracket)
    focus = focus_on_surface(report, cams, surface)
    extra["hci"]["focus_disparity"] = float(sc.disparity_from_depth(np.array([report.focus["z_depth"]]))[0])
    spec = {"kind": "imported", "format": "hci", "nx": sc.nx, "ny": sc.ny, "spacing": [sc.baseline, sc.baseline],
            "resolution": [sc.width, sc.height]}
    return _write(out, report, cams, surface, images, depths, hold, spec, proxies=proxies, depth_range=dr, extra=extra,
                  focus=focus)
