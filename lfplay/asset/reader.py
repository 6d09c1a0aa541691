"""Asset format v1: a folder with ``lightfield.json`` plus per-frame colour and depth atlases.

Layout::

    ASSET/lightfield.json
    ASSET/frames/color_000000.png      one atlas per frame, tiles row-major (8-bit sRGB PNG,
    ASSET/frames/depth_000000.exr      or float EXR); depth float32 EXR, channel "Z"
    ASSET/frames/color.mkv             or, video-packed (lfplay.asset.video): every colour atlas in one
    ASSET/frames/depth.mkv             video (H.264/H.265/AV1/FFV1), depth as 16-bit FFV1
    ASSET/references/NAME.png          reference views (held-out or directly rendered)
    ASSET/proxies/NAME.exr             depth proxies: depth maps with no colour of their own

The manifest (``version`` 1) holds the rig, every camera (``world_from_camera`` pose and
pinhole intrinsics in pixels), the parameterisation surface, colour space, depth kind and
units, frame count and rate, and the tile layout; optionally ``probes``, light probes per
frame (documented in :mod:`lfplay.playback.probes`). Writing is atomic: an asset is written to
a temporary folder beside the target and renamed into place, so an interrupted capture or
pack leaves the previous asset, if any, intact.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

import lfplay.validate as V
from lfplay import limits
from lfplay.asset.files import AssetDir
from lfplay.asset.manifest import (
    atlas_size,
    camera_from_json,
    check_optional,
    existing_file,
    frame_files,
    optional_list,
    surface_from_json,
    video_stream,
)
from lfplay.asset.depth import SKY_DEPTH, KernelDepth, clean_depth, surface_range
from lfplay.asset.images import (
    ColourAtlas,
    atlas_lookup_tiles,
    atlas_to_float_tiles,
    read_exr,
    read_image,
    unpack_atlas,
)
from lfplay.errors import Error
from lfplay.geometry.camera import Camera

MANIFEST = "lightfield.json"
FORMAT = "lfplay.lightfield"
VERSION = 1
COLOR_ENCODINGS = ("png", "exr", "video")
DEPTH_ENCODINGS = ("exr", "ffv1-gray16")


# ------------------------------------------------------------------------------ helpers


@dataclass
class Reference:
    """A reference view: a camera and its image (a held-out capture or a direct render)."""

    name: str
    camera: Camera
    color_path: Path
    depth_path: Path | None = None
    _dir: AssetDir | None = field(default=None, repr=False, compare=False)

    def _open(self, path: Path, where: str):
        d = self._dir or AssetDir(path.parent)
        return d.open(path.relative_to(d.root).as_posix(), where)

    def load(self) -> np.ndarray:
        """(H, W, 3) float32 in [0, 1]."""
        k = self.camera.intrinsics
        with self._open(self.color_path, f"reference {self.name!r}") as f:
            return read_image(f, name=str(self.color_path), expect=(k.width, k.height))

    def load_depth(self) -> np.ndarray | None:
        """(H, W) float32 z-depth of the reference view, or None."""
        if self.depth_path is None:
            return None
        k = self.camera.intrinsics
        with self._open(self.depth_path, f"reference {self.name!r} depth") as f:
            return read_exr(f, "Z", name=str(self.depth_path), expect=(k.width, k.height))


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
    groups: list | None = None  # camera groups (lfplay.asset.groups.Group), each its own streams; None: one stream
    _readers: dict = field(default_factory=dict, repr=False, compare=False)
    _dir: AssetDir | None = field(default=None, repr=False, compare=False)  # the folder, held open
    _pinned: dict = field(default_factory=dict, repr=False, compare=False)  # "color"/"depth" -> PinnedFile

    @property
    def files(self) -> AssetDir:
        """The asset folder, held open: every file is opened through it (contained, no links)."""
        if self._dir is None:
            self._dir = AssetDir(self.path)
        return self._dir

    def _open(self, path: Path, where: str):
        return self.files.open(Path(path).relative_to(self.path).as_posix(), where)

    @property
    def atlas_size(self) -> tuple[int, int]:
        """(width, height) in pixels of one atlas (every tile)."""
        w, h = self.tile
        return w * self.columns, h * (-(-len(self.cameras) // self.columns))

    def video_source(self, kind: str, group: int | None = None):
        """What ``VideoReader`` opens for the "color" or "depth" stream (of camera group
        ``group`` in a grouped asset): the pinned file, else its path."""
        if group is not None:
            g = self.groups[group]
            return self._pinned.get((kind, group), g.color_file if kind == "color" else g.depth_file)
        files = self.color_files if kind == "color" else self.depth_files
        return self._pinned.get(kind, files[0])

    def open_group_video(self, group: int, kind: str):
        """A new single-threaded decoder of camera group ``group``'s "color" or "depth" video
        (the pinned file); the caller owns and closes it."""
        from lfplay.asset.video import VideoReader

        g = self.groups[group]
        return VideoReader(self.video_source(kind, group), g.color if kind == "color" else g.depth, kind, threads=1)

    def group_reader(self, group: int, kind: str):
        """The asset's own decoder of camera group ``group``'s "color" or "depth" video (lazily opened)."""
        key = (kind, group)
        if key not in self._readers:
            self._readers[key] = self.open_group_video(group, kind)
        return self._readers[key]

    def load_group(self, group: int, frame: int, kind: str, kernels: bool = False) -> np.ndarray:
        """Camera group ``group``'s tiles of ``frame``: "color" (n, H, W, 3) float32, or uint8
        with ``kernels``; "depth" (n, H, W) float32 (+inf, or 1e30 with ``kernels``: no
        surface)."""
        return group_tiles(self, group, self.group_reader(group, kind).read(frame), kind, kernels)

    @property
    def is_video(self) -> bool:
        """True when a stream of this asset is a video file (decoding needs PyAV)."""
        return self.color_video is not None or self.depth_video is not None

    def video_reader(self, kind: str):
        """The asset's own random-access decoder of its "color" or "depth" video (lazily opened)."""
        from lfplay.asset.video import VideoReader

        if kind not in self._readers:
            info = self.color_video if kind == "color" else self.depth_video
            self._readers[kind] = VideoReader(self.video_source(kind), info, kind)
        return self._readers[kind]

    def color_from_atlas(self, atlas: np.ndarray) -> np.ndarray:
        """(H', W', 3) uint8 decoded video atlas -> (C, H, W, 3) float32 tiles."""
        w, h = self.tile
        # one pass on two threads, and the same values as read_image gives a PNG atlas (bit-identical for FFV1)
        return atlas_to_float_tiles(atlas, len(self.cameras), self.columns, h, w, str(self.color_files[0]))

    def color_atlas(self, atlas: np.ndarray) -> ColourAtlas:
        """(H', W', 3) uint8 decoded video atlas -> the same frame as the playback kernels read
        it, in place (``ColourAtlas``: no float32 conversion; its ``tiles()`` are
        ``color_from_atlas``'s)."""
        w, h = self.tile
        return ColourAtlas(atlas, len(self.cameras), self.columns, h, w, str(self.color_files[0]))

    def depth_from_codes(self, codes: np.ndarray, kernels: bool = False):
        """(H', W') uint16 decoded depth codes -> (C, H, W) float32 z-depth tiles (inf: no
        surface), in one pass on two threads (a lookup per texel, ``video.depth_lut``). With
        ``kernels``: the same depths as the playback kernels read them (``KernelDepth``, no
        surface as 1e30, no further copy at upload)."""
        from lfplay.asset.video import depth_lut

        q = self.depth_video["quantisation"]
        w, h = self.tile
        lut = depth_lut(q["near"], q["far"], q["bits"], kernels=kernels)
        tiles = atlas_lookup_tiles(np.asarray(codes, np.uint16), lut, len(self.cameras), self.columns, h, w,
                                   str(self.depth_files[0]))
        return KernelDepth(tiles) if kernels else tiles

    @property
    def up(self) -> np.ndarray:
        """The capture's world up (unit 3-vector): the manifest's ``up`` (importers record it),
        else the rig's (+y for lfplay's own rig kinds), else the mean of the cameras' up axes. Poses built for this
        asset (default pose, camera paths, the CLI) use it where no up is given."""
        for src in (self.manifest, self.rig_spec):
            v = src.get("up") if isinstance(src, dict) else None
            try:
                u = np.asarray(v, np.float64)
            except (TypeError, ValueError):
                continue
            if u.shape == (3,) and np.all(np.isfinite(u)) and np.linalg.norm(u) > 0:
                return u / np.linalg.norm(u)
        if isinstance(self.rig_spec, dict) and self.rig_spec.get("kind") in ("planar", "sphere"):
            return np.array([0.0, 1.0, 0.0])  # lfplay's rig builders: +y unless the rig says otherwise
        return mean_up(self.cameras)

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
        if self.groups is not None:
            return self._gather(frame, "color")
        if self.color_video is not None:
            return self.color_from_atlas(self.video_reader("color").read(frame))
        f = self.color_files[frame]
        with self._open(f, f"frame {frame} colour") as fh:
            img = (read_exr(fh, "RGB", name=str(f), expect=self.atlas_size) if self.color_encoding == "exr"
                   else read_image(fh, name=str(f), expect=self.atlas_size))
        if img.ndim != 3 or img.shape[2] != 3:
            raise Error(f"{f}: expected 3 colour channels, got shape {img.shape}")
        w, h = self.tile
        tiles = unpack_atlas(img, len(self.cameras), self.columns, h, w, str(f))
        return np.clip(np.nan_to_num(tiles, nan=0.0, posinf=1.0, neginf=0.0), 0.0, None).astype(np.float32)

    def load_depth(self, frame: int) -> np.ndarray | None:
        """(C, H, W) float32 z-depth tiles of ``frame`` (None for assets without depth)."""
        if self.depth_files is None:
            return None
        if self.groups is not None and self.depth_video is not None:
            return self._gather(frame, "depth")
        if self.depth_video is not None:
            return self.depth_from_codes(self.video_reader("depth").read(frame))
        f = self.depth_files[frame]
        with self._open(f, f"frame {frame} depth") as fh:
            d = read_exr(fh, "Z", name=str(f), expect=self.atlas_size)
        if d.ndim != 2:
            raise Error(f"{f}: expected one depth channel, got shape {d.shape}")
        w, h = self.tile
        return clean_depth(unpack_atlas(d, len(self.cameras), self.columns, h, w, str(f)))

    def _gather(self, frame: int, kind: str) -> np.ndarray:
        """Every camera group's tiles of ``frame``, in camera order (a grouped asset decoded whole)."""
        w, h = self.tile
        out = np.empty((len(self.cameras), h, w, 3) if kind == "color" else (len(self.cameras), h, w), np.float32)
        for g in self.groups:
            out[g.cameras] = self.load_group(g.index, frame, kind)
        return out

    def load_proxy_depth(self) -> np.ndarray | None:
        if not self.proxies:
            return None
        maps = []
        k0 = self.proxies[0].intrinsics
        for i, (cam, f) in enumerate(zip(self.proxies, self.proxy_files)):
            k = cam.intrinsics
            if (k.width, k.height) != (k0.width, k0.height):
                raise Error(f"{f}: depth proxy {i} is {k.width}x{k.height}, the first is {k0.width}x{k0.height}")
            with self._open(f, f"depth proxy {i}") as fh:
                d = read_exr(fh, "Z", name=str(f), expect=(k.width, k.height))
            if d.shape != (k.height, k.width) or d.shape != (k0.height, k0.width):
                raise Error(f"{f}: expected a {k.width}x{k.height} depth map, got shape {d.shape}")
            maps.append(clean_depth(d))
        return np.stack(maps)


