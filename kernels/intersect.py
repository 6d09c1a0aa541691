"""Intersection, the stage after ray setup (ray setup -> intersection -> camera lookup -> depth
search -> sampling/weights -> blend -> fill): a ray against the rig's plane or sphere and the
focus surface, and the Liang-Barsky clip of a segment against a half-plane (a camera's image,
a parallel rig's joint view).
"""

import warp as wp

from .common import FAR_DEPTH, GRAZING_EPS


@wp.func
def ray_plane(o: wp.vec3, d: wp.vec3, p0: wp.vec3, n: wp.vec3) -> float:
    """Ray parameter t of p = o + t d on the plane through p0 with normal n:
    t = ((p0 - o).n) / (d.n). Returns a huge value (no hit) for grazing rays."""
    denom = wp.dot(d, n)
    if wp.abs(denom) < GRAZING_EPS:
        return FAR_DEPTH
    return wp.dot(p0 - o, n) / denom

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

