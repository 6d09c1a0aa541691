"""Blender corpus scenes for lfplay's benchmark, built procedurally with bpy.

Run headless; writes one .blend that ``rigs/blender_capture.py`` then captures::

    blender -b --factory-startup --python benchmarks/corpus/scenes_bpy.py -- --scene NAME --save OUT.blend

No downloaded assets: every object is a primitive, a mesh made from lists of points, or a
text curve in Blender's built-in font; every texture is a procedural node (brick, checker,
noise, voronoi, wave). Each scene has a world sky (a gradient with noise clouds, so the sky
has structure to reconstruct), glossy objects, thin objects, fine textures and text, and a
depth range of 1:50 or more from its rig. Blender axes: z up; the rigs (in
``benchmarks/corpus/corpus.py``) look along +y from near y = 0. Deterministic: the random
placements use ``random.Random(seed)``.

Scenes: brick_lane, forest_clearing, workbench (planar), statue_court, toy_city (sphere
facing in), plaza (sphere facing out); held out: harbour (planar), atrium (sphere out).
"""

from __future__ import annotations

import argparse
import math
import random
import sys

import bpy  # noqa: E402 - Blender only

# ----------------------------------------------------------------------------- helpers


def reset():
    bpy.ops.wm.read_factory_settings(use_empty=True)
    sc = bpy.context.scene
    sc.render.engine = "CYCLES"
    c = sc.cycles
    c.max_bounces = 4
    c.diffuse_bounces = 2
    c.glossy_bounces = 2
    c.transmission_bounces = 0
    c.transparent_max_bounces = 4
    c.volume_bounces = 0
    c.caustics_reflective = False
    c.caustics_refractive = False
    c.sample_clamp_indirect = 10.0  # fireflies would make the noise floor meaningless
    sc.frame_current = 1
    return sc


def link(obj):
    bpy.context.scene.collection.objects.link(obj)
    return obj


def mesh_object(name, verts, faces, mat=None, smooth=False):
    me = bpy.data.meshes.new(name)
    me.from_pydata(verts, [], faces)
    me.update()
    if smooth:
        for p in me.polygons:
            p.use_smooth = True
    ob = link(bpy.data.objects.new(name, me))
    if mat is not None:
        ob.data.materials.append(mat)
    return ob


def _apply(ob):
    bpy.ops.object.select_all(action="DESELECT")
    ob.select_set(True)
    bpy.context.view_layer.objects.active = ob
    bpy.ops.object.transform_apply(location=False, rotation=True, scale=True)
    return ob


def box(name, lo, hi, mat):
    (x0, y0, z0), (x1, y1, z1) = lo, hi
    v = [(x0, y0, z0), (x1, y0, z0), (x1, y1, z0), (x0, y1, z0), (x0, y0, z1), (x1, y0, z1), (x1, y1, z1), (x0, y1, z1)]
    f = [(0, 3, 2, 1), (4, 5, 6, 7), (0, 1, 5, 4), (1, 2, 6, 5), (2, 3, 7, 6), (3, 0, 4, 7)]
    return mesh_object(name, v, f, mat)


def cylinder(name, base, top, radius, mat, seg=12):
    """A capped cylinder from ``base`` to ``top`` (any direction)."""
    bx, by, bz = base
    dx, dy, dz = top[0] - bx, top[1] - by, top[2] - bz
    length = math.sqrt(dx * dx + dy * dy + dz * dz)
    bpy.ops.mesh.primitive_cylinder_add(vertices=seg, radius=radius, depth=length,
                                        location=(bx + dx / 2, by + dy / 2, bz + dz / 2))
    ob = bpy.context.active_object
    ob.name = name
    # rotate local z onto the direction
    from mathutils import Vector

    ob.rotation_mode = "QUATERNION"
    ob.rotation_quaternion = Vector((0, 0, 1)).rotation_difference(Vector((dx, dy, dz)).normalized())
    _apply(ob)
    ob.data.materials.append(mat)
    return ob


def sphere(name, centre, radius, mat, subdiv=3):
    bpy.ops.mesh.primitive_ico_sphere_add(subdivisions=subdiv, radius=radius, location=centre)
    ob = bpy.context.active_object
    ob.name = name
    for p in ob.data.polygons:
        p.use_smooth = True
    ob.data.materials.append(mat)
    return ob


def torus(name, centre, major, minor, mat, rot=(0, 0, 0)):
    bpy.ops.mesh.primitive_torus_add(major_radius=major, minor_radius=minor, location=centre, rotation=rot,
                                     major_segments=48, minor_segments=16)
    ob = bpy.context.active_object
    ob.name = name
    for p in ob.data.polygons:
        p.use_smooth = True
    _apply(ob)
    ob.data.materials.append(mat)
    return ob


def plane(name, centre, size, mat, rot=(0, 0, 0)):
    bpy.ops.mesh.primitive_plane_add(size=1.0, location=centre, rotation=rot)
    ob = bpy.context.active_object
    ob.name = name
    ob.scale = (size[0], size[1], 1.0)
    _apply(ob)
    ob.data.materials.append(mat)
    return ob


