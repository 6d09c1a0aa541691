"""Light probes recorded by the path tracer, and the tracer's own irradiance (Cordingley 2017, section 9.1.1).

A probe is a point in free space. :func:`probe_image_row` traces, for each probe and each
pixel (one image row per launch) of a small equirectangular image, ``spp`` jittered directions through
:func:`pathtrace.trace_path` (the first hit treated as a path's vertex 1: its direct light
and its indirect light, no mesh emission), and accumulates both the pixel's mean radiance
and that radiance projected on the nine real spherical harmonics of order 2 (weighted by
each sample's solid angle). :func:`probe_lights` adds what the path tracer samples
explicitly: the area light (next-event samples over the rectangle, with a shadow ray) into
the harmonics, and the sun's visibility (a delta light: one shadow ray).

:func:`irradiance_mc` is the path tracer's irradiance at a point with a normal, the ground
truth the probes are tested against: the sun and the area light by next-event estimation
(:func:`pathtrace.direct_light` on a white Lambertian surface, times pi) plus
cosine-weighted paths for everything else.

Equirectangular layout: row 0 is up (+y), columns go with the azimuth phi = atan2(x, -z)
from -pi to pi, so the image centre looks along -z. Harmonics order: Y00, Y1-1 (y), Y10 (z),
Y11 (x), Y2-2 (xy), Y2-1 (yz), Y20 (3z^2 - 1), Y21 (xz), Y22 (x^2 - y^2), world axes.
"""

import warp as wp

from .pathtrace import (
    PI,
    Geometry,
    Lights,
    Materials,
    Sampling,
    cosine_hemisphere,
    direct_light,
    has_light,
    has_sun,
    hash3_u32,
    hash_u32,
    light_frame,
    sample2,
    trace_path,
)

wp.set_module_options({"enable_backward": False})


@wp.func
def sh9(d: wp.vec3, i: int) -> float:
    """Real spherical harmonic i (0-8, order above) at unit direction d."""
    x = d[0]
    y = d[1]
    z = d[2]
    if i == 0:
        return 0.282095
    if i == 1:
        return 0.488603 * y
    if i == 2:
        return 0.488603 * z
    if i == 3:
        return 0.488603 * x
    if i == 4:
        return 1.092548 * x * y
    if i == 5:
        return 1.092548 * y * z
    if i == 6:
        return 0.315392 * (3.0 * z * z - 1.0)
    if i == 7:
        return 1.092548 * x * z
    return 0.546274 * (x * x - y * y)


@wp.func
def equirect_dir(theta: float, phi: float) -> wp.vec3:
    """Direction at polar angle theta from +y and azimuth phi (phi = 0 looks along -z)."""
    st = wp.sin(theta)
    return wp.vec3(st * wp.sin(phi), wp.cos(theta), -st * wp.cos(phi))


@wp.kernel
def probe_image_row(
    points: wp.array(dtype=wp.vec3),
    geo: Geometry,
    mat: Materials,
    lt: Lights,
    smp: Sampling,
    width: int,
    height: int,
    row: int,
    # outputs: (P, H, W) mean radiance, (P, H, W, 9) solid-angle-weighted harmonics sums,
    # (P, H, W) fraction of samples that hit a back face (a probe inside a closed object)
    img: wp.array3d(dtype=wp.vec3),
    sh: wp.array4d(dtype=wp.vec3),
    inside: wp.array3d(dtype=float),
):
    p, j = wp.tid()
    i = row
    o = points[p]
    lf = light_frame(lt)
    spp = smp.spp
    n_u = wp.uint32(spp)
    key = hash3_u32(wp.uint32(p), wp.uint32(i * width + j), hash_u32(wp.uint32(smp.seed) ^ wp.uint32(0x51ED27)))
    dth = PI / float(height)
    dph = 2.0 * PI / float(width)
    acc = wp.vec3(0.0, 0.0, 0.0)
    c0 = wp.vec3(0.0, 0.0, 0.0)
    c1 = wp.vec3(0.0, 0.0, 0.0)
    c2 = wp.vec3(0.0, 0.0, 0.0)
    c3 = wp.vec3(0.0, 0.0, 0.0)
    c4 = wp.vec3(0.0, 0.0, 0.0)
    c5 = wp.vec3(0.0, 0.0, 0.0)
    c6 = wp.vec3(0.0, 0.0, 0.0)
    c7 = wp.vec3(0.0, 0.0, 0.0)
    c8 = wp.vec3(0.0, 0.0, 0.0)
    back = float(0.0)
    for s in range(spp):
        su = wp.uint32(s)
        jit = sample2(su, n_u, key, 0)
        theta = (float(i) + jit[1]) * dth
        phi = -PI + (float(j) + jit[0]) * dph
        d = equirect_dir(theta, phi)
        h = wp.mesh_query_ray(geo.mesh, o, d, 1.0e7)
        if h.result:
            if wp.dot(h.normal, d) > 0.0:
                back = back + 1.0
        L = trace_path(o, d, 1, su, n_u, key, geo, mat, lt, lf, smp)
        acc = acc + L
        w = wp.sin(theta) * dth * dph / float(spp)  # the sample's share of the pixel's solid angle
        Lw = L * w
        c0 = c0 + Lw * sh9(d, 0)
        c1 = c1 + Lw * sh9(d, 1)
        c2 = c2 + Lw * sh9(d, 2)
        c3 = c3 + Lw * sh9(d, 3)
        c4 = c4 + Lw * sh9(d, 4)
        c5 = c5 + Lw * sh9(d, 5)
        c6 = c6 + Lw * sh9(d, 6)
        c7 = c7 + Lw * sh9(d, 7)
        c8 = c8 + Lw * sh9(d, 8)
    img[p, i, j] = acc / float(spp)
    inside[p, i, j] = back / float(spp)
    sh[p, i, j, 0] = c0
    sh[p, i, j, 1] = c1
    sh[p, i, j, 2] = c2
    sh[p, i, j, 3] = c3
    sh[p, i, j, 4] = c4
    sh[p, i, j, 5] = c5
    sh[p, i, j, 6] = c6
    sh[p, i, j, 7] = c7
    sh[p, i, j, 8] = c8