def read_asset(path) -> Asset:
    """Open and validate an asset folder (manifest fields and files), without decoding images.

    The folder is held open by descriptor (``lfplay.asset.files``): every file of the asset
    is opened through it, contained and without following links, so the Asset reads the one
    version of the folder it opened even if a writer replaces it meanwhile."""
    root = Path(path)
    if root.name == MANIFEST and not root.is_dir():
        root = root.parent
    mpath = root / MANIFEST
    d = AssetDir(root)
    try:
        data = d.read_bytes(MANIFEST, str(mpath), limit=limits.limit("file_bytes"))
    except Error as e:
        if "not found" in str(e):
            raise Error(f"{mpath}: not found (an asset is a folder with {MANIFEST})") from None
        raise
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError:
        raise Error(f"{mpath}: not UTF-8 text, expected JSON") from None
    if not text.strip():
        raise Error(f"{mpath}: file is empty")
    m = V.parse_json(text, str(mpath))
    where = MANIFEST
    if not isinstance(m, dict):
        raise Error(f"{mpath}: expected a JSON object at the top level")
    fmt = m.get("format")
    if fmt != FORMAT:
        raise Error(f"{where}.format: expected {FORMAT!r}, got {fmt!r}")
    version = V.int_field(m, "version", where)
    if version != VERSION:
        raise Error(f"{where}.version: unknown version {version} (this lfplay reads version {VERSION})")
    return _parse(d, m, where)


