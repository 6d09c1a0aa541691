"""``--depth estimate`` on the HCI benchmark: the estimate's metrics and the playback it gives.

    python -m benchmarks.depth_estimate [--scenes antinous backgammon] [--factor 1] [--out DIR]

Per scene (ground truth ignored by the estimate):

1. metrics: the centre camera's estimate with all 81 views as inputs (what ``lfplay import
   hci --holdout none --depth estimate`` stores for the centre), MSE x 100 and BadPix 0.07
   against ``gt_disp_lowres.pfm`` (``lfplay.eval.depth_metrics``);
2. playback: ``import hci --holdout 4,4 --depth estimate``, then the held-out centre played
   with depth-based focusing, against the best single focus plane (a sweep of 41 planes
   across the scene's disparity range, aperture 1.01 and 1.5 camera spacings).

3. speed (``--speed``): ``estimate_depth`` over the 80 kept cameras (each camera after the
   first seeded by its estimated neighbours, a band of planes around the seed) against the
   full sweep per camera (``EstimateSettings(propagate=False)``: no priors, no
   band), timed on ``--sample`` cameras and scaled to 80 (its cost is the same for every
   camera), alternating the two in ``--rounds`` rounds in one process (a shared machine's
   noise falls on both alike); printed as seconds and the ratio. Accuracy of the seeded band
   at the centre camera: its estimate from its two nearest cameras' full-sweep depth
   (``estimate_from_neighbours``), MSE x 100 and BadPix 0.07 beside the full sweep's.

``--factor N`` runs on the scene downscaled N times (the tests use it); numbers at
``--factor 1`` are the full-resolution ones the report quotes.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
DATA = Path(os.environ.get("LFPLAY_SHARED_DATA") or REPO.parent / "shared" / "data") / "hci"


def psnr(a, b, border):
    a, b = np.asarray(a, np.float64)[border:-border, border:-border], np.asarray(b, np.float64)[border:-border, border:-border]
    return float(10 * np.log10(1.0 / np.mean((a - b) ** 2)))


def scene_folder(scene: str, factor: int, work: Path) -> Path:
    src = DATA / scene
    if factor == 1:
        return src
    sys.path.insert(0, str(REPO / "tests"))
    from hci_small import downscale_hci

    return downscale_hci(src, work / f"{scene}_x{factor}", factor)


def metrics(src: Path, settings=None) -> dict:
    from lfplay.asset.images import read_image
    from lfplay.depth.estimate import estimate_camera
    from lfplay.eval.depth_metrics import hci_metrics
    from lfplay.importers.common import read_pfm
    from lfplay.importers.hci import hci_bracket, read_hci_config

    sc = read_hci_config(src)
    cams = sc.cameras()
    imgs = [read_image(src / f"input_Cam{i:03d}.png") for i in range(len(cams))]
    near, far = hci_bracket(sc)
    c = sc.centre[0] * sc.nx + sc.centre[1]
    t0 = time.perf_counter()
    z = estimate_camera(c, cams, imgs, near, far, settings)
    sec = time.perf_counter() - t0
    m = hci_metrics(sc.disparity_from_depth(z), read_pfm(src / "gt_disp_lowres.pfm"))
    m["seconds"] = sec
    return m


def playback(src: Path, out: Path, settings=None) -> dict:
    import lfplay
    from lfplay.asset.reader import read_asset
    from lfplay.importers.hci import hci_bracket, import_hci, read_hci_config

    t0 = time.perf_counter()
    rep = import_hci(src, out, ("4,4",), depth="estimate")
    t_import = time.perf_counter() - t0
    a = read_asset(out)
    ref = a.references[0]
    gt = ref.load()
    sc = read_hci_config(src)
    b = sc.baseline
    border = max(2, round(16 * sc.width / 512))
    player = lfplay.open(out)
    kw = dict(intrinsics=ref.camera.intrinsics, aperture_exponent=4.0, iterations=16)
    depth = player.render(ref.camera.pose, focus="depth", aperture_radius=1.5 * b, **kw)
    near, far = hci_bracket(sc, 0.0)
    planes = {}
    for z in 1.0 / np.linspace(1.0 / far, 1.0 / near, 41):
        for ap in (1.01, 1.5):
            f = player.render(ref.camera.pose, focus=float(z), aperture_radius=ap * b, **kw)
            planes[(float(z), ap)] = psnr(f.rgb, gt, border)
    (zb, apb), best = max(planes.items(), key=lambda kv: kv[1])
    default = player.render(ref.camera.pose, focus="plane", aperture_radius=1.01 * b, **kw)
    return {"depth_psnr": psnr(depth.rgb, gt, border), "best_plane_psnr": best, "best_plane": zb,
            "best_plane_aperture": apb, "default_plane_psnr": psnr(default.rgb, gt, border),
            "default_focus": player.focus_distance, "import_seconds": t_import,
            "estimate_seconds": (rep.estimate or {}).get("seconds"), "finite": bool(np.isfinite(depth.rgb).all())}


def speed(src: Path, rounds: int = 2, sample: int = 4) -> dict:
    from lfplay.asset.images import read_image
    from lfplay.depth.estimate import estimate_camera, estimate_depth
    from lfplay.depth.propagate import estimate_from_neighbours
    from lfplay.depth.settings import EstimateSettings
    from lfplay.eval.depth_metrics import hci_metrics
    from lfplay.importers.common import read_pfm
    from lfplay.importers.hci import hci_bracket, read_hci_config

    sc = read_hci_config(src)
    cams = sc.cameras()
    imgs = [read_image(src / f"input_Cam{i:03d}.png") for i in range(len(cams))]
    near, far = hci_bracket(sc)
    c = sc.centre[0] * sc.nx + sc.centre[1]
    keep = [i for i in range(len(cams)) if i != c]
    kc, ki = [cams[i] for i in keep], [imgs[i] for i in keep]
    old = EstimateSettings(propagate=False)
    picks = [int(round(x)) for x in np.linspace(0, len(keep) - 1, sample)]
    estimate_depth(kc, ki, near, far, which=picks[:2])  # compile, warm caches
    t_new, t_old = [], []
    for _ in range(rounds):
        t0 = time.perf_counter()
        estimate_depth(kc, ki, near, far)
        t_new.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        estimate_depth(kc, ki, near, far, old, which=picks)
        t_old.append((time.perf_counter() - t0) * len(keep) / len(picks))
    gt = read_pfm(src / "gt_disp_lowres.pfm")
    full = {j: estimate_camera(j, cams, imgs, near, far) for j in (c - 1, c - sc.nx)}
    band = estimate_from_neighbours(c, cams, imgs, full, near, far)
    centre = estimate_camera(c, cams, imgs, near, far)
    mb = hci_metrics(sc.disparity_from_depth(band), gt)
    mf = hci_metrics(sc.disparity_from_depth(centre), gt)
    return {"cameras": len(keep), "new_seconds": min(t_new), "old_seconds": min(t_old),
            "speedup": min(t_old) / min(t_new), "band_centre": {k: mb[k] for k in ("mse_x100", "badpix_007")},
            "full_centre": {k: mf[k] for k in ("mse_x100", "badpix_007")}}


def read_hci_size(src: Path) -> list[int]:
    from lfplay.importers.hci import read_hci_config

    sc = read_hci_config(src)
    return [sc.width, sc.height]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scenes", nargs="+", default=["antinous", "backgammon"])
    ap.add_argument("--factor", type=int, default=1)
    ap.add_argument("--out", default="benchmarks/out/depth_estimate")
    ap.add_argument("--skip-playback", action="store_true")
    ap.add_argument("--skip-metrics", action="store_true")
    ap.add_argument("--speed", action="store_true", help="time the seeded band against the full sweep per camera")
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--sample", type=int, default=4)
    a = ap.parse_args(argv)
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    res = {}
    for scene in a.scenes:
        src = scene_folder(scene, a.factor, out / "scenes")
        r = {"factor": a.factor, "tile": read_hci_size(src)}
        if not a.skip_metrics:
            r["metrics"] = metrics(src)
            print(scene, "metrics", json.dumps(r["metrics"]), flush=True)
        if a.speed:
            r["speed"] = speed(src, a.rounds, a.sample)
            print(scene, "speed", json.dumps(r["speed"]), flush=True)
        if not a.skip_playback:
            r["playback"] = playback(src, out / f"{scene}_x{a.factor}.lf")
            print(scene, "playback", json.dumps(r["playback"]), flush=True)
        res[scene] = r
    (out / f"summary_x{a.factor}.json").write_text(json.dumps(res, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
