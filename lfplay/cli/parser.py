"""The ``lfplay`` argument parser: every command, its options and their defaults.

Building it imports no Warp and no PyAV (``lfplay --help`` stays quick): the command bodies
(``lfplay.cli.commands``) import what they need when they run."""

from __future__ import annotations

import argparse

from lfplay.cli import commands
from lfplay.cli.common import DEVICE_HELP, MAX_PIXELS_HELP, PROG, Formatter, Parser, Unavailable, parse_size
from lfplay.cli.info import cmd_info

DEPTH_CHOICES = ("auto", "estimate", "none")
DEPTH_HELP = ("auto: the data's own depth; on import, where it has none, estimated when that is predicted quick "
              "here and the views overlap (else the report says what 'estimate' would take); none: drop it; "
              "estimate: per-camera depth estimated from the views (plane sweep over each camera's neighbours)")


def _cluster_arguments(sp, batch_default=1) -> None:
    sp.add_argument("--workers", type=int, default=None,
                    help="render on a local Dask cluster of N single-threaded worker processes "
                         "(needs the cluster extra: pip install 'lfplay[cluster]')")
    sp.add_argument("--scheduler", default=None, help="render on the running Dask cluster at this address "
                    "(tcp://HOST:8786) instead")
    sp.add_argument("--batch", type=int, default=batch_default,
                    help="views per cluster task" + ("" if batch_default else " (default: about 4 tasks per worker)"))


