"""A small, low-noise Warp path tracer over one triangle mesh per scene frame.

Called only through :func:`lfplay.capture.scenes.render`, which checks arguments and launches
:func:`render_band` once per row band (see :mod:`lfplay.parallel`).

Design, chosen for low variance at moderate sample counts:

* Lights: a directional sun and an optional one-sided rectangular area light, both by
  next-event estimation with a shadow ray at every vertex; a smooth gradient sky reached by
  cosine-weighted sampling (an unoccluded diffuse surface under the sky gets
  ``albedo * sky`` from every sample, so near-zero variance). Emission of mesh surfaces is
  only counted for camera rays (the area light is sampled explicitly instead).
* Materials: a diffuse base (textured albedo) plus an optional normalised Phong lobe of
  weight ``ks``; the lobe is chosen with probability ``ks`` so that each sample's weight is
  about the material's albedo.
* Samples: the pixel jitter is the R2 sequence with a per-pixel Cranley-Patterson rotation;
  each further 2D pair (lobe choice, bounce direction, light point) uses the same R2 point
  set in a per-pixel random order (Kensler's hashed permutation), so the pairs are
  decorrelated but each one stays stratified. All integer arithmetic is uint32; the result
  is a deterministic function of (scene, camera, spp, bounces, seed).
* Indirect contributions (vertex 1 and later) are clamped to ``clamp_indirect`` per sample.

The kernel takes four structs, filled by :func:`lfplay.capture.scenes.render`:

* :class:`Geometry`: the mesh, its flat index buffer, per-vertex shading normals and 3D
  texture coordinates, and the material id of each triangle.
* :class:`Materials` (one row per material id): ``albedo`` (vec3, linear), ``albedo2``
  (second albedo for textures), ``emission`` (linear radiance, camera rays only), ``kind``
  (texture kind: 0 constant, 1 checker, 2 stripes, 3 value noise, 4 rich colour noise,
  5 tiles), ``params`` (texture scale in cycles per unit, ks, Phong exponent, unused).
  Textures are evaluated at the interpolated per-vertex texture coordinate (a 3D point).
* :class:`Lights`: sun, gradient sky and the optional rectangular area light.
* :class:`PinholeCamera`: position, ``world_from_camera`` rotation and intrinsics
  ``k = (fx, fy, cx, cy)`` in pixels (the layout of :func:`kernels.common.pixel_ray`).

:class:`Sampling` holds the integrator settings. :func:`trace_path` is the integrator
itself (one path from a ray), shared with the light-probe kernels (kernels/probes.py).
"""

import warp as wp

from .rays import sensor_ray

wp.set_module_options({"enable_backward": False})

# R2 (plastic number) and golden-ratio generators in 0.32 fixed point.
R2_A1 = wp.constant(wp.uint32(3242174889))
R2_A2 = wp.constant(wp.uint32(2447445413))
R1_A = wp.constant(wp.uint32(2654435769))
# The hashes' multipliers, as typed module constants: a literal above 2^31 - 1 written in a
# kernel (even inside wp.uint32(...)) is emitted as an int32 constant first, which the C++
# compiler warns about (the same bits either way).
LOWBIAS_M1 = wp.constant(wp.uint32(0x7FEB352D))
LOWBIAS_M2 = wp.constant(wp.uint32(0x846CA68B))
KENSLER_M1 = wp.constant(wp.uint32(0xE170893D))
KENSLER_M2 = wp.constant(wp.uint32(0x0929EB3F))
KENSLER_M3 = wp.constant(wp.uint32(0x6935FA69))
KENSLER_M4 = wp.constant(wp.uint32(0x74DCB303))
KENSLER_M5 = wp.constant(wp.uint32(0x9E501CC3))
KENSLER_M6 = wp.constant(wp.uint32(0xC860A3DF))
PI = wp.constant(3.14159265358979)
INV_2_24 = wp.constant(5.9604644775390625e-08)


@wp.func
def hash_u32(x: wp.uint32) -> wp.uint32:
    # lowbias32 (Chris Wellons)
    x = x ^ (x >> wp.uint32(16))
    x = x * LOWBIAS_M1
    x = x ^ (x >> wp.uint32(15))
    x = x * LOWBIAS_M2
    x = x ^ (x >> wp.uint32(16))
    return x


