"""Write an asset (format v1, see ``reader.py``): atlases, references and depth proxies into a
temporary folder beside the target, the manifest last, then one atomic swap into place."""

from __future__ import annotations

import json
import math
import os
import shutil
from pathlib import Path

import numpy as np

import lfplay.validate as V
from lfplay.asset.folders import commit_folder
from lfplay.asset.depth import clean_depth, no_surface
from lfplay.asset.outputs import guard_replace
from lfplay.asset.temps import temp_name
from lfplay.asset.groups import atlas_layout
from lfplay.asset.images import pack_atlas, write_exr, write_png
from lfplay.asset.reader import (
    COLOR_ENCODINGS,
    DEPTH_ENCODINGS,
    FORMAT,
    MANIFEST,
    VERSION,
)
from lfplay.asset.video import (
    VideoWriter,
    check_codec,
    depth_error_bound,
    quantise_depth,
)
from lfplay.errors import Error
from lfplay.geometry.camera import Camera


_ENCODER = None


def _encoder():
    """One thread that encodes a frame's colour image while the caller writes its depth (zlib and
    OpenEXR release the GIL while they compress)."""
    global _ENCODER
    if _ENCODER is None:
        from concurrent.futures import ThreadPoolExecutor

        _ENCODER = ThreadPoolExecutor(1, thread_name_prefix="lfplay-encode")
    return _ENCODER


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
                 preset: str | None = None, depth_encoding: str = "exr", depth_range=None, level=None,
                 group_side: int | None = None, loop_blend: int | None = None):
        """Video options (``color_encoding="video"``): codec "h264"/"h265"/"av1"/"ffv1", crf,
        pix_fmt "yuv420p"/"yuv444p", gop (keyframe interval), preset. ``depth_encoding``:
        "exr" (float EXR per frame) or "ffv1" / "ffv1-gray16" (16-bit inverse-depth video,
        quantised between ``depth_range`` (near, far), or the captured range when None: then
        depth frames are buffered on disk until the writer closes).

        Camera groups (video only, ``lfplay.asset.groups``): a rig whose whole atlas does not
        fit decoder ``level`` (a ``Level`` or a name in ``LEVELS``; default h264-5.1, "none":
        never split) is written as groups of neighbouring cameras, each its own colour video
        (and depth video with FFV1 depth); ``group_side`` forces blocks of that many cameras
        a side. A rig that fits keeps the single stream.

        ``loop_blend``: frames of a looping sequence that cross-fade into frame 0 before the
        loop wraps (manifest ``frames.loop_blend``; ``lfplay.playback.player.Player.loop_weight``);
        None: no fade."""
        if color_encoding not in COLOR_ENCODINGS:
            raise Error(f"color encoding: expected one of {COLOR_ENCODINGS}, got {color_encoding!r}")
        depth_encoding = "ffv1-gray16" if depth_encoding == "ffv1" else depth_encoding
        if depth_encoding not in DEPTH_ENCODINGS:
            raise Error(f"depth encoding: expected 'exr' or 'ffv1', got {depth_encoding!r}")
        if color_encoding == "video" or depth_encoding != "exr":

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
        self.loop_blend = None if loop_blend is None else V.integer(loop_blend, "loop_blend", lo=0)
        self.enc = color_encoding
        self.space = color_space
        self.scene = dict(scene or {})
        k = self.cameras[0].intrinsics
        self.tile = (k.width, k.height)
        self.columns = max(1, math.ceil(math.sqrt(len(self.cameras))))
        self.groups = None  # [(name, camera indices, columns)] when the video is split into camera groups
        if color_encoding == "video":
            from lfplay.asset.groups import level_of, split

            self.level = level_of(level)
            idx, self.split_method = split(self.cameras, surface, self.tile, self.level, group_side)
            if len(idx) > 1:
                self.groups = [(f"g{q:03d}", ix, atlas_layout(len(ix))[0]) for q, ix in enumerate(idx)]
        self._gw: list = []  # the groups' (colour, depth) VideoWriters
        self._ginfo: list = []  # the groups' (colour, depth) stream entries, once closed
        self.color_files: list[str] = []
        self.depth_files: list[str] = []
        self.has_depth: bool | None = None
        self.dmin, self.dmax = math.inf, 0.0
        self.refs: list[dict] = []
        self.proxies: list[dict] = []
        self.extra: dict = {}
        self.depth_range_override = None

    def __enter__(self):
        guard_replace(self.out)  # refuse early, before any work, what commit_folder would refuse
        self.out.parent.mkdir(parents=True, exist_ok=True)
        self.tmp = temp_name(self.out, "writing")
        if self.tmp.exists():
            shutil.rmtree(self.tmp)
        (self.tmp / "frames").mkdir(parents=True)
        return self

    def add_frame(self, colour: np.ndarray, depth: np.ndarray | None) -> None:
        """Append one frame: (C, H, W, 3) colour in [0, 1] and (C, H, W) z-depth (None: colour
        only, for every frame). Both are checked before anything is written; an image file's
        colour is encoded on a thread of its own while the depth is written."""
        c = len(self.cameras)
        w, h = self.tile
        colour = np.asarray(colour)
        i = len(self.color_files)
        if colour.shape != (c, h, w, 3):
            raise Error(f"frame {i}: colour shape {colour.shape}, expected {(c, h, w, 3)}")
        if self.has_depth is not None and (depth is not None) != self.has_depth:
            raise Error(f"frame {i}: every frame needs depth, or none")
        if depth is not None:
            depth = clean_depth(depth)
            if depth.shape != (c, h, w):
                raise Error(f"frame {i}: depth shape {depth.shape}, expected {(c, h, w)}")
        name = f"frames/color_{i:06d}.{self.enc}"
        pending = None
        if self.groups is not None:  # each camera group's atlas into its own video
            self._write_groups(colour)
            name = "frames/groups"
        else:
            atlas = pack_atlas(np.asarray(colour, np.float32), self.columns)
            if self.enc == "video":
                if self._cw is None:
                    o = self.video_opts
                    self._cw = VideoWriter(self.tmp / "frames/color.mkv", atlas.shape[1], atlas.shape[0], self.fps,
                                           o["codec"], o["pix_fmt"], o["crf"], o["gop"], o["preset"])
                self._cw.write(atlas)
                name = "frames/color.mkv"
            else:
                write = write_png if self.enc == "png" else (lambda p, a: write_exr(p, {"RGB": a}))
                pending = _encoder().submit(write, self.tmp / name, atlas)
        failed = None
        try:
            dname = None if depth is None else self._write_depth(i, depth)
        finally:
            if pending is not None:
                failed = pending.exception()  # waits for the colour file; a depth error goes first
        if failed is not None:
            raise failed
        self.color_files.append(name)
        if self.has_depth is None:
            self.has_depth = depth is not None
        if dname is not None:
            self.depth_files.append(dname)

    def _write_depth(self, i: int, depth: np.ndarray) -> str:
        """Frame ``i``'s cleaned (C, H, W) depth written (or buffered until the depth video's range
        is known); returns its file's name in the asset."""
        self._note_range(depth)
        if self.denc == "ffv1-gray16":
            if self.quant_range is None and self.depth_range_override is not None:
                self.quant_range = tuple(float(v) for v in self.depth_range_override)
            if self.quant_range is None:  # range unknown until the last frame: buffer on disk
                (self.tmp / "depthbuf").mkdir(exist_ok=True)
                np.save(self.tmp / f"depthbuf/{i:06d}.npy", depth)
            else:
                self._write_depth_video(depth)
            return "frames/depth.mkv"
        dname = f"frames/depth_{i:06d}.exr"
        write_exr(self.tmp / dname, {"Z": pack_atlas(depth, self.columns)})
        return dname

    def _group_writer(self, q: int, kind: str, shape) -> VideoWriter:
        """Camera group ``q``'s colour or depth VideoWriter (opened on first use)."""
        while len(self._gw) <= q:
            self._gw.append({})
        if kind not in self._gw[q]:
            name = self.groups[q][0]
            f = self.tmp / f"frames/{name}_{kind}.mkv"
            if kind == "color":
                o = self.video_opts
                self._gw[q][kind] = VideoWriter(f, shape[1], shape[0], self.fps, o["codec"], o["pix_fmt"], o["crf"],
                                                o["gop"], o["preset"], b_frames=False)
            else:
                self._gw[q][kind] = VideoWriter(f, shape[1], shape[0], self.fps, "ffv1", kind="depth")
        return self._gw[q][kind]

    def _write_groups(self, colour: np.ndarray) -> None:
        colour = np.asarray(colour, np.float32)
        for q, (_, idx, cols) in enumerate(self.groups):
            atlas = pack_atlas(colour[idx], cols)
            self._group_writer(q, "color", atlas.shape).write(atlas)

    def _write_depth_video(self, depth: np.ndarray) -> None:
        """One frame's (C, H, W) depth tiles, quantised, into the depth video (or each group's)."""
        near, far = self.quant_range
        if self.groups is not None:
            for q, (_, idx, cols) in enumerate(self.groups):
                atlas = pack_atlas(depth[idx], cols)
                self._group_writer(q, "depth", atlas.shape).write(quantise_depth(atlas, near, far))
            return
        atlas = pack_atlas(depth, self.columns)
        if self._dw is None:
            self._dw = VideoWriter(self.tmp / "frames/depth.mkv", atlas.shape[1], atlas.shape[0], self.fps, "ffv1",
                                   kind="depth")
        self._dw.write(quantise_depth(atlas, near, far))

    def _finish_video(self) -> None:
        """Close the video streams (encoding buffered depth now that its range is known)."""

        if self._cw is not None:
            self.color_video = self._cw.close()
            self._cw = None
        for q, ws in enumerate(self._gw):
            self._ginfo.append({"color": ws["color"].close()})
            self._gw[q] = {k: v for k, v in ws.items() if k != "color"}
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
            near, far = self.quant_range
            quant = {"kind": "inverse", "near": near, "far": far, "bits": 16, "zero": "no surface",
                     "max_rel_error": depth_error_bound(near, far)}
            if self.groups is not None:
                for q, ws in enumerate(self._gw):
                    self._ginfo[q]["depth"] = {**ws.pop("depth").close(), "quantisation": dict(quant)}
                return
            info = self._dw.close()
            self._dw = None
            info["quantisation"] = quant
            self.depth_video = info

    def _note_range(self, depth: np.ndarray) -> None:
        fin = depth[~no_surface(depth)]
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
            write_exr(self.tmp / entry["depth"], {"Z": clean_depth(depth)})
        self.refs.append(entry)

    def add_depth_proxy(self, name: str, camera: Camera, depth: np.ndarray) -> None:
        safe = "".join(ch if ch.isalnum() or ch in "-_" else "_" for ch in name)
        (self.tmp / "proxies").mkdir(exist_ok=True)
        entry = {"name": name, **camera.pose.to_json(), **camera.intrinsics.to_json(), "file": f"proxies/{safe}.exr"}
        depth = clean_depth(depth)
        write_exr(self.tmp / entry["file"], {"Z": depth})
        self._note_range(depth)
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
            "frames": {"count": len(self.color_files), "fps": self.fps,
                       **({} if self.loop_blend is None else {"loop_blend": self.loop_blend})},
            "scene": self.scene,
            "references": self.refs,
            "depth_proxies": self.proxies,
        }
        if self.depth_range_override is not None:
            m["depth_range"] = [float(v) for v in self.depth_range_override]
        elif self.dmax > 0:
            # a small margin: the search brackets the scene's first and last surfaces
            m["depth_range"] = [self.dmin * 0.98, max(self.dmax * 1.02, self.dmin * 1.01)]
        if self.groups is not None:
            from lfplay.asset.groups import manifest_entry

            m["color"] = {"space": self.space, "encoding": "video", "layout": "groups"}
            if self.has_depth and self.denc == "ffv1-gray16":
                m["depth"] = {"kind": "z", "units": "m", "encoding": "ffv1-gray16", "layout": "groups"}
            items = []
            for q, (name, idx, cols) in enumerate(self.groups):
                it = {"name": name, "cameras": [int(c) for c in idx],
                      "atlas": {"columns": cols, "rows": atlas_layout(len(idx))[1]}}
                info = self._ginfo[q] if q < len(self._ginfo) else {}
                it["color"] = {"file": f"frames/{name}_color.mkv", **info.get("color", {})}
                if "depth" in info:
                    it["depth"] = {"file": f"frames/{name}_depth.mkv", **info["depth"]}
                items.append(it)
            m["groups"] = manifest_entry(self.level, self.split_method, items)
        m.update(self.extra)
        return m

    def __exit__(self, exc_type, exc, tb):
        if exc_type is not None:
            for wr in (self._cw, self._dw, *(w for ws in self._gw for w in ws.values())):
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
        try:
            self._validate()
        except Error as e:
            shutil.rmtree(self.tmp, ignore_errors=True)
            keep = f"; the previous asset at {self.out} is kept" if self.out.exists() else ""
            raise Error(f"{self.out}: the new asset is not valid, nothing was replaced{keep} "
                        f"({str(e).replace(str(self.tmp), 'new asset')})") from None
        commit_folder(self.tmp, self.out)
        return False

    def _validate(self) -> None:
        """Open the finished folder as a reader would (manifest, files, first frame) before the swap."""
        validate_folder(self.tmp)