def text(name, body, location, size, mat, rot=(math.pi / 2, 0, 0), extrude=0.0):
    """Text in Blender's built-in font; the default rotation stands it up facing -y (the rigs)."""
    cu = bpy.data.curves.new(name, type="FONT")
    cu.body = body
    cu.size = size
    cu.extrude = extrude
    cu.align_x = "CENTER"
    ob = link(bpy.data.objects.new(name, cu))
    ob.location = location
    ob.rotation_euler = rot
    ob.data.materials.append(mat)
    return ob


def material(name, color=(0.8, 0.8, 0.8), tex=None, scale=1.0, rough=0.5, metal=0.0, color2=None, mortar=None,
             emission=0.0):
    """Principled BSDF with an optional procedural base colour in object coordinates.

    tex: None, "brick", "checker", "noise", "voronoi", "wave", "stripes".
    """
    m = bpy.data.materials.new(name)
    m.use_nodes = True
    nt = m.node_tree
    bsdf = nt.nodes["Principled BSDF"]
    bsdf.inputs["Roughness"].default_value = rough
    bsdf.inputs["Metallic"].default_value = metal
    bsdf.inputs["Base Color"].default_value = (*color, 1.0)
    if emission:
        bsdf.inputs["Emission"].default_value = (*color, 1.0)
        bsdf.inputs["Emission Strength"].default_value = emission
    c2 = color2 or tuple(0.3 * c for c in color)
    if tex is None:
        return m
    tc = nt.nodes.new("ShaderNodeTexCoord")
    mp = nt.nodes.new("ShaderNodeMapping")
    mp.inputs["Scale"].default_value = (scale, scale, scale)
    nt.links.new(tc.outputs["Object"], mp.inputs["Vector"])
    if tex == "brick":
        t = nt.nodes.new("ShaderNodeTexBrick")
        t.inputs["Color1"].default_value = (*color, 1)
        t.inputs["Color2"].default_value = (*c2, 1)
        t.inputs["Mortar"].default_value = (*(mortar or (0.75, 0.72, 0.65)), 1)
        t.inputs["Scale"].default_value = 1.0
        t.inputs["Mortar Size"].default_value = 0.015
        t.inputs["Brick Width"].default_value = 0.25
        t.inputs["Row Height"].default_value = 0.08
        out = t.outputs["Color"]
    elif tex == "checker":
        t = nt.nodes.new("ShaderNodeTexChecker")
        t.inputs["Color1"].default_value = (*color, 1)
        t.inputs["Color2"].default_value = (*c2, 1)
        t.inputs["Scale"].default_value = 1.0
        out = t.outputs["Color"]
    else:
        if tex == "noise":
            t = nt.nodes.new("ShaderNodeTexNoise")
            t.inputs["Scale"].default_value = 1.0
            t.inputs["Detail"].default_value = 8.0
            fac = t.outputs["Fac"]
        elif tex == "voronoi":
            t = nt.nodes.new("ShaderNodeTexVoronoi")
            t.inputs["Scale"].default_value = 1.0
            fac = t.outputs["Distance"]
        elif tex in ("wave", "stripes"):
            t = nt.nodes.new("ShaderNodeTexWave")
            t.inputs["Scale"].default_value = 1.0
            t.inputs["Distortion"].default_value = 4.0 if tex == "wave" else 0.0
            t.inputs["Detail"].default_value = 4.0
            fac = t.outputs["Fac"]
        else:
            raise ValueError(tex)
        ramp = nt.nodes.new("ShaderNodeValToRGB")
        ramp.color_ramp.elements[0].color = (*c2, 1)
        ramp.color_ramp.elements[1].color = (*color, 1)
        nt.links.new(fac, ramp.inputs["Fac"])
        out = ramp.outputs["Color"]
    nt.links.new(mp.outputs["Vector"], t.inputs["Vector"])
    nt.links.new(out, bsdf.inputs["Base Color"])
    return m


def sky(zenith=(0.12, 0.3, 0.75), horizon=(0.75, 0.82, 0.9), clouds=0.6, cloud_scale=3.0, strength=1.0):
    """World: a zenith-horizon gradient with noise clouds (Cycles' depth there is 1e10)."""
    w = bpy.data.worlds.new("sky")
    bpy.context.scene.world = w
    w.use_nodes = True
    nt = w.node_tree
    bg = nt.nodes["Background"]
    bg.inputs["Strength"].default_value = strength
    tc = nt.nodes.new("ShaderNodeTexCoord")
    sep = nt.nodes.new("ShaderNodeSeparateXYZ")
    nt.links.new(tc.outputs["Generated"], sep.inputs["Vector"])
    ramp = nt.nodes.new("ShaderNodeValToRGB")
    ramp.color_ramp.elements[0].position = 0.0
    ramp.color_ramp.elements[0].color = (*horizon, 1)
    ramp.color_ramp.elements[1].position = 0.6
    ramp.color_ramp.elements[1].color = (*zenith, 1)
    nt.links.new(sep.outputs["Z"], ramp.inputs["Fac"])
    noise = nt.nodes.new("ShaderNodeTexNoise")
    noise.inputs["Scale"].default_value = cloud_scale
    noise.inputs["Detail"].default_value = 6.0
    nt.links.new(tc.outputs["Generated"], noise.inputs["Vector"])
    cr = nt.nodes.new("ShaderNodeValToRGB")  # noise -> cloud mask
    cr.color_ramp.elements[0].position = 0.5
    cr.color_ramp.elements[0].color = (0, 0, 0, 1)
    cr.color_ramp.elements[1].position = 0.75
    cr.color_ramp.elements[1].color = (clouds, clouds, clouds, 1)
    nt.links.new(noise.outputs["Fac"], cr.inputs["Fac"])
    mix = nt.nodes.new("ShaderNodeMixRGB")
    mix.inputs["Color2"].default_value = (0.95, 0.95, 0.95, 1)
    nt.links.new(cr.outputs["Color"], mix.inputs["Fac"])
    nt.links.new(ramp.outputs["Color"], mix.inputs["Color1"])
    nt.links.new(mix.outputs["Color"], bg.inputs["Color"])


