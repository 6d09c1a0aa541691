"""Benchmark: the default focus plane and the default render of depthless captures.

    python -m benchmarks.focus_bench --out DIR [--sets hci,stanford,grid,photos,photos_wide] [--work DIR]

Per data set (each imported without depth, one camera held out as the reference view):
the PSNR of the held-out view played with the asset's defaults (``focus="plane"``), the best
single focus plane (a sweep of planes over the scene's disparity range, refined around the
best: an oracle that looks at the reference), the nearest capture camera's image reprojected
through the default focus surface, and the nearest photo shown as it is. PSNR in dB over the
view without a border of 1/32 of its size. Writes ``DIR/focus.json`` and prints a table.

The photo sets are the path tracer's pictures of one object from scattered cameras, written as
a transforms.json with images and imported as photos are (no depth): ``photos`` a cap of
cameras in front of it, ``photos_wide`` fewer cameras spread around it (a phone walked around
an object: a wide baseline, where the aperture blend ghosts).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

if __package__ in (None, ""):
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
    __package__ = "benchmarks"

REPO = Path(__file__).resolve().parents[1]
# the wide-baseline photo set: the ``object`` scene from this many cameras within +- these
# azimuths and elevations (radians) at this distance, this many pixels square
WIDE_CAMERAS, WIDE_AZIMUTH, WIDE_ELEVATION, WIDE_DISTANCE, WIDE_RES = 48, 1.4, 0.4, 2.0, 128
DATA = REPO.parent / "shared" / "data"


def psnr(a, b, border):
    from lfplay.eval.metrics import psnr as p

    return p(np.clip(a, 0, 1), b, border)


def nearest_reprojected(asset, ref, focus: float):
    """(reprojected, raw) image of the capture camera nearest the reference's centre: its image
    sampled where the reference's rays meet the focus plane, and the photo as it is."""
    from lfplay.reference.common import bilinear

    pos = np.array([c.pose.position for c in asset.cameras])
    j = int(np.argmin(np.linalg.norm(pos - ref.camera.pose.position, axis=1)))
    img = asset.load_color(0)[j]
    s = asset.surface
    o, d = ref.camera.rays()
    if s.kind == "plane":
        n = s.normal
        plane_o = s.origin - n * focus
        t = ((plane_o - o) @ n) / (d @ n)
    else:  # the concentric focus sphere as the sphere kernels meet it (the point at that distance on a miss)
        from lfplay.reference.sphere import ray_sphere

        inward = s.facing == "in"
        fr = max(s.radius - focus, 0.01 * s.radius) if inward else s.radius + focus
        t0, t1, hit = ray_sphere(o, d, s.center, fr)
        t = np.where(hit, t0 if inward else t1, focus)
    p = o + d * t[..., None]
    uv, z = asset.cameras[j].project(p)
    h, w = img.shape[:2]
    rep = bilinear(img, np.clip(uv[..., 0], 0, w).ravel(), np.clip(uv[..., 1], 0, h).ravel())
    rep = np.asarray(rep, np.float32).reshape(ref.camera.intrinsics.height, ref.camera.intrinsics.width, 3)
    return rep, img


def best_plane(player, ref, gt, border, near, far, planes=32):
    """The best single focus plane for the reference (coarse to fine in inverse distance)."""
    k = ref.camera.intrinsics

    def score(f):
        return psnr(player.render(ref.camera.pose, intrinsics=k, focus=float(f)).rgb, gt, border)

    inv = np.linspace(1.0 / far, 1.0 / near, planes)
    sc = [score(1 / x) for x in inv]
    best = int(np.argmax(sc))
    step = inv[1] - inv[0]
    bi, bs = inv[best], sc[best]
    for _ in range(3):
        cand = np.linspace(max(bi - step, 1.0 / far * 0.5), bi + step, 9)
        s2 = [score(1 / x) for x in cand]
        m = int(np.argmax(s2))
        if s2[m] > bs:
            bi, bs = cand[m], s2[m]
        step = cand[1] - cand[0]
    return 1.0 / bi, bs


