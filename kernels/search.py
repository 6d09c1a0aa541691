"""The depth search (ray setup -> intersection -> camera lookup -> depth search ->
sampling/weights -> blend -> fill): depth-based focusing after Cordingley 2017, section 7.6.1,
extended. Along the view ray, in steps uniform in disparity (1/t), a camera's depth is compared
with the ray point's z-depth in that camera; the first crossing behind its depth surface is
refined by bisection, and a crossing where the camera's depth jumps is an occlusion edge, not
a surface. ``make_focus_depth`` builds a rig kind's search over its nearest cameras and, where
they find nothing, over the extra cameras nearest the foot of the bracket.
"""

import os

from typing import Any

import warp as wp

from .common import FAR_DEPTH
from .intersect import clip_edge
from .lookup import distance, run_of
from .rays import in_image, project
from .sampling import fetch_depth


@wp.struct
class Search:
    """Depth-search settings (Cordingley 2017, section 7.6.1 and its extension), shared by every kernel family."""

    near: float  # depth bracket of the scene
    far: float
    steps: int  # coarse march steps (0: pure bisection, as in Cordingley 2017, section 7.6.1)
    bisect: int  # bisection steps
    cams: int  # how many nearest cameras the search consults (1: Cordingley 2017, section 7.6.1)
    tol: float  # relative depth tolerance (edge and occlusion tests)
    cubic: float  # depth-mode clean footprints: weight of Catmull-Rom over bilinear (blend_sample)


@wp.func
def camera_depth(p: wp.vec3, z_min: float, k: wp.vec4, c: int, dep: wp.array3d(dtype=float)) -> float:
    """Camera c's depth where the camera-space point p (or any positive multiple of it: the
    projection is the same) falls in its image; FAR_DEPTH ('nothing there') where p's z-depth is
    not above z_min or it falls outside the image."""
    z = -p[2]
    if z <= z_min:
        return FAR_DEPTH
    u = k[0] * p[0] / z + k[2]
    v = k[3] - k[1] * p[1] / z
    if u < 0.0 or v < 0.0 or u > float(dep.shape[2]) or v > float(dep.shape[1]):
        return FAR_DEPTH
    return fetch_depth(dep, c, u, v)


@wp.func
def depth_sign(q0: wp.vec3, q1: wp.vec3, t: float, k: wp.vec4, c: int, dep: wp.array3d(dtype=float)) -> wp.vec2:
    """(camera depth - point z-depth, camera depth) for the ray point at t seen from camera c,
    whose camera-space position is q0 + t q1 (the search precomputes both per camera).

    A projection outside the camera's image counts as 'nothing there' (far)."""
    q = q0 + q1 * t
    dc = camera_depth(q, 1.0e-20, k, c, dep)
    return wp.vec2(dc + q[2], dc)


@wp.func
def march_sign(a: wp.vec3, b: wp.vec3, m: float, sm: float, k: wp.vec4, c: int, dep: wp.array3d(dtype=float)) -> float:
    """``depth_sign``'s first value times sm, for the march's step m at t = 1 / sm: its point
    q0 + t q1 in camera c's frame is (a + m b) t, with a = q0 / t_lo + q1 and b = q0 (1 / t_hi
    - 1 / t_lo) / steps, so the projection needs no t."""
    p = a + b * m
    return camera_depth(p, 1.0e-20 * sm, k, c, dep) * sm + p[2]


@wp.func
def march_t(t_lo: float, t_hi: float, m: int, steps: int) -> float:
    """Step m of ``steps`` between t_lo and t_hi, uniform in 1/t (uniform in disparity)."""
    f = float(m) / float(steps)
    return 1.0 / (1.0 / t_lo + f * (1.0 / t_hi - 1.0 / t_lo))


@wp.func
def bisect_crossing(q0: wp.vec3, q1: wp.vec3, kc: wp.vec4, c: int, dep: wp.array3d(dtype=float), lo: float,
                    hi: float, steps: int) -> wp.vec3:
    """``steps`` bisections of [lo, hi] for the ray's crossing behind camera c's depth surface
    (the ray point at t is q0 + t q1 in c's frame). Returns (lo, hi, moved): moved = 1 when
    some midpoint lay behind the surface (a crossing was seen)."""
    a = float(lo)
    b = float(hi)
    moved = float(0.0)
    for it in range(steps):
        mid = 0.5 * (a + b)
        if depth_sign(q0, q1, mid, kc, c, dep)[0] > 0.0:
            a = mid
        else:
            b = mid
            moved = 1.0
    return wp.vec3(a, b, moved)


