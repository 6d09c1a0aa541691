"""The ``lfplay`` command line.

    lfplay --help                      every command
    lfplay COMMAND --help              its arguments, with defaults

Exit codes: 0 ok; 2 bad usage or bad input (one line ``lfplay: error: ...`` on stderr, no
traceback); 1 an internal error (set ``LFPLAY_DEBUG=1`` for the traceback); 130 interrupted.
"""

from __future__ import annotations

import argparse
import inspect
import json
import math
import os
import sys
import time
import traceback
from pathlib import Path

import lfplay.validate as V
from lfplay.errors import Error

PROG = "lfplay"
DEPTH_CHOICES = ("auto", "estimate", "none")
DEPTH_HELP = ("auto: the data's own depth (none where it has none); none: drop it; estimate: per-camera depth "
              "estimated from the views (plane sweep over each camera's neighbours)")


class UsageError(Exception):
    """Bad command-line usage (exit 2)."""


class Unavailable(Exception):
    """A command whose library module is not installed or not finished (exit 1)."""


class _Parser(argparse.ArgumentParser):
    """argparse with one-line errors (``lfplay: error: ...``) instead of usage + exit."""

    def error(self, message):  # noqa: D401 - argparse API
        raise UsageError(f"{message} (see '{self.prog} --help')")


class _Formatter(argparse.ArgumentDefaultsHelpFormatter, argparse.RawDescriptionHelpFormatter):
    """Shows each option's default, except where there is none to show (None, False)."""

    def _get_help_string(self, action):
        if action.default is None or action.default is False:
            return action.help
        return super()._get_help_string(action)


# ------------------------------------------------------------------------------ helpers
def _lazy(module: str, name: str, command: str):
    """``module.name``, imported only when the command runs."""
    import importlib

    try:
        mod = importlib.import_module(module)
    except ImportError as e:
        raise Unavailable(f"command '{command}' is not available: cannot import {module} ({e})") from None
    fn = getattr(mod, name, None)
    if fn is None:
        raise Unavailable(f"command '{command}' is not available: {module} has no {name}()")
    return fn


def _call(fn, *args, **kw):
    """Call ``fn`` with only the keyword arguments it accepts (None values dropped)."""
    kw = {k: v for k, v in kw.items() if v is not None}
    try:
        sig = inspect.signature(fn)
    except (TypeError, ValueError):
        return fn(*args, **kw)
    if not any(p.kind == p.VAR_KEYWORD for p in sig.parameters.values()):
        kw = {k: v for k, v in kw.items() if k in sig.parameters}
    return fn(*args, **kw)


def parse_size(text: str) -> tuple[int, int]:
    """``"WxH"`` -> (width, height), each 1..16384."""
    s = str(text).lower().replace("*", "x")
    parts = s.split("x")
    if len(parts) != 2 or not all(p.strip().isdigit() for p in parts):
        raise Error(f"--size: expected WIDTHxHEIGHT such as 640x480, got {text!r}")
    w, h = (int(p) for p in parts)
    if not (1 <= w <= 16384 and 1 <= h <= 16384):
        raise Error(f"--size: width and height must be 1..16384, got {text!r}")
    return w, h


def parse_focus(text: str, allow_all: bool = False):
    """``depth`` | ``plane`` | a positive distance (| ``all`` for eval)."""
    s = str(text).strip().lower()
    if s in ("depth", "plane") or (allow_all and s == "all"):
        return s
    try:
        f = float(s)
    except ValueError:
        f = math.nan
    if not (math.isfinite(f) and f > 0):
        extra = ", 'all'" if allow_all else ""
        raise Error(f"--focus: expected 'depth', 'plane'{extra} or a positive distance, got {text!r}")
    return f


def parse_device(text):
    """--device: 'cpu', 'cuda', 'cuda:N' or 'auto' -> a Warp device name (lfplay.Error: exit 2)."""
    from lfplay.device import resolve

    return resolve(text, "--device")


DEVICE_HELP = "where the kernels run: cpu, cuda, cuda:N, or auto (a GPU where Warp finds one, else cpu)"


def _positive(name: str, v, integer=False):
    """None, or a positive finite number (a CLI option; argparse already made it int or float)."""
    return None if v is None else V.number(v, name, positive=True)


