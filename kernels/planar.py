"""The planar rig kind (Cordingley 2017, sections 7.3-7.6): its surface, its camera lookup, and
the kernels built from them (ray setup -> intersection -> camera lookup -> depth search ->
sampling/weights -> blend -> fill).

What is planar here is only the surface (the rig plane, a focus plane parallel to it, the
near/far bracket as plane depths) and the camera lookup (a uniform grid of cells over the
plane, CSR lists, so per-pixel cost depends on the aperture, not the camera count; and the run
lists: the cameras a lookup can pick for any pixel of a run of a row, listed once per run).
The blend, the depth search and the fallback order are ``family.Family``'s. One kernel per
focus mode, so the focus-plane path never pays for the depth search; on the CPU the run forms
(``render_depth_runs``, ``focus_fast.make_focus_fast``), and the refocus fast path
(``refocus``) for a viewer on the plane of a parallel rig. Every kernel is built into this
module's Warp module, so the planar kernels compile together.
"""

import warp as wp

from .blend import aperture_weight, put, reach_ratio, sample_seen
from .common import FAR_DEPTH
from .family import Family
from .focus_fast import make_focus_fast
from .intersect import clip_edge, ray_plane
from .lookup import APERTURE2_SLACK, RigCameras, distance, distance2, insert_nearest, run_of
from .rays import View, band_row, pixel_ray, run_span
from .refocus import make_refocus_rows
from .sampling import Tiles
from .search import Search

# forward passes only: no adjoint code to compile
wp.set_module_options({"enable_backward": False})


@wp.struct
class PlanarRig:
    n: wp.vec3  # rig plane normal (towards the viewer side); plane passes through 0
    u_axis: wp.vec3
    v_axis: wp.vec3
    cams: RigCameras  # x = (u, v, 0): camera centres in plane coordinates; near = cell
    grid_origin: wp.vec2
    cell: float
    gnx: int
    gny: int
    # a parallel rig's joint field of view (``in_view``; view_ok = 0: not parallel, no test):
    # camera axes, the range of the centres along them (a_min, a_max, b_min, b_max) and the
    # widening of the image edges per unit depth (left, right, bottom, top)
    view_ok: int
    view_x: wp.vec3
    view_y: wp.vec3
    view_ab: wp.vec4
    view_slope: wp.vec4


@wp.func
def cell_of(rig: PlanarRig, a: float, gx0: float, gn: int) -> int:
    """Grid column (or row) of plane coordinate a, clamped to the grid (in float: no int overflow)."""
    return int(wp.clamp(wp.floor((a - gx0) / rig.cell), 0.0, float(gn - 1)))


@wp.func
def window(rig: PlanarRig, x: wp.vec3, r: float) -> wp.vec4i:
    """The rectangle of grid cells that overlaps the square of half-side r around x: its
    rows are runs of consecutive cells (cells are numbered row by row)."""
    i0 = cell_of(rig, x[0] - r, rig.grid_origin[0], rig.gnx)
    i1 = cell_of(rig, x[0] + r, rig.grid_origin[0], rig.gnx)
    j0 = cell_of(rig, x[1] - r, rig.grid_origin[1], rig.gny)
    j1 = cell_of(rig, x[1] + r, rig.grid_origin[1], rig.gny)
    return wp.vec4i(j0 * rig.gnx + i0, i1 - i0 + 1, rig.gnx, j1 - j0 + 1)


@wp.func
def surface(rig: PlanarRig, o: wp.vec3, d: wp.vec3) -> wp.vec4:
    """(u, v, 0, t): where the view line crosses the rig plane (t may be negative: a viewer
    in front of the rig); t = FAR_DEPTH for a ray parallel to the plane."""
    t = ray_plane(o, d, wp.vec3(0.0), rig.n)
    if t >= FAR_DEPTH:
        return wp.vec4(0.0, 0.0, 0.0, FAR_DEPTH)
    x = o + d * t
    return wp.vec4(wp.dot(x, rig.u_axis), wp.dot(x, rig.v_axis), 0.0, t)


@wp.func
def bracket(rig: PlanarRig, o: wp.vec3, d: wp.vec3, t_x: float, sp: Search) -> wp.vec2:
    """Ray parameters of the scene's near and far planes (plane depths from the rig plane)."""
    zo = -wp.dot(o, rig.n)
    dz = -wp.dot(d, rig.n)
    t1 = (sp.near - zo) / dz
    t2 = (sp.far - zo) / dz
    t_hi = wp.max(t1, t2)
    return wp.vec2(wp.max(wp.min(t1, t2), t_hi * 1.0e-6), t_hi)


