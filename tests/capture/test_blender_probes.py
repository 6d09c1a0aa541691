"""Light probes from Blender: blender_capture.py --probes and lfplay pack."""

from __future__ import annotations

import json
import textwrap

import numpy as np
import pytest

import lfplay
from lfplay.capture import probes as cprobes
from lfplay.capture import scenes
from lfplay import probe_format
from test_blender import blender, build_blend, capture, check_ok, load_script  # noqa: F401  (fixture)

# Three emitters in known directions around the origin: red along lfplay +x (Blender +x),
# green along +y (Blender +z, up), blue along -z (Blender +y); a black world.
EMITTERS_PY = textwrap.dedent('''
    import bpy, sys
    out = sys.argv[sys.argv.index("--") + 1]
    bpy.ops.wm.read_factory_settings(use_empty=True)
    sc = bpy.context.scene
    sc.world = bpy.data.worlds.new("w")
    sc.world.use_nodes = True
    sc.world.node_tree.nodes["Background"].inputs[1].default_value = 0.0
    for loc, col in (((4, 0, 0), (1, 0, 0)), ((0, 0, 4), (0, 1, 0)), ((0, 4, 0), (0, 0, 1))):
        bpy.ops.mesh.primitive_uv_sphere_add(radius=1.0, location=loc)
        o = bpy.context.active_object
        m = bpy.data.materials.new("e")
        m.use_nodes = True
        n = m.node_tree.nodes
        n.remove(n["Principled BSDF"])
        e = n.new("ShaderNodeEmission")
        e.inputs[0].default_value = (*col, 1)
        e.inputs[1].default_value = 5.0
        m.node_tree.links.new(e.outputs[0], n["Material Output"].inputs[0])
        o.data.materials.append(m)
    bpy.ops.wm.save_as_mainfile(filepath=out)
''')


def test_parse_probes_matches_lfplay():
    mod = load_script()
    assert mod.parse_probes("2x3x4") == ("grid", (2, 3, 4))
    kind, pts = mod.parse_probes("[[0, 0, 0], [1, 2, 3]]")
    assert kind == "points" and pts[1] == [1.0, 2.0, 3.0]
    for bad in ("0x2x2", "[[0, 0]]", "[", "nope"):
        with pytest.raises(mod.CaptureError, match="--probes"):
            mod.parse_probes(bad)
    lo, hi = (-1.0, 0.0, -2.0), (1.0, 1.0, 2.0)
    got = np.array(mod.probe_positions(("grid", (3, 2, 2)), (lo, hi)))
    assert np.allclose(got, probe_format.grid_layout((3, 2, 2), lo, hi).positions)


def test_sh_from_equirect_matches_the_tracers_harmonics():
    # the path tracer's probe images, projected on the host, give the kernel's own harmonics
    # (less the sun, which has no pixel): the image layout is the one documented
    sc = scenes.get("plane")
    lay = probe_format.ProbeLayout("points", np.array([[0.3, 0.2, 1.0], [-0.5, 0.0, 0.5]]))
    rec = cprobes.record(sc, lay, spp=16, size=(64, 32))
    s = np.asarray(sc.lighting.sun_direction, float)
    s /= np.linalg.norm(s)
    sun = rec["sun_visibility"][:, None, None] * probe_format.sh_basis(s[None])[0][None, :, None] * np.asarray(sc.lighting.sun_irradiance)
    want = rec["sh"] - sun
    got = probe_format.sh_from_equirect(rec["image"])
    assert np.allclose(got, want, rtol=0.03, atol=0.01 * np.abs(want[:, 0]).max())


@pytest.mark.blender
@pytest.mark.slow
def test_blender_probes_capture_and_pack(blender, tmp_path):  # noqa: F811
    blend = build_blend(blender, EMITTERS_PY, tmp_path / "emitters.blend")
    rig = {"kind": "planar", "nx": 2, "ny": 2, "spacing": [0.1, 0.1], "resolution": [8, 8], "fov_y_deg": 40.0,
           "position": [0, 0, 0.0]}
    (tmp_path / "rig.json").write_text(json.dumps(rig))
    pts = [[0, 0, 0], [0.2, 0, 0], [0, 0.2, 0], [0, 0, 0.2]]
    cap = tmp_path / "cap"
    check_ok(capture(blender, blend, "--rig", tmp_path / "rig.json", "--out", cap, "--samples", 4, "--references", 0,
                     "--anchor", "world", "--probes", json.dumps(pts), "--probe-size", "32x16"))
    plan = json.loads((cap / "capture.json").read_text())
    assert plan["probes"]["layout"] == "points" and len(plan["probes"]["files"][0]) == 4
    from lfplay.capture.pack import pack_folder

    pl = lfplay.open(pack_folder(cap, out=tmp_path / "asset.lf"))
    m = pl.asset.manifest["probes"]
    assert m["source"] == "blender cycles" and m["sh"]["shape"] == [1, 4, 9, 3]
    assert np.allclose(pl.probes, pts)
    sh = pl.radiance_sh([[0, 0, 0]])[0]  # (9, 3); l = 1 terms are (y, z, x) components
    dirs = {c: np.array([sh[3, c], sh[1, c], sh[2, c]]) for c in range(3)}
    want = {0: [1, 0, 0], 1: [0, 1, 0], 2: [0, 0, -1]}
    for c in range(3):
        v = dirs[c] / np.linalg.norm(dirs[c])
        assert v @ np.array(want[c]) > 0.95, (c, v)
    e = pl.irradiance([[0, 0, 0], [0, 0, 0]], [[1, 0, 0], [-1, 0, 0]])
    assert e[0, 0] > 5 * e[1, 0]  # red light arrives from +x