@wp.func
def depth_jump(q0: wp.vec3, q1: wp.vec3, kc: wp.vec4, c: int, dep: wp.array3d(dtype=float), lo: float, hi: float,
               tol: float) -> bool:
    """True when camera c's depth jumps between the ray points at lo and hi: the bracket holds
    an occlusion boundary seen from c, not a surface."""
    a = depth_sign(q0, q1, lo, kc, c, dep)
    b = depth_sign(q0, q1, hi, kc, c, dep)
    return a[1] - b[1] > tol * wp.max(b[1], 1.0e-6) + 1.0e-6


@wp.func
def search_camera(
    o: wp.vec3, d: wp.vec3, t_lo: float, t_hi: float, t_stop: float, c: int, sp: Search,
    pos: wp.array(dtype=wp.vec3), rot: wp.array(dtype=wp.mat33), ks: wp.array(dtype=wp.vec4),
    dep: wp.array3d(dtype=float),
) -> wp.vec3:
    """Depth search along the view ray against camera c's depth (Cordingley 2017, section 7.6.1, extended).

    Returns (t, found, edge): the first crossing of the ray behind c's depth surface,
    refined by bisection; ``edge`` is 1 when the crossing is a jump in c's depth (an
    occlusion boundary seen from c, not a surface). With ``steps`` = 0 this is the dissertation's
    bisection over the whole bracket. The march gives up (not found) once it passes
    ``t_stop``: a later crossing could not beat a surface the caller already has; nor does a
    crossing in a march step that spans t_stop where the ray is still in front at t_stop.
    """
    q0 = rot[c] * (o - pos[c])
    q1 = rot[c] * d
    kc = ks[c]
    lo = t_lo
    hi = t_hi
    found = float(0.0)
    if sp.steps > 0:
        s0 = depth_sign(q0, q1, t_lo, kc, c, dep)
        if s0[0] <= 0.0:
            return wp.vec3(t_lo, 1.0, 0.0)
        # steps uniform in 1/t (``march_t``), projected without t (``march_sign``)
        ia = 1.0 / t_lo
        ib = (1.0 / t_hi - ia) / float(sp.steps)
        a = q0 * ia + q1
        b = q0 * ib
        s_stop = 1.0 / t_stop
        s_prev = ia
        for m in range(1, sp.steps + 1):
            if s_prev <= s_stop:
                break
            sm = ia + ib * float(m)
            if march_sign(a, b, float(m), sm, kc, c, dep) <= 0.0:
                lo = wp.where(m == 1, t_lo, 1.0 / s_prev)
                hi = wp.where(m == sp.steps, t_hi, 1.0 / sm)
                found = 1.0
                break
            s_prev = sm
        if found == 0.0:
            return wp.vec3(t_hi, 0.0, 0.0)
        if hi > t_stop:
            # the crossing's step ends past the surface the caller has: where the ray is still
            # in front at t_stop, this camera's crossing lies beyond it (no bisection for it)
            if depth_sign(q0, q1, t_stop, kc, c, dep)[0] > 0.0:
                return wp.vec3(t_hi, 0.0, 0.0)
    bs = bisect_crossing(q0, q1, kc, c, dep, lo, hi, sp.bisect)
    lo = bs[0]
    hi = bs[1]
    found = wp.max(found, bs[2])
    t = 0.5 * (lo + hi)
    edge = float(0.0)
    if sp.steps > 0:
        if depth_jump(q0, q1, kc, c, dep, lo, hi, sp.tol):
            edge = 1.0
    return wp.vec3(t, found, edge)

# ``focus_depth``'s kc argument where the caller has not looked up the nearest cameras
LOOK_UP = wp.constant(wp.vec4i(-2, -2, -2, -2))