@wp.func
def focus_t(rig: PlanarRig, o: wp.vec3, d: wp.vec3, focus: float) -> float:
    """Ray parameter of the focus plane, ``focus`` behind the rig plane (Cordingley 2017, section 7.4)."""
    return ray_plane(o, d, -rig.n * focus, rig.n)


@wp.func
def foot(rig: PlanarRig, p: wp.vec3) -> wp.vec3:
    """Plane coordinates of p's orthogonal projection on the rig plane."""
    return wp.vec3(wp.dot(p, rig.u_axis), wp.dot(p, rig.v_axis), 0.0)


@wp.func
def in_view(rig: PlanarRig, p: wp.vec3) -> bool:
    """False only where no camera of a parallel rig has p in its image: camera c (centre a_c,
    b_c along the camera axes, principal point cx_c, cy_c) has it where p's coordinates (X, Y)
    at depth z behind the plane lie in [a_c - cx_c z / fx, a_c + (w - cx_c) z / fx] and
    [b_c - (h - cy_c) z / fy, b_c + cy_c z / fy]; the union lies in the bounds of those over
    the rig (widened by 1e-4 of their size against rounding)."""
    if rig.view_ok == 0:
        return True
    z = -wp.dot(p, rig.n)
    if z <= 0.0:
        return False
    px = wp.dot(p, rig.view_x)
    py = wp.dot(p, rig.view_y)
    ab = rig.view_ab
    sl = rig.view_slope
    x0 = ab[0] - sl[0] * z
    x1 = ab[1] + sl[1] * z
    y0 = ab[2] - sl[2] * z
    y1 = ab[3] + sl[3] * z
    ex = 1.0e-4 * (x1 - x0) + 1.0e-6
    ey = 1.0e-4 * (y1 - y0) + 1.0e-6
    return px >= x0 - ex and px <= x1 + ex and py >= y0 - ey and py <= y1 + ey


# the segment test's slack over ``in_view``'s (relative, and absolute in plane units)
SEGMENT_SLACK_REL = wp.constant(1.0e-3)
SEGMENT_SLACK_ABS = wp.constant(1.0e-5)


@wp.func
def segment_in_view(rig: PlanarRig, o: wp.vec3, d: wp.vec3, t_lo: float, t_hi: float) -> bool:
    """False only where no point of the ray between t_lo and t_hi passes ``in_view``'s test
    (a parallel rig's joint field of view; True where the rig is not parallel). Each of that
    test's bounds is linear in the ray parameter, so the ray's part inside is [t_lo, t_hi]
    cut by five half-lines; the bounds get ten times ``in_view``'s slack and more, and only a
    part empty by a margin counts, so rounding cannot turn away a ray that a camera sees."""
    if rig.view_ok == 0:
        return True
    z0 = -wp.dot(o, rig.n)
    z1 = -wp.dot(d, rig.n)
    x0 = wp.dot(o, rig.view_x)
    x1 = wp.dot(d, rig.view_x)
    y0 = wp.dot(o, rig.view_y)
    y1 = wp.dot(d, rig.view_y)
    ab = rig.view_ab
    sl = rig.view_slope
    # slack e(z) = REL (size of the bounds at depth z) + ABS, as in_view's ex and ey
    exa = SEGMENT_SLACK_REL * (ab[1] - ab[0]) + SEGMENT_SLACK_ABS
    exb = SEGMENT_SLACK_REL * (sl[0] + sl[1])
    eya = SEGMENT_SLACK_REL * (ab[3] - ab[2]) + SEGMENT_SLACK_ABS
    eyb = SEGMENT_SLACK_REL * (sl[2] + sl[3])
    # each bound a + b t >= 0 is the Liang-Barsky step clip_edge(-b, a)
    r = wp.vec2(t_lo, t_hi)
    r = clip_edge(-z1, z0 + SEGMENT_SLACK_ABS, r)  # in front of the rig plane (z > 0)
    # px >= ab0 - sl0 z - e(z); px <= ab1 + sl1 z + e(z); the same for py
    r = clip_edge(-(x1 + (sl[0] + exb) * z1), x0 - ab[0] + (sl[0] + exb) * z0 + exa, r)
    r = clip_edge(-(-x1 + (sl[1] + exb) * z1), ab[1] - x0 + (sl[1] + exb) * z0 + exa, r)
    r = clip_edge(-(y1 + (sl[2] + eyb) * z1), y0 - ab[2] + (sl[2] + eyb) * z0 + eya, r)
    r = clip_edge(-(-y1 + (sl[3] + eyb) * z1), ab[3] - y0 + (sl[3] + eyb) * z0 + eya, r)
    return r[0] <= r[1] + 1.0e-4 * (wp.abs(r[0]) + wp.abs(r[1])) + 1.0e-20


