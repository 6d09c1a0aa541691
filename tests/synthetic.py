"""A small analytic light field for kernel tests: a textured plane with an occluding card,
ray-cast in NumPy, so kernel tests need no path tracer."""

from __future__ import annotations

import numpy as np

from lfplay.geometry.camera import Camera


def texture(p):
    return np.stack([0.5 + 0.4 * np.sin(9 * p[..., 0]), 0.5 + 0.4 * np.sin(7 * p[..., 1] + 1),
                     0.5 + 0.3 * np.cos(5 * p[..., 0] + 6 * p[..., 1])], -1)


def shoot(cam: Camera, world_from_scene=None):
    """(rgb (H, W, 3), z-depth (H, W)) of the scene: a plane z=0 and a card at z=1 (scene frame).

    ``world_from_scene``: a 4x4 rigid transform placing the scene in the world (default identity).
    """
    o, d = cam.rays()
    if world_from_scene is not None:
        m = np.linalg.inv(world_from_scene)
        o = o @ m[:3, :3].T + m[:3, 3]
        d = d @ m[:3, :3].T
    t = -o[..., 2] / d[..., 2]
    p = o + d * t[..., None]
    t2 = (1.0 - o[..., 2]) / d[..., 2]
    p2 = o + d * t2[..., None]
    card = (np.abs(p2[..., 0] - 0.05) < 0.15) & (np.abs(p2[..., 1]) < 0.1) & (t2 > 0)
    col = np.where(card[..., None], np.array([0.9, 0.2, 0.1]) * (0.6 + 0.4 * np.sin(20 * p2[..., 0:1])), texture(p))
    rng_t = np.where(card, t2, t)
    fwd = cam.pose.forward
    zd = rng_t * (cam.rays()[1] @ fwd)
    return col.astype(np.float32), zd.astype(np.float32)


def capture(rig, world_from_scene=None):
    cols, deps = zip(*[shoot(c, world_from_scene) for c in rig.cameras])
    return np.stack(cols), np.stack(deps)


def covered_rays(player, n: int, rng):
    """(N, 3) origins and unit directions of rays from poses the rig covers: origins near the
    rig plane (up to 1 m towards the scene), directions inside the cameras' field of view."""
    s = player.asset.surface
    o = (s.origin + rng.uniform(-0.2, 0.2, (n, 1)) * s.u_axis + rng.uniform(-0.2, 0.2, (n, 1)) * s.v_axis
         + rng.uniform(-1.0, 0.3, (n, 1)) * s.normal)
    k = player.asset.cameras[0].intrinsics
    half = np.tan(np.arctan(0.5 * k.height / k.fy) * 0.8)
    a, b = rng.uniform(-half, half, (2, n))
    d = -s.normal + a[:, None] * s.u_axis + b[:, None] * s.v_axis
    return o, d / np.linalg.norm(d, axis=1, keepdims=True)
