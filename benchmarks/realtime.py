"""The real-time section: cost over the seed's texture-mapped control at 512x512 from a
9x9 rig of 256x256 cameras, a Session along a 90 Hz head path, frames per second mono and
stereo, and the thread speed-up of every mode.

Every time here comes from interleaved rounds (control, plane, depth, session, ... then the
1-thread runs, round after round) on the shared machine: ratios are medians of per-round
ratios, times are medians, so load from other work largely cancels in the ratios.
"""

from __future__ import annotations

import time

import numpy as np

from . import common as C

RIG = {"nx": 9, "ny": 9, "resolution": [256, 256]}  # on the occlusion scene's suggested rig (spacing 0.1 m)
SIZE = 512
HZ, SPEED, TURN = 90.0, 0.5, 60.0  # head path: poses 1/90 s apart, 0.5 m/s, 60 deg/s
AWAY = 90.0  # ``_turned``'s view looking away from the capture (yaw from the path's start, degrees)


def rig_asset(ctx):
    """The occlusion scene through a 9x9 rig of 256x256 cameras (4 spp: depth is exact at any
    spp, colour noise only sets the PSNR ceiling), with reference views; cached."""
    from lfplay.capture import scenes
    from lfplay.capture.rig_capture import capture

    sc = scenes.get("occlusion")
    rig = dict(sc.suggested_rig, **RIG)
    spp, ref_spp = 4, 16
    key = C.cache_key(scene="occlusion", rig=rig, spp=spp, ref_spp=ref_spp, v=1)
    out = ctx.cache / f"occlusion_9x9_256px_{spp}spp_{key}"
    info = {"scene": "occlusion", "rig": "9x9 planar", "res": 256, "spp": spp, "ref_spp": ref_spp, "cached": out.is_dir()}
    if not out.is_dir():
        t0 = time.perf_counter()
        capture("occlusion", rig, out, spp=spp, reference_spp=ref_spp, progress=False)
        info["capture_s"] = round(time.perf_counter() - t0, 1)
        ctx.log(f"  captured {out.name} in {info['capture_s']} s")
    C.store_choices(out)  # as lfplay capture does: playback cross-validates nothing
    return out, info


def head_path(start, n: int, hz=HZ, speed=SPEED, turn_deg_s=TURN, direction=(1.0, 0.3, 0.0), end=False):
    """n poses 1/hz apart: the head moves at ``speed`` along ``direction`` and turns (yaw) at
    ``turn_deg_s`` from ``start`` (a Pose); with ``end`` the path arrives at ``start`` instead."""
    from lfplay.geometry.pose import Pose, matrix_to_quat

    dirn = np.asarray(direction, float) / np.linalg.norm(direction)
    rot0 = start.rotation
    out = []
    for f in range(n):
        s = (f - (n - 1)) if end else f
        a = np.radians(turn_deg_s * s / hz)
        yaw = np.array([[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]])
        r = yaw @ rot0
        out.append(Pose(start.position + dirn * speed * s / hz, matrix_to_quat(r)))
    return out