_family = Family(PlanarRig, window, surface, bracket, focus_t, foot, __name__, in_view=in_view,
                 segment_view=segment_in_view)
render_focus = _family.render_focus  # (view, rig, colour, dep, focus, alpha, s) -> rgb, depth, coverage
render_depth = _family.render_depth  # [(occlusion, proxy)] (view, rig, colour, dep, search cameras, sp, alpha, s)
nearest = _family.nearest
_focus_pixel = _family.focus_pixel
_nearest_masked = _family.nearest_masked


# ----------------------------------------------------------------------------------------
# Run lists: the cameras that a lookup can pick for any pixel of a run of a row,
# listed once for the run (the depth kernels' run form here and in ``temporal.py``). A run's
# rig crossings lie in the box between its first and last (``run_box``).
K_LIST = 16
B_LIST = 32
_vec_k_i = wp.types.vector(length=K_LIST, dtype=wp.int32)
_vec_b_f = wp.types.vector(length=B_LIST, dtype=wp.float32)
_vec_b_i = wp.types.vector(length=B_LIST, dtype=wp.int32)


@wp.func
def run_box(rig: PlanarRig, view: View, i: int, j0: int, j1: int) -> tuple[int, wp.vec2, wp.vec2, float]:
    """(ok, lo, hi, slack): the box of the rig crossings of row i's pixels j0 to j1 - 1 (unit
    rays, as the per-pixel kernels cast them), widened by slack against their rounding; ok = 0
    where a ray of the run may miss the plane or run parallel to it."""
    o = view.origin
    da = pixel_ray(i, j0, view.rot, view.k)
    db = pixel_ray(i, j1 - 1, view.rot, view.k)
    sa = surface(rig, o, da)
    sb = surface(rig, o, db)
    if sa[3] < FAR_DEPTH and sb[3] < FAR_DEPTH and wp.dot(da, rig.n) * wp.dot(db, rig.n) > 0.0:
        slack = 1.0e-5 * (wp.abs(sa[0]) + wp.abs(sa[1]) + wp.abs(sb[0]) + wp.abs(sb[1])) + 1.0e-6 * rig.cell
        lo = wp.vec2(wp.min(sa[0], sb[0]) - slack, wp.min(sa[1], sb[1]) - slack)
        hi = wp.vec2(wp.max(sa[0], sb[0]) + slack, wp.max(sa[1], sb[1]) + slack)
        if hi[0] - lo[0] < 1.0e15 and hi[1] - lo[1] < 1.0e15:
            return 1, lo, hi, slack
    return 0, wp.vec2(0.0), wp.vec2(0.0), 0.0


@wp.struct
class KList:
    """The cameras that ``k_nearest`` can pick for any rig crossing in a box (``run_k_list``):
    n of them (-1: none listed), with their grid cells."""

    n: int
    c: _vec_k_i
    gi: _vec_k_i
    gj: _vec_k_i
    all_in: int  # 1: every listed camera is in every crossing's window (no per-pixel window test)