def validate_folder(folder: Path, *, frames: bool = True) -> None:
    """Open an asset folder as a reader would (manifest, files, first frame, a reference, the
    depth proxies); ``lfplay.Error`` where any of it is not valid. ``frames=False``: the
    manifest and its files only (no image decoded)."""
    from lfplay.asset.reader import read_asset

    a = read_asset(folder)
    if not frames:
        a.files.close()
        return
    if not a.is_video:
        a.load_color(0)
        a.load_depth(0)
    for r in a.references[:1]:
        r.load()
    a.load_proxy_depth()
    a.files.close()


# manifest fields that say how to play an asset, not how to read its frames: an update of only
# these (``lfplay tune``'s) checks the new manifest without decoding the frames again
FRAME_FREE_FIELDS = frozenset({"focus", "focus_distance", "depth_aperture", "noise_sigma"})


def update_manifest(path, fields: dict) -> None:
    """Set top-level ``fields`` of the asset's manifest, atomically: a copy of the asset
    (its files hard-linked where the file system allows: an asset's files are never written
    in place, only replaced with the whole folder) with the new manifest is checked as a
    reader would (``validate_folder``) and swapped into place by ``commit_folder`` (what
    ``guard_replace`` allows), so a reader or a kill at any moment sees the old asset or the
    new one, and a bad value replaces nothing. Symbolic links inside the asset are refused.
    Where every file was hard-linked and ``fields`` are FRAME_FREE_FIELDS, the check reads the
    manifest and its files without decoding a frame."""
    from lfplay.asset.outputs import real_target
    from lfplay.asset.reader import read_asset

    out = real_target(Path(path))
    a = read_asset(out)  # an asset, valid now
    manifest = dict(a.manifest)
    a.files.close()
    guard_replace(out)
    tmp = temp_name(out, "writing")
    if tmp.exists():
        shutil.rmtree(tmp)
    copied = False
    try:
        for root, dirs, files in os.walk(out):
            rel = Path(root).relative_to(out)
            (tmp / rel).mkdir(parents=True, exist_ok=True)
            for n in dirs + files:
                if (Path(root) / n).is_symlink():
                    raise Error(f"{out}: {rel / n} is a symbolic link; an asset holds none")
            for n in files:
                if rel == Path(".") and n == MANIFEST:
                    continue
                src, dst = Path(root) / n, tmp / rel / n
                try:
                    os.link(src, dst)
                except OSError:
                    shutil.copy2(src, dst)
                    copied = True
        manifest.update(fields)
        (tmp / MANIFEST).write_text(json.dumps(manifest, indent=1))
        try:
            # the frames are the valid asset's own files (hard links) and these fields do not
            # change how they are read: the manifest is checked, no image decoded again
            validate_folder(tmp, frames=copied or not set(fields) <= FRAME_FREE_FIELDS)
        except Error as e:
            raise Error(f"{out}: the updated manifest is not valid, nothing was replaced "
                        f"({str(e).replace(str(tmp), 'new asset')})") from None
        commit_folder(tmp, out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