def section(ctx) -> dict:
    import lfplay
    from lfplay.geometry.camera import Intrinsics
    from lfplay.geometry.pose import Pose
    from lfplay.playback.settings import DEFAULT_APERTURE
    from lfplay.playback.session import Session
    from lfplay.playback.state import search_for_iterations

    from .floor import run_texture_control

    path, info = rig_asset(ctx)
    player = lfplay.open(path)
    a = player.asset
    st = player.state(0, need_depth=True)
    fov = a.cameras[0].intrinsics.fov_y_deg
    k = Intrinsics.from_fov(SIZE, SIZE, fov)
    # the viewer 0.25 m behind the rig plane, a little off the centre camera, looking into the scene
    srf = a.surface
    base = player.default_pose
    start = Pose(base.position + 0.25 * srf.normal + 0.013 * srf.u_axis + 0.007 * srf.v_axis, base.orientation)
    rounds = 7 if ctx.quick else 11
    warm = 3
    poses = head_path(start, warm + 2 * rounds + 4)
    fdist = player.focus_distance
    centre = int(np.argmin(np.linalg.norm(st.cam_uv, axis=1)))
    near, far = a.depth_range
    sp = search_for_iterations(near, far, 16, "march")
    alpha = DEFAULT_APERTURE * st.spacing
    # the settings, pinned: depth mode's own default aperture is chosen per capture
    # (lfplay.playback.crossval) and may be wider
    kw = dict(width=SIZE, height=SIZE, fov_y_deg=fov, aperture_radius=alpha, aperture_exponent=4.0, iterations=16)
    ctrl_out = run_texture_control(st, start, k, focus=fdist, cam=centre)

    # the session callables render the next pose of the head path on each call
    class Walker:
        def __init__(self, stereo, threads=None):
            self.i = 0
            self.frames = []
            self.threads = threads
            self.s = Session(player, SIZE, SIZE, fov, stereo=stereo, focus="depth", threads=threads,
                             aperture_radius=alpha, aperture_exponent=4.0, iterations=16)

        def __call__(self):
            p = poses[self.i % len(poses)]
            f = self.s.wait(self.s.submit(p))
            self.frames.append((self.i % len(poses), f))
            self.i += 1

    mono, stereo, mono1 = Walker(False), Walker(True), Walker(False, threads=1)

    # the single-frame modes walk the same path (each call the next pose), so that every mode
    # renders the same views
    def along(render):
        it = iter(range(10**9))
        return lambda: render(poses[(warm + next(it)) % len(poses)])

    def stereo_pair(pose, **kw_):  # as the API renders a pair (Player.render_eyes: both eyes at once)
        return player.render_eyes(lfplay.StereoRig(0.063).eyes(pose), **kw_, **kw)

    # refocus fast path: on the rig plane with a camera's own orientation and intrinsics (256x256)
    cam = a.cameras[centre]
    rpose = Pose(cam.pose.position + 0.3 * st.spacing * srf.u_axis, cam.pose.orientation)
    rk = cam.intrinsics
    assert st._refocus_shifts(rpose, rk, fdist, alpha, 4.0) is not None
    sph = _sphere_state()
    # the same frame as a video asset hands it to the kernels: the 8-bit atlas read in place
    from lfplay.asset.images import ColourAtlas, pack_atlas
    from lfplay.playback.states import make_state

    q = np.round(np.clip(st.colour_tiles(), 0, 1) * 255).astype(np.uint8)
    st8 = make_state(a, ColourAtlas(pack_atlas(q, a.columns), len(q), a.columns, q.shape[1], q.shape[2]), a.load_depth(0))
    fns = {
        "texture_control": lambda: run_texture_control(st, start, k, focus=fdist, cam=centre, out=ctrl_out),
        "plane": along(lambda q: player.render(q, focus="plane", **kw)),
        "depth": along(lambda q: player.render(q, focus="depth", **kw)),
        "depth_full_search": along(lambda q: player.render(q, focus="depth", settings=lfplay.RenderSettings(coarse=False), **kw)),
        "session_depth": mono,
        "stereo_plane": along(lambda q: stereo_pair(q, focus="plane")),
        "stereo_depth": along(lambda q: stereo_pair(q, focus="depth")),
        "stereo_session_depth": stereo,
        "refocus": lambda: st.render(rpose, rk, focus=fdist, alpha=alpha, s=4.0),
        "plane_8bit": along(lambda q: st8.render(q, k, focus=fdist, alpha=alpha, s=4.0)),
        "depth_8bit": along(lambda q: st8.render(q, k, focus="depth", alpha=alpha, s=4.0, search=sp)),
        "plane_float_tiles": along(lambda q: st.render(q, k, focus=fdist, alpha=alpha, s=4.0)),
        "depth_float_tiles": along(lambda q: st.render(q, k, focus="depth", alpha=alpha, s=4.0, search=sp)),
        "sphere_plane": lambda: sph[0].render(sph[1], sph[2], focus=0.5, alpha=sph[0].spacing * 1.5, s=4.0),
        "sphere_depth": lambda: sph[0].render(sph[1], sph[2], focus="depth", alpha=sph[0].spacing * 1.5, s=4.0, search=sph[3]),
        "plane_1t": along(lambda q: player.render(q, focus="plane", threads=1, **kw)),
        "depth_1t": along(lambda q: player.render(q, focus="depth", threads=1, **kw)),
        "session_depth_1t": mono1,
        "refocus_1t": lambda: st.render(rpose, rk, focus=fdist, alpha=alpha, s=4.0, threads=1),
        "sphere_plane_1t": lambda: sph[0].render(sph[1], sph[2], focus=0.5, alpha=sph[0].spacing * 1.5, s=4.0, threads=1),
        "sphere_depth_1t": lambda: sph[0].render(sph[1], sph[2], focus="depth", alpha=sph[0].spacing * 1.5, s=4.0,
                                                 search=sph[3], threads=1),
    }
    for _ in range(warm):  # kernels loaded, session histories in steady state
        for name in ("session_depth", "stereo_session_depth", "session_depth_1t"):
            fns[name]()
    # untimed: the control (2 threads) for ~30 ms before each round
    pt = _paired_cpu(fns, repeats=rounds, warmup=1, prime=lambda: [fns["texture_control"]() for _ in range(4)])
    ms, rt = pt["ms"], pt["ratios_to_first"]
    full_frac = [w.s.temporal[0].stats.full_fraction for w in (mono, stereo)]
    coarse_frac = [w.s.temporal[0].stats.coarse_fraction for w in (mono, stereo)]
    for w in (mono, stereo, mono1):
        w.s.close()

    # quality of every timed session frame against the full single-frame render of its pose
    def full(pose):
        return player.render(pose, focus="depth", **kw).rgb

    db_mono = [C.psnr(f.rgb, full(poses[i])) for i, f in mono.frames[warm + 1:]]
    db_stereo = []
    for i, f in stereo.frames[warm + 1:][:4]:
        left, right = lfplay.StereoRig(0.063).eyes(poses[i])
        db_stereo.append(C.psnr(f.rgb, np.concatenate([full(left), full(right)], axis=1)))
    plane_db = C.psnr(player.render(start, focus="plane", **kw).rgb, full(start))
    cost = _db_cost_at_references(player, sp, alpha)
    c_twin = _against_c(ctx, st, start, k, fdist, centre, alpha, rounds)
    seed = _seed_baseline(player, start, k, near, far, ms["depth"], ctx)
    turned = _turned(player, start, kw, ms)

    # how many cores the machine gave this process while a 2-thread frame ran: on a loaded
    # shared machine (Linux shares CPU per session, not per thread) the speed-up cannot show
    c0, w0 = time.process_time(), time.perf_counter()
    for _ in range(3):
        fns["depth"]()
    cores = (time.process_time() - c0) / (time.perf_counter() - w0)
    thread = {m: rt[f"{m}_1t"] / rt[m] for m in ("plane", "depth", "session_depth", "refocus", "sphere_plane", "sphere_depth")}
    fps = {
        "mono_512": {m: 1e3 / ms[m] for m in ("plane", "depth", "session_depth")},
        "stereo_2x512": {m: 1e3 / ms[f"stereo_{m}"] for m in ("plane", "depth", "session_depth")},
    }
    return {
        "asset": path.name, "asset_info": info, "cameras": len(a.cameras), "tile": 256, "size": f"{SIZE}x{SIZE}",
        "settings": f"aperture {DEFAULT_APERTURE} spacings, exponent 4, 16 iterations (march), occlusion on",
        "head_path": f"poses 1/{HZ:g} s apart, {SPEED} m/s, {TURN:g} deg/s, from 0.25 m behind the rig",
        "rounds": rounds, "ms": ms, "ratios_to_control": rt, "cpu_ms": pt["cpu_ms"],
        "cpu_ratios_to_control": pt["cpu_ratios_to_first"],
        "overhead_vs_texture_control_plane": rt["plane"],
        "overhead_vs_texture_control_depth": rt["depth"],
        "overhead_vs_texture_control_session_depth": rt["session_depth"],
        "session_psnr_vs_full_db": {"median": float(np.median(db_mono)), "min": float(np.min(db_mono)), "frames": len(db_mono)},
        "stereo_session_psnr_vs_full_db": {"median": float(np.median(db_stereo)), "min": float(np.min(db_stereo))},
        "session_full_search_fraction": {"mono": full_frac[0], "stereo_left": full_frac[1]},
        # of the last frame: pixels whose depth came from the coarse grid (no search)
        "session_coarse_fraction": {"mono": coarse_frac[0], "stereo_left": coarse_frac[1]},
        "plane_psnr_vs_full_depth_db": plane_db,
        "fps": fps,
        "psnr_vs_full_quality_db": {"plane": plane_db, "depth": None, "session_depth": float(np.median(db_mono))},
        "thread_speedup": thread, "thread_speedup_min": min(thread.values()),
        "cores_used_by_2_thread_frames": cores,
        "thread_speedup_note": ("measured" if cores > 1.6 else
                                f"not measurable in this run: a 2-thread frame got {cores:.2f} cores of CPU time per "
                                "second of wall time (the machine is busy with other work)"),
        "session_db_cost_at_references": cost,
        # a video asset's frame (8-bit atlas read in place) against float32 tiles, same kernels and views
        "cost_of_8bit_atlas": {m: C.ratio(rt[f"{m}_8bit"], rt[f"{m}_float_tiles"]) for m in ("plane", "depth")},
        "turned_past_capture": turned,
        # the control and the focus-plane run kernel against their C twins (benchmarks/c_twin):
        # Warp time / C time, one thread each, CPU time, median of interleaved rounds; None
        # where the twins could not be built (c_twin["skipped"] says why)
        "texture_control_vs_c": c_twin.get("texture_control", {}).get("ratio"),
        "plane_vs_c": c_twin.get("plane", {}).get("ratio"),
        # a single depth frame (no session: coarse to fine) over the focus plane's frame, the same
        # poses in the same interleaved rounds; and the full search of every pixel, likewise
        "depth_single_vs_plane": C.ratio(rt["depth"], rt["plane"]),
        "depth_full_search_vs_plane": C.ratio(rt["depth_full_search"], rt["plane"]),
        # a session's depth frame on one thread over the C texture control (one thread, CPU time)
        "session_depth_vs_c_control": (C.ratio(pt["cpu_ms"]["session_depth_1t"], c_twin["texture_control"]["c_ms"])
                                       if "texture_control" in c_twin and "c_ms" in c_twin["texture_control"] else None),
        "c_twin": c_twin,
        **seed,
    }