def _output(a, sources=()):
    """The ``--out`` of a command, checked before any work (``lfplay.asset.outputs``): it may
    replace only lfplay's own output unless ``--force``, and never a source of the command."""
    from lfplay.asset.outputs import output

    return output(a.out, sources=[s for s in sources if s], force=bool(getattr(a, "force", False)))


def _err(msg: str) -> None:
    print(f"{PROG}: error: {msg}".replace("\n", " "), file=sys.stderr)


# ----------------------------------------------------------------------------- commands
def cmd_demo(a) -> int:
    run = _lazy("lfplay.demo", "run", "demo")
    _positive("--frames", a.frames, True)
    _positive("--spp", a.spp, True)
    _positive("--size", a.size, True)
    if a.scene is not None:
        from lfplay.capture import scenes

        scenes.get(a.scene)
    device = parse_device(a.device)
    res = _call(run, a.out, scene=a.scene, frames=a.frames, spp=a.spp, size=a.size, composite=a.composite or None,
                device=device)
    if isinstance(res, (str, Path)):
        print(f"demo written to {res}")
    else:
        print(f"demo written to {a.out}")
    return 0


def cmd_capture(a) -> int:
    capture = _lazy("lfplay.capture.rig_capture", "capture", "capture")
    from lfplay.geometry.rig import load_rig

    rig = a.rig
    if rig is None:
        from lfplay.capture import scenes

        rig = scenes.get(a.scene).suggested_rig
    else:
        load_rig(rig)  # fail early, with the rig's own message
    _positive("--frames", a.frames, True)
    _positive("--spp", a.spp, True)
    _positive("--probe-spp", a.probe_spp, True)
    if a.probes is not None:  # fail early, naming the spec
        from lfplay.capture import probes, scenes

        probes.parse_spec(a.probes, scenes.get(a.scene))
    device = parse_device(a.device)
    t0 = time.perf_counter()
    cluster = {}
    if a.workers is not None or a.scheduler is not None:  # on Dask: lfplay.capture.cluster
        from lfplay.capture.cluster import check_workers, require_distributed

        check_workers(a.workers, a.scheduler)
        require_distributed()
        cluster = dict(workers=a.workers, scheduler=a.scheduler, batch=a.batch)
    sources = [v for v in (a.rig, a.probes) if v and Path(v).exists()]
    with _output(a, sources=sources):
        _call(capture, a.scene, rig, a.out, spp=a.spp, frames=a.frames, codec=a.codec, crf=a.crf, probes=a.probes,
              probe_spp=a.probe_spp, device=device, **cluster)
    print(f"captured {a.scene} to {a.out} in {time.perf_counter() - t0:.1f} s")
    return 0


def cmd_capture_blender(a, script_args) -> int:
    run = _lazy("lfplay.capture.blender_cluster", "capture_blender", "capture-blender")
    t0 = time.perf_counter()
    res = run(a.blend, a.rig, a.out, script_args, workers=a.workers, scheduler=a.scheduler, batch=a.batch,
              blender=a.blender)
    print(f"captured {a.blend} to {a.out} in {time.perf_counter() - t0:.1f} s ({res['rendered']} views rendered, "
          f"{res['kept']} kept); pack it with: lfplay pack {a.out} --out ASSET")
    return 0


def cmd_pack(a) -> int:
    pack = _lazy("lfplay.capture.pack", "pack_folder", "pack")
    if not Path(a.images).exists():
        raise Error(f"{a.images}: image folder not found")
    with _output(a, sources=[a.images, a.rig if a.rig and Path(a.rig).exists() else None]):
        _call(pack, a.images, a.rig, a.out, codec=a.codec, crf=a.crf, pix_fmt=a.pix_fmt,
              color_encoding=a.color_encoding, depth_encoding=a.depth_encoding, fps=a.fps,
              progress=sys.stderr.isatty(), depth=a.depth)
    print(f"packed {a.images} to {a.out}")
    st = json.loads((Path(a.out) / "lightfield.json").read_text(encoding="utf-8")).get("depth_stats")
    if isinstance(st, dict):
        print(f"  depth texels: {st.get('sky')} of {st.get('texels')} sky, {st.get('invalid')} invalid: nothing there")
    return 0


