"""Depth-based focusing for consecutive head poses (the depth search stage of ray setup ->
intersection -> camera lookup -> depth search -> sampling/weights -> blend -> fill): each pixel's depth search
starts from the previous frame's depth reprojected to the new pose.

* ``splat_depth``: every pixel of the previous frame with a depth is a 3D point; it is
  projected into the new view and its distance along the new ray is written (nearest wins)
  to the 2x2 pixels around the projection, so small shifts leave no pinholes.
* ``render_depth_prior``: where a pixel has a prior t, the ray is checked against the
  nearest camera's depth at t (1 - w) and t (1 + w): in front at the near end, behind at the
  far end, and no depth jump between them (a surface, not an occlusion edge) means the
  surface lies in that narrow bracket, and a short bisection refines it (the second-nearest
  camera tries where the nearest does not see the point, then, past the rig's edge, the
  camera facing the prior point). Where another of the search's cameras already has the
  ray behind its surface in front of the bracket, that camera's march up to the bracket
  (as the full search runs it) decides: a plain crossing there is taken (the full search
  takes the nearest crossing of any camera), a depth edge is ignored. Pixels where the
  last frame found no surface (sky, or outside every camera's view: they reproject as
  directions) are confirmed by the nearest camera's march and a look at the others' depth
  at the middle and far end of the bracket. Anywhere else (no prior: disocclusions, the first
  frame; a failed check: a moved edge, a new asset frame) the pixel runs the full search
  of the kind's ``render_depth`` (``common.Family``). The blend is the full one: no colour
  is reused.
* Two passes (``phase`` 1, 2) where a last frame seeds this one (the same asset frame or a
  new one, whose grid pixels confirm their priors against its own depth): the first
  searches the pixels of even rows and columns (a quarter), the second the rest, each of
  which takes the mean depth of its two or four grid neighbours where they were refined
  from their prior, agree to the bracket's width and the mean lies in the pixel's own prior
  bracket (``from_coarse``; or all found no surface, and so did the last frame here) and
  else searches itself as above. Its blend is the full one too. Phase 0: one pass, every
  pixel searched.
  The grid rule keeps the frame's quality (the tests hold it to the single pass) while a
  quarter of the pixels search.
* A frame with no last one (``render_single``), coarse to fine in three passes: phase 4 the
  pixels of rows and columns that are multiples of 4, each searched in full; phase 5 the
  coarse grid's other pixels, phase 3 the rest, each seeded by the grid of the pass before
  (``from_grid``: spacing 4, then 2): where its two or four neighbours there found a surface at
  depths that agree to the bracket's width, it refines their mean (its nearest camera marching
  up to the bracket first: a thin surface between them is not lost); where all found none, its
  nearest cameras confirm none; else it searches in full.

One kernel per rig kind (planar, sphere) from the kind's surface and lookup, and
  for planar rigs on the CPU its run form (``render_depth_prior_runs``: a thread per run of
  pixels, the cameras listed once a run; the same frames).
"""

import os

from typing import Any

import warp as wp

from . import planar, sphere
from .blend import put
from .common import FAR_DEPTH
from .rays import View, band_row, pixel_ray, run_span
from .sampling import Tiles
from .search import Search, bisect_crossing, depth_sign, march_t, search_camera

wp.set_module_options({"enable_backward": False})

# phases 5 and 3: how many of a grid-seeded pixel's nearest cameras march from the bracket's start up to
# its seed bracket (``seeded_depth``'s ``front``). LFPLAY_FRONT_MARCH sets it (profiling)
FRONT_MARCH = wp.constant(int(os.environ.get("LFPLAY_FRONT_MARCH", "1")))


@wp.struct
class Prior:
    origin: wp.vec3  # previous viewer position (rig-relative)
    rot: wp.mat33  # previous world_from_camera
    k: wp.vec4  # previous intrinsics


