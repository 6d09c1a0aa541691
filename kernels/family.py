"""The blend skeleton (ray setup -> intersection -> camera lookup -> depth search ->
sampling/weights -> blend -> fill): ``Family`` builds every kernel of one rig kind from the
kind's surface and camera lookup.

A rig kind (planar.py, sphere.py) supplies only its surface and its camera lookup, as five
``@wp.func``: ``surface`` (where a view ray crosses the rig, in the rig's surface
coordinates), ``bracket`` (the depth-search interval along the ray), ``focus_t`` (the
focus surface), ``foot`` (the surface point whose cameras face a scene point) and
``window`` (the lookup cells holding every camera within a radius of a surface point).
``Family`` builds the blend (``blend.make_blend``), the k-nearest depth search
(``search.make_focus_depth``), the fallback order (``lookup.make_lookup``) and the kernels
from them, once for every kind. Coverage follows the rule in ``common``.

A pixel's depth-mode work is one ``@wp.func`` (``make_depth_pixel``) for the per-pixel kernel
and every run-of-pixels form (planar.py, temporal.py): a form differs only in where the
nearest cameras and the blend's aperture cameras come from (its ``k_hook`` and
``blend_hook``, given the form's ``lists``).
"""

from types import SimpleNamespace
from typing import Any

import warp as wp

from .blend import make_blend, put
from .common import FAR_DEPTH
from .lookup import make_lookup
from .rays import View, band_row, pixel_ray
from .sampling import Tiles
from .search import LOOK_UP, Search, make_focus_depth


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

    lookup = make_lookup(window, k_window, extra_window)
    nearest = lookup.nearest
    k_nearest = lookup.k_nearest
    blend = {occ: make_blend(window, in_view, lookup.nearest_pair, occ) for occ in (False, True)}
    # the focus-plane blend: the plain one with the reliability rule (``reliability``)
    blend_plane = make_blend(window, in_view, lookup.nearest_pair, False, reliability=True)
    focus_depth = {proxy: make_focus_depth(proxy, window, foot, foot_view, segment_view, lookup, extra_window is not None)
                   for proxy in (False, True)}

    @wp.func
    def focus_pixel(rig: Any, colour: Tiles, dep: wp.array3d(dtype=float), o: wp.vec3, d: wp.vec3,
                    focus: float, alpha: float, s: float) -> tuple[wp.vec4, float]:
        """((r, g, b, coverage), t) of the focus-plane render along the unit ray o + t d (Cordingley 2017, section 7.4):
        cross the rig surface and the focus surface, blend at the focus point (the blend's
        reliability variant); nothing where the ray misses either."""
        sx = surface(rig, o, d)
        t_f = focus_t(rig, o, d, focus)
        if sx[3] >= FAR_DEPTH or t_f <= 0.0 or t_f >= FAR_DEPTH:
            return wp.vec4(0.0), 0.0
        return blend_plane(rig, colour, dep, wp.vec3(sx[0], sx[1], sx[2]), o + d * t_f, alpha, s, 0.0, 0.0), t_f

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
        """Cordingley 2017, section 7.4: cross the rig surface and the focus surface, blend at the focus point."""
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


    @wp.func
    def k_deferred(rig: Any, lists: Any, x: wp.vec3, kmax: int, dep: wp.array3d(dtype=float)) -> wp.vec4i:
        """``k_hook`` of the per-pixel depth kernel: ``focus_depth`` looks the cameras up itself,
        only where the ray can be in some camera's view."""
        return LOOK_UP

    @wp.func
    def k_window_hook(rig: Any, lists: Any, x: wp.vec3, kmax: int, dep: wp.array3d(dtype=float)) -> wp.vec4i:
        """``k_hook`` that walks x's window (``k_nearest``): for searches that need the cameras first."""
        return k_nearest(rig, x, kmax, dep)

    def make_blend_hook(occlusion: bool):
        blend_d = blend[occlusion]

        @wp.func
        def blend_hook(rig: Any, colour: Tiles, dep: wp.array3d(dtype=float), lists: Any, x: wp.vec3, p: wp.vec3,
                       alpha: float, s: float, sp: Search) -> wp.vec4:
            """``blend_hook`` of the per-pixel kernels: the kind's blend."""
            return blend_d(rig, colour, dep, x, p, alpha, s, sp.tol, sp.cubic)

        return blend_hook

    blend_hook = {occ: make_blend_hook(occ) for occ in (False, True)}

    def make_depth_pixel(proxy: bool, k_hook, blend_hook):
        """One pixel of depth-based focusing (Cordingley 2017, section 7.6.1): the ray's rig
        crossing and bracket, the search (its nearest cameras from ``k_hook``), the blend at the
        found point (``blend_hook``). Returns ((r, g, b, coverage), t); nothing where the ray
        misses the rig or its bracket is empty."""
        focus_d = focus_depth[proxy]

        @wp.func
        def depth_pixel(rig: Any, colour: Tiles, dep: wp.array3d(dtype=float), lists: Any, o: wp.vec3, d: wp.vec3,
                        s_pos: wp.array(dtype=wp.vec3), s_rot: wp.array(dtype=wp.mat33), s_k: wp.array(dtype=wp.vec4),
                        s_dep: wp.array3d(dtype=float), sp: Search, alpha: float, s: float) -> tuple[wp.vec4, float]:
            sx = surface(rig, o, d)
            br = depth_bracket(rig, o, d, sx, sp)
            if br[2] == 0.0:
                return wp.vec4(0.0), 0.0
            x = wp.vec3(sx[0], sx[1], sx[2])
            kc = k_hook(rig, lists, x, wp.clamp(sp.cams, 1, 4), dep)
            t = focus_d(rig, dep, o, d, x, br[0], br[1], sp, s_pos, s_rot, s_k, s_dep, kc)
            return blend_hook(rig, colour, dep, lists, x, o + d * t, alpha, s, sp), t

        return depth_pixel

    def make_render_depth(occlusion: bool, proxy: bool):
        depth_pixel = make_depth_pixel(proxy, k_deferred, blend_hook[occlusion])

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
            """Depth-based focusing (Cordingley 2017, section 7.6.1), a thread per pixel: search
            the focus depth, then blend. The search cameras (s_*) are the rig's own cameras or
            its depth proxies."""
            bi, j = wp.tid()
            i = band_row(view, bi)
            r, t = depth_pixel(rig, colour, dep, 0, view.origin, pixel_ray(i, j, view.rot, view.k), s_pos, s_rot, s_k,
                               s_dep, sp, alpha, s)
            put(out_rgb, out_depth, out_cov, i, j, r, t)

        return render_depth

    render_depth = {(occ, proxy): make_render_depth(occ, proxy) for occ in (False, True)
                    for proxy in ((False, True) if proxies else (False,))}

    return SimpleNamespace(nearest=nearest, foot=foot, k_nearest=k_nearest, blend=blend, focus_depth=focus_depth,
                           focus_pixel=focus_pixel, nearest_masked=lookup.nearest_masked, depth_bracket=depth_bracket,
                           render_focus=render_focus, render_depth=render_depth, make_depth_pixel=make_depth_pixel,
                           k_window_hook=k_window_hook, blend_hook=blend_hook)