def _against_c(ctx, st, pose, k, focus: float, cam: int, alpha: float, rounds: int) -> dict:
    """The texture control and the focus-plane run kernel (``render_focus_fast``, no output
    copy or fill) against their C twins on this view, one thread each: the arms alternate
    within a round and are timed by the calling thread's CPU time (the load of other work on
    a shared machine does not inflate it); ratios are medians of the rounds' Warp / C. With
    each twin's largest difference from the Warp output (rounding) and the pixels the plane's
    twin leaves to the general kernel (not in it)."""
    from lfplay.playback.planar import FOCUS_SPAN
    from lfplay.playback.state import EVEN_SPLIT

    from .c_twin import FLAGS
    from .c_twin.twins import focus_plane_twin, interleaved_ratio, texture_control_twin
    from .floor import run_texture_control

    ctrl = texture_control_twin(st, pose, k, focus=focus, cam=cam, threads=1)
    if isinstance(ctrl, str):
        ctx.log(f"  C twins skipped: {ctrl}")
        return {"skipped": ctrl}
    out = {"threads": 1, "clock": "thread CPU time", "compiler": "cc " + " ".join(FLAGS)}
    c_call, c_out = ctrl
    w_out = run_texture_control(st, pose, k, focus=focus, cam=cam, threads=1)
    c_call()
    r = interleaved_ratio(lambda: run_texture_control(st, pose, k, focus=focus, cam=cam, out=w_out, threads=1), c_call,
                          rounds=rounds, clock=time.thread_time)
    out["texture_control"] = {"ratio": r["ratio"], "warp_ms": r["a_ms"], "c_ms": r["b_ms"],
                              "max_abs_diff": float(np.abs(w_out.numpy() - c_out).max())}
    plane = focus_plane_twin(st, pose, k, focus=focus, alpha=alpha, s=4.0, span=FOCUS_SPAN, threads=1)
    if isinstance(plane, str):
        out["plane"] = {"skipped": plane}
        return out
    p_call, p_out = plane
    bufs = st._outputs(k)
    args = [st.rig, st.colour, st.depth, float(focus), float(alpha), 4.0]

    def warp_plane():
        st._launch(st.kernels.render_focus_fast, pose, k, args, 1, out=bufs, span=FOCUS_SPAN, split=EVEN_SPLIT,
                   finish=False)

    warp_plane()
    missed = int(p_call())
    r = interleaved_ratio(warp_plane, p_call, rounds=rounds, clock=time.thread_time)
    done = np.abs(p_out).sum(axis=-1) > 0
    out["plane"] = {"ratio": r["ratio"], "warp_ms": r["a_ms"], "c_ms": r["b_ms"], "pixels_left_to_general": missed,
                    "max_abs_diff": float(np.abs(bufs[0].numpy() - p_out)[done].max()) if done.any() else None}
    ctx.log(f"  against C (1 thread): texture control {out['texture_control']['ratio']:.2f}x, "
            f"focus plane {r['ratio']:.2f}x")
    return out


