"""Benchmark section ``corpus``: playback of the Blender test corpus against Cycles' own renders.

    python -m benchmarks.corpus_bench --out DIR [--scenes all|tuning|held-out|NAME,...] [--maps N]

Per corpus scene (``benchmarks/corpus``; the tuning, held-out and night scenes, ``corpus.NIGHT``,
in tables of their own) and per reference-view kind (inside, between, front,
behind, edge), four rows: lfplay depth-based playback (the Player's defaults), lfplay's best
single focus plane (the best of a sweep of focus distances, chosen per view against the
reference: an oracle for that mode), the seed's algorithm (``benchmarks/seed_baseline.py``,
frozen NumPy) and the nearest capture camera shown as is (turned to the view). PSNR in dB
against the 128-spp Cycles reference, and ms per frame (median; lfplay is Warp on the CPU,
the seed baseline is NumPy, so compare its ms only with itself). Noise floor per scene:
PSNR between the reference and a second render of the same view with another seed at
capture samples ("32 spp floor": what a perfect reconstruction from the captures would
score) and at reference samples ("ref vs ref").

Error attribution (lfplay depth mode): the share of the squared error in pixels no camera
covered (coverage 0), on depth edges of the reference (either side of a > 10 % jump,
sky borders included), in the open sky, where the found depth is off by more than 5 %, and
the rest (resampling, blend weights, noise, view-dependent shading). Error maps for ``--maps`` views per scene go
to ``DIR/corpus_maps/``.

Writes ``DIR/corpus.json`` and ``DIR/corpus.md``; ``run.py --only corpus`` runs the same code.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

if __package__ in (None, ""):
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
    __package__ = "benchmarks"

from benchmarks import seed_baseline as SB  # noqa: E402
from benchmarks.corpus import corpus as CORPUS  # noqa: E402

METHODS = ("lfplay_depth", "lfplay_plane_best", "seed", "nearest")
LABELS = {"lfplay_depth": "lfplay depth", "lfplay_plane_best": "lfplay best focus plane", "seed": "seed (NumPy)",
          "nearest": "nearest camera"}
KINDS = CORPUS.KINDS


def seed_rig(asset, colour, depth) -> SB.SeedRig:
    s = asset.surface
    if s.kind == "plane":
        surf = {"kind": "plane", "origin": s.origin, "normal": s.normal, "u_axis": s.u_axis, "v_axis": s.v_axis}
    else:
        surf = {"kind": "sphere", "center": s.center, "radius": float(s.radius), "facing": s.facing}
    cams = asset.cameras
    return SB.SeedRig.from_arrays([c.pose.position for c in cams], [c.pose.rotation for c in cams],
                                  [[c.intrinsics.fx, c.intrinsics.fy, c.intrinsics.cx, c.intrinsics.cy] for c in cams],
                                  colour, depth, surf)


def _median_ms(fn, repeats):
    out, times = None, []
    for _ in range(max(1, repeats)):
        t0 = time.perf_counter()
        out = fn()
        times.append((time.perf_counter() - t0) * 1e3)
    return out, float(np.median(times))


def _read_png(path):
    import imageio.v3 as iio

    return iio.imread(path)[..., :3].astype(np.float32) / 255.0


def ray_distance(z, k):
    """z-depth map (H, W) -> distance along each pixel's ray."""
    h, w = z.shape
    u, v = np.meshgrid(np.arange(w) + 0.5, np.arange(h) + 0.5)
    x, y = (u - k.cx) / k.fx, (v - k.cy) / k.fy
    return z * np.sqrt(1 + x * x + y * y)


def depth_edges(t):
    """Pixels on either side of a > 10 % jump of the reference depth between 4-neighbours
    (sky counts as far)."""
    tt = np.where(np.isfinite(t), t, 1e6)
    e = np.zeros(t.shape, bool)
    for ax in (0, 1):
        a, b = np.take(tt, range(tt.shape[ax] - 1), ax), np.take(tt, range(1, tt.shape[ax]), ax)
        j = np.abs(a - b) > 0.1 * np.minimum(a, b)
        pad = [(0, 0), (0, 0)]
        pad[ax] = (0, 1)
        e |= np.pad(j, pad)
        pad[ax] = (1, 0)
        e |= np.pad(j, pad)
    return e


