"""What every kernel family shares: rays, intersections, projection, texel fetches, the
aperture weight, the depth search, and the blend skeleton (``Family``).

All geometry arrives relative to the rig origin (the host subtracts it in float64), so
float32 keeps its precision for rigs far from the world origin.

A rig kind (planar.py, sphere.py) supplies only its surface and its camera lookup, as five
``@wp.func``: ``surface`` (where a view ray crosses the rig, in the rig's surface
coordinates), ``bracket`` (the depth-search interval along the ray), ``focus_t`` (the
focus surface), ``foot`` (the surface point whose cameras face a scene point) and
``window`` (the lookup cells holding every camera within a radius of a surface point). ``Family`` builds the blend, the k-nearest depth search, the fallback
order and the kernels from them, once for every kind.

Coverage (the third output), one rule for every kind:

- 1: cameras inside the aperture saw the point (their weighted mean);
- ``FALLBACK_COVERAGE`` (0.5): no camera inside the aperture saw it; the nearest camera on
  the rig that sees it (in its image and, with depth, not occluded) gave the colour; with
  depth, where no camera sees it (the point's depth is off), the aperture's cameras that
  have it in view, else the nearest such camera;
- 0: no camera saw the point; the host's extension pass (``lfplay.kernels.fill``) fills the
  pixel from the nearest covered pixels (rgb, smoothed away from them), depth is 0.
"""

import os
from types import SimpleNamespace
from typing import Any

import warp as wp

# A depth at or beyond this is "nothing there" (sky, missing data); the host maps
# 0, negative, NaN and Inf depths to it when it loads an atlas.
FAR_DEPTH = wp.constant(1.0e30)
# |l.n| below this is a ray parallel to the plane: no intersection (seed 7.4 dot-product form).
GRAZING_EPS = wp.constant(1.0e-12)
# Coverage of a pixel whose colour comes from one fallback camera (module docstring).
FALLBACK_COVERAGE = 0.5
FALLBACK_COV = wp.constant(FALLBACK_COVERAGE)
# A camera whose aperture weight is below this fraction of the nearest aperture camera's
# (weight 1 after the normalisation) is left out of the blend: it changes the colour by at
# most this fraction and saves its texel fetches (issue 14; cost in dB: benchmarks/README.md).
MIN_WEIGHT_FRACTION = 0.05
MIN_WEIGHT = wp.constant(MIN_WEIGHT_FRACTION)


@wp.func
def sensor_ray(x: float, y: float, rot: wp.mat33, k: wp.vec4) -> wp.vec3:
    """Unit world direction through pixel coordinates (x right, y down; texel centres at
    +0.5) of a camera with world_from_camera rotation ``rot`` and k = (fx, fy, cx, cy)."""
    return wp.normalize(rot * wp.vec3((x - k[2]) / k[0], -(y - k[3]) / k[1], -1.0))


@wp.func
def pixel_ray(i: int, j: int, rot: wp.mat33, k: wp.vec4) -> wp.vec3:
    """Unit world direction through the centre of pixel (row i, column j); k = (fx, fy, cx, cy)."""
    return sensor_ray(float(j) + 0.5, float(i) + 0.5, rot, k)


@wp.func
def ray_plane(o: wp.vec3, d: wp.vec3, p0: wp.vec3, n: wp.vec3) -> float:
    """Ray parameter t of p = o + t d on the plane through p0 with normal n:
    t = ((p0 - o).n) / (d.n). Returns a huge value (no hit) for grazing rays."""
    denom = wp.dot(d, n)
    if wp.abs(denom) < GRAZING_EPS:
        return FAR_DEPTH
    return wp.dot(p0 - o, n) / denom


