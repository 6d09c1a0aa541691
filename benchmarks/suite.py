"""The measurements of the benchmark suite, one function per section.

Each section takes the run context and returns a JSON-able dict; ``run.py`` puts them into
``summary.json`` and ``report.md``. Every time is a median over repeated runs after a
warm-up, and sits next to the ratio that gives it meaning.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from . import common as C

# ----------------------------------------------------------------------------- context


@dataclass
class Ctx:
    out: Path
    cache: Path
    quick: bool
    log: callable = print
    assets: dict = field(default_factory=dict)  # (scene, res) -> Path
    asset_info: list = field(default_factory=list)

    @property
    def repeats(self) -> int:
        return 3 if self.quick else 7

    @property
    def eval_repeats(self) -> int:
        return 2 if self.quick else 3


def _players():
    import lfplay

    cache = {}

    def get(path):
        p = str(path)
        if p not in cache:
            cache[p] = lfplay.open(path)
        return cache[p]

    return get


PLAYER = _players()


# ------------------------------------------------------------------------------ assets
def planar_plan(quick: bool) -> dict:
    """Which built-in scenes, tile sizes and sample counts the run captures (cached across runs)."""
    if quick:
        return {"scenes": ["plane", "occlusion"], "res": [64], "spp": {64: 8}, "ref_spp": {64: 32}}
    return {"scenes": ["occlusion", "plane", "animated"], "res": [64, 128], "spp": {64: 32, 128: 16},
            "ref_spp": {64: 64, 128: 64}}


def prepare_assets(ctx: Ctx) -> dict:
    plan = planar_plan(ctx.quick)
    for scene in plan["scenes"]:
        for res in plan["res"]:
            path, info = C.captured_asset(ctx.cache, scene, res, plan["spp"][res], plan["ref_spp"][res], log=ctx.log)
            ctx.assets[(scene, res)] = path
            ctx.asset_info.append(info)
    return {"plan": {k: (v if not isinstance(v, dict) else {str(a): b for a, b in v.items()}) for k, v in plan.items()},
            "assets": ctx.asset_info}


def speed_asset(ctx: Ctx):
    """The asset the speed sections use: occlusion at the largest tile size captured."""
    res = max(r for (s, r) in ctx.assets if s == "occlusion")
    return ctx.assets[("occlusion", res)], res


def _ref_view(player, name="between"):
    for r in player.asset.references:
        if r.name == name:
            return r
    return player.asset.references[0]


def _view_at(ref, size: int):
    """The reference camera's pose with intrinsics scaled to size x size."""
    return ref.camera.pose, ref.camera.intrinsics.scaled(size, size)


# ------------------------------------------------------------------------- error vs time
def _eval_rows(player, scene, rig, mode, settings, render_kw, repeats, extra=None):
    from lfplay.eval.evaluate import evaluate

    res = evaluate(player, focus=mode, repeats=repeats, **render_kw)
    rows = res["rows"]
    row = {
        "scene": scene, "rig": rig, "mode": mode, "settings": settings,
        "psnr": round(float(np.mean([r["psnr"] for r in rows])), 3),
        "psnr_min": round(float(np.min([r["psnr"] for r in rows])), 3),
        "ssim": round(float(np.mean([r["ssim"] for r in rows])), 4),
        "ms": round(float(np.median([r["ms"] for r in rows])), 3),
        "views": len(rows),
    }
    if extra:
        row.update(extra)
    return row


def planar_knobs(quick: bool) -> list[tuple[str, dict, dict]]:
    """(mode, settings label, Player.render kwargs builder) for the planar knob grid."""
    knobs = []
    apertures = (1.0, 2.0) if quick else (0.5, 1.0, 2.0)
    exponents = (1.0,) if quick else (1.0, 8.0)
    for a in apertures:
        for s in exponents:
            knobs.append(("plane", {"aperture": a, "exponent": s}))
    iters = (4, 16) if quick else (4, 8, 16, 32)
    for it in iters:
        for method in ("march", "bisect"):
            knobs.append(("depth", {"aperture": 1.0, "exponent": 1.0, "iterations": it, "search": method}))
    if not quick:
        knobs.append(("depth", {"aperture": 2.0, "exponent": 8.0, "iterations": 16, "search": "march"}))
        knobs.append(("depth", {"aperture": 1.0, "exponent": 1.0, "iterations": 16, "search": "march", "occlusion": False}))
    return knobs


def _render_kw(player, settings: dict) -> dict:
    st = player.state(0, need_depth=False)
    kw = {"aperture_radius": settings["aperture"] * st.spacing, "aperture_exponent": settings["exponent"]}
    for k in ("iterations", "search", "occlusion"):
        if k in settings:
            kw[k] = settings[k]
    return kw


def error_vs_time(ctx: Ctx) -> dict:
    rows = []
    plan = planar_plan(ctx.quick)
    for (scene, res), path in sorted(ctx.assets.items()):
        player = PLAYER(path)
        for mode, settings in planar_knobs(ctx.quick):
            s = dict(settings, camera_res=res, spp=plan["spp"][res], codec="png")
            rows.append(_eval_rows(player, scene, "planar", mode, s, _render_kw(player, settings), ctx.eval_repeats))
        ctx.log(f"  {scene} {res}px: {len(rows)} rows")
    # codec and CRF: the occlusion capture re-encoded as video
    path, res = speed_asset(ctx)
    codecs = [("h264", 23)] if ctx.quick else [("h264", 18), ("h264", 28), ("h265", 24)]
    for codec, crf in codecs:
        try:
            vpath = C.transcoded_asset(ctx.cache, path, codec, crf, log=ctx.log)
        except Exception as e:  # noqa: BLE001 - reported, the rest goes on
            rows.append({"scene": "occlusion", "rig": "planar", "mode": "-", "settings": {"codec": codec, "crf": crf},
                         "psnr": None, "ssim": None, "ms": None, "error": f"{type(e).__name__}: {e}"})
            continue
        player = PLAYER(vpath)
        for mode, settings in (("plane", {"aperture": 1.0, "exponent": 1.0}),
                               ("depth", {"aperture": 1.0, "exponent": 1.0, "iterations": 16, "search": "march"})):
            s = dict(settings, camera_res=res, spp=plan["spp"][res], codec=codec, crf=crf)
            rows.append(_eval_rows(player, "occlusion", "planar", mode, s, _render_kw(player, settings), ctx.eval_repeats))
    sphere = sphere_rows(ctx)
    rows.extend(sphere.pop("rows", []))
    return {"rows": rows, "sphere": sphere}


