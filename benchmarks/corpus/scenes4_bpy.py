"""The fourth held-out group of lfplay's Blender corpus (``held-out-4``), built with bpy.

Run headless like ``scenes_bpy.py`` (same helpers, same command line)::

    blender -b --factory-startup --python benchmarks/corpus/scenes4_bpy.py -- --scene NAME --save OUT.blend

Made to hold out the handling of small, very bright lights against the dark, unlike
``night_market`` in its layout and its lights: ``sodium_tunnel`` is a road tunnel lit by two
rows of small sodium lamps in its ceiling (emission far above 1.0, clipped in the capture's
8-bit colour), running off to the tunnel mouth, where a dusk sky and a lit skyline show. Red
tail-lights and amber indicators on two cars, a glass windscreen that refracts the lamps, a
glossy wet road that mirrors them, reflective lane studs, a thin cable tray and an emergency
sign in emissive green text, tiled walls. Planar 5x5 rig at 1.4 m height, in the left lane.

Same rules as ``scenes_bpy.py``: primitives, meshes from point lists, text in Blender's
built-in font, procedural textures only, ``random.Random(seed)``. Blender axes: z up; the
planar rig looks along +y from near y = 0.
"""

from __future__ import annotations

import os
import random
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import scenes_bpy as S  # noqa: E402 - the shared helpers (Blender's Python, not the lfplay package)
from scenes_bpy import box, cylinder, material, plane, sky, sphere, text  # noqa: E402

import bpy  # noqa: E402 - Blender only


def glass(name, color=(0.9, 0.95, 1.0), rough=0.02):
    m = material(name, color, rough=rough)
    bsdf = m.node_tree.nodes["Principled BSDF"]
    bsdf.inputs["Transmission"].default_value = 1.0
    bsdf.inputs["IOR"].default_value = 1.5
    return m