@wp.func
def hash3_u32(a: wp.uint32, b: wp.uint32, c: wp.uint32) -> wp.uint32:
    h = hash_u32(a ^ R1_A)  # 0x9E3779B9
    h = hash_u32(h ^ b)
    h = hash_u32(h ^ c)
    return h


@wp.func
def u32_to_unit(x: wp.uint32) -> float:
    return wp.float32(x >> wp.uint32(8)) * INV_2_24


@wp.func
def permute(i: wp.uint32, n: wp.uint32, p: wp.uint32) -> wp.uint32:
    # Kensler, "Correlated Multi-Jittered Sampling" (2013): a hashed permutation of [0, n).
    w = n - wp.uint32(1)
    w = w | (w >> wp.uint32(1))
    w = w | (w >> wp.uint32(2))
    w = w | (w >> wp.uint32(4))
    w = w | (w >> wp.uint32(8))
    w = w | (w >> wp.uint32(16))
    for _it in range(64):
        i = i ^ p
        i = i * KENSLER_M1
        i = i ^ (p >> wp.uint32(16))
        i = i ^ ((i & w) >> wp.uint32(4))
        i = i ^ (p >> wp.uint32(8))
        i = i * KENSLER_M2
        i = i ^ (p >> wp.uint32(23))
        i = i ^ ((i & w) >> wp.uint32(1))
        i = i * (wp.uint32(1) | (p >> wp.uint32(27)))
        i = i * KENSLER_M3
        i = i ^ ((i & w) >> wp.uint32(11))
        i = i * KENSLER_M4
        i = i ^ ((i & w) >> wp.uint32(2))
        i = i * KENSLER_M5
        i = i ^ ((i & w) >> wp.uint32(2))
        i = i * KENSLER_M6
        i = i & w
        i = i ^ (i >> wp.uint32(5))
        if i < n:
            break
    return (i + p) % n


@wp.func
def sample2(index: wp.uint32, n: wp.uint32, key: wp.uint32, shuffle: int) -> wp.vec2:
    """Point ``index`` of an n-point R2 set, rotated by hash(key), order shuffled by hash(key)."""
    idx = index
    if shuffle != 0:
        idx = permute(index, n, hash_u32(key ^ wp.uint32(0x5BD1E995)))
    rx = hash_u32(key)
    ry = hash_u32(key ^ wp.uint32(0x68E31DA4))
    x = idx * R2_A1 + rx
    y = idx * R2_A2 + ry
    return wp.vec2(u32_to_unit(x), u32_to_unit(y))


@wp.func
def onb_to_world(n: wp.vec3, l: wp.vec3) -> wp.vec3:
    # Duff et al. 2017, branchless orthonormal basis around n; l is in (t, b, n) coordinates.
    s = 1.0
    if n[2] < 0.0:
        s = -1.0
    a = -1.0 / (s + n[2])
    b = n[0] * n[1] * a
    t = wp.vec3(1.0 + s * n[0] * n[0] * a, s * b, -s * n[0])
    bb = wp.vec3(b, s + n[1] * n[1] * a, -n[1])
    return l[0] * t + l[1] * bb + l[2] * n


@wp.func
def cosine_hemisphere(n: wp.vec3, u: wp.vec2) -> wp.vec3:
    r = wp.sqrt(u[0])
    phi = 2.0 * PI * u[1]
    z = wp.sqrt(wp.max(0.0, 1.0 - u[0]))
    return wp.normalize(onb_to_world(n, wp.vec3(r * wp.cos(phi), r * wp.sin(phi), z)))


@wp.func
def phong_lobe(r: wp.vec3, e: float, u: wp.vec2) -> wp.vec3:
    c = wp.pow(wp.max(u[0], 1.0e-7), 1.0 / (e + 1.0))
    s = wp.sqrt(wp.max(0.0, 1.0 - c * c))
    phi = 2.0 * PI * u[1]
    return wp.normalize(onb_to_world(r, wp.vec3(s * wp.cos(phi), s * wp.sin(phi), c)))


@wp.func
def sky_radiance(d: wp.vec3, zenith: wp.vec3, horizon: wp.vec3, ground: wp.vec3) -> wp.vec3:
    y = d[1]
    if y >= 0.0:
        t = wp.sqrt(wp.min(y, 1.0))
        return horizon + (zenith - horizon) * t
    t = wp.min(-y * 4.0, 1.0)
    t = t * t * (3.0 - 2.0 * t)
    return horizon + (ground - horizon) * t


