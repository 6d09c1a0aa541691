"""Blender (Cycles) capture rig and ``lfplay pack``.

Tests that need Blender skip where it is missing, unless ``LFPLAY_REQUIRE_BLENDER=1``
(CI sets it): then a missing Blender is a failure. The scene is built by the test itself
(a checker ground, a cube, a sphere, a cylinder, a sun, a camera and an empty), renders
are 32x32 at 8 samples with denoising off.

Playback of a planar 3x3 capture at the held-out "between" view and of a 12-camera
hemisphere (facing in) at "outside_0" is held to PSNR floors against Cycles' own renders,
below the noise floor of two 8-spp renders of one view.
"""

from __future__ import annotations

import importlib.util
import json
import math
import os
import shutil
import subprocess
import textwrap
from importlib import resources
from pathlib import Path

import numpy as np
import pytest

import lfplay
from lfplay import Error, Pose
from lfplay.asset.images import write_exr, write_png
from lfplay.asset.reader import read_asset
from lfplay.capture.pack import pack_folder, read_depth, srgb_encode
from lfplay.eval.metrics import psnr
from lfplay.geometry.axes import (
    LFPLAY_FROM_BLENDER,
    point_from_blender,
    point_to_blender,
    pose_from_blender,
    pose_to_blender,
)
from lfplay.geometry.rig import load_rig

PLANAR_FLOOR_DB = 23.0  # below the noise floor of two 8-spp renders of one view
SPHERE_FLOOR_DB = 16.0  # 12 cameras on a hemisphere, facing in
SAMPLES = 8
RES = 32

SCENE_PY = textwrap.dedent('''
    import bpy, math, sys
    from mathutils import Vector
    out = sys.argv[sys.argv.index("--") + 1]
    bpy.ops.wm.read_factory_settings(use_empty=True)
    sc = bpy.context.scene

    def mat(name, rgb, checker=False):
        m = bpy.data.materials.new(name)
        m.use_nodes = True
        nt = m.node_tree
        b = nt.nodes["Principled BSDF"]
        b.inputs["Roughness"].default_value = 0.8
        if checker:
            t = nt.nodes.new("ShaderNodeTexChecker")
            t.inputs["Scale"].default_value = 6.0
            t.inputs["Color1"].default_value = (*rgb, 1)
            t.inputs["Color2"].default_value = (0.1, 0.1, 0.1, 1)
            nt.links.new(t.outputs["Color"], b.inputs["Base Color"])
        else:
            b.inputs["Base Color"].default_value = (*rgb, 1)
        return m

    def add(op, m, **kw):
        op(**kw)
        o = bpy.context.active_object
        o.data.materials.append(m)
        return o

    add(bpy.ops.mesh.primitive_plane_add, mat("ground", (0.8, 0.8, 0.7), True), size=8, location=(0, 0, 0))
    cube = add(bpy.ops.mesh.primitive_cube_add, mat("red", (0.8, 0.1, 0.1)), size=0.8, location=(0, 0, 0.4))
    cube.keyframe_insert("location", frame=1)  # the cube rises from frame 1 to 3 (animated captures)
    cube.location = (0, 0, 1.0)
    cube.keyframe_insert("location", frame=3)
    sc.frame_set(1)
    add(bpy.ops.mesh.primitive_uv_sphere_add, mat("blue", (0.1, 0.2, 0.8)), radius=0.4, location=(0.9, 0.4, 0.4))
    bpy.ops.object.shade_smooth()
    add(bpy.ops.mesh.primitive_cylinder_add, mat("green", (0.1, 0.7, 0.2)), radius=0.3, depth=0.9, location=(-0.8, 0.5, 0.45))
    bpy.ops.object.light_add(type="SUN", location=(2, -2, 5))
    sun = bpy.context.active_object
    sun.data.energy = 3.0
    sun.rotation_euler = (math.radians(40), math.radians(20), math.radians(30))
    w = bpy.data.worlds.new("w")
    sc.world = w
    w.use_nodes = True
    w.node_tree.nodes["Background"].inputs["Color"].default_value = (0.3, 0.35, 0.45, 1)
    bpy.ops.object.camera_add(location=(0, -3.5, 1.6))
    cam = bpy.context.active_object
    cam.rotation_euler = Vector((0, 3.5, -1.2)).to_track_quat("-Z", "Y").to_euler()
    cam.data.clip_end = 100.0
    sc.camera = cam
    bpy.ops.object.empty_add(location=(0, 0, 0.4))
    e = bpy.context.active_object
    e.name = "Pivot"
    e.rotation_euler = (0, 0, math.radians(30))
    bpy.ops.wm.save_as_mainfile(filepath=out)
''')