@wp.func
def project(p: wp.vec3, cam_pos: wp.vec3, cam_from_world: wp.mat33, k: wp.vec4) -> wp.vec3:
    """World point -> (u, v, z): pixel coordinates and z-depth (> 0 in front) in a camera."""
    q = cam_from_world * (p - cam_pos)
    z = -q[2]
    if z <= 1.0e-20:
        return wp.vec3(-1.0e9, -1.0e9, z)
    return wp.vec3(k[0] * q[0] / z + k[2], k[3] - k[1] * q[1] / z, z)


@wp.func
def in_image(uvz: wp.vec3, w: int, h: int) -> bool:
    """True when a projection lies inside the image (texel centres +- half a pixel)."""
    return uvz[2] > 0.0 and uvz[0] >= 0.0 and uvz[1] >= 0.0 and uvz[0] <= float(w) and uvz[1] <= float(h)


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
def fetch_bilinear(img: Tiles, c: int, u: float, v: float) -> wp.vec3:
    """Bilinear colour at pixel coordinates (u, v) of tile c, clamped at the borders."""
    h = img.h
    w = img.w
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
    a = texel(img, c, y0, x0) * (1.0 - fx) + texel(img, c, y0, x1) * fx
    b = texel(img, c, y1, x0) * (1.0 - fx) + texel(img, c, y1, x1) * fx
    return a * (1.0 - fy) + b * fy


@wp.func
def fetch_depth(dep: wp.array3d(dtype=float), c: int, u: float, v: float) -> float:
    """Nearest-texel depth at pixel coordinates (u, v) of tile c (no blending across edges)."""
    h = dep.shape[1]
    w = dep.shape[2]
    x = wp.clamp(int(wp.floor(u)), 0, w - 1)
    y = wp.clamp(int(wp.floor(v)), 0, h - 1)
    return dep[c, y, x]


@wp.func
def aperture_weight(dist: float, dmin: float, alpha: float, s: float) -> float:
    """Seed 7.4 aperture weight (alpha - |x - c|)^s, normalised by the nearest camera's
    (alpha - dmin) before the power so that huge exponents never underflow to 0/0; 0 below
    MIN_WEIGHT (a negligible camera)."""
    r = (alpha - dist) / wp.max(alpha - dmin, 1.0e-30)
    r = wp.clamp(r, 0.0, 1.0)
    if s == 0.0:
        return 1.0
    if r <= 0.0:
        return 0.0
    # the common exponents without exp/log
    wt = float(0.0)
    if s == 1.0:
        wt = r
    elif s == 2.0:
        wt = r * r
    elif s == 4.0:
        r2 = r * r
        wt = r2 * r2
    else:
        wt = wp.exp(s * wp.log(r))
    return wp.where(wt < MIN_WEIGHT, 0.0, wt)


@wp.func
def ray_sphere(o: wp.vec3, d: wp.vec3, c: wp.vec3, r: float) -> wp.vec3:
    """Ray parameters (t0, t1, hit) of p = o + t d (d unit) on the sphere |p - c| = r; t0 <= t1.

    Stable in float32 (the dot-product quadratic with b' = d.(o - c)): the discriminant is
    r^2 - |f - b' d|^2 with f = o - c, written as a product (no b'^2 - c cancellation for
    small spheres far away or tangent rays), q = -(b' + sign(b') sqrt(disc)), and the roots
    are q and c/q with c = |f|^2 - r^2 (no cancellation between b' and sqrt(disc); exactly 0
    for an origin on the sphere). hit = 0 (and t = huge) when the line misses the sphere.
    """
    f = o - c
    b = wp.dot(d, f)
    lperp = wp.length(f - d * b)
    disc = (r - lperp) * (r + lperp)
    if disc < 0.0:
        return wp.vec3(FAR_DEPTH, FAR_DEPTH, 0.0)
    fl = wp.length(f)
    cc = (fl - r) * (fl + r)
    q = -(b + wp.where(b >= 0.0, 1.0, -1.0) * wp.sqrt(disc))
    if q == 0.0:  # origin on the sphere and the ray tangent to it: a double root at 0
        return wp.vec3(0.0, 0.0, 1.0)
    ta = cc / q
    return wp.vec3(wp.min(ta, q), wp.max(ta, q), 1.0)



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