def cmd_scenes(a) -> int:
    from lfplay.capture import scenes

    rows = []
    for n in scenes.names():
        s = scenes.get(n)
        kind = s.suggested_rig.get("kind", "?")
        if kind == "sphere":
            kind = f"sphere-{s.suggested_rig.get('facing', '?')}"
        rows.append((n, str(s.frames), f"{s.fps:g}", kind, s.description))
    head = ("scene", "frames", "fps", "rig", "description")
    wid = [max(len(r[i]) for r in rows + [head]) for i in range(4)]
    print("  ".join(h.ljust(w) for h, w in zip(head[:4], wid)) + "  " + head[4])
    for r in rows:
        print("  ".join(c.ljust(w) for c, w in zip(r[:4], wid)) + "  " + r[4])
    return 0


def cmd_import(a) -> int:
    from lfplay.importers import import_light_field

    holdout = a.holdout
    if holdout is None and a.format == "hci":
        holdout = ["4,4"]
    if a.skip_missing and a.format != "transforms":
        raise Error(f"--skip-missing: only for the transforms format, not {a.format}")
    if a.spacing is not None and a.format != "grid":
        raise Error(f"--spacing: only for the grid format, not {a.format}")
    opts = dict(surface=a.surface, fov_y_deg=_positive("--fov", a.fov), spacing=_positive("--spacing", a.spacing),
                skip_missing=a.skip_missing or None, depth=a.depth, progress=sys.stderr.isatty())
    with _output(a, sources=[a.src]):
        rep = import_light_field(a.format, a.src, a.out, holdout or [], **{k: v for k, v in opts.items() if v is not None})
    print(rep.summary())
    print(f"wrote {a.out}")
    return 0


