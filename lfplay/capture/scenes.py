"""Built-in scenes for the Warp path tracer (their lighting, meshes built with
:mod:`lfplay.capture.meshes`, rigs that suit them), and :func:`render`, which traces one.

>>> from lfplay.capture import scenes
>>> scenes.names()
['occlusion', 'plane', 'animated', 'object', 'room']
>>> scene = scenes.get("occlusion")
>>> rgb, depth = scenes.render(scene, camera, spp=64)   # doctest: +SKIP

``rgb`` is (H, W, 3) float32, sRGB-encoded, in [0, 1]; ``depth`` is (H, W) float32, the
z-depth (distance along the camera's -z axis) of the first hit of each pixel-centre ray,
``inf`` where the ray reaches the sky (``depth_kind="range"`` gives distance along the ray).
World is y-up, right-handed, metres.
"""

from __future__ import annotations

import math
import threading
from dataclasses import dataclass, field
from typing import Callable

import numpy as np
import warp as wp

from lfplay import kernel_cache, warp_init
from lfplay.capture.meshes import CHECKER, NOISE, RICH, STRIPES, TILES, Material, MeshBuilder
from lfplay.device import resolve as resolve_device
from lfplay.errors import Error
from lfplay.geometry.camera import Camera
from lfplay.geometry.pose import Pose
from lfplay.kernels import pathtrace
from lfplay.parallel import default_threads, run_bands

__all__ = ["Scene", "Lighting", "names", "get", "render"]


# --------------------------------------------------------------------------------------
# Lighting
# --------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Lighting:
    """Sun (directional), gradient sky and an optional one-sided rectangular area light.

    ``sun_direction`` points from the scene towards the sun. ``sun_irradiance`` is linear
    irradiance on a surface facing the sun. The rectangle is ``corner + a*u + b*v`` for a, b
    in [0, 1] and emits ``light_radiance`` towards ``cross(u, v)``.
    """

    sun_direction: tuple = (0.55, 0.75, 0.37)
    sun_irradiance: tuple = (3.0, 2.9, 2.7)
    sky_zenith: tuple = (0.14, 0.23, 0.45)
    sky_horizon: tuple = (0.42, 0.47, 0.55)
    sky_ground: tuple = (0.16, 0.15, 0.14)
    light_corner: tuple = (0.0, 0.0, 0.0)
    light_u: tuple = (0.0, 0.0, 0.0)
    light_v: tuple = (0.0, 0.0, 0.0)
    light_radiance: tuple = (0.0, 0.0, 0.0)


# --------------------------------------------------------------------------------------
# Scenes
# --------------------------------------------------------------------------------------
@dataclass
class _Frame:
    mesh: wp.Mesh
    arrays: tuple
    n_tris: int

    def structs(self):
        """(pathtrace.Geometry, pathtrace.Materials) over this frame's arrays."""
        (_pts, idx, nrm, tex, fm, ma, mb_, me, mi, mf) = self.arrays
        geo = pathtrace.Geometry()
        geo.mesh, geo.indices, geo.vtx_normal, geo.vtx_tex, geo.tri_mat = self.mesh.id, idx, nrm, tex, fm
        mat = pathtrace.Materials()
        mat.albedo, mat.albedo2, mat.emission, mat.kind, mat.params = ma, mb_, me, mi, mf
        return geo, mat