@wp.func
def lattice(ix: int, iy: int, iz: int) -> float:
    return u32_to_unit(hash3_u32(wp.uint32(ix), wp.uint32(iy), wp.uint32(iz)))


@wp.func
def value_noise(p: wp.vec3) -> float:
    fx = wp.floor(p[0])
    fy = wp.floor(p[1])
    fz = wp.floor(p[2])
    ix = int(fx)
    iy = int(fy)
    iz = int(fz)
    tx = p[0] - fx
    ty = p[1] - fy
    tz = p[2] - fz
    tx = tx * tx * (3.0 - 2.0 * tx)
    ty = ty * ty * (3.0 - 2.0 * ty)
    tz = tz * tz * (3.0 - 2.0 * tz)
    c000 = lattice(ix, iy, iz)
    c100 = lattice(ix + 1, iy, iz)
    c010 = lattice(ix, iy + 1, iz)
    c110 = lattice(ix + 1, iy + 1, iz)
    c001 = lattice(ix, iy, iz + 1)
    c101 = lattice(ix + 1, iy, iz + 1)
    c011 = lattice(ix, iy + 1, iz + 1)
    c111 = lattice(ix + 1, iy + 1, iz + 1)
    x00 = c000 + (c100 - c000) * tx
    x10 = c010 + (c110 - c010) * tx
    x01 = c001 + (c101 - c001) * tx
    x11 = c011 + (c111 - c011) * tx
    y0 = x00 + (x10 - x00) * ty
    y1 = x01 + (x11 - x01) * ty
    return y0 + (y1 - y0) * tz


@wp.func
def fbm(p: wp.vec3) -> float:
    s = 0.0
    a = 0.5
    q = p
    for _k in range(4):
        s = s + a * value_noise(q)
        q = q * 2.03 + wp.vec3(17.1, 31.7, 5.3)
        a = a * 0.5
    return s / 0.9375


@wp.func
def lerp3(a: wp.vec3, b: wp.vec3, t: float) -> wp.vec3:
    return a + (b - a) * t


@wp.func
def texture_albedo(kind: int, a: wp.vec3, b: wp.vec3, scale: float, p: wp.vec3) -> wp.vec3:
    q = p * scale
    if kind == 1:  # checker
        c = int(wp.floor(q[0])) + int(wp.floor(q[1])) + int(wp.floor(q[2]))
        if (c & 1) == 0:
            return a
        return b
    if kind == 2:  # smooth wavy stripes
        t = 0.5 + 0.5 * wp.sin(2.0 * PI * q[0] + 1.5 * wp.sin(2.0 * PI * 0.37 * (q[1] + q[2])))
        return lerp3(a, b, t)
    if kind == 3:  # value noise
        return lerp3(a, b, fbm(q))
    if kind == 4:  # rich, band-limited colour noise
        t1 = fbm(q)
        t2 = fbm(q * 1.7 + wp.vec3(13.0, 7.0, 3.0))
        t3 = fbm(q * 0.45 + wp.vec3(5.0, 11.0, 2.0))
        base = lerp3(a, b, wp.clamp(1.6 * t1 - 0.3, 0.0, 1.0))
        hue = wp.vec3(0.85 * t3, 0.35 + 0.4 * t2, 0.85 * (1.0 - t3))
        rc = lerp3(base, hue, 0.4) * (0.55 + 0.8 * t2)
        return wp.vec3(wp.clamp(rc[0], 0.02, 0.9), wp.clamp(rc[1], 0.02, 0.9), wp.clamp(rc[2], 0.02, 0.9))
    if kind == 5:  # tiles with grout, slightly varied per tile
        row = wp.floor(q[1])
        x = q[0] + q[2] + 0.5 * row
        col = wp.floor(x)
        fx = x - col
        fy = q[1] - row
        if fx < 0.05 or fy < 0.08:
            return b
        v = 0.8 + 0.4 * lattice(int(col), int(row), 7)
        return a * v
    return a


@wp.func
def srgb(c: float) -> float:
    if not (c > 0.0):  # also catches NaN
        return 0.0
    if c >= 1.0:
        return 1.0
    if c <= 0.0031308:
        return 12.92 * c
    return 1.055 * wp.pow(c, 1.0 / 2.4) - 0.055


