"""Sampling (ray setup -> intersection -> camera lookup -> depth search -> sampling/weights ->
blend -> fill): what a capture camera's tile gives at a point of its image. Colour tiles
(``Tiles``: float32, or an 8-bit atlas read in place), nearest-texel depth, bilinear and
Catmull-Rom colour, and the depth-consistent fetch of depth mode: the 2x2 footprint's texels
that show an occluder in front of the point weigh less, and a footprint free of occluder
edges is sampled with Catmull-Rom (``blend_sample``).

Pixel coordinates (u, v): texel centres at +0.5; fetches clamp at the tile's borders.
"""

import warp as wp


INV_255 = wp.constant(1.0 / 255.0)


@wp.struct
class Tiles:
    """The cameras' colour as the kernels read it (``lfplay.playback.state`` fills it):
    float32 tiles (count, h, w) in ``f``; or, with ``is8`` = 1, an 8-bit atlas as a video
    frame decodes to it, read in place (no float32 conversion per frame), tile c at rows
    (c / cols) * h and columns (c % cols) * w of ``b``. The unused array is 1x1."""

    f: wp.array3d(dtype=wp.vec3)
    b: wp.array2d(dtype=wp.vec3ub)
    cols: int
    h: int
    w: int
    is8: int


@wp.func
def texel(img: Tiles, c: int, y: int, x: int) -> wp.vec3:
    """Colour of texel (row y, column x) of camera c's tile, in [0, 1] for 8-bit tiles."""
    if img.is8 != 0:
        r = c / img.cols
        q = img.b[r * img.h + y, (c - r * img.cols) * img.w + x]
        return wp.vec3(float(q[0]), float(q[1]), float(q[2])) * INV_255
    return img.f[c, y, x]


@wp.func
def bilinear_footprint(u: float, v: float, h: int, w: int) -> tuple[wp.vec4i, wp.vec2]:
    """The 2x2 footprint of a bilinear fetch at pixel coordinates (u, v) of an h x w tile:
    ((x0, x1, y0, y1) clamped at the borders, (fx, fy) the weights of x1 and y1)."""
    x = u - 0.5
    y = v - 0.5
    x0f = wp.floor(x)
    y0f = wp.floor(y)
    fx = x - x0f
    fy = y - y0f
    x0 = wp.clamp(int(x0f), 0, w - 1)
    y0 = wp.clamp(int(y0f), 0, h - 1)
    x1 = wp.clamp(int(x0f) + 1, 0, w - 1)
    y1 = wp.clamp(int(y0f) + 1, 0, h - 1)
    return wp.vec4i(x0, x1, y0, y1), wp.vec2(fx, fy)


@wp.func
def fetch_bilinear(img: Tiles, c: int, u: float, v: float) -> wp.vec3:
    """Bilinear colour at pixel coordinates (u, v) of tile c, clamped at the borders."""
    q, f = bilinear_footprint(u, v, img.h, img.w)
    a = texel(img, c, q[2], q[0]) * (1.0 - f[0]) + texel(img, c, q[2], q[1]) * f[0]
    b = texel(img, c, q[3], q[0]) * (1.0 - f[0]) + texel(img, c, q[3], q[1]) * f[0]
    return a * (1.0 - f[1]) + b * f[1]


@wp.func
def fetch_depth(dep: wp.array3d(dtype=float), c: int, u: float, v: float) -> float:
    """Nearest-texel depth at pixel coordinates (u, v) of tile c (no blending across edges)."""
    h = dep.shape[1]
    w = dep.shape[2]
    x = wp.clamp(int(wp.floor(u)), 0, w - 1)
    y = wp.clamp(int(wp.floor(v)), 0, h - 1)
    return dep[c, y, x]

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
        # the texel type tested once for the footprint (``texel``'s values, its test hoisted)
        a0 = wp.vec3()
        a1 = wp.vec3()
        b0 = wp.vec3()
        b1 = wp.vec3()
        if img.is8 != 0:
            r = c / img.cols
            ty = r * img.h + y0
            tx = (c - r * img.cols) * img.w + x0
            qa0 = img.b[ty, tx]
            qa1 = img.b[ty, tx + 1]
            qb0 = img.b[ty + 1, tx]
            qb1 = img.b[ty + 1, tx + 1]
            a0 = wp.vec3(float(qa0[0]), float(qa0[1]), float(qa0[2])) * INV_255
            a1 = wp.vec3(float(qa1[0]), float(qa1[1]), float(qa1[2])) * INV_255
            b0 = wp.vec3(float(qb0[0]), float(qb0[1]), float(qb0[2])) * INV_255
            b1 = wp.vec3(float(qb1[0]), float(qb1[1]), float(qb1[2])) * INV_255
        else:
            a0 = img.f[c, y0, x0]
            a1 = img.f[c, y0, x0 + 1]
            b0 = img.f[c, y0 + 1, x0]
            b1 = img.f[c, y0 + 1, x0 + 1]
        a = a0 + (a1 - a0) * fx
        b = b0 + (b1 - b0) * fx
        return a + (b - a) * fy
    return fetch_bilinear(img, c, u, v)