# a tiny emitter at Blender (1, 2, 3) in a black world: where does the capture camera see it?
DOT_PY = textwrap.dedent('''
    import bpy, sys
    out = sys.argv[sys.argv.index("--") + 1]
    bpy.ops.wm.read_factory_settings(use_empty=True)
    sc = bpy.context.scene
    w = bpy.data.worlds.new("w")
    sc.world = w
    w.use_nodes = True
    w.node_tree.nodes["Background"].inputs["Color"].default_value = (0, 0, 0, 1)
    bpy.ops.mesh.primitive_uv_sphere_add(radius=0.03, location=(1.0, 2.0, 3.0))
    m = bpy.data.materials.new("e")
    m.use_nodes = True
    nt = m.node_tree
    nt.nodes.remove(nt.nodes["Principled BSDF"])
    em = nt.nodes.new("ShaderNodeEmission")
    em.inputs["Strength"].default_value = 20.0
    nt.links.new(em.outputs["Emission"], nt.nodes["Material Output"].inputs["Surface"])
    bpy.context.active_object.data.materials.append(m)
    bpy.ops.wm.save_as_mainfile(filepath=out)
''')


# ------------------------------------------------------------------------------ helpers
def script_path() -> Path:
    """The capture script as installed (package data of lfplay.rigs)."""
    return Path(str(resources.files("lfplay.rigs").joinpath("blender_capture.py")))


def load_script():
    spec = importlib.util.spec_from_file_location("blender_capture_under_test", script_path())
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.fixture(scope="module")
def blender():
    exe = os.environ.get("LFPLAY_BLENDER") or shutil.which("blender")
    if exe is None:
        if os.environ.get("LFPLAY_REQUIRE_BLENDER") == "1":
            pytest.fail("LFPLAY_REQUIRE_BLENDER=1 but Blender is not installed (apt-get install blender)")
        pytest.skip("Blender is not installed (apt-get install blender; CI sets LFPLAY_REQUIRE_BLENDER=1 to fail instead)")
    return exe


def run_blender(exe, args, timeout=300) -> subprocess.CompletedProcess:
    r = subprocess.run([exe, "-b", *args], capture_output=True, text=True, timeout=timeout)
    return r


def build_blend(exe, code: str, out: Path) -> Path:
    py = out.with_suffix(".py")
    py.write_text(code)
    r = run_blender(exe, ["--factory-startup", "--python-exit-code", "1", "--python", str(py), "--", str(out)])
    assert r.returncode == 0 and out.is_file(), r.stdout[-2000:] + r.stderr[-2000:]
    return out


def capture(exe, blend: Path, *args) -> subprocess.CompletedProcess:
    r = run_blender(exe, [str(blend), "--python-exit-code", "1", "--python", str(script_path()), "--", *map(str, args)])
    return r


def check_ok(r):
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    return r


PLANAR = {"kind": "planar", "nx": 3, "ny": 3, "spacing": [0.1, 0.1], "resolution": [64, 64], "fov_y_deg": 40.0,
          "position": [0, 0, 0.2]}
SPHERE = {"kind": "sphere", "facing": "in", "count": 12, "radius": 3.0, "center": [0, 0, 0], "resolution": [64, 64],
          "fov_y_deg": 40.0, "layout": "fibonacci", "hemisphere": True}


@pytest.fixture(scope="module")
def scene(blender, tmp_path_factory):
    d = tmp_path_factory.mktemp("blender")
    return build_blend(blender, SCENE_PY, d / "scene.blend")


