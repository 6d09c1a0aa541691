"""The focus-plane kernel's run form for planar rigs on the CPU (ray setup -> intersection ->
camera lookup -> depth search -> sampling/weights -> blend -> fill): the general blend of
``family.Family`` specialised to the plane, a thread for a run of ``span`` pixels of a row.

Along a row the unnormalised view ray d(j) is linear in the column j, and so, times d(j).n,
are the rig crossing and every camera's homogeneous image coordinates of the focus point: a
pixel costs one division for the crossing and one per camera it samples. The run's cameras
are listed once, with those linear forms: the cameras within the aperture of the bounding box
of the run's rig crossings (every crossing lies on the segment between the run's first and
last when no ray of the run is parallel to the plane). A pixel tests only them, in squared
distance, against the radius where a camera's weight reaches MIN_WEIGHT of the nearest's; it
projects, fetches and weighs only those. A pixel that no aperture camera sees falls back, as
``render_focus`` does, to the nearest camera that has the point in view: the first such pixel
of a run lists the cameras out to twice that reach, and the answer is taken where nothing
unlisted can be nearer and no other camera is as near (a tie breaks by index there); else,
among the cameras that can see any focus point of the run (``run_mask``). The same cameras,
weights and fallback as ``render_focus``; a run the fast path cannot list for (its box reaches
more than FAST_LIST cameras, a ray of it is parallel to the plane) and a fallback it cannot
settle run the general kernel's pixel.
"""

import warp as wp

from .blend import MIN_WEIGHT, put, ratio_weight
from .common import FALLBACK_COV, FAR_DEPTH, GRAZING_EPS
from .intersect import clip_edge
from .lookup import APERTURE2_SLACK, MASK_CAMS, CamMask, RigCameras, run_of
from .rays import View, band_row, pixel_dir, project
from .sampling import Tiles, fetch_bilinear, fetch_inside

FAST_LIST = 48
_vec_fast_i = wp.types.vector(length=FAST_LIST, dtype=wp.int32)
# a listed camera's row: its plane coordinates (u, v) and the linear forms (U, V, Z at the run's
# first pixel, then their steps per column) of its image coordinates, signed so that Z > 0 in front
_row8 = wp.types.vector(length=8, dtype=wp.float32)
_mat_fast = wp.types.matrix(shape=(FAST_LIST, 8), dtype=wp.float32)
CU, CV, UA, VA, ZA, UB, VB, ZB = (wp.constant(q) for q in range(8))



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




def make_focus_fast(rig_type, window, surface, focus_t, in_view, listing_reach, box_gap2, nearest_masked, focus_pixel,
                    module: str):
    """``render_focus_fast`` of a planar kind (its struct, surface, lookup and its family's
    ``nearest_masked`` and ``focus_pixel``), built into Warp module ``module``."""

    @wp.kernel(enable_backward=False, module=module)
    def render_focus_fast(
        view: View,
        rig: rig_type,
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
                        cf = nearest_masked(rig, wp.vec3(sx[0], sx[1], sx[2]), pg, w, h, dep, mask, hint)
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
            rg, t_g = focus_pixel(rig, colour, dep, o, d / dl, focus, alpha, s)
            put(out_rgb, out_depth, out_cov, i, j, rg, t_g)

    return render_focus_fast
