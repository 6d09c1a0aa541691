"""Asset format v1: a folder with ``lightfield.json`` plus per-frame colour and depth atlases.

Layout::

    ASSET/lightfield.json
    ASSET/frames/color_000000.png      one atlas per frame, tiles row-major (8-bit sRGB PNG,
    ASSET/frames/depth_000000.exr      or float EXR); depth float32 EXR, channel "Z"
    ASSET/frames/color.mkv             or, video-packed (lfplay.video): every colour atlas in one
    ASSET/frames/depth.mkv             video (H.264/H.265/AV1/FFV1), depth as 16-bit FFV1
    ASSET/references/NAME.png          reference views (held-out or directly rendered)
    ASSET/proxies/NAME.exr             depth proxies: depth maps with no colour of their own

The manifest (``version`` 1) holds the rig, every camera (``world_from_camera`` pose and
pinhole intrinsics in pixels), the parameterisation surface, colour space, depth kind and
units, frame count and rate, and the tile layout; optionally ``probes``, light probes per
frame (documented in :mod:`lfplay.probes`). Writing is atomic: an asset is written to
a temporary folder beside the target and renamed into place, so an interrupted capture or
pack leaves the previous asset, if any, intact.
"""

from __future__ import annotations

import json
import math
import os
import shutil
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .camera import Camera, Intrinsics
from .errors import Error
from .imageio_utils import pack_atlas, read_exr, read_image, unpack_atlas, write_exr, write_png
from .pose import Pose
from .rig import PlaneSurface, SphereSurface

MANIFEST = "lightfield.json"
FORMAT = "lfplay.lightfield"
VERSION = 1
COLOR_ENCODINGS = ("png", "exr", "video")
DEPTH_ENCODINGS = ("exr", "ffv1-gray16")


# ------------------------------------------------------------------------------ helpers
def _field(d: dict, key: str, types, where: str):
    if not isinstance(d, dict):
        raise Error(f"{where}: expected a JSON object, got {type(d).__name__}")
    if key not in d:
        raise Error(f"{where}: missing field {key!r}")
    v = d[key]
    if types is float:
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise Error(f"{where}.{key}: expected a finite number, got {v!r}")
        return float(v)
    if types is int:
        if isinstance(v, bool) or not isinstance(v, int):
            raise Error(f"{where}.{key}: expected an integer, got {v!r}")
        return v
    if not isinstance(v, types):
        tn = types.__name__ if isinstance(types, type) else "/".join(t.__name__ for t in types)
        raise Error(f"{where}.{key}: expected {tn}, got {type(v).__name__}")
    return v


def _vector(d: dict, key: str, n: int, where: str) -> np.ndarray:
    v = _field(d, key, list, where)
    if len(v) != n or not all(isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x) for x in v):
        raise Error(f"{where}.{key}: expected {n} finite numbers, got {v!r}")
    return np.asarray(v, dtype=np.float64)


def _positive_int(d: dict, key: str, where: str) -> int:
    v = _field(d, key, int, where)
    if v <= 0:
        raise Error(f"{where}.{key}: expected a positive integer, got {v}")
    return v


def _safe_path(root: Path, rel, where: str) -> Path:
    """A file inside the asset folder; rejects absolute paths and paths that escape it."""
    if not isinstance(rel, str) or not rel:
        raise Error(f"{where}: expected a relative file path, got {rel!r}")
    p = Path(rel)
    if p.is_absolute() or ".." in p.parts:
        raise Error(f"{where}: path {rel!r} escapes the asset folder")
    full = (root / p).resolve()
    if root.resolve() not in full.parents:
        raise Error(f"{where}: path {rel!r} escapes the asset folder")
    return full


def camera_from_json(d: dict, where: str) -> Camera:
    pos = _vector(d, "position", 3, where)
    q = _vector(d, "orientation", 4, where)
    if not np.linalg.norm(q) > 1e-9:
        raise Error(f"{where}.orientation: quaternion has zero length")
    try:
        k = Intrinsics(
            _positive_int(d, "width", where), _positive_int(d, "height", where),
            _field(d, "fx", float, where), _field(d, "fy", float, where),
            _field(d, "cx", float, where), _field(d, "cy", float, where),
        )
    except Error as e:
        raise Error(f"{where}: {e}") from None
    name = d.get("name", "")
    return Camera(Pose(pos, q), k, name if isinstance(name, str) else "")