@wp.func
def blend_sample(img: Tiles, dep: wp.array3d(dtype=float), c: int, uvz: wp.vec3,
                 tol: float, cubic: float) -> wp.vec4:
    """What a camera that sees the point at uvz gives the depth-mode blend: (weighted colour,
    weight), the weight in [OCCLUDER_FLOOR, 1] multiplying its aperture weight. Its 2x2
    footprint weighted by each texel's ``consistency``; where no texel there is an occluder
    (weights summing to CUBIC_MIN or more) and cubic > 0, bilinear + cubic x (Catmull-Rom -
    bilinear) with weight 1 (cubic: ``Search.cubic``, 1 = Catmull-Rom, 0 = bilinear)."""
    if cubic >= 1.0:
        # Catmull-Rom in full: a clean footprint needs only its depth texels' weights (the
        # common case: the bilinear colour would go unread)
        if consistent_weight(dep, c, uvz[0], uvz[1], uvz[2], tol, img.h, img.w) >= _CUBIC_MIN:
            col = fetch_bicubic(img, c, uvz[0], uvz[1])
            return wp.vec4(col[0], col[1], col[2], 1.0)
        return fetch_consistent(img, dep, c, uvz[0], uvz[1], uvz[2], tol)
    cw = fetch_consistent(img, dep, c, uvz[0], uvz[1], uvz[2], tol)
    if cw[3] >= _CUBIC_MIN and cubic > 0.0:
        col = fetch_bicubic(img, c, uvz[0], uvz[1])
        if cubic < 1.0:
            lin = wp.vec3(cw[0], cw[1], cw[2]) / cw[3]
            col = lin + (col - lin) * cubic
        return wp.vec4(col[0], col[1], col[2], 1.0)
    return cw


@wp.func
def visible(dep: wp.array3d(dtype=float), c: int, uvz: wp.vec3, tol: float) -> bool:
    """True unless camera c's own depth shows an occluder in front of the point at uvz."""
    return fetch_depth(dep, c, uvz[0], uvz[1]) >= uvz[2] * (1.0 - tol)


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