@wp.kernel
def splat_depth(
    prev: Prior,
    prev_t: wp.array2d(dtype=float),
    prev_status: wp.array2d(dtype=wp.int8),
    view: View,
    width: int,
    height: int,
    row0: int,
    # outputs
    prior: wp.array2d(dtype=float),
    sky: wp.array2d(dtype=wp.int8),
):
    """prior[new pixel] = min over previous pixels landing there of their distance along the new
    ray; sky[new pixel] = 1 where a previous pixel with no surface (status 2, 3 or 6) lands (its
    direction, reprojected at infinity)."""
    bi, j = wp.tid()
    i = bi + row0
    t = prev_t[i, j]
    ps = prev_status[i, j]
    nosurf = ps == wp.int8(2) or ps == wp.int8(3) or ps == wp.int8(6)
    if t <= 0.0 and not nosurf:
        return
    # a pixel with no surface (sky, or outside every camera's view: depth 0 there) moves as a
    # direction at infinity; a surface point as the point
    dp = pixel_ray(i, j, prev.rot, prev.k)
    p = prev.origin + dp * t
    q = wp.transpose(view.rot) * wp.where(nosurf, dp, p - view.origin)
    z = -q[2]
    if z <= 1.0e-9:
        return
    u = view.k[0] * q[0] / z + view.k[2]
    v = view.k[3] - view.k[1] * q[1] / z
    tn = wp.length(p - view.origin)
    x0 = int(wp.floor(u - 0.5))
    y0 = int(wp.floor(v - 0.5))
    for dy in range(2):
        for dx in range(2):
            x = x0 + dx
            y = y0 + dy
            if x >= 0 and y >= 0 and x < width and y < height:
                if nosurf:
                    sky[y, x] = wp.int8(1)
                else:
                    wp.atomic_min(prior, y, x, tn)


@wp.kernel
def merge_prior(
    other: wp.array2d(dtype=float),
    other_sky: wp.array2d(dtype=wp.int8),
    row0: int,
    # outputs
    prior: wp.array2d(dtype=float),
    sky: wp.array2d(dtype=wp.int8),
):
    """prior = min(prior, other), sky = max(sky, other_sky): two bands' splats as one (thread
    (i, j): pixel (row0 + i, j))."""
    i, j = wp.tid()
    i += row0
    prior[i, j] = wp.min(prior[i, j], other[i, j])
    if other_sky[i, j] > sky[i, j]:
        sky[i, j] = other_sky[i, j]


@wp.func
def refine(o: wp.vec3, d: wp.vec3, t0: float, t_lo: float, t_hi: float, c: int, sp: Search, width: float, steps: int,
           pos: wp.array(dtype=wp.vec3), rot: wp.array(dtype=wp.mat33), ks: wp.array(dtype=wp.vec4),
           dep: wp.array3d(dtype=float)) -> wp.vec2:
    """(t, ok): the crossing of the ray behind camera c's depth inside [t0 (1 - width), t0 (1 + width)]
    by ``steps`` bisections; ok = 0 when the bracket holds no plain surface crossing."""
    lo = wp.max(t0 * (1.0 - width), t_lo)
    hi = wp.min(t0 * (1.0 + width), t_hi)
    if not (hi > lo):
        return wp.vec2(t0, 0.0)
    q0 = rot[c] * (o - pos[c])
    q1 = rot[c] * d
    kc = ks[c]
    a = depth_sign(q0, q1, lo, kc, c, dep)
    b = depth_sign(q0, q1, hi, kc, c, dep)
    if a[0] <= 0.0 or b[0] > 0.0 or b[1] >= FAR_DEPTH:
        return wp.vec2(t0, 0.0)
    if a[1] - b[1] > sp.tol * wp.max(b[1], 1.0e-6) + 1.0e-6:  # a depth jump: an edge seen from c
        return wp.vec2(t0, 0.0)
    bs = bisect_crossing(q0, q1, kc, c, dep, lo, hi, steps)
    return wp.vec2(0.5 * (bs[0] + bs[1]), 1.0)


@wp.func
def behind(o: wp.vec3, d: wp.vec3, t: float, c: int, pos: wp.array(dtype=wp.vec3), rot: wp.array(dtype=wp.mat33),
           ks: wp.array(dtype=wp.vec4), dep: wp.array3d(dtype=float)) -> bool:
    """True when the ray point at t lies behind camera c's depth surface (a crossing before t)."""
    return depth_sign(rot[c] * (o - pos[c]), rot[c] * d, t, ks[c], c, dep)[0] <= 0.0


