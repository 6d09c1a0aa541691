"""Spherical light-field kernels (Cordingley 2017, section 9.1.4): cameras on a sphere facing in or out.

What is spherical here is only the surface (the rig sphere's crossing, the focus sphere, the
search bracket) and the camera lookup (a cube map); the blend, the depth search and the
fallback order are ``common.Family``'s, shared with the planar kernels.

A view ray is parameterised by the point x where its line crosses the rig sphere: the
entry point for inward rigs (the camera there looks along the ray, into the sphere) and
the exit point for outward rigs (the camera there looks out, along the ray). Cameras
near x are weighted by their chord distance |x - c| on the sphere with the planar
aperture (Cordingley 2017, section 7.4: (alpha - |x - c|)^s, normalised before the power). They are found
through a cube map over directions (equi-angular cells, CSR lists of the cameras within
each cell's reach), so per-pixel cost depends on the aperture, not on the camera count.

Two focus modes, one kernel each: a concentric focus sphere, and depth-based focusing
(a disparity march plus bisection along the ray against the nearest cameras' depth).
Everything arrives relative to the sphere centre (the host subtracts it in float64).
"""

import warp as wp

from .family import Family
from .intersect import ray_sphere
from .lookup import RigCameras
from .rays import View  # noqa: F401  (the host builds it from this module)
from .search import Search

# forward passes only: no adjoint code to compile
wp.set_module_options({"enable_backward": False})

QUARTER_PI_INV = wp.constant(1.2732395447351628)  # 4 / pi


@wp.struct
class SphereRig:
    radius: float
    facing: float  # +1: inward rig (entry point), -1: outward rig (exit point)
    cams: RigCameras  # x = radius * direction of each camera from the centre; near = reach (a cell's
    # list holds the two cameras nearest to any point in it for sure; the k-nearest search takes
    # its 3rd and 4th from the list too)
    grid: int  # cube-map cells per face edge; cell 6 grid^2 lists every camera
    reach: float  # every cell's list holds all cameras within this chord of any point in it
    reach_a: float  # the aperture lists (cells aperture_cells + cell) hold those within this chord
    aperture_cells: int
    k_cells: int  # the k-nearest lists: cells k_cells + cell (the cameras k_nearest can take there)
    x_cells: int  # the extra search's lists: cells x_cells + cell (the cameras nearest the cell's centre)


@wp.func
def face_cell(a: float, g: int) -> int:
    """Equi-angular cube-face coordinate a = tan(angle) in [-1, 1] -> cell column."""
    fa = wp.atan(a) * QUARTER_PI_INV
    return wp.clamp(int(wp.floor((fa + 1.0) * 0.5 * float(g))), 0, g - 1)


@wp.func
def cell_of(u: wp.vec3, g: int) -> int:
    """Cube-map cell of a direction (any length > 0); mirrored by lfplay.playback.sphere.cell_index."""
    ax = wp.abs(u[0])
    ay = wp.abs(u[1])
    az = wp.abs(u[2])
    face = int(0)
    a = float(0.0)
    b = float(0.0)
    if ax >= ay and ax >= az:
        face = wp.where(u[0] > 0.0, 0, 1)
        a = u[1] / ax
        b = u[2] / ax
    elif ay >= az:
        face = wp.where(u[1] > 0.0, 2, 3)
        a = u[2] / ay
        b = u[0] / ay
    else:
        face = wp.where(u[2] > 0.0, 4, 5)
        a = u[0] / az
        b = u[1] / az
    return (face * g + face_cell(b, g)) * g + face_cell(a, g)


@wp.func
def window(rig: SphereRig, x: wp.vec3, r: float) -> wp.vec4i:
    """x's cube-map cell while r is within the lists' reach (its aperture list while r is
    within the aperture's), else the list of every camera."""
    if r <= rig.reach_a:
        return wp.vec4i(rig.aperture_cells + cell_of(x, rig.grid), 1, 0, 1)
    if r <= rig.reach:
        return wp.vec4i(cell_of(x, rig.grid), 1, 0, 1)
    return wp.vec4i(6 * rig.grid * rig.grid, 1, 0, 1)


@wp.func
def k_window(rig: SphereRig, x: wp.vec3) -> wp.vec4i:
    """x's cube-map cell in the k-nearest lists: the cameras of its cell's list (``window`` at
    the reach) that can be among the four nearest of a point in the cell."""
    return wp.vec4i(rig.k_cells + cell_of(x, rig.grid), 1, 0, 1)