def sun(direction=(0.4, 0.6, -0.7), strength=3.0, angle_deg=2.0):
    d = bpy.data.lights.new("sun", type="SUN")
    d.energy = strength
    d.angle = math.radians(angle_deg)
    ob = link(bpy.data.objects.new("sun", d))
    from mathutils import Vector

    ob.rotation_mode = "QUATERNION"
    ob.rotation_quaternion = Vector((0, 0, -1)).rotation_difference(Vector(direction).normalized())
    return ob


def leaves(name, centres, count, spread, size, mat, rng):
    """A foliage cloud: ``count`` small randomly turned quads around each centre."""
    verts, faces = [], []
    for cx, cy, cz in centres:
        for _ in range(count):
            px, py, pz = (cx + rng.gauss(0, spread), cy + rng.gauss(0, spread), cz + rng.gauss(0, spread * 0.7))
            a, b = rng.uniform(0, math.tau), rng.uniform(0, math.pi)
            u = (math.cos(a), math.sin(a), 0.0)
            v = (-math.sin(a) * math.cos(b), math.cos(a) * math.cos(b), math.sin(b))
            s = size * rng.uniform(0.6, 1.4)
            i = len(verts)
            verts += [(px + s * (-u[0] - 0.4 * v[0]), py + s * (-u[1] - 0.4 * v[1]), pz + s * (-u[2] - 0.4 * v[2])),
                      (px + s * (u[0] - 0.4 * v[0]), py + s * (u[1] - 0.4 * v[1]), pz + s * (u[2] - 0.4 * v[2])),
                      (px + s * 0.6 * v[0], py + s * 0.6 * v[1], pz + s * 0.6 * v[2])]
            faces.append((i, i + 1, i + 2))
    return mesh_object(name, verts, faces, mat)


def grass(name, x_range, y_range, count, height, mat, rng, z=0.0):
    """Thin grass blades (one triangle each, a few mm wide)."""
    verts, faces = [], []
    for _ in range(count):
        x, y = rng.uniform(*x_range), rng.uniform(*y_range)
        h = height * rng.uniform(0.5, 1.3)
        w = 0.004 * rng.uniform(0.7, 1.5)
        a = rng.uniform(0, math.pi)
        lx, ly = rng.gauss(0, 0.25 * h), rng.gauss(0, 0.25 * h)
        i = len(verts)
        verts += [(x - w * math.cos(a), y - w * math.sin(a), z), (x + w * math.cos(a), y + w * math.sin(a), z),
                  (x + lx, y + ly, z + h)]
        faces.append((i, i + 1, i + 2))
    return mesh_object(name, verts, faces, mat)


# ----------------------------------------------------------------------------- scenes
# Each rig looks along +y from about y = 0 (planar) or surrounds its centre (spheres); the
# depth ranges quoted are from the rig cameras.


