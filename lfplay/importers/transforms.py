"""NeRF-style ``transforms.json`` (nerfstudio / instant-ngp conventions), with optional depth."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

import lfplay.validate as V
from lfplay import limits
from lfplay.asset.depth import depth_mode
from lfplay.asset.images import image_size, read_exr, read_image
from lfplay.errors import Error
from lfplay.geometry.camera import Camera, Intrinsics
from lfplay.geometry.pose import Pose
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
)
from lfplay.importers.lens import lens_from_json, undistort_image

_IMAGE_EXTS = (".png", ".jpg", ".jpeg", ".exr", ".PNG", ".JPG", ".JPEG")


class MissingImage(Error):
    """A frame's image file is not there (``skip_missing`` leaves such frames out)."""


def _resolve_image(root: Path, rel, where: str) -> Path:
    if not isinstance(rel, str) or not rel:
        raise Error(f"{where}: expected a file path, got {rel!r}")
    if "\0" in rel:
        raise Error(f"{where}: path {rel!r} holds a NUL byte")
    p = (root / rel) if not Path(rel).is_absolute() else Path(rel)
    try:
        if p.is_file():
            return p
    except OSError as e:  # a symbolic link loop, a name too long
        raise Error(f"{where}: cannot open {rel!r} ({e.strerror})") from None
    if p.is_file():
        return p
    for ext in _IMAGE_EXTS:
        q = p.with_name(p.name + ext)
        if q.is_file():
            return q
    raise MissingImage(f"{where}: image {rel!r} not found (looked in {root}, with and without an extension; "
                       "--skip-missing leaves such frames out)")


def _read_depth_file(path: Path, scale: float) -> np.ndarray:
    """Metric z-depth (H, W) from a float EXR (channel Z or the only one) or a 16-bit PNG * scale."""
    if path.suffix.lower() == ".exr":
        d = read_exr(path, None)
        if d.ndim == 3:
            d = d[..., 0]
        return d.astype(np.float32)
    if path.suffix.lower() == ".npy":
        try:
            a = np.load(path, mmap_mode="r", allow_pickle=False)  # the header's shape, checked before reading
            if a.ndim not in (2, 3):
                raise Error(f"{path}: expected an (H, W) depth array, got shape {a.shape}")
            limits.check_pixels(a.shape[1], a.shape[0], str(path))
            return np.asarray(a, dtype=np.float32)
        except Error:
            raise
        except (OSError, ValueError) as e:
            raise Error(f"{path}: cannot read ({e})") from None
    import imageio.v3 as iio

    with open(path, "rb") as f:
        limits.check_pixels(*image_size(f, str(path)), str(path))  # from the header, before decoding
    try:
        a = iio.imread(path)
    except (OSError, ValueError, SyntaxError, EOFError) as e:
        raise Error(f"{path}: cannot decode depth image ({type(e).__name__}: {e})") from None
    if a.ndim == 3:
        a = a[..., 0]
    if a.dtype != np.uint16:
        raise Error(f"{path}: expected a 16-bit PNG depth map, got {a.dtype}")
    d = a.astype(np.float32) * scale
    return d


def _angle(v: float, key: str, where: str) -> float:
    """A field of view in radians: 0 < angle < pi."""
    if not 0 < v < math.pi:
        raise Error(f"{where}.{key}: expected a field of view in radians between 0 and pi, got {v!r}")
    return v