def surface_from_json(d: dict, where="parameterisation"):
    kind = _field(d, "kind", str, where)
    if kind == "plane":
        n = _vector(d, "normal", 3, where)
        u = _vector(d, "u_axis", 3, where)
        v = _vector(d, "v_axis", 3, where)
        for name, a in (("normal", n), ("u_axis", u), ("v_axis", v)):
            if not np.linalg.norm(a) > 1e-9:
                raise Error(f"{where}.{name}: zero-length vector")
        return PlaneSurface(_vector(d, "origin", 3, where), n / np.linalg.norm(n), u / np.linalg.norm(u), v / np.linalg.norm(v))
    if kind == "sphere":
        r = _field(d, "radius", float, where)
        if r <= 0:
            raise Error(f"{where}.radius: expected a positive radius, got {r}")
        facing = _field(d, "facing", str, where)
        if facing not in ("in", "out"):
            raise Error(f"{where}.facing: expected 'in' or 'out', got {facing!r}")
        return SphereSurface(_vector(d, "center", 3, where), r, facing)
    raise Error(f"{where}.kind: expected 'plane' or 'sphere', got {kind!r}")


@dataclass
class Reference:
    """A reference view: a camera and its image (a held-out capture or a direct render)."""

    name: str
    camera: Camera
    color_path: Path
    depth_path: Path | None = None

    def load(self) -> np.ndarray:
        """(H, W, 3) float32 in [0, 1]."""
        img = read_image(self.color_path)
        k = self.camera.intrinsics
        if img.shape[:2] != (k.height, k.width):
            raise Error(f"{self.color_path}: expected {k.width}x{k.height}, got {img.shape[1]}x{img.shape[0]}")
        return img