def brick_lane():
    """A lane: brick wall running from 0.6 m to 45 m, thin lamp posts and a wire, a chrome
    ball, painted text, cobbles; a tower at 70 m; sky. Planar rig at (0, 0, 1.4)."""
    rng = random.Random(1)
    sky(zenith=(0.1, 0.25, 0.7), horizon=(0.8, 0.8, 0.85), clouds=0.7, cloud_scale=4.0)
    sun((0.5, 0.8, -0.6), 3.5)
    plane("ground", (0, 25, 0), (60, 80), material("cobbles", (0.35, 0.33, 0.3), "voronoi", 6.0, 0.8,
                                                   color2=(0.12, 0.11, 0.1)))
    box("wall", (-1.6, 0.5, 0), (-1.3, 45, 3.2), material("brick", (0.55, 0.2, 0.12), "brick", 1.5, 0.85,
                                                           color2=(0.35, 0.13, 0.08)))
    box("wall_r", (2.2, 8, 0), (2.5, 45, 2.5), material("brick2", (0.6, 0.55, 0.45), "brick", 2.0, 0.85))
    post = material("post", (0.05, 0.05, 0.06), rough=0.3, metal=0.8)
    for y in (1.5, 4, 8, 13, 20, 28, 38):
        cylinder(f"post_{y}", (1.2, y, 0), (1.2, y, 2.8), 0.035, post)
        sphere(f"lamp_{y}", (1.2, y, 2.85), 0.08, material(f"lamp_{y}", (1, 0.9, 0.6), emission=2.0), 2)
    cylinder("wire", (-1.3, 0.8, 1.9), (1.2, 1.5, 2.5), 0.006, post)
    cylinder("wire2", (-1.3, 3.0, 2.6), (1.2, 4.0, 2.7), 0.004, post)
    sphere("chrome", (0.35, 2.2, 0.32), 0.32, material("chrome", (0.9, 0.9, 0.92), rough=0.05, metal=1.0), 4)
    box("crate", (-0.9, 3.0, 0), (-0.4, 3.5, 0.5), material("crate", (0.6, 0.45, 0.25), "wave", 6.0, 0.7))
    white = material("paint", (0.92, 0.92, 0.88), rough=0.6)
    text("sign", "LFPLAY LANE 11", (-1.29, 2.5, 1.5), 0.22, white, rot=(math.pi / 2, 0, -math.pi / 2))
    text("sign2", "no parking 8am-6pm", (-1.29, 6.0, 1.2), 0.18, white, rot=(math.pi / 2, 0, -math.pi / 2))
    box("board", (-0.3, 1.2, 0.9), (0.3, 1.22, 1.3), material("board", (0.1, 0.2, 0.5), rough=0.4))
    text("board_t", "OPEN 24h", (0.0, 1.19, 1.05), 0.09, white)
    box("tower", (-4, 70, 0), (4, 76, 30), material("tower", (0.7, 0.68, 0.6), "brick", 0.8, 0.9))
    for i in range(12):
        x = rng.uniform(-0.8, 0.9)
        y = rng.uniform(5, 30)
        box(f"bollard_{i}", (x - 0.05, y - 0.05, 0), (x + 0.05, y + 0.05, 0.6),
            material(f"bol_{i}", (0.8, 0.1, 0.1), "stripes", 10.0, 0.3, color2=(0.9, 0.9, 0.9)))


def forest_clearing():
    """Grass blades 0.5 m from the rig, thin trunks with leaf clouds out to 40 m, hills at
    90 m, cloudy sky. Planar rig at (0, 0, 0.9)."""
    rng = random.Random(2)
    sky(zenith=(0.2, 0.35, 0.7), horizon=(0.85, 0.85, 0.8), clouds=0.9, cloud_scale=2.5)
    sun((-0.3, 0.7, -0.5), 3.0)
    plane("ground", (0, 40, 0), (120, 120), material("soil", (0.25, 0.35, 0.12), "noise", 4.0, 0.9,
                                                    color2=(0.1, 0.08, 0.04)))
    grass("grass", (-0.8, 0.8), (0.45, 2.5), 900, 0.35, material("grass", (0.2, 0.5, 0.1), rough=0.6), rng)
    bark = material("bark", (0.3, 0.22, 0.15), "noise", 20.0, 0.9, color2=(0.1, 0.07, 0.05))
    leaf = material("leaf", (0.15, 0.45, 0.08), "voronoi", 8.0, 0.5, color2=(0.05, 0.2, 0.03))
    centres = []
    for i in range(30):
        x, y = rng.uniform(-8, 8), rng.uniform(2.5, 40)
        if abs(x) < 0.6 and y < 8:
            x += 1.5
        r = rng.uniform(0.04, 0.12)
        h = rng.uniform(2.5, 5.0)
        cylinder(f"trunk_{i}", (x, y, 0), (x, y, h), r, bark, 8)
        centres.append((x, y, h))
    leaves("canopy", centres, 180, 0.7, 0.12, leaf, rng)
    cylinder("twig", (-0.5, 1.0, 0.2), (0.6, 1.3, 1.4), 0.004, bark, 6)
    sphere("dew", (0.15, 1.6, 0.45), 0.05, material("glass_ball", (0.95, 0.95, 1.0), rough=0.02, metal=1.0), 3)
    sphere("pond", (-1.0, 5.0, -0.95), 1.0, material("water", (0.2, 0.3, 0.35), rough=0.02, metal=0.6), 4)
    for i in range(5):
        hx = -60 + 30 * i
        ob = sphere(f"hill_{i}", (hx, 90 + rng.uniform(-5, 5), -10), 25, material(f"hill_{i}", (0.2, 0.3, 0.2), "noise",
                                                                                0.1, 0.9), 3)
        ob.scale = (1.0, 0.5, 0.6)
    text("sign", "trail 2 km", (0.8, 3.0, 0.8), 0.15, material("signpaint", (0.95, 0.9, 0.2), rough=0.5))
    box("signboard", (0.45, 3.02, 0.7), (1.15, 3.06, 1.05), material("wood", (0.35, 0.22, 0.1), "wave", 15.0, 0.8))


