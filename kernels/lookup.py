"""Camera lookup (ray setup -> intersection -> camera lookup -> depth search ->
sampling/weights -> blend -> fill): the cameras every rig kind uploads (``RigCameras``: poses,
intrinsics, surface coordinates and the CSR lists of its lookup cells), and, from a kind's
``window``, the nearest-camera searches the blend's fallback and the depth search use
(``make_lookup``). Distances are aperture distances in the rig's surface coordinates; ties
break by the lower camera index everywhere, so every path picks the same camera.
"""

from types import SimpleNamespace
from typing import Any

import warp as wp

from .rays import in_image, project
from .sampling import visible


@wp.struct
class RigCameras:
    """What every rig kind uploads: its cameras and the CSR lists of its lookup cells.

    ``x`` is each camera's point in the rig's surface coordinates, where a plain distance
    is the aperture distance (planar: (u, v, 0) on the plane; sphere: radius times the
    camera's direction, so distances are chords). A lookup ``window`` (wp.vec4i: base cell,
    cells per row, cell stride between rows, rows) names ``rows`` runs of consecutive cells
    of ``cell_start``/``cell_items``: a rectangle of grid cells, or one cube-map cell."""

    pos: wp.array(dtype=wp.vec3)  # [C] relative to the rig origin
    rot: wp.array(dtype=wp.mat33)  # [C] camera_from_world
    k: wp.array(dtype=wp.vec4)  # [C]
    x: wp.array(dtype=wp.vec3)  # [C] surface coordinates
    cell_start: wp.array(dtype=int)  # [cells + 1]
    cell_items: wp.array(dtype=int)
    near: float  # a radius whose window holds the nearest cameras of any point (k-nearest search)


@wp.func
def run_of(cams: RigCameras, win: wp.vec4i, r: int) -> wp.vec2i:
    """[e0, e1) in ``cell_items`` of run r of a lookup window."""
    c0 = win[0] + r * win[2]
    return wp.vec2i(cams.cell_start[c0], cams.cell_start[c0 + win[1]])


@wp.func
def distance(cams: RigCameras, c: int, x: wp.vec3) -> float:
    """Aperture distance between camera c and the surface point x."""
    return wp.length(cams.x[c] - x)


@wp.func
def distance2(cams: RigCameras, c: int, x: wp.vec3) -> float:
    """Squared aperture distance in float32 (no square root: a cheap test for the window's
    cameras well outside the aperture, see ``APERTURE2_SLACK``)."""
    e = cams.x[c] - x
    return wp.dot(e, e)


@wp.func
def look(cams: RigCameras, c: int, p: wp.vec3, w: int, h: int, dep: wp.array3d(dtype=float), tol: float,
         mode: int) -> wp.vec3:
    """(u, v, z) of point p in camera c when the camera sees it, else z = -1. mode 0: any
    camera; 1: p in its image; 2: in its image and not occluded (its own depth)."""
    uvz = project(p, cams.pos[c], cams.rot[c], cams.k[c])
    if mode == 0:
        return uvz
    if not in_image(uvz, w, h):
        return wp.vec3(uvz[0], uvz[1], -1.0)
    if mode == 2:
        if not visible(dep, c, uvz, tol):
            return wp.vec3(uvz[0], uvz[1], -1.0)
    return uvz


# distance2 < alpha^2 (1 + slack) holds for every camera with distance < alpha (distance
# rounds differently: it sums the squares in double precision)
APERTURE2_SLACK = wp.constant(1.0e-4)

# A set of a rig's cameras as bits (``CamMask``: MASK_CAMS at most): the cameras that can see any
# focus point of a run of pixels (planar.run_mask), among which ``nearest_masked`` looks for the
# fallback camera instead of walking the rig's windows (512: the 17x17 Stanford gantry's 288
# fit; with 256 its views turned past the capture kept the walk, 5x slower)
MASK_WORDS = 16
MASK_CAMS = 32 * MASK_WORDS
CamMask = wp.types.vector(length=MASK_WORDS, dtype=wp.int32)