# A ray the k nearest cameras find no surface on, where it leaves their view or passes behind
# an occluder they see, is searched against other cameras: the EXTRA_SEARCH nearest to the foot
# of the bracket's middle, nearest first, those that have part of the ray's bracket in their
# image (``sees_segment``: the others could find nothing), until one finds a surface. Seen from
# outside a rig or at its edges, the surface is often seen only by cameras far from the foot,
# hence so many.
EXTRA_SEARCH = 48
# ... and ends once this many of them that have at least CLEAR_SHARE of the bracket's projection
# in their image saw the ray pass in front of everything they see (no crossing at all): a ray
# with nothing there costs a bounded number of marches. Counting only such cameras (not every
# camera that finds nothing) keeps edge views' surfaces; a ray that looks past the capture
# still ends after a few marches.
EXTRA_CLEAR = 8
CLEAR_SHARE = 0.5
# the extra search's buffer of cameras near the foot (rigs without an extra_window list); past
# it the search takes them from ``nearest_after``, in the same order (a window walk per camera,
# far slower: the buffer holds a 9x9 rig's cameras). LFPLAY_EXTRA_BUFFER sets it (the tests set
# 1, to hold that path to the buffer's)
EXTRA_BUFFER = max(1, int(os.environ.get("LFPLAY_EXTRA_BUFFER", "128")))
# rigs of at most this many cameras (and no more than the buffer holds) are buffered at once; larger
# ones ring by ring, so that a search that ends after a few cameras sorts only a few
EXTRA_AT_ONCE = min(32, EXTRA_BUFFER)
# pixels of slack around the image in ``sees_segment`` (float32 rounding of the projections)
SEGMENT_MARGIN = 1.0

@wp.func
def sees_segment(o: wp.vec3, d: wp.vec3, t_lo: float, t_hi: float, c: int, pos: wp.array(dtype=wp.vec3),
                 rot: wp.array(dtype=wp.mat33), ks: wp.array(dtype=wp.vec4), w: int, h: int) -> float:
    """-1 only where no point of the ray between t_lo and t_hi lies in front of camera c and
    projects into its image (SEGMENT_MARGIN of slack): a march against c finds nothing there;
    else the share (0-1) of the projected segment inside the image. The part in front of the
    camera projects to a straight segment, clipped against the image (Liang-Barsky)."""
    q0 = rot[c] * (o - pos[c])
    q1 = rot[c] * d
    a = q0 + q1 * t_lo
    b = q0 + q1 * t_hi
    za = -a[2]
    zb = -b[2]
    eps = 1.0e-6 * (wp.abs(za) + wp.abs(zb)) + 1.0e-20
    if za <= eps and zb <= eps:
        return -1.0
    k = ks[c]
    if za < eps:
        a = a + (b - a) * ((eps - za) / (zb - za))
    elif zb < eps:
        b = b + (a - b) * ((eps - zb) / (za - zb))
    za = wp.max(-a[2], eps)
    zb = wp.max(-b[2], eps)
    ua = k[0] * a[0] / za + k[2]
    va = k[3] - k[1] * a[1] / za
    ub = k[0] * b[0] / zb + k[2]
    vb = k[3] - k[1] * b[1] / zb
    m = SEGMENT_MARGIN
    du = ub - ua
    dv = vb - va
    t01 = wp.vec2(0.0, 1.0)
    t01 = clip_edge(-du, ua + m, t01)
    t01 = clip_edge(du, float(w) + m - ua, t01)
    t01 = clip_edge(-dv, va + m, t01)
    t01 = clip_edge(dv, float(h) + m - va, t01)
    if t01[0] > t01[1]:
        return -1.0
    return t01[1] - t01[0]


@wp.func
def leaves_view(o: wp.vec3, d: wp.vec3, t_lo: float, t_hi: float, pos: wp.array(dtype=wp.vec3),
                rot: wp.array(dtype=wp.mat33), ks: wp.array(dtype=wp.vec4), c: int, dep: wp.array3d(dtype=float)) -> bool:
    """True when the ray's points at t_lo or t_hi fall outside camera c's image."""
    w = dep.shape[2]
    h = dep.shape[1]
    a = project(o + d * t_lo, pos[c], rot[c], ks[c])
    b = project(o + d * t_hi, pos[c], rot[c], ks[c])
    return not (in_image(a, w, h) and in_image(b, w, h))



