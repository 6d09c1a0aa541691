"""Geometry queries from the light field's own depth (Cordingley 2017, section 9.1.2): rays and spheres.

No mesh is kept; the capture cameras' depth maps are the geometry. A ray's surface is
found with the depth test of depth-based playback (:func:`common.depth_sign`: the ray
point lies behind camera c's depth surface), by camera: march, bisection and the edge test
of :func:`common.search_camera`, with the march uniform in distance along the ray (a query
ray starts anywhere in the scene, not at a viewer near the rig, so the disparity march of
playback would put all its steps next to the origin). A camera takes part unless it sees
the ray's origin behind its own depth surface (an origin outside its image is fine: the
ray may enter it later); a crossing that is a jump in that camera's depth (the ray passing
behind an occluder, or entering the image, rather than meeting a surface) does not count. The nearest crossing over the cameras wins.

A sphere's contact is the nearest depth sample to its centre among the texels its
silhouette covers in each camera that sees it; the surface's normal there comes from the
depth map's neighbours, and where the centre lies over that sample's tangent plane the
distance is the plane's (exact for flat ground, safe at convex edges, where the nearest
sample's own distance is used instead).

Cameras arrive as in :class:`lfplay.playback.state.KernelState`: positions relative to the state's
origin, ``rot`` = camera_from_world, ``k`` = (fx, fy, cx, cy), depth tiles (C, H, W) with
1e30 for "nothing there".
"""

import warp as wp

from .common import FAR_DEPTH
from .rays import project
from .search import bisect_crossing, depth_jump, depth_sign

wp.set_module_options({"enable_backward": False})


@wp.func
def unproject(c: int, x: int, y: int, z: float, pos: wp.array(dtype=wp.vec3), rot: wp.array(dtype=wp.mat33),
              ks: wp.array(dtype=wp.vec4)) -> wp.vec3:
    """World point of texel (x, y) of camera c at z-depth z."""
    k = ks[c]
    q = wp.vec3((float(x) + 0.5 - k[2]) / k[0] * z, -(float(y) + 0.5 - k[3]) / k[1] * z, -z)
    return pos[c] + wp.transpose(rot[c]) * q


@wp.func
def depth_tangent(c: int, x: int, y: int, ax: int, ay: int, z0: float, p0: wp.vec3, pos: wp.array(dtype=wp.vec3),
                  rot: wp.array(dtype=wp.mat33), ks: wp.array(dtype=wp.vec4), dep: wp.array3d(dtype=float)) -> wp.vec3:
    """The step along axis (ax, ay) of camera c's depth surface at texel (x, y) (its point p0,
    z-depth z0): from p0 to the world point of the neighbour (x -+ ax, y -+ ay) whose depth is
    nearest z0 (the side that continues the surface; the first on a tie), signed towards +axis;
    zero where neither neighbour has a depth."""
    h = dep.shape[1]
    w = dep.shape[2]
    t = wp.vec3(0.0, 0.0, 0.0)
    best = float(1.0e30)
    for sd in range(2):
        xn = x + (2 * sd - 1) * ax
        yn = y + (2 * sd - 1) * ay
        if xn >= 0 and xn < w and yn >= 0 and yn < h:
            zn = dep[c, yn, xn]
            if zn < FAR_DEPTH and wp.abs(zn - z0) < best:
                best = wp.abs(zn - z0)
                t = (unproject(c, xn, yn, zn, pos, rot, ks) - p0) * float(2 * sd - 1)
    return t


@wp.func
def depth_normal(c: int, x: int, y: int, pos: wp.array(dtype=wp.vec3), rot: wp.array(dtype=wp.mat33),
                 ks: wp.array(dtype=wp.vec4), dep: wp.array3d(dtype=float)) -> wp.vec4:
    """(unit surface normal, sample spacing) at texel (x, y) of camera c from its depth
    neighbours (one-sided on the side that continues the surface), the normal facing the
    camera, the spacing the longer of the two tangent steps; zeros where it cannot tell."""
    z0 = dep[c, y, x]
    if z0 >= FAR_DEPTH:
        return wp.vec4(0.0, 0.0, 0.0, 0.0)
    p0 = unproject(c, x, y, z0, pos, rot, ks)
    tx = depth_tangent(c, x, y, 1, 0, z0, p0, pos, rot, ks, dep)
    ty = depth_tangent(c, x, y, 0, 1, z0, p0, pos, rot, ks, dep)
    n = wp.cross(tx, ty)
    ln = wp.length(n)
    if ln < 1.0e-20:
        return wp.vec4(0.0, 0.0, 0.0, 0.0)
    n = n / ln
    if wp.dot(n, pos[c] - p0) < 0.0:
        n = -n
    return wp.vec4(n[0], n[1], n[2], wp.max(wp.length(tx), wp.length(ty)))


@wp.func
def ray_camera(o: wp.vec3, d: wp.vec3, t_hi: float, t_stop: float, c: int, steps: int, bisect: int, tol: float,
               pos: wp.array(dtype=wp.vec3), rot: wp.array(dtype=wp.mat33), ks: wp.array(dtype=wp.vec4),
               dep: wp.array3d(dtype=float)) -> wp.vec3:
    """(t, found, edge) of the ray against camera c's depth; found = -1 where c does not see the origin."""
    q0 = rot[c] * (o - pos[c])
    q1 = rot[c] * d
    kc = ks[c]
    s0 = depth_sign(q0, q1, 0.0, kc, c, dep)
    if s0[0] <= 0.0:  # the origin is behind c's depth surface: c cannot see this ray start
        return wp.vec3(0.0, -1.0, 0.0)
    lo = float(0.0)
    hi = t_hi
    found = float(0.0)
    prev = float(0.0)
    for m in range(1, steps + 1):
        if prev >= t_stop:
            break
        t = t_hi * float(m) / float(steps)
        sg = depth_sign(q0, q1, t, kc, c, dep)
        if sg[0] <= 0.0:
            lo = prev
            hi = t
            found = 1.0
            break
        prev = t
    if found == 0.0:
        return wp.vec3(t_hi, 0.0, 0.0)
    bs = bisect_crossing(q0, q1, kc, c, dep, lo, hi, bisect)
    lo = bs[0]
    hi = bs[1]
    t = 0.5 * (lo + hi)
    edge = float(0.0)
    if depth_jump(q0, q1, kc, c, dep, lo, hi, tol):
        edge = 1.0
    return wp.vec3(t, found, edge)


