"""Planar light-field kernels (seed 7.3-7.6): focus-plane and depth-based focusing.

What is planar here is only the surface (the rig plane, a focus plane parallel to it, the
near/far bracket as plane depths) and the camera lookup (a uniform grid of cells over the
plane, CSR lists, so per-pixel cost depends on the aperture, not the camera count); the
blend, the depth search and the fallback order are ``common.Family``'s. One kernel per
focus mode, so the focus-plane path never pays for the depth search. Plus the refocus
fast path (a viewer on the plane of a parallel rig).
"""

import warp as wp

from .common import (
    APERTURE2_SLACK,
    MASK_CAMS,
    CamMask,
    _Sums,
    clip_edge,
    FALLBACK_COV,
    FAR_DEPTH,
    GRAZING_EPS,
    MIN_WEIGHT,
    Family,
    RigCameras,
    Search,  # noqa: F401  (the host builds it from this module)
    Tiles,
    View,
    aperture_weight,
    band_row,
    distance,
    distance2,
    gather,
    insert_nearest,
    fetch_bilinear,
    pixel_ray,
    project,
    put,
    ray_plane,
    run_of,
    sample,
    texel,
    unit_rgb,
)

# forward passes only: no adjoint code to compile (planar: 10 s instead of 17 s here)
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
    """Ray parameter of the focus plane, ``focus`` behind the rig plane (seed 7.4)."""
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
# Run lists (issue 14): the cameras that a lookup can pick for any pixel of a run of a row,
# listed once for the run (the depth kernels' run form here and in ``temporal.py``). A run's
# rig crossings lie in the box between its first and last (``run_box``).
K_LIST = 16
B_LIST = 32
_vec_k_i = wp.types.vector(length=K_LIST, dtype=wp.int32)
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
def run_lists(rig: PlanarRig, view: View, i: int, j0: int, j1: int, kmax: int, alpha: float,
              s: float) -> tuple[KList, BList]:
    """The depth kernels' run lists of pixels j0 to j1 - 1 of row i: ``run_k_list``'s and
    ``run_b_list``'s; n = -1 (the per-pixel lookups) where the run has no box."""
    kl = KList()
    kl.n = -1
    bl = BList()
    bl.n = -1
    box = run_box(rig, view, i, j0, j1)
    if box[0] == 1:
        kl = run_k_list(rig, box[1], box[2], kmax, box[3])
        bl = run_b_list(rig, box[1], box[2], alpha, s, box[3])
    return kl, bl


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
    for q in range(bl.n):
        c = bl.c[q]
        if distance2(cams, c, x) < alpha2:
            dmin = wp.min(dmin, distance(cams, c, x))
    sums = _Sums()
    for q in range(bl.n):
        c = bl.c[q]
        if distance2(cams, c, x) < alpha2:
            dd = distance(cams, c, x)
            if dd < alpha:
                wt = aperture_weight(dd, dmin, alpha, s)
                if wt > 0.0:
                    sums = gather(sums, sample(cams, colour, dep, c, p, colour.w, colour.h, tol, occlusion,
                                               cubic), wt)
    if sums[3] > 0.0:
        return wp.vec4(sums[0] / sums[3], sums[1] / sums[3], sums[2] / sums[3], 1.0)
    return wp.vec4(0.0, 0.0, 0.0, -1.0)


