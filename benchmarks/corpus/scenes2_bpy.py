"""The second held-out pair of lfplay's Blender corpus (``held-out-2``), built with bpy.

Run headless like ``scenes_bpy.py`` (same helpers, same command line)::

    blender -b --factory-startup --python benchmarks/corpus/scenes2_bpy.py -- --scene NAME --save OUT.blend

These two scenes were made after the playback method was settled on the six tuning scenes,
as a held-out check nobody looked at while tuning: ``rail_yard`` (planar 5x5) and
``tea_table`` (sphere of 60 facing in, objects on a ground plane that runs far past the
rig). They live in their own file so that ``scenes_bpy.py``, whose bytes are in the cache
key of the first eight scenes, stays unchanged and their cached builds stay valid.

Same rules as ``scenes_bpy.py``: primitives, meshes from point lists, text in Blender's
built-in font, procedural textures only, a structured world sky, glossy and thin objects,
fine textures, a depth range of 1:50 or more from the rig, ``random.Random(seed)``.
Blender axes: z up; the planar rig looks along +y from near y = 0.
"""

from __future__ import annotations

import math
import os
import random
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import scenes_bpy as S  # noqa: E402 - the shared helpers (Blender's Python, not the lfplay package)
from scenes_bpy import box, cylinder, leaves, grass, material, mesh_object, plane, sky, sphere, sun, text, torus  # noqa: E402


def _node(mat, kind):
    return next(n for n in mat.node_tree.nodes if n.type == kind)


def layered(name, color, color2, scale, rough=0.9):
    """Sediment bands: the wave texture's stripes turned horizontal (along Blender's z)."""
    m = material(name, color, "stripes", scale, rough, color2=color2)
    w = _node(m, "TEX_WAVE")
    w.bands_direction = "Z"
    w.inputs["Distortion"].default_value = 2.0
    return m


def tiles(name, color, color2, grout, size, rough=0.5, scale=1.0):
    """Square tiles of ``size`` (object units / scale) in a plain grid, with grout lines."""
    m = material(name, color, "brick", scale, rough, color2=color2, mortar=grout)
    b = _node(m, "TEX_BRICK")
    b.offset = 0.0
    b.inputs["Brick Width"].default_value = size
    b.inputs["Row Height"].default_value = size
    b.inputs["Mortar Size"].default_value = 0.06 * size
    return m


def rock_face(name, x0, y_range, height, rng, mat, step=1.0, depth=1.6, facing=1):
    """A jagged cliff: a vertical height field in (y, z) whose x wanders by up to ``depth``."""
    ys = [y_range[0] + i * step for i in range(int((y_range[1] - y_range[0]) / step) + 1)]
    zs = [k * step for k in range(int(height / step) + 1)]
    verts = []
    for y in ys:
        for z in zs:
            verts.append((x0 - facing * (depth * rng.random() + 0.3 * depth * math.sin(0.31 * y + 0.7 * z)), y, z))
    nz = len(zs)
    faces = [(i * nz + k, i * nz + k + 1, (i + 1) * nz + k + 1, (i + 1) * nz + k)
             for i in range(len(ys) - 1) for k in range(nz - 1)]
    return mesh_object(name, verts, faces, mat)


# ----------------------------------------------------------------------------- scenes