@dataclass
class Asset:
    """A validated asset on disk. Decoding happens in ``load_frame`` only.

    Attributes:
        path: the asset folder.
        manifest: the parsed ``lightfield.json``.
        cameras: capture cameras in atlas order.
        surface: PlaneSurface or SphereSurface.
        tile: (width, height) of every tile.
        columns: tiles per atlas row.
        frames: frame count; fps: frame rate.
        color_files / depth_files: per-frame atlas files (depth_files None: no depth).
        depth_range: (near, far) of finite depth, or None.
        proxies: depth-proxy cameras; proxy_files: their depth files.
        references: reference views.
    """

    path: Path
    manifest: dict
    cameras: list[Camera]
    surface: object
    tile: tuple[int, int]
    columns: int
    frames: int
    fps: float
    color_encoding: str
    color_space: str
    color_files: list[Path]
    depth_files: list[Path] | None
    depth_range: tuple[float, float] | None
    proxies: list[Camera] = field(default_factory=list)
    proxy_files: list[Path] = field(default_factory=list)
    references: list[Reference] = field(default_factory=list)
    rig_spec: dict = field(default_factory=dict)
    scene: dict = field(default_factory=dict)
    color_video: dict | None = None  # the colour stream's manifest entry when color.encoding is "video"
    depth_video: dict | None = None  # the depth stream's entry when depth.encoding is "ffv1-gray16"
    _readers: dict = field(default_factory=dict, repr=False, compare=False)

    @property
    def is_video(self) -> bool:
        """True when a stream of this asset is a video file (decoding needs PyAV)."""
        return self.color_video is not None or self.depth_video is not None

    def video_reader(self, kind: str):
        """The asset's own random-access decoder of its "color" or "depth" video (lazily opened)."""
        from .video import VideoReader

        if kind not in self._readers:
            info = self.color_video if kind == "color" else self.depth_video
            files = self.color_files if kind == "color" else self.depth_files
            self._readers[kind] = VideoReader(files[0], info, kind)
        return self._readers[kind]

    def color_from_atlas(self, atlas: np.ndarray) -> np.ndarray:
        """(H', W', 3) uint8 decoded video atlas -> (C, H, W, 3) float32 tiles."""
        w, h = self.tile
        tiles = unpack_atlas(atlas, len(self.cameras), self.columns, h, w, str(self.color_files[0]))
        # one pass, and the same values as read_image gives a PNG atlas (bit-identical for FFV1)
        return np.divide(tiles, np.float32(255.0), dtype=np.float32)

    def depth_from_codes(self, codes: np.ndarray) -> np.ndarray:
        """(H', W') uint16 decoded depth codes -> (C, H, W) float32 z-depth tiles (inf: no surface)."""
        from .video import dequantise_depth

        q = self.depth_video["quantisation"]
        w, h = self.tile
        tiles = unpack_atlas(codes, len(self.cameras), self.columns, h, w, str(self.depth_files[0]))
        return dequantise_depth(tiles, q["near"], q["far"], q["bits"])

    @property
    def rig_kind(self) -> str:
        return "planar" if self.surface.kind == "plane" else f"sphere-{self.surface.facing}"

    @property
    def has_depth(self) -> bool:
        return self.depth_files is not None or bool(self.proxies)

    @property
    def focus_modes(self) -> list[str]:
        return ["plane", "depth"] if self.has_depth else ["plane"]

    # ------------------------------------------------------------------------ decode
    def load_color(self, frame: int) -> np.ndarray:
        """(C, H, W, 3) float32 tiles of ``frame``."""
        if self.color_video is not None:
            return self.color_from_atlas(self.video_reader("color").read(frame))
        f = self.color_files[frame]
        img = read_exr(f, "RGB") if self.color_encoding == "exr" else read_image(f)
        if img.ndim != 3 or img.shape[2] != 3:
            raise Error(f"{f}: expected 3 colour channels, got shape {img.shape}")
        w, h = self.tile
        tiles = unpack_atlas(img, len(self.cameras), self.columns, h, w, str(f))
        return np.clip(np.nan_to_num(tiles, nan=0.0, posinf=1.0, neginf=0.0), 0.0, None).astype(np.float32)

    def load_depth(self, frame: int) -> np.ndarray | None:
        """(C, H, W) float32 z-depth tiles of ``frame`` (None for assets without depth)."""
        if self.depth_files is None:
            return None
        if self.depth_video is not None:
            return self.depth_from_codes(self.video_reader("depth").read(frame))
        f = self.depth_files[frame]
        d = read_exr(f, "Z")
        if d.ndim != 2:
            raise Error(f"{f}: expected one depth channel, got shape {d.shape}")
        w, h = self.tile
        return unpack_atlas(d, len(self.cameras), self.columns, h, w, str(f))

    def load_proxy_depth(self) -> np.ndarray | None:
        if not self.proxies:
            return None
        maps = []
        k0 = self.proxies[0].intrinsics
        for cam, f in zip(self.proxies, self.proxy_files):
            d = read_exr(f, "Z")
            k = cam.intrinsics
            if d.shape != (k.height, k.width) or d.shape != (k0.height, k0.width):
                raise Error(f"{f}: expected a {k.width}x{k.height} depth map, got shape {d.shape}")
            maps.append(d)
        return np.stack(maps)


def read_asset(path) -> Asset:
    """Open and validate an asset folder (manifest fields and files), without decoding images."""
    root = Path(path)
    mpath = root / MANIFEST
    if root.is_file() and root.name == MANIFEST:
        root, mpath = root.parent, root
    if not root.exists():
        raise Error(f"{root}: asset folder not found")
    if not mpath.is_file():
        raise Error(f"{mpath}: not found (an asset is a folder with {MANIFEST})")
    try:
        text = mpath.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as e:
        raise Error(f"{mpath}: cannot read ({e})") from None
    if not text.strip():
        raise Error(f"{mpath}: file is empty")
    try:
        m = json.loads(text)
    except json.JSONDecodeError as e:
        raise Error(f"{mpath}: invalid JSON ({e.msg} at line {e.lineno} column {e.colno})") from None
    except RecursionError:
        raise Error(f"{mpath}: invalid JSON (nested too deeply)") from None
    where = MANIFEST
    if not isinstance(m, dict):
        raise Error(f"{mpath}: expected a JSON object at the top level")
    fmt = m.get("format")
    if fmt != FORMAT:
        raise Error(f"{where}.format: expected {FORMAT!r}, got {fmt!r}")
    version = _field(m, "version", int, where)
    if version != VERSION:
        raise Error(f"{where}.version: unknown version {version} (this lfplay reads version {VERSION})")
    try:
        return _parse(root, m, where)
    except RecursionError:
        raise Error(f"{where}: structure nested too deeply") from None