@wp.func
def brdf_eval(albedo: wp.vec3, ks: float, e: float, n: wp.vec3, wo: wp.vec3, wi: wp.vec3) -> wp.vec3:
    """BRDF value (without the cosine): (1 - ks) albedo / pi + ks (e + 2) / (2 pi) cos^e."""
    f = albedo * ((1.0 - ks) / PI)
    if ks > 0.0:
        r = 2.0 * wp.dot(n, wo) * n - wo
        c = wp.max(wp.dot(r, wi), 0.0)
        s = ks * (e + 2.0) / (2.0 * PI) * wp.pow(c, e)
        f = f + wp.vec3(s, s, s)
    return f


@wp.struct
class Geometry:
    """One scene frame's triangle mesh and per-vertex / per-triangle attributes."""

    mesh: wp.uint64
    indices: wp.array(dtype=wp.int32)  # 3 per triangle
    vtx_normal: wp.array(dtype=wp.vec3)
    vtx_tex: wp.array(dtype=wp.vec3)
    tri_mat: wp.array(dtype=wp.int32)


@wp.struct
class Materials:
    """The material table, one row per material id (see the module docstring)."""

    albedo: wp.array(dtype=wp.vec3)
    albedo2: wp.array(dtype=wp.vec3)
    emission: wp.array(dtype=wp.vec3)
    kind: wp.array(dtype=wp.int32)
    params: wp.array(dtype=wp.vec4)


@wp.struct
class Lights:
    """Sun (unit direction towards it, irradiance), sky gradient, area light corner + a u + b v."""

    sun_dir: wp.vec3
    sun_irradiance: wp.vec3
    sky_zenith: wp.vec3
    sky_horizon: wp.vec3
    sky_ground: wp.vec3
    light_corner: wp.vec3
    light_u: wp.vec3
    light_v: wp.vec3
    light_radiance: wp.vec3


@wp.struct
class PinholeCamera:
    """A pinhole camera: position, world_from_camera rotation, k = (fx, fy, cx, cy)."""

    pos: wp.vec3
    rot: wp.mat33
    k: wp.vec4


@wp.struct
class Sampling:
    """Integrator settings: samples per pixel, max bounces, seed, indirect clamp, depth kind."""

    spp: int
    bounces: int
    seed: int
    clamp_indirect: float
    range_depth: int  # 1: depth along the ray, 0: z-depth


@wp.func
def surface_at(h: wp.MeshQueryRay, d: wp.vec3, geo: Geometry, mat: Materials):
    """Geometric normal and shading normal (both facing the ray), albedo, ks, exponent, material id."""
    f = h.face
    i0 = geo.indices[f * 3 + 0]
    i1 = geo.indices[f * 3 + 1]
    i2 = geo.indices[f * 3 + 2]
    bu = h.u
    bv = h.v
    bw = 1.0 - bu - bv
    ng = h.normal
    if wp.dot(ng, d) > 0.0:
        ng = -ng
    ns = geo.vtx_normal[i0] * bu + geo.vtx_normal[i1] * bv + geo.vtx_normal[i2] * bw
    nl = wp.length(ns)
    if nl > 1.0e-8:
        ns = ns / nl
    else:
        ns = ng
    if wp.dot(ns, ng) < 0.0:
        ns = -ns
    tc = geo.vtx_tex[i0] * bu + geo.vtx_tex[i1] * bv + geo.vtx_tex[i2] * bw
    mid = geo.tri_mat[f]
    mf = mat.params[mid]
    albedo = texture_albedo(mat.kind[mid], mat.albedo[mid], mat.albedo2[mid], mf[0], tc)
    return ng, ns, albedo, mf[1], mf[2], mid


@wp.func
def offset_point(p: wp.vec3, ng: wp.vec3) -> wp.vec3:
    eps = 2.0e-4 * (1.0 + wp.max(wp.abs(p[0]), wp.max(wp.abs(p[1]), wp.abs(p[2]))))
    return p + ng * eps


@wp.func
def has_sun(lt: Lights) -> bool:
    return wp.length(lt.sun_irradiance) > 0.0


@wp.func
def has_light(lt: Lights) -> bool:
    return wp.length(lt.light_radiance) > 0.0


@wp.func
def light_frame(lt: Lights) -> wp.vec4:
    """(unit normal of the area light, its area); zeros without one."""
    ln = wp.vec3(0.0, 0.0, 0.0)
    larea = 0.0
    if has_light(lt):
        lc = wp.cross(lt.light_u, lt.light_v)
        larea = wp.length(lc)
        ln = lc / larea
    return wp.vec4(ln[0], ln[1], ln[2], larea)