@wp.kernel
def probe_lights(
    points: wp.array(dtype=wp.vec3),
    geo: Geometry,
    lt: Lights,
    samples: int,
    seed: int,
    # outputs: (P, 9) harmonics of the area light as seen from the probe; (P,) sun visibility
    sh: wp.array2d(dtype=wp.vec3),
    sun_vis: wp.array(dtype=float),
):
    p = wp.tid()
    o = points[p]
    vis = float(0.0)
    if has_sun(lt):
        if not wp.mesh_query_ray_anyhit(geo.mesh, o, lt.sun_dir, 1.0e7):
            vis = 1.0
    sun_vis[p] = vis
    for k in range(9):
        sh[p, k] = wp.vec3(0.0, 0.0, 0.0)
    if has_light(lt):
        lf = light_frame(lt)
        ln = wp.vec3(lf[0], lf[1], lf[2])
        larea = lf[3]
        n_u = wp.uint32(samples)
        key = hash_u32(wp.uint32(p) ^ hash_u32(wp.uint32(seed) ^ wp.uint32(0x2F6B1D)))
        for s in range(samples):
            ul = sample2(wp.uint32(s), n_u, key, 0)
            x = lt.light_corner + lt.light_u * ul[0] + lt.light_v * ul[1]
            w = x - o
            dist2 = wp.dot(w, w)
            dist = wp.sqrt(dist2)
            w = w / dist
            cl = -wp.dot(ln, w)
            if cl > 0.0:
                if not wp.mesh_query_ray_anyhit(geo.mesh, o, w, dist * 0.999 - 1.0e-4):
                    # radiance times the solid angle this light sample stands for
                    c = lt.light_radiance * (cl * larea / dist2 / float(samples))
                    for k in range(9):
                        sh[p, k] = sh[p, k] + c * sh9(w, k)


@wp.kernel
def irradiance_mc(
    points: wp.array(dtype=wp.vec3),
    normals: wp.array(dtype=wp.vec3),
    geo: Geometry,
    mat: Materials,
    lt: Lights,
    smp: Sampling,
    # outputs: (N,) mean irradiance and the per-sample variance of the estimate's terms
    out: wp.array(dtype=wp.vec3),
    var: wp.array(dtype=wp.vec3),
):
    """Irradiance at points[q] on a plane with unit normal normals[q] (free space, both sides
    open): E = sun + area light (next-event) + pi * mean radiance of cosine-weighted paths."""
    q = wp.tid()
    o = points[q]
    n = normals[q]
    lf = light_frame(lt)
    spp = smp.spp
    n_u = wp.uint32(spp)
    key = hash3_u32(wp.uint32(q), wp.uint32(0x1234567), hash_u32(wp.uint32(smp.seed)))
    white = wp.vec3(1.0, 1.0, 1.0)
    acc = wp.vec3(0.0, 0.0, 0.0)
    acc2 = wp.vec3(0.0, 0.0, 0.0)
    for s in range(spp):
        su = wp.uint32(s)
        ul = sample2(su, n_u, key ^ wp.uint32(0x1B873593), 1)
        e = PI * direct_light(geo.mesh, o, n, n, n, white, 0.0, 1.0, lt, lf, ul)
        wi = cosine_hemisphere(n, sample2(su, n_u, key, 1))
        e = e + PI * trace_path(o, wi, 1, su, n_u, key ^ wp.uint32(0x68E31DA4), geo, mat, lt, lf, smp)
        acc = acc + e
        acc2 = acc2 + wp.cw_mul(e, e)
    m = acc / float(spp)
    out[q] = m
    var[q] = acc2 / float(spp) - wp.cw_mul(m, m)