@dataclass
class Scene:
    """A built-in scene.

    Attributes:
        name, description: labels.
        frames: number of frames (1 if static); fps: playback rate.
        suggested_rig: a rig dict (see lfplay.rigs) that suits the scene.
        depth_range: (near, far) metric z-depth bracket of finite geometry seen from that rig.
        default_view: a ``world_from_camera`` pose that frames the scene nicely.
        lighting: the :class:`Lighting`.
        plane_distance: for the ``plane`` scene, the plane's z-depth from the rig (else None).
        loop_blend: for an animated scene whose motion does not return to its start, the frames
            that cross-fade into frame 0 before its loop wraps (the asset's
            ``frames.loop_blend``); None: none.
    """

    name: str
    description: str
    frames: int
    fps: float
    suggested_rig: dict
    depth_range: tuple
    default_view: Pose
    lighting: Lighting
    build: Callable[[int], MeshBuilder] = field(repr=False)
    plane_distance: float | None = None
    loop_blend: int | None = None
    _cache: dict = field(default_factory=dict, repr=False, compare=False)
    _lock: threading.Lock = field(default_factory=threading.Lock, repr=False, compare=False)

    def geometry(self, frame: int = 0, device: str = "cpu") -> _Frame:
        """The Warp mesh and material tables of ``frame`` on ``device`` (built once, then cached)."""
        with self._lock:
            g = self._cache.get((frame, device))
            if g is None:
                pts, nrm, tex, faces, fm, mats = self.build(frame).build()
                dev = device
                points = wp.array(pts, dtype=wp.vec3, device=dev)
                idx = wp.array(faces.reshape(-1), dtype=wp.int32, device=dev)
                mesh = wp.Mesh(points=points, indices=idx)
                mat_a = np.array([m.albedo for m in mats], np.float32)
                mat_b = np.array([m.albedo2 for m in mats], np.float32)
                mat_e = np.array([m.emission for m in mats], np.float32)
                mat_i = np.array([m.texture for m in mats], np.int32)
                mat_f = np.array([[m.scale, m.ks, m.exponent, 0.0] for m in mats], np.float32)
                arrays = (
                    idx,
                    wp.array(nrm, dtype=wp.vec3, device=dev),
                    wp.array(tex, dtype=wp.vec3, device=dev),
                    wp.array(fm, dtype=wp.int32, device=dev),
                    wp.array(mat_a, dtype=wp.vec3, device=dev),
                    wp.array(mat_b, dtype=wp.vec3, device=dev),
                    wp.array(mat_e, dtype=wp.vec3, device=dev),
                    wp.array(mat_i, dtype=wp.int32, device=dev),
                    wp.array(mat_f, dtype=wp.vec4, device=dev),
                )
                g = _Frame(mesh, (points,) + arrays, len(faces))
                self._cache[(frame, device)] = g
            return g


def _planar_rig(position, look_at=(0.0, 0.0, 0.0), res=128, fov=40.0, n=5, spacing=0.1) -> dict:
    return {
        "kind": "planar",
        "nx": n,
        "ny": n,
        "spacing": [spacing, spacing],
        "resolution": [res, res],
        "fov_y_deg": fov,
        "position": [float(v) for v in position],
        "look_at": [float(v) for v in look_at],
        "up": [0.0, 1.0, 0.0],
    }


def _sphere_rig(facing, radius, count=200, res=64, fov=50.0) -> dict:
    return {
        "kind": "sphere",
        "facing": facing,
        "count": count,
        "radius": float(radius),
        "center": [0.0, 0.0, 0.0],
        "resolution": [res, res],
        "fov_y_deg": float(fov),
        "layout": "fibonacci",
    }


# --- 1. occlusion ---------------------------------------------------------------------
_GROUND_Y = -0.5