@wp.func
def direct_light(
    mesh: wp.uint64,
    po: wp.vec3,
    ng: wp.vec3,
    ns: wp.vec3,
    wo: wp.vec3,
    albedo: wp.vec3,
    ks: float,
    ex: float,
    lt: Lights,
    lf: wp.vec4,
    ul: wp.vec2,
) -> wp.vec3:
    """Sun and area-light next-event estimation at an (offset) surface point; lf = light_frame(lt)."""
    c = wp.vec3(0.0, 0.0, 0.0)
    if has_sun(lt):
        sun_dir = lt.sun_dir
        cg = wp.dot(ng, sun_dir)
        cs = wp.dot(ns, sun_dir)
        if cg > 0.0 and cs > 0.0:
            if not wp.mesh_query_ray_anyhit(mesh, po, sun_dir, 1.0e7):
                fr = brdf_eval(albedo, ks, ex, ns, wo, sun_dir)
                c = c + wp.cw_mul(fr, lt.sun_irradiance) * cs
    if has_light(lt):
        ln = wp.vec3(lf[0], lf[1], lf[2])
        larea = lf[3]
        x = lt.light_corner + lt.light_u * ul[0] + lt.light_v * ul[1]
        w = x - po
        dist2 = wp.dot(w, w)
        dist = wp.sqrt(dist2)
        w = w / dist
        cl = -wp.dot(ln, w)
        cg = wp.dot(ng, w)
        cs = wp.dot(ns, w)
        if cl > 0.0 and cg > 0.0 and cs > 0.0:
            if not wp.mesh_query_ray_anyhit(mesh, po, w, dist * 0.999 - 1.0e-4):
                fr = brdf_eval(albedo, ks, ex, ns, wo, w)
                c = c + wp.cw_mul(fr, lt.light_radiance) * (cs * cl * larea / dist2)
    return c


@wp.func
def clamp_max(c: wp.vec3, limit: float) -> wp.vec3:
    m = wp.max(c[0], wp.max(c[1], c[2]))
    if m > limit:
        return c * (limit / m)
    return c


@wp.func
def sky(d: wp.vec3, lt: Lights) -> wp.vec3:
    return sky_radiance(d, lt.sky_zenith, lt.sky_horizon, lt.sky_ground)


