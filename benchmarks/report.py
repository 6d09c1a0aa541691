"""report.md and the plots of a benchmark summary (matplotlib optional: the ``bench`` extra)."""

from __future__ import annotations

import json
from pathlib import Path


def _f(v, nd=2, unit=""):
    if v is None:
        return "n/a"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, (int, float)):
        if abs(v) >= 1000:
            return f"{v:,.0f}{unit}"
        if abs(v) >= 100:
            return f"{v:.0f}{unit}"
        if abs(v) and abs(v) < 10 ** -nd:
            return f"{v:.2e}{unit}"
        return f"{v:.{nd}f}{unit}"
    return str(v)


def _table(head, rows):
    out = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    out += ["| " + " | ".join(str(c) for c in r) + " |" for r in rows]
    return "\n".join(out)


# -------------------------------------------------------------------------------- plots
def plots(summary: dict, folder: Path) -> dict:
    """Write PNG plots; returns {name: relative path}. Empty when matplotlib is missing."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
        import matplotlib.ticker
    except ImportError:
        return {}
    made = {}
    sec = summary["sections"]
    rows = [r for r in summary.get("pareto", []) if r.get("ms") and r.get("psnr") is not None]
    scenes = sorted({r["scene"] for r in rows})
    if scenes:
        n = len(scenes)
        cols = min(3, n)
        fig, axes = plt.subplots((n + cols - 1) // cols, cols, figsize=(5 * cols, 4 * ((n + cols - 1) // cols)), squeeze=False)
        for ax, scene in zip(axes.flat, scenes):
            rs = [r for r in rows if r["scene"] == scene]
            for mode, mk in (("plane", "o"), ("depth", "s")):
                for codec, col in (("png", None), ("video", None)):
                    sel = [r for r in rs if r["mode"] == mode and ((r["settings"].get("codec", "png") == "png") == (codec == "png"))]
                    if sel:
                        ax.scatter([r["ms"] for r in sel], [r["psnr"] for r in sel], marker=mk if codec == "png" else "^",
                                   label=f"{mode}{'' if codec == 'png' else ' (video)'}", alpha=0.75)
            fr = sorted([r for r in rs if r.get("front")], key=lambda r: r["ms"])
            if fr:
                ax.step([r["ms"] for r in fr], [r["psnr"] for r in fr], where="post", color="k", lw=1, label="Pareto front")
            ax.set_xscale("log")
            ax.xaxis.set_major_formatter(matplotlib.ticker.ScalarFormatter())
            ax.xaxis.set_minor_formatter(matplotlib.ticker.NullFormatter())
            ax.set_xlabel("ms per frame (median)")
            ax.set_ylabel("PSNR dB vs reference (mean over views)")
            ax.set_title(scene)
            ax.grid(alpha=0.3)
            ax.legend(fontsize=7)
        for ax in list(axes.flat)[n:]:
            ax.axis("off")
        fig.tight_layout()
        fig.savefig(folder / "pareto.png", dpi=110)
        plt.close(fig)
        made["pareto"] = "plots/pareto.png"
    sc = sec.get("scaling") or {}
    cc = sec.get("camera_count") or {}
    if sc.get("pixels"):
        fig, axes = plt.subplots(2, 3, figsize=(15, 8))
        ax = axes[0, 0]
        px = [r["pixels"] for r in sc["pixels"]]
        ax.loglog(px, [r["plane_ms"] for r in sc["pixels"]], "o-", label="focus plane")
        ax.loglog(px, [r["depth_ms"] for r in sc["pixels"]], "s-", label="depth")
        ax.loglog(px, [sc["pixels"][0]["plane_ms"] * p / px[0] for p in px], "k:", label="linear")
        ax.set_xlabel("output pixels"), ax.set_ylabel("ms"), ax.set_title("time vs output pixels"), ax.legend(fontsize=8)
        ax = axes[0, 1]
        if cc.get("rows"):
            cams = [r["cameras"] for r in cc["rows"]]
            ax.semilogx(cams, [r["plane_ms"] for r in cc["rows"]], "o-", label="focus plane")
            ax.semilogx(cams, [r["depth_ms"] for r in cc["rows"]], "s-", label="depth")
            ax.set_ylim(bottom=0)
        ax.set_xlabel("cameras in the rig (fixed aperture)"), ax.set_ylabel("ms"), ax.set_title("time vs cameras (planar)"), ax.legend(fontsize=8)
        ax = axes[0, 2]
        ap = sc.get("aperture", [])
        ax.plot([r["aperture_x_spacing"] for r in ap], [r["plane_ms"] for r in ap], "o-", label="focus plane")
        ax.plot([r["aperture_x_spacing"] for r in ap], [r["depth_ms"] for r in ap], "s-", label="depth")
        ax.set_xlabel("aperture radius / camera spacing"), ax.set_ylabel("ms"), ax.set_title("time vs aperture"), ax.legend(fontsize=8)
        it = sc.get("iterations", [])
        ax = axes[1, 0]
        for m, mk in (("march", "o-"), ("bisect", "s-")):
            pts = [(r["iterations"], r[f"{m}_ms"]) for r in it if f"{m}_ms" in r]
            if pts:
                ax.semilogx(*zip(*pts), mk, label=m, base=2)
        ax.set_xlabel("search iterations"), ax.set_ylabel("ms"), ax.set_title("time vs iterations (depth mode)"), ax.legend(fontsize=8)
        ax = axes[1, 1]
        for m, mk in (("march", "o-"), ("bisect", "s-")):
            pts = [(r["iterations"], r[f"{m}_depth_err_median"]) for r in it if r.get(f"{m}_depth_err_median")]
            if pts:
                ax.loglog(*zip(*pts), mk, label=m, base=2)
        ax.set_xlabel("search iterations"), ax.set_ylabel("median |depth error| (m)"), ax.set_title("depth precision vs iterations (plane scene)")
        ax.legend(fontsize=8)
        ax = axes[1, 2]
        dec = (sc.get("decode") or {}).get("rows", [])
        if dec:
            ax.bar([r["atlas"] for r in dec], [r["decode_fps"] for r in dec], color="C2")
            ax.axhline((sc.get("decode") or {}).get("sequence_fps", 24), color="k", ls=":", label="sequence fps")
            ax.legend(fontsize=8)
        ax.set_xlabel("atlas size"), ax.set_ylabel("decoded frames / s"), ax.set_title("H.264 decode vs atlas size")
        for a in axes.flat:
            a.grid(alpha=0.3)
        fig.tight_layout()
        fig.savefig(folder / "scaling.png", dpi=100)
        plt.close(fig)
        made["scaling"] = "plots/scaling.png"
    sp = (sec.get("speed") or {}).get("speed_view")
    if sp:
        labels = ["texture control\n(1 fetch)", "gather floor", "focus plane", "depth", "focus plane\n1 thread", "depth\n1 thread"]
        vals = [sp["texture_control_ms"], sp["gather_floor_ms"], sp["modes"]["plane"]["ms"], sp["modes"]["depth"]["ms"],
                sp["modes"]["plane"]["ms_1_thread"], sp["modes"]["depth"]["ms_1_thread"]]
        fig, ax = plt.subplots(figsize=(8, 4))
        bars = ax.bar(labels, vals, color=["C7", "C7", "C0", "C1", "C0", "C1"])
        for b, v in zip(bars, vals):
            ax.text(b.get_x() + b.get_width() / 2, v, f"{v:.1f} ms\n{v / vals[0]:.1f}x control", ha="center", va="bottom", fontsize=7)
        ax.set_ylabel(f"ms per {sp['size']} frame (median)")
        ax.set_title("render vs its floors")
        ax.set_ylim(0, max(vals) * 1.3)
        fig.tight_layout()
        fig.savefig(folder / "speed.png", dpi=110)
        plt.close(fig)
        made["speed"] = "plots/speed.png"
    return made


def _sphere_line(bs) -> str:
    if not isinstance(bs, dict):
        return "n/a"
    keep = {k: v for k, v in bs.items() if not isinstance(v, (list, dict)) or k.startswith("ms_per_frame")}
    return ", ".join(f"{k} = {json.dumps(v) if isinstance(v, dict) else _f(v, 3)}" for k, v in keep.items())


# ------------------------------------------------------------------------------ markdown
def markdown(s: dict, plots: dict) -> str:
    m = s["machine"]
    sec = s["sections"]
    L = [f"# lfplay benchmark report{' (--quick)' if s.get('quick') else ''}", ""]
    L.append(f"Machine: **{m['cpu']}**, {m['nproc']} cores (nproc), {m.get('mem_gb')} GB; load average at start "
             f"{m.get('loadavg_at_start')} (other work on the machine slows absolute times; ratios are taken in one run). "
             f"{m['platform']}; versions {json.dumps(m['versions'])}. Total run time {s.get('total_seconds')} s "
             f"(per section: {json.dumps(s.get('section_seconds'))}).")
    L.append("")
    L.append("All times are medians over repeated runs after a warm-up (Warp CPU, lfplay's default 2-band threaded launch "
             "unless a row says 1 thread).")
    L.append("")
    # headline
    sp = sec.get("speed") or {}
    pl = sec.get("plenpy") or {}
    cc = sec.get("camera_count") or {}
    dec = ((sec.get("scaling") or {}).get("decode")) or {}
    view = sp.get("speed_view") or {}
    modes = view.get("modes") or {}
    vnr = sp.get("vs_numpy_reference") or {}
    vd = sp.get("vs_direct_render") or {}
    rows = [
        ["speedup_vs_numpy_reference", _f(s.get("speedup_vs_numpy_reference"), 1) + "x", ">= 20x",
         "; ".join(f"{k}: Warp {_f(v['warp_ms'])} ms vs NumPy {_f(v['numpy_ms'])} ms at {v['size']} (max diff {_f(v['max_abs_diff'], 4)})" for k, v in vnr.items())],
        ["ratio_to_gather_floor", _f(s.get("ratio_to_gather_floor")) + "x", "<= 2x",
         f"focus plane {_f(modes.get('plane', {}).get('ms'))} ms vs gather floor {_f(view.get('gather_floor_ms'))} ms at {view.get('size')} "
         f"({_f(view.get('texels_per_pixel'), 1)} texels/pixel); kernel only (minus {_f(view.get('output_copy_ms'))} ms output copy): {_f(sp.get('ratio_to_gather_floor_kernel_only'))}x"],
        ["thread_speedup", _f(s.get("thread_speedup")) + "x", f"<= {m['nproc']}x",
         f"focus plane {_f(modes.get('plane', {}).get('ms_1_thread'))} -> {_f(modes.get('plane', {}).get('ms'))} ms; depth "
         f"{_f(modes.get('depth', {}).get('ms_1_thread'))} -> {_f(modes.get('depth', {}).get('ms'))} ms ({_f(sp.get('thread_speedup_depth'))}x)"],
        ["camera_count_cost_ratio", _f(s.get("camera_count_cost_ratio")), "~1 (flat)", str(s.get("camera_count_cost_ratio_source"))],
        ["speedup_vs_plenpy_refocus", _f(s.get("speedup_vs_plenpy_refocus"), 1) + "x", ">= 50x",
         (f"plenpy {_f((pl.get('plenpy') or {}).get('ms'))} ms vs lfplay {_f(pl.get('lfplay_ms'))} ms (9x9, 512x512)"
          if pl.get("plenpy") else str(pl.get("status") or pl.get("error")))],
        ["speedup_vs_direct_render", _f(s.get("speedup_vs_direct_render"), 0) + "x", "report",
         f"path tracer {_f(vd.get('direct_ms'))} ms at {vd.get('size')}, {vd.get('spp')} spp (capture quality; "
         f"{_f(vd.get('direct_ms_reference_spp'))} ms at the references' {vd.get('reference_spp')} spp) vs light field "
         + ", ".join(f"{k} {_f(v)} ms" for k, v in (vd.get("lightfield_ms") or {}).items()) + " (ratio quoted: depth mode)"],
        ["decode_realtime_factor", _f(s.get("decode_realtime_factor")) + "x", ">= 1x",
         f"{s.get('decode_realtime_factor_atlas')} atlas, {dec.get('codec')}"],
    ]
    L += ["## Headline figures", "", _table(["figure", "value", "goal", "absolute times beside it"], rows), ""]
    g = s.get("goals", {})
    L.append("Goals: " + "; ".join(f"{k} {v['goal']}: {'met' if v['met'] else ('not met' if v['met'] is False else 'n/a')}"
                                   for k, v in g.items()))
    L.append("")
    if s.get("errors"):
        L += ["**Sections that failed:** " + "; ".join(f"{k}: {v}" for k, v in s["errors"].items()), ""]
    # real time: against the texture-mapped control, sessions, fps, threads
    rt = sec.get("realtime") or {}
    if rt.get("ms"):
        ms, rc = rt["ms"], rt.get("ratios_to_control") or {}
        fps = rt.get("fps") or {}
        th = rt.get("thread_speedup") or {}
        sq = rt.get("session_psnr_vs_full_db") or {}
        L += ["## Real time: against the texture-mapped single image (seed 8.2 control)", "",
              "Seed (UE4, its GPU): control 6.14 ms, focus plane 7.27 ms (1.18x), depth-based 8.38 ms (1.36x). "
              "Goals here: plane <= 1.5x, depth <= 3x in a session.", "",
              _table(["render", "ms", "x control", "fps", "threads 1 -> 2", "PSNR vs full depth render"],
                     [["texture-mapped single image (one bilinear fetch/pixel)", _f(ms["texture_control"]), "1.00", "", "", ""],
                      ["focus plane (`overhead_vs_texture_control_plane`)", _f(ms["plane"]), _f(rc.get("plane")),
                       _f((fps.get("mono_512") or {}).get("plane"), 1), _f(th.get("plane")) + "x",
                       _f(rt.get("plane_psnr_vs_full_depth_db"), 1) + " dB"],
                      ["depth-based, single frame (`overhead_vs_texture_control_depth`)", _f(ms["depth"]), _f(rc.get("depth")),
                       _f((fps.get("mono_512") or {}).get("depth"), 1), _f(th.get("depth")) + "x", "(itself)"],
                      ["depth-based, Session on a head path (`overhead_vs_texture_control_session_depth`)",
                       _f(ms["session_depth"]), _f(rc.get("session_depth")), _f((fps.get("mono_512") or {}).get("session_depth"), 1),
                       _f(th.get("session_depth")) + "x", f"median {_f(sq.get('median'), 1)} dB, min {_f(sq.get('min'), 1)} dB"],
                      ["stereo 2x512x512 focus plane", _f(ms["stereo_plane"]), _f(rc.get("stereo_plane")),
                       _f((fps.get("stereo_2x512") or {}).get("plane"), 1), "", ""],
                      ["stereo 2x512x512 depth-based", _f(ms["stereo_depth"]), _f(rc.get("stereo_depth")),
                       _f((fps.get("stereo_2x512") or {}).get("depth"), 1), "", ""],
                      ["stereo 2x512x512 depth-based Session", _f(ms["stereo_session_depth"]), _f(rc.get("stereo_session_depth")),
                       _f((fps.get("stereo_2x512") or {}).get("session_depth"), 1), "",
                       f"median {_f((rt.get('stereo_session_psnr_vs_full_db') or {}).get('median'), 1)} dB"],
                      ["refocus fast path (256x256, on the rig plane)", _f(ms["refocus"]), "", "", _f(th.get("refocus")) + "x", ""],
                      ["sphere focus sphere (200 cameras, 256x256)", _f(ms["sphere_plane"]), "", "", _f(th.get("sphere_plane")) + "x", ""],
                      ["sphere depth-based (200 cameras, 256x256)", _f(ms["sphere_depth"]), "", "", _f(th.get("sphere_depth")) + "x", ""]]
                     + [[f"{m} from an 8-bit atlas (a video frame, read in place) / from float32 tiles", f"{_f(ms.get(f'{m}_8bit'))} / "
                         f"{_f(ms.get(f'{m}_float_tiles'))}", f"{_f((rt.get('cost_of_8bit_atlas') or {}).get(m))}x the float", "", "", ""]
                        for m in ("plane", "depth") if f"{m}_8bit" in ms]),
              f"\nAsset `{rt.get('asset')}`: {rt.get('cameras')} cameras of {rt.get('tile')}x{rt.get('tile')}, output {rt.get('size')}, "
              f"{rt.get('settings')}. Session: {rt.get('head_path')}; every pose fully rendered, no colour reused; "
              f"pixels that ran the full search: {json.dumps(rt.get('session_full_search_fraction'))}, whose depth came "
              f"from the coarse grid (no search): {json.dumps(rt.get('session_coarse_fraction'))}. "
              + _turned_line(rt.get("turned_past_capture")) +
              f"Ratios are medians of per-round ratios over {rt.get('rounds')} interleaved rounds on a shared 2-core "
              "machine (other people's work comes and goes: absolute times are noisy, the ratios much less so).", ""]
        cr = rt.get("cpu_ratios_to_control") or {}
        cm = rt.get("cpu_ms") or {}
        if cr:
            L += ["CPU time per frame (process CPU time, all threads; robust to other work on the machine, which "
                  "only delays it): " + ", ".join(f"{m} {_f(cm.get(m))} ms ({_f(cr.get(m))}x control)" for m in
                                                  ("texture_control", "plane", "depth", "session_depth", "stereo_session_depth")
                                                  if m in cm) + ".", ""]
        L += [f"Thread speed-up: {rt.get('thread_speedup_note')} (cores used by a 2-thread frame: "
              f"{_f(rt.get('cores_used_by_2_thread_frames'))}).", ""]
        cost = rt.get("session_db_cost_at_references") or {}
        if cost.get("rows"):
            L += ["Session fast path against the path-traced held-out views (a head path arriving at each view):", "",
                  _table(["view", "full render dB", "session dB", "cost dB", "session vs full dB", "full-search pixels"],
                         [[r["view"], _f(r["psnr_full"]), _f(r["psnr_session"]), _f(r["cost_db"], 3), _f(r["psnr_session_vs_full"], 1),
                           _f(r["full_search_fraction"], 3)] for r in cost["rows"]]), ""]
        if "speed" in plots:
            L += [f"![speed]({plots['speed']})", ""]
        L += [f"Seed NumPy baseline: {rt.get('seed_baseline_status')}"
              + (f": {_f(rt.get('seed_baseline_ms'))} ms, {_f(rt.get('speedup_vs_seed_numpy_baseline'), 1)}x lfplay's depth mode"
                 if rt.get("seed_baseline_ms") else ""), ""]
    # pareto
    pr = s.get("pareto", [])
    if pr:
        L += ["## Error against run time", "",
              "PSNR / SSIM: mean over the asset's held-out reference views (rendered directly by the path tracer, or the "
              "HCI centre view), ms: median per frame at the reference's resolution. `front` = on the scene's Pareto front.", ""]
        if "pareto" in plots:
            L += [f"![pareto]({plots['pareto']})", ""]
        tr = []
        for r in pr:
            st = ", ".join(f"{k}={v}" for k, v in r.get("settings", {}).items())
            tr.append([r["scene"], r["rig"], r["mode"], st, _f(r.get("psnr")), _f(r.get("ssim"), 4), _f(r.get("ms")),
                       "*" if r.get("front") else "", r.get("error", "")])
        L += [_table(["scene", "rig", "mode", "settings", "PSNR dB", "SSIM", "ms", "front", "note"], tr), ""]
    sph = ((sec.get("error_vs_time") or {}).get("sphere")) or {}
    if sph:
        L += [f"Sphere rigs: {sph.get('status')}" + (f" ({'; '.join(sph.get('notes', []))})" if sph.get("notes") else ""), ""]
    h = sec.get("hci") or {}
    if h:
        L += [f"HCI rows: {h.get('status', h.get('error'))}" + (f" ({'; '.join(h.get('notes', []))})" if h.get("notes") else ""), ""]
    # plenpy
    if pl:
        L += ["## Refocusing peers: plenpy 0.9.2 `get_refocus`", ""]
        if pl.get("plenpy"):
            lp, nv, lv = pl["lfplay_vs_plenpy"], pl["numpy_vs_plenpy"], pl["lfplay_vs_numpy"]
            L += [_table(["implementation", "ms", "x lfplay time", "max |diff| vs plenpy"],
                         [["plenpy get_refocus (own venv: " + json.dumps(pl["plenpy"]["versions"]) + ")", _f(pl["plenpy"]["ms"]),
                           _f(pl["plenpy"]["ms"] / pl["lfplay_ms"], 1), "0"],
                          ["NumPy shift-and-sum (benchmarks/refocus.py)", _f(pl["numpy_shift_and_sum_ms"]),
                           _f(pl["numpy_shift_and_sum_ms"] / pl["lfplay_ms"], 1), _f(nv["max_abs_diff_full"], 3)],
                          ["lfplay focus plane (Warp, 81 cameras, s = 0)", _f(pl["lfplay_ms"]), "1.0",
                           f"{_f(lp['max_abs_diff_interior'], 3)} interior / {_f(lp['max_abs_diff_full'], 3)} full"]]), ""]
            L.append(f"HCI antinous, 9x9 views at 512x512, full uniform aperture, refocus disparity {pl['disparity_px']:.4f} px "
                     f"(median ground-truth disparity; plane at {pl['focus_depth_m']:.4f} m; plenpy slope {pl['plenpy']['slope']:.5f} = "
                     f"d * 8/9, since plenpy shifts view u by (u-4) * 9/8 * slope). Interior = {lp['border_px']} px border left out: "
                     f"there plenpy clamps off-image samples to the edge while lfplay drops cameras whose image does not contain the "
                     f"point. Within 1e-4 on the interior: {_f(lp['within_1e-4_interior'])}. NumPy bridge vs lfplay interior: "
                     f"{_f(lv['max_abs_diff_interior'], 3)}. Venv: {pl.get('venv')}.")
        else:
            L.append(str(pl.get("status") or pl.get("error")))
        L.append("")
    # camera count
    if cc.get("rows"):
        L += ["## Cost against camera count", "",
              _table(["grid", "cameras", "focus plane ms", "depth ms"], [[r["grid"], r["cameras"], _f(r["plane_ms"]), _f(r["depth_ms"])] for r in cc["rows"]]),
              f"\nSynthetic planar rigs (random colour, flat depth), same spacing and aperture ({cc.get('aperture')}), {cc.get('size')} view. "
              f"2,000 vs 200 cameras: " + ", ".join(f"{k} {_f(v)}x" for k, v in cc.get("planar_2000_vs_200", {}).items())
              + f". Sphere (benchmarks/bench_sphere.py): {_sphere_line(cc.get('bench_sphere'))}", ""]
    sc = sec.get("scaling") or {}
    if sc.get("pixels"):
        L += ["## Scaling", ""]
        if "scaling" in plots:
            L += [f"![scaling]({plots['scaling']})", ""]
        L += [_table(["output", "focus plane ms", "ns/px", "depth ms", "ns/px"],
                     [[r["size"], _f(r["plane_ms"]), _f(r["plane_ns_per_px"], 0), _f(r["depth_ms"]), _f(r["depth_ns_per_px"], 0)] for r in sc["pixels"]]), ""]
        L += [_table(["aperture / spacing", "focus plane ms", "depth ms"],
                     [[r["aperture_x_spacing"], _f(r["plane_ms"]), _f(r["depth_ms"])] for r in sc.get("aperture", [])]), ""]
        L += [_table(["iterations", "march ms", "march depth err (m)", "bisect ms", "bisect depth err (m)"],
                     [[r["iterations"], _f(r.get("march_ms")), _f(r.get("march_depth_err_median"), 4), _f(r.get("bisect_ms")),
                       _f(r.get("bisect_depth_err_median"), 4)] for r in sc.get("iterations", [])]), "", sc.get("iterations_note", ""), ""]
        if dec.get("rows"):
            L += [_table(["atlas", "ms/frame", "decode fps", "x sequence fps", "file bytes"],
                         [[r["atlas"], _f(r["ms_per_frame"]), _f(r["decode_fps"], 1), _f(r["realtime_factor"]), r["bytes"]] for r in dec["rows"]]),
                  f"\n{dec.get('codec')}; sequence {dec.get('sequence_fps')} fps.", ""]
    cod = sec.get("codecs") or {}
    if cod.get("rows"):
        L += ["## Compression: video-packed atlases", "",
              f"Source: {cod.get('source')}; renders: {cod.get('render')}. Ratio: raw 8-bit RGB atlases / colour "
              "video bytes. Goal: >= 100:1 at >= 38 dB render PSNR, and decoding a 2048x2048 atlas at >= 2x real "
              "time at 30 fps.", "",
              _table(["codec", "crf", "pix_fmt", "ratio", "atlas PSNR dB", "render PSNR dB (min)", "depth max rel. err"],
                     [[r["codec"], r["crf"], r["pix_fmt"], _f(r["ratio"], 0) + ":1", _f(r["atlas_psnr"]),
                       f"{_f(r['render_psnr'])} ({_f(r['render_psnr_min'])})", _f(r.get("depth_max_rel_error"))]
                      for r in cod["rows"]]), "",
              f"Best ratio at >= 38 dB: {_f(cod.get('best_ratio_at_38db'), 0)}:1 ({cod.get('best_setting_at_38db')}). "
              f"Decode {cod['decode']['atlas']} ({cod['decode']['codec']}, reader opened outside the timing): "
              f"{_f(cod['decode']['decode_fps'], 1)} fps = {_f(cod['decode']['realtime_factor_30fps'])}x real time at "
              f"30 fps to RGB8; {_f(cod['decode'].get('decode_for_kernels_fps'), 1)} fps "
              f"({_f(cod['decode'].get('for_kernels_realtime_factor_30fps'))}x) handed to the kernels as playback "
              f"does (the 8-bit atlas, read in place); {_f(cod['decode'].get('decode_float_fps'), 1)} fps "
              f"({_f(cod['decode'].get('float_realtime_factor_30fps'))}x) converted to float32 tiles instead."
              + (f" Depth {dd['atlas']} ({dd['codec']}, {dd['tiles']}): decode {_f(dd['decode_fps'], 1)} fps "
                 f"({_f(dd['realtime_factor_30fps'])}x); with the one-pass lookup into the kernels' depth tiles "
                 f"{_f(dd['for_kernels_fps'], 1)} fps ({_f(dd['for_kernels_realtime_factor_30fps'])}x); with the four "
                 f"NumPy passes before it {_f(dd['four_pass_fps'], 1)} fps ({_f(dd['four_pass_realtime_factor_30fps'])}x)."
                 if (dd := cod.get("depth_decode")) else ""), ""]
    mem = sec.get("memory") or {}
    if mem.get("rows"):
        L += ["## Peak memory against sequence length", "",
              _table(["frames", "peak RSS MB", "RSS after first frame MB", "ms/frame"],
                     [[r["frames"], _f(r.get("peak_rss_mb"), 1), _f(r.get("after_first_frame_mb"), 1), _f(r.get("ms_per_frame"))] if "error" not in r
                      else [r["frames"], r["error"], "", ""] for r in mem["rows"]]),
              f"\nPlayed every frame (depth mode, 128x128) via {mem.get('via')}; {mem.get('asset')}. Peak growth from the "
              f"shortest to the longest sequence: {_f(mem.get('peak_growth_mb'), 1)} MB.", ""]
    stb = sec.get("stability") or {}
    if stb.get("rows"):
        L += ["## Stability (stiff cases)", "",
              _table(["case", "finite", "coverage", "max |Warp - NumPy ref|", "pixels > 1e-3", "note"],
                     [[r["case"], _f(r.get("finite")), _f(r.get("coverage_mean"), 3), _f(r.get("max_abs_diff_vs_reference"), 4),
                       _f(r.get("frac_pixels_over_1e-3"), 3), r.get("error", "")] for r in stb["rows"]]),
              f"\nAll Warp outputs finite: **{_f(stb.get('all_finite'))}** ({stb.get('size')} views of `{stb.get('asset')}`; "
              "the stability tests themselves belong to another engineer).", ""]
    cor = sec.get("corpus") or {}
    if cor.get("scenes"):
        from benchmarks.corpus_bench import markdown as corpus_markdown

        L += [corpus_markdown(cor), ""]
    a = (sec.get("assets") or {}).get("assets", [])
    if a:
        L += ["## Assets", "", _table(["scene", "rig", "tile", "spp", "reference spp", "from cache", "capture s"],
                                     [[x["scene"], x["rig"], x["res"], x["spp"], x["ref_spp"], _f(x["cached"]), _f(x.get("capture_s"))] for x in a]), ""]
    return "\n".join(L) + "\n"


def _turned_line(tp) -> str:
    """The realtime report's sentences on the head path turned past the capture (``_turned``)
    and on the view looking away from it."""
    if not tp:
        return ""
    ms, r = tp["ms"], tp["ratio_to_facing"]
    out = (f"Turned past the capture (frame {tp['frame']} of the head path, {tp['turned_deg']:.0f} degrees, "
           f"{100 * tp['uncovered_fraction']:.0f} % of the session frame uncovered, {100 * tp['fallback_fraction']:.0f} % "
           f"from the fallback camera): plane {_f(ms['plane'])} ms ({_f(r['plane'])}x facing it), depth "
           f"{_f(ms['depth'])} ms ({_f(r['depth'])}x), session {_f(ms['session_depth'])} ms ({_f(r['session_depth'])}x). ")
    aw = tp.get("looking_away")
    if aw:
        out += (f"Looking away ({aw['turned_deg']:.0f} degrees from the path's start, {100 * aw['covered_fraction']:.0f} % "
                f"of the frame covered): plane {_f(aw['ms']['plane'])} ms ({_f(aw['ratio_to_facing']['plane'])}x facing), "
                f"depth {_f(aw['ms']['depth'])} ms ({_f(aw['ratio_to_facing']['depth'])}x). ")
    return out


# ------------------------------------------------------------------- benchmarks/README.md table
README = Path(__file__).resolve().parent / "README.md"
TABLE_BEGIN = "<!-- results-table: begin (python benchmarks/report.py DIR/summary.json --update-readme) -->"
TABLE_END = "<!-- results-table: end -->"
# (summary key, unit) of the results table, in the order benchmarks/README.md explains them
TABLE_KEYS = [
    ("speedup_vs_numpy_reference", "x"), ("speedup_vs_seed_numpy_baseline", "x"), ("speedup_vs_plenpy_refocus", "x"),
    ("speedup_vs_direct_render", "x"), ("ratio_to_gather_floor", "x"), ("thread_speedup", "x"),
    ("thread_speedup_min", "x"), ("camera_count_cost_ratio", "x"),
    ("overhead_vs_texture_control_plane", "x"), ("overhead_vs_texture_control_depth", "x"),
    ("overhead_vs_texture_control_session_depth", "x"),
    ("fps_mono_512_plane", "fps"), ("fps_mono_512_depth", "fps"), ("fps_mono_512_session_depth", "fps"),
    ("fps_stereo_2x512_plane", "fps"), ("fps_stereo_2x512_depth", "fps"), ("fps_stereo_2x512_session_depth", "fps"),
    ("session_depth_db_below_full", "dB"), ("session_depth_psnr_vs_full_db", "dB"),
    ("decode_realtime_factor", "x"), ("decode_large_atlas_realtime_factor_30fps", "x"),
    ("decode_large_atlas_realtime_factor_30fps_with_conversion", "x"),
    ("decode_large_atlas_realtime_factor_30fps_float_tiles", "x"), ("compression_ratio_at_38db", ":1"),
    ("cluster_throughput_2_vs_1_workers", "x"), ("cluster_overhead_per_task_ms", "ms"),
    ("texture_control_vs_c", "x"), ("plane_vs_c", "x"), ("session_depth_vs_c_control", "x"),
    ("depth_single_vs_plane", "x"), ("depth_full_search_vs_plane", "x"),
    ("viewer_preview_fps", "fps"), ("viewer_latency_ms_median", "ms"), ("viewer_refine_after_stop_s", "s"),
    ("viewer_first_image_s", "s"), ("play_fps_512", "fps"), ("play_db_vs_full", "dB"),
    ("large_rig_cost_ratio", "x"), ("large_rig_decode_realtime_factor", "x"), ("large_rig_peak_mb", "MB"),
    ("large_rig_missing_group_frames", "frames"),
    ("startup_play_vs_info", "x"), ("startup_play_full_vs_info", "x"), ("startup_eval_overhead_vs_info", "x"),
    ("startup_help_vs_numpy", "x"), ("startup_play_help_vs_numpy", "x"), ("startup_compiles_after_warmup", "modules"),
]


def results_table(s: dict) -> str:
    """The results table of benchmarks/README.md from a run's summary: the machine, then one row
    per headline key (value, goal, whether it is met), the best PSNR of each scene and focus mode
    on the error-against-time grid, and the real-time-object queries."""
    m = s.get("machine") or {}
    v = m.get("versions") or {}
    load = m.get("loadavg_at_start")
    L = [f"Machine: **{m.get('cpu', 'unknown CPU')}**, {m.get('nproc')} cores, {m.get('mem_gb')} GB; load average at "
         f"start {'/'.join(str(x) for x in load) if load else 'n/a'}; {m.get('platform')}; Python {v.get('python')}, "
         f"NumPy {v.get('numpy')}, Warp {v.get('warp')}, PyAV {v.get('av')}. "
         f"`python benchmarks/run.py{' --quick' if s.get('quick') else ''}`: {s.get('total_seconds')} s "
         f"({', '.join(f'{k} {t}' for k, t in (s.get('section_seconds') or {}).items())}).", ""]
    goals = s.get("goals") or {}
    rows = []
    for key, unit in TABLE_KEYS:
        g = goals.get(key) or {}
        val = s.get(key)
        shown = "not run" if val is None else (f"{_f(val)}:1" if unit == ":1" else f"{_f(val)} {unit}".replace(" x", "x"))
        met = g.get("met")
        rows.append([f"`{key}`", shown, g.get("goal", ""), "" if not g else ("yes" if met else ("no" if met is False else "n/a"))])
    best = {}
    for r in s.get("pareto") or []:
        if r.get("psnr") is None or r.get("error"):
            continue
        k = (r["scene"], r["mode"])
        if k not in best or r["psnr"] > best[k]["psnr"]:
            best[k] = r
    for (scene, mode), r in sorted(best.items()):
        st = ", ".join(f"{a}={b}" for a, b in (r.get("settings") or {}).items())
        rows.append([f"`pareto` {scene}, {mode}: best PSNR", f"{_f(r['psnr'])} dB, {_f(r.get('ms'))} ms", "", st])
    for q, ms in ((s.get("objects_ms_per_10k") or {}).items()):
        rows.append([f"`objects_ms_per_10k.{q}`", f"{_f(ms)} ms", "", ""])
    errors = s.get("errors") or {}
    L.append(_table(["key", "value", "goal", "met / settings"], rows))
    if errors:
        L += ["", "Sections that failed: " + "; ".join(f"{k}: {e}" for k, e in errors.items())]
    return "\n".join(L)


def update_readme(summary: dict, readme: Path = README) -> None:
    """Rewrite the results table between ``TABLE_BEGIN`` and ``TABLE_END`` in ``readme``."""
    text = Path(readme).read_text(encoding="utf-8")
    a, b = text.find(TABLE_BEGIN), text.find(TABLE_END)
    if a < 0 or b < a:
        raise ValueError(f"{readme}: expected the markers {TABLE_BEGIN!r} and {TABLE_END!r}, in that order")
    new = text[:a + len(TABLE_BEGIN)] + "\n" + results_table(summary) + "\n" + text[b:]
    Path(readme).write_text(new, encoding="utf-8")


def main(argv=None) -> int:
    import argparse
    import sys

    ap = argparse.ArgumentParser(description="benchmark report of a run's summary.json")
    ap.add_argument("summary", help="summary.json written by benchmarks/run.py")
    ap.add_argument("--update-readme", action="store_true",
                    help="rewrite the results table in benchmarks/README.md (else print it)")
    ap.add_argument("--readme", default=str(README), help="the README whose table to rewrite (default: %(default)s)")
    a = ap.parse_args(argv)
    try:
        s = json.loads(Path(a.summary).read_text(encoding="utf-8"))
    except (OSError, ValueError) as e:
        print(f"report.py: cannot read {a.summary}: {e}", file=sys.stderr)
        return 2
    if not a.update_readme:
        print(results_table(s))
        return 0
    try:
        update_readme(s, Path(a.readme))
    except (OSError, ValueError) as e:
        print(f"report.py: {e}", file=sys.stderr)
        return 2
    print(f"report.py: rewrote the results table in {a.readme}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
