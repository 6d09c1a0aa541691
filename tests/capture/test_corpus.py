"""The Blender corpus generator (benchmarks/corpus) and the capture script's labelled references."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import textwrap

import numpy as np
import pytest

from benchmarks.corpus import corpus as C
from lfplay.rigs import blender_capture as bc


def test_every_scene_has_every_view_kind():
    assert len(C.TUNING) >= 6 and len(C.HELD_OUT) >= 2
    kinds = {s.rig["kind"] + s.rig.get("facing", "") for s in C.SCENES.values() if not s.held_out}
    assert kinds == {"planar", "spherein", "sphereout"}
    for name, s in C.SCENES.items():
        refs = C.reference_set(s)
        assert {r["kind"] for r in refs} == set(C.KINDS), name
        assert len({r["name"] for r in refs}) == len(refs)
        assert all(bc.norm(bc.sub(r["look_at"], r["position"])) > 1e-6 for r in refs)


def test_reference_kinds_sit_where_they_say():
    """Front is nearer the scene than the rig, behind is further; between is off the cameras."""
    for name, s in C.SCENES.items():
        rig = s.rig
        refs = {r["name"]: r for r in C.reference_set(s)}
        cams = [p for _, _, p in bc.rig_cameras(bc.world_spec(rig, bc.Frame.identity()))]
        gap = min(min(bc.norm(bc.sub(refs[n]["position"], p)) for p in cams) for n in ("between_0", "between_1"))
        assert gap > 0.2 * min(bc.norm(bc.sub(a, b)) for a in cams for b in cams if a is not b), name
        if rig["kind"] == "planar":
            f = bc.rig_frame(rig)
            n = [f.rot[i][2] for i in range(3)]  # points back, away from the scene
            off = {k: bc.dot(bc.sub(r["position"], f.origin), n) for k, r in refs.items()}
            assert off["front_0"] < 0 and off["front_1"] < 0 and off["behind_0"] > 0 and off["behind_1"] > 0
        else:
            r = {k: bc.norm(bc.sub(v["position"], rig["center"])) / rig["radius"] for k, v in refs.items()}
            if rig["facing"] == "in":
                assert r["front_0"] < 1 and r["behind_0"] > 1 and r["behind_1"] > 1
            else:
                assert r["front_0"] > 1 and r["behind_0"] < 1


def test_reference_file_round_trip(tmp_path):
    s = C.SCENES["brick_lane"]
    p = tmp_path / "refs.json"
    p.write_text(json.dumps({"references": C.reference_set(s)}))
    refs = bc.load_reference_file(str(p))
    assert [r["kind"] for r in refs] == [r["kind"] for r in C.reference_set(s)]
    for r, spec in zip(refs, C.reference_set(s)):
        m = np.array(r["rot"])
        np.testing.assert_allclose(m.T @ m, np.eye(3), atol=1e-9)
        fwd = -m[:, 2]  # cameras look down -z
        to_target = np.subtract(spec["look_at"], spec["position"])
        assert fwd @ to_target / np.linalg.norm(to_target) > 0.999


@pytest.mark.parametrize("doc, msg", [
    ({"references": []}, "at least one entry"),
    ({"references": [{"name": "a", "kind": "sideways", "position": [0, 0, 0], "look_at": [0, 0, -1]}]}, "kind: expected"),
    ({"references": [{"name": "a/b", "kind": "edge", "position": [0, 0, 0], "look_at": [0, 0, -1]}]}, "name"),
    ({"references": [{"name": "a", "kind": "edge", "position": [0, 0], "look_at": [0, 0, -1]}]}, "position"),
    ({"references": [{"name": "a", "kind": "edge", "position": [0, 0, 0], "look_at": [0, 0, 0]}]}, "same point"),
    ({"references": [{"name": "a", "kind": "edge", "position": [0, 0, 0], "look_at": [0, 0, -1], "noise_renders": 32}]},
     "noise_renders"),
])
def test_reference_file_bad_input(tmp_path, doc, msg):
    p = tmp_path / "refs.json"
    p.write_text(json.dumps(doc))
    with pytest.raises(bc.CaptureError, match=msg):
        bc.load_reference_file(str(p))


def test_noise_renders_and_default_kinds():
    assert bc.parse_noise_renders("32:1,128:1") == [(32, 1), (128, 1)]
    assert bc.parse_noise_renders(None) == []
    for bad in ("32", "a:b", "0:1", "32:-1"):
        with pytest.raises(bc.CaptureError, match="--noise-renders"):
            bc.parse_noise_renders(bad)
    assert [bc.default_reference_kind(n, "planar") for n in ("between", "between_off", "behind", "front", "turned",
                                                              "between_3")] == ["between"] * 2 + ["behind", "front",
                                                                                                  "turned", "between"]
    assert bc.default_reference_kind("outside_1", "sphere") == "behind"
    # the new plan keys stay out of an old capture's signature (old folders still resume)
    assert bc._signature({}) == bc._signature({"reference_samples": None})


def test_noise_renders_per_reference():
    refs = C.reference_set(C.SCENES["plaza"])
    pairs = {r["name"]: bc.parse_noise_renders(r["noise_renders"]) for r in refs}
    assert all((32, 1) in v for v in pairs.values())
    assert {n for n, v in pairs.items() if (128, 1) in v} == set(C.REF_VS_REF)


def test_cache_key_follows_the_scene():
    s = C.SCENES["plaza"]
    a = C.scene_key(s, C.Settings())
    assert a == C.scene_key(s, C.Settings()) and a != C.scene_key(s, C.Settings(samples=16))
    assert C.scene_key(C.SCENES["atrium"], C.Settings()) != a


def test_second_held_out_pair_is_selected_and_keyed_apart():
    two = C.select("held-out-2")
    assert len(two) >= 2 and all(C.SCENES[n].held_out for n in two)
    assert {C.SCENES[n].rig["kind"] for n in two} == {"planar", "sphere"}
    assert set(two) <= set(C.select("held-out")) and set(C.select("held-out")) <= set(C.select("all"))
    assert not set(two) & set(C.select("tuning"))
    # the pair's own script is in its key; the first scenes' keys hash scenes_bpy.py alone
    assert all(C.SCENES[n].scripts[-1] == C.SCENE_SCRIPT_2 for n in two)
    three = C.select("held-out-3")
    assert three and all(C.SCENES[n].held_out and C.SCENES[n].scripts[-1] == C.SCENE_SCRIPT_3 for n in three)
    assert set(three) <= set(C.select("held-out")) and not set(three) & set(two)
    four = C.select("held-out-4")
    assert four and all(C.SCENES[n].held_out and C.SCENES[n].scripts[-1] == C.SCENE_SCRIPT_4 for n in four)
    assert set(four) <= set(C.select("held-out")) and not set(four) & set(two + three)
    assert set(C.select("night")) == set(three + four)
    assert all(C.SCENES[n].scripts == (C.SCENE_SCRIPT,) for n in C.SCENES if n not in two + three + four)


SCENE = textwrap.dedent('''
    import bpy, sys
    bpy.ops.wm.read_factory_settings(use_empty=True)
    bpy.ops.mesh.primitive_cube_add(size=1.0, location=(0, 3, 0.5))
    w = bpy.data.worlds.new("w"); bpy.context.scene.world = w
    bpy.ops.wm.save_as_mainfile(filepath=sys.argv[sys.argv.index("--") + 1])
''')


@pytest.mark.slow
def test_capture_with_labelled_references_and_noise_renders(tmp_path):
    """The capture script renders labelled references at their own samples plus noise renders."""
    exe = shutil.which("blender")
    if exe is None:
        if os.environ.get("LFPLAY_REQUIRE_BLENDER") == "1":
            pytest.fail("LFPLAY_REQUIRE_BLENDER=1 but Blender is not installed")
        pytest.skip("Blender is not installed (apt-get install blender)")
    (tmp_path / "s.py").write_text(SCENE)
    blend = tmp_path / "s.blend"
    subprocess.run([exe, "-b", "--factory-startup", "--python-exit-code", "1", "--python", str(tmp_path / "s.py"), "--",
                    str(blend)], check=True, capture_output=True, timeout=120)
    rig = {"kind": "planar", "nx": 2, "ny": 1, "spacing": [0.1, 0.1], "resolution": [16, 16], "fov_y_deg": 40.0,
           "position": [0, 0.5, 0], "look_at": [0, 0.5, -3]}
    (tmp_path / "rig.json").write_text(json.dumps(rig))
    refs = [{"name": "mid", "kind": "between", "position": [0, 0.5, 0], "look_at": [0, 0.5, -3]},
            {"name": "past", "kind": "edge", "position": [0.2, 0.5, 0], "look_at": [1.2, 0.5, -3], "focal_scale": 1.0,
             "noise_renders": "2:1,4:1"}]
    (tmp_path / "refs.json").write_text(json.dumps({"references": refs}))
    cap = tmp_path / "cap"
    r = subprocess.run([exe, "-b", str(blend), "--python-exit-code", "1", "--python", bc.__file__, "--", "--rig",
                        str(tmp_path / "rig.json"), "--out", str(cap), "--anchor", "world", "--samples", "2",
                        "--reference-samples", "4", "--reference-file", str(tmp_path / "refs.json"),
                        "--noise-renders", "2:1", "--threads", "1"], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]
    plan = json.loads((cap / "capture.json").read_text())
    assert [(x["name"], x["kind"], x["samples"]) for x in plan["references"]] == [("mid", "between", 4), ("past", "edge", 4)]
    for x in plan["references"]:
        assert (cap / x["noise"][0]["color"]).is_file() and x["noise"][0]["samples"] == 2
    assert [e["samples"] for e in plan["references"][1]["noise"]] == [2, 4]  # its own noise renders
    from lfplay.capture.pack import pack_folder
    from lfplay.asset.reader import read_asset

    a = read_asset(pack_folder(cap, out=tmp_path / "asset"))
    assert [x.name for x in a.references] == ["mid", "past"]
    # another reference set in the same folder is refused, not mixed
    refs[0]["kind"] = "inside"
    (tmp_path / "refs.json").write_text(json.dumps({"references": refs}))
    r = subprocess.run([exe, "-b", str(blend), "--python", bc.__file__, "--", "--rig", str(tmp_path / "rig.json"), "--out",
                        str(cap), "--anchor", "world", "--samples", "2", "--reference-samples", "4", "--reference-file",
                        str(tmp_path / "refs.json"), "--noise-renders", "2:1"], capture_output=True, text=True, timeout=300)
    assert "reference_set" in r.stderr


def test_error_attribution_and_report():
    from benchmarks import corpus_bench as CB

    t = np.full((12, 12), 2.0)
    t[:, 8:] = 1.0  # a nearer object: a depth edge at column 7/8
    t[:4] = np.inf  # sky
    found = t.copy()
    found[9, 1] = 3.0  # a depth-search miss
    cov = np.ones((12, 12))
    cov[11, 0] = 0
    err2 = np.ones((12, 12))
    a = CB.attribute(err2, t, found, cov)
    assert sum(v["err_share"] for v in a.values()) == pytest.approx(1.0, abs=2e-3)
    assert a["sky"]["px_share"] == pytest.approx(36 / 144, abs=1e-3)  # row 3 borders the ground: an edge
    assert a["uncovered"]["px_share"] == pytest.approx(1 / 144, abs=1e-3)
    assert a["depth_off"]["px_share"] == pytest.approx(1 / 144, abs=1e-3)
    assert a["depth_edge"]["px_share"] > 0
    view = {"view": "v", "kind": "inside", "floor_capture_spp": 30.0, "attribution": a,
            **{m: {"psnr": 25.0 + i, "ms": 1.0} for i, m in enumerate(CB.METHODS)}}
    res = {"scenes": [{"scene": "x", "held_out": False, "rig": "planar", "cameras": 4, "depth_range": [1, 60],
                       "depth_ratio": 60, "views": [view], "by_kind": CB.by_kind([view]),
                       "noise_floor": CB.noise_floor([view])}]}
    res["goals"] = CB.goals(res)
    assert res["goals"]["x"]["inside_met"] is False  # lfplay 25 vs seed 27
    md = CB.markdown(res)
    assert "| x | planar | inside | 1 | 25.00" in md and "1:60" in md