@wp.func
def trace_path(o: wp.vec3, d: wp.vec3, b0: int, su: wp.uint32, n_u: wp.uint32, pix_key: wp.uint32,
               geo: Geometry, mat: Materials, lt: Lights, lf: wp.vec4, smp: Sampling) -> wp.vec3:
    """Radiance arriving at o from direction -d along one path (sample su of n_u, keyed by pix_key).

    b0 = 0: a camera ray (emission of the first surface counts, the glossy lobe is split at
    the first vertex); b0 = 1: the ray leaves a surface or probe point, so its first hit is
    treated as vertex 1 (no mesh emission, clamped like any indirect light); the path has
    at most ``smp.bounces`` further bounces after vertex b0.
    """
    mesh = geo.mesh
    clamp_indirect = smp.clamp_indirect
    bounces = smp.bounces
    thr = wp.vec3(1.0, 1.0, 1.0)
    rad = wp.vec3(0.0, 0.0, 0.0)
    for b in range(b0, bounces + 1):
        bkey = hash_u32(pix_key + wp.uint32(b + 1) * wp.uint32(0x632BE5AB))
        h = wp.mesh_query_ray(mesh, o, d, 1.0e7)
        if not h.result:
            c = wp.cw_mul(thr, sky(d, lt))
            if b > 0:
                c = clamp_max(c, clamp_indirect)
            rad = rad + c
            break
        ng, ns, albedo, ks, ex, mid = surface_at(h, d, geo, mat)
        p = o + d * h.t
        po = offset_point(p, ng)
        wo = -d
        ul = wp.vec2(0.5, 0.5)
        if has_light(lt):
            ul = sample2(su, n_u, bkey ^ wp.uint32(0x1B873593), 1)
        c = direct_light(mesh, po, ng, ns, wo, albedo, ks, ex, lt, lf, ul)
        if b == 0:
            c = c + mat.emission[mid]
        c = wp.cw_mul(thr, c)
        if b > 0:
            c = clamp_max(c, clamp_indirect)
        rad = rad + c
        if b == bounces:
            break
        ud = sample2(su, n_u, bkey, 1)
        if b == 0 and ks > 0.0:
            # Split at the camera vertex: the glossy lobe gets its own one-bounce estimate
            # from every sample, and the path goes on through the diffuse lobe only.
            us = sample2(su, n_u, bkey ^ wp.uint32(0x7F4A7C15), 1)
            r = 2.0 * wp.dot(ns, wo) * ns - wo
            ws = phong_lobe(r, ex, us)
            cosi = wp.dot(ns, ws)
            if cosi > 0.0 and wp.dot(ng, ws) > 0.0:
                wgt = ks * (ex + 2.0) / (ex + 1.0) * cosi
                hs = wp.mesh_query_ray(mesh, po, ws, 1.0e7)
                cspec = wp.vec3(0.0, 0.0, 0.0)
                if not hs.result:
                    cspec = sky(ws, lt)
                else:
                    ng2, ns2, alb2, ks2, ex2, mid2 = surface_at(hs, ws, geo, mat)
                    po2 = offset_point(po + ws * hs.t, ng2)
                    ul2 = wp.vec2(0.5, 0.5)
                    if has_light(lt):
                        ul2 = sample2(su, n_u, bkey ^ wp.uint32(0x2C1B3C6D), 1)
                    cspec = direct_light(mesh, po2, ng2, ns2, -ws, alb2, ks2, ex2, lt, lf, ul2)
                rad = rad + clamp_max(cspec * wgt, clamp_indirect)
            wi = cosine_hemisphere(ns, ud)
            if wp.dot(ng, wi) <= 0.0:
                break
            thr = wp.cw_mul(thr, albedo) * (1.0 - ks)
        else:
            ulobe = u32_to_unit(hash_u32(bkey ^ wp.uint32(0x2545F491)) + permute(su, n_u, bkey ^ wp.uint32(0x3C6EF372)) * R1_A)
            if ulobe < ks:
                r = 2.0 * wp.dot(ns, wo) * ns - wo
                wi = phong_lobe(r, ex, ud)
                cosi = wp.dot(ns, wi)
                if cosi <= 0.0 or wp.dot(ng, wi) <= 0.0:
                    break
                thr = thr * ((ex + 2.0) / (ex + 1.0) * cosi)
            else:
                wi = cosine_hemisphere(ns, ud)
                if wp.dot(ng, wi) <= 0.0:
                    break
                thr = wp.cw_mul(thr, albedo)
        o = po
        d = wi
    return rad


@wp.kernel
def render_band(
    geo: Geometry,
    mat: Materials,
    lt: Lights,
    cam: PinholeCamera,
    smp: Sampling,
    row0: int,
    row_step: int,
    # outputs
    rgb: wp.array2d(dtype=wp.vec3),
    depth: wp.array2d(dtype=wp.float32),
):
    """One pixel per thread, rows row0, row0 + row_step, ...; sRGB colour and depth (-1 = sky)."""
    ti, j = wp.tid()
    i = row0 + ti * row_step
    cam_rot = cam.rot
    fwd = wp.vec3(-cam_rot[0, 2], -cam_rot[1, 2], -cam_rot[2, 2])
    pix_key = hash3_u32(wp.uint32(i), wp.uint32(j), hash_u32(wp.uint32(smp.seed)))

    # Depth from the centre-of-pixel ray (no jitter).
    dc = sensor_ray(float(j) + 0.5, float(i) + 0.5, cam_rot, cam.k)
    hc = wp.mesh_query_ray(geo.mesh, cam.pos, dc, 1.0e7)
    dval = -1.0
    if hc.result:
        if smp.range_depth != 0:
            dval = hc.t
        else:
            dval = hc.t * wp.dot(dc, fwd)
    depth[i, j] = dval

    lf = light_frame(lt)
    spp = smp.spp
    n_u = wp.uint32(spp)
    acc = wp.vec3(0.0, 0.0, 0.0)
    for s in range(spp):
        su = wp.uint32(s)
        jit = sample2(su, n_u, pix_key, 0)
        d = sensor_ray(float(j) + jit[0], float(i) + jit[1], cam_rot, cam.k)
        acc = acc + trace_path(cam.pos, d, 0, su, n_u, pix_key, geo, mat, lt, lf, smp)
    acc = acc / float(spp)
    rgb[i, j] = wp.vec3(srgb(acc[0]), srgb(acc[1]), srgb(acc[2]))