def _build_occlusion(frame: int) -> MeshBuilder:
    mb = MeshBuilder()
    ground = Material((0.50, 0.48, 0.44), (0.26, 0.27, 0.30), CHECKER, 2.0)
    mb.quad((0, _GROUND_Y, -4.0), (8.0, 0, 0), (0, 0, -8.0), ground, tex_origin=(0.0, 0.25, 0.0))
    wall = Material((0.55, 0.36, 0.28), (0.30, 0.30, 0.30), TILES, 1.0)
    mb.quad((0, 1.25, -12.0), (10.0, 0, 0), (0, 1.75, 0), wall, tex_origin=(0.0, _GROUND_Y, 0.0))
    # near objects
    mb.box((-0.45, _GROUND_Y + 0.25, 0.9), (0.5, 0.5, 0.5), Material((0.65, 0.55, 0.25), (0.25, 0.2, 0.1), CHECKER, 8.0), yaw_deg=20)
    mb.ellipsoid((0.55, _GROUND_Y + 0.16, 1.35), 0.16, Material((0.7, 0.12, 0.1), ks=0.25, exponent=40.0))
    # middle
    mb.ellipsoid((0.25, _GROUND_Y + 0.42, 0.0), 0.42, Material((0.15, 0.35, 0.65), (0.6, 0.7, 0.8), STRIPES, 5.0, ks=0.3, exponent=30.0), subdiv=4)
    mb.box((-0.15, _GROUND_Y + 0.7, -1.4), (0.6, 1.4, 0.6), Material((0.25, 0.5, 0.25), (0.6, 0.65, 0.45), NOISE, 4.0), yaw_deg=35)
    # far pillars and a far sphere
    for k, x in enumerate((-2.5, 1.6, 3.4)):
        mb.cylinder((x, _GROUND_Y, -5.0 - 1.2 * k), 0.3, 2.5, Material((0.6, 0.6, 0.58), (0.35, 0.35, 0.4), STRIPES, 3.0))
    mb.ellipsoid((-1.2, _GROUND_Y + 0.6, -3.0), 0.6, Material((0.6, 0.45, 0.6), (0.3, 0.2, 0.35), NOISE, 3.0, ks=0.2, exponent=20.0), subdiv=3)
    return mb


# --- 2. plane ---------------------------------------------------------------------------
def _build_plane(frame: int) -> MeshBuilder:
    mb = MeshBuilder()
    m = Material((0.80, 0.50, 0.20), (0.10, 0.25, 0.60), RICH, 6.0)
    mb.quad((0.0, 0.0, 0.0), (2.5, 0, 0), (0, 2.5, 0), m, tex_origin=(0.0, 0.0, 0.37))
    return mb


# --- 3. animated ------------------------------------------------------------------------
_ANIM_FRAMES = 48


def _hsv(h, s, v):
    i = int(h * 6) % 6
    f = h * 6 - math.floor(h * 6)
    p, q, t = v * (1 - s), v * (1 - f * s), v * (1 - (1 - f) * s)
    return [(v, t, p), (q, v, p), (p, v, t), (p, q, v), (t, p, v), (v, p, q)][i]


def _build_animated(frame: int) -> MeshBuilder:
    mb = MeshBuilder()
    ph = frame / _ANIM_FRAMES
    mb.quad((0, _GROUND_Y, -2.0), (6.0, 0, 0), (0, 0, -6.0), Material((0.50, 0.48, 0.44), (0.28, 0.29, 0.32), CHECKER, 2.0), tex_origin=(0.0, 0.25, 0.0))
    mb.quad((0, 2.0, -4.0), (6.0, 0, 0), (0, 2.5, 0), Material((0.45, 0.5, 0.6), (0.25, 0.3, 0.35), STRIPES, 1.5), tex_origin=(0.0, 0.0, 0.0))
    # a box sliding left to right in front
    x = -0.7 + 1.4 * ph
    mb.box((x, _GROUND_Y + 0.2, 0.8), (0.4, 0.4, 0.4), Material((0.7, 0.6, 0.3), (0.3, 0.2, 0.1), CHECKER, 8.0), yaw_deg=30 + 90 * ph)
    # a sphere that squashes and cycles hue
    sq = 1.0 - 0.35 * math.sin(math.pi * ph) ** 2
    r = 0.4
    col = _hsv(ph, 0.7, 0.7)
    mb.ellipsoid((0.2, _GROUND_Y + r * sq, -0.6), r, Material(col, (0.9, 0.9, 0.9), STRIPES, 4.0, ks=0.2, exponent=30.0),
                 subdiv=4, scale=(1.0 / math.sqrt(sq), sq, 1.0 / math.sqrt(sq)))
    mb.box((-1.0, _GROUND_Y + 0.6, -1.5), (0.5, 1.2, 0.5), Material((0.3, 0.5, 0.3), (0.6, 0.65, 0.45), NOISE, 4.0), yaw_deg=-20)
    return mb