def rail_yard():
    """Held out (second pair), planar: a railway yard in a canyon. Two tracks run away from
    the rig (steel rails, timber sleepers, weeds in the ballast), catenary masts with 12 mm
    contact wires, messenger wires and droppers overhead, a chrome tank wagon with lettering,
    a yard sign 2.6 m from the rig, a kilometre post, a station board at 30 m, a jagged rock
    wall (voronoi) on the left, banded mesas at 80-150 m; desert sky. Rig at (0, 0, 1.6)."""
    rng = random.Random(21)
    sky(zenith=(0.12, 0.32, 0.78), horizon=(0.95, 0.78, 0.55), clouds=0.55, cloud_scale=5.0)
    sun((-0.35, 0.55, -0.55), 3.5)
    plane("ballast", (0, 100, 0), (420, 420), material("ballast", (0.36, 0.32, 0.29), "noise", 25.0, 0.95,
                                                       color2=(0.15, 0.13, 0.12)))
    sleeper = material("sleeper", (0.32, 0.22, 0.14), "wave", 14.0, 0.85, color2=(0.14, 0.09, 0.05))
    steel = material("rail", (0.75, 0.74, 0.72), rough=0.18, metal=1.0)
    for t, xc in (("a", 0.0), ("b", 3.6)):
        for j in range(95):
            y = 0.4 + 0.65 * j
            box(f"sleeper_{t}_{j}", (xc - 1.3, y, 0), (xc + 1.3, y + 0.24, 0.14), sleeper)
        for s in (-1, 1):
            x = xc + s * 0.72
            box(f"rail_{t}_{s}", (x - 0.035, 0.2, 0.14), (x + 0.035, 190, 0.3), steel)
    weed = material("weed", (0.35, 0.42, 0.12), rough=0.6)
    grass("weeds", (-2.4, 5.5), (2.0, 18), 900, 0.22, weed, rng)
    sage = material("sage", (0.35, 0.4, 0.25), "voronoi", 12.0, 0.7, color2=(0.15, 0.18, 0.1))
    shrubs = [(rng.uniform(-5.5, -2.0), rng.uniform(6, 45), 0.3) for _ in range(9)]
    shrubs += [(rng.uniform(6.0, 14.0), rng.uniform(8, 60), 0.3) for _ in range(9)]
    leaves("shrubs", shrubs, 90, 0.35, 0.08, sage, rng)
    # catenary: masts on the left, a cantilever over both tracks, wires to the far end
    mast = material("mast", (0.3, 0.32, 0.3), rough=0.35, metal=0.8)
    wire = material("wire", (0.55, 0.35, 0.2), rough=0.25, metal=1.0)
    white = material("paint", (0.7, 0.7, 0.68), rough=0.5)  # a board in full sun stays below white
    ink = material("ink", (0.02, 0.02, 0.02), rough=0.6)
    for i, y in enumerate(range(4, 150, 12)):
        cylinder(f"mast_{i}", (-1.9, y, 0), (-1.9, y, 7.2), 0.09, mast, 10)
        cylinder(f"arm_{i}", (-1.9, y, 6.7), (4.3, y, 6.7), 0.03, mast, 8)
        cylinder(f"brace_{i}", (-1.9, y, 5.6), (4.0, y, 6.7), 0.018, mast, 8)
        box(f"mplate_{i}", (-2.05, y - 0.1, 2.2), (-1.75, y - 0.09, 2.45), white)
        text(f"mnum_{i}", f"M{14 + i}", (-1.9, y - 0.101, 2.27), 0.12, ink)
    for xc in (0.0, 3.6):
        cylinder(f"contact_{xc}", (xc + 0.2, 0.5, 5.6), (xc - 0.2, 150, 5.6), 0.006, wire, 6)
        cylinder(f"messenger_{xc}", (xc, 0.5, 6.6), (xc, 150, 6.6), 0.005, wire, 6)
        for k in range(30):
            y = 1.0 + 2.0 * k
            x = xc + 0.2 - 0.4 * (y - 0.5) / 149.5
            cylinder(f"dropper_{xc}_{k}", (x, y, 5.6), (xc, y, 6.6), 0.0025, wire, 5)
    # the tank wagon on track b
    chrome = material("tank", (0.86, 0.86, 0.88), rough=0.12, metal=1.0)
    cylinder("tank", (3.6, 8.0, 2.3), (3.6, 18.0, 2.3), 1.25, chrome, 40)
    for y in (8.0, 18.0):
        ob = sphere(f"tank_end_{y}", (3.6, y, 2.3), 1.25, chrome, 4)
        ob.scale = (1.0, 0.3, 1.0)
    frame = material("underframe", (0.08, 0.08, 0.09), rough=0.5, metal=0.4)
    box("underframe", (2.5, 7.4, 0.75), (4.7, 18.6, 1.05), frame)
    wheel = material("wheel", (0.25, 0.22, 0.2), rough=0.35, metal=0.9)
    for y in (9.0, 10.7, 15.3, 17.0):
        for s in (-1, 1):
            cylinder(f"wheel_{y}_{s}", (3.6 + s * 0.66, y, 0.75), (3.6 + s * 0.78, y, 0.75), 0.45, wheel, 20)
    box("dome", (3.3, 12.7, 3.4), (3.9, 13.3, 3.75), chrome)
    cylinder("rail_top_l", (3.0, 9.0, 3.65), (3.0, 17.0, 3.65), 0.015, frame, 6)
    cylinder("rail_top_r", (4.2, 9.0, 3.65), (4.2, 17.0, 3.65), 0.015, frame, 6)
    box("endplate", (3.0, 7.38, 0.78), (4.2, 7.4, 1.02), white)
    text("wagon_no", "GATX 11 507", (3.6, 7.37, 0.83), 0.14, ink)
    red = material("hazard", (0.75, 0.08, 0.05), rough=0.4)
    text("side_1", "CORROSIVE 1830", (2.3, 12.5, 2.15), 0.32, red, rot=(math.pi / 2, 0, -math.pi / 2))
    text("side_2", "CAPY 80000 LB  LT WT 34600", (2.32, 13.0, 1.6), 0.14, ink, rot=(math.pi / 2, 0, -math.pi / 2))
    # signs: the yard sign next to the rig, a kilometre post, the station board at 30 m
    cylinder("signpost", (-0.95, 2.6, 0), (-0.95, 2.6, 2.1), 0.03, mast, 8)
    box("signboard", (-1.22, 2.58, 1.45), (-0.68, 2.6, 1.85), white)
    text("sign_1", "YARD 7", (-0.95, 2.575, 1.67), 0.11, ink)
    text("sign_2", "max 15 km/h", (-0.95, 2.575, 1.51), 0.065, red)
    yellow = material("yellow", (0.9, 0.75, 0.1), rough=0.45)
    cylinder("kmpost", (0.85, 3.3, 0), (0.85, 3.3, 0.95), 0.025, mast, 8)
    box("kmboard", (0.66, 3.28, 0.7), (1.04, 3.3, 0.95), yellow)
    text("km", "km 112.4", (0.85, 3.275, 0.79), 0.07, ink)
    for x in (-4.8, -2.8):
        cylinder(f"station_leg_{x}", (x, 30, 0), (x, 30, 3.4), 0.05, mast, 8)
    box("station_board", (-5.2, 29.95, 2.6), (-2.4, 30.0, 3.4), white)
    text("station", "MESA JUNCTION", (-3.8, 29.94, 2.85), 0.32, ink)
    # the canyon: a rock wall on the left and mesas far off
    rock = material("rock", (0.62, 0.38, 0.24), "voronoi", 1.5, 0.9, color2=(0.3, 0.16, 0.09))
    rock_face("rock_wall", -7.0, (2.0, 90.0), 16.0, rng, rock, step=1.0)
    for i, (x, y, r, h) in enumerate([(-70, 95, 22, 18), (-25, 140, 18, 24), (25, 115, 25, 14), (65, 150, 20, 26),
                                      (95, 85, 15, 12)]):
        cylinder(f"mesa_{i}", (x, y, 0), (x, y, h), r, layered(f"mesa_{i}", (0.75, 0.45, 0.28), (0.5, 0.25, 0.15),
                                                                0.25 + 0.03 * i), 9)
        cylinder(f"mesa_cap_{i}", (x, y, h), (x, y, h + 1.5), r * 0.9, rock, 9)