@wp.func
def extra_window(rig: SphereRig, x: wp.vec3) -> wp.vec4i:
    """x's cube-map cell in the extra search's lists: the EXTRA_SEARCH cameras nearest to the
    cell's centre, nearest first."""
    return wp.vec4i(rig.x_cells + cell_of(x, rig.grid), 1, 0, 1)


@wp.func
def surface(rig: SphereRig, o: wp.vec3, d: wp.vec3) -> wp.vec4:
    """(radius * u, t) where the view line crosses the rig sphere: the entry point (smaller
    root) for inward rigs, the exit point (larger root) for outward rigs; u is the unit
    direction of the crossing from the centre. Where the line misses the sphere (a viewer
    outside the cameras, looking past them: an outward rig's surroundings, or the floor and
    sky around an inward rig's objects) the line's closest approach to the centre."""
    h = ray_sphere(o, d, wp.vec3(0.0), rig.radius)
    t = wp.where(rig.facing > 0.0, h[0], h[1])
    if h[2] == 0.0:
        t = -wp.dot(o, d)
    x = wp.normalize(o + d * t) * rig.radius
    return wp.vec4(x[0], x[1], x[2], t)


@wp.func
def bracket(rig: SphereRig, o: wp.vec3, d: wp.vec3, t_x: float, sp: Search) -> wp.vec2:
    """From the rig crossing x plus ``near`` to x plus ``far`` / cos(incidence) (capture
    z-depth is the distance from x along the camera axis, which the ray meets at the
    incidence angle), the cosine clamped to 0.05 (20x)."""
    u = wp.normalize(o + d * t_x)
    cosg = wp.max(wp.abs(wp.dot(d, u)), 0.05)
    t_hi = t_x + sp.far / cosg
    return wp.vec2(wp.max(t_x + sp.near, t_hi * 1.0e-6), t_hi)


@wp.func
def focus_t(rig: SphereRig, o: wp.vec3, d: wp.vec3, focus: float) -> float:
    """The concentric focus sphere of radius ``focus``: its near side for inward rigs, its far
    side for outward rigs; a line that misses it is focused at its closest approach."""
    hf = ray_sphere(o, d, wp.vec3(0.0), focus)
    t_f = -wp.dot(o, d)
    if hf[2] > 0.0:
        t_f = wp.where(rig.facing > 0.0, hf[0], hf[1])
    return t_f


@wp.func
def foot(rig: SphereRig, p: wp.vec3) -> wp.vec3:
    """The rig sphere's point in p's direction from the centre."""
    return wp.normalize(p) * rig.radius


# a viewer farther than this (in radii) from an inward rig's centre is outside it (foot_view)
OUTSIDE = 1.1
_OUTSIDE = wp.constant(OUTSIDE)


@wp.func
def foot_view(rig: SphereRig, o: wp.vec3, p: wp.vec3) -> wp.vec3:
    """The rig sphere's point whose cameras face p for a viewer at o: ``foot``, except for a
    viewer outside an inward rig (by OUTSIDE), where the cameras that see what the ones near
    the view line do not (the floor below a hemisphere's band, the ground past the sphere)
    are on the far side of the centre, looking across at p."""
    u = foot(rig, p)
    if rig.facing > 0.0 and wp.length(o) > _OUTSIDE * rig.radius:
        return -u
    return u


_family = Family(SphereRig, window, surface, bracket, focus_t, foot, __name__, proxies=False, foot_view=foot_view,
                 k_window=k_window, extra_window=extra_window)
render_focus = _family.render_focus  # (view, rig, colour, dep, focus radius, alpha, s) -> rgb, depth, coverage
render_depth = _family.render_depth  # [(occlusion, False)]


@wp.kernel
def intersect_spheres(
    o: wp.array(dtype=wp.vec3),
    d: wp.array(dtype=wp.vec3),
    c: wp.array(dtype=wp.vec3),
    r: wp.array(dtype=float),
    # outputs
    out: wp.array(dtype=wp.vec3),
):
    """Test hook: ray_sphere for a batch of rays (t0, t1, hit)."""
    i = wp.tid()
    out[i] = ray_sphere(o[i], d[i], c[i], r[i])
