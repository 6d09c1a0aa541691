"""Shared ``@wp.func`` helpers: rays, intersections, projection, texel fetches, weights.

All geometry arrives relative to the rig origin (the host subtracts it in float64), so
float32 keeps its precision for rigs far from the world origin.
"""

import warp as wp

# A depth at or beyond this is "nothing there" (sky, missing data); the host maps
# 0, negative, NaN and Inf depths to it when it loads an atlas.
FAR_DEPTH = wp.constant(1.0e30)
# |l.n| below this is a ray parallel to the plane: no intersection (seed 7.4 dot-product form).
GRAZING_EPS = wp.constant(1.0e-12)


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


@wp.func
def fetch_bilinear(img: wp.array3d(dtype=wp.vec3), c: int, u: float, v: float) -> wp.vec3:
    """Bilinear colour at pixel coordinates (u, v) of tile c, clamped at the borders."""
    h = img.shape[1]
    w = img.shape[2]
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
    a = img[c, y0, x0] * (1.0 - fx) + img[c, y0, x1] * fx
    b = img[c, y1, x0] * (1.0 - fx) + img[c, y1, x1] * fx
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
    (alpha - dmin) before the power so that huge exponents never underflow to 0/0."""
    r = (alpha - dist) / wp.max(alpha - dmin, 1.0e-30)
    r = wp.clamp(r, 0.0, 1.0)
    if s == 0.0:
        return 1.0
    if r <= 0.0:
        return 0.0
    # the common exponents without exp/log
    if s == 1.0:
        return r
    if s == 2.0:
        return r * r
    if s == 4.0:
        r2 = r * r
        return r2 * r2
    return wp.exp(s * wp.log(r))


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



@wp.func
def visible(dep: wp.array3d(dtype=float), c: int, uvz: wp.vec3, tol: float) -> bool:
    """True unless camera c's own depth shows an occluder in front of the point at uvz."""
    return fetch_depth(dep, c, uvz[0], uvz[1]) >= uvz[2] * (1.0 - tol)


@wp.func
def weighted_mean(acc: wp.vec3, wsum: float, wall: float) -> wp.vec4:
    """(rgb, coverage) of accumulated weighted colour: rgb = acc / wsum, coverage = wsum / wall."""
    rgb = acc / wsum
    return wp.vec4(rgb[0], rgb[1], rgb[2], wp.clamp(wsum / wall, 0.0, 1.0))


@wp.func
def single_camera(colour: wp.array3d(dtype=wp.vec3), c: int, p: wp.vec3, pos: wp.vec3, rot: wp.mat33,
                  k: wp.vec4) -> wp.vec4:
    """(rgb, 1): camera c's bilinear colour at point p (a fallback; the caller checked p is in view)."""
    uvz = project(p, pos, rot, k)
    col = fetch_bilinear(colour, c, uvz[0], uvz[1])
    return wp.vec4(col[0], col[1], col[2], 1.0)


@wp.func
def put(out_rgb: wp.array2d(dtype=wp.vec3), out_depth: wp.array2d(dtype=float), out_cov: wp.array2d(dtype=float),
        i: int, j: int, r: wp.vec4, t: float):
    """Write one output pixel: rgb, depth t along the ray (0 where coverage is 0), coverage."""
    out_rgb[i, j] = wp.vec3(r[0], r[1], r[2])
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


@wp.func
def depth_sign(q0: wp.vec3, q1: wp.vec3, t: float, k: wp.vec4, c: int, dep: wp.array3d(dtype=float)) -> wp.vec2:
    """(camera depth - point z-depth, camera depth) for the ray point at t seen from camera c,
    whose camera-space position is q0 + t q1 (the search precomputes both per camera).

    A projection outside the camera's image counts as 'nothing there' (far)."""
    q = q0 + q1 * t
    z = -q[2]
    if z <= 1.0e-20:
        return wp.vec2(FAR_DEPTH, FAR_DEPTH)
    u = k[0] * q[0] / z + k[2]
    v = k[3] - k[1] * q[1] / z
    if u < 0.0 or v < 0.0 or u > float(dep.shape[2]) or v > float(dep.shape[1]):
        return wp.vec2(FAR_DEPTH, FAR_DEPTH)
    dc = fetch_depth(dep, c, u, v)
    return wp.vec2(dc - z, dc)


@wp.func
def march_t(t_lo: float, t_hi: float, m: int, steps: int) -> float:
    """Step m of ``steps`` between t_lo and t_hi, uniform in 1/t (uniform in disparity)."""
    f = float(m) / float(steps)
    return 1.0 / (1.0 / t_lo + f * (1.0 / t_hi - 1.0 / t_lo))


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
    ``t_stop``: a later crossing could not beat a surface the caller already has.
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
        prev = t_lo
        for m in range(1, sp.steps + 1):
            if prev >= t_stop:
                break
            t = march_t(t_lo, t_hi, m, sp.steps)
            sg = depth_sign(q0, q1, t, kc, c, dep)
            if sg[0] <= 0.0:
                lo = prev
                hi = t
                found = 1.0
                break
            prev = t
        if found == 0.0:
            return wp.vec3(t_hi, 0.0, 0.0)
    for it in range(sp.bisect):
        mid = 0.5 * (lo + hi)
        sg = depth_sign(q0, q1, mid, kc, c, dep)
        if sg[0] > 0.0:
            lo = mid
        else:
            hi = mid
            found = 1.0
    t = 0.5 * (lo + hi)
    edge = float(0.0)
    if sp.steps > 0:
        a = depth_sign(q0, q1, lo, kc, c, dep)
        b = depth_sign(q0, q1, hi, kc, c, dep)
        if a[1] - b[1] > sp.tol * wp.max(b[1], 1.0e-6) + 1.0e-6:
            edge = 1.0
    return wp.vec3(t, found, edge)
