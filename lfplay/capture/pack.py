"""Pack a folder of captured views into an asset: ``lfplay pack DIR --out ASSET``.

Two kinds of folder:

- a Blender capture (``rigs/blender_capture.py`` wrote ``DIR/capture.json``): cameras come
  from the plan the script rendered with (Blender ``matrix_world`` converted once, by
  ``lfplay.geometry.axes``; intrinsics in pixels), colour from the 8-bit sRGB PNGs (or the
  linear EXR ``Combined`` layer, sRGB-encoded here), z-depth from the EXR ``Depth.Z`` layer
  (Cycles' 1e10 for sky becomes inf, "nothing there"), and the reference views become the
  asset's references, so ``lfplay eval ASSET`` scores playback against Cycles' own renders;
- a plain folder of images named by camera (``cam_RR_CC.png`` for planar rigs,
  ``cam_NNNN.png`` for spheres), rendered anywhere (the seed's light-field image
  compilation, Cordingley 2017, section 7.2), plus ``rig=`` (the rig JSON they were rendered with). One frame
  per folder: the images directly in ``DIR``, or one sub-folder per frame (sorted by
  name). Optional depth beside each image: ``NAME_depth.exr``, ``NAME.depth.exr`` or
  ``NAME.exr`` with a Z / Depth channel. Images of another size than the rig's, with the
  same aspect, get the rig's intrinsics scaled to them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

import lfplay.validate as V
from lfplay import limits
from lfplay.asset.depth import SKY_DEPTH, DepthStats, clean_depth, depth_mode
from lfplay.asset.images import exr_size, read_image
from lfplay.asset.writer import AssetWriter
from lfplay.errors import Error
from lfplay.geometry.axes import AXES, pose_from_blender
from lfplay.geometry.camera import Camera, Intrinsics
from lfplay.depth.estimate import auto_bracket, estimate_depth
from lfplay.geometry.rig import PlaneSurface, Rig, SphereSurface, load_rig, rig_pose

CAPTURE_FILE = "capture.json"
CAPTURE_FORMAT = "lfplay.blender-capture"
SKY_THRESHOLD = SKY_DEPTH  # Cycles writes 1e10 for rays that hit nothing (lfplay.asset.depth's rule)
IMAGE_EXTS = (".png", ".jpg", ".jpeg", ".exr")


@dataclass
class CaptureFolder:
    """What a capture folder holds, validated, before any image is decoded.

    Attributes:
        path: the folder.
        cameras: capture cameras in atlas order.
        surface: the parameterisation surface.
        rig_spec: rig JSON in lfplay world axes (``lfplay.geometry.rig.load_rig`` builds the same cameras).
        frames: per frame, per camera, (colour file, depth file or None).
        references: (name, camera, colour file, depth file or None).
        fps: frame rate.
        color_linear: colour files are linear EXR (sRGB-encoded on packing).
        scene: the manifest's ``scene`` entry; extra: further manifest entries.
    """

    path: Path
    cameras: list[Camera]
    surface: object
    rig_spec: dict
    frames: list[list[tuple[Path, Path | None]]]
    references: list[tuple[str, Camera, Path, Path | None]] = field(default_factory=list)
    fps: float = 24.0
    color_linear: bool = False
    scene: dict = field(default_factory=dict)
    extra: dict = field(default_factory=dict)


# ------------------------------------------------------------------------------ image reading
def srgb_encode(linear: np.ndarray) -> np.ndarray:
    """Linear RGB -> sRGB-encoded values in [0, 1] (the piecewise sRGB curve, Blender's "Standard")."""
    x = np.clip(np.nan_to_num(np.asarray(linear, np.float32), nan=0.0, posinf=1.0, neginf=0.0), 0.0, 1.0)
    return np.where(x <= 0.0031308, 12.92 * x, 1.055 * np.power(x, 1 / 2.4) - 0.055).astype(np.float32)


def _exr_channels(path: Path) -> dict:
    import OpenEXR

    if not path.is_file():
        raise Error(f"{path}: file not found")
    with open(path, "rb") as fh:
        limits.check_pixels(*exr_size(fh, str(path)), str(path))  # from the header, before decoding
    try:
        with OpenEXR.File(str(path)) as f:
            out = {}
            for part in f.parts:
                for k, v in part.channels.items():
                    out[k] = np.array(v.pixels, dtype=np.float32)
            return out
    except (OSError, ValueError, RuntimeError, EOFError) as e:  # OpenEXR's errors for corrupt files
        raise Error(f"{path}: cannot read EXR ({type(e).__name__}: {e})") from None


def read_depth(path: Path) -> np.ndarray:
    """(H, W) float32 z-depth from an EXR (a ``Z``, ``*.Depth.Z``, ``depth`` or single channel);
    sky (>= 1e9, Cycles' 1e10), 0, negative and NaN become inf (nothing there: ``lfplay.asset.depth``)."""
    return clean_depth(read_exr_depth(path))


def read_exr_depth(path: Path) -> np.ndarray:
    """(H, W) float32 z-depth channel of an EXR, as stored (before the "no surface" rule)."""
    ch = _exr_channels(path)
    names = [k for k in ch if k == "Z" or k.endswith(".Z") or k.lower() in ("depth", "y", "r")]
    if not names and len(ch) == 1 and next(iter(ch.values())).ndim == 2:
        names = list(ch)
    if not names:
        raise Error(f"{path}: no depth channel (expected Z or *.Depth.Z; channels: {', '.join(ch)})")
    d = ch[names[0]]
    if d.ndim != 2:
        raise Error(f"{path}: depth channel {names[0]!r} has shape {d.shape}, expected (H, W)")
    return np.asarray(d, np.float32)


def read_color(path: Path, linear: bool | None = None) -> np.ndarray:
    """(H, W, 3) float32 sRGB-encoded in [0, 1] from a PNG/JPEG, or from a linear EXR (encoded here)."""
    if path.suffix.lower() != ".exr":
        return read_image(path)
    ch = _exr_channels(path)
    rgb = None
    for k, v in ch.items():  # Blender's multilayer "ViewLayer.Combined" (RGBA), or an "RGB"/"RGBA" group
        if v.ndim == 3 and v.shape[2] in (3, 4) and (k.endswith("Combined") or k in ("RGB", "RGBA", "")):
            rgb = v[..., :3]
            break
    if rgb is None and all(c in ch for c in "RGB"):
        rgb = np.stack([ch[c] for c in "RGB"], axis=-1)
    if rgb is None:
        raise Error(f"{path}: no colour channels (expected RGB or *.Combined; channels: {', '.join(ch)})")
    return srgb_encode(rgb)


# ------------------------------------------------------------------------------ capture folders
def _file(root: Path, rel, where: str) -> Path:
    if not isinstance(rel, str) or not rel or Path(rel).is_absolute() or ".." in Path(rel).parts:
        raise Error(f"{where}: expected a relative path inside {root}, got {rel!r}")
    return root / rel


def _camera(d: dict, where: str) -> Camera:
    pose = pose_from_blender(V.typed(d, "matrix_world", list, where), f"{where}.matrix_world")
    k = V.typed(d, "intrinsics", dict, where)
    try:
        intr = Intrinsics(k.get("width"), k.get("height"), k.get("fx"), k.get("fy"), k.get("cx"), k.get("cy"))
    except (Error, TypeError) as e:
        raise Error(f"{where}.intrinsics: {e}") from None
    return Camera(pose, intr, str(d.get("name", "")))


def surface_from_spec(spec: dict):
    """The parameterisation surface of a rig JSON in world axes (no camera builder needed)."""
    kind = spec.get("kind")
    if kind == "planar":
        p = rig_pose(spec, "capture.json rig")
        r = p.rotation
        return PlaneSurface(p.position.copy(), r[:, 2].copy(), r[:, 0].copy(), r[:, 1].copy())
    if kind == "sphere":
        c = np.asarray(spec.get("center", (0.0, 0.0, 0.0)), np.float64)
        r, facing = spec.get("radius"), spec.get("facing")
        if c.shape != (3,) or not isinstance(r, (int, float)) or not r > 0 or facing not in ("in", "out"):
            raise Error("capture.json rig: a sphere needs center [x, y, z], radius > 0 and facing 'in' or 'out'")
        return SphereSurface(c, float(r), facing)
    raise Error(f"capture.json rig.kind: expected 'planar' or 'sphere', got {kind!r}")


def read_capture(folder) -> CaptureFolder:
    """Validate a Blender capture folder (plan and files) without decoding images."""
    root = Path(folder)
    cj = root / CAPTURE_FILE
    plan = V.read_json(cj)  # size and nesting checked first (lfplay.limits)
    where = CAPTURE_FILE
    if not isinstance(plan, dict) or plan.get("format") != CAPTURE_FORMAT:
        raise Error(f"{cj}: format is not {CAPTURE_FORMAT!r}")
    if plan.get("version") != 1:
        raise Error(f"{where}.version: expected 1, got {plan.get('version')!r}")
    axes = V.typed(plan, "axes", dict, where)
    if axes.get("poses") != "blender_matrix_world" or axes.get("lfplay_from_blender") != AXES["lfplay_from_blender"]:
        raise Error(f"{where}.axes: expected Blender matrix_world poses with lfplay_from_blender "
                    f"{AXES['lfplay_from_blender']}, got {axes!r}")
    frames = V.typed(plan, "frames", list, where)
    if not frames:
        raise Error(f"{where}.frames: expected at least one frame")
    cams_json = V.typed(plan, "cameras", list, where)
    if not cams_json:
        raise Error(f"{where}.cameras: expected at least one camera")
    cameras, per_cam = [], []
    for i, c in enumerate(cams_json):
        w = f"{where}.cameras[{i}]"
        cameras.append(_camera(c, w))
        fl = V.typed(c, "frames", list, w)
        if len(fl) != len(frames):
            raise Error(f"{w}.frames: expected {len(frames)} entries (one per frame), got {len(fl)}")
        per_cam.append([(_file(root, V.typed(e, "color", str, f"{w}.frames[{j}]"), f"{w}.frames[{j}].color"),
                         _file(root, V.typed(e, "depth", str, f"{w}.frames[{j}]"), f"{w}.frames[{j}].depth"))
                        for j, e in enumerate(fl)])
    k0 = cameras[0].intrinsics
    for i, cam in enumerate(cameras):
        if (cam.intrinsics.width, cam.intrinsics.height) != (k0.width, k0.height):
            raise Error(f"{where}.cameras[{i}]: size {cam.intrinsics.width}x{cam.intrinsics.height} differs from the first camera's")
    refs = []
    for i, r in enumerate(plan.get("references") or []):
        w = f"{where}.references[{i}]"
        refs.append((str(V.typed(r, "name", str, w)), _camera(r, w), _file(root, V.typed(r, "color", str, w), f"{w}.color"),
                     _file(root, V.typed(r, "depth", str, w), f"{w}.depth")))
    wanted = [p for pc in per_cam for pair in pc for p in pair] + [p for r in refs for p in r[2:]]
    missing = sorted({str(p.relative_to(root)) for p in wanted if not (p.is_file() and p.stat().st_size > 0)})
    if missing:
        raise Error(f"{root}: capture incomplete, {len(missing)} of {len(set(wanted))} files missing "
                    f"({', '.join(missing[:3])}{', ...' if len(missing) > 3 else ''}); rerun the Blender command to resume")
    spec = V.typed(plan, "rig", dict, where)
    surface = surface_from_spec(spec)
    fps = plan.get("fps", 24.0)
    if isinstance(fps, bool) or not isinstance(fps, (int, float)) or not math.isfinite(fps) or fps <= 0:
        raise Error(f"{where}.fps: expected a positive frame rate, got {fps!r}")
    color = plan.get("color") if isinstance(plan.get("color"), dict) else {}
    blend = str(plan.get("blend_file") or "")
    scene = {"name": Path(blend).stem or str(plan.get("scene", "blender")), "source": "blender", "renderer": "cycles",
             "blender": plan.get("blender"), "spp": plan.get("samples"), "file": blend}
    extra = {
        "axes": {**AXES, "poses": "converted from Blender matrix_world by lfplay.geometry.axes"},
        "capture": {"tool": "rigs/blender_capture.py", "blender_frames": frames, "anchor": plan.get("anchor"),
                    "samples": plan.get("samples"), "seed": plan.get("seed"), "rig_relative": plan.get("rig_relative")},
    }
    frame_files = [[per_cam[c][f] for c in range(len(cameras))] for f in range(len(frames))]
    return CaptureFolder(root, cameras, surface, spec, frame_files, refs, float(fps),
                         color.get("format") == "exr", scene, extra)


# ------------------------------------------------------------------------------ plain folders
def _find(folder: Path, name: str, exts) -> Path | None:
    for ext in exts:
        p = folder / f"{name}{ext}"
        if p.is_file():
            return p
    return None


def _frame_of(folder: Path, rig: Rig) -> list[tuple[Path, Path | None]] | None:
    """(colour, depth) per camera of one frame folder; None when no camera image is there."""
    found, missing = [], []
    for cam in rig.cameras:
        c = _find(folder, cam.name, IMAGE_EXTS)
        if c is None:
            missing.append(cam.name)
            found.append(None)
            continue
        d = _find(folder, cam.name, ("_depth.exr", ".depth.exr"))
        if d is None and c.suffix.lower() != ".exr" and (folder / f"{cam.name}.exr").is_file():
            d = folder / f"{cam.name}.exr"
        found.append((c, d))
    if len(missing) == len(rig.cameras):
        return None
    if missing:
        raise Error(f"{folder}: no image for {len(missing)} of {len(rig.cameras)} cameras "
                    f"({', '.join(missing[:4])}{', ...' if len(missing) > 4 else ''}); expected NAME.png (or .jpg/.exr)")
    return found


def read_plain(folder, rig) -> CaptureFolder:
    """A folder of images named by camera plus the rig they were rendered with."""
    root = Path(folder)
    r = load_rig(rig)
    frames = []
    one = _frame_of(root, r)
    if one is not None:
        frames.append(one)
    else:
        for sub in sorted(p for p in root.iterdir() if p.is_dir()):
            f = _frame_of(sub, r)
            if f is not None:
                frames.append(f)
    if not frames:
        names = ", ".join(c.name for c in r.cameras[:3])
        raise Error(f"{root}: no camera images found (expected {names}, ... with .png/.jpg/.exr, "
                    f"in the folder or in one sub-folder per frame)")
    has_depth = {d is not None for fr in frames for _, d in fr}
    if len(has_depth) > 1:
        raise Error(f"{root}: some cameras have depth files and some do not; give depth for every image or none")
    # image size: the rig's, or the same aspect (intrinsics scaled)
    first = frames[0][0][0]
    img = read_color(first)
    h, w = img.shape[:2]
    k = r.cameras[0].intrinsics
    cams = list(r.cameras)
    if (w, h) != (k.width, k.height):
        if abs(w / h - k.width / k.height) > 0.01 * k.width / k.height:
            raise Error(f"{first}: size {w}x{h} does not match the rig's {k.width}x{k.height} (nor its aspect)")
        cams = [Camera(c.pose, c.intrinsics.scaled(w, h), c.name) for c in r.cameras]
    scene = {"name": root.name, "source": "images", "folder": str(root)}
    return CaptureFolder(root, cams, r.surface, r.spec, frames, [], 24.0, False, scene, {})


# ------------------------------------------------------------------------------ packing
def pack_folder(images_dir, rig=None, out=None, *, codec: str | None = None, crf: int | None = None,
                pix_fmt: str | None = None, color_encoding: str | None = None, depth_encoding: str = "exr",
                fps: float | None = None, progress: bool = False, depth: str = "auto", level=None,
                group_side: int | None = None) -> Path:
    """Turn a capture folder (or a plain image folder plus ``rig``) into an asset at ``out``.

    Args:
        images_dir: a Blender capture folder (with capture.json) or a folder of images named by camera.
        rig: for plain folders, the rig JSON dict / file / preset name the images were rendered with.
        out: the asset folder to write (atomically replaced).
        codec: None for PNG/EXR atlases, or a video codec ("h264", "h265", "av1", "ffv1") for
            the colour stream (with ``crf`` and ``pix_fmt``), written by ``lfplay.asset.video``.
        color_encoding: "png" (default) or "exr" atlases when ``codec`` is None.
        depth_encoding: "exr" (float, exact) or "ffv1" (16-bit inverse-depth video).
        fps: frame rate override (default: the capture's, 24 for plain folders).
        level: with ``codec``, the decoder level every stream must fit: a name in
            ``lfplay.asset.groups.LEVELS`` (default h264-5.1; "none": one stream whatever the
            size) or a number of pixels per stream. A rig whose whole atlas does not fit is
            written as camera groups, each its own colour (and FFV1 depth) video.
        group_side: with ``codec``, camera groups of this many cameras a side (a planar
            grid's square blocks; a capture that is not a grid: at most side * side cameras),
            whether or not the whole atlas fits the level.
        progress: a bar over the views on a terminal (tqdm), and with ``depth="estimate"`` a
            line per stage of the estimate on stderr (plain lines off a terminal: a log shows them).
        depth: "auto" (the folder's depth files where it has them), "none" (colour only) or
            "estimate" (per-camera depth estimated from the colour, ``lfplay.depth.estimate``).
            Depth files go through the one "no surface" rule (``lfplay.asset.depth``): sky
            (>= 1e9), 0, negative, NaN and Inf are nothing there, counted in the manifest's
            ``depth_stats``; depth with no surface in any file is refused.

    Returns:
        The asset path.
    """
    mode = depth_mode(depth)
    if out is None:
        raise Error("pack: an output folder (--out) is required")
    src = Path(images_dir)
    if not src.is_dir():
        raise Error(f"{src}: not a folder")
    if (src / CAPTURE_FILE).is_file():
        if rig is not None:
            raise Error(f"{src}: holds {CAPTURE_FILE}, which fixes the cameras; --rig is for plain image folders")
        cap = read_capture(src)
    else:
        if rig is None:
            raise Error(f"{src}: no {CAPTURE_FILE} here; for a plain image folder give the rig it was rendered with (--rig)")
        cap = read_plain(src, rig)
    out = Path(out)
    if out.resolve() == src.resolve() or src.resolve() in out.resolve().parents:
        raise Error(f"--out {out}: must not be inside the capture folder {src}")
    if codec is not None:
        enc = "video"
    else:
        enc = color_encoding or "png"
        if enc not in ("png", "exr"):
            raise Error(f"color encoding: expected 'png' or 'exr', got {enc!r}")
    if fps is not None and not (isinstance(fps, (int, float)) and math.isfinite(fps) and fps > 0):
        raise Error(f"fps: expected a positive frame rate, got {fps!r}")
    k = cap.cameras[0].intrinsics
    n = len(cap.cameras)
    bar = _progress(len(cap.frames) * n + len(cap.references), progress)
    if codec is None and (level is not None or group_side is not None):
        raise Error("pack: --level and --group-side split video streams; give --codec too")
    if group_side is not None and (isinstance(group_side, bool) or not isinstance(group_side, int) or group_side < 1):
        raise Error(f"group side: expected a positive number of cameras, got {group_side!r}")
    kw = {"codec": codec, "crf": crf, "pix_fmt": pix_fmt, "level": level, "group_side": group_side} \
        if codec is not None else {}
    try:
        with AssetWriter(out, cap.cameras, cap.surface, rig_spec=cap.rig_spec, fps=fps or cap.fps, color_encoding=enc,
                         scene=cap.scene, depth_encoding=depth_encoding, **kw) as w:
            has_depth = cap.frames[0][0][1] is not None and mode == "auto"
            stats, depth_files, bracket = DepthStats(), [], None
            for frame in cap.frames:
                colour = np.empty((n, k.height, k.width, 3), np.float32)
                depth = np.empty((n, k.height, k.width), np.float32) if has_depth else None
                for i, (cp, dp) in enumerate(frame):
                    colour[i] = _sized(read_color(cp), k, cp)
                    if has_depth:
                        raw = _sized(read_exr_depth(dp), k, dp)
                        stats.add(raw)
                        depth_files.append(dp)
                        depth[i] = clean_depth(raw)
                    bar.update(1)
                if mode == "estimate":
                    if bracket is None:
                        bracket = auto_bracket(cap.cameras, list(colour))
                    est = estimate_depth(cap.cameras, list(colour), *bracket, progress=progress)
                    depth = np.stack([est[i] for i in range(n)])
                w.add_frame(colour, depth)
            if has_depth:  # depth with no surface anywhere is refused, naming a file
                w.extra["depth_stats"] = stats.require_surface(depth_files, str(src)).to_json()
            if mode == "estimate":
                w.extra["depth_estimate"] = {"near": bracket[0], "far": bracket[1], "from": "colour (plane sweep)"}
            for name, cam, cp, dp in cap.references:
                ki = cam.intrinsics
                w.add_reference(name, cam, _sized(read_color(cp), ki, cp),
                                _sized(read_depth(dp), ki, dp) if dp and mode != "none" else None)
                bar.update(1)
            w.extra.update(cap.extra)
            if (src / CAPTURE_FILE).is_file():  # light probes rendered by blender_capture.py --probes
                from .probes import pack_blender_probes

                pack_blender_probes(w, src, CAPTURE_FILE)
            w.extra["packed_from"] = str(src)
            w.extra["rig_check"] = rig_check(cap)
    finally:
        bar.close()
    return out


def _sized(img: np.ndarray, k: Intrinsics, path: Path) -> np.ndarray:
    if img.shape[:2] != (k.height, k.width):
        raise Error(f"{path}: size {img.shape[1]}x{img.shape[0]}, expected {k.width}x{k.height}")
    return img


def rig_check(cap: CaptureFolder) -> dict:
    """How far the capture's cameras are from lfplay's own builder of the same rig JSON."""
    try:
        r = load_rig(cap.rig_spec)
    except Error as e:
        return {"builder": "unavailable", "reason": str(e)}
    if [c.name for c in r.cameras] != [c.name for c in cap.cameras]:
        return {"builder": "lfplay", "match": False, "reason": "camera names differ"}
    dp = max(float(np.linalg.norm(a.pose.position - b.pose.position)) for a, b in zip(r.cameras, cap.cameras))
    dr = max(float(np.abs(a.pose.rotation - b.pose.rotation).max()) for a, b in zip(r.cameras, cap.cameras))
    dk = max(float(np.abs(a.intrinsics.vector() - b.intrinsics.vector()).max()) for a, b in zip(r.cameras, cap.cameras))
    return {"builder": "lfplay", "match": bool(dp < 1e-4 * max(1.0, r.spacing) and dr < 1e-4 and dk < 1e-3),
            "max_position_error": dp, "max_rotation_error": dr, "max_intrinsics_error_px": dk}


class _NoBar:
    def update(self, n=1):
        pass

    def close(self):
        pass


def _progress(total: int, enabled: bool):
    """tqdm's bar on a terminal only (off one, its redraws would fill a log)."""
    import sys

    if not enabled or not sys.stderr.isatty():
        return _NoBar()
    try:
        from tqdm import tqdm
    except ImportError:
        return _NoBar()
    return tqdm(total=total, desc="pack", unit="view", leave=False, dynamic_ncols=True)