# the head path walked on to this frame: the head turned TURN * TURNED / HZ degrees, most of the
# view past the capture (the fallback camera across the rig, the extra depth search)
TURNED = 60


def _turned(player, start, kw, ms) -> dict:
    """ms of each mode (2 threads, medians of a few frames, not interleaved) where the head path
    has turned past the capture, and their ratio to the same modes facing it (the interleaved
    medians above): what a user turning their head away sees the frame time do."""
    from lfplay.playback.temporal import TemporalDepth

    poses = head_path(start, TURNED + 1)
    pose = poses[TURNED]

    def median_ms(fn, n):
        return C.timeit(fn, repeats=n, warmup=0)["ms"]

    out = {"plane": median_ms(lambda: player.render(pose, focus="plane", **kw), 5),
           "depth": median_ms(lambda: player.render(pose, focus="depth", **kw), 2)}
    tm = TemporalDepth()
    ts = []
    for q in poses[TURNED - 12:]:  # a session walking into the turn, its last frames timed
        t0 = time.perf_counter()
        f = player.render(q, focus="depth", temporal=tm, **kw)
        ts.append((time.perf_counter() - t0) * 1e3)
    out["session_depth"] = float(np.median(ts[-5:]))
    # the head turned 90 degrees from the start, looking along the rig plane: nothing there that a
    # camera saw (the frame is coverage 0); what the frame costs to say so
    away = head_path(start, 2, hz=1.0, speed=0.0, turn_deg_s=AWAY)[1]  # one step of AWAY degrees, in place
    f_away = player.render(away, focus="depth", **kw)
    away_ms = {"plane": median_ms(lambda: player.render(away, focus="plane", **kw), 5),
               "depth": median_ms(lambda: player.render(away, focus="depth", **kw), 3)}
    return {"frame": TURNED, "turned_deg": TURN * TURNED / HZ, "uncovered_fraction": float((f.coverage <= 0).mean()),
            "fallback_fraction": float(((f.coverage > 0) & (f.coverage < 1)).mean()), "ms": out,
            "ratio_to_facing": {m: C.ratio(v, ms[m]) for m, v in out.items()},
            "looking_away": {"turned_deg": AWAY, "covered_fraction": float((f_away.coverage > 0).mean()), "ms": away_ms,
                             "ratio_to_facing": {m: C.ratio(v, ms[m]) for m, v in away_ms.items()}}}