def _parse(root: Path, m: dict, where: str) -> Asset:
    tile = _field(m, "tile", dict, where)
    tw, th = _positive_int(tile, "width", f"{where}.tile"), _positive_int(tile, "height", f"{where}.tile")
    cams_json = _field(m, "cameras", list, where)
    if not cams_json:
        raise Error(f"{where}.cameras: expected at least one camera")
    cameras = []
    for i, c in enumerate(cams_json):
        cam = camera_from_json(c, f"{where}.cameras[{i}]")
        if (cam.intrinsics.width, cam.intrinsics.height) != (tw, th):
            raise Error(f"{where}.cameras[{i}]: size {cam.intrinsics.width}x{cam.intrinsics.height} does not match tile {tw}x{th}")
        cameras.append(cam)
    surface = surface_from_json(_field(m, "parameterisation", dict, where), f"{where}.parameterisation")
    atlas = _field(m, "atlas", dict, where)
    columns = _positive_int(atlas, "columns", f"{where}.atlas")
    rows = _positive_int(atlas, "rows", f"{where}.atlas")
    if columns * rows < len(cameras):
        raise Error(f"{where}.atlas: {columns}x{rows} tiles cannot hold {len(cameras)} cameras")
    if columns * rows >= len(cameras) + columns:
        raise Error(f"{where}.atlas: {columns}x{rows} tiles do not match {len(cameras)} cameras (too many rows)")
    fr = _field(m, "frames", dict, where)
    count = _positive_int(fr, "count", f"{where}.frames")
    fps = _field(fr, "fps", float, f"{where}.frames")
    if fps <= 0:
        raise Error(f"{where}.frames.fps: expected a positive frame rate, got {fps}")
    color = _field(m, "color", dict, where)
    enc = _field(color, "encoding", str, f"{where}.color")
    space = _field(color, "space", str, f"{where}.color")
    if space not in ("srgb", "linear"):
        raise Error(f"{where}.color.space: expected 'srgb' or 'linear', got {space!r}")
    if enc not in COLOR_ENCODINGS:
        raise Error(f"{where}.color.encoding: expected one of {COLOR_ENCODINGS}, got {enc!r}")
    color_video = depth_video = None
    if enc == "video":
        color_video = _video_stream(root, color, count, fps, _atlas_size(tw, th, columns, rows), "color", f"{where}.color")
        color_files = [color_video.pop("_path")]
    else:
        color_files = _frame_files(root, color, count, f"{where}.color")
    depth_files = None
    depth_range = None
    depth = m.get("depth")
    if depth is not None:
        if not isinstance(depth, dict):
            raise Error(f"{where}.depth: expected an object or null")
        kind = _field(depth, "kind", str, f"{where}.depth")
        if kind != "z":
            raise Error(f"{where}.depth.kind: expected 'z' (distance along the camera axis), got {kind!r}")
        denc = _field(depth, "encoding", str, f"{where}.depth")
        if denc not in DEPTH_ENCODINGS:
            raise Error(f"{where}.depth.encoding: expected one of {DEPTH_ENCODINGS}, got {denc!r}")
        if denc == "ffv1-gray16":
            depth_video = _video_stream(root, depth, count, fps, _atlas_size(tw, th, columns, rows), "depth", f"{where}.depth")
            depth_files = [depth_video.pop("_path")]
        else:
            depth_files = _frame_files(root, depth, count, f"{where}.depth")
    if "depth_range" in m and m["depth_range"] is not None:
        dr = _vector(m, "depth_range", 2, where)
        if not (0 < dr[0] < dr[1]):
            raise Error(f"{where}.depth_range: expected 0 < near < far, got {dr.tolist()}")
        depth_range = (float(dr[0]), float(dr[1]))
    proxies, proxy_files = [], []
    for i, p in enumerate(m.get("depth_proxies") or []):
        w = f"{where}.depth_proxies[{i}]"
        proxies.append(camera_from_json(p, w))
        proxy_files.append(_existing(root, _field(p, "file", str, w), f"{w}.file"))
    if (depth_files is not None or proxies) and depth_range is None:
        raise Error(f"{where}.depth_range: required when the asset has depth")
    refs = []
    for i, r in enumerate(m.get("references") or []):
        w = f"{where}.references[{i}]"
        cam = camera_from_json(r, w)
        cp = _existing(root, _field(r, "color", str, w), f"{w}.color")
        dp = _existing(root, r["depth"], f"{w}.depth") if r.get("depth") else None
        refs.append(Reference(str(r.get("name") or f"ref{i}"), cam, cp, dp))
    rig_spec = m.get("rig") if isinstance(m.get("rig"), dict) else {}
    scene = m.get("scene") if isinstance(m.get("scene"), dict) else {}
    return Asset(root, m, cameras, surface, (tw, th), columns, count, fps, enc, space, color_files, depth_files,
                 depth_range, proxies, proxy_files, refs, rig_spec, scene, color_video, depth_video)