def _make_depth_runs(occlusion: bool):
    blend = _family.blend[occlusion]
    focus_depth = _family.focus_depth[False]
    depth_bracket = _family.depth_bracket
    k_nearest = _family.k_nearest
    occ_c = 1 if occlusion else 0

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
        and the fallbacks the per-pixel kernel's."""
        bi, jb = wp.tid()
        i = band_row(view, bi)
        j0 = jb * span
        j1 = wp.min(j0 + span, out_rgb.shape[1])
        if j0 >= j1:
            return
        o = view.origin
        kmax = wp.clamp(sp.cams, 1, 4)
        kl, bl = run_lists(rig, view, i, j0, j1, kmax, alpha, s)
        for j in range(j0, j1):
            d = pixel_ray(i, j, view.rot, view.k)
            sx = surface(rig, o, d)
            br = depth_bracket(rig, o, d, sx, sp)
            if br[2] == 0.0:
                put(out_rgb, out_depth, out_cov, i, j, wp.vec4(0.0), 0.0)
                continue
            x = wp.vec3(sx[0], sx[1], sx[2])
            kc = wp.vec4i(-1, -1, -1, -1)
            if kl.n >= 0:
                kc = list_k_nearest(rig, kl, x, kmax)
            else:
                kc = k_nearest(rig, x, kmax, dep)
            t = focus_depth(rig, dep, o, d, x, br[0], br[1], sp, s_pos, s_rot, s_k, s_dep, kc)
            pt = o + d * t
            r = wp.vec4(0.0, 0.0, 0.0, -1.0)
            if bl.n >= 0:
                r = listed_blend(rig, colour, dep, bl, x, pt, alpha, s, sp.tol, wp.static(occ_c), sp.cubic)
            if r[3] < 0.0:
                r = blend(rig, colour, dep, x, pt, alpha, s, sp.tol, sp.cubic)
            put(out_rgb, out_depth, out_cov, i, j, r, t)

    return render_depth_runs


# [occlusion]: the depth kernel's run form (no depth proxies), for the CPU
render_depth_runs = {occ: _make_depth_runs(occ) for occ in (False, True)}


# ----------------------------------------------------------------------------------------
# Refocus fast path (seed 7.4's "ratios" simplification taken to its end): when the viewer
# sits on the rig plane with the cameras' own orientation and intrinsics, and every camera
# is parallel to the plane, each camera's image is only shifted by a constant for the whole
# frame and its aperture weight is a constant too. The frame is then a weighted sum of
# shifted images, streamed one camera at a time (no geometry per pixel).
@wp.func
def clamped_tap(
    colour: Tiles, c: int, y0: int, y1: int, x: int,
    w00: float, w01: float, w10: float, w11: float, wt: float,
) -> wp.vec4:
    """A weighted 2x2 footprint at column x whose columns are clamped to the image."""
    w = colour.w
    x0 = wp.clamp(x, 0, w - 1)
    x1 = wp.clamp(x + 1, 0, w - 1)
    col = (texel(colour, c, y0, x0) * w00 + texel(colour, c, y0, x1) * w01 + texel(colour, c, y1, x0) * w10
           + texel(colour, c, y1, x1) * w11)
    return wp.vec4(col[0], col[1], col[2], wt)