def _seed_baseline(player, pose, k, near, far, depth_ms, ctx) -> dict:
    """The quality issue's frozen NumPy seed renderer (``benchmarks/seed_baseline.py``, once it
    is on main) on the same view, against lfplay's depth mode (time measured above)."""
    import importlib
    import importlib.util

    if importlib.util.find_spec("benchmarks.seed_baseline") is None:
        return {"seed_baseline_status": "benchmarks/seed_baseline.py (the quality issue's frozen NumPy baseline) is not on "
                                        "this branch yet: no figure"}
    sb = importlib.import_module("benchmarks.seed_baseline")
    a = player.asset
    srf = a.surface
    rig = sb.SeedRig.from_arrays([c.pose.position for c in a.cameras], [c.pose.rotation for c in a.cameras],
                                 [c.intrinsics.vector() for c in a.cameras], a.load_color(0), a.load_depth(0),
                                 {"kind": "plane", "origin": srf.origin, "normal": srf.normal, "u_axis": srf.u_axis,
                                  "v_axis": srf.v_axis})
    t = C.timeit(lambda: sb.render(rig, pose.position, pose.rotation, k.vector(), k.width, k.height, focus="depth",
                                   near=near, far=far, iterations=16), 1, 0)
    return {"seed_baseline_ms": t["ms"], "speedup_vs_seed_numpy_baseline": C.ratio(t["ms"], depth_ms),
            "seed_baseline_status": "measured (one run; lfplay's time is the interleaved median above)"}


