"""``lfplay demo --composite``: a ball thrown into a light field (Cordingley 2017, section 9.1).

The ball bounces off the light field's own surfaces (:meth:`Player.collide_sphere`, from
the capture cameras' depth), is lit by the light probes (:meth:`Player.irradiance`,
Lambertian), and is merged into each played-back frame by depth
(:func:`lfplay.composite`), so the scene's objects hide it. Written to ``composite.mp4``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from lfplay.geometry.camera import Intrinsics
from lfplay.geometry.pose import Pose

GRAVITY = np.array([0.0, -9.81, 0.0])


@dataclass
class Throw:
    """A ball: start position and velocity (world, m and m/s), radius, bounce settings."""

    start: tuple = (-0.46, 0.13, 0.92)  # over the occlusion scene's ground, beside the yellow box
    velocity: tuple = (0.28, 0.9, -2.36)  # bounces into the scene, rolls behind the blue sphere, out again
    radius: float = 0.12
    restitution: float = 0.55
    friction: float = 0.25  # share of the tangential velocity lost per contact
    albedo: tuple = (0.85, 0.75, 0.2)


def simulate(player, throw: Throw, frames: int, fps: float, substeps: int = 8, t: float = 0.0):
    """Integrate the ball (semi-implicit Euler, ``substeps`` per frame); each substep resolves
    contacts by ``collide_sphere``: pushed out along the normal by the penetration depth,
    the normal velocity reflected with ``restitution``, the tangential one damped.

    Returns (positions at each frame (frames, 3), every substep's position (frames*substeps, 3),
    bounce count)."""
    p = np.asarray(throw.start, np.float64).copy()
    v = np.asarray(throw.velocity, np.float64).copy()
    r = float(throw.radius)
    dt = 1.0 / (fps * substeps)
    out, sub = [], []
    contacts = 0
    for f in range(frames):
        out.append(p.copy())
        for _ in range(substeps):
            v = v + GRAVITY * dt
            p = p + v * dt
            for _it in range(3):  # a few passes: a corner can push into another surface
                c = player.collide_sphere(p[None], r, t=t)
                if not c.hit[0]:
                    break
                n = c.normal[0]
                p = p + n * c.depth[0]
                vn = float(v @ n)
                if vn < 0.0:
                    contacts += vn < -0.3  # a bounce, not resting or rolling contact
                    vt = v - vn * n
                    v = vt * (1.0 - throw.friction) - throw.restitution * vn * n
            sub.append(p.copy())
    return np.array(out), np.array(sub), contacts


def render_ball(pose: Pose, k: Intrinsics, centre, radius: float, albedo, player, t: float = 0.0):
    """(rgba premultiplied sRGB (H, W, 4), depth along each ray (H, W), inf off the ball) of a
    Lambertian ball lit by the probes' irradiance, anti-aliased at its silhouette."""
    from lfplay.geometry.camera import Camera

    o, d = Camera(pose, k).rays()
    o = o.reshape(-1, 3)
    d = d.reshape(-1, 3)
    c = np.asarray(centre, np.float64)
    f = o - c
    b = (d * f).sum(1)
    lperp = np.linalg.norm(f - d * b[:, None], axis=1)
    h, w = k.height, k.width
    rgba = np.zeros((h * w, 4), np.float32)
    depth = np.full(h * w, np.inf)
    dist = np.linalg.norm(f, axis=1)
    pix = dist / k.fy  # a pixel's size at the ball's distance
    near = lperp < radius + pix
    if near.any():
        lp = np.minimum(lperp[near], radius * (1 - 1e-6))
        tt = -b[near] - np.sqrt(np.maximum(radius ** 2 - lp ** 2, 0.0))
        ok = tt > 0
        idx = np.flatnonzero(near)[ok]
        p = o[idx] + d[idx] * tt[ok][:, None]
        nrm = (p - c) / radius
        e = player.irradiance(p, nrm, t)
        lin = np.asarray(albedo)[None] / np.pi * e
        srgb = np.where(lin <= 0.0031308, 12.92 * lin, 1.055 * np.power(np.maximum(lin, 0), 1 / 2.4) - 0.055)
        alpha = np.clip((radius - lperp[idx]) / pix[idx] + 0.5, 0.0, 1.0)
        rgba[idx, :3] = np.clip(srgb, 0, 1) * alpha[:, None]
        rgba[idx, 3] = alpha
        depth[idx] = tt[ok]
    return rgba.reshape(h, w, 4), depth.reshape(h, w)