def attribute(err2, ref_t, frame_t, coverage, seed_err2=None):
    """Shares of the squared error (and of the pixels) per cause; disjoint, first match wins:
    uncovered (coverage 0), depth edge (either side of a > 10 % jump of the reference depth,
    sky borders included: mixed pixels), sky (the rest of the background), depth off (found
    depth > 5 % from the reference's), rest."""
    uncovered = coverage <= 0
    edge = ~uncovered & depth_edges(ref_t)
    sky = ~uncovered & ~edge & ~np.isfinite(ref_t)
    with np.errstate(invalid="ignore", divide="ignore"):
        wrong = ~uncovered & ~edge & ~sky & (np.abs(frame_t - ref_t) > 0.05 * ref_t)
    rest = ~(sky | uncovered | wrong | edge)
    tot = float(err2.sum()) or 1.0
    out = {}
    for name, m in (("uncovered", uncovered), ("depth_edge", edge), ("sky", sky), ("depth_off", wrong), ("rest", rest)):
        out[name] = {"err_share": round(float(err2[m].sum()) / tot, 3), "px_share": round(float(m.mean()), 3)}
        if seed_err2 is not None and m.any():  # the seed's mean squared error on the same pixels, over lfplay's
            out[name]["seed_mse_ratio"] = round(float(seed_err2[m].mean()) / max(float(err2[m].mean()), 1e-12), 3)
    return out


def _heat(e, scale=4.0):
    """|error| (H, W) -> RGB heat map (black 0 .. red .. yellow .. white at 1/scale)."""
    x = np.clip(e * scale, 0, 1)
    return np.stack([np.clip(3 * x, 0, 1), np.clip(3 * x - 1, 0, 1), np.clip(3 * x - 2, 0, 1)], -1)


def _montage(tiles, up=2):
    row = np.concatenate([np.pad(t, ((2, 2), (2, 2), (0, 0)), constant_values=1.0) for t in tiles], axis=1)
    return np.repeat(np.repeat(row, up, 0), up, 1)