@wp.kernel
def raycast(
    origins: wp.array(dtype=wp.vec3),
    dirs: wp.array(dtype=wp.vec3),
    max_dist: wp.array(dtype=float),
    pos: wp.array(dtype=wp.vec3),
    rot: wp.array(dtype=wp.mat33),
    ks: wp.array(dtype=wp.vec4),
    dep: wp.array3d(dtype=float),
    steps: int,
    bisect: int,
    tol: float,
    row0: int,
    # outputs: distance (FAR_DEPTH on a miss), normal (zero on a miss)
    out_t: wp.array(dtype=float),
    out_n: wp.array(dtype=wp.vec3),
):
    i = row0 + wp.tid()
    o = origins[i]
    d = wp.normalize(dirs[i])
    t_hi = max_dist[i]
    best = float(FAR_DEPTH)
    best_c = int(-1)
    for c in range(pos.shape[0]):
        r = ray_camera(o, d, t_hi, wp.min(best, t_hi), c, steps, bisect, tol, pos, rot, ks, dep)
        if r[1] > 0.0 and r[2] == 0.0 and r[0] < best:
            best = r[0]
            best_c = c
    n = wp.vec3(0.0, 0.0, 0.0)
    if best_c >= 0:
        uvz = project(o + d * best, pos[best_c], rot[best_c], ks[best_c])
        x = wp.clamp(int(wp.floor(uvz[0])), 0, dep.shape[2] - 1)
        y = wp.clamp(int(wp.floor(uvz[1])), 0, dep.shape[1] - 1)
        nv = depth_normal(best_c, x, y, pos, rot, ks, dep)
        n = wp.vec3(nv[0], nv[1], nv[2])
        if wp.dot(n, d) > 0.0:
            n = -n
        if wp.length(n) == 0.0:
            n = -d
    out_t[i] = best
    out_n[i] = n


@wp.kernel
def collide_sphere(
    centres: wp.array(dtype=wp.vec3),
    radii: wp.array(dtype=float),
    pos: wp.array(dtype=wp.vec3),
    rot: wp.array(dtype=wp.mat33),
    ks: wp.array(dtype=wp.vec4),
    dep: wp.array3d(dtype=float),
    max_side: int,
    row0: int,
    # outputs: surface distance from the centre (FAR_DEPTH: no surface within the sphere's
    # silhouette; negative: the centre is behind the surface), outward normal, contact point
    out_d: wp.array(dtype=float),
    out_n: wp.array(dtype=wp.vec3),
    out_p: wp.array(dtype=wp.vec3),
):
    i = row0 + wp.tid()
    ctr = centres[i]
    r = radii[i]
    h = dep.shape[1]
    w = dep.shape[2]
    best = float(FAR_DEPTH)
    best_c = int(-1)
    bx = int(0)
    by = int(0)
    bstride = int(1)
    for c in range(pos.shape[0]):
        k = ks[c]
        uvz = project(ctr, pos[c], rot[c], k)
        z = uvz[2]
        if z - r <= 1.0e-6:
            continue
        pr = r * wp.max(k[0], k[1]) / (z - r)  # silhouette radius in pixels (an upper bound)
        x0 = wp.max(int(wp.floor(uvz[0] - pr)), 0)
        x1 = wp.min(int(wp.floor(uvz[0] + pr)), w - 1)
        y0 = wp.max(int(wp.floor(uvz[1] - pr)), 0)
        y1 = wp.min(int(wp.floor(uvz[1] + pr)), h - 1)
        if x0 > x1 or y0 > y1:
            continue
        stride = wp.max(1, (wp.max(x1 - x0, y1 - y0) + max_side) / max_side)
        y = y0
        while y <= y1:
            x = x0
            while x <= x1:
                zt = dep[c, y, x]
                if zt < FAR_DEPTH:
                    p = unproject(c, x, y, zt, pos, rot, ks)
                    dd = wp.length(p - ctr)
                    if dd < best:
                        best = dd
                        best_c = c
                        bx = x
                        by = y
                        bstride = stride
                x += stride
            y += stride
    dist = float(FAR_DEPTH)
    n = wp.vec3(0.0, 0.0, 0.0)
    cp = ctr
    if best_c >= 0 and best < 4.0 * r:
        p = unproject(best_c, bx, by, dep[best_c, by, bx], pos, rot, ks)
        nv = depth_normal(best_c, bx, by, pos, rot, ks, dep)
        ns = wp.vec3(nv[0], nv[1], nv[2])
        dist = best
        n = (ctr - p) / wp.max(best, 1.0e-20)
        cp = p
        if wp.length(ns) > 0.0:
            sd = wp.dot(ctr - p, ns)
            lat = wp.length(ctr - p - ns * sd)
            foot = nv[3] * float(bstride)  # sample spacing on the surface
            if lat <= 1.5 * foot or (sd < 0.0 and lat < 0.5 * r):
                dist = sd
                n = ns
                cp = ctr - ns * sd
    out_d[i] = dist
    out_n[i] = n
    out_p[i] = cp