def _atlas_size(tw: int, th: int, columns: int, rows: int) -> tuple[int, int]:
    return tw * columns, th * rows


def _video_stream(root: Path, d: dict, count: int, fps: float, atlas: tuple[int, int], kind: str, where: str) -> dict:
    """Validate a video stream entry (colour or depth); returns a copy with "_path" added."""
    from .video import CODECS, CONTAINER

    info = dict(d)
    path = _existing(root, _field(d, "file", str, where), f"{where}.file")
    codec = _field(d, "codec", str, where)
    if codec not in CODECS:
        raise Error(f"{where}.codec: expected one of {tuple(CODECS)}, got {codec!r}")
    pix = _field(d, "pix_fmt", str, where)
    allowed = ("gray16le",) if kind == "depth" else tuple(f for f in CODECS[codec][1] if f != "gray16le")
    if pix not in allowed:
        raise Error(f"{where}.pix_fmt: expected one of {allowed} for {kind} {codec}, got {pix!r}")
    if kind == "depth" and codec != "ffv1":
        raise Error(f"{where}.codec: depth must be lossless 'ffv1', got {codec!r}")
    cont = d.get("container", CONTAINER)
    if cont != CONTAINER:
        raise Error(f"{where}.container: expected {CONTAINER!r}, got {cont!r}")
    n = _positive_int(d, "frame_count", where)
    if n != count:
        raise Error(f"{where}.frame_count: {n} does not match frames.count {count}")
    vfps = _field(d, "fps", float, where)
    if not abs(vfps - fps) <= 1e-6 * fps:
        raise Error(f"{where}.fps: {vfps} does not match frames.fps {fps}")
    tb = _field(d, "time_base", list, where)
    if len(tb) != 2 or not all(isinstance(x, int) and not isinstance(x, bool) and x > 0 for x in tb):
        raise Error(f"{where}.time_base: expected [numerator, denominator] of positive integers, got {tb!r}")
    w, h = _positive_int(d, "width", where), _positive_int(d, "height", where)
    if w < atlas[0] or h < atlas[1]:
        raise Error(f"{where}: video size {w}x{h} is smaller than the {atlas[0]}x{atlas[1]} atlas")
    if "crf" in d:
        crf = _field(d, "crf", int, where)
        if not 0 <= crf <= 63:
            raise Error(f"{where}.crf: expected 0 to 63, got {crf}")
    if "gop" in d:
        _positive_int(d, "gop", where)
    crc = d.get("crc32")
    if crc is not None and (not isinstance(crc, list) or len(crc) != n
                            or not all(isinstance(x, int) and not isinstance(x, bool) and 0 <= x < 2**32 for x in crc)):
        raise Error(f"{where}.crc32: expected {n} CRC-32 values (one per frame), got {str(crc)[:60]}")
    if kind == "depth":
        q = _field(d, "quantisation", dict, where)
        qk = _field(q, "kind", str, f"{where}.quantisation")
        if qk != "inverse":
            raise Error(f"{where}.quantisation.kind: expected 'inverse', got {qk!r}")
        near = _field(q, "near", float, f"{where}.quantisation")
        far = _field(q, "far", float, f"{where}.quantisation")
        if not 0 < near < far:
            raise Error(f"{where}.quantisation: expected 0 < near < far, got near={near}, far={far}")
        bits = _field(q, "bits", int, f"{where}.quantisation")
        if bits != 16:
            raise Error(f"{where}.quantisation.bits: expected 16, got {bits}")
        info["quantisation"] = {**q, "near": near, "far": far, "bits": bits}
    info["frame_count"], info["width"], info["height"] = n, w, h
    info["_path"] = path
    return info


def _existing(root: Path, rel, where: str) -> Path:
    p = _safe_path(root, rel, where)
    if not p.is_file():
        raise Error(f"{where}: file {rel!r} not found in {root}")
    if p.stat().st_size == 0:
        raise Error(f"{where}: file {rel!r} is empty")
    return p