@wp.func
def run_k_list(rig: PlanarRig, lo: wp.vec2, hi: wp.vec2, kmax: int, slack: float) -> KList:
    """The cameras ``k_nearest(rig, x, kmax)`` can pick for any x in the box [lo, hi]: S, the
    cameras in every such x's window (cells within ``near`` of the box's far sides); D, the
    kmax-th least farthest-box-corner distance over S. Every x has kmax window cameras within
    D, so its kmax nearest window cameras are among the cameras of the union window within D
    of the box. n = -1 where S holds fewer than kmax cameras or they are more than K_LIST."""
    cams = rig.cams
    near = cams.near
    out = KList()
    out.n = -1
    si0 = cell_of(rig, hi[0] - near, rig.grid_origin[0], rig.gnx)
    si1 = cell_of(rig, lo[0] + near, rig.grid_origin[0], rig.gnx)
    sj0 = cell_of(rig, hi[1] - near, rig.grid_origin[1], rig.gny)
    sj1 = cell_of(rig, lo[1] + near, rig.grid_origin[1], rig.gny)
    top = wp.vec4(3.0e38, 3.0e38, 3.0e38, 3.0e38)
    n_s = int(0)
    for gj in range(sj0, sj1 + 1):
        for gi in range(si0, si1 + 1):
            cell = gj * rig.gnx + gi
            for e in range(cams.cell_start[cell], cams.cell_start[cell + 1]):
                fd = far_corner(cams.x[cams.cell_items[e]], lo, hi)
                n_s += 1
                q = kmax - 1
                if fd < top[q]:
                    while q > 0 and top[q - 1] > fd:
                        top[q] = top[q - 1]
                        q -= 1
                    top[q] = fd
    if n_s < kmax:
        return out
    dk = top[kmax - 1] * (1.0 + 1.0e-5) + slack
    ui0 = cell_of(rig, lo[0] - near, rig.grid_origin[0], rig.gnx)
    ui1 = cell_of(rig, hi[0] + near, rig.grid_origin[0], rig.gnx)
    uj0 = cell_of(rig, lo[1] - near, rig.grid_origin[1], rig.gny)
    uj1 = cell_of(rig, hi[1] + near, rig.grid_origin[1], rig.gny)
    n = int(0)
    all_in = int(1)
    for gj in range(uj0, uj1 + 1):
        for gi in range(ui0, ui1 + 1):
            cell = gj * rig.gnx + gi
            for e in range(cams.cell_start[cell], cams.cell_start[cell + 1]):
                c = cams.cell_items[e]
                if n >= 0 and box_gap2(cams.x[c], lo, hi) <= dk * dk:
                    if n < K_LIST:
                        out.c[n] = c
                        out.gi[n] = gi
                        out.gj[n] = gj
                        n += 1
                        if gi < si0 or gi > si1 or gj < sj0 or gj > sj1:
                            all_in = 0
                    else:
                        n = int(-1)
    out.n = n
    out.all_in = all_in
    return out


@wp.func
def list_k_nearest(rig: PlanarRig, kl: KList, x: wp.vec3, kmax: int) -> wp.vec4i:
    """``k_nearest(rig, x, kmax)`` from a ``run_k_list`` of a box holding x: the listed cameras
    in x's window, nearest first (ties: lower index)."""
    near = rig.cams.near
    kc = wp.vec4i(-1, -1, -1, -1)
    kd = wp.vec4(3.0e38, 3.0e38, 3.0e38, 3.0e38)
    wi0 = int(0)
    wi1 = int(0)
    wj0 = int(0)
    wj1 = int(0)
    if kl.all_in == 0:
        wi0 = cell_of(rig, x[0] - near, rig.grid_origin[0], rig.gnx)
        wi1 = cell_of(rig, x[0] + near, rig.grid_origin[0], rig.gnx)
        wj0 = cell_of(rig, x[1] - near, rig.grid_origin[1], rig.gny)
        wj1 = cell_of(rig, x[1] + near, rig.grid_origin[1], rig.gny)
    for e in range(kl.n):
        gi = kl.gi[e]
        gj = kl.gj[e]
        if kl.all_in == 1 or (gi >= wi0 and gi <= wi1 and gj >= wj0 and gj <= wj1):
            c = kl.c[e]
            kc, kd = insert_nearest(kc, kd, c, distance(rig.cams, c, x), kmax)
    return kc



@wp.struct
class BList:
    """The cameras the blend can weigh for any rig crossing in a box (``run_b_list``): n of
    them (-1: none listed)."""

    n: int
    c: _vec_b_i


@wp.func
def run_b_list(rig: PlanarRig, lo: wp.vec2, hi: wp.vec2, alpha: float, s: float, slack: float) -> BList:
    """The cameras within ``listing_reach`` of the box [lo, hi]: every camera that can weigh
    MIN_WEIGHT of the nearest aperture camera's for a point of the box; n = -1 past B_LIST."""
    cams = rig.cams
    out = BList()
    mid = wp.vec3(0.5 * (lo[0] + hi[0]), 0.5 * (lo[1] + hi[1]), 0.0)
    half = 0.5 * wp.max(hi[0] - lo[0], hi[1] - lo[1])
    win = window(rig, mid, half + alpha * (1.0 + 1.0e-3) + slack)
    ext = listing_reach(rig, win, lo, hi, alpha, s, slack)
    n = int(0)
    for r in range(win[3]):
        run = run_of(cams, win, r)
        for e in range(run[0], run[1]):
            c = cams.cell_items[e]
            if n >= 0 and box_gap2(cams.x[c], lo, hi) <= ext * ext:
                if n < B_LIST:
                    out.c[n] = c
                    n += 1
                else:
                    n = int(-1)
    out.n = n
    return out