def _strip(verts, faces, pts, width):
    """A thin ribbon (one quad per segment) along ``pts``, ``width`` across in x-y."""
    i0 = len(verts)
    for k, (x, y, z) in enumerate(pts):
        if k + 1 < len(pts):
            dx, dy = pts[k + 1][0] - x, pts[k + 1][1] - y
        l = math.hypot(dx, dy) or 1.0
        w = width * (1.0 - k / len(pts))
        verts += [(x - w * dy / l, y + w * dx / l, z), (x + w * dy / l, y - w * dx / l, z)]
    for k in range(len(pts) - 1):
        a = i0 + 2 * k
        faces.append((a, a + 1, a + 3, a + 2))


def tea_table():
    """Held out (second pair), sphere facing in: a tea table on a terrace of square terracotta
    tiles that runs 150 m past the rig. A glossy celadon teapot, porcelain cups on saucers, a
    chrome spoon, a chessboard with glossy pieces, two books (titles on spines and cover), a
    potted plant with thin arching leaves and stalks, a bicycle wheel with 24 thin spokes
    leaning on the table, a string of lights on thin poles at 3 m; trees 18-30 m, a white
    wall with arches at 38 m; evening sky. Centre (0, 0, 0.5)."""
    rng = random.Random(22)
    sky(zenith=(0.22, 0.3, 0.62), horizon=(0.98, 0.72, 0.5), clouds=0.85, cloud_scale=2.2)
    sun((-0.55, -0.35, -0.5), 3.0)
    plane("terrace", (0, 0, 0), (300, 300), tiles("terracotta", (0.62, 0.3, 0.17), (0.5, 0.22, 0.12),
                                                  (0.55, 0.55, 0.52), 0.3, rough=0.7))
    # the low table
    lacquer = material("lacquer", (0.45, 0.08, 0.05), "wave", 9.0, 0.12, color2=(0.25, 0.04, 0.02))
    box("tabletop", (-0.55, -0.38, 0.40), (0.55, 0.38, 0.44), lacquer)
    for i, (x, y) in enumerate([(-0.5, -0.33), (0.5, -0.33), (-0.5, 0.33), (0.5, 0.33)]):
        cylinder(f"leg_{i}", (x, y, 0), (x, y, 0.40), 0.022, lacquer, 10)
    top = 0.44
    # teapot and cups
    celadon = material("celadon", (0.38, 0.62, 0.55), rough=0.05)
    body = sphere("teapot", (0.2, 0.12, top + 0.085), 0.11, celadon, 4)
    body.scale = (1.0, 1.0, 0.78)
    sphere("lid", (0.2, 0.12, top + 0.175), 0.05, celadon, 3).scale = (1.0, 1.0, 0.45)
    sphere("knob", (0.2, 0.12, top + 0.2), 0.015, celadon, 2)
    cylinder("spout", (0.29, 0.12, top + 0.07), (0.38, 0.12, top + 0.16), 0.014, celadon, 12)
    torus("handle", (0.09, 0.12, top + 0.1), 0.055, 0.01, celadon, rot=(math.pi / 2, 0, 0))
    porcelain = material("porcelain", (0.93, 0.93, 0.9), "stripes", 60.0, 0.08, color2=(0.15, 0.25, 0.65))
    tea = material("tea", (0.35, 0.15, 0.05), rough=0.02)
    for i, (x, y) in enumerate([(0.38, -0.08), (0.05, -0.2), (0.42, 0.28)]):
        cylinder(f"saucer_{i}", (x, y, top), (x, y, top + 0.006), 0.06, porcelain, 24)
        cylinder(f"cup_{i}", (x, y, top + 0.006), (x, y, top + 0.066), 0.035, porcelain, 24)
        cylinder(f"tea_{i}", (x, y, top + 0.066), (x, y, top + 0.067), 0.031, tea, 24)
        torus(f"cup_handle_{i}", (x + 0.042, y, top + 0.036), 0.018, 0.004, porcelain, rot=(math.pi / 2, 0, 0))
    chrome = material("chrome", (0.93, 0.92, 0.9), rough=0.04, metal=1.0)
    cylinder("spoon", (0.22, -0.3, top + 0.004), (0.36, -0.22, top + 0.004), 0.004, chrome, 8)
    sphere("spoon_bowl", (0.37, -0.215, top + 0.006), 0.014, chrome, 2).scale = (1.4, 1.0, 0.3)
    # the chessboard (two meshes of squares) and pieces
    bx, by, sq = -0.42, -0.2, 0.04
    box("chess_frame", (bx - 0.01, by - 0.01, top), (bx + 8 * sq + 0.01, by + 8 * sq + 0.01, top + 0.012),
        material("frame", (0.3, 0.18, 0.08), "wave", 30.0, 0.3))
    for parity, col in ((0, (0.9, 0.85, 0.7)), (1, (0.12, 0.1, 0.08))):
        verts, faces = [], []
        for i in range(8):
            for j in range(8):
                if (i + j) % 2 != parity:
                    continue
                x, y, z = bx + i * sq, by + j * sq, top + 0.0125
                n = len(verts)
                verts += [(x, y, z), (x + sq, y, z), (x + sq, y + sq, z), (x, y + sq, z)]
                faces.append((n, n + 1, n + 2, n + 3))
        mesh_object(f"chess_{parity}", verts, faces, material(f"square_{parity}", col, rough=0.3))
    ivory = material("ivory", (0.92, 0.88, 0.78), rough=0.1)
    ebony = material("ebony", (0.03, 0.03, 0.035), rough=0.06)
    z0 = top + 0.0125
    placed = [(0, 1), (1, 1), (3, 1), (4, 3), (5, 1), (6, 2), (7, 1), (2, 6), (3, 4), (4, 6), (5, 6), (6, 6), (0, 5)]
    for k, (i, j) in enumerate(placed):
        m = ivory if j < 4 else ebony
        x, y = bx + (i + 0.5) * sq, by + (j + 0.5) * sq
        cylinder(f"pawn_{k}", (x, y, z0), (x, y, z0 + 0.03), 0.011, m, 12)
        sphere(f"pawn_head_{k}", (x, y, z0 + 0.036), 0.009, m, 2)
    for k, (i, j, h) in enumerate([(4, 0, 0.075), (3, 7, 0.07), (0, 0, 0.045), (7, 7, 0.045), (2, 2, 0.06)]):
        m = ivory if j < 4 else ebony
        x, y = bx + (i + 0.5) * sq, by + (j + 0.5) * sq
        cylinder(f"piece_{k}", (x, y, z0), (x, y, z0 + h), 0.013, m, 14)
        if h > 0.065:  # king / queen: a thin cross or a crown
            box(f"cross_v_{k}", (x - 0.002, y - 0.002, z0 + h), (x + 0.002, y + 0.002, z0 + h + 0.022), m)
            box(f"cross_h_{k}", (x - 0.009, y - 0.002, z0 + h + 0.012), (x + 0.009, y + 0.002, z0 + h + 0.016), m)
        elif h < 0.05:  # rooks
            box(f"battlement_{k}", (x - 0.014, y - 0.014, z0 + h), (x + 0.014, y + 0.014, z0 + h + 0.01), m)
        else:
            sphere(f"bishop_{k}", (x, y, z0 + h + 0.008), 0.011, m, 2).scale = (1.0, 1.0, 1.4)
    # two books, titles on the spines (facing -y and +x) and on the top cover
    pages = material("pages", (0.92, 0.9, 0.82), "stripes", 400.0, 0.8, color2=(0.75, 0.72, 0.65))
    gilt = material("gilt", (0.95, 0.78, 0.35), rough=0.25, metal=1.0)
    for k, (col, z, title, cover) in enumerate([((0.08, 0.15, 0.4), top, "LIGHT FIELDS", "Held Out II"),
                                                ((0.45, 0.05, 0.08), top + 0.035, "SEED 2017", "chapter 7.6")]):
        x0, y0 = -0.08 - 0.02 * k, 0.08 + 0.015 * k
        box(f"cover_{k}", (x0, y0, z), (x0 + 0.24, y0 + 0.17, z + 0.035), material(f"cover_{k}", col, rough=0.35))
        box(f"pages_{k}", (x0 + 0.005, y0 + 0.168, z + 0.004), (x0 + 0.235, y0 + 0.172, z + 0.031), pages)
        text(f"spine_{k}", title, (x0 + 0.12, y0 - 0.001, z + 0.011), 0.018, gilt)
        text(f"cover_t_{k}", cover, (x0 + 0.12, y0 + 0.09, z + 0.0352), 0.022, gilt, rot=(0, 0, 0))
    # a potted plant on the terrace: long arching leaves and thin stalks with small leaves
    px, py = 0.82, 0.42
    cylinder("pot", (px, py, 0), (px, py, 0.24), 0.13, material("pot", (0.2, 0.35, 0.55), "stripes", 35.0, 0.1,
                                                                 color2=(0.9, 0.9, 0.85)), 28)
    cylinder("soil", (px, py, 0.24), (px, py, 0.241), 0.12, material("soil", (0.12, 0.08, 0.05), "noise", 80.0, 0.95))
    verts, faces = [], []
    for _ in range(70):
        a, l = rng.uniform(0, math.tau), rng.uniform(0.25, 0.45)
        rise, w = rng.uniform(0.6, 1.2), rng.uniform(0.006, 0.011)
        pts = []
        for k in range(7):
            t = k / 6
            r = l * t
            z = 0.26 + l * (rise * t - 1.3 * t * t)
            pts.append((px + r * math.cos(a), py + r * math.sin(a), max(z, 0.004)))
        _strip(verts, faces, pts, w)
    mesh_object("plant_leaves", verts, faces, material("leaf", (0.2, 0.5, 0.12), "stripes", 150.0, 0.35,
                                                       color2=(0.7, 0.8, 0.4)))
    stalk = material("stalk", (0.25, 0.35, 0.1), rough=0.5)
    tips = []
    for i in range(6):
        a = i / 6 * math.tau + 0.4
        mid = (px + 0.05 * math.cos(a), py + 0.05 * math.sin(a), 0.45 + 0.05 * i)
        tip = (px + 0.14 * math.cos(a), py + 0.14 * math.sin(a), 0.62 + 0.04 * i)
        cylinder(f"stalk_a_{i}", (px, py, 0.24), mid, 0.0025, stalk, 6)
        cylinder(f"stalk_b_{i}", mid, tip, 0.002, stalk, 6)
        tips.append(tip)
    leaves("plant_tips", tips, 25, 0.03, 0.015, material("tipleaf", (0.3, 0.55, 0.15), rough=0.5), rng)
    # a bicycle wheel leaning on the table's -x end
    cx, cy, cz, rr = -0.66, 0.1, 0.37, 0.33
    tilt = 0.25  # lean towards the table: the wheel's axis is (cos, 0, -sin) of it
    torus("rim", (cx, cy, cz), rr, 0.011, chrome, rot=(0, math.pi / 2 + tilt, 0))
    torus("tyre", (cx, cy, cz), rr + 0.018, 0.017, material("tyre", (0.03, 0.03, 0.03), rough=0.7),
          rot=(0, math.pi / 2 + tilt, 0))
    ct, st = math.cos(tilt), math.sin(tilt)
    for s in range(24):
        a = s / 24 * math.tau
        # in the wheel's plane (y, z), then leant by tilt about y
        dy, dz = rr * math.cos(a), rr * math.sin(a)
        end = (cx + dz * st, cy + dy, cz + dz * ct)
        hub = (cx + 0.03 * (1 if s % 2 else -1), cy, cz)
        cylinder(f"spoke_{s}", hub, end, 0.0012, chrome, 4)
    cylinder("hub", (cx - 0.04, cy, cz), (cx + 0.04, cy, cz), 0.018, chrome, 12)
    # a string of lights between two thin poles, 3 m off
    pole = material("pole", (0.1, 0.1, 0.1), rough=0.4, metal=0.6)
    p0, p1 = (-2.6, 2.0, 2.4), (2.4, 2.9, 2.3)
    cylinder("pole_0", (p0[0], p0[1], 0), p0, 0.02, pole, 8)
    cylinder("pole_1", (p1[0], p1[1], 0), p1, 0.02, pole, 8)
    n = 12
    pts = [(p0[0] + (p1[0] - p0[0]) * k / n, p0[1] + (p1[1] - p0[1]) * k / n,
            p0[2] + (p1[2] - p0[2]) * k / n - 0.5 * math.sin(math.pi * k / n)) for k in range(n + 1)]
    bulb = material("bulb", (1.0, 0.8, 0.45), emission=3.0)
    for k in range(n):
        cylinder(f"string_{k}", pts[k], pts[k + 1], 0.003, pole, 5)
        if k:
            sphere(f"bulb_{k}", (pts[k][0], pts[k][1], pts[k][2] - 0.04), 0.025, bulb, 2)
    # far: trees and a white wall with arches
    bark = material("bark", (0.28, 0.2, 0.14), "noise", 6.0, 0.9, color2=(0.12, 0.08, 0.05))
    crown = material("crown", (0.16, 0.38, 0.1), "voronoi", 3.0, 0.6, color2=(0.05, 0.15, 0.03))
    cs = []
    for i in range(11):
        a = i / 11 * math.tau + rng.uniform(-0.15, 0.15)
        r = rng.uniform(18, 30)
        x, y, h = r * math.cos(a), r * math.sin(a), rng.uniform(4, 7)
        cylinder(f"trunk_{i}", (x, y, 0), (x, y, h), 0.22, bark, 10)
        cs.append((x, y, h + 0.8))
    leaves("tree_crowns", cs, 300, 1.5, 0.4, crown, rng)
    ink = material("ink", (0.05, 0.05, 0.06), rough=0.6)
    stucco = material("stucco", (0.9, 0.88, 0.82), "noise", 3.0, 0.8, color2=(0.75, 0.72, 0.66))
    for k in range(9):
        x = -32 + 8 * k
        box(f"pier_{k}", (x, 38, 0), (x + 1.6, 39, 5.0), stucco)
        box(f"lintel_{k}", (x + 1.6, 38, 3.6), (x + 8, 39, 5.0), stucco)
        if k < 8:
            text(f"arch_no_{k}", str(k + 1), (x + 4.8, 37.99, 4.0), 0.7, ink)


SCENES = {f.__name__: f for f in (rail_yard, tea_table)}


if __name__ == "__main__":
    S.SCENES.update(SCENES)  # the same command line (--scene NAME --save OUT.blend) for this pair
    S.main(sys.argv[sys.argv.index("--") + 1:] if "--" in sys.argv else [])