def _frame_files(root: Path, stream: dict, count: int, where: str) -> list[Path]:
    files = _field(stream, "files", list, where)
    if len(files) != count:
        raise Error(f"{where}.files: expected {count} files (one per frame), got {len(files)}")
    return [_existing(root, f, f"{where}.files[{i}]") for i, f in enumerate(files)]


# ------------------------------------------------------------------------------ writing
class AssetWriter:
    """Write an asset atomically.

    Usage::

        with AssetWriter(out, cameras, surface, rig_spec=spec, fps=24) as w:
            w.add_frame(colour, depth)          # (C, H, W, 3) in [0, 1], (C, H, W) z-depth or None
            w.add_reference("between", camera, rgb)

    Nothing appears at ``out`` until the ``with`` block ends without an error; then the
    finished folder replaces any previous asset there in one rename.
    """

    def __init__(self, out, cameras: list[Camera], surface, *, rig_spec: dict | None = None, fps: float = 24.0,
                 color_encoding: str = "png", color_space: str = "srgb", scene: dict | None = None,
                 codec: str = "h264", crf: int | None = None, pix_fmt: str | None = None, gop: int = 12,
                 preset: str | None = None, depth_encoding: str = "exr", depth_range=None):
        """Video options (``color_encoding="video"``): codec "h264"/"h265"/"av1"/"ffv1", crf,
        pix_fmt "yuv420p"/"yuv444p", gop (keyframe interval), preset. ``depth_encoding``:
        "exr" (float EXR per frame) or "ffv1" / "ffv1-gray16" (16-bit inverse-depth video,
        quantised between ``depth_range`` (near, far), or the captured range when None: then
        depth frames are buffered on disk until the writer closes)."""
        if color_encoding not in COLOR_ENCODINGS:
            raise Error(f"color encoding: expected one of {COLOR_ENCODINGS}, got {color_encoding!r}")
        depth_encoding = "ffv1-gray16" if depth_encoding == "ffv1" else depth_encoding
        if depth_encoding not in DEPTH_ENCODINGS:
            raise Error(f"depth encoding: expected 'exr' or 'ffv1', got {depth_encoding!r}")
        if color_encoding == "video" or depth_encoding != "exr":
            from .video import check_codec

            self.video_opts = dict(codec=codec, crf=crf, pix_fmt=pix_fmt, gop=gop, preset=preset)
            if color_encoding == "video":
                check_codec(codec, pix_fmt, crf)
        self.denc = depth_encoding
        self.quant_range = None if depth_range is None else (float(depth_range[0]), float(depth_range[1]))
        self._cw = self._dw = None
        self.color_video = self.depth_video = None
        if not (isinstance(fps, (int, float)) and math.isfinite(fps) and fps > 0):
            raise Error(f"fps: expected a positive frame rate, got {fps!r}")
        self.out = Path(out)
        self.cameras = list(cameras)
        self.surface = surface
        self.rig_spec = dict(rig_spec or {})
        self.fps = float(fps)
        self.enc = color_encoding
        self.space = color_space
        self.scene = dict(scene or {})
        k = self.cameras[0].intrinsics
        self.tile = (k.width, k.height)
        self.columns = max(1, math.ceil(math.sqrt(len(self.cameras))))
        self.color_files: list[str] = []
        self.depth_files: list[str] = []
        self.has_depth: bool | None = None
        self.dmin, self.dmax = math.inf, 0.0
        self.refs: list[dict] = []
        self.proxies: list[dict] = []
        self.extra: dict = {}
        self.depth_range_override = None

    def __enter__(self):
        self.out.parent.mkdir(parents=True, exist_ok=True)
        self.tmp = self.out.with_name(f".{self.out.name}.writing-{os.getpid()}")
        if self.tmp.exists():
            shutil.rmtree(self.tmp)
        (self.tmp / "frames").mkdir(parents=True)
        return self

    def add_frame(self, colour: np.ndarray, depth: np.ndarray | None) -> None:
        c = len(self.cameras)
        w, h = self.tile
        colour = np.asarray(colour)
        if colour.shape != (c, h, w, 3):
            raise Error(f"frame {len(self.color_files)}: colour shape {colour.shape}, expected {(c, h, w, 3)}")
        i = len(self.color_files)
        name = f"frames/color_{i:06d}.{self.enc}"
        atlas = pack_atlas(np.asarray(colour, np.float32), self.columns)
        if self.enc == "video":
            if self._cw is None:
                from .video import VideoWriter

                o = self.video_opts
                self._cw = VideoWriter(self.tmp / "frames/color.mkv", atlas.shape[1], atlas.shape[0], self.fps,
                                       o["codec"], o["pix_fmt"], o["crf"], o["gop"], o["preset"])
            self._cw.write(atlas)
            name = "frames/color.mkv"
        elif self.enc == "png":
            write_png(self.tmp / name, atlas)
        else:
            write_exr(self.tmp / name, {"RGB": atlas})
        self.color_files.append(name)
        if self.has_depth is None:
            self.has_depth = depth is not None
        if (depth is not None) != self.has_depth:
            raise Error(f"frame {i}: every frame needs depth, or none")
        if depth is not None:
            depth = np.asarray(depth, np.float32)
            if depth.shape != (c, h, w):
                raise Error(f"frame {i}: depth shape {depth.shape}, expected {(c, h, w)}")
            self._note_range(depth)
            if self.denc == "ffv1-gray16":
                if self.quant_range is None and self.depth_range_override is not None:
                    self.quant_range = tuple(float(v) for v in self.depth_range_override)
                if self.quant_range is None:  # range unknown until the last frame: buffer on disk
                    (self.tmp / "depthbuf").mkdir(exist_ok=True)
                    np.save(self.tmp / f"depthbuf/{i:06d}.npy", pack_atlas(depth, self.columns))
                else:
                    self._write_depth_video(pack_atlas(depth, self.columns))
                self.depth_files.append("frames/depth.mkv")
                return
            dname = f"frames/depth_{i:06d}.exr"
            write_exr(self.tmp / dname, {"Z": pack_atlas(depth, self.columns)})
            self.depth_files.append(dname)

    def _write_depth_video(self, atlas: np.ndarray) -> None:
        from .video import VideoWriter, quantise_depth

        near, far = self.quant_range
        if self._dw is None:
            self._dw = VideoWriter(self.tmp / "frames/depth.mkv", atlas.shape[1], atlas.shape[0], self.fps, "ffv1",
                                   kind="depth")
        self._dw.write(quantise_depth(atlas, near, far))

    def _finish_video(self) -> None:
        """Close the video streams (encoding buffered depth now that its range is known)."""
        from .video import depth_error_bound

        if self._cw is not None:
            self.color_video = self._cw.close()
            self._cw = None
        if self.denc == "ffv1-gray16" and self.has_depth:
            if self.quant_range is None:
                dr = self.manifest().get("depth_range")
                if dr is None:  # no finite depth anywhere: any range encodes "no surface"
                    dr = [1.0, 2.0]
                self.quant_range = (float(dr[0]), float(dr[1]))
                for i in range(len(self.depth_files)):
                    f = self.tmp / f"depthbuf/{i:06d}.npy"
                    self._write_depth_video(np.load(f))
                    f.unlink()
                shutil.rmtree(self.tmp / "depthbuf", ignore_errors=True)
            info = self._dw.close()
            self._dw = None
            near, far = self.quant_range
            info["quantisation"] = {"kind": "inverse", "near": near, "far": far, "bits": 16, "zero": "no surface",
                                    "max_rel_error": depth_error_bound(near, far)}
            self.depth_video = info

    def _note_range(self, depth: np.ndarray) -> None:
        fin = depth[np.isfinite(depth) & (depth > 0) & (depth < 1e29)]
        if fin.size:
            self.dmin = min(self.dmin, float(fin.min()))
            self.dmax = max(self.dmax, float(fin.max()))

    def add_reference(self, name: str, camera: Camera, rgb: np.ndarray, depth: np.ndarray | None = None) -> None:
        safe = "".join(ch if ch.isalnum() or ch in "-_" else "_" for ch in name)
        (self.tmp / "references").mkdir(exist_ok=True)
        entry = {"name": name, **camera.pose.to_json(), **camera.intrinsics.to_json(), "color": f"references/{safe}.png"}
        write_png(self.tmp / entry["color"], rgb)
        if depth is not None:
            entry["depth"] = f"references/{safe}_depth.exr"
            write_exr(self.tmp / entry["depth"], {"Z": depth})
        self.refs.append(entry)

    def add_depth_proxy(self, name: str, camera: Camera, depth: np.ndarray) -> None:
        safe = "".join(ch if ch.isalnum() or ch in "-_" else "_" for ch in name)
        (self.tmp / "proxies").mkdir(exist_ok=True)
        entry = {"name": name, **camera.pose.to_json(), **camera.intrinsics.to_json(), "file": f"proxies/{safe}.exr"}
        write_exr(self.tmp / entry["file"], {"Z": np.asarray(depth, np.float32)})
        self._note_range(np.asarray(depth, np.float32))
        self.proxies.append(entry)

    def manifest(self) -> dict:
        n = len(self.cameras)
        m = {
            "format": FORMAT,
            "version": VERSION,
            "rig": self.rig_spec,
            "parameterisation": self.surface.to_json(),
            "cameras": [c.to_json() for c in self.cameras],
            "tile": {"width": self.tile[0], "height": self.tile[1]},
            "atlas": {"columns": self.columns, "rows": math.ceil(n / self.columns), "order": "row-major"},
            "color": (
                {"space": self.space, "encoding": "video", "file": "frames/color.mkv", **(self.color_video or {})}
                if self.enc == "video" else {"space": self.space, "encoding": self.enc, "files": self.color_files}
            ),
            "depth": (
                ({"kind": "z", "units": "m", "encoding": "ffv1-gray16", "file": "frames/depth.mkv", **(self.depth_video or {})}
                 if self.denc == "ffv1-gray16" else
                 {"kind": "z", "units": "m", "encoding": "exr", "files": self.depth_files}) if self.has_depth else None
            ),
            "frames": {"count": len(self.color_files), "fps": self.fps},
            "scene": self.scene,
            "references": self.refs,
            "depth_proxies": self.proxies,
        }
        if self.depth_range_override is not None:
            m["depth_range"] = [float(v) for v in self.depth_range_override]
        elif self.dmax > 0:
            # a small margin: the search brackets the scene's first and last surfaces
            m["depth_range"] = [self.dmin * 0.98, max(self.dmax * 1.02, self.dmin * 1.01)]
        m.update(self.extra)
        return m

    def __exit__(self, exc_type, exc, tb):
        if exc_type is not None:
            for wr in (self._cw, self._dw):
                if wr is not None:
                    wr.abort()
            shutil.rmtree(self.tmp, ignore_errors=True)
            return False
        if not self.color_files:
            shutil.rmtree(self.tmp, ignore_errors=True)
            raise Error(f"{self.out}: no frames were written")
        try:
            self._finish_video()
        except BaseException:
            shutil.rmtree(self.tmp, ignore_errors=True)
            raise
        text = json.dumps(self.manifest(), indent=1)
        (self.tmp / MANIFEST).write_text(text)
        commit_folder(self.tmp, self.out)
        return False