@wp.func
def in_pass(phase: int, i: int, j: int) -> bool:
    """Whether pixel (i, j) is rendered in ``phase``: 0 every pixel; 1 the coarse grid's (even
    rows and columns); 2 and 3 the others; 4 the coarser grid's (rows and columns that are
    multiples of 4); 5 the coarse grid's others."""
    on2 = i % 2 == 0 and j % 2 == 0
    if phase == 0:
        return True
    if phase == 1:
        return on2
    if phase == 4:
        return i % 4 == 0 and j % 4 == 0
    if phase == 5:
        return on2 and not (i % 4 == 0 and j % 4 == 0)
    return not on2


@wp.func
def grid_corners(i: int, j: int, step: int) -> wp.vec4i:
    """(i0, i1, j0, j1): the rows and columns of the grid of spacing ``step`` around pixel
    (i, j) (i0 = i1 on a grid row, j0 = j1 on a grid column): its two or four grid
    neighbours, or itself."""
    i0 = i - i % step
    j0 = j - j % step
    return wp.vec4i(i0, i0 + wp.where(i % step != 0, step, 0), j0, j0 + wp.where(j % step != 0, step, 0))


@wp.func
def surface_class(st: int) -> int:
    """1 for a pixel status that found a surface (0 refined, 1 full search, 4 from the grid),
    3 for one that found none (2 confirmed, 3 full search, 6 from the grid)."""
    return wp.where(st == 2 or st == 3 or st == 6, 3, 1)


@wp.func
def grid_shared(status: wp.array2d(dtype=wp.int8), i: int, j: int, step: int, by_class: int) -> int:
    """The status (``by_class``: its ``surface_class``) that the two or four pixels of the grid
    of spacing ``step`` around pixel (i, j) all share, as the passes before left them; -1 where
    they differ or one lies past the frame (``grid_mean``'s neighbours)."""
    g = grid_corners(i, j, step)
    if g[1] >= status.shape[0] or g[3] >= status.shape[1]:
        return -1
    s00 = int(status[g[0], g[2]])
    s01 = int(status[g[0], g[3]])
    s10 = int(status[g[1], g[2]])
    s11 = int(status[g[1], g[3]])
    if by_class != 0:
        s00 = surface_class(s00)
        s01 = surface_class(s01)
        s10 = surface_class(s10)
        s11 = surface_class(s11)
    if s00 != s01 or s00 != s10 or s00 != s11:
        return -1
    return s00


@wp.func
def grid_mean(out_t: wp.array2d(dtype=float), i: int, j: int, width: float, step: int) -> float:
    """The mean t of the pixels of the grid of spacing ``step`` around pixel (i, j) (inside the
    frame) where their depths agree to ``width`` (no edge between them); -1 where they do not."""
    g = grid_corners(i, j, step)
    a = out_t[g[0], g[2]]
    b = out_t[g[0], g[3]]
    c = out_t[g[1], g[2]]
    e = out_t[g[1], g[3]]
    lo = wp.min(wp.min(a, b), wp.min(c, e))
    hi = wp.max(wp.max(a, b), wp.max(c, e))
    if not (lo > 0.0) or hi > lo * (1.0 + width):
        return -1.0
    return 0.25 * ((a + b) + (c + e))


@wp.func
def from_coarse(status: wp.array2d(dtype=wp.int8), out_t: wp.array2d(dtype=float), i: int, j: int, t0: float,
                sky_prev: int, width: float, t_lo: float, t_hi: float) -> wp.vec2:
    """(t, status) of a pixel off the coarse grid from its coarse neighbours (the two or four
    grid pixels around it, searched by the first pass): where all were refined from their prior
    (status 0), their depths agree to ``width`` (the prior's bracket: no edge between them)
    and their mean lies inside this pixel's own prior bracket t0 (1 -+ width) (what the last
    frame found here: a thin surface splatted here, or no prior, fails), their mean, status 4;
    where all found no surface and the last frame found none here either (no surface
    splatted, a direction splatted: sky_prev), none: (t_hi, 6); else status -1, the pixel
    searches itself."""
    sg = grid_shared(status, i, j, 2, 0)
    if sg == 2:
        if sky_prev == 1 and t0 >= FAR_DEPTH:
            return wp.vec2(t_hi, 6.0)
        return wp.vec2(0.0, -1.0)
    if sg != 0 or t0 >= FAR_DEPTH:
        return wp.vec2(0.0, -1.0)
    tm = grid_mean(out_t, i, j, width, 2)
    if tm < 0.0:
        return wp.vec2(0.0, -1.0)
    if wp.abs(tm - t0) > width * t0 or tm < t_lo or tm > t_hi:
        return wp.vec2(0.0, -1.0)
    return wp.vec2(tm, 4.0)


