"""Rays and spheres against the light field's own depth (Cordingley 2017, section 9.1.2): ``Player.raycast``
and ``Player.collide_sphere``, vectorised over N queries, in Warp (kernels/raycast.py).

The geometry is what the capture cameras' depth maps show: surfaces no camera sees (the
back of an object, the floor under a box) are not there. Queries take world coordinates
(float64 on the host; the kernels work relative to the frame state's origin in float32).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from lfplay.errors import Error
from lfplay.parallel import run_bands

FAR = 1.0e30


@dataclass
class Contact:
    """Sphere contacts, one row per sphere.

    Attributes:
        point: (N, 3) nearest surface point (the centre where there is none).
        normal: (N, 3) unit surface normal pointing out of the surface towards the centre
            (zero where there is no surface near the sphere).
        depth: (N,) penetration depth, radius - distance from the centre to the surface
            (> 0: touching or sunk in; 0 where no surface is within the sphere).
        hit: (N,) bool, depth > 0.
    """

    point: np.ndarray
    normal: np.ndarray
    depth: np.ndarray
    hit: np.ndarray


def _vectors(name: str, v, n: int | None = None) -> np.ndarray:
    a = np.asarray(v, dtype=np.float64)
    if a.ndim == 1:
        a = a[None]
    if a.ndim != 2 or a.shape[1] != 3:
        raise Error(f"{name}: expected (N, 3) values, got shape {np.shape(v)}")
    if n is not None and len(a) not in (1, n):
        raise Error(f"{name}: expected {n} rows (or 1), got {len(a)}")
    if not np.all(np.isfinite(a)):
        raise Error(f"{name}: expected finite numbers")
    return a


def _scalars(name: str, v, n: int, positive: bool = True, allow_inf: bool = False) -> np.ndarray:
    a = np.asarray(v, dtype=np.float64).reshape(-1)
    if len(a) not in (1, n):
        raise Error(f"{name}: expected {n} values (or 1), got {len(a)}")
    if np.any(np.isnan(a)) or (not allow_inf and not np.all(np.isfinite(a))):
        raise Error(f"{name}: expected finite numbers")
    if positive and np.any(a <= 0):
        raise Error(f"{name}: expected positive values, got {a[a <= 0][0]!r}")
    return np.broadcast_to(a, (n,)).copy()


def _cams(state):
    """(pos, rot, k, depth) Warp arrays of the cameras whose depth the queries use."""
    if getattr(state, "has_depth", False):
        return state.cam_pos, state.cam_rot, state.cam_k, state.depth
    if getattr(state, "proxies", None):
        return state.p_pos, state.p_rot, state.p_k, state.p_dep
    raise Error("raycast/collide_sphere: this asset has no depth (geometry queries need the cameras' depth maps)")


def scene_extent(state) -> float:
    """A distance beyond which no query needs to look: camera spread plus the far depth."""
    pos = state.cam_pos.numpy().astype(np.float64)
    d = state.depth.numpy() if getattr(state, "has_depth", False) else state.p_dep.numpy()
    fin = d[d < 1e29]
    far = float(fin.max()) if fin.size else 1.0
    return 2.0 * (far + float(np.ptp(pos, axis=0).max()) + float(np.abs(pos).max()))


def raycast(state, origins, directions, max_distance=np.inf, *, steps: int = 64, bisect: int = 12, tol: float = 0.03,
            threads: int | None = None):
    """(distance (N,) with inf on a miss, unit normal (N, 3) facing the ray, zero on a miss)."""
    import warp as wp

    from lfplay.kernels import raycast as kr

    o = _vectors("origins", origins)
    d = _vectors("directions", directions, len(o))
    n = max(len(o), len(d))
    o = np.broadcast_to(o, (n, 3))
    d = np.broadcast_to(d, (n, 3))
    ln = np.linalg.norm(d, axis=1)
    if np.any(ln <= 0):
        raise Error("directions: expected non-zero vectors")
    md = _scalars("max_distance", max_distance, n, allow_inf=True)
    md = np.minimum(md, scene_extent(state))
    pos, rot, k, dep = _cams(state)
    dev = state.device
    rel = (o - state.origin).astype(np.float32)
    a_o = wp.array(np.ascontiguousarray(rel), dtype=wp.vec3, device=dev)
    a_d = wp.array(np.ascontiguousarray(d / ln[:, None], np.float32), dtype=wp.vec3, device=dev)
    a_m = wp.array(md.astype(np.float32), dtype=float, device=dev)
    out_t = wp.zeros(n, dtype=float, device=dev)
    out_n = wp.zeros(n, dtype=wp.vec3, device=dev)

    def band(a, b):
        wp.launch(kr.raycast, dim=b - a, inputs=[a_o, a_d, a_m, pos, rot, k, dep, int(steps), int(bisect), float(tol), a],
                  outputs=[out_t, out_n], device=dev)

    if n:
        run_bands(band, n, threads)
    t = out_t.numpy().astype(np.float64)
    t[t >= 1e29] = np.inf
    return t, out_n.numpy().astype(np.float64)


def collide_sphere(state, centres, radii, *, max_side: int = 24, threads: int | None = None) -> Contact:
    """Contacts of spheres with the surfaces the depth maps show (see :class:`Contact`)."""
    import warp as wp

    from lfplay.kernels import raycast as kr

    c = _vectors("centres", centres)
    n = len(c)
    r = _scalars("radii", radii, n)
    pos, rot, k, dep = _cams(state)
    dev = state.device
    a_c = wp.array(np.ascontiguousarray((c - state.origin).astype(np.float32)), dtype=wp.vec3, device=dev)
    a_r = wp.array(r.astype(np.float32), dtype=float, device=dev)
    out_d = wp.zeros(n, dtype=float, device=dev)
    out_n = wp.zeros(n, dtype=wp.vec3, device=dev)
    out_p = wp.zeros(n, dtype=wp.vec3, device=dev)

    def band(a, b):
        wp.launch(kr.collide_sphere, dim=b - a, inputs=[a_c, a_r, pos, rot, k, dep, int(max_side), a],
                  outputs=[out_d, out_n, out_p], device=dev)

    if n:
        run_bands(band, n, threads)
    dist = out_d.numpy().astype(np.float64)
    found = dist < 1e29
    depth = np.where(found, np.maximum(r - dist, 0.0), 0.0)
    normal = np.where(found[:, None], out_n.numpy().astype(np.float64), 0.0)
    point = np.where(found[:, None], out_p.numpy().astype(np.float64) + state.origin, c)
    return Contact(point, normal, depth, depth > 0)