@wp.func
def refocus_accumulate(
    colour: Tiles,
    cams: wp.array(dtype=int),
    shifts: wp.array(dtype=wp.vec3),
    i: int,
    j0: int,
    j1: int,
    acc: wp.array2d(dtype=wp.vec4),
):
    """acc[i, j0:j1] += w_c * (bilinear colour of camera c at the pixel shifted by (du_c, dv_c), 1)
    for every camera c of ``cams`` (shifts[q] = (du, dv, w)), where the shifted pixel is in image.

    Each camera's shift is the same for every pixel, so are its bilinear weights: the row's
    pixels are walked for one camera after another, the accumulators staying in cache.
    """
    h = colour.h
    w = colour.w
    for q in range(cams.shape[0]):
        c = cams[q]
        sh = shifts[q]
        v = float(i) + 0.5 + sh[1]
        if v >= 0.0 and v <= float(h):
            y = v - 0.5
            y0f = wp.floor(y)
            fy = y - y0f
            y0 = wp.clamp(int(y0f), 0, h - 1)
            y1 = wp.clamp(int(y0f) + 1, 0, h - 1)
            x0f = wp.floor(sh[0])
            fx = sh[0] - x0f
            ix = int(x0f)
            wt = sh[2]
            w00 = (1.0 - fx) * (1.0 - fy) * wt
            w01 = fx * (1.0 - fy) * wt
            w10 = (1.0 - fx) * fy * wt
            w11 = fx * fy * wt
            # pixels whose shifted centre is in the image: 0 <= j + 0.5 + du <= w
            jlo = wp.max(j0, int(wp.ceil(-0.5 - sh[0])))
            jhi = wp.min(j1, int(wp.floor(float(w) - 0.5 - sh[0])) + 1)
            # inside them, those whose 2x2 footprint needs no clamping
            ja = wp.min(wp.max(jlo, -ix), jhi)
            jb2 = wp.max(wp.min(jhi, w - 1 - ix), ja)
            if jb2 > ja:
                # the right texels of one pixel are the left texels of the next: 2 loads a pixel
                a0 = texel(colour, c, y0, ja + ix)
                b0 = texel(colour, c, y1, ja + ix)
                for j in range(ja, jb2):
                    a1 = texel(colour, c, y0, j + ix + 1)
                    b1 = texel(colour, c, y1, j + ix + 1)
                    col = a0 * w00 + a1 * w01 + b0 * w10 + b1 * w11
                    acc[i, j] = acc[i, j] + wp.vec4(col[0], col[1], col[2], wt)
                    a0 = a1
                    b0 = b1
            for j in range(jlo, ja):
                acc[i, j] = acc[i, j] + clamped_tap(colour, c, y0, y1, j + ix, w00, w01, w10, w11, wt)
            for j in range(jb2, jhi):
                acc[i, j] = acc[i, j] + clamped_tap(colour, c, y0, y1, j + ix, w00, w01, w10, w11, wt)


@wp.kernel
def refocus_rows(
    view: View,
    colour: Tiles,
    cams: wp.array(dtype=int),
    shifts: wp.array(dtype=wp.vec3),
    order: wp.array(dtype=int),
    order_shifts: wp.array(dtype=wp.vec2),
    n: wp.vec3,
    focus: float,
    acc: wp.array2d(dtype=wp.vec4),
    # outputs
    out_rgb: wp.array2d(dtype=wp.vec3),
    out_depth: wp.array2d(dtype=float),
    out_cov: wp.array2d(dtype=float),
):
    """The refocus fast path, a thread per row (long runs amortise the per-thread cost best
    here): the aperture cameras ``cams`` accumulated (``refocus_accumulate``), then each
    pixel: rgb = acc.rgb / acc.w (coverage 1); where no aperture camera saw it, the first
    camera of ``order`` (every camera, nearest first; order_shifts[q] its (du, dv)) that has
    the shifted pixel in its image, as the general kernel's fallback (in focus-plane mode,
    'sees' is 'has it in view'; coverage FALLBACK_COVERAGE); nothing (coverage 0) where none
    has. rgb clamped to [0, 1] as ``put`` does; depth along the ray to the focus plane."""
    bi, _ = wp.tid()
    i = band_row(view, bi)
    wd = out_rgb.shape[1]
    for j in range(wd):
        acc[i, j] = wp.vec4(0.0)
    refocus_accumulate(colour, cams, shifts, i, 0, wd, acc)
    for j in range(wd):
        a = acc[i, j]
        if a[3] > 0.0:
            out_rgb[i, j] = unit_rgb(wp.vec3(a[0], a[1], a[2]) / a[3])
            out_cov[i, j] = 1.0
        else:
            out_rgb[i, j] = wp.vec3(0.0)
            out_cov[i, j] = 0.0
            for q in range(order.shape[0]):
                u = float(j) + 0.5 + order_shifts[q][0]
                v = float(i) + 0.5 + order_shifts[q][1]
                if u >= 0.0 and v >= 0.0 and u <= float(colour.w) and v <= float(colour.h):
                    out_rgb[i, j] = unit_rgb(fetch_bilinear(colour, order[q], u, v))
                    out_cov[i, j] = FALLBACK_COV
                    break
        if out_cov[i, j] > 0.0:
            out_depth[i, j] = ray_plane(view.origin, pixel_ray(i, j, view.rot, view.k), -n * focus, n)
        else:
            out_depth[i, j] = 0.0