def workbench():
    """A close-up: wires 0.15 m from the rig, chrome tools, a printed page, a window with thin
    bars and a skyline at 10-40 m. Planar rig (small spacing) at (0, 0, 0.35)."""
    rng = random.Random(3)
    sky(zenith=(0.15, 0.3, 0.7), horizon=(0.9, 0.85, 0.75), clouds=0.5, cloud_scale=5.0)
    sun((0.2, -0.6, -0.6), 3.0)  # light through the window
    wood = material("table", (0.55, 0.35, 0.18), "wave", 12.0, 0.4, color2=(0.3, 0.17, 0.08))
    box("table", (-1.0, 0.0, -0.05), (1.0, 1.6, 0.0), wood)
    # room walls with a window opening at y = 1.8
    wall = material("plaster", (0.8, 0.78, 0.72), "noise", 30.0, 0.9, color2=(0.65, 0.62, 0.58))
    box("wall_l", (-3, 1.8, -1), (-0.7, 1.9, 2.5), wall)
    box("wall_r", (0.7, 1.8, -1), (3, 1.9, 2.5), wall)
    box("wall_b", (-0.7, 1.8, -1), (0.7, 1.9, 0.1), wall)
    box("wall_t", (-0.7, 1.8, 1.3), (0.7, 1.9, 2.5), wall)
    frame = material("frame", (0.05, 0.05, 0.05), rough=0.3, metal=0.7)
    for x in (-0.35, 0.0, 0.35):
        cylinder(f"bar_{x}", (x, 1.85, 0.1), (x, 1.85, 1.3), 0.008, frame, 8)
    cylinder("bar_h", (-0.7, 1.85, 0.7), (0.7, 1.85, 0.7), 0.008, frame, 8)
    sky_mat = material("bldg", (0.6, 0.6, 0.65), "checker", 3.0, 0.7, color2=(0.2, 0.25, 0.3))
    for i in range(14):
        x, y = rng.uniform(-12, 12), rng.uniform(10, 40)
        h = rng.uniform(2, 12)
        box(f"bldg_{i}", (x - 1.2, y, -5), (x + 1.2, y + 2, h), sky_mat)
    chrome = material("chrome", (0.95, 0.93, 0.9), rough=0.04, metal=1.0)
    sphere("bearing", (0.08, 0.45, 0.05), 0.05, chrome, 4)
    cylinder("spanner", (-0.25, 0.5, 0.012), (0.05, 0.8, 0.012), 0.012, chrome, 16)
    cylinder("can", (0.25, 0.7, 0.0), (0.25, 0.7, 0.18), 0.05, material("red", (0.7, 0.05, 0.03), rough=0.15,
                                                                          metal=0.5), 32)
    copper = material("copper", (0.95, 0.55, 0.3), rough=0.2, metal=1.0)
    for i in range(8):
        a, b = (rng.uniform(-0.4, 0.4), 0.15 + rng.uniform(0, 0.1), rng.uniform(0.0, 0.25)), \
               (rng.uniform(-0.4, 0.4), 0.5 + rng.uniform(0, 0.5), rng.uniform(0.0, 0.1))
        cylinder(f"wire_{i}", a, b, 0.0015, copper, 6)
    page = material("page", (0.95, 0.95, 0.92), rough=0.8)
    plane("paper", (-0.15, 0.95, 0.001), (0.3, 0.4), page)
    ink = material("ink", (0.02, 0.02, 0.02), rough=0.7)
    lines = ["LIGHT FIELDS", "render any view", "seed 7.6.1 depth", "bisect and blend", "0123456789", "the quick brown fox"]
    for i, ln in enumerate(lines):
        text(f"line_{i}", ln, (-0.15, 1.12 - 0.05 * i, 0.002), 0.028 if i else 0.04, ink, rot=(0, 0, 0))
    box("mug", (0.35, 1.1, 0.0), (0.45, 1.2, 0.12), material("mug", (0.2, 0.4, 0.7), "checker", 60.0, 0.2))


def _court_floor(size=80):
    plane("floor", (0, 0, 0), (size, size), material("tiles", (0.7, 0.68, 0.62), "checker", 2.0, 0.5,
                                                     color2=(0.25, 0.24, 0.22)))


def statue_court():
    """Sphere-in subject: a chrome torus on a brick pedestal, a thin fence ring, text, on a
    tiled floor that runs past the rig; buildings 30-40 m away; sky. Centre (0, 0, 0.6)."""
    rng = random.Random(4)
    sky(zenith=(0.1, 0.2, 0.6), horizon=(0.8, 0.75, 0.7), clouds=0.8, cloud_scale=3.0)
    sun((0.3, 0.5, -0.8), 3.0)
    _court_floor()
    box("pedestal", (-0.25, -0.25, 0), (0.25, 0.25, 0.45), material("ped", (0.6, 0.25, 0.15), "brick", 4.0, 0.8))
    torus("torus", (0, 0, 0.75), 0.25, 0.07, material("chrome", (0.92, 0.9, 0.88), rough=0.05, metal=1.0),
          rot=(math.pi / 2, 0, 0.4))
    sphere("gold", (0, 0, 0.52), 0.07, material("gold", (1.0, 0.75, 0.3), rough=0.2, metal=1.0), 3)
    fence = material("fence", (0.05, 0.05, 0.05), rough=0.4, metal=0.6)
    for i in range(28):
        a = i / 28 * math.tau
        cylinder(f"rod_{i}", (0.65 * math.cos(a), 0.65 * math.sin(a), 0), (0.65 * math.cos(a), 0.65 * math.sin(a), 0.5),
                 0.006, fence, 6)
    torus("rail", (0, 0, 0.5), 0.65, 0.008, fence)
    white = material("paint", (0.95, 0.95, 0.9), rough=0.5)
    text("plaque", "STATUE 11", (0, -0.252, 0.28), 0.07, white)
    text("plaque2", "est. 2026", (0.252, 0, 0.2), 0.05, white, rot=(math.pi / 2, 0, math.pi / 2))
    bmat = material("bldg", (0.7, 0.65, 0.55), "brick", 0.7, 0.9)
    for i in range(10):
        a = i / 10 * math.tau + rng.uniform(-0.1, 0.1)
        r = rng.uniform(28, 40)
        x, y = r * math.cos(a), r * math.sin(a)
        box(f"bldg_{i}", (x - 3, y - 3, 0), (x + 3, y + 3, rng.uniform(6, 18)), bmat)
    leaf = material("leaf", (0.12, 0.4, 0.08), "voronoi", 10.0, 0.5, color2=(0.04, 0.15, 0.02))
    cs = [(1.1 * math.cos(a), 1.1 * math.sin(a), 0.25) for a in (0.5, 2.6, 4.4)]
    leaves("shrubs", cs, 150, 0.12, 0.05, leaf, rng)


