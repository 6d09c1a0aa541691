"""Prepared device check: the same kernels on CUDA against the CPU, and timings.

    python benchmarks/gpu_check.py --out DIR [--quick]

One short script for a machine with a GPU (it exits 3 with a message where Warp finds none):

1. capture: the occlusion scene through a 9x9 rig of 256x256 cameras, path-traced on the GPU
   (``capture(device="cuda")``); one camera also path-traced on the CPU and compared.
2. playback on CUDA against the CPU, same asset: focus plane, depth-based, the refocus fast
   path, depth-based from an 8-bit atlas (a video frame as playback uploads it), and a
   Session along a 90 Hz head path; per mode the max |diff| and the fraction of pixels
   differing by > 1e-3.
3. timings (median of interleaved rounds after a warm-up, compile outside): 1024x1024 mono
   and a 2x1024x1024 stereo pair, plane / depth / session depth, CUDA and CPU.

Writes DIR/gpu_check.json and a few PNGs; prints the JSON. Exit 0 when every comparison is
inside its tolerance, 1 when one is not.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

if __package__ in (None, ""):
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
    __package__ = "benchmarks"

import numpy as np  # noqa: E402

TOL_PIXELS = 0.005  # fraction of pixels allowed to differ by > 1e-3 (near-ties in the search at edges)


def _cmp(a, b) -> dict:
    d = np.abs(np.asarray(a, np.float64) - np.asarray(b, np.float64))
    d = d.max(-1) if d.ndim == 3 else d
    from lfplay.eval.metrics import psnr

    return {"max_abs_diff": float(d.max()), "frac_over_1e-3": float((d > 1e-3).mean()), "psnr_db": float(psnr(a, b)),
            "ok": bool((d > 1e-3).mean() <= TOL_PIXELS)}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", required=True)
    ap.add_argument("--quick", action="store_true", help="5x5 rig of 128 px, 512x512 timings")
    ap.add_argument("--rounds", type=int, default=7)
    ap.add_argument("--dut", default="cuda", help="device under test (cpu: a dry run of this script on a machine without a GPU)")
    args = ap.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    t_start = time.perf_counter()

    def log(msg):
        print(f"[{time.perf_counter() - t_start:6.1f}s] {msg}", flush=True)

    import lfplay
    import lfplay.device as D
    from lfplay.asset.images import write_png
    from lfplay.capture import scenes
    from lfplay.capture.rig_capture import capture
    from lfplay.geometry.camera import Camera, Intrinsics
    from lfplay.geometry.pose import Pose
    from lfplay.playback.session import Session

    from . import common as C
    from .realtime import head_path

    n = D.cuda_count()
    if n == 0 and args.dut != "cpu":
        print("gpu_check: Warp finds no CUDA device here; run this on a machine with a GPU", file=sys.stderr)
        return 3
    import warp as wp

    dut = D.resolve(args.dut)
    res = {"device": str(wp.get_device(dut).name), "device_under_test": dut, "cuda_devices": n, "warp": wp.config.version,
           "machine": C.machine_info(), "checks": {}, "timings": {}}
    sc = scenes.get("occlusion")
    nxy, tile, size = (5, 128, 512) if args.quick else (9, 256, 1024)
    rig = dict(sc.suggested_rig, nx=nxy, ny=nxy, resolution=[tile, tile])

    # 1. path tracer on the GPU against the CPU (one small camera), then the capture on the GPU
    cam = Camera(Pose.look_at((0.1, 0.1, 3.0), (0, 0, 0)), Intrinsics.from_fov(48, 48, 40.0))
    ca, da = scenes.render(sc, cam, spp=4, device="cpu")
    cg, dg = scenes.render(sc, cam, spp=4, device=dut)
    res["checks"]["pathtrace_rgb"] = dict(_cmp(ca, cg), ok=bool(np.median(np.abs(ca - cg)) < 1e-3))
    fin = np.isfinite(da) & np.isfinite(dg)
    res["checks"]["pathtrace_depth"] = {"max_rel_diff": float(np.max(np.abs(da[fin] - dg[fin]) / da[fin])),
                                        "same_hits": bool((np.isfinite(da) == np.isfinite(dg)).mean() > 0.999),
                                        "ok": bool(np.max(np.abs(da[fin] - dg[fin]) / da[fin]) < 1e-3)}
    t0 = time.perf_counter()
    asset = out / "occlusion_gpu.lf"
    capture("occlusion", rig, asset, spp=16, reference_spp=64, progress=False, device=dut)
    res["capture_gpu_s"] = time.perf_counter() - t0
    log(f"captured {nxy}x{nxy} rig of {tile}px on {dut} in {res['capture_gpu_s']:.1f} s")

    # 2. playback on CUDA against the CPU
    pc, pg = lfplay.open(asset, device="cpu"), lfplay.open(asset, device=dut)
    fov = pc.asset.cameras[0].intrinsics.fov_y_deg
    srf = pc.asset.surface
    base = pc.default_pose
    start = Pose(base.position + 0.25 * srf.normal + 0.013 * srf.u_axis + 0.007 * srf.v_axis, base.orientation)
    kw = dict(width=size, height=size, fov_y_deg=fov)
    for mode in ("plane", "depth"):
        a, b = pc.render(start, focus=mode, **kw), pg.render(start, focus=mode, **kw)
        res["checks"][f"player_{mode}"] = _cmp(a.rgb, b.rgb)
        write_png(out / f"{mode}_cuda.png", b.rgb)
        write_png(out / f"{mode}_cpu.png", a.rgb)
    st_c, st_g = pc.state(0), pg.state(0)
    centre = int(np.argmin(np.linalg.norm(st_c.cam_uv, axis=1)))
    rc = pc.asset.cameras[centre]
    rpose = Pose(rc.pose.position + 0.3 * st_c.spacing * srf.u_axis, rc.pose.orientation)
    alpha = 1.5 * st_c.spacing
    a = st_c.render(rpose, rc.intrinsics, focus=pc.focus_distance, alpha=alpha, s=4.0)
    b = st_g.render(rpose, rc.intrinsics, focus=pc.focus_distance, alpha=alpha, s=4.0)
    res["checks"]["refocus"] = _cmp(a[0], b[0])
    # a video frame as playback hands it over: the 8-bit atlas, copied to the GPU as it is
    from lfplay.asset.images import ColourAtlas, pack_atlas
    from lfplay.playback.states import make_state

    tiles = st_c.colour_tiles()
    q = np.round(np.clip(tiles, 0, 1) * 255).astype(np.uint8)
    a8 = ColourAtlas(pack_atlas(q, pc.asset.columns), len(q), pc.asset.columns, q.shape[1], q.shape[2])
    st8 = make_state(pg.asset, a8, pg.asset.load_depth(0), dut)
    k = Intrinsics.from_fov(size, size, fov)
    from lfplay.playback.state import search_for_iterations

    sp = search_for_iterations(*pc.asset.depth_range, 32)
    a = st_c.render(start, k, focus="depth", alpha=alpha, s=4.0, search=sp)
    b = st8.render(start, k, focus="depth", alpha=alpha, s=4.0, search=sp)
    res["checks"]["depth_8bit_atlas"] = _cmp(a[0], b[0])
    poses = head_path(start, 40)
    frames = {}
    for name, p in (("cpu", pc), ("cuda", pg)):
        with Session(p, size, size, fov, focus="depth") as s:
            frames[name] = [s.wait(s.submit(q)).rgb.copy() for q in poses[:6]]
    res["checks"]["session_depth"] = _cmp(frames["cpu"][-1], frames["cuda"][-1])
    log("comparisons: " + json.dumps({k: v["ok"] for k, v in res["checks"].items()}))

    # 3. timings, interleaved; compile and uploads outside (warm-up round)
    eyes = lfplay.StereoRig(0.063).eyes(start)

    def walker(p, stereo):
        s = Session(p, size, size, fov, stereo=stereo, focus="depth")
        it = iter(range(10**9))

        def step():
            s.wait(s.submit(poses[next(it) % len(poses)]))
        return s, step

    sessions = {}
    fns = {}
    for name, p in (("cuda", pg), ("cpu", pc)):
        fns[f"{name}_plane"] = (lambda p=p: p.render(start, focus="plane", **kw))
        fns[f"{name}_depth"] = (lambda p=p: p.render(start, focus="depth", **kw))
        sessions[f"{name}_mono"], fns[f"{name}_session_depth"] = walker(p, False)
        fns[f"{name}_stereo_depth"] = (lambda p=p: [p.render(e, focus="depth", **kw) for e in eyes])
        sessions[f"{name}_stereo"], fns[f"{name}_stereo_session_depth"] = walker(p, True)
    for f in fns.values():
        f()
    pt = C.paired(fns, repeats=args.rounds, warmup=1)
    for s in sessions.values():
        s.close()
    res["timings"] = {"size": f"{size}x{size}", "stereo": f"2x{size}x{size}", "rounds": args.rounds, "ms": pt["ms"],
                      "fps": {k: 1e3 / v for k, v in pt["ms"].items()},
                      "cuda_speedup_vs_cpu": {m: pt["ms"][f"cpu_{m}"] / pt["ms"][f"cuda_{m}"]
                                              for m in ("plane", "depth", "session_depth", "stereo_depth", "stereo_session_depth")},
                      "note": "Player.render / Session wall time per frame, including the copy of the frame back to the host"}
    pc.close()
    pg.close()
    res["total_s"] = time.perf_counter() - t_start
    res["all_ok"] = all(v.get("ok", True) for v in res["checks"].values())
    (out / "gpu_check.json").write_text(json.dumps(res, indent=1, default=float))
    print(json.dumps(res, indent=1, default=float))
    return 0 if res["all_ok"] else 1


if __name__ == "__main__":
    sys.exit(main())