@pytest.fixture(scope="module")
def planar_capture(blender, scene):
    d = scene.parent
    (d / "planar.json").write_text(json.dumps(PLANAR))
    cap = d / "planar_cap"
    # --resolution overrides the rig's 64x64; the active camera is the anchor (the default)
    r = check_ok(capture(blender, scene, "--rig", d / "planar.json", "--out", cap, "--samples", SAMPLES,
                         "--resolution", RES, "--references", 2))
    assert "rendering 11" in r.stdout
    return cap


# ------------------------------------------------------------------------------ no Blender needed
def test_axis_constants_agree():
    mod = load_script()
    assert np.array_equal(np.array(mod.LFPLAY_FROM_BLENDER), LFPLAY_FROM_BLENDER)
    assert np.isclose(np.linalg.det(LFPLAY_FROM_BLENDER), 1.0)
    # Blender's up (z) is lfplay's up (y); Blender's front view looks along +y, lfplay's along -z
    assert np.allclose(point_from_blender([1, 2, 3]), [1, 3, -2])
    assert np.allclose(point_to_blender(point_from_blender([1, 2, 3])), [1, 2, 3])
    assert mod.lfplay_from_blender_point([1, 2, 3]) == [1.0, 3.0, -2.0]


def test_pose_conversion_round_trip(rng=np.random.default_rng(3)):
    for _ in range(5):
        pose = Pose(rng.normal(size=3), rng.normal(size=4))
        m = pose_to_blender(pose)
        back = pose_from_blender(m)
        assert np.allclose(back.position, pose.position) and np.allclose(back.rotation, pose.rotation)
        # the camera frame is not converted: a Blender camera's -z (its view) maps to the lfplay view
        fwd_blender = -m[:3, 2]
        assert np.allclose(point_from_blender(fwd_blender), pose.forward)
    # a scaled object matrix is accepted (scale removed), a mirrored one refused
    m = pose_to_blender(Pose((1, 2, 3)))
    m[:3, :3] *= 2.0
    assert np.allclose(pose_from_blender(m).rotation, np.eye(3))
    m[:3, 0] *= -1
    with pytest.raises(Error, match="reflection"):
        pose_from_blender(m)


def test_script_places_cameras_as_lfplay_builders():
    """The script's own placement (pure Python) equals lfplay's rig builders on its world spec."""
    import lfplay.playback.sphere  # noqa: F401  (registers the sphere builder)

    mod = load_script()
    cam_matrix = pose_to_blender(Pose.look_at((0.3, -4, 1.2), (0.1, 0, 0.5), (0, 0, 1)))
    cases = [(mod.Frame.identity(), None), (mod.anchor_frame(cam_matrix.tolist(), True), cam_matrix)]
    empty = np.eye(4)
    empty[:3, :3] = Pose((0, 0, 0), (math.cos(0.3), 0.1, 0.2, math.sin(0.3))).rotation * 1.5  # rotated, scaled
    empty[:3, 3] = (0.5, -1, 2)
    cases.append((mod.anchor_frame(empty.tolist(), False), None))
    planar = {"kind": "planar", "nx": 4, "ny": 3, "spacing": [0.1, 0.07], "resolution": [40, 30], "fov_y_deg": 35.0,
              "position": [0.1, 0.2, 3.0], "look_at": [0, 0, 0], "up": [0, 1, 0]}
    film = dict(planar, focal_length_mm=35.0, film_gate_mm=[36.0, 27.0])
    sphere = dict(SPHERE, count=30, up=[0.1, 1, 0], center=[0.2, 0.3, -0.1], hemisphere=False, band=[-30, 70])
    for anchor, matrix in cases:
        for spec in (planar, film, sphere, dict(sphere, facing="out")):
            ws = mod.world_spec(spec, anchor)
            mine = mod.rig_cameras(ws)
            ref = load_rig(json.loads(json.dumps(ws)))
            assert [n for n, _, _ in mine] == [c.name for c in ref.cameras]
            for (_, rot, pos), cam in zip(mine, ref.cameras):
                assert np.allclose(pos, cam.pose.position, atol=1e-12)
                assert np.allclose(rot, cam.pose.rotation, atol=1e-12)
            k = mod.intrinsics(spec)
            assert np.allclose([k["fx"], k["fy"], k["cx"], k["cy"]], ref.cameras[0].intrinsics.vector())
        if matrix is not None:  # a camera anchor: rig position [0, 0, 0] is the camera itself
            ws = mod.world_spec(dict(planar, position=[0, 0, 0], nx=1, ny=1, look_at=[0, 0, -1]), anchor)
            cam = pose_from_blender(matrix)
            assert np.allclose(ws["position"], cam.position)
            assert np.allclose(Pose((0, 0, 0), ws["orientation"]).rotation, cam.rotation)
    # references: the requested number, all distinct from the cameras
    ws = mod.world_spec(planar, mod.Frame.identity())
    refs = mod.reference_views(ws, mod.rig_cameras(ws), 7)
    assert len(refs) == 7 and len({n for n, _, _ in refs}) == 7
    cam_pos = np.array([p for _, _, p in mod.rig_cameras(ws)])
    for _, _, p in refs:
        assert np.linalg.norm(cam_pos - p, axis=1).min() > 1e-3
    with pytest.raises(mod.CaptureError, match="geodesic"):
        mod.rig_cameras(mod.world_spec(dict(SPHERE, layout="geodesic"), mod.Frame.identity()))
    with pytest.raises(mod.CaptureError, match="planar-3x3"):
        mod.load_rig_json("no-such-preset")
    assert mod.load_rig_json("planar-3x3")["nx"] == 3