# --- 4. object ----------------------------------------------------------------------------
def _build_object(frame: int) -> MeshBuilder:
    mb = MeshBuilder()
    stone = Material((0.55, 0.52, 0.48), (0.35, 0.33, 0.30), NOISE, 6.0)
    mb.cylinder((0, -0.5, 0), 0.34, 0.16, stone)
    mb.box((0, -0.3, 0), (0.4, 0.08, 0.4), Material((0.45, 0.45, 0.5), (0.2, 0.2, 0.25), CHECKER, 20.0))
    body = Material((0.2, 0.45, 0.7), (0.75, 0.7, 0.5), STRIPES, 10.0, ks=0.2, exponent=30.0)
    mb.cylinder((0, -0.26, 0), 0.12, 0.42, body, segments=40)
    mb.ellipsoid((0, 0.29, 0), 0.16, Material((0.75, 0.55, 0.4), (0.5, 0.3, 0.2), NOISE, 10.0, ks=0.15, exponent=25.0), subdiv=3)
    arm = Material((0.7, 0.25, 0.2), (0.9, 0.8, 0.3), CHECKER, 25.0)
    mb.box((0.2, 0.06, 0.0), (0.32, 0.07, 0.07), arm, yaw_deg=15)
    mb.box((-0.2, 0.06, 0.0), (0.32, 0.07, 0.07), arm, yaw_deg=-15)
    mb.ellipsoid((0.0, 0.48, 0.0), 0.05, Material((0.9, 0.8, 0.2), ks=0.3, exponent=40.0), subdiv=2)
    mb.ellipsoid((0.22, -0.19, 0.2), 0.07, Material((0.3, 0.7, 0.3), (0.1, 0.3, 0.1), STRIPES, 20.0), subdiv=2)
    return mb


# --- 5. room -------------------------------------------------------------------------------
_ROOM_H = 2.0  # half width (x and z)
_FLOOR, _CEIL = -1.2, 1.6


def _build_room(frame: int) -> MeshBuilder:
    mb = MeshBuilder()
    h = _ROOM_H
    cy = 0.5 * (_FLOOR + _CEIL)
    hy = 0.5 * (_CEIL - _FLOOR)
    floor = Material((0.55, 0.42, 0.30), (0.35, 0.25, 0.17), CHECKER, 2.0)
    mb.quad((0, _FLOOR, 0), (h, 0, 0), (0, 0, -h), floor, tex_origin=(0.0, _FLOOR - 0.25, 0.0))
    mb.quad((0, _CEIL, 0), (h, 0, 0), (0, 0, h), Material((0.75, 0.75, 0.72)), tex_origin=(0, 0, 0))
    mb.quad((0, cy, -h), (h, 0, 0), (0, hy, 0), Material((0.6, 0.55, 0.5), (0.35, 0.33, 0.32), TILES, 2.5), tex_origin=(0.0, _FLOOR, 0.0))
    mb.quad((0, cy, h), (-h, 0, 0), (0, hy, 0), Material((0.3, 0.45, 0.6), (0.65, 0.65, 0.6), STRIPES, 3.0), tex_origin=(0, 0, 0))
    mb.quad((-h, cy, 0), (0, 0, h), (0, hy, 0), Material((0.6, 0.5, 0.3), (0.3, 0.45, 0.35), NOISE, 2.0), tex_origin=(0, 0, 0))
    mb.quad((h, cy, 0), (0, 0, -h), (0, hy, 0), Material((0.55, 0.3, 0.3), (0.7, 0.65, 0.55), CHECKER, 3.0), tex_origin=(0.013, 0.017, 0.0))
    # ceiling light fixture (looks emissive; the light itself is sampled as a rectangle)
    mb.quad((0, _CEIL - 0.005, 0), (0.5, 0, 0), (0, 0, -0.5), Material((0.8, 0.8, 0.8), emission=(1.0, 1.0, 1.0)))
    # furniture
    wood = Material((0.5, 0.32, 0.18), (0.35, 0.2, 0.1), STRIPES, 12.0, ks=0.15, exponent=25.0)
    tx, tz = 1.0, -1.0
    mb.box((tx, _FLOOR + 0.72, tz), (1.0, 0.06, 0.6), wood)
    for dx in (-0.42, 0.42):
        for dz in (-0.22, 0.22):
            mb.box((tx + dx, _FLOOR + 0.345, tz + dz), (0.06, 0.69, 0.06), wood)
    mb.ellipsoid((tx - 0.2, _FLOOR + 0.75 + 0.14, tz), 0.14, Material((0.75, 0.2, 0.15), ks=0.3, exponent=40.0))
    mb.box((-1.45, _FLOOR + 0.9, 0.9), (0.6, 1.8, 0.9), Material((0.3, 0.45, 0.35), (0.6, 0.6, 0.5), CHECKER, 6.0))
    mb.ellipsoid((0.9, _FLOOR + 0.3, 1.1), 0.3, Material((0.2, 0.3, 0.65), (0.7, 0.7, 0.75), STRIPES, 6.0, ks=0.25, exponent=30.0), subdiv=4)
    mb.cylinder((-0.9, _FLOOR, -1.3), 0.18, 2.8, Material((0.7, 0.7, 0.68), (0.45, 0.45, 0.5), NOISE, 5.0), segments=40)
    return mb