@wp.func
def insert_nearest(kc: wp.vec4i, kd: wp.vec4, c: int, dd: float, kmax: int) -> tuple[wp.vec4i, wp.vec4]:
    """The kmax (<= 4) nearest so far (cameras kc at distances kd, nearest first; ties: lower
    index) with camera c at distance dd added where it belongs."""
    # loops of constant length, so that every index is a constant once unrolled (no vector is
    # indexed at run time, which would keep both in memory)
    pos = int(kmax)
    for q in range(4):
        if q < kmax and pos == kmax and (dd < kd[q] or (dd == kd[q] and c < kc[q])):
            pos = q
    oc = kc
    od = kd
    if pos < kmax:
        for m in range(3):  # the entries after pos move one place down, the last first
            q = 3 - m
            if q < kmax and q > pos:
                od[q] = od[q - 1]
                oc[q] = oc[q - 1]
        for q in range(4):
            if q == pos:
                od[q] = dd
                oc[q] = c
    return oc, od



def make_lookup(window, k_window=None, extra_window=None):
    """A rig kind's nearest-camera searches, from its ``window`` (and optional ``k_window``,
    ``extra_window``: see ``family.Family``). Returns a namespace with ``nearest_pair``,
    ``nearest_after``, ``nearest``, ``k_nearest``, ``extra_list`` and ``nearest_masked``."""
    if extra_window is None:  # (not compiled in: ``wp.static(has_extra_window)`` in the search)
        @wp.func
        def extra_window(rig: Any, x: wp.vec3) -> wp.vec4i:
            return wp.vec4i(0, 0, 0, 0)

    if k_window is None:
        @wp.func
        def k_window(rig: Any, x: wp.vec3) -> wp.vec4i:
            return window(rig, x, rig.cams.near)

    @wp.func
    def nearest_pair(rig: Any, x: wp.vec3, p: wp.vec3, r0: float, mode: int, w: int, h: int,
                     dep: wp.array3d(dtype=float), tol: float, after_d: float, after_c: int) -> wp.vec2i:
        """The camera nearest to x (ties: lower index) that sees p (``look`` mode) and comes
        after (after_d, after_c) in that order, or -1: windows of radius r0, 2 r0, 4 r0, ...
        until one holds a match within its radius (then no camera outside it can be nearer)
        or holds every camera. A camera within the last window's radius was looked at in that
        window already: each window looks only at the cameras farther out. Second: in mode 2,
        the nearest that has p in its image (mode 1; the same as the first elsewhere), from
        the same looks."""
        cams = rig.cams
        n = cams.pos.shape[0]
        r = wp.max(r0, cams.near)
        r_prev = float(-1.0)
        best = int(-1)
        best_d = float(3.0e38)
        best1 = int(-1)
        best1_d = float(3.0e38)
        for it in range(64):
            win = window(rig, x, r)
            visited = int(0)
            for q in range(win[3]):
                run = run_of(cams, win, q)
                for e in range(run[0], run[1]):
                    c = cams.cell_items[e]
                    visited += 1
                    dd = distance(cams, c, x)
                    after = dd > after_d or (dd == after_d and c > after_c)
                    if after and dd > r_prev and (dd < best1_d or (dd == best1_d and c < best1)
                                                  or dd < best_d or (dd == best_d and c < best)):
                        seen = mode == 0
                        seen1 = seen
                        if mode != 0:
                            uvz = look(cams, c, p, w, h, dep, tol, 1)
                            seen1 = uvz[2] > 0.0
                            seen = seen1
                            if mode == 2 and seen1:
                                seen = visible(dep, c, uvz, tol)
                        if seen and (dd < best_d or (dd == best_d and c < best)):
                            best = c
                            best_d = dd
                        if seen1 and (dd < best1_d or (dd == best1_d and c < best1)):
                            best1 = c
                            best1_d = dd
            if (best >= 0 and best_d <= r) or visited >= n:
                return wp.vec2i(best, best1)
            r_prev = r
            r = r * 2.0
        return wp.vec2i(best, best1)

    @wp.func
    def nearest_after(rig: Any, x: wp.vec3, p: wp.vec3, r0: float, mode: int, w: int, h: int,
                      dep: wp.array3d(dtype=float), tol: float, after_d: float, after_c: int) -> int:
        """The camera nearest to x (ties: lower index) that sees p (``look`` mode) and comes
        after (after_d, after_c) in that order, or -1 (``nearest_pair``'s first)."""
        return nearest_pair(rig, x, p, r0, mode, w, h, dep, tol, after_d, after_c)[0]

    @wp.func
    def nearest(rig: Any, x: wp.vec3, p: wp.vec3, r0: float, mode: int, w: int, h: int,
                dep: wp.array3d(dtype=float), tol: float) -> int:
        """The camera nearest to x (ties: lower index) that sees p (``look`` mode), or -1."""
        return nearest_after(rig, x, p, r0, mode, w, h, dep, tol, -1.0, -1)

    @wp.func
    def extra_list(rig: Any, x: wp.vec3) -> wp.vec2i:
        """The kind's extra-search list for x (``extra_window``): its run in cell_items."""
        return run_of(rig.cams, extra_window(rig, x), 0)

    @wp.func
    def k_nearest(rig: Any, x: wp.vec3, kmax: int, dep: wp.array3d(dtype=float)) -> wp.vec4i:
        """The kmax (<= 4) cameras nearest to x in its ``near`` window, nearest first (ties:
        lower index; -1 where missing); an empty window gives the rig's nearest camera."""
        cams = rig.cams
        kc = wp.vec4i(-1, -1, -1, -1)
        kd = wp.vec4(3.0e38, 3.0e38, 3.0e38, 3.0e38)
        win = k_window(rig, x)
        for r in range(win[3]):
            run = run_of(cams, win, r)
            for e in range(run[0], run[1]):
                c = cams.cell_items[e]
                kc, kd = insert_nearest(kc, kd, c, distance(cams, c, x), kmax)
        if kc[0] < 0:
            kc[0] = nearest(rig, x, x, cams.near, 0, 0, 0, dep, 0.0)
        return kc

    @wp.func
    def nearest_masked(rig: Any, x: wp.vec3, p: wp.vec3, w: int, h: int, dep: wp.array3d(dtype=float),
                       mask: CamMask, hint: int) -> int:
        """``nearest``'s camera in look mode 1 (nearest to x that has p in its image, ties: lower
        index), looked for among the cameras of ``mask`` alone: the same camera wherever no camera
        outside the mask has p in its image. ``hint`` (-1: none), a camera of the mask likely to
        be the answer (a neighbouring pixel's), is looked at first: then only the cameras nearer
        than it need a look."""
        cams = rig.cams
        best = int(-1)
        best_d = float(3.0e38)
        if hint >= 0:
            if look(cams, hint, p, w, h, dep, 0.0, 1)[2] > 0.0:
                best = hint
                best_d = distance(cams, hint, x)
        for q in range(MASK_WORDS):
            bits = mask[q]
            if bits != 0:
                for b in range(32):
                    if (bits >> b) & 1 != 0:
                        c = q * 32 + b
                        dd = distance(cams, c, x)
                        if (dd < best_d or (dd == best_d and c < best)) and c != hint:
                            if look(cams, c, p, w, h, dep, 0.0, 1)[2] > 0.0:
                                best = c
                                best_d = dd
        return best

    return SimpleNamespace(nearest_pair=nearest_pair, nearest_after=nearest_after, nearest=nearest,
                           k_nearest=k_nearest, extra_list=extra_list, nearest_masked=nearest_masked)