@wp.func
def from_grid(status: wp.array2d(dtype=wp.int8), out_t: wp.array2d(dtype=float), i: int, j: int,
              width: float, step: int) -> wp.vec2:
    """(t0, sky) seed of a pixel off the grid of spacing ``step`` in a frame with no last frame
    to seed it (phases 5 and 3), from its two or four neighbours on that grid as the passes
    before left them (each searched in full, or refined from the coarser grid's seed): where
    every one found a surface and their depths agree to ``width`` (no edge between them), their
    mean t0 and sky 0 (the pixel refines it in the narrow bracket); where every one found none,
    FAR_DEPTH and sky 1 (its nearest cameras confirm none); else FAR_DEPTH and sky 0: the pixel
    runs the full search."""
    sg = grid_shared(status, i, j, step, 1)
    if sg == 3:
        return wp.vec2(FAR_DEPTH, 1.0)
    if sg != 1:
        return wp.vec2(FAR_DEPTH, 0.0)
    tm = grid_mean(out_t, i, j, width, step)
    if tm < 0.0:
        return wp.vec2(FAR_DEPTH, 0.0)
    return wp.vec2(tm, 0.0)


def _make_search(fam):
    """The seeded depth search of one pixel (module docstring), for both forms of the kind's
    kernel: (t, status) for a ray o + t d crossing the rig at x, with bracket [t_lo, t_hi], its
    kmax nearest cameras kc (``k_nearest``'s), the prior t0 (FAR_DEPTH: none) and sky_prev = 1
    where the last frame found no surface there. status: 0 refined from the prior, 1 full
    search, 2 no surface (confirmed), 3 no surface found by the full search."""
    nearest = fam.nearest
    foot = fam.foot
    focus_depth = fam.focus_depth[False]

    @wp.func
    def seeded_depth(rig: Any, dep: wp.array3d(dtype=float), o: wp.vec3, d: wp.vec3, x: wp.vec3, t_lo: float,
                     t_hi: float, sp: Search, kc: wp.vec4i, kmax: int, t0: float, sky_prev: int, width: float,
                     steps: int, front: int) -> wp.vec2:
        t = float(t_hi)
        done = int(0)
        st_ = int(0)
        cp = rig.cams.pos
        cr = rig.cams.rot
        ck = rig.cams.k
        if t0 < FAR_DEPTH:
            # the nearest camera, then the second (the nearest may not see the point)
            for q in range(wp.min(kmax, 2)):
                c = kc[q]
                if done == 0 and c >= 0:
                    r = refine(o, d, t0, t_lo, t_hi, c, sp, width, steps, cp, cr, ck, dep)
                    if r[1] > 0.0:
                        t = r[0]
                        done = 1
            if done == 0:
                # past the rig's edge the nearest cameras may not see the point (the full search
                # found it with the cameras facing it): the camera facing the prior point, where
                # none of the nearest ones has the ray behind its surface at the bracket's far end
                xf = foot(rig, o + d * t0)
                c = nearest(rig, xf, xf, rig.cams.near, 0, 0, 0, dep, 0.0)
                if c >= 0 and c != kc[0] and c != kc[1]:
                    far_clear = int(1)
                    for q in range(kmax):
                        if far_clear == 1 and kc[q] >= 0 and behind(o, d, t_hi, kc[q], cp, cr, ck, dep):
                            far_clear = 0
                    if far_clear == 1:
                        r = refine(o, d, t0, t_lo, t_hi, c, sp, width, steps, cp, cr, ck, dep)
                        if r[1] > 0.0:
                            t = r[0]
                            done = 1
            if done == 1:
                # the full search takes the nearest plain crossing of any of its cameras: where the
                # ray is already behind another camera's surface in front of the bracket, that
                # camera's own march up to the bracket (as the full search runs it) says whether its
                # first crossing there is a surface (nearer: taken) or a depth edge (ignored)
                # ``front``: the first so many cameras march up to the bracket in any case (a seed
                # from the grid neighbours has not seen what lies in front of this pixel's own ray:
                # a thin surface between them)
                t_chk = wp.max(t0 * (1.0 - width), t_lo)
                for q in range(kmax):
                    if kc[q] >= 0 and (q < front or behind(o, d, t_chk, kc[q], cp, cr, ck, dep)):
                        rq = search_camera(o, d, t_lo, t_hi, t_chk, kc[q], sp, cp, cr, ck, dep)
                        if rq[1] > 0.0 and rq[2] == 0.0 and rq[0] < t:
                            t = rq[0]
        elif sky_prev == 1 and kc[0] >= 0:
            # no surface here last frame: the nearest camera's march confirms it, and the other
            # cameras show nothing in front of the bracket's middle and far end (else full search)
            r0 = search_camera(o, d, t_lo, t_hi, t_hi, kc[0], sp, cp, cr, ck, dep)
            if r0[1] == 0.0:
                clear = int(1)
                t_mid = march_t(t_lo, t_hi, 1, 2)
                for q in range(1, kmax):
                    if clear == 1 and kc[q] >= 0:
                        if behind(o, d, t_mid, kc[q], cp, cr, ck, dep) or behind(o, d, t_hi, kc[q], cp, cr, ck, dep):
                            clear = 0
                if clear == 1:
                    done = 1
                    st_ = int(2)
        if done == 0:
            st_ = int(1)
            t = focus_depth(rig, dep, o, d, x, t_lo, t_hi, sp, cp, cr, ck, dep, kc)
            if t >= t_hi:
                st_ = int(3)
        return wp.vec2(t, float(st_))

    return seeded_depth



