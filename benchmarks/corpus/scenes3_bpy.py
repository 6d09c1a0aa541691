"""The third held-out group of lfplay's Blender corpus (``held-out-3``), built with bpy.

Run headless like ``scenes_bpy.py`` (same helpers, same command line)::

    blender -b --factory-startup --python benchmarks/corpus/scenes3_bpy.py -- --scene NAME --save OUT.blend

Made after every playback change so far, to look nothing like the ten before it (all daylit
under a sky): ``night_market`` is a street market at night, lit by its own lamps. Strings of
small bulbs and emissive neon lettering far brighter than 1.0 (clipped in the capture's 8-bit
colour), glass bottles and a glass lantern that refract what lies behind them (transmission
bounces on: the colour there comes from behind the depth Cycles reports), a wet glossy street
that mirrors the lights (view-dependent colour), thin awning poles and hanging cables, a
dark sky with no clouds, lit windows 30-60 m off. Planar 5x5 rig at 1.5 m height.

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
    bsdf.inputs["IOR"].default_value = 1.45
    return m


def night_market():
    """Night street market: bulb strings, neon signs, glass bottles and lantern, wet street."""
    rng = random.Random(23)
    sc = bpy.context.scene
    sc.cycles.transmission_bounces = 4
    sc.cycles.max_bounces = 6
    sky(zenith=(0.004, 0.006, 0.02), horizon=(0.03, 0.025, 0.05), clouds=0.0, strength=1.0)
    # wet street: dark, glossy, a faint noise in its roughness through the colour
    plane("street", (0, 40, 0), (60, 100), material("street", (0.04, 0.04, 0.05), "noise", 3.0, 0.08,
                                                    color2=(0.01, 0.01, 0.012)))
    # stalls left and right: counters, awnings on thin poles
    wood = material("counter", (0.35, 0.2, 0.1), "wave", 6.0, 0.6, color2=(0.15, 0.08, 0.04))
    cloth = [material(f"awning_{i}", c, "stripes", 4.0, 0.9, color2=(0.9, 0.9, 0.85))
             for i, c in enumerate([(0.7, 0.05, 0.05), (0.05, 0.3, 0.6), (0.1, 0.5, 0.15)])]
    pole = material("pole", (0.6, 0.6, 0.62), rough=0.3, metal=1.0)
    for side in (-1, 1):
        for q in range(5):
            y = 2.0 + 3.2 * q
            x0 = side * 1.4
            x1 = side * 3.0
            lo, hi = (min(x0, x1), max(x0, x1))
            box(f"counter_{side}_{q}", (lo, y, 0.0), (hi, y + 2.4, 0.9), wood)
            box(f"awning_{side}_{q}", (lo - 0.1, y - 0.1, 2.2), (hi + 0.1, y + 2.5, 2.25), cloth[(q + side) % 3])
            for yy in (y, y + 2.4):
                cylinder(f"pole_{side}_{q}_{yy:.1f}", (x0, yy, 0), (x0, yy, 2.2), 0.018, pole, 8)
            # bottles on the counter, some glass (refraction), some coloured glass
            for b in range(6):
                bx = x0 + side * (0.15 + 0.12 * rng.random())
                by = y + 0.2 + 0.36 * b + rng.uniform(-0.05, 0.05)
                col = [(0.9, 0.95, 1.0), (0.2, 0.7, 0.3), (0.8, 0.5, 0.1)][b % 3]
                g = glass(f"bottle_{side}_{q}_{b}", col)
                cylinder(f"bottle_{side}_{q}_{b}", (bx, by, 0.9), (bx, by, 1.15), 0.035, g, 12)
                cylinder(f"neck_{side}_{q}_{b}", (bx, by, 1.15), (bx, by, 1.25), 0.012, g, 8)
    # strings of bulbs across the street (cables 2 mm, bulbs emissive, far brighter than 1)
    cable = material("cable", (0.02, 0.02, 0.02), rough=0.6)
    warm = material("bulb", (1.0, 0.75, 0.35), emission=12.0)
    for r in range(6):
        y = 1.5 + 3.0 * r
        z = 2.6 + 0.1 * r
        cylinder(f"cable_{r}", (-3.0, y, z), (3.0, y + 0.5, z), 0.002, cable, 6)
        for m in range(13):
            f = m / 12.0
            sag = 0.25 * (1.0 - (2.0 * f - 1.0) ** 2)
            sphere(f"bulb_{r}_{m}", (-3.0 + 6.0 * f, y + 0.5 * f, z - sag - 0.04), 0.025, warm, 2)
    # neon signs: emissive lettering, thin tube frames
    neon = [material("neon_pink", (1.0, 0.1, 0.6), emission=8.0), material("neon_cyan", (0.1, 0.9, 1.0), emission=8.0)]
    text("sign_noodles", "NOODLES", (-2.2, 8.0, 2.4), 0.35, neon[0], extrude=0.01)
    text("sign_open", "OPEN 24H", (1.6, 12.5, 2.45), 0.3, neon[1], extrude=0.01)
    text("price", "3.50", (-1.5, 2.5, 1.0), 0.12, material("chalk", (0.9, 0.9, 0.85), rough=0.9))
    # a glass lantern near the rig (refraction of the bulbs behind it) on a chrome stand
    cylinder("lantern_stand", (0.55, 1.6, 0.0), (0.55, 1.6, 1.1), 0.012, pole, 8)
    sphere("lantern", (0.55, 1.6, 1.25), 0.14, glass("lantern_glass", (1.0, 0.97, 0.9), 0.05), 3)
    sphere("lantern_core", (0.55, 1.6, 1.25), 0.03, material("core", (1.0, 0.6, 0.2), emission=20.0), 2)
    # far buildings with lit windows, 30-60 m
    facade = material("facade", (0.05, 0.05, 0.06), "noise", 0.5, 0.8)
    lit = material("window", (1.0, 0.85, 0.55), emission=3.0)
    for k in range(7):
        x = -24 + 8 * k
        y = 30 + 30 * rng.random()
        h = 10 + 20 * rng.random()
        box(f"block_{k}", (x, y, 0), (x + 6.5, y + 6, h), facade)
        for wz in range(int(h // 3)):
            for wx in range(3):
                if rng.random() < 0.45:
                    box(f"win_{k}_{wz}_{wx}", (x + 0.7 + 2.0 * wx, y - 0.02, 1.5 + 3 * wz),
                        (x + 1.6 + 2.0 * wx, y - 0.01, 2.7 + 3 * wz), lit)
    # a few point lights so the stalls are lit (bulb emission alone is noisy at 32 spp)
    for r in range(3):
        d = bpy.data.lights.new(f"lamp_{r}", type="POINT")
        d.energy = 60.0
        d.shadow_soft_size = 0.1
        ob = S.link(bpy.data.objects.new(f"lamp_{r}", d))
        ob.location = (rng.uniform(-1, 1), 2.0 + 5.0 * r, 2.4)


SCENES = {f.__name__: f for f in (night_market,)}


if __name__ == "__main__":
    S.SCENES.update(SCENES)
    S.main(sys.argv[sys.argv.index("--") + 1:] if "--" in sys.argv else [])