def sphere_rows(ctx: Ctx) -> dict:
    """Sphere-in / sphere-out rows when ``lfplay.playback.sphere`` exists (another engineer writes it)."""
    try:
        import lfplay.playback.sphere  # noqa: F401
    except ImportError as e:
        return {"status": f"not available yet (import lfplay.playback.sphere: {e})"}
    from lfplay.capture import scenes

    rows, notes = [], []
    res, spp, ref_spp = (32, 8, 32) if ctx.quick else (64, 16, 64)
    for scene in ("object", "room"):
        try:
            sc = scenes.get(scene)
            rig = dict(sc.suggested_rig)
            rig["resolution"] = [res, res]
            if ctx.quick:
                rig["count"] = min(int(rig.get("count", 200)), 100)
            key = C.cache_key(scene=scene, rig=rig, spp=spp, ref_spp=ref_spp)
            out = ctx.cache / f"{scene}_sphere_{res}px_{spp}spp_{key}"
            if not out.is_dir():
                from lfplay.capture.rig_capture import capture

                t0 = time.perf_counter()
                capture(scene, rig, out, spp=spp, reference_spp=ref_spp, progress=False)
                ctx.log(f"  captured {out.name} in {time.perf_counter() - t0:.1f} s")
            player = PLAYER(out)
            kind = player.asset.rig_kind
            for mode, settings in (("plane", {"aperture": 1.0, "exponent": 1.0}),
                                   ("depth", {"aperture": 1.0, "exponent": 1.0, "iterations": 16, "search": "march"}),
                                   ("depth", {"aperture": 1.0, "exponent": 1.0, "iterations": 8, "search": "bisect"})):
                if mode not in player.asset.focus_modes:
                    continue
                s = dict(settings, camera_res=res, spp=spp, codec="png", cameras=len(player.asset.cameras))
                rows.append(_eval_rows(player, scene, kind, mode, s, _render_kw(player, settings), ctx.eval_repeats))
        except Exception as e:  # noqa: BLE001
            notes.append(f"{scene}: {type(e).__name__}: {e}")
    return {"status": "measured" if rows else "failed", "rows": rows, "notes": notes}


def hci_rows(ctx: Ctx) -> dict:
    """Pareto rows on the HCI scenes with the centre view held out (``lfplay.importers.import_hci``)."""
    src_root = C.DATA / "hci"
    if not src_root.is_dir():
        return {"status": f"skipped: {src_root} not found", "rows": []}
    try:
        from lfplay.importers import import_hci
    except ImportError as e:
        return {"status": f"skipped: lfplay.importers not available ({e})", "rows": []}
    names = ["antinous"] if ctx.quick else ["antinous", "backgammon"]
    camera_depth = not ctx.quick
    rows, notes = [], []
    for name in names:
        out = ctx.cache / f"hci_{name}_{'depth' if camera_depth else 'proxy'}"
        if not out.is_dir():
            t0 = time.perf_counter()
            import_hci(src_root / name, out, camera_depth=camera_depth)
            notes.append(f"imported {name} in {time.perf_counter() - t0:.1f} s")
        player = PLAYER(out)
        knobs = [("plane", {"aperture": a, "exponent": 1.0}) for a in ((1.0, 2.0) if ctx.quick else (1.0, 2.0, 4.0))]
        knobs += [("depth", {"aperture": 1.0, "exponent": 1.0, "iterations": it, "search": "march"})
                  for it in ((8,) if ctx.quick else (8, 16))]
        if not ctx.quick:
            knobs.append(("depth", {"aperture": 1.0, "exponent": 1.0, "iterations": 16, "search": "bisect"}))
        for mode, settings in knobs:
            s = dict(settings, camera_res=player.asset.tile[0], cameras=len(player.asset.cameras),
                     camera_depth="per-camera" if camera_depth else "proxy only")
            rows.append(_eval_rows(player, f"hci/{name}", "planar (imported)", mode, s, _render_kw(player, settings),
                                   1 if ctx.quick else 2))
        ctx.log(f"  hci/{name}: {len(knobs)} rows")
    return {"status": "measured", "rows": rows, "notes": notes}