_ROOM_LIGHT = Lighting(
    sun_irradiance=(0.0, 0.0, 0.0),
    sky_zenith=(0.0, 0.0, 0.0),
    sky_horizon=(0.0, 0.0, 0.0),
    sky_ground=(0.0, 0.0, 0.0),
    light_corner=(-0.5, _CEIL - 0.01, -0.5),
    light_u=(1.0, 0.0, 0.0),
    light_v=(0.0, 0.0, 1.0),
    light_radiance=(9.0, 8.6, 8.0),
)


def _make_scenes() -> dict[str, Scene]:
    s = {}
    s["occlusion"] = Scene(
        name="occlusion",
        description="Textured boxes and spheres at several depths partly occluding each other on a "
        "checker ground, with a tiled wall 15 m away; sun and sky.",
        frames=1,
        fps=24.0,
        suggested_rig=_planar_rig((0.0, 0.0, 3.0)),
        depth_range=(0.7, 17.0),
        default_view=Pose.look_at((0.0, 0.0, 3.0), (0.0, 0.0, 0.0)),
        lighting=Lighting(),
        build=_build_occlusion,
    )
    s["plane"] = Scene(
        name="plane",
        description="One fronto-parallel plane at z = 0 (facing +z) with a band-limited colour texture, "
        "2 m in front of the rig; sun and sky, no occluders.",
        frames=1,
        fps=24.0,
        suggested_rig=_planar_rig((0.0, 0.0, 2.0)),
        depth_range=(1.8, 2.2),
        default_view=Pose.look_at((0.0, 0.0, 2.0), (0.0, 0.0, 0.0)),
        lighting=Lighting(sun_direction=(0.3, 0.5, 0.8)),
        build=_build_plane,
        plane_distance=2.0,
    )
    s["animated"] = Scene(
        name="animated",
        description="48 frames at 24 fps: a box slides left to right in front while a sphere behind it "
        "squashes and cycles its hue; checker ground, striped back wall.",
        frames=_ANIM_FRAMES,
        fps=24.0,
        suggested_rig=_planar_rig((0.0, 0.0, 3.0)),
        depth_range=(0.7, 8.0),
        default_view=Pose.look_at((0.0, 0.0, 3.0), (0.0, 0.0, 0.0)),
        lighting=Lighting(),
        build=_build_animated,
        loop_blend=_ANIM_FRAMES // 8,  # the box slides one way: its last eighth fades into frame 0
    )
    s["object"] = Scene(
        name="object",
        description="A small textured statue (pedestal, body, head, arms) within 0.6 m of the origin "
        "under sun and sky, for an inward-facing sphere rig.",
        frames=1,
        fps=24.0,
        suggested_rig=_sphere_rig("in", 2.0, res=64, fov=50.0),
        depth_range=(1.3, 2.7),
        default_view=Pose.look_at(np.array([1.0, 0.7, 1.6]) * (2.0 / np.linalg.norm([1.0, 0.7, 1.6])), (0.0, 0.0, 0.0)),
        lighting=Lighting(sun_direction=(0.45, 0.8, 0.4)),
        build=_build_object,
    )
    s["room"] = Scene(
        name="room",
        description="A closed 4 m x 4 m x 2.8 m room with distinct wall textures, a table, a cabinet, a "
        "column and spheres, lit by a ceiling panel light; for an outward-facing sphere rig.",
        frames=1,
        fps=24.0,
        suggested_rig=_sphere_rig("out", 0.3, res=64, fov=70.0),
        depth_range=(0.4, 3.8),
        default_view=Pose.look_at((-0.3, 0.1, 0.3), (1.0, -0.4, -1.2)),
        lighting=_ROOM_LIGHT,
        build=_build_room,
    )
    return s