def _parse(d: AssetDir, m: dict, where: str) -> Asset:
    root = d.root
    tile = V.typed(m, "tile", dict, where)
    tw, th = V.int_field(tile, "width", f"{where}.tile", lo=1), V.int_field(tile, "height", f"{where}.tile", lo=1)
    limits.check_pixels(tw, th, f"{where}.tile")
    cams_json = V.typed(m, "cameras", list, where)
    if not cams_json:
        raise Error(f"{where}.cameras: expected at least one camera")
    limits.check("cameras", len(cams_json), f"{where}.cameras: camera count")
    cameras = []
    for i, c in enumerate(cams_json):
        cam = camera_from_json(c, f"{where}.cameras[{i}]")
        if (cam.intrinsics.width, cam.intrinsics.height) != (tw, th):
            raise Error(f"{where}.cameras[{i}]: size {cam.intrinsics.width}x{cam.intrinsics.height} does not match tile {tw}x{th}")
        cameras.append(cam)
    surface = surface_from_json(V.typed(m, "parameterisation", dict, where), f"{where}.parameterisation")
    atlas = V.typed(m, "atlas", dict, where)
    columns = V.int_field(atlas, "columns", f"{where}.atlas", lo=1)
    rows = V.int_field(atlas, "rows", f"{where}.atlas", lo=1)
    if columns * rows < len(cameras):
        raise Error(f"{where}.atlas: {columns}x{rows} tiles cannot hold {len(cameras)} cameras")
    if columns * rows >= len(cameras) + columns:
        raise Error(f"{where}.atlas: {columns}x{rows} tiles do not match {len(cameras)} cameras (too many rows)")
    limits.check_pixels(columns * tw, rows * th, f"{where}.atlas: atlas of {columns}x{rows} tiles of {tw}x{th}")
    fr = V.typed(m, "frames", dict, where)
    count = V.int_field(fr, "count", f"{where}.frames", lo=1)
    limits.check("frames", count, f"{where}.frames.count")
    fps = V.number_field(fr, "fps", f"{where}.frames")
    if fps <= 0:
        raise Error(f"{where}.frames.fps: expected a positive frame rate, got {fps}")
    if "loop_blend" in fr:  # frames that cross-fade into frame 0 before the loop wraps
        V.int_field(fr, "loop_blend", f"{where}.frames", lo=0, hi=count - 1)
    color = V.typed(m, "color", dict, where)
    enc = V.typed(color, "encoding", str, f"{where}.color")
    space = V.typed(color, "space", str, f"{where}.color")
    if space not in ("srgb", "linear"):
        raise Error(f"{where}.color.space: expected 'srgb' or 'linear', got {space!r}")
    if enc not in COLOR_ENCODINGS:
        raise Error(f"{where}.color.encoding: expected one of {COLOR_ENCODINGS}, got {enc!r}")
    color_video = depth_video = groups = depth_files = None
    depth = m.get("depth")
    if m.get("groups") is not None:  # camera groups, each its own streams (lfplay.asset.groups)
        from lfplay.asset.groups import parse_groups

        if enc != "video" or color.get("layout") != "groups":
            raise Error(f"{where}.groups: camera groups need color.encoding 'video' and color.layout 'groups'")
        grouped_depth = isinstance(depth, dict) and depth.get("layout") == "groups"
        if isinstance(depth, dict) and grouped_depth != (depth.get("encoding") == "ffv1-gray16"):
            raise Error(f"{where}.depth.layout: with camera groups, an 'ffv1-gray16' depth is grouped (layout "
                        f"'groups') and only it, got encoding {depth.get('encoding')!r}, layout {depth.get('layout')!r}")
        groups = parse_groups(d, m, where, cams_json, (tw, th), count, fps, grouped_depth, video_stream)
        color_video, color_files = groups[0].color, [g.color_file for g in groups]
        if grouped_depth:
            depth_video, depth_files = groups[0].depth, [g.depth_file for g in groups]
    elif color.get("layout") is not None or (isinstance(depth, dict) and depth.get("layout") is not None):
        raise Error(f"{where}.groups: missing, but color.layout or depth.layout names camera groups")
    elif enc == "video":
        color_video = video_stream(d, color, count, fps, atlas_size(tw, th, columns, rows), "color", f"{where}.color")
        color_files = [color_video.pop("_path")]
    else:
        color_files = frame_files(d, color, count, f"{where}.color")
    depth_range = None
    if depth is not None and depth_video is None:  # not grouped depth (read with the groups)
        if not isinstance(depth, dict):
            raise Error(f"{where}.depth: expected an object or null")
        kind = V.typed(depth, "kind", str, f"{where}.depth")
        if kind != "z":
            raise Error(f"{where}.depth.kind: expected 'z' (distance along the camera axis), got {kind!r}")
        denc = V.typed(depth, "encoding", str, f"{where}.depth")
        if denc not in DEPTH_ENCODINGS:
            raise Error(f"{where}.depth.encoding: expected one of {DEPTH_ENCODINGS}, got {denc!r}")
        if denc == "ffv1-gray16":
            depth_video = video_stream(d, depth, count, fps, atlas_size(tw, th, columns, rows), "depth", f"{where}.depth")
            depth_files = [depth_video.pop("_path")]
        else:
            depth_files = frame_files(d, depth, count, f"{where}.depth")
    if "depth_range" in m and m["depth_range"] is not None:
        dr = V.vector_field(m, "depth_range", 2, where)
        if not (0 < dr[0] < dr[1]):
            raise Error(f"{where}.depth_range: expected 0 < near < far, got {dr.tolist()}")
        depth_range = (float(dr[0]), float(dr[1]))
    proxies, proxy_files = [], []
    proxies_json = optional_list(m, "depth_proxies", where)
    limits.check("cameras", len(proxies_json), f"{where}.depth_proxies: proxy count")
    for i, p in enumerate(proxies_json):
        w = f"{where}.depth_proxies[{i}]"
        proxies.append(camera_from_json(p, w))
        proxy_files.append(existing_file(d, V.typed(p, "file", str, w), f"{w}.file"))
        k = proxies[-1].intrinsics
        limits.check_pixels(k.width, k.height, w)
    if (depth_files is not None or proxies) and depth_range is None:
        raise Error(f"{where}.depth_range: required when the asset has depth")
    refs = []
    refs_json = optional_list(m, "references", where)
    limits.check("cameras", len(refs_json), f"{where}.references: reference count")
    names = set()
    for i, r in enumerate(refs_json):
        w = f"{where}.references[{i}]"
        cam = camera_from_json(r, w)
        limits.check_pixels(cam.intrinsics.width, cam.intrinsics.height, w)
        name = r.get("name") or f"ref{i}"
        V.file_name(name, f"{w}.name")
        if name in names:
            raise Error(f"{w}.name: {name!r} names two reference views")
        names.add(name)
        cp = existing_file(d, V.typed(r, "color", str, w), f"{w}.color")
        dp = existing_file(d, r["depth"], f"{w}.depth") if r.get("depth") is not None else None
        refs.append(Reference(name, cam, cp, dp, d))
    check_optional(m, where, count)
    rig_spec = m.get("rig") if isinstance(m.get("rig"), dict) else {}
    scene = m.get("scene") if isinstance(m.get("scene"), dict) else {}
    pinned = {}
    for kind, info, files in (("color", color_video, color_files), ("depth", depth_video, depth_files)):
        if info is not None and groups is None:
            pinned[kind] = d.pin(files[0].relative_to(root).as_posix(), f"{where}.{kind}.file")
        elif info is not None:
            for g, f in enumerate(files):
                pinned[(kind, g)] = d.pin(f.relative_to(root).as_posix(), f"{where}.groups.items[{g}].{kind}.file")
    asset = Asset(root, m, cameras, surface, (tw, th), columns, count, fps, enc, space, color_files, depth_files,
                  depth_range, proxies, proxy_files, refs, rig_spec, scene, color_video, depth_video, groups=groups,
                  _dir=d, _pinned=pinned)
    if depth_range is not None and depth_range[1] >= SKY_DEPTH:
        # an asset written before the "no surface" rule, with Cycles' sky in its range: the
        # range of its real surfaces (first frame and proxies) replaces it
        maps = [z.ravel() for z in (asset.load_depth(0), asset.load_proxy_depth()) if z is not None]
        asset.depth_range = surface_range(np.concatenate(maps), 0.02) if maps else None
        if asset.depth_range is None:
            raise Error(f"{where}.depth_range: {list(depth_range)} holds no real surface (sky >= {SKY_DEPTH:g} only)")
    return asset