# ---------------------------------------------------------------------------- speed
def speed(ctx: Ctx) -> dict:
    """Warp vs NumPy reference, gather floor, texture-mapped control, threads, direct render."""
    import lfplay.reference.planar as reference
    from lfplay.capture import scenes
    from lfplay.playback.state import search_for_iterations

    from .floor import Floor, run_texture_control

    path, res = speed_asset(ctx)
    player = PLAYER(path)
    st = player.state(0, need_depth=True)
    a = player.asset
    ref = _ref_view(player)
    alpha, s = st.spacing, 1.0
    fdist = player.focus_distance
    near, far = a.depth_range
    sp = search_for_iterations(near, far, 16, "march")
    out = {"asset": path.name, "tile": res, "cameras": len(a.cameras), "alpha": alpha, "focus_distance": fdist}

    # 1. against the NumPy reference, same algorithm, same output (small view: the reference is slow)
    nref = 48 if ctx.quick else 96
    pose, k = _view_at(ref, nref)
    colour, depth = a.load_color(0), a.load_depth(0)
    rows = {}
    for mode in ("plane", "depth"):
        kw = dict(focus=fdist if mode == "plane" else "depth", alpha=alpha, s=s, search=sp if mode == "depth" else None)
        w = C.timeit(lambda: st.render(pose, k, **kw), ctx.repeats, 2)
        ref_out = None

        def run_ref():
            nonlocal ref_out
            ref_out = reference.render(a.surface, a.cameras, colour, depth, pose, k, **kw)

        r = C.timeit(run_ref, 1 if ctx.quick else 2, 0)
        got = st.render(pose, k, **kw)
        diff = np.abs(got[0] - ref_out[0])
        rows[mode] = {"size": f"{nref}x{nref}", "warp_ms": w["ms"], "numpy_ms": r["ms"], "speedup": C.ratio(r["ms"], w["ms"]),
                      "max_abs_diff": float(diff.max()), "frac_pixels_over_1e-3": float((diff.max(-1) > 1e-3).mean())}
    out["vs_numpy_reference"] = rows
    out["speedup_vs_numpy_reference"] = min(v["speedup"] for v in rows.values())

    # 2. at the speed size: threads, gather floor, texture-mapped control
    n = 256 if ctx.quick else 512
    pose, k = _view_at(ref, n)
    fl = Floor(st, pose, k, focus=fdist, alpha=alpha, s=s)
    centre = int(np.argmin(np.linalg.norm(st.cam_uv, axis=1)))
    ctrl_out = run_texture_control(st, pose, k, focus=fdist, cam=centre)
    kwp = dict(focus=fdist, alpha=alpha, s=s)
    kwd = dict(focus="depth", alpha=alpha, s=s, search=sp)
    # interleaved rounds: the ratios below are medians of per-round ratios (robust to shared-machine load)
    pt = C.paired({
        "texture_control": lambda: run_texture_control(st, pose, k, focus=fdist, cam=centre, out=ctrl_out),
        "gather_floor": lambda: fl.run(),
        "plane": lambda: st.render(pose, k, **kwp),
        "depth": lambda: st.render(pose, k, **kwd),
        "gather_floor_1t": lambda: fl.run(threads=1),
        "plane_1t": lambda: st.render(pose, k, threads=1, **kwp),
        "depth_1t": lambda: st.render(pose, k, threads=1, **kwd),
        "output_copy": lambda: _copy_outputs(n),
    }, repeats=7 if ctx.quick else 11)
    ms, rt = pt["ms"], pt["ratios_to_first"]
    modes = {m: {"ms": ms[m], "ms_1_thread": ms[f"{m}_1t"], "thread_speedup": rt[f"{m}_1t"] / rt[m]} for m in ("plane", "depth")}
    out["speed_view"] = {"size": f"{n}x{n}", "pose": ref.name, "modes": modes, "rounds": pt["rounds"],
                         "gather_floor_ms": ms["gather_floor"], "gather_floor_ms_1_thread": ms["gather_floor_1t"],
                         "texels_per_pixel": fl.texels_read / (n * n), "maxk": fl.maxk,
                         "texture_control_ms": ms["texture_control"], "output_copy_ms": ms["output_copy"],
                         "ratios_to_control": rt}
    out["ratio_to_gather_floor"] = rt["plane"] / rt["gather_floor"]
    out["ratio_to_gather_floor_1_thread"] = rt["plane_1t"] / rt["gather_floor_1t"]
    out["ratio_to_gather_floor_kernel_only"] = C.ratio(ms["plane"] - ms["output_copy"], ms["gather_floor"])
    out["thread_speedup"] = modes["plane"]["thread_speedup"]
    out["thread_speedup_depth"] = modes["depth"]["thread_speedup"]

    # 3. against a direct path-traced render of the same view at capture quality
    rk = ref.camera.intrinsics
    cam = ref.camera
    spp_cap = int(a.scene.get("spp", 16))
    scene_name = a.scene.get("name", "occlusion")
    direct = C.timeit(lambda: scenes.render(scene_name, cam, spp=spp_cap), 1, 0)
    spp_ref = planar_plan(ctx.quick)["ref_spp"][res]
    direct_ref = C.timeit(lambda: scenes.render(scene_name, cam, spp=spp_ref), 1, 0)
    lf = {}
    for mode in ("plane", "depth"):
        lf[mode] = C.timeit(lambda: player.render(cam.pose, intrinsics=rk, focus=mode), ctx.repeats, 1)["ms"]
    out["vs_direct_render"] = {"size": f"{rk.width}x{rk.height}", "spp": spp_cap, "direct_ms": direct["ms"],
                               "reference_spp": spp_ref, "direct_ms_reference_spp": direct_ref["ms"],
                               "speedup_reference_spp": {m: C.ratio(direct_ref["ms"], v) for m, v in lf.items()},
                               "lightfield_ms": lf, "speedup": {m: C.ratio(direct["ms"], v) for m, v in lf.items()}}
    out["speedup_vs_direct_render"] = C.ratio(direct["ms"], lf["depth"])
    return out


def _copy_outputs(n):
    import warp as wp

    a = wp.empty((n, n), dtype=wp.vec3)
    b = wp.empty((n, n), dtype=float)
    c = wp.empty((n, n), dtype=float)
    rgb = a.numpy()
    np.clip(rgb, 0.0, 1.0, out=rgb)
    b.numpy()
    c.numpy()