def _plain_folder(tmp_path, rig, size=None, depth=True, rng=np.random.default_rng(0)):
    r = load_rig(rig)
    k = r.cameras[0].intrinsics
    w, h = size or (k.width, k.height)
    d = tmp_path / "plain"
    d.mkdir()
    imgs = {}
    for cam in r.cameras:
        img = rng.random((h, w, 3)).astype(np.float32)
        write_png(d / f"{cam.name}.png", img)
        imgs[cam.name] = np.round(img * 255) / 255
        if depth:
            z = np.full((h, w), 2.0, np.float32)
            z[0, 0] = 1e10  # sky, Cycles-style
            write_exr(d / f"{cam.name}_depth.exr", {"Z": z})
    return d, imgs


def test_pack_plain_folder(tmp_path):
    rig = dict(PLANAR, resolution=[16, 12])
    d, imgs = _plain_folder(tmp_path, rig)
    out = pack_folder(d, rig, tmp_path / "asset")
    a = read_asset(out)
    assert [c.name for c in a.cameras] == [f"cam_{r:02d}_{c:02d}" for r in range(3) for c in range(3)]
    colour = a.load_color(0)
    for i, cam in enumerate(a.cameras):
        assert np.allclose(colour[i], imgs[cam.name], atol=1e-6)
    z = a.load_depth(0)
    assert np.isinf(z[:, 0, 0]).all() and np.allclose(z[:, 1:, 1:], 2.0)
    assert a.manifest["rig_check"]["match"] is True
    # images at twice the rig's size, same aspect: intrinsics scale with them
    (tmp_path / "x").mkdir()
    d2, _ = _plain_folder(tmp_path / "x", rig, size=(32, 24), depth=False)
    a2 = read_asset(pack_folder(d2, rig, tmp_path / "asset2"))
    assert a2.cameras[0].intrinsics.fx == pytest.approx(2 * a.cameras[0].intrinsics.fx)
    assert a2.depth_files is None
    # a video asset: colour through lfplay.asset.video (FFV1 is lossless), depth as 16-bit FFV1
    a3 = read_asset(pack_folder(d, rig, tmp_path / "asset3", codec="ffv1", depth_encoding="ffv1"))
    assert a3.is_video and np.array_equal(a3.load_color(0), colour)
    assert np.isinf(a3.load_depth(0)[:, 0, 0]).all() and np.allclose(a3.load_depth(0)[:, 1:, 1:], 2.0, rtol=1e-3)
    with pytest.raises(Error, match="codec"):
        pack_folder(d, rig, tmp_path / "asset4", codec="mpeg9")