def group_tiles(asset: Asset, group: int, raw: np.ndarray, kind: str, kernels: bool = False,
                threads: int = 2) -> np.ndarray:
    """A decoded frame of camera group ``group``'s "color" or "depth" video -> its tiles (see
    ``Asset.load_group``): the same values the single-stream layout gives those cameras, in
    an array of their own (never a view of ``raw``). ``threads``: the depth lookup's."""
    from lfplay.asset.video import depth_lut

    g = asset.groups[group]
    w, h = asset.tile
    n, what = len(g.cameras), str(g.color_file if kind == "color" else g.depth_file)
    if kind == "color":
        if not kernels:
            return atlas_to_float_tiles(raw, n, g.columns, h, w, what)
        t = unpack_atlas(raw, n, g.columns, h, w, what)
        return t.copy() if np.may_share_memory(t, raw) else t
    q = g.depth["quantisation"]
    return atlas_lookup_tiles(np.asarray(raw, np.uint16), depth_lut(q["near"], q["far"], q["bits"], kernels=kernels),
                              n, g.columns, h, w, what, threads=threads)


def mean_up(cameras) -> np.ndarray:
    """Unit mean of the cameras' up (y) axes; +y when they cancel out."""
    u = np.sum([c.pose.rotation[:, 1] for c in cameras], axis=0) if cameras else np.zeros(3)
    n = float(np.linalg.norm(u))
    return u / n if n > 1e-9 else np.array([0.0, 1.0, 0.0])