# Per-texel depth consistency in the depth-mode blend (RVS/TMIV-style: a camera's texels
# that show something in front of the point, an occluder's edge in its footprint, weigh less):
# a texel nearer than the point by more than OCCLUDER_SLACK times the search tolerance (of
# the point's z-depth) weighs 1 / (1 + e^2) in the excess e (in that unit), never below
# OCCLUDER_FLOOR. Farther texels keep their weight: the found depth of thin or fringe pixels
# is often a little in front of the truth, and there the farther texels are right.
OCCLUDER_SLACK = 3.0
OCCLUDER_FLOOR = 1.0e-3
_OCCLUDER_SLACK = wp.constant(OCCLUDER_SLACK)
_OCCLUDER_FLOOR = wp.constant(OCCLUDER_FLOOR)
# a 2x2 footprint whose consistency weights sum to at least this is free of occluder edges:
# the blend samples it with Catmull-Rom (sharper than bilinear, the texture detail kept)
CUBIC_MIN = 0.999
_CUBIC_MIN = wp.constant(CUBIC_MIN)


@wp.func
def consistency(dt: float, z: float, tol: float) -> float:
    """Weight of a texel of depth dt for a point at z-depth z (see OCCLUDER_SLACK): 1 unless
    the texel is nearer than z by more than OCCLUDER_SLACK * tol * z."""
    band = _OCCLUDER_SLACK * tol * z + 1.0e-6
    ex = z - dt - band
    if ex <= 0.0:  # the common case: no occluder in front (weight 1, no divisions)
        return 1.0
    e = ex / band
    return wp.max(1.0 / (1.0 + e * e), _OCCLUDER_FLOOR)


@wp.func
def consistent_weights(dep: wp.array3d(dtype=float), c: int, u: float, v: float, z: float, tol: float, h: int,
                       w: int) -> wp.vec4:
    """The 2x2 footprint at (u, v) of tile c (clamped at the borders as ``fetch_bilinear``):
    each texel's bilinear weight times its ``consistency`` with z-depth z, in the order
    (y0, x0), (y0, x1), (y1, x0), (y1, x1)."""
    x0f = wp.floor(u - 0.5)
    y0f = wp.floor(v - 0.5)
    fx = u - 0.5 - x0f
    fy = v - 0.5 - y0f
    out = wp.vec4(0.0)
    for b in range(2):
        yy = wp.clamp(int(y0f) + b, 0, h - 1)
        wy = wp.where(b == 0, 1.0 - fy, fy)
        for a in range(2):
            xx = wp.clamp(int(x0f) + a, 0, w - 1)
            out[2 * b + a] = wy * wp.where(a == 0, 1.0 - fx, fx) * consistency(dep[c, yy, xx], z, tol)
    return out


@wp.func
def fetch_consistent(img: Tiles, dep: wp.array3d(dtype=float), c: int, u: float, v: float,
                     z: float, tol: float) -> wp.vec4:
    """Depth-aware bilinear fetch: (sum of w_i colour_i, sum of w_i) over the 2x2 footprint at
    (u, v) of tile c, w_i the bilinear weight times the texel's ``consistency`` with z-depth z
    (``consistent_weights``)."""
    wt = consistent_weights(dep, c, u, v, z, tol, img.h, img.w)
    x0 = int(wp.floor(u - 0.5))
    y0 = int(wp.floor(v - 0.5))
    col = wp.vec3(0.0)
    wsum = float(0.0)
    for b in range(2):
        yy = wp.clamp(y0 + b, 0, img.h - 1)
        for a in range(2):
            xx = wp.clamp(x0 + a, 0, img.w - 1)
            col += texel(img, c, yy, xx) * wt[2 * b + a]
            wsum += wt[2 * b + a]
    return wp.vec4(col[0], col[1], col[2], wsum)