def _exchange(a: Path, b: Path) -> bool:
    """Swap two paths in one atomic step (Linux renameat2 RENAME_EXCHANGE); False where unsupported."""
    import ctypes
    import sys

    if not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        fn = libc.renameat2
    except (OSError, AttributeError):
        return False
    at_fdcwd, rename_exchange = -100, 2
    return fn(at_fdcwd, os.fsencode(str(a)), at_fdcwd, os.fsencode(str(b)), rename_exchange) == 0


def commit_folder(tmp: Path, out: Path) -> None:
    """Move a finished folder (or file) into place, replacing ``out``.

    Where the system can swap two paths atomically the previous asset is replaced in one
    step, so a reader (or a kill at any moment) sees either the old asset or the new one.
    Elsewhere the old one is renamed aside first, leaving a gap of one rename.
    """
    if out.exists() and _exchange(tmp, out):
        if tmp.is_dir():
            shutil.rmtree(tmp, ignore_errors=True)
        else:
            tmp.unlink(missing_ok=True)
        return
    old = None
    if out.exists():
        old = out.with_name(f".{out.name}.old-{os.getpid()}")
        if old.exists():
            shutil.rmtree(old) if old.is_dir() else old.unlink()
        os.replace(out, old)
    os.replace(tmp, out)
    if old is not None:
        shutil.rmtree(old, ignore_errors=True) if old.is_dir() else old.unlink(missing_ok=True)