"""The benchmark kernels against their C twins (``benchmarks/c_twin/*.c``), on one uploaded
planar state: ``texture_control`` (floor.py's control). ``interleaved_ratio`` times two arms
alternately (the first of each round swapping), so load from other work on a shared machine
falls on both."""

from __future__ import annotations

import time

import numpy as np

from . import load, pointer


def interleaved_ratio(a, b, rounds: int = 11, calls: int = 3, clock=time.perf_counter) -> dict:
    """Median over ``rounds`` of (time of a) / (time of b), each arm's time the least of
    ``calls`` back-to-back calls, the arms' order swapped every round; with both medians (ms).
    ``clock``: wall time by default; ``time.thread_time`` for arms that run on the calling
    thread alone (one thread: the CPU time it got, which load from other work does not inflate)."""
    ta, tb, ratios = [], [], []
    a(), b()  # warm: loaded, caches primed
    for r in range(max(1, rounds)):
        t = {}
        for name in (("a", "b") if r % 2 == 0 else ("b", "a")):
            fn = a if name == "a" else b
            best = float("inf")
            for _ in range(max(1, calls)):
                t0 = clock()
                fn()
                best = min(best, clock() - t0)
            t[name] = best * 1e3
        ta.append(t["a"])
        tb.append(t["b"])
        ratios.append(t["a"] / t["b"])
    return {"ratio": float(np.median(ratios)), "a_ms": float(np.median(ta)), "b_ms": float(np.median(tb)),
            "rounds": rounds, "ratio_min": float(np.min(ratios)), "ratio_max": float(np.max(ratios))}


def texture_control_twin(state, pose, k, *, focus: float, cam: int, threads: int):
    """(call, out) of the texture control's C twin for this view: ``call()`` renders into out
    ((H, W, 3) float32); or a string, the reason there is none (no cc, an 8-bit atlas)."""
    lib = load("texture_control")
    if isinstance(lib, str):
        return lib
    if state.colour.is8:
        return "the C twin reads float32 tiles; this state holds an 8-bit atlas"
    import ctypes

    view = np.concatenate([(pose.position - state.origin), pose.rotation.reshape(-1), k.vector()]).astype(np.float32)
    camv = np.concatenate([state.cam_pos.numpy()[cam], state.cam_rot.numpy()[cam].reshape(-1),
                           state.cam_k.numpy()[cam]]).astype(np.float32)
    n = np.array(state.rig.n, np.float32)
    tile = np.ascontiguousarray(state.colour.f.numpy()[cam], np.float32)
    out = np.empty((k.height, k.width, 3), np.float32)
    f = lib.texture_control
    f.restype = None
    args = [pointer(view), pointer(n), ctypes.c_float(focus), pointer(camv), pointer(tile), ctypes.c_int(tile.shape[0]),
            ctypes.c_int(tile.shape[1]), ctypes.c_int(k.height), ctypes.c_int(k.width), pointer(out),
            ctypes.c_int(int(threads))]
    keep = (view, camv, n, tile)  # the arrays the pointers point into live as long as the call

    def call():
        f(*args)
        return keep

    return call, out


def focus_plane_twin(state, pose, k, *, focus: float, alpha: float, s: float, span: int, threads: int):
    """(call, out) of the focus-plane run kernel's C twin for this view of a ``PlanarState``:
    ``call()`` renders the colour into out ((H, W, 3) float32) and returns how many pixels it
    left to the general kernel (black in out); or a string, the reason there is none."""
    lib = load("focus_plane")
    if isinstance(lib, str):
        return lib
    if state.colour.is8:
        return "the C twin reads float32 tiles; this state holds an 8-bit atlas"
    import ctypes

    r = state.rig
    vec = lambda v: [float(x) for x in v]  # noqa: E731
    rig = np.array(vec(r.n) + vec(r.u_axis) + vec(r.v_axis) + vec(r.grid_origin) + [r.cell, float(r.view_ok)]
                   + vec(r.view_x) + vec(r.view_y) + vec(r.view_ab) + vec(r.view_slope), np.float32)
    gi = np.array([r.gnx, r.gny], np.int32)
    cs = np.ascontiguousarray(r.cams.cell_start.numpy(), np.int32)
    ci = np.ascontiguousarray(r.cams.cell_items.numpy(), np.int32)
    cams = np.concatenate([r.cams.pos.numpy(), r.cams.rot.numpy().reshape(-1, 9), r.cams.k.numpy(), r.cams.x.numpy()],
                          axis=1).astype(np.float32)
    tiles = np.ascontiguousarray(state.colour.f.numpy(), np.float32)
    view = np.concatenate([(pose.position - state.origin), pose.rotation.reshape(-1), k.vector()]).astype(np.float32)
    out = np.empty((k.height, k.width, 3), np.float32)
    f = lib.focus_plane
    f.restype = ctypes.c_long
    args = [pointer(rig), pointer(gi), pointer(cs), pointer(ci), pointer(cams), pointer(tiles),
            ctypes.c_int(tiles.shape[1]), ctypes.c_int(tiles.shape[2]), pointer(view), ctypes.c_float(focus),
            ctypes.c_float(alpha), ctypes.c_float(s), ctypes.c_int(int(span)), ctypes.c_int(k.height),
            ctypes.c_int(k.width), pointer(out), ctypes.c_int(int(threads))]
    keep = (rig, gi, cs, ci, cams, tiles, view)

    def call():
        missed = f(*args)
        call.keep = keep
        return missed

    return call, out