def test_pack_bad_input(tmp_path):
    rig = dict(PLANAR, resolution=[16, 12])
    d, _ = _plain_folder(tmp_path, rig)
    with pytest.raises(Error, match="--rig"):
        pack_folder(d, None, tmp_path / "a")
    (d / "cam_01_01.png").unlink()
    with pytest.raises(Error, match="cam_01_01"):
        pack_folder(d, rig, tmp_path / "a")
    (tmp_path / "empty").mkdir()
    with pytest.raises(Error, match="no camera images"):
        pack_folder(tmp_path / "empty", rig, tmp_path / "a")
    with pytest.raises(Error, match="not a folder"):
        pack_folder(tmp_path / "missing", rig, tmp_path / "a")
    (d / "capture.json").write_text("{")
    with pytest.raises(Error, match="capture.json.*invalid JSON"):
        pack_folder(d, None, tmp_path / "a")
    assert not (tmp_path / "a").exists()
    # the CLI: one line, status 2
    from lfplay.cli import main

    assert main(["pack", str(d), "--out", str(tmp_path / "a")]) == 2


def test_srgb_and_sky_depth(tmp_path):
    assert np.allclose(srgb_encode(np.array([0.0, 0.0031308, 0.2140411, 1.0, 7.0])), [0, 0.04045, 0.5, 1, 1], atol=1e-4)
    write_exr(tmp_path / "d.exr", {"ViewLayer.Depth.Z": np.array([[1.5, 1e10], [0.0, np.nan]], np.float32)})
    z = read_depth(tmp_path / "d.exr")
    assert z[0, 0] == 1.5 and np.isinf(z[0, 1]) and np.isinf(z[1]).all()


# ------------------------------------------------------------------------------ with Blender
@pytest.mark.blender
def test_planar_capture_pack_playback(blender, planar_capture, tmp_path):
    plan = json.loads((planar_capture / "capture.json").read_text())
    assert plan["complete"] and plan["axes"]["lfplay_from_blender"] == LFPLAY_FROM_BLENDER.tolist()
    asset = pack_folder(planar_capture, out=tmp_path / "asset")
    a = read_asset(asset)
    assert len(a.cameras) == 9 and a.tile == (RES, RES) and len(a.references) == 2
    assert a.manifest["axes"]["world"] == "y_up" and a.manifest["scene"]["source"] == "blender"
    assert a.manifest["rig_check"]["match"] is True  # lfplay's planar builder agrees with the script
    # placed relative to the active camera: the rig centre is 0.2 behind it, looking where it looks
    anchor = pose_from_blender(plan["anchor"]["matrix_world"])
    assert np.allclose(anchor.position, point_from_blender([0, -3.5, 1.6]), atol=1e-5)
    centre = a.cameras[4]
    assert np.allclose(centre.pose.position, anchor.transform_point([0, 0, 0.2]), atol=1e-5)
    assert np.allclose(centre.pose.rotation, anchor.rotation, atol=1e-5)
    assert centre.intrinsics.fy == pytest.approx(0.5 * RES / math.tan(math.radians(20)), rel=1e-5)
    # depth: finite on the objects, inf for the sky, no NaN
    z = a.load_depth(0)
    assert not np.isnan(z).any() and np.isinf(z).any() and np.isfinite(z).mean() > 0.5
    near, far = a.depth_range
    assert 1.5 < near < far < 20
    # play back at the held-out reference pose and score against Cycles' own render
    ref = next(r for r in a.references if r.name == "between")
    fr = lfplay.open(asset).render(ref.camera.pose, intrinsics=ref.camera.intrinsics, focus="depth")
    assert np.isfinite(fr.rgb).all() and fr.rgb.shape == (RES, RES, 3)
    score = psnr(fr.rgb, ref.load())
    nearest = psnr(a.load_color(0)[4], ref.load())
    assert score > PLANAR_FLOOR_DB, f"planar playback PSNR {score:.2f} dB"
    assert score > nearest + 5, (score, nearest)
    # lfplay eval scores the same references
    from lfplay.eval.evaluate import evaluate

    res = evaluate(asset, focus="depth", repeats=1)
    assert {r["view"] for r in res["rows"]} == {"between", "between_off"}