def import_transforms(src, out, holdout=(), *, surface: str = "auto", skip_missing: bool = False, depth: str = "auto",
                      progress: bool = False) -> ImportReport:
    """Import a NeRF-style ``transforms.json`` (nerfstudio / instant-ngp conventions).

    Per frame: ``transform_matrix`` (4x4 camera-to-world, OpenGL camera axes), ``file_path``
    (relative to the JSON, with or without extension), optional ``depth_file_path`` (float
    EXR z-depth in metres, channel Z or the only one, or a 16-bit PNG times
    ``depth_unit_scale_factor``, default 0.001). Intrinsics ``fl_x``, ``fl_y``, ``cx``, ``cy``,
    ``w``, ``h`` at the top level or per frame (``camera_angle_x`` is accepted for ``fl_x``).
    Every camera must share one resolution. Lens models (``camera_model`` OPENCV with ``k1 k2
    p1 p2 [k3]``, OPENCV_FISHEYE with ``k1..k4``, top level or per frame) are undistorted at
    import (``lfplay.importers.lens``), depth maps too.

    ``depth``: "auto" (the frames' depth files where given, else ``common.auto_depth``'s
    estimate where it is quick and the views overlap), "none" (colour only) or "estimate" (per-camera depth from the views, ``lfplay.depth.estimate``).
    Depth goes through the one "no surface" rule (``lfplay.asset.depth``): Cycles' 1e10 sky,
    0, negative, NaN and Inf are nothing there, counted in the report; depth with no
    surface anywhere is refused.
    ``skip_missing``: leave out frames whose image file is missing (the report says how many)
    instead of refusing the import.
    """
    mode = depth_mode(depth)
    src = Path(src)
    jpath = src / "transforms.json" if src.is_dir() else src
    if not jpath.is_file():
        raise Error(f"{jpath}: not found")
    data = V.read_json(jpath)  # size and nesting checked (lfplay.limits)
    where = jpath.name
    if not isinstance(data, dict) or not isinstance(data.get("frames"), list) or not data["frames"]:
        raise Error(f"{where}: expected an object with a non-empty 'frames' list")
    limits.check("cameras", len(data["frames"]), f"{where}.frames: frame count")
    root = jpath.parent
    scale = V.number_field(data, "depth_unit_scale_factor", where, default=1e-3)
    cams, images, depths, dfiles, notes = [], [], [], [], []
    undistorted = 0
    size0 = None
    any_depth = None
    skipped = []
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
        try:
            ipath = _resolve_image(root, fr.get("file_path"), f"{fw}.file_path")
        except MissingImage:
            if not skip_missing:
                raise
            skipped.append(str(fr.get("file_path")))
            continue
        img = read_exr(ipath, "RGB") if ipath.suffix.lower() == ".exr" else read_image(ipath)
        h, w = img.shape[:2]

        def get(key, default=None, required=False):
            if key in fr:
                return V.number_field(fr, key, fw)
            return V.number_field(data, key, where) if required else V.number_field(data, key, where, default=default)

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
            flx = 0.5 * w / math.tan(0.5 * _angle(ang, "camera_angle_x", fw))
        fly = get("fl_y", flx)
        if fly is None and get("camera_angle_y") is not None:
            fly = 0.5 * h / math.tan(0.5 * _angle(get("camera_angle_y"), "camera_angle_y", fw))
        cx, cy = get("cx", w / 2), get("cy", h / 2)
        try:
            k = Intrinsics(w, h, flx, fly, cx, cy)
        except Error as e:
            raise Error(f"{fw}: {e}") from None
        lens = lens_from_json(fr, data, fw)
        if lens is not None:
            img = undistort_image(img, k, lens)
            undistorted += 1
        name = Path(str(fr.get("file_path"))).stem or f"frame_{i:04d}"
        cams.append(Camera(pose, k, name))
        images.append(img)
        dp = fr.get("depth_file_path")
        if any_depth is None:
            any_depth = dp is not None
        elif any_depth != (dp is not None):
            raise Error(f"{fw}: depth_file_path must be given for every frame or for none")
        if dp is not None and mode == "auto":
            dpath = _resolve_image(root, dp, f"{fw}.depth_file_path")
            d = _read_depth_file(dpath, scale)
            if d.shape != (h, w):
                raise Error(f"{fw}.depth_file_path: {dpath.name} is {d.shape[1]}x{d.shape[0]}, expected {w}x{h}")
            depths.append(undistort_image(d, k, lens, nearest=True))
            dfiles.append(dpath)
    if not cams:
        raise Error(f"{where}: none of the {len(data['frames'])} frames' images were found")
    if skipped:
        notes.append(f"skipped {len(skipped)} of {len(data['frames'])} frames whose image is missing "
                     f"({', '.join(skipped[:3])}{', ...' if len(skipped) > 3 else ''})")
    names = [c.name for c in cams]
    if len(set(names)) != len(names):
        names = [f"{n}_{i}" for i, n in enumerate(names)]
        cams = [Camera(c.pose, c.intrinsics, n) for c, n in zip(cams, names)]
    hold = parse_holdout(holdout, names)
    keep = [i for i in range(len(cams)) if i not in hold]
    report = ImportReport("transforms", str(jpath), notes=notes)
    if undistorted:
        notes.append(f"lens model undistorted in {undistorted} of {len(cams)} images (same pinhole intrinsics)")
    dlist = None
    if mode == "auto" and any_depth:
        dlist = read_depth_maps(depths, dfiles, report, where)
        report.depth = "per-camera"
    elif mode == "estimate":
        dlist = estimate_for_import(cams, images, hold, report, progress=progress)
    elif mode == "auto":
        dlist = auto_depth(cams, images, hold, report, progress=progress)
    elif any_depth is not None and mode == "none" and any(fr.get("depth_file_path") for fr in data["frames"]):
        notes.append("--depth none: the frames' depth files are not used")
    z = focus_depth(cams, images, dlist, hold, report)
    surf, sname, resid, fit = fit_surface([cams[i] for i in keep], surface, depth=z)
    report.surface, report.residual, report.fit, report.surface_reason = sname, resid, fit, fit.get("reason", "")
    focus = focus_on_surface(report, cams, surf)
    spec = {"kind": "imported", "format": "transforms", "surface": sname}
    return _write(out, report, cams, surf, images, dlist, hold, spec, focus=focus)