@wp.func
def listed_blend(rig: PlanarRig, colour: Tiles, dep: wp.array3d(dtype=float), bl: BList,
                 x: wp.vec3, p: wp.vec3, alpha: float, s: float, tol: float, occlusion: int, cubic: float) -> wp.vec4:
    """The blend's aperture step (``common.Family``'s blend) from a ``run_b_list`` of a box
    holding x: (r, g, b, 1) where a listed aperture camera sees p; (0, 0, 0, -1) where none
    does or p is in no camera's view: the caller's general blend decides (its fallbacks)."""
    if not in_view(rig, p):
        return wp.vec4(0.0, 0.0, 0.0, -1.0)
    cams = rig.cams
    alpha2 = alpha * alpha * (1.0 + APERTURE2_SLACK)
    dmin = float(alpha)
    dist = _vec_b_f()
    for q in range(bl.n):
        c = bl.c[q]
        dq = float(alpha)
        if distance2(cams, c, x) < alpha2:
            dq = distance(cams, c, x)
            dmin = wp.min(dmin, dq)
        dist[q] = dq
    # (weighted colour, weight) of the cameras that see p (those behind their own depth do not
    # count here: no colour is read for them)
    acc = wp.vec4(0.0)
    for q in range(bl.n):
        c = bl.c[q]
        # the tests as continues: the sums change only at the body's end, so no branch of a
        # nested test carries a copy of them
        dd = dist[q]
        if not (dd < alpha):
            continue
        wt = aperture_weight(dd, dmin, alpha, s)
        if not (wt > 0.0):
            continue
        sm = sample_seen(cams, colour, dep, c, p, colour.w, colour.h, tol, occlusion, cubic)
        if not (sm[3] > 0.0):
            continue
        acc += sm * wt
    if acc[3] > 0.0:
        return wp.vec4(acc[0] / acc[3], acc[1] / acc[3], acc[2] / acc[3], 1.0)
    return wp.vec4(0.0, 0.0, 0.0, -1.0)



@wp.struct
class RunLists:
    """A run's lists (``run_lists``), the ``lists`` of the run forms' hooks."""

    k: KList
    b: BList


@wp.func
def run_lists(rig: PlanarRig, view: View, i: int, j0: int, j1: int, kmax: int, alpha: float, s: float) -> RunLists:
    """The depth kernels' run lists of pixels j0 to j1 - 1 of row i: ``run_k_list``'s and
    ``run_b_list``'s; n = -1 (the per-pixel lookups) where the run has no box."""
    out = RunLists()
    out.k.n = -1
    out.b.n = -1
    box = run_box(rig, view, i, j0, j1)
    if box[0] == 1:
        out.k = run_k_list(rig, box[1], box[2], kmax, box[3])
        out.b = run_b_list(rig, box[1], box[2], alpha, s, box[3])
    return out


@wp.func
def listed_k(rig: PlanarRig, lists: RunLists, x: wp.vec3, kmax: int, dep: wp.array3d(dtype=float)) -> wp.vec4i:
    """``k_hook`` of the run forms: ``k_nearest`` from the run's list where it has one."""
    if lists.k.n >= 0:
        return list_k_nearest(rig, lists.k, x, kmax)
    return _family.k_nearest(rig, x, kmax, dep)


def _make_listed_hook(occlusion: bool):
    blend = _family.blend[occlusion]
    occ_c = 1 if occlusion else 0

    @wp.func
    def listed_hook(rig: PlanarRig, colour: Tiles, dep: wp.array3d(dtype=float), lists: RunLists, x: wp.vec3,
                    p: wp.vec3, alpha: float, s: float, sp: Search) -> wp.vec4:
        """``blend_hook`` of the run forms: ``listed_blend`` where the run has a list and a listed
        aperture camera sees p, else the kind's blend (its fallbacks)."""
        r = wp.vec4(0.0, 0.0, 0.0, -1.0)
        if lists.b.n >= 0:
            r = listed_blend(rig, colour, dep, lists.b, x, p, alpha, s, sp.tol, wp.static(occ_c), sp.cubic)
        if r[3] < 0.0:
            r = blend(rig, colour, dep, x, p, alpha, s, sp.tol, sp.cubic)
        return r

    return listed_hook