# ----------------------------------------------------------------------------------------
# Focus-plane fast path (issue 14): the general blend of ``common.Family`` specialised to the
# plane. A thread renders a run of ``span`` pixels of a row. Along a row the unnormalised view
# ray d(j) is linear in the column j, and so, times d(j).n, are the rig crossing and every
# camera's homogeneous image coordinates of the focus point: a pixel costs one division for the
# crossing and one per camera it samples. The run's cameras are listed once, with those linear
# forms: the cameras within the aperture of the bounding box of the run's rig crossings (every
# crossing lies on the segment between the run's first and last when no ray of the run is
# parallel to the plane). A pixel tests only them, in squared distance, against the radius
# where a camera's weight reaches MIN_WEIGHT of the nearest's; it projects, fetches and weighs
# only those. A pixel that no aperture camera sees falls back, as ``render_focus`` does, to the
# nearest camera that has the point in view: the first such pixel of a run lists the cameras out
# to twice that reach, and the answer is taken where nothing unlisted can be nearer and no other
# camera is as near (a tie breaks by index there). The same cameras, weights and fallback as
# ``render_focus``; a run the fast path cannot list for (its box reaches more than FAST_LIST
# cameras, a ray of it is parallel to the plane) and a fallback it cannot settle run the
# general kernel's pixel.
FAST_LIST = 48
_vec_fast_i = wp.types.vector(length=FAST_LIST, dtype=wp.int32)
# a listed camera's row: its plane coordinates (u, v) and the linear forms (U, V, Z at the run's
# first pixel, then their steps per column) of its image coordinates, signed so that Z > 0 in front
_row8 = wp.types.vector(length=8, dtype=wp.float32)
_mat_fast = wp.types.matrix(shape=(FAST_LIST, 8), dtype=wp.float32)
CU, CV, UA, VA, ZA, UB, VB, ZB = (wp.constant(q) for q in range(8))


@wp.func
def pixel_dir(i: int, j: float, rot: wp.mat33, k: wp.vec4) -> wp.vec3:
    """The unnormalised world direction through pixel (row i, column j) (``pixel_ray``'s before
    its normalisation)."""
    return rot * wp.vec3((j + 0.5 - k[2]) / k[0], -(float(i) + 0.5 - k[3]) / k[1], -1.0)


@wp.func
def image_form(rot: wp.mat33, kc: wp.vec4, a: wp.vec3) -> wp.vec3:
    """(U, V, Z) of a camera (rot = camera_from_world, intrinsics kc) for the homogeneous point
    offset a from its centre: u = U / Z, v = V / Z, in front where Z > 0 (linear in a)."""
    q = rot * a
    z = -q[2]
    return wp.vec3(kc[0] * q[0] + kc[2] * z, kc[3] * z - kc[1] * q[1], z)


@wp.func
def fast_row(cams: RigCameras, c: int, o: wp.vec3, da: wp.vec3, db: wp.vec3, nda: float, ndb: float, ff: float,
             sgn: float) -> _row8:
    """Camera c's row of ``render_focus_fast``'s table for a run whose rays are da + j db (their
    components along the normal nda, ndb) and focus points o + d ff / d.n (module section)."""
    rel = o - cams.pos[c]
    fa = image_form(cams.rot[c], cams.k[c], rel * nda + da * ff) * sgn
    fb = image_form(cams.rot[c], cams.k[c], rel * ndb + db * ff) * sgn
    cx = cams.x[c]
    return _row8(cx[0], cx[1], fa[0], fa[1], fa[2], fb[0], fb[1], fb[2])


# pixels of slack around a camera's image in ``run_mask`` (float32 rounding of the linear forms
# against ``project``'s)
MASK_MARGIN = wp.constant(1.0)


