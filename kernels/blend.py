"""Weights and blend (ray setup -> intersection -> camera lookup -> depth search ->
sampling/weights -> blend -> fill): the aperture weight (alpha - |x - c|)^s of Cordingley 2017,
section 7.4, one camera's sample at the focus point, the blend's sums, the output write, and
the blend itself in its one fallback order (``make_blend``: built per rig kind by
``family.Family``).
"""

from typing import Any

import warp as wp

from .common import FALLBACK_COV
from .lookup import APERTURE2_SLACK, RigCameras, distance, distance2, look, run_of
from .rays import project
from .reliability import Spread, spread_add, spread_out
from .sampling import Tiles, blend_sample, fetch_bilinear, visible

# A camera whose aperture weight is below this fraction of the nearest aperture camera's
# (weight 1 after the normalisation) is left out of the blend: it changes the colour by at
# most this fraction and saves its texel fetches.
MIN_WEIGHT_FRACTION = 0.05
MIN_WEIGHT = wp.constant(MIN_WEIGHT_FRACTION)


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
def reach_ratio(s: float) -> float:
    """The ratio r = (alpha - d) / (alpha - dmin) below which ``ratio_weight`` is under
    MIN_WEIGHT for exponent s > 0, a little below it (rounding: the weight itself decides at
    the edge); 0 for s = 0 (every aperture camera weighs 1)."""
    if s > 0.0:
        return wp.exp(wp.log(MIN_WEIGHT) / s) * (1.0 - 1.0e-4)
    return 0.0


@wp.func
def aperture_weight(dist: float, dmin: float, alpha: float, s: float) -> float:
    """Cordingley 2017, section 7.4 aperture weight (alpha - |x - c|)^s, normalised by the nearest camera's
    (alpha - dmin) before the power so that huge exponents never underflow to 0/0; 0 below
    MIN_WEIGHT (a negligible camera)."""
    return ratio_weight((alpha - dist) / wp.max(alpha - dmin, 1.0e-30), s)

# the blend lists up to this many aperture cameras while it looks for the nearest, so that
# its second pass visits only them (more: it walks the window again)
LISTED = 16
_vec_listed_i = wp.types.vector(length=LISTED, dtype=wp.int32)
_vec_listed_f = wp.types.vector(length=LISTED, dtype=wp.float32)


@wp.func
def sample(cams: RigCameras, colour: Tiles, dep: wp.array3d(dtype=float), c: int, p: wp.vec3,
           w: int, h: int, tol: float, occlusion: int, cubic: float) -> wp.vec4:
    """(r, g, b, state) of camera c at p. State > 0: c sees p, and (r, g, b) is its colour
    times that state, a weight in (0, 1] for the aperture weight (occlusion 0: bilinear,
    weight 1; occlusion 1: ``blend_sample``, occluder texels down-weighted, Catmull-Rom by
    weight ``cubic`` where the footprint is clean). 0: in its image but behind its own
    depth (bilinear colour). -1: not in its image."""
    uvz = look(cams, c, p, w, h, dep, tol, 1)
    if uvz[2] <= 0.0:
        return wp.vec4(0.0, 0.0, 0.0, -1.0)
    if occlusion != 0:
        if visible(dep, c, uvz, tol):
            return blend_sample(colour, dep, c, uvz, tol, cubic)
        col = fetch_bilinear(colour, c, uvz[0], uvz[1])
        return wp.vec4(col[0], col[1], col[2], 0.0)
    col = fetch_bilinear(colour, c, uvz[0], uvz[1])
    return wp.vec4(col[0], col[1], col[2], 1.0)