def scene_rows(folder: Path, log=print, maps: int = 3, map_dir: Path | None = None, repeats: int = 3,
               planes: int = 14) -> dict:
    import lfplay
    from lfplay.asset.images import write_png
    from lfplay.eval.metrics import psnr
    from lfplay.capture.pack import read_depth

    folder = Path(folder)
    info = json.loads((folder / "build.json").read_text())
    kinds = CORPUS.reference_kinds(folder)
    player = lfplay.open(folder / "asset")
    asset = player.asset
    colour, depth = asset.load_color(0), asset.load_depth(0)
    rig = seed_rig(asset, colour, depth)
    near, far = asset.depth_range
    focus_sweep = np.geomspace(max(near, 1e-3), far, planes)
    cap = folder / "capture"
    views, floors = [], []
    want_maps = set()
    # the error maps: one inside/between, one front/behind, one edge view
    for group in (("inside", "between"), ("front", "behind"), ("edge",)):
        for r in asset.references:
            if kinds.get(r.name, {}).get("kind") in group:
                want_maps.add(r.name)
                break
    want_maps = set(list(want_maps)[:maps]) if maps < 3 else want_maps
    if maps >= len(asset.references):
        want_maps = {r.name for r in asset.references}
    for ref in asset.references:
        meta = kinds.get(ref.name, {"kind": "inside", "noise": []})
        gt = ref.load()
        cam = ref.camera
        k = cam.intrinsics
        pose = cam.pose
        rot = pose.rotation
        row = {"view": ref.name, "kind": meta["kind"]}
        # noise floor of this view
        for e in meta.get("noise", []):
            p = cap / e["color"]
            if p.is_file():
                key = "floor_capture_spp" if e["samples"] == info["samples"] else "floor_ref_vs_ref"
                row[key] = round(psnr(_read_png(p), gt), 3)
        kw = dict(intrinsics=k)
        player.render(pose, focus="depth", **kw)  # warm-up (compile, upload)
        fr, ms = _median_ms(lambda: player.render(pose, focus="depth", **kw), repeats)
        row["lfplay_depth"] = {"psnr": round(psnr(fr.rgb, gt), 3), "ms": round(ms, 2),
                               "black_px": round(float((fr.coverage <= 0).mean()), 4)}
        best = None
        for f in focus_sweep:
            fp = player.render(pose, focus=float(f), **kw)
            q = psnr(fp.rgb, gt)
            if best is None or q > best[0]:
                best = (q, float(f), fp)
        _, ms_p = _median_ms(lambda: player.render(pose, focus=best[1], **kw), repeats)
        row["lfplay_plane_best"] = {"psnr": round(best[0], 3), "ms": round(ms_p, 2), "focus": round(best[1], 4)}
        kv = (k.fx, k.fy, k.cx, k.cy)
        (srgb, smask), ms_s = _median_ms(lambda: SB.render(rig, pose.position, rot, kv, k.width, k.height, near=near,
                                                           far=far), 1)
        row["seed"] = {"psnr": round(psnr(srgb, gt), 3), "ms": round(ms_s, 1),
                       "fallback_px": round(float(smask["fallback"].mean()), 4),
                       "clamped_px": round(float(smask["clamped"].mean()), 4)}
        (nrgb, ncam), ms_n = _median_ms(lambda: SB.nearest_camera(rig, pose.position, rot, kv, k.width, k.height), 1)
        row["nearest"] = {"psnr": round(psnr(nrgb, gt), 3), "ms": round(ms_n, 1)}
        # where lfplay's error is
        ref_t = ray_distance(read_depth(cap / "references" / f"{ref.name}.exr"), k)
        err2 = ((fr.rgb.astype(np.float64) - gt) ** 2).mean(axis=-1)
        serr2 = ((srgb.astype(np.float64) - gt) ** 2).mean(axis=-1)
        row["attribution"] = attribute(err2, ref_t, fr.depth.astype(np.float64), fr.coverage, serr2)
        err = np.sqrt(err2)
        if map_dir is not None and ref.name in want_maps:
            map_dir.mkdir(parents=True, exist_ok=True)
            serr = np.sqrt(serr2)
            tt = np.where(np.isfinite(ref_t), ref_t, np.nan)
            rel = np.where(np.isfinite(tt), np.abs(fr.depth - tt) / tt, 0.0)
            cov = np.repeat(np.clip(fr.coverage, 0, 1)[..., None], 3, -1)
            tiles = [gt, fr.rgb, _heat(err), srgb, _heat(serr), _heat(rel, 5.0), cov]
            name = f"{info['scene']}__{ref.name}.png"
            write_png(map_dir / name, _montage(tiles))
            row["map"] = name
        views.append(row)
        floors.append(row.get("floor_capture_spp"))
        log(f"    {info['scene']:<16} {ref.name:<10} {meta['kind']:<8} depth {row['lfplay_depth']['psnr']:6.2f} "
            f"plane {row['lfplay_plane_best']['psnr']:6.2f} seed {row['seed']['psnr']:6.2f} "
            f"nearest {row['nearest']['psnr']:6.2f} floor {row.get('floor_capture_spp', float('nan')):6.2f}")
    from lfplay.playback.noise import cubic_weight

    sigma = player.noise_sigma  # the capture's estimated noise and the "auto" resampling weight it gives
    player.close()
    return {"scene": info["scene"], "noise_sigma": round(sigma, 5), "cubic_weight": round(cubic_weight(sigma), 3),
            "held_out": info.get("held_out", False), "rig": asset.rig_kind,
            "about": info.get("about"), "cameras": len(asset.cameras), "tile": list(asset.tile),
            "samples": info["samples"], "reference_samples": info["reference_samples"],
            "depth_range": [round(near, 4), round(far, 3)], "depth_ratio": round(far / near, 1), "views": views,
            "by_kind": by_kind(views), "noise_floor": noise_floor(views)}


def _mean(xs):
    xs = [x for x in xs if x is not None]
    return round(float(np.mean(xs)), 3) if xs else None


