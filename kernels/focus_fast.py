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

The kernel's steps: ``run_rays`` (the run's linear forms), ``list_aperture`` (its box and the
blend's cameras, their ``fast_row`` rows), then per pixel the listed blend, then the
fallbacks in turn: the nearest listed camera (the list extended by ``list_fallback`` the
first time), ``masked_fallback`` (among the cameras of ``fallback_mask``), and the general
kernel's pixel. The loops over the table stay in the kernel: a @wp.func takes its arguments
by value, and the table would be copied at every pixel.
"""

import warp as wp

from .blend import put, ratio_weight, reach_ratio
from .common import FALLBACK_COV, FAR_DEPTH, GRAZING_EPS
from .intersect import clip_edge
from .lookup import APERTURE2_SLACK, MASK_CAMS, CamMask, RigCameras, run_of
from .rays import View, band_row, pixel_dir, project, run_span
from .reliability import Spread, spread_add, spread_out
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


@wp.struct
class RunRays:
    """The rays of a run of pixels as linear forms in fj, a pixel's column offset from the run's
    first: the ray d = da + fj db, its normal component d.n = nda + fj ndb, the rig crossing
    times d.n = xa + fj xb, the focus point o + d ff / d.n; last: fj of the run's last pixel;
    sgn: the sign of d.n at its first (``fast_row``'s forms have Z > 0 in front)."""

    o: wp.vec3
    da: wp.vec3
    db: wp.vec3
    nda: float
    ndb: float
    xa: wp.vec2
    xb: wp.vec2
    ff: float
    last: float
    sgn: float


@wp.func
def run_rays(view: View, n: wp.vec3, u_axis: wp.vec3, v_axis: wp.vec3, i: int, j0: int, j1: int,
             focus: float) -> RunRays:
    """``RunRays`` of pixels j0 to j1 - 1 of row i, for the rig plane through the origin with
    normal n and axes u_axis, v_axis, and the focus plane ``focus`` in front of it. Offsets from
    the run's first pixel: small multipliers keep float32's rounding at the crossing's own."""
    r = RunRays()
    o = view.origin
    r.o = o
    da = pixel_dir(i, float(j0), view.rot, view.k)
    db = view.rot * wp.vec3(1.0 / view.k[0], 0.0, 0.0)
    r.da = da
    r.db = db
    on = wp.dot(o, n)
    nda = wp.dot(da, n)
    ndb = wp.dot(db, n)
    r.nda = nda
    r.ndb = ndb
    # the rig crossing times d.n: (ou - on u.d(j)/d.n) d.n, linear in j
    ou = wp.dot(o, u_axis)
    ov = wp.dot(o, v_axis)
    r.xa = wp.vec2(ou * nda - on * wp.dot(da, u_axis), ov * nda - on * wp.dot(da, v_axis))
    r.xb = wp.vec2(ou * ndb - on * wp.dot(db, u_axis), ov * ndb - on * wp.dot(db, v_axis))
    r.ff = -focus - on
    r.last = float(j1 - 1 - j0)
    r.sgn = wp.where(nda > 0.0, 1.0, -1.0)
    return r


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


@wp.struct
class RunList:
    """How far a run's camera list goes (``list_aperture``, ``list_fallback``; the list itself,
    camera cam[q] with its ``fast_row`` tab[q], is the kernel's, passed on by reference: a
    struct member would be copied at every read). The blend takes the first n_blend (-1: no
    list, every pixel runs the general kernel's), the fallback the first n_all; every camera
    within ``reach`` of the box [lo, hi] of the run's rig crossings (centre mid, half its
    larger side ``half``) is listed; fb_built = 1 once the fallback's cameras are."""

    n_blend: int
    n_all: int
    reach: float
    lo: wp.vec2
    hi: wp.vec2
    mid: wp.vec3
    half: float
    fb_built: int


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
def fallback_mask(cams: RigCameras, rays: RunRays, w: int, h: int) -> tuple[CamMask, int]:
    """(``run_mask`` of the run, 1) on a rig of at most MASK_CAMS cameras; (no cameras, -1) on
    a larger one (its fallback pixels run the general kernel's, which walks the rig's windows)."""
    if cams.pos.shape[0] <= MASK_CAMS:
        return run_mask(cams, rays.o, rays.da, rays.db, rays.nda, rays.ndb, rays.ff, rays.sgn, rays.last, w, h), 1
    return CamMask(), -1


def make_focus_fast(rig_type, window, surface, focus_t, in_view, listing_reach, box_gap2, nearest_masked, focus_pixel,
                    module: str):
    """``render_focus_fast`` of a planar kind (its struct, surface, lookup and its family's
    ``nearest_masked`` and ``focus_pixel``), built into Warp module ``module``."""

    @wp.func
    def append_cameras(rig: rig_type, lst: RunList, cam_in: _vec_fast_i, win: wp.vec4i, inner2: float,
                       outer2: float) -> tuple[RunList, _vec_fast_i]:
        """The list with the cameras of window ``win`` whose squared distance from its box lies
        in (inner2, outer2] appended in the window's order (n_all counts the list; -1 once more
        than FAST_LIST would be listed: the list is then incomplete). Their table rows are the
        kernel's to add (``fast_row``): the table is written in place there, never copied."""
        cams = rig.cams
        out = lst
        cam = cam_in
        n = out.n_all
        for r in range(win[3]):
            run = run_of(cams, win, r)
            for e in range(run[0], run[1]):
                c = cams.cell_items[e]
                e2 = box_gap2(cams.x[c], lst.lo, lst.hi)
                if e2 > inner2 and e2 <= outer2 and n >= 0:
                    if n < FAST_LIST:
                        cam[n] = c
                        n += 1
                    else:
                        n = int(-1)
        out.n_all = n
        return out, cam

    @wp.func
    def list_aperture(rig: rig_type, rays: RunRays, alpha: float, s: float) -> tuple[RunList, _vec_fast_i]:
        """The run's box and the blend's cameras: those within ``listing_reach`` of the box. No
        list (n_blend = -1) where a ray at the run's ends runs parallel to the plane or d.n
        changes sign along it (a ray between may then miss the plane), the box is out of
        float32's reach, or more than FAST_LIST cameras are within reach."""
        lst = RunList()
        cam = _vec_fast_i()
        lst.n_blend = -1
        lst.n_all = -1
        lst.reach = 0.0
        lst.fb_built = 0
        dn0 = rays.nda
        dn1 = rays.nda + rays.last * rays.ndb
        if dn0 * dn1 > 0.0 and wp.abs(dn0) >= GRAZING_EPS and wp.abs(dn1) >= GRAZING_EPS:
            a0 = rays.xa / dn0
            a1 = (rays.xa + rays.xb * rays.last) / dn1
            lo = wp.vec2(wp.min(a0[0], a1[0]), wp.min(a0[1], a1[1]))
            hi = wp.vec2(wp.max(a0[0], a1[0]), wp.max(a0[1], a1[1]))
            half = wp.max(hi[0] - lo[0], hi[1] - lo[1]) * 0.5
            mid = wp.vec3(0.5 * (lo[0] + hi[0]), 0.5 * (lo[1] + hi[1]), 0.0)
            lst.lo = lo
            lst.hi = hi
            lst.half = half
            lst.mid = mid
            # slack for the per-pixel rounding of the crossings (relative to the coordinates' size)
            slack = 1.0e-5 * (wp.abs(mid[0]) + wp.abs(mid[1]) + half)
            ext = alpha * (1.0 + 1.0e-3) + slack
            if half < 1.0e15 and ext < 1.0e15:
                win = window(rig, mid, half + ext)
                # a camera farther from the box than where its weight could reach MIN_WEIGHT of
                # the nearest's is not listed
                ext = listing_reach(rig, win, lo, hi, alpha, s, slack)
                lst.n_all = 0
                lst, cam = append_cameras(rig, lst, cam, win, -1.0, ext * ext)
                lst.n_blend = lst.n_all
                lst.reach = ext
        return lst, cam

    @wp.func
    def list_fallback(rig: rig_type, lst: RunList, cam: _vec_fast_i) -> tuple[RunList, _vec_fast_i]:
        """lst with the fallback's cameras after the blend's: those out to twice its reach (all
        of them, the reach doubled; or none where that is more than FAST_LIST: the list then
        reaches as far as before), fb_built = 1."""
        ext_fb = 2.0 * lst.reach
        win = window(rig, lst.mid, lst.half + ext_fb)
        out, cam_out = append_cameras(rig, lst, cam, win, lst.reach * lst.reach, ext_fb * ext_fb)
        out.fb_built = 1
        if out.n_all >= 0:
            out.reach = ext_fb
        else:
            out.n_all = out.n_blend
        return out, cam_out

    @wp.func
    def run_in_view(rig: rig_type, rays: RunRays) -> int:
        """1 where the focus points at both ends of the run are in front and in the rig's joint
        view: then every focus point of the run is (they lie on the segment between the ends,
        and the joint view is convex); else 0 (each pixel tests its own)."""
        dn0 = rays.nda
        dn1 = rays.nda + rays.last * rays.ndb
        pa = rays.o + rays.da * (rays.ff / dn0)
        pb = rays.o + (rays.da + rays.db * rays.last) * (rays.ff / dn1)
        if rays.ff / dn0 > 0.0 and in_view(rig, pa) and in_view(rig, pb):
            return 1
        return 0

    @wp.func
    def masked_fallback(rig: rig_type, colour: Tiles, dep: wp.array3d(dtype=float), o: wp.vec3, du: wp.vec3,
                        focus: float, mask: CamMask, hint: int) -> tuple[wp.vec4, float, int]:
        """The general kernel's fallback for the unit ray du, from its own rig crossing and
        focus point, looked for among the cameras of ``mask`` (``nearest_masked``, starting at
        camera ``hint``): ((r, g, b, FALLBACK_COV), t, camera) from the nearest camera that has
        the point in view, (0, 0, -1) where none has; camera -2 where the ray misses the rig or
        the focus plane (the general kernel's pixel decides)."""
        sx = surface(rig, o, du)
        t_g = focus_t(rig, o, du, focus)
        if sx[3] < FAR_DEPTH and t_g > 0.0 and t_g < FAR_DEPTH:
            cams = rig.cams
            pg = o + du * t_g
            cf = nearest_masked(rig, wp.vec3(sx[0], sx[1], sx[2]), pg, colour.w, colour.h, dep, mask, hint)
            if cf >= 0:
                uvz = project(pg, cams.pos[cf], cams.rot[cf], cams.k[cf])
                cl = fetch_bilinear(colour, cf, uvz[0], uvz[1])
                return wp.vec4(cl[0], cl[1], cl[2], FALLBACK_COV), t_g, cf
            return wp.vec4(0.0), 0.0, -1
        return wp.vec4(0.0), 0.0, -2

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
        """``render_focus`` for the runs of ``span`` pixels of each row (module section above):
        the run's cameras listed once, then per pixel the listed blend, else the nearest listed
        camera that has the focus point in view, else that camera among those that can see a
        focus point of the run, else the general kernel's pixel."""
        bi, jb = wp.tid()
        i = band_row(view, bi)
        js = run_span(jb, span, out_rgb.shape[1])
        if js[0] >= js[1]:
            return
        j0 = js[0]
        o = view.origin
        rays = run_rays(view, rig.n, rig.u_axis, rig.v_axis, i, j0, js[1], focus)
        cams = rig.cams
        lst, cam = list_aperture(rig, rays, alpha, s)
        tab = _mat_fast()
        for q in range(lst.n_blend):
            tab[q] = fast_row(cams, cam[q], rays.o, rays.da, rays.db, rays.nda, rays.ndb, rays.ff, rays.sgn)
        # the focus points of the run all in view: no pixel tests its own
        all_in = int(0)
        if lst.n_blend >= 0:
            all_in = run_in_view(rig, rays)
        r_min = reach_ratio(s)
        alpha2 = alpha * alpha * (1.0 + APERTURE2_SLACK)
        fw = float(colour.w)
        fh = float(colour.h)
        # the cameras that can see any of the run's focus points (``fallback_mask``), for a fallback
        # the list cannot settle: built when a pixel first needs it (0), built (1), not possible (-1)
        mask = CamMask()
        mask_built = int(0)
        hint = int(-1)  # the last such pixel's fallback camera
        # the run's forms as locals: the pixel loop reads them at every pixel
        da = rays.da
        db = rays.db
        nda = rays.nda
        ndb = rays.ndb
        xa = rays.xa
        xb = rays.xb
        ff = rays.ff
        n_blend = lst.n_blend  # the fallback's listing leaves it as it is
        for j in range(j0, js[1]):
            fj = float(j - j0)
            dn = nda + ndb * fj
            d = da + db * fj
            dl = wp.length(d)
            general = n_blend < 0 or wp.abs(dn) < GRAZING_EPS * dl  # a ray parallel to the plane as it tells one
            if not general:
                inv = 1.0 / dn
                t_f = ff * inv
                if t_f <= 0.0 or t_f * dl >= FAR_DEPTH or (all_in == 0 and not in_view(rig, o + d * t_f)):
                    put(out_rgb, out_depth, out_cov, i, j, wp.vec4(0.0), 0.0)
                    continue
                xu = (xa[0] + xb[0] * fj) * inv
                xv = (xa[1] + xb[1] * fj) * inv
                # the listed blend: the cameras within the aperture (the squared test first, so
                # that most cost no square root) whose weight can reach MIN_WEIGHT of the nearest's
                # (r_min) and that have the focus point in view, weighed as the general blend does
                dmin2 = alpha2
                for q in range(n_blend):
                    ex = xu - tab[q, CU]
                    ey = xv - tab[q, CV]
                    dmin2 = wp.min(dmin2, ex * ex + ey * ey)
                col = wp.vec3(0.0)
                wsum = float(0.0)
                spr = Spread()  # the reliability rule's sums (``reliability.reliable``)
                if dmin2 < alpha2:
                    dmin = wp.sqrt(dmin2)
                    if dmin < alpha:
                        dthr = alpha - r_min * (alpha - dmin)
                        dthr2 = dthr * dthr * (1.0 + APERTURE2_SLACK)
                        inv_den = 1.0 / wp.max(alpha - dmin, 1.0e-30)
                        for q in range(n_blend):
                            ex = xu - tab[q, CU]
                            ey = xv - tab[q, CV]
                            dd2 = ex * ex + ey * ey
                            # the tests as continues: the sums change only at the body's end, so
                            # no branch of a nested test carries a copy of them
                            if not (dd2 <= dthr2 and dd2 < alpha2):
                                continue
                            dd = wp.sqrt(dd2)
                            if not (dd < alpha):
                                continue
                            wt = ratio_weight((alpha - dd) * inv_den, s)
                            z = tab[q, ZA] + tab[q, ZB] * fj
                            if not (wt > 0.0 and z > 1.0e-20 * wp.abs(dn)):
                                continue
                            iz = 1.0 / z
                            u = (tab[q, UA] + tab[q, UB] * fj) * iz
                            v = (tab[q, VA] + tab[q, VB] * fj) * iz
                            if not (u >= 0.0 and v >= 0.0 and u <= fw and v <= fh):
                                continue
                            smp = fetch_inside(colour, cam[q], u, v)
                            col += smp * wt
                            wsum += wt
                            spr = spread_add(spr, smp, wt, (alpha - dd) * inv_den, dd)
                if wsum > 0.0:
                    iw = 1.0 / wsum
                    rgb = spread_out(wp.vec3(col[0] * iw, col[1] * iw, col[2] * iw), wsum, spr)
                    put(out_rgb, out_depth, out_cov, i, j, wp.vec4(rgb[0], rgb[1], rgb[2], 1.0), t_f * dl)
                    continue
                # nobody in the aperture has the point in view: the nearest listed camera that has,
                # where nothing unlisted can be nearer and no other is as near (a tie breaks by index
                # in the general kernel); the first such pixel of the run lists the fallback's cameras
                if lst.fb_built == 0:
                    grown, cam_fb = list_fallback(rig, lst, cam)
                    # the new cameras copied in place: the list itself is never reassigned in the
                    # pixel loop (a reassigned vector would be copied at every pixel that goes on)
                    for q in range(n_blend, grown.n_all):
                        cam[q] = cam_fb[q]
                        tab[q] = fast_row(cams, cam[q], rays.o, rays.da, rays.db, rays.nda, rays.ndb, rays.ff, rays.sgn)
                    lst = grown
                best = int(-1)
                best2 = float(3.0e38)
                next2 = float(3.0e38)
                bu = float(0.0)
                bv = float(0.0)
                for q in range(lst.n_all):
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
                if best >= 0 and best2 < lst.reach * lst.reach * (1.0 - 1.0e-4) and next2 > best2 * (1.0 + 1.0e-4) + 1.0e-30:
                    cl = fetch_bilinear(colour, cam[best], bu, bv)
                    put(out_rgb, out_depth, out_cov, i, j, wp.vec4(cl[0], cl[1], cl[2], FALLBACK_COV), t_f * dl)
                    continue
                # not settled: the nearest camera that has the point in view lies past the listed
                # ones (a view turned past the capture: most of its pixels, their camera far across
                # the rig)
                if mask_built == 0:
                    mask, mask_built = fallback_mask(cams, rays, colour.w, colour.h)
                if mask_built == 1:
                    rg, t_g, cf = masked_fallback(rig, colour, dep, o, d / dl, focus, mask, hint)
                    if cf >= -1:
                        if cf >= 0:
                            hint = cf
                        put(out_rgb, out_depth, out_cov, i, j, rg, t_g)
                        continue
            # the general kernel's pixel: no list, a ray parallel to the plane, or nobody in the
            # aperture has the point in view (the fallback, from the same crossing as there: ties
            # between equally near cameras break the same way)
            rg, t_g = focus_pixel(rig, colour, dep, o, d / dl, focus, alpha, s)
            put(out_rgb, out_depth, out_cov, i, j, rg, t_g)

    return render_focus_fast