@wp.func
def run_mask(cams: RigCameras, o: wp.vec3, da: wp.vec3, db: wp.vec3, nda: float, ndb: float, ff: float, sgn: float,
             last: float, w: int, h: int) -> CamMask:
    """The cameras of the rig (at most MASK_CAMS) that can have a focus point of the run in their
    image: those where some j in [0, last] has Z > 0 and U / Z, V / Z inside the image (its
    ``fast_row`` linear forms: each bound a + b j >= 0 is a ``clip_edge`` step), with
    MASK_MARGIN pixels and a relative slack for rounding, so that a camera left out has none
    of them in view by ``project``'s reckoning either."""
    m = CamMask()
    fw = float(w) + MASK_MARGIN
    fh = float(h) + MASK_MARGIN
    for c in range(cams.pos.shape[0]):
        row = fast_row(cams, c, o, da, db, nda, ndb, ff, sgn)
        za = row[ZA]
        zb = row[ZB]
        ua = row[UA]
        ub = row[UB]
        va = row[VA]
        vb = row[VB]
        sl = 1.0e-3 * (wp.abs(za) + wp.abs(zb) * last) + 1.0e-30
        iv = wp.vec2(-1.0e-3, last + 1.0e-3)
        iv = clip_edge(-zb, za + sl, iv)
        iv = clip_edge(-(ub + MASK_MARGIN * zb), ua + MASK_MARGIN * za + sl * fw, iv)
        iv = clip_edge(-(fw * zb - ub), fw * za - ua + sl * fw, iv)
        iv = clip_edge(-(vb + MASK_MARGIN * zb), va + MASK_MARGIN * za + sl * fh, iv)
        iv = clip_edge(-(fh * zb - vb), fh * za - va + sl * fh, iv)
        if iv[0] <= iv[1]:
            m[c / 32] = m[c / 32] | (1 << (c % 32))
    return m


@wp.func
def ratio_weight(r: float, s: float) -> float:
    """``aperture_weight`` from its ratio r = (alpha - d) / (alpha - dmin) (the same rounding for
    the exponents it special-cases)."""
    r = wp.clamp(r, 0.0, 1.0)
    if s == 0.0:
        return 1.0
    if r <= 0.0:
        return 0.0
    wt = float(0.0)
    if s == 4.0:
        r2 = r * r
        wt = r2 * r2
    elif s == 2.0:
        wt = r * r
    elif s == 1.0:
        wt = r
    else:
        wt = wp.exp(s * wp.log(r))
    return wp.where(wt < MIN_WEIGHT, 0.0, wt)


@wp.func
def fetch_inside(img: Tiles, c: int, u: float, v: float) -> wp.vec3:
    """``fetch_bilinear`` at (u, v) in [0, w] x [0, h]: no clamping where the footprint is inside."""
    x = u - 0.5
    y = v - 0.5
    if x >= 0.0 and y >= 0.0 and x < float(img.w - 1) and y < float(img.h - 1):
        x0 = int(x)
        y0 = int(y)
        fx = x - float(x0)
        fy = y - float(y0)
        a0 = texel(img, c, y0, x0)
        b0 = texel(img, c, y0 + 1, x0)
        a = a0 + (texel(img, c, y0, x0 + 1) - a0) * fx
        b = b0 + (texel(img, c, y0 + 1, x0 + 1) - b0) * fx
        return a + (b - a) * fy
    return fetch_bilinear(img, c, u, v)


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
        r_min = wp.exp(wp.log(MIN_WEIGHT) / s) * (1.0 - 1.0e-4)
        reach = wp.min(alpha, alpha - r_min * (alpha - dbound))
    return reach * (1.0 + 1.0e-3) + slack