@wp.func
def consistent_weight(dep: wp.array3d(dtype=float), c: int, u: float, v: float, z: float, tol: float, h: int,
                      w: int) -> float:
    """``fetch_consistent``'s sum of weights alone (the same sum, to the bit): no colour read."""
    wt = consistent_weights(dep, c, u, v, z, tol, h, w)
    return ((wt[0] + wt[1]) + wt[2]) + wt[3]


@wp.func
def cr_weights(f: float) -> wp.vec4:
    """Catmull-Rom weights of the taps at -1, 0, 1, 2 for a fraction f in [0, 1)."""
    f2 = f * f
    f3 = f2 * f
    return wp.vec4(0.5 * (-f3 + 2.0 * f2 - f), 0.5 * (3.0 * f3 - 5.0 * f2 + 2.0), 0.5 * (-3.0 * f3 + 4.0 * f2 + f),
                   0.5 * (f3 - f2))


@wp.func
def fetch_bicubic(img: Tiles, c: int, u: float, v: float) -> wp.vec3:
    """Catmull-Rom colour at pixel coordinates (u, v) of tile c, clamped at the borders."""
    x0f = wp.floor(u - 0.5)
    y0f = wp.floor(v - 0.5)
    wx = cr_weights(u - 0.5 - x0f)
    wy = cr_weights(v - 0.5 - y0f)
    col = wp.vec3(0.0)
    for b in range(4):
        yy = wp.clamp(int(y0f) - 1 + b, 0, img.h - 1)
        row = wp.vec3(0.0)
        for a in range(4):
            row += texel(img, c, yy, wp.clamp(int(x0f) - 1 + a, 0, img.w - 1)) * wx[a]
        col += row * wy[b]
    return col


# ------------------------------------------------------------------- de-ringing
# De-ringing of the Catmull-Rom fetch (sampling -> blend) for small lights far brighter than
# the capture's range.
#
# Catmull-Rom's negative lobes (about -7 % of a step, one texel either side of it) turn a small
# light of huge contrast, a bulb or a lit window of a few texels against the night, into a dark
# ring round it (a bright one round a dark detail), and the blend repeats the ring at every light.
# And such a light is clipped: its radiance, far above 1.0, saturates every texel it covers by a
# fraction of it, so its edge in any image is a jump from the clipped plateau to the dark within
# a pixel, while an interpolated sample spreads that jump over the footprint (a halo outside
# the light, a dim rim inside it).
#
# ``fetch_bicubic_dering`` is ``sampling.fetch_bicubic`` with two steps after it, per channel:
#
# - the result clamped to the range [lo, hi] of the 4x4 texels it weighs (a standard de-ringing
#   clamp): no ring darker than the darkest texel it read, no halo past the brightest. The 4x4
#   range rather than the 2x2 one: the nearest four would also flatten Catmull-Rom's legitimate
#   sharpening between a texture's peaks, which is what it is kept for;
# - where the footprint holds a clipped texel (a channel at CLIPPED or more) and a contrast of
#   more than CLIP_CONTRAST (a light's edge, not a bright texture), the sample's place t in
#   [lo, hi] is steepened to t^2 (3 - 2 t) (smoothstep: 0, 1/2 and 1 kept, the ramp between
#   them twice as steep at its middle), so the clipped plateau's edge stays a jump.
#
# Where no texel is clipped and Catmull-Rom stays inside the range (most of a texture: it leaves
# the range beside a step, and by a hair at a texture's peaks), the sample is ``fetch_bicubic``'s to the bit
# (the same sums in the same order). The NumPy twin is ``lfplay.reference.common.bicubic_dering``.

# a texel channel at this value or more (of 1.0, the stored colour's top) is taken as clipped
CLIPPED = 0.99
# the range (of 1.0) past which a footprint with a clipped texel is a light's edge
CLIP_CONTRAST = 0.5
_CLIPPED = wp.constant(CLIPPED)
_CLIP_CONTRAST = wp.constant(CLIP_CONTRAST)


@wp.func
def steepen(x: float, lo: float, hi: float) -> float:
    """x in [lo, hi] (hi > lo) moved to lo + (hi - lo) s(t), t = (x - lo) / (hi - lo), s the
    smoothstep t^2 (3 - 2 t)."""
    d = hi - lo
    t = (x - lo) / d
    return lo + d * (t * t * (3.0 - 2.0 * t))