def measure(name, asset_path, bracket, log):
    import lfplay
    from lfplay.asset.reader import read_asset

    a = read_asset(asset_path)
    player = lfplay.open(asset_path)
    ref = a.references[0]
    gt = ref.load()
    border = max(1, min(gt.shape[:2]) // 32)
    t0 = time.perf_counter()
    fd = player.focus_distance
    t_open = time.perf_counter() - t0
    frame = player.render(ref.camera.pose, intrinsics=ref.camera.intrinsics, focus="plane")
    p_def = psnr(frame.rgb, gt, border)
    near, far = bracket
    fb, p_best = best_plane(player, ref, gt, border, near, far)
    rep, raw = nearest_reprojected(a, ref, fd)
    p_rep = psnr(rep, gt, border)
    p_raw = psnr(raw, gt, border) if raw.shape == gt.shape else float("nan")
    src = a.manifest.get("focus", {}).get("method") if isinstance(a.manifest.get("focus"), dict) else "manifest focus_distance"
    row = {"set": name, "focus_default": fd, "focus_source": src, "psnr_default": p_def, "focus_best": fb,
           "psnr_best_plane": p_best, "psnr_nearest_reprojected": p_rep, "psnr_nearest_photo": p_raw,
           "focus_seconds": t_open}
    log(f"{name:24s} default {fd:.4g} {p_def:6.2f} dB | best plane {fb:.4g} {p_best:6.2f} dB | "
        f"nearest reprojected {p_rep:6.2f} dB, photo {p_raw:6.2f} dB ({src})")
    return row


def grid_from_hci(src: Path, dst: Path) -> Path:
    """An HCI scene's 9x9 views as a plain RR_CC.png grid (a Lytro-style sub-aperture folder)."""
    import shutil

    dst.mkdir(parents=True, exist_ok=True)
    for i in range(81):
        f = dst / f"{i // 9:02d}_{i % 9:02d}.png"
        if not f.exists():
            shutil.copy(src / f"input_Cam{i:03d}.png", f)
    return dst


def photo_set(dst: Path, n: int = 24, res: int = 96, spp: int = 16, seed: int = 3, azimuth: float = 0.45,
              elevation: float = 0.25, central_first: bool = False, scene: str = "occlusion",
              distance: float = 3.0) -> Path:
    """A small transforms.json photo set from the path tracer: ``n`` cameras scattered over a
    cap in front of built-in ``scene`` (azimuths and elevations uniform within +-``azimuth``,
    +-``elevation`` radians; distances within 10 % of ``distance``), looking at its centre,
    plus the frames written as PNG (no depth). ``central_first``: the camera nearest the cap's
    centre is named p00 (the one the benchmark holds out: a view inside the set, as a
    validation photo is, rather than at its edge)."""
    from lfplay.asset.images import write_png
    from lfplay.capture import scenes
    from lfplay.geometry.camera import Camera, Intrinsics
    from lfplay.geometry.pose import Pose

    js = dst / "transforms.json"
    if js.is_file():
        return js
    rng = np.random.default_rng(seed)
    k = Intrinsics.from_fov(res, res, 40.0)
    cams = []
    for i in range(n):
        az, el = rng.uniform(-azimuth, azimuth), rng.uniform(-elevation, elevation)
        r = distance * (1.0 + rng.uniform(-0.1, 0.1))
        p = r * np.array([math.sin(az) * math.cos(el), math.sin(el), math.cos(az) * math.cos(el)])
        cams.append((abs(az) / azimuth + abs(el) / elevation, p))
    if central_first:
        cams.sort(key=lambda c: c[0])
    cams = [Camera(Pose.look_at(p, (0, 0, 0), (0, 1, 0)), k, f"p{i:02d}") for i, (_, p) in enumerate(cams)]
    sc = scenes.get(scene)
    (dst / "images").mkdir(parents=True, exist_ok=True)
    frames = []
    for cam in cams:
        rgb = scenes.render(sc, cam, spp=spp)
        rgb = rgb[0] if isinstance(rgb, tuple) else rgb
        write_png(dst / "images" / f"{cam.name}.png", np.clip(rgb, 0, 1))
        frames.append({"file_path": f"images/{cam.name}.png", "transform_matrix": cam.pose.matrix().tolist()})
    js.write_text(json.dumps({"fl_x": k.fx, "fl_y": k.fy, "cx": k.cx, "cy": k.cy, "w": res, "h": res,
                              "frames": frames}))
    return js


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", required=True)
    ap.add_argument("--work", default=None, help="folder for the imported assets (default: OUT/assets)")
    ap.add_argument("--sets", default="hci,stanford,grid,photos,photos_wide")
    ap.add_argument("--reimport", action="store_true")
    ap.add_argument("--no-tune", action="store_true", help="keep the importers' own default focus")
    a = ap.parse_args(argv)
    from lfplay.importers import import_light_field
    from lfplay.importers.hci import hci_bracket, read_hci_config

    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    work = Path(a.work) if a.work else out / "assets"
    work.mkdir(parents=True, exist_ok=True)
    sets = a.sets.split(",")
    rows = []

    def log(s):
        print(s, flush=True)

    def imported(name, fmt, src, holdout, **kw):
        dst = work / f"{name}.lf"
        if a.reimport or not (dst / "lightfield.json").is_file():
            t0 = time.perf_counter()
            import_light_field(fmt, src, dst, holdout, depth="none", **kw)
            log(f"  imported {name} in {time.perf_counter() - t0:.1f} s")
            if not a.no_tune:  # as lfplay import does
                from lfplay.playback.player import tune_focus

                t0 = time.perf_counter()
                rec = tune_focus(dst)
                log(f"  tuned {name}: {len(rec['candidates'])} planes in {time.perf_counter() - t0:.1f} s")
        return dst

    for scene in ("antinous", "backgammon"):
        if "hci" in sets:
            sc = read_hci_config(DATA / "hci" / scene)
            rows.append(measure(f"hci/{scene}", imported(f"hci_{scene}", "hci", DATA / "hci" / scene, ("4,4",)),
                                hci_bracket(sc), log))
        if "grid" in sets:
            g = grid_from_hci(DATA / "hci" / scene, work / f"grid_src_{scene}")
            p = imported(f"grid_{scene}", "grid", g, ("4,4",))
            from lfplay.asset.reader import read_asset

            sp = read_asset(p).rig_spec["spacing"][0]
            k = read_asset(p).cameras[0].intrinsics
            rows.append(measure(f"grid/{scene}", p, (k.fx * sp / (0.25 * k.width), k.fx * sp / 0.2), log))
    if "stanford" in sets:
        p = imported("stanford", "stanford", DATA / "stanford_lego_knights", ("8,8",))
        from lfplay.asset.reader import read_asset

        k = read_asset(p).cameras[0].intrinsics
        sp = read_asset(p).rig_spec["spacing"][0]
        rows.append(measure("stanford/lego_knights", p, (k.fx * sp / (0.25 * k.width), k.fx * sp / 0.2), log))
    if "photos" in sets:
        js = photo_set(work / "photos_src")
        p = imported("photos", "transforms", js, ("p00",))
        rows.append(measure("photos/occlusion (synthetic)", p, (0.5, 30.0), log))
    if "photos_wide" in sets:
        js = photo_set(work / "photos_wide_src", n=WIDE_CAMERAS, res=WIDE_RES, azimuth=WIDE_AZIMUTH,
                       elevation=WIDE_ELEVATION, central_first=True, scene="object", distance=WIDE_DISTANCE)
        p = imported("photos_wide", "transforms", js, ("p00",))
        rows.append(measure("photos/object wide (synthetic)", p, (0.3, 10.0), log))
    (out / "focus.json").write_text(json.dumps(rows, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