def sodium_tunnel():
    """Road tunnel: rows of sodium lamps, cars with tail-lights, glass, wet road, dusk mouth."""
    rng = random.Random(41)
    sc = bpy.context.scene
    sc.cycles.transmission_bounces = 4
    sc.cycles.max_bounces = 6
    # dusk through the tunnel mouth
    sky(zenith=(0.02, 0.03, 0.09), horizon=(0.35, 0.16, 0.08), clouds=0.0, strength=1.0)
    half, top, length = 4.5, 5.0, 70.0
    road = material("road", (0.03, 0.03, 0.03), "noise", 5.0, 0.1, color2=(0.008, 0.008, 0.009))
    plane("road", (0, length / 2, 0), (2 * half, length), road)
    tiles = material("tiles", (0.55, 0.55, 0.5), "checker", 4.0, 0.25, color2=(0.4, 0.42, 0.4))
    for side in (-1, 1):
        x0 = side * half
        box(f"wall_{side}", (min(x0, x0 + side * 0.3), -2, 0), (max(x0, x0 + side * 0.3), length, top), tiles)
        box(f"kerb_{side}", (min(x0, x0 - side * 0.6), -2, 0), (max(x0, x0 - side * 0.6), length, 0.15),
            material(f"kerb_{side}", (0.3, 0.3, 0.28), rough=0.8))
    box("ceiling", (-half - 0.3, -2, top), (half + 0.3, length, top + 0.3), material("ceiling", (0.2, 0.2, 0.2), rough=0.9))
    # two rows of small sodium lamps in the ceiling, every 3 m
    sodium = material("sodium", (1.0, 0.55, 0.12), emission=25.0)
    housing = material("housing", (0.15, 0.15, 0.15), rough=0.4, metal=1.0)
    for side in (-1, 1):
        x = side * 2.2
        for q in range(22):
            y = 2.0 + 3.0 * q
            box(f"housing_{side}_{q}", (x - 0.12, y - 0.35, top - 0.1), (x + 0.12, y + 0.35, top), housing)
            box(f"lamp_{side}_{q}", (x - 0.05, y - 0.25, top - 0.12), (x + 0.05, y + 0.25, top - 0.1), sodium)
    # cable tray along the left wall, thin hangers
    tray = material("tray", (0.5, 0.5, 0.52), rough=0.3, metal=1.0)
    box("tray", (-half + 0.05, -2, 3.6), (-half + 0.35, length, 3.65), tray)
    for q in range(20):
        y = 1.0 + 3.4 * q
        cylinder(f"hanger_{q}", (-half + 0.3, y, 3.65), (-half + 0.3, y, top), 0.006, tray, 6)
    # lane markings and reflective studs (small, bright in the lamps' light)
    paint = material("paint", (0.85, 0.85, 0.8), rough=0.6)
    stud = material("stud", (1.0, 0.9, 0.6), emission=4.0)
    for q in range(24):
        y = 1.0 + 3.0 * q
        box(f"dash_{q}", (-0.06, y, 0.0), (0.06, y + 1.5, 0.003), paint)
        box(f"stud_{q}", (-0.03, y + 2.2, 0.0), (0.03, y + 2.26, 0.02), stud)
    # two cars: bodies, glass windscreens, red tail-lights, amber indicators
    body = [material("car_0", (0.1, 0.15, 0.4), rough=0.15, metal=0.6),
            material("car_1", (0.55, 0.55, 0.58), rough=0.2, metal=0.8)]
    tail = material("tail", (1.0, 0.05, 0.02), emission=15.0)
    amber = material("amber", (1.0, 0.45, 0.0), emission=15.0)
    tyre = material("tyre", (0.02, 0.02, 0.02), rough=0.8)
    for k, (cx, cy) in enumerate([(2.1, 9.0), (-1.8, 19.0)]):
        box(f"car_{k}", (cx - 0.9, cy, 0.3), (cx + 0.9, cy + 4.2, 1.0), body[k])
        box(f"cabin_{k}", (cx - 0.8, cy + 1.2, 1.0), (cx + 0.8, cy + 3.2, 1.45), body[k])
        box(f"rear_glass_{k}", (cx - 0.7, cy + 1.12, 1.02), (cx + 0.7, cy + 1.2, 1.42), glass(f"glass_{k}", (0.7, 0.75, 0.8)))
        for sx in (-1, 1):
            box(f"tail_{k}_{sx}", (cx + sx * 0.85 - 0.12, cy - 0.02, 0.75), (cx + sx * 0.85 + 0.12, cy, 0.85), tail)
            box(f"ind_{k}_{sx}", (cx + sx * 0.85 - 0.05, cy - 0.02, 0.62), (cx + sx * 0.85 + 0.05, cy, 0.68), amber)
            for wy in (cy + 0.7, cy + 3.5):
                cylinder(f"tyre_{k}_{sx}_{wy:.1f}", (cx + sx * 0.9, wy, 0.3), (cx + sx * 0.75, wy, 0.3), 0.3, tyre, 16)
        text(f"plate_{k}", f"LF {rng.randint(100, 999)}", (cx - 0.25, cy - 0.03, 0.45), 0.1,
             material(f"plate_{k}", (0.9, 0.9, 0.85), rough=0.7))
    # emergency exit sign on the right wall, emissive green, and a glass cabinet under it
    text("exit", "EXIT 200 m", (half - 0.02, 14.0, 2.6), 0.28, material("exit", (0.1, 1.0, 0.3), emission=6.0),
         rot=(1.5708, 0, -1.5708), extrude=0.005)
    box("cabinet", (half - 0.25, 15.0, 0.8), (half - 0.02, 15.8, 1.6), glass("cabinet", (0.9, 0.9, 0.95)))
    sphere("cabinet_light", (half - 0.15, 15.4, 1.2), 0.04, material("cab_light", (1.0, 0.2, 0.1), emission=20.0), 2)
    # the skyline past the tunnel mouth, lit windows 90-140 m
    facade = material("facade", (0.04, 0.04, 0.05), "noise", 0.5, 0.8)
    lit = material("window", (1.0, 0.85, 0.55), emission=4.0)
    for k in range(6):
        x = -30 + 10 * k
        y = length + 20 + 50 * rng.random()
        h = 15 + 25 * rng.random()
        box(f"block_{k}", (x, y, 0), (x + 8, y + 6, h), facade)
        for wz in range(int(h // 3)):
            for wx in range(4):
                if rng.random() < 0.4:
                    box(f"win_{k}_{wz}_{wx}", (x + 0.6 + 1.9 * wx, y - 0.02, 1.5 + 3 * wz),
                        (x + 1.5 + 1.9 * wx, y - 0.01, 2.6 + 3 * wz), lit)
    # the lamps' light on the road and walls (their emission alone is noisy at 32 spp)
    for q in range(4):
        d = bpy.data.lights.new(f"fill_{q}", type="AREA")
        d.energy = 400.0
        d.size = 1.0
        ob = S.link(bpy.data.objects.new(f"fill_{q}", d))
        ob.location = (0.0, 3.0 + 9.0 * q, top - 0.2)


SCENES = {f.__name__: f for f in (sodium_tunnel,)}


if __name__ == "__main__":
    S.SCENES.update(SCENES)
    S.main(sys.argv[sys.argv.index("--") + 1:] if "--" in sys.argv else [])
