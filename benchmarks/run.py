"""Run the lfplay benchmark suite and write ``DIR/summary.json`` and ``DIR/report.md`` (+ plots).

    python benchmarks/run.py [--quick] --out DIR [--cache CACHE] [--only SECTION ...]

Captured assets, imported HCI scenes, encoded test videos and the plenpy venv are kept in
the cache folder (default ``~/.cache/lfplay-bench``) and reused; every figure in the
summary is measured in the run that writes it.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
import traceback
from pathlib import Path

if __package__ in (None, ""):  # run as a script: make ``benchmarks`` importable
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
    __package__ = "benchmarks"

from benchmarks import common as C  # noqa: E402
from benchmarks import corpus_bench as CB  # noqa: E402
from benchmarks import realtime as RT  # noqa: E402
from benchmarks import large_rig as LR  # noqa: E402
from benchmarks import report as R  # noqa: E402
from benchmarks import objects as O  # noqa: E402
from benchmarks import startup as SU  # noqa: E402
from benchmarks import suite as S  # noqa: E402
from benchmarks import viewer_bench as VB  # noqa: E402

SECTIONS = ["assets", "realtime", "viewer", "speed", "plenpy", "camera_count", "scaling", "memory", "stability", "error_vs_time",
            "hci", "codecs", "objects", "corpus", "cluster", "large_rig", "startup"]
# the Blender corpus (benchmarks/corpus_bench.py) renders for about an hour on a fresh cache: asked for by name
OPT_IN = {"corpus"}
GOALS = {
    "speedup_vs_plenpy_refocus": (">=", 50.0),
    "speedup_vs_numpy_reference": (">=", 20.0),
    "ratio_to_gather_floor": ("<=", 2.0),
    "compression_ratio_at_38db": (">=", 100.0),
    "decode_large_atlas_realtime_factor_30fps": (">=", 2.0),
    "cluster_throughput_2_vs_1_workers": (">=", 1.8),
    # real time (realtime.py)
    "overhead_vs_texture_control_plane": ("<=", 1.5),
    "overhead_vs_texture_control_session_depth": ("<=", 3.0),
    "session_depth_db_below_full": ("<=", 0.5),
    "fps_mono_512_session_depth": (">=", 30.0),
    "fps_stereo_2x512_session_depth": (">=", 15.0),
    "thread_speedup_min": (">=", 1.8),
    "decode_large_atlas_realtime_factor_30fps_with_conversion": (">=", 2.0),
    "speedup_vs_seed_numpy_baseline": (">=", 50.0),
    # against compiled C (c_twin/) and the focus plane (realtime.py)
    "texture_control_vs_c": ("<=", 1.2),
    "plane_vs_c": ("<=", 1.0),
    "session_depth_vs_c_control": ("<=", 10.0),
    "depth_single_vs_plane": ("<=", 8.0),
    # large rigs (large_rig.py): camera groups against a 4x4 rig on the same path
    "large_rig_cost_ratio": ("<=", 1.5),
    "large_rig_decode_realtime_factor": (">=", 2.0),
    "large_rig_peak_mb": ("<=", 1024.0),
    "large_rig_missing_group_frames": ("<=", 0.0),
    # the viewer and play at video rate (viewer_bench.py)
    "viewer_preview_fps": (">=", 20.0),
    "viewer_latency_ms_median": ("<=", 100.0),
    "viewer_refine_after_stop_s": ("<=", 0.6),
    "viewer_first_image_s": ("<=", 3.0),
    "play_fps_512": (">=", 10.0),
    "play_db_vs_full": ("<=", 0.5),
    # start-up after lfplay warmup (startup.py)
    "startup_play_vs_info": ("<=", 2.5),
    "startup_play_full_vs_info": ("<=", 2.5),
    "startup_eval_overhead_vs_info": ("<=", 2.5),
    "startup_help_vs_numpy": ("<=", 3.0),
    "startup_play_help_vs_numpy": ("<=", 3.0),
    "startup_compiles_after_warmup": ("<=", 0.0),
}


def _cluster(ctx):
    """benchmarks/bench_cluster.py: Dask capture throughput and per-task overhead (needs the cluster extra)."""
    try:
        import distributed  # noqa: F401
    except ImportError:
        return {"status": "skipped: dask[distributed] not installed (pip install -e '.[cluster]')"}
    from benchmarks import bench_cluster

    return bench_cluster.run(ctx)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description="lfplay benchmark suite")
    ap.add_argument("--quick", action="store_true", help="the small set (under 3 minutes on 2 cores once cached)")
    ap.add_argument("--out", required=True, help="output folder for summary.json, report.md and plots/")
    ap.add_argument("--cache", default=os.environ.get("LFPLAY_BENCH_CACHE", str(Path.home() / ".cache" / "lfplay-bench")),
                    help="folder for captured assets, test videos and the plenpy venv (reused across runs)")
    ap.add_argument("--only", nargs="*", choices=SECTIONS, help="run only these sections (assets always runs)")
    args = ap.parse_args(argv)
    out = Path(args.out)
    try:
        (out / "plots").mkdir(parents=True, exist_ok=True)
        cache = Path(args.cache)
        cache.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        print(f"run.py: cannot create output folders: {e}", file=sys.stderr)
        return 2
    t_start = time.perf_counter()

    def log(msg):
        print(f"[{time.perf_counter() - t_start:6.1f}s] {msg}", flush=True)

    ctx = S.Ctx(out=out, cache=cache, quick=args.quick, log=log)
    summary = {"suite": "lfplay benchmarks", "quick": args.quick, "machine": C.machine_info(), "sections": {},
               "section_seconds": {}, "errors": {}}
    wanted = set(args.only or [x for x in SECTIONS if x not in OPT_IN]) | {"assets"}
    funcs = {"assets": S.prepare_assets, "realtime": RT.section, "viewer": VB.section, "speed": S.speed, "plenpy": S.plenpy_section, "camera_count": S.camera_count,
             "scaling": S.scaling, "memory": S.memory, "stability": S.stability, "error_vs_time": S.error_vs_time,
             "hci": S.hci_rows, "codecs": S.codecs, "objects": O.objects, "corpus": CB.section,
             "cluster": _cluster, "large_rig": LR.section, "startup": SU.section}
    import lfplay.playback.state

    lfplay.playback.state.warp()  # initialise Warp quietly before anything is timed
    for name in SECTIONS:
        if name not in wanted:
            continue
        log(f"section {name}")
        t0 = time.perf_counter()
        try:
            summary["sections"][name] = funcs[name](ctx)
        except Exception as e:  # noqa: BLE001 - one failing section must not lose the others
            summary["errors"][name] = f"{type(e).__name__}: {e}"
            summary["sections"][name] = {"error": summary["errors"][name]}
            log(f"  FAILED: {e}\n{traceback.format_exc()}")
        summary["section_seconds"][name] = round(time.perf_counter() - t0, 1)
        if name == "assets" and not ctx.assets:
            break
    summary["total_seconds"] = round(time.perf_counter() - t_start, 1)
    headline(summary)
    (out / "summary.json").write_text(json.dumps(_clean(summary), indent=1))
    plots = R.plots(summary, out / "plots")
    (out / "report.md").write_text(R.markdown(summary, plots))
    log(f"wrote {out / 'summary.json'} and {out / 'report.md'} in {summary['total_seconds']} s")
    return 0


def headline(summary: dict) -> None:
    """Lift the headline figures to the top level of the summary."""
    sec = summary["sections"]

    def get(section, key):
        v = sec.get(section, {})
        return v.get(key) if isinstance(v, dict) else None

    summary["speedup_vs_numpy_reference"] = get("speed", "speedup_vs_numpy_reference")
    summary["ratio_to_gather_floor"] = get("speed", "ratio_to_gather_floor")
    summary["thread_speedup"] = get("speed", "thread_speedup")
    summary["camera_count_cost_ratio"] = get("camera_count", "camera_count_cost_ratio")
    summary["camera_count_cost_ratio_source"] = get("camera_count", "camera_count_cost_ratio_source")
    summary["speedup_vs_plenpy_refocus"] = get("plenpy", "speedup_vs_plenpy_refocus")
    if summary["speedup_vs_plenpy_refocus"] is None and "plenpy" in sec:
        summary["speedup_vs_plenpy_refocus_status"] = sec["plenpy"].get("status") or sec["plenpy"].get("error")
    summary["speedup_vs_direct_render"] = get("speed", "speedup_vs_direct_render")
    dec = (sec.get("scaling") or {}).get("decode") or {}
    summary["decode_realtime_factor"] = dec.get("decode_realtime_factor")
    summary["decode_realtime_factor_atlas"] = dec.get("decode_realtime_factor_atlas")
    rows = list((sec.get("error_vs_time") or {}).get("rows", [])) + list((sec.get("hci") or {}).get("rows", []))
    for scene in {r["scene"] for r in rows}:
        front = {id(r) for r in C.pareto_front([r for r in rows if r["scene"] == scene])}
        for r in rows:
            if r["scene"] == scene:
                r["front"] = id(r) in front
    summary["pareto"] = rows
    cod = sec.get("codecs") or {}
    summary["compression_ratio_at_38db"] = cod.get("best_ratio_at_38db")
    summary["decode_large_atlas_realtime_factor_30fps"] = (cod.get("decode") or {}).get("realtime_factor_30fps")
    rt = sec.get("realtime") or {}
    for key in ("overhead_vs_texture_control_plane", "overhead_vs_texture_control_depth",
                "overhead_vs_texture_control_session_depth", "thread_speedup_min", "texture_control_vs_c", "plane_vs_c",
                "session_depth_vs_c_control", "depth_single_vs_plane", "depth_full_search_vs_plane"):
        summary[key] = rt.get(key)
    fps = rt.get("fps") or {}
    for view, modes in fps.items():
        for mode, v in modes.items():
            summary[f"fps_{view}_{mode}"] = v
    db = (rt.get("session_db_cost_at_references") or {}).get("max_cost_db")
    summary["session_depth_db_below_full"] = db
    summary["session_depth_psnr_vs_full_db"] = (rt.get("session_psnr_vs_full_db") or {}).get("min")
    # with what the kernels need of a decoded frame: the 8-bit atlas, read in place
    summary["decode_large_atlas_realtime_factor_30fps_with_conversion"] = (cod.get("decode") or {}).get(
        "for_kernels_realtime_factor_30fps")
    summary["decode_large_atlas_realtime_factor_30fps_float_tiles"] = (cod.get("decode") or {}).get("float_realtime_factor_30fps")
    # the quality issue's frozen NumPy seed baseline (lfplay.reference.seed) where main has it
    summary["speedup_vs_seed_numpy_baseline"] = rt.get("speedup_vs_seed_numpy_baseline")
    if summary["speedup_vs_seed_numpy_baseline"] is None:
        summary["speedup_vs_seed_numpy_baseline_status"] = rt.get("seed_baseline_status", "realtime section not run")
    vw = sec.get("viewer") or {}
    for key in ("viewer_preview_fps", "viewer_latency_ms_median", "viewer_refine_after_stop_s",
                "viewer_refine_first_after_stop_s", "viewer_first_image_s", "play_fps_512", "play_db_vs_full"):
        summary[key] = vw.get(key)
    summary["objects_ms_per_10k"] = (sec.get("objects") or {}).get("ms_per_10k")
    clu = sec.get("cluster") or {}
    summary["cluster_throughput_2_vs_1_workers"] = clu.get("throughput_2_vs_1_workers")
    summary["cluster_overhead_per_task_ms"] = clu.get("overhead_per_task_ms")
    lr = sec.get("large_rig") or {}
    for key in ("large_rig_cost_ratio", "large_rig_decode_realtime_factor", "large_rig_peak_mb",
                "large_rig_missing_group_frames"):
        summary[key] = lr.get(key)
    su = sec.get("startup") or {}
    for key in ("startup_play_vs_info", "startup_play_full_vs_info", "startup_eval_overhead_vs_info", "startup_help_vs_numpy",
                "startup_play_help_vs_numpy", "startup_compiles_after_warmup"):
        summary[key] = su.get(key)
    summary["goals"] = {}
    for key, (op, goal) in GOALS.items():
        v = summary.get(key)
        met = None if v is None else (v >= goal if op == ">=" else v <= goal)
        summary["goals"][key] = {"goal": f"{op} {goal:g}", "value": v, "met": met}


def _clean(x):
    """JSON-safe: NaN/Inf -> None, numpy scalars -> Python."""
    if isinstance(x, dict):
        return {str(k): _clean(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_clean(v) for v in x]
    if hasattr(x, "item") and not isinstance(x, (str, bytes)):
        try:
            x = x.item()
        except Exception:  # noqa: BLE001
            pass
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x


if __name__ == "__main__":
    sys.exit(main())