def _make_pixel(fam, surface, k_hook, blend_hook):
    """One pixel of ``render_depth_prior`` (both forms): its rig crossing and bracket, the
    second pass's grid rule (``from_coarse``), else the seeded search (the nearest cameras from
    ``k_hook``), the blend at the found point (``blend_hook``); writes status, out_t and the
    outputs (the kernel's docstring)."""
    seeded_depth = _make_search(fam)
    depth_bracket = fam.depth_bracket

    @wp.func
    def prior_pixel(rig: Any, colour: Tiles, dep: wp.array3d(dtype=float), lists: Any, o: wp.vec3, d: wp.vec3,
                    i: int, j: int, sp: Search, alpha: float, s: float, prior: wp.array2d(dtype=float),
                    sky: wp.array2d(dtype=wp.int8), width: float, steps: int, phase: int,
                    status: wp.array2d(dtype=wp.int8), out_t: wp.array2d(dtype=float),
                    out_rgb: wp.array2d(dtype=wp.vec3), out_depth: wp.array2d(dtype=float),
                    out_cov: wp.array2d(dtype=float)):
        status[i, j] = wp.int8(0)
        out_t[i, j] = 0.0
        sx = surface(rig, o, d)
        br = depth_bracket(rig, o, d, sx, sp)
        if br[2] == 0.0:
            put(out_rgb, out_depth, out_cov, i, j, wp.vec4(0.0), 0.0)
            return
        t_lo = br[0]
        t_hi = br[1]
        x = wp.vec3(sx[0], sx[1], sx[2])
        sd = wp.vec2(0.0, -1.0)
        t0 = prior[i, j]
        sky_prev = int(sky[i, j])
        front = int(0)
        if phase == 2:
            sd = from_coarse(status, out_t, i, j, t0, sky_prev, width, t_lo, t_hi)
        elif phase == 3 or phase == 5:
            g = from_grid(status, out_t, i, j, width, wp.where(phase == 5, 4, 2))
            t0 = g[0]
            sky_prev = int(g[1])
            front = FRONT_MARCH
        if sd[1] < 0.0:
            kmax = wp.clamp(sp.cams, 1, 4)
            kc = k_hook(rig, lists, x, kmax, dep)
            sd = seeded_depth(rig, dep, o, d, x, t_lo, t_hi, sp, kc, kmax, t0, sky_prev, width, steps, front)
        t = sd[0]
        status[i, j] = wp.int8(int(sd[1]))
        out_t[i, j] = t
        rr = blend_hook(rig, colour, dep, lists, x, o + d * t, alpha, s, sp)
        put(out_rgb, out_depth, out_cov, i, j, rr, t)

    return prior_pixel