def by_kind(views) -> dict:
    out = {}
    for kind in KINDS + ("all",):
        vs = [v for v in views if kind == "all" or v["kind"] == kind]
        if not vs:
            continue
        out[kind] = {m: {"psnr": _mean([v[m]["psnr"] for v in vs]), "ms": round(float(np.median([v[m]["ms"] for v in vs])), 2)}
                     for m in METHODS}
        out[kind]["views"] = len(vs)
        out[kind]["floor_capture_spp"] = _mean([v.get("floor_capture_spp") for v in vs])
    return out


def noise_floor(views) -> dict:
    return {"capture_spp_vs_ref": _mean([v.get("floor_capture_spp") for v in views]),
            "ref_vs_ref": _mean([v.get("floor_ref_vs_ref") for v in views])}


def run(out: Path, scenes="all", cache=None, log=print, maps: int = 3, repeats: int = 3, build: bool = True) -> dict:
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    res = {"scenes": [], "cache": str(cache or CORPUS.default_cache())}
    for name in CORPUS.select(scenes):
        t0 = time.perf_counter()
        if build:
            folder = CORPUS.build(name, cache, log=log)
        else:
            folder = CORPUS.scene_dir(Path(cache or CORPUS.default_cache()), CORPUS.SCENES[name], CORPUS.Settings())
        log(f"  corpus {name}: {folder}")
        res["scenes"].append(scene_rows(folder, log=log, maps=maps, map_dir=out / "corpus_maps", repeats=repeats))
        res["scenes"][-1]["seconds"] = round(time.perf_counter() - t0, 1)
    res["goals"] = goals(res)
    (out / "corpus.json").write_text(json.dumps(res, indent=1))
    (out / "corpus.md").write_text(markdown(res))
    return res


def section(ctx) -> dict:
    """``run.py --only corpus``: every corpus scene (built into the corpus cache on first use)."""
    return run(ctx.out, "all", log=ctx.log, maps=3, repeats=2 if ctx.quick else 3)


def goals(res) -> dict:
    """The corpus goals per tuning scene: inside coverage (inside + between) >= seed + 1.5 dB
    or within 0.5 dB of the noise floor; at the edge >= the seed."""
    out = {}
    for sc in res["scenes"]:
        bk = sc["by_kind"]
        ins = [v for v in sc["views"] if v["kind"] in ("inside", "between")]
        lf = _mean([v["lfplay_depth"]["psnr"] for v in ins])
        sd = _mean([v["seed"]["psnr"] for v in ins])
        fl = _mean([v.get("floor_capture_spp") for v in ins])
        e = bk.get("edge", {})
        out[sc["scene"]] = {
            "held_out": sc["held_out"], "night": sc["scene"] in CORPUS.NIGHT,
            "inside_lfplay": lf, "inside_seed": sd, "inside_floor": fl,
            "inside_met": None if lf is None else bool(lf >= sd + 1.5 or (fl is not None and lf >= fl - 0.5)),
            "edge_lfplay": e.get("lfplay_depth", {}).get("psnr"), "edge_seed": e.get("seed", {}).get("psnr"),
            "edge_met": None if not e else bool(e["lfplay_depth"]["psnr"] >= e["seed"]["psnr"]),
        }
    return out


def _f(v, nd=2):
    return "-" if v is None else f"{v:.{nd}f}"