def make_focus_depth(proxy: bool, window, foot, foot_view, segment_view, lookup, has_extra_window: bool):
    """A rig kind's depth search (``focus_depth``), over its nearest cameras or (``proxy``) every
    depth proxy. ``foot_view`` None: ``foot``; ``lookup``: its ``lookup.make_lookup``;
    ``has_extra_window``: the kind lists the extra cameras per cell (see ``family.Family``)."""
    has_view = foot_view is not None
    if foot_view is None:  # (not compiled in: ``wp.static(has_view)``)
        @wp.func
        def foot_view(rig: Any, o: wp.vec3, p: wp.vec3) -> wp.vec3:
            return foot(rig, p)

    k_nearest = lookup.k_nearest
    extra_list = lookup.extra_list
    nearest_after = lookup.nearest_after
    # the extra search's sorted buffer (a kind with its own extra_window list needs none)
    buf_len = 1 if has_extra_window else EXTRA_BUFFER
    vec_buf_i = wp.types.vector(length=buf_len, dtype=wp.int32)
    vec_buf_f = wp.types.vector(length=buf_len, dtype=wp.float32)

    @wp.func
    def focus_depth(rig: Any, dep: wp.array3d(dtype=float), o: wp.vec3, d: wp.vec3, x: wp.vec3, t_lo: float,
                    t_hi: float, sp: Search, s_pos: wp.array(dtype=wp.vec3), s_rot: wp.array(dtype=wp.mat33),
                    s_k: wp.array(dtype=wp.vec4), s_dep: wp.array3d(dtype=float), kc_in: wp.vec4i) -> float:
        """Cordingley 2017, section 7.6.1 depth-based focusing, extended: the ray's focus parameter t. ``kc_in``:
        ``k_nearest(rig, x, sp.cams)`` where the caller has it, else ``LOOK_UP``.

        Searches the ray against the ``sp.cams`` cameras nearest to x (or every depth
        proxy) and takes the nearest crossing that is not a depth edge seen from its
        camera. With none, where those cameras saw the ray pass behind an occluder or
        the ray leaves the nearest one's view inside the bracket (past the rig's edge),
        the EXTRA_SEARCH cameras nearest to the foot of the bracket's middle (``foot``, or
        ``foot_view`` for this viewer, then ``foot`` where that differs) that have part of
        the bracket in their image are searched, nearest first, until one finds a surface
        or EXTRA_CLEAR that see CLEAR_SHARE of it find no crossing at all. With none still
        (no crossing, or only depth edges: the ray passes behind what those cameras see), t_hi.
        """
        best = float(t_hi)
        if wp.static(proxy):
            for c in range(s_pos.shape[0]):
                rp = search_camera(o, d, t_lo, t_hi, best, c, sp, s_pos, s_rot, s_k, s_dep)
                if rp[1] > 0.0 and rp[2] == 0.0 and rp[0] < best:
                    best = rp[0]
        elif segment_view(rig, o, d, t_lo, t_hi):  # else no camera can find a crossing
            kmax = wp.clamp(sp.cams, 1, 4)
            kc = kc_in
            if kc[0] == -2:
                kc = k_nearest(rig, x, kmax, dep)
            edged = int(0)
            for q in range(kmax):
                c = kc[q]
                if c >= 0:
                    rq = search_camera(o, d, t_lo, t_hi, best, c, sp, s_pos, s_rot, s_k, s_dep)
                    if rq[1] > 0.0 and rq[2] == 0.0 and rq[0] < best:
                        best = rq[0]
                    if rq[2] != 0.0:
                        edged = 1
            # no surface there, but the ray passes behind an occluder those cameras see, or
            # leaves the nearest one's view inside the bracket (past the rig's edge): the
            # cameras nearest to the foot of the bracket's middle (those facing it), in turn
            if best >= t_hi and (edged == 1 or leaves_view(o, d, t_lo, t_hi, s_pos, s_rot, s_k, kc[0], s_dep)):
                pm = o + d * (2.0 / (1.0 / t_lo + 1.0 / t_hi))
                xm = foot(rig, pm)
                # these cameras are not the ray's nearest: a crossing at the bracket's start
                # (the ray starts behind what such a camera sees) is an occluder in front of
                # it, not the ray's surface, and does not count
                x_foot = xm
                sides = int(1)
                if wp.static(has_view):
                    xv = foot_view(rig, o, pm)
                    if wp.length(xv - xm) > 0.0:
                        sides = 2  # where the far side finds nothing, the foot's cameras next
                    xm = xv
                sw = s_dep.shape[2]
                sh = s_dep.shape[1]
                clear = int(0)
                for side in range(sides):
                    if side == 1:
                        xm = x_foot
                    lst = wp.vec2i(0, 0)
                    if wp.static(has_extra_window):
                        lst = extra_list(rig, xm)
                    # else the cameras in turn, nearest to xm first (ties: lower index),
                    # found as the search goes (one that ends early looks at few): a
                    # buffer holds every camera within r of xm in that order (windows of
                    # radius near, 2 near, ..., each adding the ring of cameras past the
                    # last radius, sorted, after the others), and the q-th is its q-th
                    # once it holds q + 1 (a ring that overfills it keeps its nearest);
                    # past EXTRA_BUFFER of them, ``nearest_after``
                    buf_c = vec_buf_i()
                    buf_d = vec_buf_f()
                    nb = int(0)
                    r = float(-1.0)
                    every = int(0)  # 1: the last window held every camera; 2: all buffered
                    over = int(0)
                    c = int(-1)
                    c_d = float(-1.0)
                    for q in range(EXTRA_SEARCH):
                        if best < t_hi or clear >= EXTRA_CLEAR:
                            break
                        if wp.static(has_extra_window):
                            c = int(-1)
                            if q < lst[1] - lst[0]:
                                c = rig.cams.cell_items[lst[0] + q]
                        else:
                            nxt = int(-1)
                            nxt_d = float(-1.0)
                            for it in range(64):
                                if q < nb:
                                    nxt = buf_c[q]
                                    nxt_d = buf_d[q]
                                    break
                                if over == 0:
                                    if every == 2:
                                        break
                                    r_prev = r
                                    r = float(3.0e38)  # every camera (a small rig: at once)
                                    if every == 0 and rig.cams.pos.shape[0] > EXTRA_AT_ONCE:
                                        if r_prev > 0.0:
                                            r = 2.0 * r_prev
                                        elif r_prev < 0.0 and rig.cams.near > 0.0:
                                            r = rig.cams.near
                                    win = window(rig, xm, wp.min(r, 1.0e30))
                                    visited = int(0)
                                    ring = nb  # this ring's cameras go after the buffer's
                                    for wr in range(win[3]):
                                        run = run_of(rig.cams, win, wr)
                                        for e in range(run[0], run[1]):
                                            ce = rig.cams.cell_items[e]
                                            visited += 1
                                            dd = distance(rig.cams, ce, xm)
                                            if dd > r_prev and dd <= r:
                                                pos = nb
                                                if nb == EXTRA_BUFFER:
                                                    # full: the ring's nearest stay, its farthest
                                                    # goes (the cameras past the buffer, later,
                                                    # from ``nearest_after``)
                                                    over = 1
                                                    pos = nb - 1
                                                    if pos < ring or buf_d[pos] < dd or (buf_d[pos] == dd and buf_c[pos] < ce):
                                                        pos = -1
                                                else:
                                                    nb += 1
                                                if pos >= 0:
                                                    while pos > ring and (buf_d[pos - 1] > dd or (buf_d[pos - 1] == dd and buf_c[pos - 1] > ce)):
                                                        buf_c[pos] = buf_c[pos - 1]
                                                        buf_d[pos] = buf_d[pos - 1]
                                                        pos -= 1
                                                    buf_c[pos] = ce
                                                    buf_d[pos] = dd
                                    if r >= 3.0e38:
                                        every = 2
                                    elif visited >= rig.cams.pos.shape[0]:
                                        every = 1
                                else:
                                    nxt = nearest_after(rig, xm, xm, wp.max(c_d, 0.0), 0, 0, 0, dep, 0.0, c_d, c)
                                    if nxt >= 0:
                                        nxt_d = distance(rig.cams, nxt, xm)
                                    break
                            c = nxt
                            c_d = nxt_d  # (what the next ``nearest_after`` comes after)
                        if c < 0:
                            break
                        share = sees_segment(o, d, t_lo, t_hi, c, s_pos, s_rot, s_k, sw, sh)
                        if share >= 0.0:
                            rq = search_camera(o, d, t_lo, t_hi, best, c, sp, s_pos, s_rot, s_k, s_dep)
                            if rq[1] > 0.0 and rq[2] == 0.0 and rq[0] < best and rq[0] > t_lo:
                                best = rq[0]
                            if rq[1] == 0.0 and share >= CLEAR_SHARE:
                                clear += 1
        return best

    return focus_depth