def describe_asset(path) -> str:
    """The text of ``lfplay info``."""
    from lfplay.asset.reader import read_asset

    asset = read_asset(path)
    m = asset.manifest
    cams = asset.cameras
    w, h = asset.tile
    lines = [f"asset: {asset.path}"]
    lines.append(f"rig: {asset.rig_kind} ({asset.rig_spec.get('kind', 'n/a')}"
                 + (f", {asset.rig_spec['format']}" if "format" in asset.rig_spec else "") + ")")
    lines.append(f"cameras: {len(cams)}")
    fovs = sorted({round(c.intrinsics.fov_y_deg, 3) for c in cams})
    lines.append(f"tile: {w}x{h} px (vertical fov {fovs[0]:g}" + (f"..{fovs[-1]:g}" if len(fovs) > 1 else "") + " deg)")
    rows = -(-len(cams) // asset.columns)
    lines.append(f"atlas: {asset.columns}x{rows} tiles ({asset.columns * w}x{rows * h} px)")
    dur = asset.frames / asset.fps
    lines.append(f"frames: {asset.frames} at {asset.fps:g} fps ({dur:.3g} s)" if asset.frames > 1
                 else f"frames: 1 (static), {asset.fps:g} fps")
    col = m.get("color", {})
    vid = (f" ({col.get('codec')} {col.get('pix_fmt')}, crf {col.get('crf')}, {col.get('file')})"
           if asset.color_encoding == "video" else "")
    lines.append(f"colour: {asset.color_encoding}{vid}, {asset.color_space}")
    d = m.get("depth")
    q = (d or {}).get("quantisation")
    qs = (f", {q.get('bits')}-bit {q.get('kind')} depth, max relative error {q.get('max_rel_error', 0):.2g}"
          if isinstance(q, dict) else "")
    lines.append(f"depth: {d.get('kind', 'z')}-depth, {d.get('encoding')}{qs}, {d.get('units', 'm')}" if d else "depth: none")
    if asset.proxies:
        lines.append(f"depth proxies: {len(asset.proxies)} ({', '.join(p.name or '?' for p in asset.proxies)})")
    dr = asset.depth_range
    lines.append(f"depth range: {dr[0]:.4g} .. {dr[1]:.4g}" if dr else "depth range: n/a")
    s = asset.surface
    if s.kind == "plane":
        lines.append(f"surface: plane, origin {[round(v, 4) for v in s.origin.tolist()]}, "
                     f"normal {[round(v, 4) for v in s.normal.tolist()]}")
    else:
        lines.append(f"surface: sphere facing {s.facing}, centre {[round(v, 4) for v in s.center.tolist()]}, "
                     f"radius {s.radius:.4g}")
    fd = m.get("focus_distance")
    if isinstance(fd, (int, float)) and not isinstance(fd, bool):
        lines.append(f"focus distance: {fd:.4g}")
    refs = asset.references
    lines.append(f"references: {len(refs)}" + (f" ({', '.join(r.name for r in refs[:8])}"
                                               + (", ..." if len(refs) > 8 else "") + ")" if refs else ""))
    lines.append(f"focus modes: {', '.join(asset.focus_modes)}, or a distance")
    pr = m.get("probes")
    if isinstance(pr, dict):  # issue 16: light probes
        grid = pr.get("grid").get("shape") if isinstance(pr.get("grid"), dict) else None
        grid = grid if isinstance(grid, list) else None
        pos = pr.get("positions")
        lines.append(f"light probes: {len(pos) if isinstance(pos, list) else '?'} ("
                     + ("grid " + "x".join(map(str, grid)) if grid else str(pr.get("layout")))
                     + f", {pr.get('frames')} frame(s), {pr.get('source')})")
    imp = m.get("import")
    if isinstance(imp, dict):
        res = imp.get("residual", 0)
        res = f"{res:.3g}" if isinstance(res, (int, float)) and not isinstance(res, bool) else repr(res)
        lines.append(f"imported from: {imp.get('format')} {imp.get('source')} (surface {imp.get('surface')}, "
                     f"residual {res})")
    return "\n".join(lines)


def cmd_info(a) -> int:
    print(describe_asset(a.asset))
    return 0


def cmd_play(a) -> int:
    import numpy as np

    from lfplay import limits
    from lfplay.geometry.paths import load_path
    from lfplay.geometry.pose import StereoRig
    from lfplay.playback.output import open_output
    from lfplay.playback.player import open as open_player

    w, h = parse_size(a.size)
    focus = parse_focus(a.focus)
    _positive("--fps", a.fps)
    _positive("--fov", a.fov)
    _positive("--aperture", a.aperture)
    if a.stereo:
        StereoRig(a.ipd)
    device = parse_device(a.device)
    player = open_player(a.asset, device=device)
    path = load_path(a.path, up=player.up)  # keyframes without "up" use the asset's
    if focus == "depth" and not player.asset.has_depth:
        raise Error(f"--focus depth: asset {a.asset} has no depth; use --focus plane or a distance")
    fps = a.fps or player.fps
    fov = a.fov or player.asset.cameras[len(player.asset.cameras) // 2].intrinsics.fov_y_deg
    kw = dict(width=w, height=h, fov_y_deg=fov, focus=focus, aperture_radius=a.aperture,
              aperture_exponent=a.exponent, iterations=a.iterations, resample=a.resample)
    times = path.sample_times(fps)
    from tqdm import tqdm

    # --temporal: each eye's depth search seeded by its last frame (a Session's fast path)
    tms = None
    if a.temporal and focus == "depth":
        from lfplay.playback.temporal import TemporalDepth

        tms = [TemporalDepth(), TemporalDepth()]
    ms = []
    t_all = time.perf_counter()
    limits.check("frames", path.duration * fps + 1, f"--path {a.path} at {fps:g} fps: frames to render "
                 f"({path.duration:g} s x {fps:g} fps)")
    with _output(a, sources=[a.asset, a.path]), open_output(a.out, fps=fps) as out:
        for t in tqdm(times, desc="play", unit="frame", file=sys.stderr, disable=None):
            pose = path.pose_at(t)
            t_rel = float(t - path.start)
            if a.stereo:
                left, right = player.render_eyes(StereoRig(a.ipd).eyes(pose), t_rel, temporal=tms or (None, None), **kw)
                rgb = np.concatenate([left.rgb, right.rgb], axis=1)
                ms.append(left.ms + right.ms)
            else:
                f = player.render(pose, t=t_rel, temporal=tms[0] if tms else None, **kw)
                rgb = f.rgb
                ms.append(f.ms)
            out.write(rgb)
    total = time.perf_counter() - t_all
    ms_arr = np.array(ms)
    eyes = " (both eyes)" if a.stereo else ""
    print(f"{len(ms)} frames {w * (2 if a.stereo else 1)}x{h} to {a.out} in {total:.2f} s; render "
          f"{ms_arr.mean():.1f} ms per frame{eyes} (median {np.median(ms_arr):.1f}, max {ms_arr.max():.1f})")
    return 0


def cmd_eval(a) -> int:
    evaluate = _lazy("lfplay.eval.evaluate", "evaluate", "eval")
    fmt = _lazy("lfplay.eval.evaluate", "format_table", "eval")
    focus = parse_focus(a.focus, allow_all=True)
    device = parse_device(a.device)
    size = parse_size(a.size) if a.size is not None else None
    from lfplay.asset.outputs import check_output
    from lfplay.asset.reader import read_asset

    read_asset(a.asset)  # validate first: a bad asset is bad input
    if a.json:
        check_output(a.json, sources=[a.asset], force=True, option="--json")
        if Path(a.json).is_dir():
            raise Error(f"--json {a.json}: is a folder, expected a file name")
    if a.save:
        check_output(a.save, sources=[a.asset], force=True, option="--save")
    res = _call(evaluate, a.asset, focus=focus, save=a.save, size=size, device=device)
    print(fmt(res))
    if a.json:
        p = Path(a.json)
        p.parent.mkdir(parents=True, exist_ok=True)
        tmp = p.with_name(f".{p.name}.tmp{os.getpid()}")
        tmp.write_text(json.dumps(res, indent=1, default=_json_default))
        os.replace(tmp, p)
        print(f"wrote {p}")
    return 0


def _json_default(o):
    try:
        import numpy as np

        if isinstance(o, np.generic):
            return o.item()
        if isinstance(o, np.ndarray):
            return o.tolist()
    except ImportError:
        pass
    if isinstance(o, Path):
        return str(o)
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")


# ------------------------------------------------------------------------------- parser
def _cluster_arguments(sp, batch_default=1) -> None:
    sp.add_argument("--workers", type=int, default=None,
                    help="render on a local Dask cluster of N single-threaded worker processes "
                         "(needs the cluster extra: pip install 'lfplay[cluster]')")
    sp.add_argument("--scheduler", default=None, help="render on the running Dask cluster at this address "
                    "(tcp://HOST:8786) instead")
    sp.add_argument("--batch", type=int, default=batch_default,
                    help="views per cluster task" + ("" if batch_default else " (default: about 4 tasks per worker)"))


def build_parser() -> argparse.ArgumentParser:
    from lfplay.playback.noise import RESAMPLE  # numpy only: no Warp at parse time
    from lfplay.playback.player import DEFAULT_ITERATIONS

    p = _Parser(prog=PROG, formatter_class=_Formatter,
                description="Light-field playback: capture a scene through a camera rig, import light fields "
                            "made elsewhere, and play them back from any head pose.")
    from lfplay import __version__

    p.add_argument("--version", action="version", version=f"{PROG} {__version__}")
    sub = p.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)

    def add(name, help_, fn):
        sp = sub.add_parser(name, help=help_, description=help_, formatter_class=_Formatter)
        sp.set_defaults(func=fn)
        return sp

    sp = add("demo", "render the built-in demo: capture a small scene, play it back, write a video", cmd_demo)
    sp.add_argument("--out", default="lfplay-demo", help="output folder")
    sp.add_argument("--frames", type=int, default=None, help="frames of the playback path (default: the demo's own)")
    sp.add_argument("--spp", type=int, default=None, help="path-tracer samples per pixel (default: the demo's own)")
    sp.add_argument("--size", type=int, default=None, help="playback size in pixels, square (default: the demo's own)")
    sp.add_argument("--scene", default=None, help="built-in scene to capture (default: the demo's own)")
    sp.add_argument("--composite", action="store_true",
                    help="also throw a ball into the scene: collisions, probe lighting, depth compositing (composite.mp4)")
    sp.add_argument("--device", default="cpu", help=DEVICE_HELP)

    sp = add("capture", "path-trace a built-in scene through a rig into an asset", cmd_capture)
    sp.add_argument("scene", help="a built-in scene (see 'lfplay scenes')")
    sp.add_argument("--rig", default=None, help="rig preset name or rig JSON file (default: the scene's suggested rig)")
    sp.add_argument("--out", required=True, help="asset folder to write")
    sp.add_argument("--frames", type=int, default=None, help="frames to capture (default: all of the scene's)")
    sp.add_argument("--spp", type=int, default=64, help="path-tracer samples per pixel")
    sp.add_argument("--codec", default=None, choices=["h264", "h265", "av1", "ffv1"],
                    help="pack frames as video (depth as 16-bit FFV1) instead of PNG/EXR atlases")
    sp.add_argument("--crf", type=int, default=None, help="video quality (codec default when omitted)")
    sp.add_argument("--probes", default=None, metavar="SPEC",
                    help="light probes per frame: NXxNYxNZ (a grid over the scene) or a JSON list of [x, y, z] points (or file)")
    sp.add_argument("--probe-spp", type=int, default=None, help="samples per probe pixel (default 16)")
    sp.add_argument("--force", action="store_true",
                    help="replace --out even when it is not an lfplay asset (never the source)")
    sp.add_argument("--device", default="cpu", help=DEVICE_HELP)
    _cluster_arguments(sp)

    sp = add("capture-blender", "capture a .blend with Blender (Cycles) through a rig, on a Dask cluster or here; "
             "options after the known ones go to rigs/blender_capture.py (--frames, --samples, --resolution, "
             "--references, --anchor, --color, --seed, --threads)", cmd_capture_blender)
    sp.add_argument("blend", help="the .blend file (on storage every worker sees, at the same path)")
    sp.add_argument("--rig", required=True, help="rig preset name or rig JSON file")
    sp.add_argument("--out", required=True, help="capture folder (resumed if it holds the same capture); "
                    "'lfplay pack DIR --out ASSET' reads it")
    sp.add_argument("--blender", default=None, help="Blender executable (default: $LFPLAY_BLENDER or blender on PATH)")
    _cluster_arguments(sp, batch_default=None)

    sp = add("pack", "pack images rendered elsewhere (one per camera and frame) into an asset", cmd_pack)
    sp.add_argument("images", help="folder of images")
    sp.add_argument("--rig", default=None,
                    help="rig preset name or rig JSON file the images were rendered with (not needed for a "
                         "Blender capture folder with capture.json)")
    sp.add_argument("--out", required=True, help="asset folder to write")
    sp.add_argument("--codec", default=None,
                    help="video codec for the colour stream (h264, h265, av1, ffv1); default: PNG atlases")
    sp.add_argument("--crf", type=int, default=None, help="video quality (codec default when omitted)")
    sp.add_argument("--pix-fmt", default=None, help="yuv420p or yuv444p")
    sp.add_argument("--color-encoding", choices=("png", "exr"), default=None, help="atlas files without --codec")
    sp.add_argument("--depth-encoding", choices=("exr", "ffv1"), default="exr",
                    help="float EXR or 16-bit FFV1 video")
    sp.add_argument("--fps", type=float, default=None, help="frame rate (default: the capture's, 24 for plain folders)")
    sp.add_argument("--depth", choices=DEPTH_CHOICES, default="auto", help=DEPTH_HELP)
    sp.add_argument("--force", action="store_true",
                    help="replace --out even when it is not an lfplay asset (never the source)")

    add("scenes", "list the built-in scenes (name, frames, the rig kind that suits it)", cmd_scenes)

    sp = add("import", "import a light field made elsewhere (transforms.json, HCI benchmark, Stanford archive)",
             cmd_import)
    sp.add_argument("format", choices=("transforms", "hci", "stanford", "grid"), help="source format")
    sp.add_argument("src", help="transforms.json (or its folder), HCI scene folder, Stanford archive folder, or a "
                                "folder of RR_CC.png sub-aperture images (grid)")
    sp.add_argument("--out", required=True, help="asset folder to write")
    sp.add_argument("--holdout", action="append", default=None, metavar="CAM",
                    help="keep a camera out as a reference view: grid 'ROW,COL', a camera name, or an index "
                         "written '#N' (a bare number is an index, refused as ambiguous when another camera's name "
                         "ends in it); repeatable; 'none' holds nothing out "
                         "(default: 4,4 for hci, none otherwise)")
    sp.add_argument("--surface", choices=("auto", "plane", "sphere-in", "sphere-out"), default="auto",
                    help="parameterisation surface (transforms only; auto fits plane and sphere)")
    sp.add_argument("--fov", type=float, default=None,
                    help="vertical field of view in degrees (stanford and grid; default 40, an assumption)")
    sp.add_argument("--spacing", type=float, default=None,
                    help="distance between neighbouring cameras in metres (grid only; default 0.01, an assumption)")
    sp.add_argument("--skip-missing", action="store_true",
                    help="transforms only: leave out frames whose image file is missing (and say how many)")
    sp.add_argument("--force", action="store_true",
                    help="replace --out even when it is not an lfplay asset (never the source)")
    sp.add_argument("--depth", choices=DEPTH_CHOICES, default="auto", help=DEPTH_HELP)

    sp = add("info", "describe an asset: rig, cameras, frames, streams, sizes, focus modes", cmd_info)
    sp.add_argument("asset", help="asset folder")

    sp = add("play", "render a camera path or head trace through an asset to a video or PNG frames", cmd_play)
    sp.add_argument("asset", help="asset folder")
    sp.add_argument("--path", required=True, help="keyframe JSON or head-trace CSV (t,x,y,z,qw,qx,qy,qz)")
    sp.add_argument("--out", required=True, help="output .mp4/.mkv/.mov/.webm, or a folder for PNG frames")
    sp.add_argument("--size", default="512x512", help="output size WxH (per eye with --stereo)")
    sp.add_argument("--fps", type=float, default=None, help="output frame rate (default: the asset's)")
    sp.add_argument("--fov", type=float, default=None, help="vertical field of view in degrees (default: the rig's)")
    sp.add_argument("--focus", default="depth", help="'depth', 'plane' or a focus distance from the rig")
    sp.add_argument("--aperture", type=float, default=None,
                    help="aperture radius in world units (default: 1.5 x the rig's camera spacing; depth focus "
                         "with no --exponent either: the radius and exponent chosen for this capture by "
                         "cross-validation on its own cameras)")
    sp.add_argument("--exponent", type=float, default=None,
                    help="aperture weight exponent s of (alpha - |x - c|)^s (default 4, or the chosen one, see --aperture)")
    sp.add_argument("--iterations", type=int, default=DEFAULT_ITERATIONS,
                    help="depth-search iterations (half a disparity march, half bisection)")
    sp.add_argument("--resample", choices=RESAMPLE, default="auto",
                    help="depth mode: how a camera's clean footprint is sampled: 'bicubic' (sharper), 'bilinear' "
                         "(passes less capture noise) or 'auto' (from the capture's estimated noise)")
    sp.add_argument("--stereo", action="store_true", help="render both eyes side by side")
    sp.add_argument("--ipd", type=float, default=0.063, help="interpupillary distance for --stereo")
    sp.add_argument("--temporal", action="store_true",
                    help="depth focus: seed each frame's depth search with the last frame's depth (a Session's "
                         "fast path: every frame fully rendered, no colour reused; about 2x faster where poses are "
                         "close, the frames differing from the full render's mostly at depth edges)")
    sp.add_argument("--force", action="store_true",
                    help="replace --out even when it is not lfplay's own video or frames folder (never the source)")
    sp.add_argument("--device", default="cpu", help=DEVICE_HELP)

    sp = add("eval", "score playback against the asset's reference views: error against run time", cmd_eval)
    sp.add_argument("asset", help="asset folder")
    sp.add_argument("--focus", default="all", help="'depth', 'plane', 'all' or a focus distance from the rig")
    sp.add_argument("--size", default=None,
                    help="render and score at WxH (the references are resampled; default: their own size)")
    sp.add_argument("--json", default=None, help="also write the results as JSON to this file")
    sp.add_argument("--save", default=None, help="folder for the rendered and error images")
    sp.add_argument("--device", default="cpu", help=DEVICE_HELP)

    from lfplay.viewer.command import add_view_command  # issue 15: lfplay view, in lfplay/viewer/

    add_view_command(add, parse_size, Unavailable)
    return p


def main(argv=None) -> int:
    parser = build_parser()
    try:
        args, extra = parser.parse_known_args(argv)
        if getattr(args, "func", None) is None:
            parser.print_help()
            return 2
        if args.func is cmd_capture_blender:  # the rest goes to the Blender script
            return int(args.func(args, extra) or 0)
        if extra:
            parser.parse_args(argv)  # the usual error for unknown arguments
        return int(args.func(args) or 0)
    except UsageError as e:
        _err(str(e))
        return 2
    except Error as e:
        _err(str(e))
        return 2
    except OSError as e:
        _err(f"{e.filename + ': ' if getattr(e, 'filename', None) else ''}{e.strerror or e}")
        return 2
    except Unavailable as e:
        _err(str(e))
        return 1
    except KeyboardInterrupt:
        _err("interrupted")
        return 130
    except SystemExit as e:  # --help / --version
        return e.code if isinstance(e.code, int) else 0
    except Exception as e:  # an internal error: a bug, not bad input
        if os.environ.get("LFPLAY_DEBUG"):
            traceback.print_exc()
        _err(f"internal error: {type(e).__name__}: {e} (set LFPLAY_DEBUG=1 for a traceback)")
        return 1


if __name__ == "__main__":
    sys.exit(main())