@wp.struct
class Search:
    """Depth-search settings (seed 7.6.1 and its extension), shared by every kernel family."""

    near: float  # depth bracket of the scene
    far: float
    steps: int  # coarse march steps (0: the seed's pure bisection)
    bisect: int  # bisection steps
    cams: int  # how many nearest cameras the search consults (1 = seed)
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
    """Depth search along the view ray against camera c's depth (seed 7.6.1, extended).

    Returns (t, found, edge): the first crossing of the ray behind c's depth surface,
    refined by bisection; ``edge`` is 1 when the crossing is a jump in c's depth (an
    occlusion boundary seen from c, not a surface). With ``steps`` = 0 this is the seed's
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


# ------------------------------------------------------------------------ the blend skeleton
@wp.struct
class View:
    """The viewer for one band of rows: blocks of row_block consecutive rows, row_step apart,
    from row0 (``band_row``)."""

    origin: wp.vec3  # viewer position, relative to the rig origin
    rot: wp.mat33  # world_from_camera
    k: wp.vec4  # fx, fy, cx, cy
    row0: int  # first row of this band
    row_step: int  # rows from one block's start to the next's
    row_block: int  # rows in a block


@wp.func
def block_row(row0: int, row_step: int, row_block: int, bi: int) -> int:
    """The frame row of the bi-th row of a band of blocks of row_block rows, row_step apart,
    from row0 (``lfplay.parallel.run_rows``' bands)."""
    return row0 + (bi / row_block) * row_step + bi % row_block


@wp.func
def band_row(view: View, bi: int) -> int:
    """The frame row of the band's bi-th row (``block_row``)."""
    return block_row(view.row0, view.row_step, view.row_block, bi)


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


_Sums = wp.types.vector(length=8, dtype=wp.float32)


@wp.func
def gather(sums: _Sums, sm: wp.vec4, wt: float) -> _Sums:
    """Adds camera sample ``sm`` (``sample``) with aperture weight wt to the blend's sums:
    0-3 the cameras that see p (weighted colour, weight), 4-7 those that have p in their
    image but behind their own depth."""
    out = sums
    if sm[3] > 0.0:
        out[0] = out[0] + sm[0] * wt
        out[1] = out[1] + sm[1] * wt
        out[2] = out[2] + sm[2] * wt
        out[3] = out[3] + sm[3] * wt
    elif sm[3] == 0.0:
        out[4] = out[4] + sm[0] * wt
        out[5] = out[5] + sm[1] * wt
        out[6] = out[6] + sm[2] * wt
        out[7] = out[7] + wt
    return out


@wp.func
def insert_nearest(kc: wp.vec4i, kd: wp.vec4, c: int, dd: float, kmax: int) -> tuple[wp.vec4i, wp.vec4]:
    """The kmax (<= 4) nearest so far (cameras kc at distances kd, nearest first; ties: lower
    index) with camera c at distance dd added where it belongs."""
    pos = int(kmax)
    for q in range(kmax):
        if pos == kmax and (dd < kd[q] or (dd == kd[q] and c < kc[q])):
            pos = q
    oc = kc
    od = kd
    if pos < kmax:
        q = kmax - 1
        while q > pos:
            od[q] = od[q - 1]
            oc[q] = oc[q - 1]
            q -= 1
        od[pos] = dd
        oc[pos] = c
    return oc, od


# ``focus_depth``'s kc argument where the caller has not looked up the nearest cameras
LOOK_UP = wp.constant(wp.vec4i(-2, -2, -2, -2))

# A ray the k nearest cameras find no surface on, where it leaves their view or passes behind
# an occluder they see, is searched against other cameras: the EXTRA_SEARCH nearest to the foot
# of the bracket's middle, nearest first, those that have part of the ray's bracket in their
# image (``sees_segment``: the others could find nothing), until one finds a surface. On the
# Blender corpus' sphere-in views from outside the rig and at its edges the surface is often
# seen only by cameras far from the foot: 8 cameras (before) left 23 % of a view's pixels with
# no depth where 48 leave 4 % (toy_city behind_1 17.9 -> 25.0 dB; over the corpus' 100 views
# and HCI and Stanford's, with the end below, +0.26 dB mean, worst -0.09; benchmarks/README.md).
EXTRA_SEARCH = 48
# ... and ends once this many of them that have at least CLEAR_SHARE of the bracket's projection
# in their image saw the ray pass in front of everything they see (no crossing at all): a ray
# with nothing there costs a bounded number of marches. (Going on past them gains little more;
# counting every camera that finds nothing loses up to 3.4 dB on the corpus' sphere-in edge
# views, counting only those that see all of the bracket costs 1.3-1.9x on frames that look
# past the capture: benchmarks/README.md, "Sixth session".)
EXTRA_CLEAR = 8
CLEAR_SHARE = 0.5
# the extra search's buffer of cameras near the foot (rigs without an extra_window list); past
# it the search takes them from ``nearest_after``, in the same order (a window walk per camera:
# with 64, a 9x9 rig overflowed it and a view turned past the capture took 1.8 s instead of
# 0.5 s on two threads). LFPLAY_EXTRA_BUFFER sets it (the tests set 1, to hold that path to
# the buffer's)
EXTRA_BUFFER = max(1, int(os.environ.get("LFPLAY_EXTRA_BUFFER", "128")))
# rigs of at most this many cameras (and no more than the buffer holds) are buffered at once; larger
# ones ring by ring, so that a search that ends after a few cameras sorts only a few
EXTRA_AT_ONCE = min(32, EXTRA_BUFFER)
# pixels of slack around the image in ``sees_segment`` (float32 rounding of the projections)
SEGMENT_MARGIN = 1.0


@wp.func
def clip_edge(p: float, q: float, t01: wp.vec2) -> wp.vec2:
    """One Liang-Barsky step: the parameter range t01 of a segment inside p t <= q (empty:
    t01[0] > t01[1])."""
    out = t01
    if p == 0.0:
        if q < 0.0:
            out = wp.vec2(1.0, 0.0)
    else:
        r = q / p
        if p < 0.0:
            out = wp.vec2(wp.max(out[0], r), out[1])
        else:
            out = wp.vec2(out[0], wp.min(out[1], r))
    return out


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


@wp.func
def any_view(rig: Any, p: wp.vec3) -> bool:
    """The default ``in_view``: any point may be in some camera's image."""
    return True


@wp.func
def any_segment_view(rig: Any, o: wp.vec3, d: wp.vec3, t_lo: float, t_hi: float) -> bool:
    """The default ``segment_view``: any stretch of a ray may be in some camera's image."""
    return True


def Family(rig_type, window, surface, bracket, focus_t, foot, module: str, proxies: bool = True, in_view=any_view,
           foot_view=None, k_window=None, extra_window=None, segment_view=any_segment_view):
    """The kernels of one rig kind, from its surface and lookup functions (module docstring).

    Args:
        rig_type: the kind's ``@wp.struct`` (with a field ``cams: RigCameras``).
        window: ``(rig, x: vec3, r: float) -> vec4i``, cells holding every camera within r of x.
        surface: ``(rig, o, d) -> vec4``, (x, t) of the ray's rig crossing; t = FAR_DEPTH: none.
        bracket: ``(rig, o, d, t_x, sp: Search) -> vec2``, (t_lo, t_hi) of the depth search.
        focus_t: ``(rig, o, d, focus) -> float``, ray parameter of the focus surface.
        foot: ``(rig, p) -> vec3``, the surface point whose cameras face point p.
        module: the Warp module the kernels belong to (the kind's, so each compiles apart).
        proxies: also build the depth kernels that search depth proxies instead of the cameras.
        in_view: ``(rig, p) -> bool``, False only where no camera has p in its image (a cheap
            conservative test: the blend then gives coverage 0 without looking at any camera).
        segment_view: ``(rig, o, d, t_lo, t_hi) -> bool``, False only where no camera has any
            point of the ray between t_lo and t_hi in its image (conservative as ``in_view``:
            the depth search then ends at once with what it would find there, nothing).
        foot_view: ``(rig, o, p) -> vec3``, the surface point whose cameras face p for a viewer
            at o, for the depth search's extra cameras (None: ``foot``; a viewer outside an
            inward sphere: its far side, looking across).
        k_window: ``(rig, x: vec3) -> vec4i``, cells holding the cameras ``k_nearest`` takes
            from x's ``near`` window (a subset of it that holds x's four nearest there; None:
            that window itself).
        extra_window: ``(rig, x: vec3) -> vec4i``, one cell listing the depth search's extra
            cameras for x in the order they are tried (None: the cameras nearest to x, nearest
            first, found one at a time from windows of growing radius).

    Returns a namespace with ``render_focus``, ``render_depth[(occlusion, proxy)]`` (kernels)
    and the helpers ``nearest``, ``k_nearest``, ``blend[occlusion]``, ``focus_depth[proxy]``,
    ``depth_bracket``.
    """

    has_view = foot_view is not None
    if foot_view is None:  # (not compiled in: ``wp.static(has_view)``)
        @wp.func
        def foot_view(rig: Any, o: wp.vec3, p: wp.vec3) -> wp.vec3:
            return foot(rig, p)

    has_extra_window = extra_window is not None
    # the extra search's sorted buffer (a kind with its own extra_window list needs none)
    buf_len = 1 if has_extra_window else EXTRA_BUFFER
    vec_buf_i = wp.types.vector(length=buf_len, dtype=wp.int32)
    vec_buf_f = wp.types.vector(length=buf_len, dtype=wp.float32)
    if extra_window is None:  # (not compiled in: ``wp.static(has_extra_window)``)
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

    def make_blend(occlusion: bool):
        mode = 2 if occlusion else 1

        @wp.func
        def blend(rig: Any, colour: Tiles, dep: wp.array3d(dtype=float), x: wp.vec3, p: wp.vec3,
                  alpha: float, s: float, tol: float, cubic: float) -> wp.vec4:
            """(r, g, b, coverage) at focus point p of a ray crossing the rig at x, in the one
            fallback order: the cameras inside the aperture that see p, weighted by
            (alpha - |x - c|)^s (seed 7.4; coverage 1); else the nearest camera on the rig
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
            # (colour, weight) of the cameras that see p, and of those that have it in their image
            # but behind their own depth (used only when nobody sees p): ``gather``
            sums = _Sums()
            occ = wp.static(1 if occlusion else 0)
            if n_in <= LISTED:
                for q in range(n_in):
                    wt = aperture_weight(listed_d[q], dmin, alpha, s)
                    if wt > 0.0:
                        sums = gather(sums, sample(cams, colour, dep, listed[q], p, w, h, tol, occ, cubic), wt)
            else:
                for r in range(win[3]):
                    run = run_of(cams, win, r)
                    for e in range(run[0], run[1]):
                        c = cams.cell_items[e]
                        dd = float(alpha)
                        if distance2(cams, c, x) < alpha2:
                            dd = distance(cams, c, x)
                        if dd < alpha:
                            wt = aperture_weight(dd, dmin, alpha, s)
                            if wt > 0.0:
                                sums = gather(sums, sample(cams, colour, dep, c, p, w, h, tol, occ, cubic), wt)
            wsum = sums[3]
            if wsum > 0.0:
                rgb = wp.vec3(sums[0], sums[1], sums[2]) / wsum
                return wp.vec4(rgb[0], rgb[1], rgb[2], 1.0)
            acc_o = wp.vec3(sums[4], sums[5], sums[6])
            wsum_o = sums[7]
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

    blend = {occ: make_blend(occ) for occ in (False, True)}

    def make_focus_depth(proxy: bool):
        @wp.func
        def focus_depth(rig: Any, dep: wp.array3d(dtype=float), o: wp.vec3, d: wp.vec3, x: wp.vec3, t_lo: float,
                        t_hi: float, sp: Search, s_pos: wp.array(dtype=wp.vec3), s_rot: wp.array(dtype=wp.mat33),
                        s_k: wp.array(dtype=wp.vec4), s_dep: wp.array3d(dtype=float), kc_in: wp.vec4i) -> float:
            """Seed 7.6.1 depth-based focusing, extended: the ray's focus parameter t. ``kc_in``:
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

    focus_depth = {proxy: make_focus_depth(proxy) for proxy in (False, True)}
    blend_plain = blend[False]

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

    @wp.func
    def focus_pixel(rig: Any, colour: Tiles, dep: wp.array3d(dtype=float), o: wp.vec3, d: wp.vec3,
                    focus: float, alpha: float, s: float) -> tuple[wp.vec4, float]:
        """((r, g, b, coverage), t) of the focus-plane render along the unit ray o + t d (seed 7.4):
        cross the rig surface and the focus surface, blend at the focus point; nothing where
        the ray misses either."""
        sx = surface(rig, o, d)
        t_f = focus_t(rig, o, d, focus)
        if sx[3] >= FAR_DEPTH or t_f <= 0.0 or t_f >= FAR_DEPTH:
            return wp.vec4(0.0), 0.0
        return blend_plain(rig, colour, dep, wp.vec3(sx[0], sx[1], sx[2]), o + d * t_f, alpha, s, 0.0, 0.0), t_f

    @wp.kernel(enable_backward=False, module=module)
    def render_focus(
        view: View,
        rig: rig_type,
        colour: Tiles,
        dep: wp.array3d(dtype=float),
        focus: float,
        alpha: float,
        s: float,
        # outputs
        out_rgb: wp.array2d(dtype=wp.vec3),
        out_depth: wp.array2d(dtype=float),
        out_cov: wp.array2d(dtype=float),
    ):
        """Seed 7.4: cross the rig surface and the focus surface, blend at the focus point."""
        bi, j = wp.tid()
        i = band_row(view, bi)
        r, t_f = focus_pixel(rig, colour, dep, view.origin, pixel_ray(i, j, view.rot, view.k), focus, alpha, s)
        put(out_rgb, out_depth, out_cov, i, j, r, t_f)

    @wp.func
    def depth_bracket(rig: Any, o: wp.vec3, d: wp.vec3, sx: wp.vec4, sp: Search) -> wp.vec3:
        """(t_lo, t_hi, ok) of the depth search along a ray that crosses the rig at sx
        (``surface``'s result); ok = 0 where it misses the rig or the bracket is empty."""
        if sx[3] >= FAR_DEPTH:
            return wp.vec3(0.0, 0.0, 0.0)
        br = bracket(rig, o, d, sx[3], sp)
        if not (br[1] > br[0]) or br[1] <= 0.0:
            return wp.vec3(br[0], br[1], 0.0)
        return wp.vec3(br[0], br[1], 1.0)

    def make_render_depth(occlusion: bool, proxy: bool):
        blend_d = blend[occlusion]
        focus_d = focus_depth[proxy]

        @wp.kernel(enable_backward=False, module=module)
        def render_depth(
            view: View,
            rig: rig_type,
            colour: Tiles,
            dep: wp.array3d(dtype=float),
            s_pos: wp.array(dtype=wp.vec3),
            s_rot: wp.array(dtype=wp.mat33),
            s_k: wp.array(dtype=wp.vec4),
            s_dep: wp.array3d(dtype=float),
            sp: Search,
            alpha: float,
            s: float,
            # outputs
            out_rgb: wp.array2d(dtype=wp.vec3),
            out_depth: wp.array2d(dtype=float),
            out_cov: wp.array2d(dtype=float),
        ):
            """Depth-based focusing (seed 7.6.1): search the focus depth per pixel, then blend.
            The search cameras (s_*) are the rig's own cameras or its depth proxies."""
            bi, j = wp.tid()
            i = band_row(view, bi)
            d = pixel_ray(i, j, view.rot, view.k)
            o = view.origin
            sx = surface(rig, o, d)
            br = depth_bracket(rig, o, d, sx, sp)
            if br[2] == 0.0:
                put(out_rgb, out_depth, out_cov, i, j, wp.vec4(0.0), 0.0)
                return
            t_lo = br[0]
            t_hi = br[1]
            x = wp.vec3(sx[0], sx[1], sx[2])
            t = focus_d(rig, dep, o, d, x, t_lo, t_hi, sp, s_pos, s_rot, s_k, s_dep, LOOK_UP)
            r = blend_d(rig, colour, dep, x, o + d * t, alpha, s, sp.tol, sp.cubic)
            put(out_rgb, out_depth, out_cov, i, j, r, t)

        return render_depth

    render_depth = {(occ, proxy): make_render_depth(occ, proxy) for occ in (False, True)
                    for proxy in ((False, True) if proxies else (False,))}

    return SimpleNamespace(nearest=nearest, foot=foot, k_nearest=k_nearest, blend=blend, focus_depth=focus_depth, focus_pixel=focus_pixel,
                           nearest_masked=nearest_masked,
                           depth_bracket=depth_bracket, render_focus=render_focus, render_depth=render_depth)