# ---------------------------------------------------------------------------- plenpy
def plenpy_section(ctx: Ctx) -> dict:
    """Refocus HCI antinous (9x9 at 512x512, full aperture): plenpy, NumPy shift-and-sum, lfplay."""
    from lfplay.importers import read_hci_config

    from lfplay.geometry.rig import plane_from_cameras
    from lfplay.playback.planar import PlanarState

    from . import refocus as R

    src = C.DATA / "hci" / "antinous"
    if not src.is_dir():
        return {"status": f"skipped: {src} not found"}
    views = R.load_hci_views(src)
    sc = read_hci_config(src)
    cams = sc.cameras()
    disp = float(json.loads((ctx.cache / "antinous_disp.json").read_text())) if (ctx.cache / "antinous_disp.json").exists() else None
    if disp is None:
        from lfplay.importers import read_pfm

        d = read_pfm(src / "gt_disp_lowres.pfm")
        disp = float(np.median(d[np.isfinite(d)]))
        (ctx.cache / "antinous_disp.json").write_text(json.dumps(disp))
    z = float(sc.depth_from_disparity(np.array([disp]))[0])
    out = {"scene": "hci/antinous", "grid": "9x9", "size": "512x512", "disparity_px": disp, "focus_depth_m": z}

    # ours: the focus-plane render from the centre camera, all 81 cameras, uniform weights (s = 0)
    surface, _ = plane_from_cameras(cams)
    ny, nx, h, w, _ = views.shape
    st = PlanarState(surface, cams, views.reshape(ny * nx, h, w, 3), None)
    centre = cams[sc.ny // 2 * sc.nx + sc.nx // 2]
    # focus plane distance from the rig plane: the plane is the cameras' plane, looking along -normal
    kw = dict(focus=z, alpha=1.0e3 * sc.baseline, s=0.0)
    ours_t = C.timeit(lambda: st.render(centre.pose, centre.intrinsics, **kw), ctx.repeats, 1)
    ours = st.render(centre.pose, centre.intrinsics, **kw)[0].astype(np.float64)
    t0 = time.perf_counter()
    npy = R.shift_and_sum(views, disp)
    npy_s = time.perf_counter() - t0
    border = int(math.ceil(abs(disp) * max(sc.nx, sc.ny) / 2)) + 2
    inner = (slice(border, -border), slice(border, -border))
    out["numpy_shift_and_sum_ms"] = npy_s * 1e3
    out["lfplay_ms"] = ours_t["ms"]
    out["lfplay_vs_numpy"] = {"max_abs_diff_interior": float(np.abs(ours - npy)[inner].max()),
                              "max_abs_diff_full": float(np.abs(ours - npy).max()), "border_px": border,
                              "speedup": C.ratio(npy_s * 1e3, ours_t["ms"])}
    venv = ctx.cache / "venv-plenpy"
    py, note = R.ensure_plenpy_venv(venv, log=ctx.log)
    out["venv"] = note
    if py is None:
        out["status"] = f"plenpy not available: {note}"
        out["speedup_vs_plenpy_refocus"] = None
        return out
    try:
        pimg, info = R.run_plenpy(py, views, disp, ctx.cache / "plenpy_work", repeats=1 if ctx.quick else 2)
    except Exception as e:  # noqa: BLE001
        out["status"] = f"plenpy run failed: {e}"
        out["speedup_vs_plenpy_refocus"] = None
        return out
    pl_ms = float(np.median(info["times_s"])) * 1e3
    out["plenpy"] = {"ms": pl_ms, "runs": len(info["times_s"]), "slope": info["slope"], "versions": {k: info[k] for k in ("plenpy", "numpy", "scipy")},
                     "subprocess_wall_s": info["subprocess_wall_s"]}
    out["numpy_vs_plenpy"] = {"max_abs_diff_full": float(np.abs(npy - pimg).max()), "speedup": C.ratio(pl_ms, npy_s * 1e3)}
    out["lfplay_vs_plenpy"] = {"max_abs_diff_interior": float(np.abs(ours - pimg)[inner].max()),
                               "max_abs_diff_full": float(np.abs(ours - pimg).max()), "border_px": border,
                               "within_1e-4_interior": bool(np.abs(ours - pimg)[inner].max() <= 1e-4)}
    out["speedup_vs_plenpy_refocus"] = C.ratio(pl_ms, ours_t["ms"])
    out["status"] = "measured"
    try:
        from lfplay.asset.images import write_png

        write_png(ctx.out / "plots" / "plenpy_refocus_lfplay.png", np.clip(ours, 0, 1).astype(np.float32))
        write_png(ctx.out / "plots" / "plenpy_refocus_plenpy.png", np.clip(pimg, 0, 1).astype(np.float32))
    except Exception:  # noqa: BLE001
        pass
    return out


# ------------------------------------------------------------------------ camera count
def synthetic_state(nx: int, ny: int, spacing: float = 0.05, tile: int = 32, seed: int = 0):
    """A planar rig of nx x ny cameras with random colour and a flat depth 3 m away (timing only)."""
    from lfplay.geometry.rig import load_rig
    from lfplay.playback.planar import PlanarState

    rig = load_rig({"kind": "planar", "nx": nx, "ny": ny, "spacing": [spacing, spacing], "resolution": [tile, tile],
                    "fov_y_deg": 40.0, "position": [0.0, 0.0, 3.0], "look_at": [0.0, 0.0, 0.0], "up": [0.0, 1.0, 0.0]})
    rng = np.random.default_rng(seed)
    c = len(rig.cameras)
    colour = rng.random((c, tile, tile, 3), dtype=np.float32)
    depth = np.full((c, tile, tile), 3.0, np.float32)
    return PlanarState(rig.surface, rig.cameras, colour, depth), rig


def camera_count(ctx: Ctx) -> dict:
    """Time against cameras in the rig at a fixed aperture (expect flat): planar grids, and
    the sphere engineer's ``bench_sphere.run`` for 2,000 vs 200 sphere cameras when it exists."""
    from lfplay.geometry.camera import Intrinsics
    from lfplay.geometry.pose import Pose
    from lfplay.playback.state import search_for_iterations

    grids = [(10, 20), (40, 50)] if ctx.quick else [(5, 5), (10, 20), (20, 20), (40, 50)]
    n = 128 if ctx.quick else 256
    k = Intrinsics.from_fov(n, n, 30.0)
    rows = []
    for gx, gy in grids:
        st, rig = synthetic_state(gx, gy)
        # 0.3 m in front of the rig plane: the view's footprint on the plane (radius ~0.08 m)
        # stays inside the smallest grid, so every grid serves it with the same aperture
        srf = rig.surface
        pose = Pose(srf.origin + 0.3 * srf.normal + 0.3 * st.spacing * srf.u_axis, Pose.look_at((0, 0, 3), (0, 0, 0)).orientation)
        alpha = 1.5 * st.spacing
        sp = search_for_iterations(2.0, 4.0, 16, "march")
        tp = C.timeit(lambda: st.render(pose, k, focus=3.0, alpha=alpha, s=1.0), ctx.repeats, 1)
        td = C.timeit(lambda: st.render(pose, k, focus="depth", alpha=alpha, s=1.0, search=sp), ctx.repeats, 1)
        rows.append({"grid": f"{gx}x{gy}", "cameras": gx * gy, "plane_ms": tp["ms"], "depth_ms": td["ms"]})
    by = {r["cameras"]: r for r in rows}
    planar_ratio = {m: C.ratio(by[2000][f"{m}_ms"], by[200][f"{m}_ms"]) for m in ("plane", "depth")}
    out = {"size": f"{n}x{n}", "aperture": "1.5 x spacing", "rows": rows, "planar_2000_vs_200": planar_ratio}
    sphere = None
    bs = Path(__file__).with_name("bench_sphere.py")
    if bs.exists():
        try:
            import importlib

            mod = importlib.import_module("benchmarks.bench_sphere")
            sphere = mod.run(quick=ctx.quick)
            out["bench_sphere"] = sphere
        except Exception as e:  # noqa: BLE001
            out["bench_sphere"] = {"error": f"{type(e).__name__}: {e}"}
    else:
        out["bench_sphere"] = {"status": "not available yet (benchmarks/bench_sphere.py does not exist)"}
    if isinstance(sphere, dict) and sphere.get("camera_count_cost_ratio") is not None:
        out["camera_count_cost_ratio"] = sphere["camera_count_cost_ratio"]
        out["camera_count_cost_ratio_source"] = "sphere (bench_sphere)"
    else:
        out["camera_count_cost_ratio"] = planar_ratio["plane"]
        out["camera_count_cost_ratio_source"] = "planar 40x50 vs 10x20 grid, focus plane (sphere figure not available)"
    return out


# ---------------------------------------------------------------------------- scaling
def scaling(ctx: Ctx) -> dict:
    from lfplay.playback.state import search_for_iterations

    path, res = speed_asset(ctx)
    player = PLAYER(path)
    st = player.state(0, need_depth=True)
    a = player.asset
    ref = _ref_view(player)
    fdist = player.focus_distance
    near, far = a.depth_range
    sp = search_for_iterations(near, far, 16, "march")
    out = {"asset": path.name}
    # output pixels
    sizes = (64, 128, 256) if ctx.quick else (128, 256, 512, 1024)
    rows = []
    for n in sizes:
        pose, k = _view_at(ref, n)
        tp = C.timeit(lambda: st.render(pose, k, focus=fdist, alpha=st.spacing, s=1.0), ctx.repeats, 1)
        td = C.timeit(lambda: st.render(pose, k, focus="depth", alpha=st.spacing, s=1.0, search=sp), ctx.repeats, 1)
        rows.append({"pixels": n * n, "size": f"{n}x{n}", "plane_ms": tp["ms"], "depth_ms": td["ms"],
                     "plane_ns_per_px": tp["ms"] * 1e6 / (n * n), "depth_ns_per_px": td["ms"] * 1e6 / (n * n)})
    out["pixels"] = rows
    n = 128 if ctx.quick else 256
    pose, k = _view_at(ref, n)
    # aperture radius
    rows = []
    for f in ((0.5, 1.0, 2.0, 4.0) if ctx.quick else (0.5, 1.0, 1.5, 2.0, 3.0, 4.0)):
        tp = C.timeit(lambda: st.render(pose, k, focus=fdist, alpha=f * st.spacing, s=1.0), ctx.repeats, 1)
        td = C.timeit(lambda: st.render(pose, k, focus="depth", alpha=f * st.spacing, s=1.0, search=sp), ctx.repeats, 1)
        rows.append({"aperture_x_spacing": f, "plane_ms": tp["ms"], "depth_ms": td["ms"]})
    out["aperture"] = rows
    # search iterations: time, and depth precision on the plane scene (known depth)
    pplane = PLAYER(ctx.assets[("plane", max(r for (s_, r) in ctx.assets if s_ == "plane"))])
    sp_st = pplane.state(0, need_depth=True)
    pref = _ref_view(pplane)
    ppose, pk = _view_at(pref, n)
    from lfplay.geometry.camera import Camera

    o, d = Camera(ppose, pk).rays()
    t_true = -o[..., 2] / d[..., 2]  # the plane scene's plane is z = 0
    pn, pf = pplane.asset.depth_range
    rows = []
    for it in ((2, 4, 8, 16, 32) if ctx.quick else (1, 2, 4, 8, 16, 32, 64)):
        row = {"iterations": it}
        for method in ("march", "bisect"):
            if method == "march" and it < 2:
                continue
            s1 = search_for_iterations(near, far, it, method)
            row[f"{method}_ms"] = C.timeit(lambda: st.render(pose, k, focus="depth", alpha=st.spacing, s=1.0, search=s1), ctx.repeats, 1)["ms"]
            s2 = search_for_iterations(pn, pf, it, method)
            _, dep, cov = sp_st.render(ppose, pk, focus="depth", alpha=sp_st.spacing, s=1.0, search=s2)
            m = (cov > 0) & np.isfinite(t_true)
            row[f"{method}_depth_err_median"] = float(np.median(np.abs(dep[m] - t_true[m]))) if m.any() else None
        rows.append(row)
    out["iterations"] = rows
    out["iterations_note"] = (f"time on the occlusion asset at {n}x{n}; depth error: median |depth - true| (m) on the plane "
                              f"scene (true plane 2 m away, bracket {pn:.3g}-{pf:.3g} m)")
    out["decode"] = decode_scaling(ctx)
    return out


def decode_scaling(ctx: Ctx) -> dict:
    """Decode speed of H.264 atlas sequences (lfplay.asset.video) against the sequence's fps."""
    try:
        import lfplay.asset.video as video
    except ImportError:
        return {"status": "lfplay.asset.video not available"}
    path, _ = speed_asset(ctx)
    a = PLAYER(path).asset
    base = a.load_color(0)  # (C, H, W, 3)
    from lfplay.asset.images import pack_atlas

    atlas = pack_atlas(base, a.columns)  # (H', W', 3)
    fps = 24.0
    sizes = (640, 1280) if ctx.quick else (640, 1280, 1920)
    frames = 12 if ctx.quick else 24
    rows = []
    work = ctx.cache / "decode"
    work.mkdir(parents=True, exist_ok=True)
    for n in sizes:
        reps = int(math.ceil(n / atlas.shape[0]))
        big = np.tile(atlas, (reps, reps, 1))[:n, :n]
        f = work / f"atlas_{n}_{frames}f.mkv"
        info_f = f.with_suffix(".json")
        if not (f.exists() and info_f.exists()):
            wr = video.VideoWriter(f, n, n, fps, codec="h264", crf=18, preset="veryfast")
            for i in range(frames):
                wr.write(np.roll(big, 3 * i, axis=1))
            info = wr.close()
            info_f.write_text(json.dumps(info))
        info = json.loads(info_f.read_text())

        dfps, kfps, ffps = _decode_fps(video, f, info, frames, 2 if ctx.quick else 3)
        rows.append({"atlas": f"{n}x{n}", "frames": frames, "ms_per_frame": 1e3 / dfps, "decode_fps": dfps,
                     "realtime_factor": dfps / fps, "decode_for_kernels_fps": kfps, "decode_float_fps": ffps,
                     "bytes": f.stat().st_size})
    return {"codec": "h264 yuv420p crf 18 (preset veryfast), decode + RGB conversion via lfplay.asset.video.VideoReader",
            "sequence_fps": fps, "rows": rows, "decode_realtime_factor": rows[-1]["realtime_factor"],
            "decode_realtime_factor_atlas": rows[-1]["atlas"]}


def _decode_fps(video, f, info, frames: int, repeats: int) -> tuple[float, float, float]:
    """Steady-state decode speed of a whole sequence, played through from frame 0 (a seek
    back to the first keyframe included), with the reader opened (and its index built)
    outside the timing: (frames/s decoded to RGB8; frames/s also handed to the kernels as
    playback does, the 8-bit atlas read in place (``Asset.color_atlas`` and
    ``lfplay.playback.state.upload_colour``); frames/s turned into float32 tiles as
    ``Asset.color_from_atlas`` makes them (what the kernels read before they took 8-bit
    atlases) and handed to Warp). The three are interleaved, round by round."""
    from lfplay.asset.images import ColourAtlas, atlas_to_float_tiles
    from lfplay.playback.state import upload_colour

    with video.VideoReader(f, info, "color") as r:
        r.read(0)
        t = r.read(0).shape[0] // 8

        def plain():
            for i in range(frames):
                r.read(i)

        def in_place():  # as the player uploads a video frame (8x8 tiles, on the CPU: no copy)
            for i in range(frames):
                upload_colour(ColourAtlas(r.read(i), 64, 8, t, t), "cpu")

        def to_float():  # float32 tiles, uploaded (in place on the CPU)
            for i in range(frames):
                upload_colour(atlas_to_float_tiles(r.read(i), 64, 8, t, t), "cpu")

        p = C.paired({"plain": plain, "in_place": in_place, "float": to_float}, repeats, 1)
    return tuple(frames / (p["ms"][n] / 1e3) for n in ("plain", "in_place", "float"))


def _depth_decode_fps(ctx, video, depth_tiles, columns: int, n: int, frames: int, seq_fps: float, repeats: int) -> dict:
    """A lossless (FFV1 gray16) depth atlas sequence of n x n: decode alone, decode plus the
    one-pass lookup into the kernels' depth tiles (``Asset.depth_from_codes(kernels=True)``,
    what playback does), and decode plus the path before it (unpack, dequantise, clean,
    sanitize: four NumPy passes), interleaved."""
    from lfplay.asset.depth import clean_depth
    from lfplay.asset.images import atlas_lookup_tiles, pack_atlas, unpack_atlas
    from lfplay.playback.state import sanitize_depth

    near, far = 0.5, 50.0
    f = ctx.cache / f"decode_depth_{n}_30fps.mkv"
    info_f = f.with_suffix(".json")
    tile = pack_atlas(np.where(np.isfinite(depth_tiles), depth_tiles, np.inf).astype(np.float32), columns)
    th = depth_tiles.shape[1]
    if not (f.exists() and info_f.exists()):
        big = np.tile(tile, (n // tile.shape[0] + 1, n // tile.shape[1] + 1))[:n, :n]
        wr = video.VideoWriter(f, n, n, seq_fps, codec="ffv1", kind="depth")
        for i in range(frames):
            wr.write(video.quantise_depth(np.roll(big, 4 * i, axis=1), near, far))
        info_f.write_text(json.dumps(wr.close()))
    info = json.loads(info_f.read_text())
    t = n // th
    count, cols = t * t, t
    lut = video.depth_lut(near, far, kernels=True)

    with video.VideoReader(f, info, "depth") as r:
        r.read(0)

        def plain():
            for i in range(frames):
                r.read(i)

        def one_pass():
            for i in range(frames):
                atlas_lookup_tiles(r.read(i), lut, count, cols, th, th)

        def before():
            for i in range(frames):
                sanitize_depth(clean_depth(video.dequantise_depth(unpack_atlas(r.read(i), count, cols, th, th), near, far)))

        p = C.paired({"plain": plain, "one_pass": one_pass, "before": before}, repeats, 1)
    fps = {k: frames / (v / 1e3) for k, v in p["ms"].items()}
    return {"atlas": f"{n}x{n}", "codec": "ffv1 gray16le", "tiles": f"{count} of {th}x{th}", "decode_fps": fps["plain"],
            "for_kernels_fps": fps["one_pass"], "four_pass_fps": fps["before"],
            "realtime_factor_30fps": fps["plain"] / seq_fps, "for_kernels_realtime_factor_30fps": fps["one_pass"] / seq_fps,
            "four_pass_realtime_factor_30fps": fps["before"] / seq_fps}


# ---------------------------------------------------------------------------- memory
def memory(ctx: Ctx) -> dict:
    """Peak RSS of playing an animated (video) asset through, for several sequence lengths."""
    lengths = (24, 96) if ctx.quick else (24, 96, 240)
    rows = []
    try:
        import lfplay.asset.stream  # noqa: F401
        via = "lfplay.asset.stream"
    except ImportError:
        via = "lfplay.Player (lfplay.asset.stream not available yet)"
    for n in lengths:
        path = synthetic_animated(ctx.cache, n)
        r = subprocess.run([sys.executable, str(Path(__file__).with_name("mem_probe.py")), str(path)],
                           capture_output=True, text=True, timeout=600, cwd=str(C.REPO))
        if r.returncode != 0:
            rows.append({"frames": n, "error": (r.stderr.strip().splitlines() or ["?"])[-1]})
            continue
        rows.append(dict(json.loads(r.stdout.strip().splitlines()[-1]), frames=n))
    ok = [r for r in rows if "peak_rss_mb" in r]
    growth = (ok[-1]["peak_rss_mb"] - ok[0]["peak_rss_mb"]) if len(ok) >= 2 else None
    return {"via": via, "asset": "synthetic 4x4 rig, 96x96 tiles, H.264 colour + FFV1 depth video", "rows": rows,
            "peak_growth_mb": growth}


def synthetic_animated(cache: Path, frames: int) -> Path:
    from lfplay.asset.writer import AssetWriter
    from lfplay.geometry.rig import load_rig

    out = cache / f"anim_synth_{frames}f"
    if out.is_dir():
        return out
    rig = load_rig({"kind": "planar", "nx": 4, "ny": 4, "spacing": [0.05, 0.05], "resolution": [96, 96], "fov_y_deg": 40.0,
                    "position": [0.0, 0.0, 3.0], "look_at": [0.0, 0.0, 0.0], "up": [0.0, 1.0, 0.0]})
    yy, xx = np.mgrid[0:96, 0:96] / 96.0
    with AssetWriter(out, rig.cameras, rig.surface, rig_spec=rig.spec, fps=24.0, color_encoding="video", codec="h264",
                     crf=23, preset="ultrafast", depth_encoding="ffv1", depth_range=(1.0, 10.0)) as w:
        for f in range(frames):
            ph = 2 * np.pi * f / 24.0
            img = np.stack([0.5 + 0.5 * np.sin(12 * xx + ph), 0.5 + 0.5 * np.sin(9 * yy - ph), 0.5 + 0.3 * np.sin(7 * (xx + yy))], -1)
            colour = np.broadcast_to(img, (len(rig.cameras), 96, 96, 3)).astype(np.float32)
            depth = np.full((len(rig.cameras), 96, 96), 3.0 + 0.2 * np.sin(ph), np.float32)
            w.add_frame(colour, depth)
    return out


# ---------------------------------------------------------------------------- stability
def stability(ctx: Ctx) -> dict:
    """Stiff cases: Warp output finite, and its worst difference from the NumPy reference."""
    import lfplay.reference.planar as reference
    from lfplay.geometry.camera import Intrinsics
    from lfplay.geometry.pose import Pose
    from lfplay.playback.state import search_for_iterations

    path, _ = speed_asset(ctx)
    player = PLAYER(path)
    st = player.state(0, need_depth=True)
    a = player.asset
    colour, depth = a.load_color(0), a.load_depth(0)
    srf = a.surface
    near, far = a.depth_range
    fdist = player.focus_distance
    n = 24
    base = player.default_pose
    k = Intrinsics.from_fov(n, n, 30.0)
    ref = _ref_view(player)
    sp = search_for_iterations(near, far, 16, "march")
    spb = search_for_iterations(near, far, 16, "bisect")
    grazing_dir = srf.u_axis - 1e-6 * srf.normal
    cases = [
        ("grazing rays (view along the rig plane)", Pose.look_at(srf.origin + 1e-4 * srf.normal, srf.origin + grazing_dir, srf.v_axis), k,
         dict(focus=fdist, alpha=st.spacing, s=1.0)),
        ("grazing rays, depth", Pose.look_at(srf.origin + 1e-4 * srf.normal, srf.origin + grazing_dir, srf.v_axis), k,
         dict(focus="depth", alpha=st.spacing, s=1.0, search=sp)),
        ("far viewer (1e5 m, narrow fov)", Pose.look_at(srf.origin + 1e5 * srf.normal, srf.origin, srf.v_axis),
         Intrinsics.from_fov(n, n, 1e-4), dict(focus=fdist, alpha=st.spacing, s=1.0)),
        ("far viewer, depth", Pose.look_at(srf.origin + 1e5 * srf.normal, srf.origin, srf.v_axis),
         Intrinsics.from_fov(n, n, 1e-4), dict(focus="depth", alpha=st.spacing, s=1.0, search=sp)),
        ("huge exponent s = 1e4", base, k, dict(focus=fdist, alpha=st.spacing, s=1.0e4)),
        ("huge exponent s = 1e4, depth", base, k, dict(focus="depth", alpha=st.spacing, s=1.0e4, search=sp)),
        ("tiny aperture 1e-6 x spacing", base, k, dict(focus=fdist, alpha=1e-6 * st.spacing, s=1.0)),
        ("huge aperture 1e3 x spacing", base, k, dict(focus=fdist, alpha=1e3 * st.spacing, s=1.0)),
        ("depth edges (occlusion scene), march", ref.camera.pose, ref.camera.intrinsics.scaled(n, n),
         dict(focus="depth", alpha=st.spacing, s=1.0, search=sp)),
        ("depth edges (occlusion scene), bisect", ref.camera.pose, ref.camera.intrinsics.scaled(n, n),
         dict(focus="depth", alpha=st.spacing, s=1.0, search=spb)),
        ("focus plane at 1e-6 m", base, k, dict(focus=1e-6, alpha=st.spacing, s=1.0)),
    ]
    rows = []
    for name, pose, kk, kw in cases:
        row = {"case": name}
        try:
            g = st.render(pose, kk, **kw)
            row["finite"] = C.finite(*g)
            row["coverage_mean"] = float(np.mean(g[2]))
            r = reference.render(srf, a.cameras, colour, depth, pose, kk, **kw)
            row["reference_finite"] = C.finite(*r)
            diff = np.abs(g[0] - r[0]).max(-1)
            row["max_abs_diff_vs_reference"] = float(diff.max())
            row["frac_pixels_over_1e-3"] = float((diff > 1e-3).mean())
        except Exception as e:  # noqa: BLE001 - a raised lfplay.Error is a result too
            row["error"] = f"{type(e).__name__}: {e}"
        rows.append(row)
    # extreme scores on the held-out views: the worst PSNR of the default settings
    return {"asset": path.name, "size": f"{n}x{n}", "rows": rows,
            "all_finite": all(r.get("finite", True) for r in rows)}


# ---------------------------------------------------------------------------- codecs
def codecs(ctx: Ctx) -> dict:
    """The compression benchmark: per codec and CRF, the compression ratio against raw
    8-bit atlases, the atlas PSNR, and the PSNR of playback renders from the packed asset
    against renders from the uncompressed (PNG) one; then decode speed of a 2048x2048 atlas
    sequence against 30 fps."""
    import lfplay
    import lfplay.asset.video as video
    from lfplay.capture.rig_capture import capture
    from lfplay.capture.transcode import pack_asset
    from lfplay.eval.metrics import psnr

    frames = 6 if ctx.quick else 24
    src = ctx.cache / f"codec_src_animated_{frames}f"
    if not (src / "lightfield.json").is_file():
        rig = {"kind": "planar", "nx": 5, "ny": 5, "spacing": [0.1, 0.1], "resolution": [96, 96], "fov_y_deg": 40.0,
               "position": [0, 0, 3], "look_at": [0, 0, 0]}
        capture("animated", rig, src, spp=16, frames=frames, references=False, progress=False)
    settings = [("h264", 18, "yuv420p"), ("h264", 28, "yuv420p"), ("h264", 18, "yuv444p"), ("av1", 30, "yuv420p"),
                ("ffv1", None, None)]
    if not ctx.quick:
        settings += [("h264", 23, "yuv420p"), ("h265", 20, "yuv420p"), ("h265", 28, "yuv420p"), ("av1", 45, "yuv420p")]
    base = lfplay.open(src)
    poses = [lfplay.Pose.look_at((x, y, 3.1), (0, 0, 0)) for x, y in ((0.05, 0.03), (-0.12, 0.08), (0.1, -0.1))]
    size = 128 if ctx.quick else 256
    times = [i / base.fps for i in range(0, frames, max(1, frames // 3))]
    ref = {(i, t): base.render(p, size, size, 34.0, focus="depth", t=t).rgb for i, p in enumerate(poses) for t in times}
    rows = []
    for codec, crf, pix in settings:
        out = ctx.cache / f"codec_{codec}_{crf}_{pix}_{frames}f"
        rep_f = out.with_suffix(".json")
        if not (out / "lightfield.json").is_file() or not rep_f.is_file():
            t0 = time.perf_counter()
            rep = pack_asset(src, out, codec=codec, crf=crf, pix_fmt=pix)
            rep["encode_s"] = time.perf_counter() - t0
            rep_f.write_text(json.dumps({k: v for k, v in rep.items() if isinstance(v, (int, float, str))}))
        rep = json.loads(rep_f.read_text())
        pl = lfplay.open(out)
        vals = [psnr(pl.render(p, size, size, 34.0, focus="depth", t=t).rgb, ref[(i, t)])
                for i, p in enumerate(poses) for t in times]
        pl.close()
        rows.append({"codec": codec, "crf": crf, "pix_fmt": pix or "rgb", "ratio": rep.get("ratio"),
                     "atlas_psnr": rep.get("psnr_db"), "render_psnr": float(np.mean(vals)),
                     "render_psnr_min": float(np.min(vals)), "depth_max_rel_error": rep.get("depth_max_rel_error"),
                     "depth_bound": rep.get("depth_bound")})
        ctx.log(f"  {codec} crf {crf} {pix}: {rows[-1]['ratio']:.0f}:1, render {rows[-1]['render_psnr']:.1f} dB")
    good = [r for r in rows if r["render_psnr"] >= 38.0 and r["ratio"]]
    best = max(good, key=lambda r: r["ratio"]) if good else None
    # decode of a 2048x2048 atlas sequence at 30 fps (1024 in --quick)
    n = 1024 if ctx.quick else 2048
    seq_fps = 30.0
    atlas = base.asset.load_color(0)
    from lfplay.asset.images import pack_atlas

    tile = pack_atlas(atlas, base.asset.columns)
    big = np.tile(tile, (n // tile.shape[0] + 1, n // tile.shape[1] + 1, 1))[:n, :n]
    f = ctx.cache / f"decode_{n}_30fps.mkv"
    info_f = f.with_suffix(".json")
    nframes = 12 if ctx.quick else 30
    if not (f.exists() and info_f.exists()):
        wr = video.VideoWriter(f, n, n, seq_fps, codec="h264", crf=23, preset="veryfast")
        for i in range(nframes):
            wr.write(np.roll(big, 4 * i, axis=1))
        info_f.write_text(json.dumps(wr.close()))
    info = json.loads(info_f.read_text())

    dfps, kfps, ffps = _decode_fps(video, f, info, nframes, 2 if ctx.quick else 3)
    depth_dec = _depth_decode_fps(ctx, video, base.asset.load_depth(0), base.asset.columns, n, nframes, seq_fps,
                                  2 if ctx.quick else 3)
    return {"source": f"animated scene, {frames} frames, 5x5 rig of 96 px tiles, 16 spp (PNG asset)",
            "render": f"{len(poses)} poses x {len(times)} times at {size}x{size}, depth focus, against the PNG asset",
            "rows": rows, "best_ratio_at_38db": best and best["ratio"], "best_setting_at_38db": best and
            f"{best['codec']} crf {best['crf']} {best['pix_fmt']}",
            "decode": {"atlas": f"{n}x{n}", "codec": "h264 yuv420p crf 23", "decode_fps": dfps,
                       "realtime_factor_30fps": dfps / seq_fps, "decode_for_kernels_fps": kfps,
                       "for_kernels_realtime_factor_30fps": kfps / seq_fps, "decode_float_fps": ffps,
                       "float_realtime_factor_30fps": ffps / seq_fps},
            "depth_decode": depth_dec}