# [occlusion]: the run forms' blend hook (here and in ``temporal.py``)
listed_hook = {occ: _make_listed_hook(occ) for occ in (False, True)}


def _make_depth_runs(occlusion: bool):
    depth_pixel = _family.make_depth_pixel(False, listed_k, listed_hook[occlusion])

    @wp.kernel(enable_backward=False)
    def render_depth_runs(
        view: View,
        rig: PlanarRig,
        colour: Tiles,
        dep: wp.array3d(dtype=float),
        s_pos: wp.array(dtype=wp.vec3),
        s_rot: wp.array(dtype=wp.mat33),
        s_k: wp.array(dtype=wp.vec4),
        s_dep: wp.array3d(dtype=float),
        sp: Search,
        alpha: float,
        s: float,
        span: int,
        # outputs
        out_rgb: wp.array2d(dtype=wp.vec3),
        out_depth: wp.array2d(dtype=float),
        out_cov: wp.array2d(dtype=float),
    ):
        """``render_depth[(occlusion, False)]`` for runs of ``span`` pixels of each row: the
        nearest cameras and the blend's from the run's lists (the same cameras), the search
        and the fallbacks the per-pixel kernel's (``family.Family.make_depth_pixel``)."""
        bi, jb = wp.tid()
        i = band_row(view, bi)
        js = run_span(jb, span, out_rgb.shape[1])
        if js[0] < js[1]:
            lists = run_lists(rig, view, i, js[0], js[1], wp.clamp(sp.cams, 1, 4), alpha, s)
            for j in range(js[0], js[1]):
                r, t = depth_pixel(rig, colour, dep, lists, view.origin, pixel_ray(i, j, view.rot, view.k), s_pos,
                                   s_rot, s_k, s_dep, sp, alpha, s)
                put(out_rgb, out_depth, out_cov, i, j, r, t)

    return render_depth_runs


# [occlusion]: the depth kernel's run form (no depth proxies), for the CPU
render_depth_runs = {occ: _make_depth_runs(occ) for occ in (False, True)}

@wp.func
def far_corner(p: wp.vec3, lo: wp.vec2, hi: wp.vec2) -> float:
    """Distance from p (plane coordinates) to the farthest corner of the box [lo, hi]: no point
    of the box is farther."""
    fx = wp.max(wp.abs(p[0] - lo[0]), wp.abs(p[0] - hi[0]))
    fy = wp.max(wp.abs(p[1] - lo[1]), wp.abs(p[1] - hi[1]))
    return wp.sqrt(fx * fx + fy * fy)


@wp.func
def box_gap2(p: wp.vec3, lo: wp.vec2, hi: wp.vec2) -> float:
    """Squared distance from p (plane coordinates) to the box [lo, hi]: no point of the box is nearer."""
    ex = p[0] - wp.clamp(p[0], lo[0], hi[0])
    ey = p[1] - wp.clamp(p[1], lo[1], hi[1])
    return ex * ex + ey * ey


@wp.func
def listing_reach(rig: PlanarRig, win: wp.vec4i, lo: wp.vec2, hi: wp.vec2, alpha: float, s: float, slack: float) -> float:
    """How far from the box [lo, hi] a camera can be and still weigh MIN_WEIGHT of the nearest
    aperture camera's for some point of the box (exponent s): every point's nearest camera is
    within the least farthest-corner distance over the window's cameras (dbound), and a
    camera's weight reaches MIN_WEIGHT at alpha - r_min (alpha - dmin); alpha where dbound is
    not under alpha (``slack`` added, and 1e-3 of it)."""
    cams = rig.cams
    dbound = float(3.0e38)
    for r in range(win[3]):
        run = run_of(cams, win, r)
        for e in range(run[0], run[1]):
            dbound = wp.min(dbound, far_corner(cams.x[cams.cell_items[e]], lo, hi))
    reach = alpha
    if dbound < alpha and s > 0.0:
        reach = wp.min(alpha, alpha - reach_ratio(s) * (alpha - dbound))
    return reach * (1.0 + 1.0e-3) + slack



# the refocus fast path (a viewer on the plane of a parallel rig): ``refocus``
refocus_rows = make_refocus_rows(__name__)
# the focus-plane kernel's run form, for the CPU: ``focus_fast``
render_focus_fast = make_focus_fast(PlanarRig, window, surface, focus_t, in_view, listing_reach, box_gap2,
                                    _nearest_masked, _focus_pixel, __name__)