@wp.kernel
def render_focus_fast(
    view: View,
    rig: PlanarRig,
    colour: Tiles,
    dep: wp.array3d(dtype=float),
    focus: float,
    alpha: float,
    s: float,
    span: int,
    # outputs
    out_rgb: wp.array2d(dtype=wp.vec3),
    out_depth: wp.array2d(dtype=float),
    out_cov: wp.array2d(dtype=float),
):
    """``render_focus`` for the runs of ``span`` pixels of each row (module section above)."""
    bi, jb = wp.tid()
    i = band_row(view, bi)
    width = out_rgb.shape[1]
    j0 = jb * span
    j1 = wp.min(j0 + span, width)
    if j0 >= j1:
        return
    o = view.origin
    n = rig.n
    cams = rig.cams
    h = colour.h
    w = colour.w
    fw = float(w)
    fh = float(h)
    # d(j) = da + (j - j0) db along the run, and d(j).n = nda + (j - j0) ndb (offsets from the
    # run's first pixel: small multipliers keep float32's rounding at the crossing's own)
    da = pixel_dir(i, float(j0), view.rot, view.k)
    db = view.rot * wp.vec3(1.0 / view.k[0], 0.0, 0.0)
    on = wp.dot(o, n)
    nda = wp.dot(da, n)
    ndb = wp.dot(db, n)
    # the rig crossing times d.n: (ou - on u.d(j)/d.n) d.n, linear in j
    ou = wp.dot(o, rig.u_axis)
    ov = wp.dot(o, rig.v_axis)
    xa = wp.vec2(ou * nda - on * wp.dot(da, rig.u_axis), ov * nda - on * wp.dot(da, rig.v_axis))
    xb = wp.vec2(ou * ndb - on * wp.dot(db, rig.u_axis), ov * ndb - on * wp.dot(db, rig.v_axis))
    ff = -focus - on  # the focus point is o + d(j) ff / d(j).n
    dn0 = nda
    dn1 = nda + float(j1 - 1 - j0) * ndb
    listed = _vec_fast_i()
    tab = _mat_fast()
    n_list = int(-1)  # -1: no list (every pixel runs the general blend)
    n_all = int(-1)  # the blend's cameras and the fallback's after them
    reach = float(0.0)  # every camera within reach of the run's box is listed
    fb_built = int(0)  # the fallback's cameras are listed when a pixel of the run first needs them
    # the cameras that can see any of the run's focus points (run_mask), for a fallback the list
    # cannot settle: built when a pixel first needs it (0), built (1), not possible (-1: more
    # than MASK_CAMS cameras)
    mask = CamMask()
    mask_built = int(0)
    hint = int(-1)  # the last such pixel's fallback camera
    # the box of the run's rig crossings (its centre and half its larger side)
    lo = wp.vec2(0.0)
    hi = wp.vec2(0.0)
    mid = wp.vec3(0.0)
    half = float(0.0)
    # a camera's weight reaches MIN_WEIGHT of the nearest's where (alpha - d) / (alpha - dmin)
    # reaches r_min; a little below it here (rounding), the weight itself decides
    r_min = float(0.0)
    if s > 0.0:
        r_min = wp.exp(wp.log(MIN_WEIGHT) / s) * (1.0 - 1.0e-4)
    # the focus points of the run lie on the segment between its ends, and the joint view is
    # convex: both ends in it, every point is
    all_in = int(0)
    sgn = wp.where(dn0 > 0.0, 1.0, -1.0)
    if dn0 * dn1 > 0.0 and wp.abs(dn0) >= GRAZING_EPS and wp.abs(dn1) >= GRAZING_EPS:
        a0 = xa / dn0
        a1 = (xa + xb * float(j1 - 1 - j0)) / dn1
        lo = wp.vec2(wp.min(a0[0], a1[0]), wp.min(a0[1], a1[1]))
        hi = wp.vec2(wp.max(a0[0], a1[0]), wp.max(a0[1], a1[1]))
        half = wp.max(hi[0] - lo[0], hi[1] - lo[1]) * 0.5
        mid = wp.vec3(0.5 * (lo[0] + hi[0]), 0.5 * (lo[1] + hi[1]), 0.0)
        # slack for the per-pixel rounding of the crossings (relative to the coordinates' size)
        slack = 1.0e-5 * (wp.abs(mid[0]) + wp.abs(mid[1]) + half)
        ext = alpha * (1.0 + 1.0e-3) + slack
        if half < 1.0e15 and ext < 1.0e15:
            win = window(rig, mid, half + ext)
            # a camera farther from the box than where its weight could reach MIN_WEIGHT of
            # the nearest's is not listed
            ext = listing_reach(rig, win, lo, hi, alpha, s, slack)
            n_list = int(0)
            ext2 = ext * ext
            for r in range(win[3]):
                run = run_of(cams, win, r)
                for e in range(run[0], run[1]):
                    c = cams.cell_items[e]
                    if box_gap2(cams.x[c], lo, hi) <= ext2 and n_list >= 0:
                        if n_list < FAST_LIST:
                            listed[n_list] = c
                            tab[n_list] = fast_row(cams, c, o, da, db, nda, ndb, ff, sgn)
                            n_list += 1
                        else:
                            n_list = int(-1)
            n_all = n_list
            reach = ext
    alpha2 = alpha * alpha * (1.0 + APERTURE2_SLACK)
    if n_list >= 0:
        pa = o + da * (ff / dn0)
        pb = o + (da + db * float(j1 - 1 - j0)) * (ff / dn1)
        if ff / dn0 > 0.0 and in_view(rig, pa) and in_view(rig, pb):
            all_in = 1
    for j in range(j0, j1):
        fj = float(j - j0)
        dn = nda + ndb * fj
        d = da + db * fj
        dl = wp.length(d)
        general = n_list < 0 or wp.abs(dn) < GRAZING_EPS * dl  # a ray parallel to the plane as it tells one
        if not general:
            inv = 1.0 / dn
            t_f = ff * inv
            if t_f <= 0.0 or t_f * dl >= FAR_DEPTH or (all_in == 0 and not in_view(rig, o + d * t_f)):
                put(out_rgb, out_depth, out_cov, i, j, wp.vec4(0.0), 0.0)
                continue
            xu = (xa[0] + xb[0] * fj) * inv
            xv = (xa[1] + xb[1] * fj) * inv
            dmin2 = alpha2
            for q in range(n_list):
                ex = xu - tab[q, CU]
                ey = xv - tab[q, CV]
                dmin2 = wp.min(dmin2, ex * ex + ey * ey)
            col = wp.vec3(0.0)
            wsum = float(0.0)
            if dmin2 < alpha2:
                dmin = wp.sqrt(dmin2)
                if dmin < alpha:
                    dthr = alpha - r_min * (alpha - dmin)
                    dthr2 = dthr * dthr * (1.0 + APERTURE2_SLACK)
                    inv_den = 1.0 / wp.max(alpha - dmin, 1.0e-30)
                    for q in range(n_list):
                        ex = xu - tab[q, CU]
                        ey = xv - tab[q, CV]
                        dd2 = ex * ex + ey * ey
                        if dd2 <= dthr2 and dd2 < alpha2:
                            dd = wp.sqrt(dd2)
                            if dd < alpha:
                                wt = ratio_weight((alpha - dd) * inv_den, s)
                                z = tab[q, ZA] + tab[q, ZB] * fj
                                if wt > 0.0 and z > 1.0e-20 * wp.abs(dn):
                                    iz = 1.0 / z
                                    u = (tab[q, UA] + tab[q, UB] * fj) * iz
                                    v = (tab[q, VA] + tab[q, VB] * fj) * iz
                                    if u >= 0.0 and v >= 0.0 and u <= fw and v <= fh:
                                        col += fetch_inside(colour, listed[q], u, v) * wt
                                        wsum += wt
            if wsum > 0.0:
                iw = 1.0 / wsum
                put(out_rgb, out_depth, out_cov, i, j, wp.vec4(col[0] * iw, col[1] * iw, col[2] * iw, 1.0), t_f * dl)
                continue
            # nobody in the aperture has the point in view: the nearest listed camera that has,
            # where nothing unlisted can be nearer and no other is as near (a tie breaks by index
            # in the general kernel). The first such pixel of the run lists the cameras out to
            # ext_fb after the blend's (all of them, or none: the list then reaches ext only).
            if fb_built == 0:
                fb_built = 1
                ext_fb = 2.0 * reach
                ext2 = reach * reach
                win_fb = window(rig, mid, half + ext_fb)
                fb2 = ext_fb * ext_fb
                for r in range(win_fb[3]):
                    run = run_of(cams, win_fb, r)
                    for e in range(run[0], run[1]):
                        c = cams.cell_items[e]
                        e2 = box_gap2(cams.x[c], lo, hi)
                        if e2 > ext2 and e2 <= fb2 and n_all >= 0:
                            if n_all < FAST_LIST:
                                listed[n_all] = c
                                tab[n_all] = fast_row(cams, c, o, da, db, nda, ndb, ff, sgn)
                                n_all += 1
                            else:
                                n_all = int(-1)
                if n_all >= 0:
                    reach = ext_fb
                else:
                    n_all = n_list
            best = int(-1)
            best2 = float(3.0e38)
            next2 = float(3.0e38)
            bu = float(0.0)
            bv = float(0.0)
            for q in range(n_all):
                z = tab[q, ZA] + tab[q, ZB] * fj
                if z > 1.0e-20 * wp.abs(dn):
                    iz = 1.0 / z
                    u = (tab[q, UA] + tab[q, UB] * fj) * iz
                    v = (tab[q, VA] + tab[q, VB] * fj) * iz
                    if u >= 0.0 and v >= 0.0 and u <= fw and v <= fh:
                        ex = xu - tab[q, CU]
                        ey = xv - tab[q, CV]
                        dd2 = ex * ex + ey * ey
                        if dd2 < best2:
                            next2 = best2
                            best2 = dd2
                            best = q
                            bu = u
                            bv = v
                        elif dd2 < next2:
                            next2 = dd2
            if best >= 0 and best2 < reach * reach * (1.0 - 1.0e-4) and next2 > best2 * (1.0 + 1.0e-4) + 1.0e-30:
                cl = fetch_bilinear(colour, listed[best], bu, bv)
                put(out_rgb, out_depth, out_cov, i, j, wp.vec4(cl[0], cl[1], cl[2], FALLBACK_COV), t_f * dl)
                continue
            # not settled: the nearest camera that has the point in view lies past the listed ones
            # (a view turned past the capture: most of its pixels, their camera far across the
            # rig). The general kernel's fallback from its own crossing and focus point, looked
            # for among the cameras that can see any focus point of the run alone (``run_mask``,
            # built when a pixel of the run first needs it; rigs of at most MASK_CAMS cameras)
            # instead of walking the rig's windows: the same camera
            if mask_built == 0:
                mask_built = -1
                if cams.pos.shape[0] <= MASK_CAMS:
                    mask = run_mask(cams, o, da, db, nda, ndb, ff, sgn, float(j1 - 1 - j0), w, h)
                    mask_built = 1
            if mask_built == 1:
                du = d / dl
                sx = surface(rig, o, du)
                t_g = focus_t(rig, o, du, focus)
                if sx[3] < FAR_DEPTH and t_g > 0.0 and t_g < FAR_DEPTH:
                    pg = o + du * t_g
                    cf = _nearest_masked(rig, wp.vec3(sx[0], sx[1], sx[2]), pg, w, h, dep, mask, hint)
                    if cf >= 0:
                        hint = cf
                        uvz = project(pg, cams.pos[cf], cams.rot[cf], cams.k[cf])
                        cl = fetch_bilinear(colour, cf, uvz[0], uvz[1])
                        put(out_rgb, out_depth, out_cov, i, j, wp.vec4(cl[0], cl[1], cl[2], FALLBACK_COV), t_g)
                    else:
                        put(out_rgb, out_depth, out_cov, i, j, wp.vec4(0.0), 0.0)
                    continue
        # the general kernel's pixel: no list, a ray parallel to the plane, or nobody in the
        # aperture has the point in view (the fallback, from the same crossing as there: ties
        # between equally near cameras break the same way)
        rg, t_g = _focus_pixel(rig, colour, dep, o, d / dl, focus, alpha, s)
        put(out_rgb, out_depth, out_cov, i, j, rg, t_g)