_SCENES = _make_scenes()


def names() -> list[str]:
    """Names of the built-in scenes; the first is the default."""
    return list(_SCENES)


def get(name: str) -> Scene:
    """The built-in scene called ``name``."""
    if not isinstance(name, str) or name not in _SCENES:
        raise Error(f"scene: unknown scene {name!r}; known scenes: {', '.join(_SCENES)}")
    return _SCENES[name]


# --------------------------------------------------------------------------------------
# Rendering
# --------------------------------------------------------------------------------------
_LOAD_LOCK = threading.Lock()
_LOADED: set = set()


def _ensure_loaded(device: str = "cpu"):
    if device not in _LOADED:
        with _LOAD_LOCK:
            if device not in _LOADED:
                warp_init.init(device)  # quietly where there is no GPU driver (lfplay.warp_init)
                kernel_cache.notice(device, "path tracer", names=("pathtrace",))
                wp.load_module(pathtrace, device=device)
                _LOADED.add(device)


def _int_arg(name: str, v, lo: int, hi: int | None = None) -> int:
    if isinstance(v, bool) or not isinstance(v, (int, np.integer)):
        raise Error(f"{name}: expected an integer, got {v!r}")
    v = int(v)
    if v < lo or (hi is not None and v > hi):
        rng = f">= {lo}" if hi is None else f"in [{lo}, {hi}]"
        raise Error(f"{name}: expected an integer {rng}, got {v}")
    return v


def _vec3(v) -> wp.vec3:
    return wp.vec3(*[float(x) for x in v])


def lights_struct(lt: Lighting):
    """The kernels' :class:`pathtrace.Lights` for a :class:`Lighting` (sun direction normalised)."""
    sun = np.asarray(lt.sun_direction, np.float64)
    sun = sun / np.linalg.norm(sun)
    out = pathtrace.Lights()
    out.sun_dir = _vec3(sun)
    out.sun_irradiance = _vec3(lt.sun_irradiance)
    out.sky_zenith, out.sky_horizon, out.sky_ground = _vec3(lt.sky_zenith), _vec3(lt.sky_horizon), _vec3(lt.sky_ground)
    out.light_corner, out.light_u, out.light_v = _vec3(lt.light_corner), _vec3(lt.light_u), _vec3(lt.light_v)
    out.light_radiance = _vec3(lt.light_radiance)
    return out


def sampling_struct(spp: int, bounces: int, seed: int, clamp: float, range_depth: int = 0):
    """The kernels' :class:`pathtrace.Sampling` (the seed folded to 31 bits)."""
    smp = pathtrace.Sampling()
    smp.spp, smp.bounces, smp.seed = int(spp), int(bounces), int(seed) & 0x7FFFFFFF
    smp.clamp_indirect, smp.range_depth = float(clamp), int(range_depth)
    return smp