def _paired_cpu(fns: dict, repeats: int, warmup: int, prime=None) -> dict:
    """``common.paired`` plus the process CPU time of each call (``cpu_ms``, medians) and its
    ratios to the first function (``cpu_ratios_to_first``): on a machine busy with other
    work the wall time of a 2-thread frame shows the share of the CPU it got, the CPU time
    the work it did. ``prime``: called untimed at the start of every round (a round ends with
    the 1-thread runs, and a virtual machine's idle core comes back slowly: on this one the
    first 2-thread call after them ran 1.3-1.7x its steady time; an application's frames come
    back to back)."""
    names = list(fns)
    for _ in range(max(0, warmup)):
        for n in names:
            fns[n]()
    wall = {n: [] for n in names}
    cpu = {n: [] for n in names}
    for _ in range(max(1, repeats)):
        if prime is not None:
            prime()
        for n in names:
            c0, t0 = time.process_time(), time.perf_counter()
            fns[n]()
            wall[n].append((time.perf_counter() - t0) * 1e3)
            cpu[n].append((time.process_time() - c0) * 1e3)
    w0, c0 = np.asarray(wall[names[0]]), np.asarray(cpu[names[0]])
    return {"ms": {n: float(np.median(v)) for n, v in wall.items()},
            "ratios_to_first": {n: float(np.median(np.asarray(v) / w0)) for n, v in wall.items()},
            "cpu_ms": {n: float(np.median(v)) for n, v in cpu.items()},
            "cpu_ratios_to_first": {n: float(np.median(np.asarray(v) / np.maximum(c0, 1e-3))) for n, v in cpu.items()},
            "rounds": repeats}


def _sphere_state():
    """An inward sphere rig (200 cameras, 64 px, analytic scene) and a 256x256 view, for the thread speed-up."""
    from lfplay.geometry.camera import Intrinsics
    from lfplay.geometry.pose import Pose

    from .bench_sphere import _state

    rig, scene, st, sp = _state(200, 64, "in")
    return st, Pose.look_at((0.3, 0.4, 2.6), (0, 0, 0)), Intrinsics.from_fov(256, 256, 50.0), sp


def _db_cost_at_references(player, sp, alpha) -> dict:
    """The session fast path's cost on the asset's held-out reference views: a head path of 20
    poses that arrives at each reference pose, its last frame scored against the path-traced
    reference, next to the full single-frame render's score."""
    from lfplay.playback.temporal import TemporalDepth

    rows = []
    for ref in player.asset.references:
        gt = ref.load()
        k = ref.camera.intrinsics
        st = player.state(0, need_depth=True)
        tm = TemporalDepth()
        for p in head_path(ref.camera.pose, 20, end=True):
            fast = tm.render(st, p, k, alpha=alpha, s=4.0, search=sp)[0]
        full = st.render(ref.camera.pose, k, focus="depth", alpha=alpha, s=4.0, search=sp)[0]
        rows.append({"view": ref.name, "psnr_full": C.psnr(full, gt), "psnr_session": C.psnr(fast, gt),
                     "cost_db": C.psnr(full, gt) - C.psnr(fast, gt), "psnr_session_vs_full": C.psnr(fast, full),
                     "full_search_fraction": tm.stats.full_fraction})
    return {"rows": rows, "max_cost_db": max((r["cost_db"] for r in rows), default=None),
            "mean_cost_db": float(np.mean([r["cost_db"] for r in rows])) if rows else None}