@wp.func
def lower(a: wp.vec3, b: wp.vec3) -> wp.vec3:
    """Per channel the lower of a and b, a where b is NaN: ``wp.min(a, b)`` for an a that holds
    no NaN, to the bit, in one compare a channel (``wp.min`` tests both operands for NaN, and
    the de-ringing range's 16 taps made it the Catmull-Rom fetch's largest cost)."""
    return wp.vec3(wp.where(b[0] < a[0], b[0], a[0]), wp.where(b[1] < a[1], b[1], a[1]),
                   wp.where(b[2] < a[2], b[2], a[2]))


@wp.func
def upper(a: wp.vec3, b: wp.vec3) -> wp.vec3:
    """Per channel the higher of a and b, a where b is NaN (``lower``'s twin for ``wp.max``)."""
    return wp.vec3(wp.where(b[0] > a[0], b[0], a[0]), wp.where(b[1] > a[1], b[1], a[1]),
                   wp.where(b[2] > a[2], b[2], a[2]))


@wp.func
def fetch_bicubic_dering(img: Tiles, c: int, u: float, v: float) -> wp.vec3:
    """Catmull-Rom colour at pixel coordinates (u, v) of tile c, clamped at the borders (as
    ``fetch_bicubic``), then clamped per channel to the min and max of the 4x4 texels weighed,
    and steepened where they hold a clipped light's edge (module docstring)."""
    x0f = wp.floor(u - 0.5)
    y0f = wp.floor(v - 0.5)
    wx = cr_weights(u - 0.5 - x0f)
    wy = cr_weights(v - 0.5 - y0f)
    col = wp.vec3(0.0)
    lo = wp.vec3(3.0e38)
    hi = wp.vec3(-3.0e38)
    for b in range(4):
        yy = wp.clamp(int(y0f) - 1 + b, 0, img.h - 1)
        row = wp.vec3(0.0)
        for a in range(4):
            t = texel(img, c, yy, wp.clamp(int(x0f) - 1 + a, 0, img.w - 1))
            row += t * wx[a]
            lo = lower(lo, t)
            hi = upper(hi, t)
        col += row * wy[b]
    col = wp.min(wp.max(col, lo), hi)
    d = hi - lo
    if wp.max(wp.max(hi[0], hi[1]), hi[2]) >= _CLIPPED and wp.max(wp.max(d[0], d[1]), d[2]) > _CLIP_CONTRAST:
        out = col
        for k in range(3):
            if d[k] > 0.0:
                out[k] = steepen(col[k], lo[k], hi[k])
        col = out
    return col


@wp.func
def blend_sample(img: Tiles, dep: wp.array3d(dtype=float), c: int, uvz: wp.vec3,
                 tol: float, cubic: float) -> wp.vec4:
    """What a camera that sees the point at uvz gives the depth-mode blend: (weighted colour,
    weight), the weight in [OCCLUDER_FLOOR, 1] multiplying its aperture weight. Its 2x2
    footprint weighted by each texel's ``consistency``; where no texel there is an occluder
    (weights summing to CUBIC_MIN or more) and cubic > 0, bilinear + cubic x (Catmull-Rom -
    bilinear) with weight 1 (cubic: ``Search.cubic``, 1 = Catmull-Rom, 0 = bilinear); the
    Catmull-Rom sample de-ringed (``fetch_bicubic_dering``: no ring round small
    bright lights)."""
    if cubic >= 1.0:
        # Catmull-Rom in full: a clean footprint needs only its depth texels' weights (the
        # common case: the bilinear colour would go unread)
        if consistent_weight(dep, c, uvz[0], uvz[1], uvz[2], tol, img.h, img.w) >= _CUBIC_MIN:
            col = fetch_bicubic_dering(img, c, uvz[0], uvz[1])
            return wp.vec4(col[0], col[1], col[2], 1.0)
        return fetch_consistent(img, dep, c, uvz[0], uvz[1], uvz[2], tol)
    cw = fetch_consistent(img, dep, c, uvz[0], uvz[1], uvz[2], tol)
    if cw[3] >= _CUBIC_MIN and cubic > 0.0:
        col = fetch_bicubic_dering(img, c, uvz[0], uvz[1])
        if cubic < 1.0:
            lin = wp.vec3(cw[0], cw[1], cw[2]) / cw[3]
            col = lin + (col - lin) * cubic
        return wp.vec4(col[0], col[1], col[2], 1.0)
    return cw


@wp.func
def visible(dep: wp.array3d(dtype=float), c: int, uvz: wp.vec3, tol: float) -> bool:
    """True unless camera c's own depth shows an occluder in front of the point at uvz."""
    return fetch_depth(dep, c, uvz[0], uvz[1]) >= uvz[2] * (1.0 - tol)