def render(
    scene: Scene,
    camera: Camera,
    spp: int = 64,
    frame: int = 0,
    seed: int = 0,
    bounces: int = 3,
    threads: int | None = None,
    depth_kind: str = "z",
    clamp_indirect: float = 4.0,
    device: str | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Path-trace ``scene`` (at ``frame``) through ``camera``.

    Args:
        scene: a :class:`Scene` (or a built-in scene name).
        camera: a :class:`lfplay.geometry.camera.Camera`.
        spp: samples per pixel, >= 1.
        frame: frame index in [0, scene.frames).
        seed: any non-negative integer; the same arguments give the same image bit for bit.
        bounces: maximum indirect bounces, in [0, 16] (0 = direct light only).
        threads: row bands rendered concurrently (default: lfplay.parallel.default_threads()).
        depth_kind: "z" (distance along the camera's -z axis) or "range" (along the ray).
        clamp_indirect: per-sample clamp on indirect radiance (linear), > 0.
        device: "cpu" (default), "cuda", "cuda:N" or "auto" (``lfplay.device.resolve``).

    Returns:
        rgb: (H, W, 3) float32, sRGB-encoded, in [0, 1].
        depth: (H, W) float32 metres, ``inf`` where the pixel-centre ray hits nothing.
    """
    if isinstance(scene, str):
        scene = get(scene)
    if not isinstance(scene, Scene):
        raise Error(f"scene: expected a Scene or a scene name, got {type(scene).__name__}")
    if not isinstance(camera, Camera):
        raise Error(f"camera: expected an lfplay.geometry.camera.Camera, got {type(camera).__name__}")
    spp = _int_arg("spp", spp, 1, 1 << 20)
    frame = _int_arg("frame", frame, 0, scene.frames - 1)
    seed = _int_arg("seed", seed, 0)
    bounces = _int_arg("bounces", bounces, 0, 16)
    if threads is not None:
        threads = _int_arg("threads", threads, 1, 256)
    if depth_kind not in ("z", "range"):
        raise Error(f"depth_kind: expected 'z' or 'range', got {depth_kind!r}")
    try:
        clamp = float(clamp_indirect)
    except (TypeError, ValueError):
        raise Error(f"clamp_indirect: expected a positive number, got {clamp_indirect!r}") from None
    if not (clamp > 0):
        raise Error(f"clamp_indirect: expected a positive number, got {clamp_indirect!r}")

    device = resolve_device(device)
    _ensure_loaded(device)
    g = scene.geometry(frame, device)
    k = camera.intrinsics
    H, W = k.height, k.width
    lt = scene.lighting
    rgb = wp.empty((H, W), dtype=wp.vec3, device=device)
    depth = wp.empty((H, W), dtype=wp.float32, device=device)
    geo, mat = g.structs()
    lights = lights_struct(lt)
    cam = pathtrace.PinholeCamera()
    cam.pos = _vec3(camera.pose.position)
    cam.rot = wp.mat33(*[float(x) for x in camera.pose.rotation.reshape(-1)])
    cam.k = wp.vec4(float(k.fx), float(k.fy), float(k.cx), float(k.cy))
    smp = sampling_struct(spp, bounces, seed, clamp, 1 if depth_kind == "range" else 0)

    # on a GPU one launch covers the frame (r0 = 0, stride 1)
    n_threads = min(H, default_threads() if threads is None else threads) if device == "cpu" else 1

    def band(a: int, b: int):
        # Interleaved rows (a, a + n, a + 2n, ...) so that bands take about the same time.
        for r0 in range(a, b):
            rows = (H - r0 + n_threads - 1) // n_threads
            wp.launch(
                pathtrace.render_band,
                dim=(rows, W),
                inputs=[geo, mat, lights, cam, smp, r0, n_threads],
                outputs=[rgb, depth],
                device=device,
            )

    run_bands(band, n_threads, n_threads)
    out_rgb = np.ascontiguousarray(rgb.numpy().reshape(H, W, 3), dtype=np.float32)
    out_d = np.ascontiguousarray(depth.numpy(), dtype=np.float32)
    out_d[~(out_d > 0)] = np.inf
    np.clip(out_rgb, 0.0, 1.0, out=out_rgb)
    return out_rgb, out_d