@wp.func
def sample_seen(cams: RigCameras, colour: Tiles, dep: wp.array3d(dtype=float), c: int, p: wp.vec3,
                w: int, h: int, tol: float, occlusion: int, cubic: float) -> wp.vec4:
    """``sample`` where its state is above 0 (camera c sees p); elsewhere (0, 0, 0, state):
    no colour read for a camera that does not see p."""
    uvz = look(cams, c, p, w, h, dep, tol, 1)
    if uvz[2] <= 0.0:
        return wp.vec4(0.0, 0.0, 0.0, -1.0)
    if occlusion != 0:
        if not visible(dep, c, uvz, tol):
            return wp.vec4(0.0)
        return blend_sample(colour, dep, c, uvz, tol, cubic)
    col = fetch_bilinear(colour, c, uvz[0], uvz[1])
    return wp.vec4(col[0], col[1], col[2], 1.0)


@wp.func
def unit_rgb(c: wp.vec3) -> wp.vec3:
    """c clamped to [0, 1] per channel (a NaN becomes 0)."""
    return wp.vec3(wp.clamp(wp.where(c[0] == c[0], c[0], 0.0), 0.0, 1.0), wp.clamp(wp.where(c[1] == c[1], c[1], 0.0), 0.0, 1.0),
                   wp.clamp(wp.where(c[2] == c[2], c[2], 0.0), 0.0, 1.0))


@wp.func
def put(out_rgb: wp.array2d(dtype=wp.vec3), out_depth: wp.array2d(dtype=float), out_cov: wp.array2d(dtype=float),
        i: int, j: int, r: wp.vec4, t: float):
    """Write one output pixel: rgb clamped to [0, 1] (what a frame holds: Catmull-Rom
    overshoot and HDR tiles end here, and the host needs no clip pass), depth t along the ray
    (0 where coverage is 0), coverage."""
    out_rgb[i, j] = unit_rgb(wp.vec3(r[0], r[1], r[2]))
    out_depth[i, j] = wp.where(r[3] > 0.0, t, 0.0)
    out_cov[i, j] = r[3]