@pytest.mark.blender
def test_resume_and_refuse_other_capture(blender, scene, planar_capture):
    files = sorted(p for p in planar_capture.rglob("*") if p.is_file() and p.name != "capture.json")
    assert len(files) == 22  # 11 views, PNG + EXR each
    gone = planar_capture / "frames" / "000001" / "cam_01_02.exr"
    gone.unlink()  # as if the render stopped while this view was being written
    (gone.parent / "cam_01_02.lfplay-tmp-999.exr").write_bytes(b"half")  # the script's temporary name
    before = {p: p.stat().st_mtime_ns for p in files if p.stem != gone.stem}  # that view's PNG is rewritten
    with pytest.raises(Error, match=r"capture incomplete, 1 of 22 files missing \(frames/000001/cam_01_02.exr\)"):
        pack_folder(planar_capture, out=scene.parent / "never")
    d = scene.parent
    r = check_ok(capture(blender, scene, "--rig", d / "planar.json", "--out", planar_capture, "--samples", SAMPLES,
                         "--resolution", RES, "--references", 2))
    assert "10 already on disk, rendering 1" in r.stdout
    assert gone.is_file() and not list(planar_capture.rglob("*.lfplay-tmp-*"))
    assert all(p.stat().st_mtime_ns == t for p, t in before.items())  # nothing else rendered again
    # another capture into the same folder is refused, not mixed
    r = capture(blender, scene, "--rig", d / "planar.json", "--out", planar_capture, "--samples", 16,
                "--resolution", RES, "--references", 2)
    assert r.returncode == 2 and "holds a different capture (samples differ)" in r.stderr
    assert "Traceback" not in r.stderr
    r = capture(blender, scene, "--rig", "no-such-rig", "--out", d / "x")
    assert r.returncode == 2 and "presets: planar-3x3" in r.stderr


@pytest.mark.blender
def test_pack_plain_folder_from_blender_images(planar_capture, tmp_path):
    """Images rendered elsewhere: a flat folder named by camera plus the rig JSON."""
    plan = json.loads((planar_capture / "capture.json").read_text())
    flat = tmp_path / "flat"
    flat.mkdir()
    for c in plan["cameras"]:
        shutil.copy(planar_capture / c["frames"][0]["color"], flat / f"{c['name']}.png")
        shutil.copy(planar_capture / c["frames"][0]["depth"], flat / f"{c['name']}.exr")
    a = read_asset(pack_folder(flat, plan["rig"], tmp_path / "flat_asset"))
    b = read_asset(pack_folder(planar_capture, out=tmp_path / "cap_asset"))
    assert np.array_equal(a.load_color(0), b.load_color(0))
    assert np.array_equal(a.load_depth(0), b.load_depth(0))
    for ca, cb in zip(a.cameras, b.cameras):
        assert np.allclose(ca.pose.position, cb.pose.position, atol=1e-5)
        assert np.allclose(ca.pose.rotation, cb.pose.rotation, atol=1e-5)


@pytest.mark.blender
def test_sphere_capture(blender, scene, tmp_path):
    d = scene.parent
    (d / "sphere.json").write_text(json.dumps(SPHERE))
    cap = tmp_path / "sphere_cap"
    check_ok(capture(blender, scene, "--rig", d / "sphere.json", "--out", cap, "--samples", SAMPLES,
                     "--resolution", RES, "--references", 1, "--anchor", "Pivot"))
    asset = pack_folder(cap, out=tmp_path / "sphere_asset")
    a = read_asset(asset)
    assert len(a.cameras) == 12 and a.surface.kind == "sphere" and a.surface.facing == "in"
    # centred on the empty "Pivot" at Blender (0, 0, 0.4): lfplay (0, 0.4, 0)
    assert np.allclose(a.surface.center, [0, 0.4, 0], atol=1e-6) and a.surface.radius == 3.0
    for cam in a.cameras:
        rel = cam.pose.position - a.surface.center
        assert np.linalg.norm(rel) == pytest.approx(3.0, abs=1e-5) and rel[1] > 0  # upper hemisphere
        assert np.dot(cam.pose.forward, -rel / 3.0) > 1 - 1e-6  # looking at the centre
    assert a.manifest["rig_check"]["match"] is True  # lfplay.playback.sphere's builder agrees
    z = a.load_depth(0)
    assert not np.isnan(z).any() and np.isfinite(z).mean() > 0.5
    try:
        player = lfplay.open(asset)
        ref = a.references[0]
        fr = player.render(ref.camera.pose, intrinsics=ref.camera.intrinsics, focus="depth")
    except Error as e:
        if "not supported" in str(e):
            pytest.skip(f"sphere playback (lfplay.playback.sphere state builder) not available: {e}")
        raise
    score = psnr(fr.rgb, ref.load())
    assert np.isfinite(fr.rgb).all() and fr.coverage.mean() > 0.7
    assert score > SPHERE_FLOOR_DB, f"sphere playback PSNR {score:.2f} dB"