def mesh_penetration(scene, centres, radii, frame: int = 0, device: str | None = None) -> np.ndarray:
    """How deep each sphere sinks into the scene's true mesh: radius - distance from the
    centre to the nearest mesh point (<= 0: not touching). The check for the demo's ball.
    ``device``: "cpu" (default), "cuda", "cuda:N" or "auto" (``lfplay.device.resolve``)."""
    import warp as wp

    from lfplay.capture import scenes
    from lfplay.device import resolve as resolve_device

    device = resolve_device(device)
    scenes._ensure_loaded(device)
    mesh = scene.geometry(frame, device).mesh
    pts = np.ascontiguousarray(np.atleast_2d(centres), np.float32)
    out = wp.zeros(len(pts), dtype=float, device=device)
    wp.launch(_closest_kernel(), dim=len(pts), inputs=[mesh.id, wp.array(pts, dtype=wp.vec3, device=device)],
              outputs=[out], device=device)
    return np.asarray(radii, np.float64) - out.numpy().astype(np.float64)


_KERNEL = None


def _closest_kernel():
    global _KERNEL
    if _KERNEL is None:
        import warp as wp

        @wp.kernel
        def closest(mesh: wp.uint64, pts: wp.array(dtype=wp.vec3), out: wp.array(dtype=float)):
            i = wp.tid()
            q = wp.mesh_query_point_no_sign(mesh, pts[i], 1.0e6)
            out[i] = 1.0e6
            if q.result:
                out[i] = wp.length(wp.mesh_eval_position(mesh, q.face, q.u, q.v) - pts[i])

        _KERNEL = closest
    return _KERNEL


def run(out, static_asset, *, frames: int = 72, size: int = 256, throw: Throw | None = None, poses=None,
        echo=print, device: str | None = None) -> dict:
    """Throw a ball into ``static_asset`` (an asset with probes), play it along ``poses`` (one
    per frame; default: the asset's default pose), write ``out/composite.mp4``; returns
    trajectory numbers. ``device``: where playback runs (``lfplay.open``'s)."""
    from pathlib import Path

    from lfplay.playback.compositing import composite
    from lfplay.playback.output import open_output
    from lfplay.playback.player import open as open_asset

    throw = throw or Throw()
    pl = open_asset(static_asset, device=device)
    fps = 24.0
    pos, sub, contacts = simulate(pl, throw, frames, fps)
    poses = [pl.default_pose] * frames if poses is None else list(poses)
    if len(poses) != frames:
        raise ValueError(f"poses: expected {frames}, got {len(poses)}")
    k = Intrinsics.from_fov(size, size, 34.0)
    video = Path(out) / "composite.mp4"
    hidden = []
    with open_output(video, fps=fps) as writer:
        for i, (p, pose) in enumerate(zip(pos, poses)):
            fr = pl.render(pose, size, size, 34.0, focus="depth")
            rgba, dep = render_ball(pose, k, p, throw.radius, throw.albedo, pl)
            comp = composite(fr, rgba, dep)
            on = rgba[..., 3] > 0.5
            lf_d = np.where(fr.coverage > 0, fr.depth, np.inf)
            hidden.append(float((dep[on] > lf_d[on]).mean()) if on.any() else None)  # None: out of view
            writer.write(comp.rgb)
    shown = [h for h in hidden if h is not None]
    echo(f"threw a ball into {Path(static_asset).name}: {contacts} bounces by collide_sphere, lit by "
         f"{len(pl.probes)} probes; in view in {len(shown)} of {frames} frames, mostly hidden behind the scene in "
         f"{sum(h > 0.5 for h in shown)} of them -> {video}")
    return {"video": str(video), "positions": pos, "substeps": sub, "contacts": contacts, "hidden": hidden}