def _make(fam, rig_type, surface, occlusion: bool, module: str):
    prior_pixel = _make_pixel(fam, surface, fam.k_window_hook, fam.blend_hook[occlusion])

    @wp.kernel(enable_backward=False, module=module)
    def render_depth_prior(
        view: View,
        rig: rig_type,
        colour: Tiles,
        dep: wp.array3d(dtype=float),
        sp: Search,
        alpha: float,
        s: float,
        prior: wp.array2d(dtype=float),
        sky: wp.array2d(dtype=wp.int8),
        width: float,
        steps: int,
        phase: int,
        status: wp.array2d(dtype=wp.int8),
        out_t: wp.array2d(dtype=float),
        # outputs
        out_rgb: wp.array2d(dtype=wp.vec3),
        out_depth: wp.array2d(dtype=float),
        out_cov: wp.array2d(dtype=float),
    ):
        """The kind's ``render_depth`` with a per-pixel depth prior. status[i, j]: 0 refined from
        the prior, 1 full search, 2 no surface (confirmed by the nearest cameras where the last
        frame found none there either), 3 no surface found by the full search, 4 a surface and
        6 no surface from the coarse grid (``from_coarse``). out_t[i, j]: the search's t (also
        where no camera gives the pixel a colour), the next frame's prior. phase 0: every pixel;
        1: the coarse grid's; 2: the others (module docstring)."""
        bi, j = wp.tid()
        i = band_row(view, bi)
        if in_pass(phase, i, j):
            prior_pixel(rig, colour, dep, 0, view.origin, pixel_ray(i, j, view.rot, view.k), i, j, sp, alpha, s,
                        prior, sky, width, steps, phase, status, out_t, out_rgb, out_depth, out_cov)

    return render_depth_prior


def _make_runs(fam, occlusion: bool, module: str):
    """``render_depth_prior`` for planar rigs, a thread for a run of ``span`` pixels of a row:
    the cameras that ``k_nearest`` and the blend can pick for any pixel of the run are listed
    once (``planar.run_lists``), so a pixel looks at a few cameras instead of walking the grid.
    The same cameras as the per-pixel kernel (``k_nearest``'s window rule included); the
    blend's sums in another order (rounding); a run that cannot list (crossings out of reach,
    too many cameras) and a pixel that no listed aperture camera sees run the per-pixel code."""
    prior_pixel = _make_pixel(fam, planar.surface, planar.listed_k, planar.listed_hook[occlusion])

    @wp.kernel(enable_backward=False, module=module)
    def render_depth_prior_runs(
        view: View,
        rig: planar.PlanarRig,
        colour: Tiles,
        dep: wp.array3d(dtype=float),
        sp: Search,
        alpha: float,
        s: float,
        prior: wp.array2d(dtype=float),
        sky: wp.array2d(dtype=wp.int8),
        width: float,
        steps: int,
        phase: int,
        status: wp.array2d(dtype=wp.int8),
        out_t: wp.array2d(dtype=float),
        span: int,
        # outputs
        out_rgb: wp.array2d(dtype=wp.vec3),
        out_depth: wp.array2d(dtype=float),
        out_cov: wp.array2d(dtype=float),
    ):
        bi, jb = wp.tid()
        i = band_row(view, bi)
        js = run_span(jb, span, out_rgb.shape[1])
        if js[0] < js[1] and not ((phase == 1 or phase == 5) and i % 2 == 1) and not (phase == 4 and i % 4 != 0):
            lists = planar.run_lists(rig, view, i, js[0], js[1], wp.clamp(sp.cams, 1, 4), alpha, s)
            for j in range(js[0], js[1]):
                if in_pass(phase, i, j):
                    prior_pixel(rig, colour, dep, lists, view.origin, pixel_ray(i, j, view.rot, view.k), i, j, sp,
                                alpha, s, prior, sky, width, steps, phase, status, out_t, out_rgb, out_depth, out_cov)

    return render_depth_prior_runs



# [(surface kind, occlusion)]: the planar and sphere families
_KINDS = {
    "plane": (planar._family, planar.PlanarRig, planar.surface),
    "sphere": (sphere._family, sphere.SphereRig, sphere.surface),
}
render_depth_prior = {(kind, occ): _make(*spec, occ, f"{__name__}_{kind}") for kind, spec in _KINDS.items()
                      for occ in (False, True)}
# the planar kernels' run form (pixels a thread renders: lfplay.playback.temporal.RUN_SPAN)
render_depth_prior_runs = {occ: _make_runs(planar._family, occ, f"{__name__}_plane_runs") for occ in (False, True)}