def build_parser() -> argparse.ArgumentParser:
    from lfplay.playback.settings import RESAMPLE  # numpy only: no Warp at parse time

    p = Parser(prog=PROG, formatter_class=Formatter,
                description="Light-field playback: capture a scene through a camera rig, import light fields "
                            "made elsewhere, and play them back from any head pose.")
    from lfplay import __version__

    p.add_argument("--version", action="version", version=f"{PROG} {__version__}")
    sub = p.add_subparsers(dest="command", metavar="COMMAND", parser_class=Parser)

    def add(name, help_, fn):
        sp = sub.add_parser(name, help=help_, description=help_, formatter_class=Formatter)
        sp.set_defaults(func=fn)
        return sp

    c = commands

    sp = add("demo", "render the built-in demo: capture a small scene, play it back, write a video", c.cmd_demo)
    sp.add_argument("--out", default="lfplay-demo", help="output folder")
    sp.add_argument("--frames", type=int, default=None, help="frames of the playback path (default: the demo's own)")
    sp.add_argument("--spp", type=int, default=None, help="path-tracer samples per pixel (default: the demo's own)")
    sp.add_argument("--size", type=int, default=None, help="playback size in pixels, square (default: the demo's own)")
    sp.add_argument("--scene", default=None, help="built-in scene to capture (default: the demo's own)")
    sp.add_argument("--composite", action="store_true",
                    help="also throw a ball into the scene: collisions, probe lighting, depth compositing (composite.mp4)")
    sp.add_argument("--device", default="cpu", help=DEVICE_HELP)

    sp = add("warmup", "compile every Warp kernel ahead (first run only; kept in Warp's kernel cache, "
             "WARP_CACHE_PATH where set), so that no later command stalls on a compile", c.cmd_warmup)
    sp.add_argument("--device", default="cpu", help=DEVICE_HELP)

    sp = add("capture", "path-trace a built-in scene through a rig into an asset", c.cmd_capture)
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
             "--references, --anchor, --color, --seed, --threads)", c.cmd_capture_blender)
    sp.add_argument("blend", help="the .blend file (on storage every worker sees, at the same path)")
    sp.add_argument("--rig", required=True, help="rig preset name or rig JSON file")
    sp.add_argument("--out", required=True, help="capture folder (resumed if it holds the same capture); "
                    "'lfplay pack DIR --out ASSET' reads it")
    sp.add_argument("--blender", default=None, help="Blender executable (default: $LFPLAY_BLENDER or blender on PATH)")
    _cluster_arguments(sp, batch_default=None)

    sp = add("pack", "pack images rendered elsewhere (one per camera and frame) into an asset", c.cmd_pack)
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
    sp.add_argument("--level", default=None, metavar="LEVEL",
                    help="with --codec: the decoder level every stream must fit, h264-4.1, h264-5.1 (default), "
                         "h264-6.2 or none, or a number of pixels per stream; a rig whose atlas does not fit is "
                         "written as camera groups (docs/large-rigs.md)")
    sp.add_argument("--group-side", type=int, default=None, metavar="N",
                    help="with --codec: camera groups of N x N cameras (planar grids; at most N*N cameras "
                         "otherwise), whatever the level")
    sp.add_argument("--fps", type=float, default=None, help="frame rate (default: the capture's, 24 for plain folders)")
    sp.add_argument("--depth", choices=DEPTH_CHOICES, default="auto", help=DEPTH_HELP)
    sp.add_argument("--force", action="store_true",
                    help="replace --out even when it is not an lfplay asset (never the source)")

    add("scenes", "list the built-in scenes (name, frames, the rig kind that suits it)", c.cmd_scenes)

    sp = add("import", "import a light field made elsewhere (transforms.json, HCI benchmark, Stanford archive)",
             c.cmd_import)
    sp.add_argument("format", choices=("transforms", "hci", "stanford", "grid"), help="source format")
    sp.add_argument("src", help="transforms.json (or its folder), HCI scene folder, Stanford archive folder, or a "
                                "folder of RR_CC.png sub-aperture images or of n x n views numbered row by row (grid)")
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

    sp = add("tune", "choose the asset's default focus plane again by cross-validation on its own cameras "
             "(print each candidate's score, store the choice in the asset)", c.cmd_tune)
    sp.add_argument("asset", help="asset folder")
    sp.add_argument("--device", default="cpu", help=DEVICE_HELP)

    sp = add("play", "render a camera path or head trace through an asset to a video or PNG frames", c.cmd_play)
    sp.add_argument("asset", help="asset folder")
    sp.add_argument("--path", required=True, help="keyframe JSON or head-trace CSV (t,x,y,z,qw,qx,qy,qz)")
    sp.add_argument("--out", required=True, help="output .mp4/.mkv/.mov/.webm, or a folder for PNG frames")
    sp.add_argument("--size", default="512x512", help="output size WxH (per eye with --stereo)")
    sp.add_argument("--fps", type=float, default=None, help="output frame rate (default: the asset's)")
    sp.add_argument("--fov", type=float, default=None, help="vertical field of view in degrees (default: the rig's)")
    sp.add_argument("--focus", default=None, help="'depth', 'plane' or a focus distance from the rig (default: depth "
                    "where the asset has depth, else the focus plane, said on stderr)")
    sp.add_argument("--aperture", type=float, default=None,
                    help="aperture radius in world units (default: 1.5 x the rig's camera spacing; depth focus "
                         "with no --exponent either: the radius and exponent chosen for this capture by "
                         "cross-validation on its own cameras)")
    sp.add_argument("--exponent", type=float, default=None,
                    help="aperture weight exponent s of (alpha - |x - c|)^s (default 4, or the chosen one, see --aperture)")
    sp.add_argument("--iterations", type=int, default=None,
                    help="depth-search iterations, half a disparity march, half bisection (default: the player's "
                         "own, lfplay.playback.settings.DEFAULT_ITERATIONS)")
    sp.add_argument("--resample", choices=RESAMPLE, default="auto",
                    help="depth mode: how a camera's clean footprint is sampled: 'bicubic' (sharper), 'bilinear' "
                         "(passes less capture noise) or 'auto' (from the capture's estimated noise)")
    sp.add_argument("--stereo", action="store_true", help="render both eyes side by side")
    sp.add_argument("--ipd", type=float, default=0.063, help="interpupillary distance for --stereo")
    sp.add_argument("--temporal", action="store_true",
                    help="depth focus: seed each frame's depth search with the last frame's depth: the default, so "
                         "this flag changes nothing (accepted so that older command lines run)")
    sp.add_argument("--full-search", action="store_true",
                    help="depth focus: search every pixel's depth in full on every frame instead of seeding it "
                         "with the last frame's depth (the default, a Session's fast path: every frame fully "
                         "rendered, no colour reused, the frames differing from the full search's mostly at "
                         "depth edges)")
    sp.add_argument("--force", action="store_true",
                    help="replace --out even when it is not lfplay's own video or frames folder (never the source)")
    sp.add_argument("--max-pixels", type=int, default=None, help=MAX_PIXELS_HELP)
    sp.add_argument("--device", default="cpu", help=DEVICE_HELP)

    sp = add("eval", "score playback against the asset's reference views: error against run time", c.cmd_eval)
    sp.add_argument("asset", help="asset folder")
    sp.add_argument("--focus", default="all", help="'depth', 'plane', 'all' or a focus distance from the rig")
    sp.add_argument("--size", default=None,
                    help="render and score at WxH (the references are resampled; default: their own size)")
    sp.add_argument("--json", default=None, help="also write the results as JSON to this file (a new file, or "
                    "one lfplay eval wrote; another file only with --force)")
    sp.add_argument("--save", default=None, help="folder for the rendered images (a new or empty folder, or one "
                    "lfplay wrote; another folder only with --force)")
    sp.add_argument("--force", action="store_true",
                    help="let --json and --save replace what lfplay did not write (never inside an asset or the source)")
    sp.add_argument("--max-pixels", type=int, default=None, help=MAX_PIXELS_HELP)
    sp.add_argument("--device", default="cpu", help=DEVICE_HELP)

    from lfplay.viewer.command import add_view_command  # lfplay view, in lfplay/viewer/

    add_view_command(add, parse_size, Unavailable)
    return p