def make_blend(window, in_view, nearest_pair, occlusion: bool, reliability: bool = False):
    """The blend of a rig kind (``window``, ``in_view`` and its lookup's ``nearest_pair``: see
    ``family.Family``); ``occlusion``: the depth-mode variant (occluded cameras do not see);
    ``reliability``: the focus-plane variant, whose aperture colour goes through
    ``reliability.reliable`` (towards the nearest cameras' sample where the cameras disagree)."""
    mode = 2 if occlusion else 1

    @wp.func
    def blend(rig: Any, colour: Tiles, dep: wp.array3d(dtype=float), x: wp.vec3, p: wp.vec3,
              alpha: float, s: float, tol: float, cubic: float) -> wp.vec4:
        """(r, g, b, coverage) at focus point p of a ray crossing the rig at x, in the one
        fallback order: the cameras inside the aperture that see p, weighted by
        (alpha - |x - c|)^s (Cordingley 2017, section 7.4; coverage 1); else the nearest camera on the rig
        that sees p (coverage FALLBACK_COVERAGE); else nothing (coverage 0). 'Sees':
        p in its image and, in the occlusion variant, not behind its own depth. In the
        occlusion variant, where no camera sees p (a point off the surface: depth edges,
        thin objects), the aperture's cameras that have p in their image, blended, else
        the nearest such camera, stand in (coverage FALLBACK_COVERAGE). In the occlusion
        (depth-mode) variant each camera that sees p gives ``blend_sample`` (occluder
        texels down-weighted, Catmull-Rom by weight cubic where its footprint is clean); elsewhere
        bilinear (``sample``)."""
        if not in_view(rig, p):  # no camera has p in its image: nothing sees it
            return wp.vec4(0.0, 0.0, 0.0, 0.0)
        cams = rig.cams
        h = colour.h
        w = colour.w
        win = window(rig, x, alpha)
        # the nearest camera inside the aperture: weights are normalised by it, so that
        # huge exponents never underflow to 0/0
        alpha2 = alpha * alpha * (1.0 + APERTURE2_SLACK)
        dmin = float(alpha)
        # the aperture's cameras in window order, with their distances (up to LISTED)
        listed = _vec_listed_i()
        listed_d = _vec_listed_f()
        n_in = int(0)
        for r in range(win[3]):
            run = run_of(cams, win, r)
            for e in range(run[0], run[1]):
                c = cams.cell_items[e]
                if distance2(cams, c, x) < alpha2:
                    dd = distance(cams, c, x)
                    if dd < alpha:
                        dmin = wp.min(dmin, dd)
                        if n_in < LISTED:
                            listed[n_in] = c
                            listed_d[n_in] = dd
                        n_in += 1
        # (weighted colour, weight) of the cameras that see p (``see``), and of those that have it
        # in their image but behind their own depth (``occ_s``: used only when nobody sees p)
        see = wp.vec4(0.0)
        occ_s = wp.vec4(0.0)
        spr = Spread()  # (reliability) the rule's sums over the cameras that see p
        inv_den = 1.0 / wp.max(alpha - dmin, 1.0e-30)
        occ = wp.static(1 if occlusion else 0)
        # the tests as continues and the sums selected: no branch of a nested test carries a copy
        # of them
        if n_in <= LISTED:
            for q in range(n_in):
                wt = aperture_weight(listed_d[q], dmin, alpha, s)
                if not (wt > 0.0):
                    continue
                sm = sample(cams, colour, dep, listed[q], p, w, h, tol, occ, cubic)
                see = wp.where(sm[3] > 0.0, see + sm * wt, see)
                occ_s = wp.where(sm[3] == 0.0, occ_s + wp.vec4(sm[0] * wt, sm[1] * wt, sm[2] * wt, wt), occ_s)
                if wp.static(reliability):
                    if sm[3] > 0.0:
                        spr = spread_add(spr, wp.vec3(sm[0], sm[1], sm[2]), wt, (alpha - listed_d[q]) * inv_den, listed_d[q])
        else:
            for r in range(win[3]):
                run = run_of(cams, win, r)
                for e in range(run[0], run[1]):
                    c = cams.cell_items[e]
                    dd = float(alpha)
                    if distance2(cams, c, x) < alpha2:
                        dd = distance(cams, c, x)
                    if not (dd < alpha):
                        continue
                    wt = aperture_weight(dd, dmin, alpha, s)
                    if not (wt > 0.0):
                        continue
                    sm = sample(cams, colour, dep, c, p, w, h, tol, occ, cubic)
                    see = wp.where(sm[3] > 0.0, see + sm * wt, see)
                    occ_s = wp.where(sm[3] == 0.0, occ_s + wp.vec4(sm[0] * wt, sm[1] * wt, sm[2] * wt, wt), occ_s)
                    if wp.static(reliability):
                        if sm[3] > 0.0:
                            spr = spread_add(spr, wp.vec3(sm[0], sm[1], sm[2]), wt, (alpha - dd) * inv_den, dd)
        wsum = see[3]
        if wsum > 0.0:
            rgb = wp.vec3(see[0], see[1], see[2]) / wsum
            if wp.static(reliability):
                rgb = spread_out(rgb, wsum, spr)
            return wp.vec4(rgb[0], rgb[1], rgb[2], 1.0)
        acc_o = wp.vec3(occ_s[0], occ_s[1], occ_s[2])
        wsum_o = occ_s[3]
        # the nearest camera that sees p, and (occlusion) the nearest that has p in view
        pair = nearest_pair(rig, x, p, alpha, wp.static(mode), w, h, dep, tol, -1.0, -1)
        c = pair[0]
        if wp.static(occlusion):
            # nobody sees p (its depth is off: edges, thin objects): the cameras that have it
            # in view, the aperture's first
            if c < 0:
                if wsum_o > 0.0:
                    rgb = acc_o / wsum_o
                    return wp.vec4(rgb[0], rgb[1], rgb[2], FALLBACK_COV)
                c = pair[1]
        if c >= 0:
            uvz = project(p, cams.pos[c], cams.rot[c], cams.k[c])
            col = fetch_bilinear(colour, c, uvz[0], uvz[1])
            return wp.vec4(col[0], col[1], col[2], FALLBACK_COV)
        return wp.vec4(0.0, 0.0, 0.0, 0.0)

    return blend