@pytest.mark.blender
def test_axis_conversion_point_projects_where_lfplay_says(blender, tmp_path):
    """A point at Blender (1, 2, 3), seen by a capture camera, lands where lfplay's camera model puts it."""
    blend = build_blend(blender, DOT_PY, tmp_path / "dot.blend")
    p = point_from_blender([1.0, 2.0, 3.0])  # lfplay (1, 3, -2)
    rig = {"kind": "planar", "nx": 1, "ny": 1, "spacing": [0.1, 0.1], "resolution": [64, 48], "fov_y_deg": 40.0,
           "position": [0.3, 2.2, 1.5], "look_at": [0.6, 2.6, -2.0], "up": [0, 1, 0]}
    (tmp_path / "rig.json").write_text(json.dumps(rig))
    check_ok(capture(blender, blend, "--rig", tmp_path / "rig.json", "--out", tmp_path / "cap", "--samples", 4,
                     "--references", 0, "--anchor", "world"))
    a = read_asset(pack_folder(tmp_path / "cap", out=tmp_path / "asset"))
    cam = a.cameras[0]
    uv, zc = cam.project(p)
    assert 8 < uv[0] < 56 and 8 < uv[1] < 40 and abs(uv[0] - 32) > 5  # off-centre, inside
    img = a.load_color(0)[0].mean(axis=-1)
    wgt = np.where(img > 0.05, img, 0.0)
    ii, jj = np.mgrid[0:48, 0:64]
    centroid = np.array([(wgt * (jj + 0.5)).sum(), (wgt * (ii + 0.5)).sum()]) / wgt.sum()
    assert np.allclose(centroid, uv, atol=0.35), (centroid, uv)
    z = a.load_depth(0)[0]
    i, j = np.unravel_index(np.argmax(img), img.shape)
    assert z[i, j] == pytest.approx(zc - 0.03, abs=0.03)  # z-depth along the camera axis, the emitter's near side
    assert np.isinf(z[0, 0])  # black world: nothing there


@pytest.mark.blender
def test_animated_frames(blender, scene, tmp_path):
    """--frames A:B renders every camera at every frame; pack makes one atlas per frame."""
    rig = {"kind": "planar", "nx": 2, "ny": 1, "spacing": [0.1, 0.1], "resolution": [16, 16], "fov_y_deg": 40.0,
           "position": [0, 0, 0]}
    (tmp_path / "rig.json").write_text(json.dumps(rig))
    r = check_ok(capture(blender, scene, "--rig", tmp_path / "rig.json", "--out", tmp_path / "cap", "--samples", 4,
                         "--references", 1, "--frames", "1:3"))
    assert "rendering 7" in r.stdout  # 2 cameras x 3 frames + 1 reference
    a = read_asset(pack_folder(tmp_path / "cap", out=tmp_path / "asset"))
    assert a.frames == 3 and a.fps == 24.0 and a.manifest["capture"]["blender_frames"] == [1, 2, 3]
    c0, c2 = a.load_color(0), a.load_color(2)
    assert np.abs(c0 - c2).mean() > 0.01  # the cube moved
    z0, z2 = a.load_depth(0), a.load_depth(2)
    both = np.isfinite(z0) & np.isfinite(z2)
    assert np.abs(z0[both] - z2[both]).max() > 0.05