def toy_city():
    """Sphere-in subject: a model town on a table (tiny signs, glossy cars, antennas, trees);
    a far wall of windows and sky. Centre (0, 0, 0.25)."""
    rng = random.Random(5)
    sky(zenith=(0.25, 0.35, 0.65), horizon=(0.9, 0.8, 0.7), clouds=0.6, cloud_scale=6.0)
    sun((-0.4, 0.3, -0.8), 3.2)
    plane("ground", (0, 0, -0.8), (100, 100), material("grass", (0.25, 0.4, 0.12), "noise", 3.0, 0.9))
    box("table", (-0.7, -0.7, -0.05), (0.7, 0.7, 0.0), material("board", (0.4, 0.4, 0.42), "checker", 25.0, 0.6,
                                                                 color2=(0.3, 0.3, 0.32)))
    for i, (x, y) in enumerate([(-0.7, -0.7), (0.65, -0.7), (-0.7, 0.65), (0.65, 0.65)]):
        box(f"leg_{i}", (x, y, -0.8), (x + 0.05, y + 0.05, -0.05), material("legs", (0.2, 0.2, 0.2), rough=0.4))
    cols = [(0.8, 0.3, 0.2), (0.3, 0.5, 0.8), (0.9, 0.85, 0.6), (0.5, 0.7, 0.4)]
    ink = material("ink", (0.02, 0.02, 0.02), rough=0.6)
    for i in range(12):
        x, y = -0.5 + (i % 4) * 0.32, -0.45 + (i // 4) * 0.42
        h = rng.uniform(0.08, 0.35)
        box(f"house_{i}", (x, y, 0), (x + 0.14, y + 0.14, h),
            material(f"house_{i}", cols[i % 4], "brick", 30.0, 0.8))
        text(f"shop_{i}", f"SHOP {i}", (x + 0.07, y - 0.002, h * 0.5), 0.025, ink)
        if i % 3 == 0:
            cylinder(f"ant_{i}", (x + 0.07, y + 0.07, h), (x + 0.07, y + 0.07, h + 0.12), 0.0015, ink, 6)
    for i in range(6):
        x, y = rng.uniform(-0.55, 0.55), rng.choice([-0.52, -0.08, 0.36])
        car = material(f"car_{i}", cols[(i + 1) % 4], rough=0.08, metal=0.7)
        box(f"car_{i}", (x, y, 0.0), (x + 0.06, y + 0.03, 0.025), car)
    leaf = material("leaf", (0.1, 0.35, 0.06), "voronoi", 30.0, 0.5, color2=(0.03, 0.12, 0.02))
    centres = [(rng.uniform(-0.6, 0.6), rng.uniform(-0.6, 0.6), 0.09) for _ in range(8)]
    for i, (x, y, z) in enumerate(centres):
        cylinder(f"tt_{i}", (x, y, 0), (x, y, z), 0.004, material("trunk", (0.3, 0.2, 0.1)), 6)
    leaves("trees", centres, 60, 0.03, 0.012, leaf, rng)
    wall = material("facade", (0.75, 0.72, 0.65), "checker", 1.5, 0.7, color2=(0.15, 0.2, 0.3))
    box("facade", (-20, 25, -1), (20, 26, 10), wall)


def plaza():
    """Sphere-out viewpoint in a paved plaza: a bench 0.8 m away, thin lamp posts, a chrome
    fountain, a text banner, columns; towers 40-70 m; sky. Centre (0, 0, 1.6)."""
    rng = random.Random(6)
    sky(zenith=(0.1, 0.3, 0.8), horizon=(0.85, 0.85, 0.9), clouds=0.75, cloud_scale=3.5)
    sun((0.6, 0.2, -0.7), 3.0)
    plane("paving", (0, 0, 0), (150, 150), material("paving", (0.6, 0.55, 0.5), "brick", 2.5, 0.8,
                                                    color2=(0.45, 0.4, 0.36), mortar=(0.3, 0.3, 0.3)))
    wood = material("bench", (0.5, 0.3, 0.15), "wave", 20.0, 0.6)
    for k in range(4):
        box(f"slat_{k}", (-0.6, 0.75 + 0.06 * k, 0.45), (0.6, 0.8 + 0.06 * k, 0.48), wood)
    post = material("post", (0.05, 0.06, 0.05), rough=0.3, metal=0.8)
    for i in range(8):
        a = i / 8 * math.tau + 0.3
        r = rng.uniform(2.5, 6)
        cylinder(f"lamp_{i}", (r * math.cos(a), r * math.sin(a), 0), (r * math.cos(a), r * math.sin(a), 3.2), 0.03, post, 8)
    chrome = material("chrome", (0.92, 0.92, 0.95), rough=0.05, metal=1.0)
    torus("basin", (-2.5, -1.5, 0.3), 0.9, 0.12, chrome)
    sphere("orb", (-2.5, -1.5, 0.9), 0.35, chrome, 4)
    col = material("stone", (0.85, 0.82, 0.75), "noise", 8.0, 0.7, color2=(0.6, 0.58, 0.52))
    for i in range(12):
        a = i / 12 * math.tau
        cylinder(f"col_{i}", (9 * math.cos(a), 9 * math.sin(a), 0), (9 * math.cos(a), 9 * math.sin(a), 5), 0.25, col, 16)
    box("banner", (1.5, -2.0, 1.6), (3.5, -1.98, 2.3), material("banner", (0.7, 0.1, 0.1), rough=0.6))
    text("banner_t", "LIGHT FIELD FESTIVAL", (2.5, -2.03, 1.85), 0.14, material("paint", (0.95, 0.9, 0.8), rough=0.5),
         rot=(math.pi / 2, 0, math.pi))
    tmat = material("tower", (0.6, 0.62, 0.7), "checker", 0.8, 0.3, color2=(0.2, 0.22, 0.3), metal=0.3)
    for i in range(9):
        a = i / 9 * math.tau + 0.2
        r = rng.uniform(40, 70)
        x, y = r * math.cos(a), r * math.sin(a)
        box(f"tower_{i}", (x - 4, y - 4, 0), (x + 4, y + 4, rng.uniform(15, 40)), tmat)
    leaf = material("leaf", (0.15, 0.42, 0.1), "voronoi", 8.0, 0.5)
    cs = [(4 * math.cos(a), 4 * math.sin(a), 2.2) for a in (1.0, 2.5, 4.0, 5.5)]
    for i, c in enumerate(cs):
        cylinder(f"tree_{i}", (c[0], c[1], 0), c, 0.08, material("bark", (0.3, 0.2, 0.12)), 8)
    leaves("crowns", cs, 250, 0.5, 0.1, leaf, rng)


def harbour():
    """Held out. Glossy water, boat hulls with painted names, thin masts and rigging lines,
    a pier 0.7 m from the rig, hills at 60-120 m; sky. Planar rig at (0, 0, 1.2)."""
    rng = random.Random(7)
    sky(zenith=(0.15, 0.3, 0.65), horizon=(0.9, 0.8, 0.75), clouds=0.8, cloud_scale=2.0)
    sun((-0.5, 0.8, -0.4), 3.0)
    plane("water", (0, 60, 0), (200, 200), material("water", (0.1, 0.2, 0.25), "noise", 2.0, 0.05, metal=0.5,
                                                    color2=(0.05, 0.1, 0.12)))
    pier = material("pier", (0.45, 0.35, 0.25), "wave", 8.0, 0.8)
    box("pier", (-2.0, 0.0, 0.3), (-0.6, 30, 0.5), pier)
    for y in range(1, 30, 3):
        cylinder(f"pile_{y}", (-0.65, y, -1), (-0.65, y, 1.3), 0.05, pier, 8)
    rope = material("rope", (0.8, 0.75, 0.6), rough=0.8)
    cylinder("rope", (-0.65, 0.7, 1.1), (-0.65, 6.7, 1.1), 0.008, rope, 6)
    white = material("hull", (0.9, 0.9, 0.88), rough=0.2)
    for i in range(5):
        x, y = rng.uniform(0.3, 4), 3 + i * 5 + rng.uniform(-1, 1)
        box(f"hull_{i}", (x, y, 0), (x + 0.8, y + 2.2, 0.45), white)
        text(f"name_{i}", f"NAUTILUS {i}", (x + 0.4, y - 0.005, 0.2), 0.1, material(f"n{i}", (0.05, 0.1, 0.4), rough=0.5))
        cylinder(f"mast_{i}", (x + 0.4, y + 1.0, 0.45), (x + 0.4, y + 1.0, 4.5), 0.02, white, 8)
        cylinder(f"stay_{i}", (x + 0.4, y + 1.0, 4.5), (x + 0.4, y - 0.05, 0.45), 0.003, rope, 6)
        cylinder(f"stay2_{i}", (x + 0.4, y + 1.0, 4.5), (x + 0.4, y + 2.15, 0.45), 0.003, rope, 6)
    sphere("buoy", (0.4, 1.5, 0.1), 0.15, material("buoy", (0.9, 0.3, 0.05), rough=0.3), 3)
    for i in range(6):
        ob = sphere(f"hill_{i}", (-150 + 60 * i, 110 + rng.uniform(-10, 10), -15), 35,
                    material(f"hill_{i}", (0.25, 0.35, 0.2), "noise", 0.05, 0.9), 3)
        ob.scale = (1.0, 0.4, 0.7)
    box("lighthouse", (8, 60, 0), (10, 62, 18), material("lh", (0.9, 0.9, 0.9), "stripes", 0.5, 0.4,
                                                         color2=(0.8, 0.1, 0.1)))


def atrium():
    """Held out, sphere out: an indoor atrium with a skylight, bookshelves (text on the
    spines), a glossy floor, a thin railing 0.9 m away, a plant; centre (0, 0, 1.5)."""
    rng = random.Random(8)
    sky(zenith=(0.2, 0.4, 0.8), horizon=(0.9, 0.9, 0.95), clouds=0.8, cloud_scale=4.0, strength=1.5)
    sun((0.2, 0.3, -0.9), 4.0)
    plane("floor", (0, 0, 0), (14, 14), material("marble", (0.85, 0.85, 0.82), "voronoi", 3.0, 0.08,
                                                 color2=(0.5, 0.5, 0.5)))
    wall = material("wall", (0.85, 0.8, 0.7), "noise", 6.0, 0.8, color2=(0.7, 0.65, 0.55))
    box("w_n", (-7, 6.8, 0), (7, 7, 6), wall)
    box("w_s", (-7, -7, 0), (7, -6.8, 6), wall)
    box("w_e", (6.8, -7, 0), (7, 7, 6), wall)
    # west wall has a window out to the sky and far towers
    box("w_w_lo", (-7, -7, 0), (-6.8, 7, 1.0), wall)
    box("w_w_hi", (-7, -7, 4.0), (-6.8, 7, 6), wall)
    box("w_w_a", (-7, -7, 1.0), (-6.8, -2, 4.0), wall)
    box("w_w_b", (-7, 2, 1.0), (-6.8, 7, 4.0), wall)
    tmat = material("tower", (0.5, 0.55, 0.6), "checker", 1.0, 0.5, color2=(0.2, 0.2, 0.25))
    for i in range(5):
        box(f"tower_{i}", (-60 - 10 * i, -20 + 9 * i, 0), (-55 - 10 * i, -15 + 9 * i, 10 + 5 * i), tmat)
    # roof with a skylight opening
    box("roof_a", (-7, -7, 6), (7, -2, 6.2), wall)
    box("roof_b", (-7, 2, 6), (7, 7, 6.2), wall)
    box("roof_c", (-7, -2, 6), (-2, 2, 6.2), wall)
    box("roof_d", (2, -2, 6), (7, 2, 6.2), wall)
    colours = [(0.6, 0.1, 0.1), (0.1, 0.3, 0.6), (0.15, 0.45, 0.15), (0.7, 0.6, 0.2), (0.35, 0.2, 0.4)]
    gold = material("gilt", (0.95, 0.8, 0.4), rough=0.3, metal=1.0)
    for s in range(4):
        y0 = 6.75
        for b in range(40):
            x = -5 + b * 0.25
            z = 0.3 + s * 0.55
            box(f"book_{s}_{b}", (x, y0 - 0.25, z), (x + 0.22, y0, z + rng.uniform(0.3, 0.45)),
                material(f"bk_{s}_{b}", colours[(s * 7 + b) % 5], rough=0.5))
            if b % 4 == 0:
                text(f"spine_{s}_{b}", f"V{s}{b}", (x + 0.11, y0 - 0.252, z + 0.15), 0.07, gold)
    rail = material("rail", (0.8, 0.8, 0.82), rough=0.1, metal=1.0)
    for i in range(9):
        x = -1.2 + 0.3 * i
        cylinder(f"bal_{i}", (x, -0.9, 0), (x, -0.9, 1.0), 0.008, rail, 6)
    cylinder("handrail", (-1.3, -0.9, 1.0), (1.3, -0.9, 1.0), 0.02, rail, 8)
    leaf = material("leaf", (0.1, 0.4, 0.1), "voronoi", 15.0, 0.4)
    cylinder("pot", (2.0, 1.0, 0), (2.0, 1.0, 0.4), 0.25, material("pot", (0.6, 0.3, 0.2), "stripes", 20.0, 0.6), 24)
    leaves("plant", [(2.0, 1.0, 1.0), (2.1, 1.2, 1.4)], 300, 0.25, 0.06, leaf, rng)


SCENES = {f.__name__: f for f in (brick_lane, forest_clearing, workbench, statue_court, toy_city, plaza, harbour, atrium)}


def main(argv):
    ap = argparse.ArgumentParser(prog="scenes_bpy.py")
    ap.add_argument("--scene", required=True, choices=sorted(SCENES))
    ap.add_argument("--save", required=True)
    a = ap.parse_args(argv)
    import os

    os.makedirs(os.path.dirname(os.path.abspath(a.save)), exist_ok=True)
    reset()
    SCENES[a.scene]()
    bpy.ops.wm.save_as_mainfile(filepath=a.save, compress=True)
    print(f"[corpus] saved {a.scene} -> {a.save}", flush=True)


if __name__ == "__main__":
    main(sys.argv[sys.argv.index("--") + 1:] if "--" in sys.argv else [])