def markdown(res) -> str:
    lines = ["## Blender corpus", "",
             "PSNR dB against Cycles' 128-spp render of each held-out view (mean over the views of that kind); "
             "ms per frame, median (lfplay: Warp CPU; seed and nearest: NumPy). `floor` = PSNR of a second "
             "render of the same views at capture samples (32 spp, another seed): what a perfect reconstruction "
             "from the captures would score.", ""]
    night = set(CORPUS.NIGHT)
    for title, pick in (("### Tuning scenes", lambda s: not s["held_out"]),
                        ("### Held-out scenes (not tuned on)", lambda s: s["held_out"] and s["scene"] not in night),
                        ("### Night scenes (held out: small lights far brighter than the capture's 8-bit range)",
                         lambda s: s["scene"] in night)):
        scs = [s for s in res["scenes"] if pick(s)]
        if not scs:
            continue
        lines.append(title)
        lines.append("")
        lines.append("| scene | rig | kind | views | lfplay depth | lfplay best plane | seed | nearest | floor |")
        lines.append("|---|---|---|---|---|---|---|---|---|")
        for s in scs:
            for kind in KINDS + ("all",):
                b = s["by_kind"].get(kind)
                if not b:
                    continue
                cells = [f"{_f(b[m]['psnr'])} ({_f(b[m]['ms'], 0 if m in ('seed', 'nearest') else 1)} ms)"
                         for m in METHODS]
                lines.append(f"| {s['scene']} | {s['rig']} | {kind} | {b['views']} | " + " | ".join(cells)
                             + f" | {_f(b['floor_capture_spp'])} |")
        lines.append("")
    lines += ["### Noise floor per scene", "", "| scene | cameras | depth range | 32 spp vs ref | ref vs ref (128 spp, 2 seeds) "
              "| estimated sigma (Catmull-Rom weight) |", "|---|---|---|---|---|---|"]
    for s in res["scenes"]:
        nf = s["noise_floor"]
        lines.append(f"| {s['scene']}{' (held out)' if s['held_out'] else ''} | {s['cameras']} | "
                     f"{s['depth_range'][0]:g}-{s['depth_range'][1]:g} (1:{s['depth_ratio']:g}) | "
                     f"{_f(nf['capture_spp_vs_ref'])} | {_f(nf['ref_vs_ref'])} | "
                     f"{_f(s.get('noise_sigma'), 4)} ({_f(s.get('cubic_weight'), 2)}) |")
    lines += ["", "### Where lfplay's depth-mode error is", "",
              "Per cause: share of lfplay's squared error / share of the pixels / the seed's mean squared error on "
              "those pixels as a multiple of lfplay's (x1.0: the same; above 1: lfplay is better there).", "",
              "| scene | kind | uncovered | depth edge | open sky | depth off >5% | rest |", "|---|---|---|---|---|---|---|"]
    for s in res["scenes"]:
        for kind in KINDS:
            vs = [v for v in s["views"] if v["kind"] == kind]
            if not vs:
                continue
            cells = []
            for c in ("uncovered", "depth_edge", "sky", "depth_off", "rest"):
                es = _mean([v["attribution"][c]["err_share"] for v in vs])
                ps = _mean([v["attribution"][c]["px_share"] for v in vs])
                sr = _mean([v["attribution"][c].get("seed_mse_ratio") for v in vs])
                cells.append(f"{_f(es, 2)} / {_f(ps, 2)} / x{_f(sr, 1)}")
            lines.append(f"| {s['scene']} | {kind} | " + " | ".join(cells) + " |")
    lines += ["", "### Goals (inside = inside + between views)", "",
              "| scene | inside: lfplay / seed / floor | met | edge: lfplay / seed | met |", "|---|---|---|---|---|"]
    for name, g in res["goals"].items():
        tag = " (night, held out)" if g.get("night") else " (held out)" if g.get("held_out") else ""
        lines.append(f"| {name}{tag} | {_f(g['inside_lfplay'])} / {_f(g['inside_seed'])} / {_f(g['inside_floor'])} | "
                     f"{g['inside_met']} | {_f(g['edge_lfplay'])} / {_f(g['edge_seed'])} | {g['edge_met']} |")
    lines.append("")
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description="lfplay benchmark: the Blender corpus")
    ap.add_argument("--out", required=True, type=Path)
    ap.add_argument("--scenes", default="all")
    ap.add_argument("--cache", type=Path, default=None)
    ap.add_argument("--maps", type=int, default=3)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--no-build", action="store_true", help="use the cached scenes only (fail if missing)")
    a = ap.parse_args(argv)
    t0 = time.perf_counter()
    res = run(a.out, a.scenes, a.cache, log=lambda m: print(f"[{time.perf_counter() - t0:6.1f}s] {m}", flush=True),
              maps=a.maps, repeats=a.repeats, build=not a.no_build)
    print(markdown(res))
    return 0


if __name__ == "__main__":
    sys.exit(main())
