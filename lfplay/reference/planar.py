"""NumPy reference of the planar kernels (Cordingley 2017, sections 7.4 and 7.6.1, as lfplay extends them).

What is planar here is the surface (the rig plane's crossing, the focus plane, the bracket
in plane depths); the blend, the search and the extension are ``lfplay.reference.common``'s.
The Warp kernels in ``lfplay.kernels.planar`` are held to it by the tests.
"""

from __future__ import annotations

import numpy as np

from lfplay.geometry.camera import Camera, Intrinsics
from lfplay.geometry.pose import Pose
from lfplay.geometry.surfaces import PlaneSurface
from lfplay.playback.search_settings import SearchSettings
from lfplay.reference.common import FAR, blend, finish, focus_depth, pixel_rays, relative, tiles


def render(surface: PlaneSurface, cameras: list[Camera], colour: np.ndarray, depth, pose: Pose, k: Intrinsics, *,
           focus, alpha: float, s: float, search: SearchSettings | None = None, proxies=(), proxy_depth=None):
    """Reference planar render; same arguments and outputs as ``PlanarState.render``."""
    origin = surface.origin
    cams = relative(cameras, origin)
    cam_x = np.array([[c.pose.position @ surface.u_axis, c.pose.position @ surface.v_axis, 0.0] for c in cams])
    o, d = pixel_rays(pose, k, origin)
    nrm = surface.normal
    colour, dep = tiles(colour, depth)
    dn = d @ nrm
    grazing = np.abs(dn) < 1e-12
    dn_s = np.where(grazing, 1.0, dn)
    t_uv = np.where(grazing, FAR, -(o @ nrm) / dn_s)
    if focus == "depth":
        zo = -(o @ nrm)
        dz = -dn_s
        t1 = (search.near - zo) / dz
        t2 = (search.far - zo) / dz
        t_hi = np.maximum(t1, t2)
        t_lo = np.maximum(np.minimum(t1, t2), t_hi * 1e-6)
        valid = ~grazing & (t_hi > t_lo) & (t_hi > 0)
        t_lo = np.where(valid, t_lo, 1.0)
        t_hi = np.where(valid, t_hi, 2.0)
    else:
        t_f = np.where(grazing, FAR, (-float(focus) - (o @ nrm)) / dn_s)
        valid = (t_uv < FAR) & (t_f > 0) & (t_f < FAR)
    xp = o + d * np.where(valid, t_uv, 0.0)[:, None]
    x = np.stack([xp @ surface.u_axis, xp @ surface.v_axis, np.zeros(len(xp))], axis=-1)
    if focus == "depth":
        pc = relative(proxies, origin) if proxies else ()
        pd = tiles(colour, proxy_depth)[1] if proxies else None
        def foot(p):
            return np.stack([p @ surface.u_axis, p @ surface.v_axis, np.zeros(len(p))], axis=-1)

        t_f = focus_depth(o, d, x, cam_x, t_lo, t_hi, search, cams, dep, pc, pd, foot)
        occlusion, tol, cubic = bool(search.occlusion and dep is not None), search.tol, search.cubic
    else:
        occlusion, tol, cubic = False, 0.0, 0.0
    t_f = np.where(valid, t_f, 0.0)
    rgb, cov = blend(cams, colour, dep, o + d * t_f[:, None], x, cam_x, alpha, s, occlusion, tol, valid, cubic,
                     reliability=focus != "depth")
    return finish(rgb, cov, t_f, valid, k)
