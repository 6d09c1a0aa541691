"""The default focus plane chosen by cross-validation (lfplay.playback.focus), stored in the
manifest, validated when read, recomputed by ``lfplay tune``; a Player that opens a tuned
asset searches nothing."""

import json
import shutil

import numpy as np
import pytest
from conftest import shared_data

import lfplay
from lfplay.asset.reader import MANIFEST, read_asset
from lfplay.errors import Error
from lfplay.playback import focus as focus_mod
from lfplay.playback.player import tune_focus

from transforms_scene import grid, plane_rgb, texture, two_planes, write_transforms


def psnr(a, b, border):
    e = (np.asarray(a, np.float64) - b)[border:-border, border:-border]
    return float(10 * np.log10(1 / np.mean(e ** 2)))


def best_plane(player, ref, gt, near, far, border, n=40):
    """The best single plane for the reference (an oracle: it looks at the reference), dense then refined."""
    k = ref.camera.intrinsics
    score = lambda f: psnr(player.render(ref.camera.pose, intrinsics=k, focus=float(f)).rgb, gt, border)  # noqa: E731
    inv = np.linspace(1 / far, 1 / near, n)
    sc = [score(1 / x) for x in inv]
    i = int(np.argmax(sc))
    fine = np.linspace(inv[max(i - 1, 0)], inv[min(i + 1, n - 1)], 9)
    return max(max(sc), max(score(1 / x) for x in fine))


@pytest.fixture(scope="module")
def synthetic(tmp_path_factory):
    root = tmp_path_factory.mktemp("focus")
    cams = grid(n=7, spacing=0.05, res=48, f=48.0)
    js = write_transforms(root / "src", cams, [two_planes(c) for c in cams])
    from lfplay.importers import import_transforms

    import_transforms(js, root / "a", holdout=["f24"], surface="plane", depth="none")
    return root / "a"


def test_tuned_focus_within_0_3_db_of_the_best_plane_on_a_synthetic_asset(synthetic, tmp_path):
    a = tmp_path / "a"
    shutil.copytree(synthetic, a)
    seen = []
    rec = tune_focus(a, progress=lambda d, p: seen.append((d, p)))["focus"]
    assert rec["method"] == "cross-validation" and len(seen) == len(rec["candidates"]) >= focus_mod.COARSE
    player = lfplay.open(a)
    assert player.focus_distance == rec["distance"] and player.focus_source.startswith("cross-validation")
    ref = read_asset(a).references[0]
    gt = ref.load()
    p_def = psnr(player.render(ref.camera.pose, intrinsics=ref.camera.intrinsics, focus="plane").rgb, gt, 4)
    p_best = best_plane(player, ref, gt, 1.0, 3.0, 4)
    assert p_def >= p_best - 0.3, (rec["distance"], p_def, p_best)


def test_tuned_focus_within_0_3_db_of_the_best_plane_on_a_small_hci_crop(tmp_path):
    from hci_small import downscale_hci

    from lfplay.importers import import_hci
    from lfplay.importers.hci import hci_bracket, read_hci_config

    small = downscale_hci(shared_data("hci/antinous"), tmp_path / "s", 4)
    import_hci(small, tmp_path / "a", depth="none")
    rec = tune_focus(tmp_path / "a")["focus"]
    assert rec["range_from"] == "the data's disparity range"
    player = lfplay.open(tmp_path / "a")
    ref = read_asset(tmp_path / "a").references[0]
    gt = ref.load()
    p_def = psnr(player.render(ref.camera.pose, intrinsics=ref.camera.intrinsics, focus="plane").rgb, gt, 8)
    near, far = hci_bracket(read_hci_config(small))
    p_best = best_plane(player, ref, gt, near, far, 8)
    assert p_def >= p_best - 0.3, (rec["distance"], p_def, p_best)


def test_a_player_opening_a_tuned_asset_searches_nothing(synthetic, tmp_path, monkeypatch):
    a = tmp_path / "a"
    shutil.copytree(synthetic, a)
    recs = tune_focus(a)
    rec = recs["focus"]
    assert recs["depth_aperture"] is None and "depth_aperture" not in json.loads((a / MANIFEST).read_text())  # no depth

    def no_search(*_a, **_k):
        raise AssertionError("a Player searched for the focus plane")

    monkeypatch.setattr(focus_mod, "choose", no_search)
    monkeypatch.setattr(focus_mod._Scorer, "mse", no_search)
    player = lfplay.open(a)
    assert player.focus_distance == rec["distance"]
    ref = player.asset.references[0]
    f = player.render(ref.camera.pose, intrinsics=ref.camera.intrinsics, focus="plane")
    assert f.coverage.mean() > 0.5
    # an older asset (no focus record) falls back to its focus_distance, without a search either
    m = json.loads((a / MANIFEST).read_text())
    del m["focus"]
    m["focus_distance"] = 1.7
    (a / MANIFEST).write_text(json.dumps(m))
    player = lfplay.open(a)
    assert player.focus_distance == 1.7 and "focus_distance" in player.focus_source


@pytest.fixture(scope="module")
def with_depth(tmp_path_factory):
    """A 5x5 rig of a textured plane with per-camera depth (a capture's kind of asset)."""
    from lfplay.asset.writer import AssetWriter
    from lfplay.geometry.rig import load_rig

    rig = load_rig({"kind": "planar", "nx": 5, "ny": 5, "spacing": [0.05, 0.05], "resolution": [48, 48],
                    "fov_y_deg": 40.0, "position": [0, 0, 0], "look_at": [0, 0, -1]})
    out = tmp_path_factory.mktemp("depth") / "a"
    rgb, z = [], []
    for c in rig.cameras:
        o, d = c.rays()
        t = (-1.5 - o[..., 2]) / d[..., 2]
        rgb.append(texture(*(o + d * t[..., None])[..., :2].transpose(2, 0, 1)).astype(np.float32))
        z.append(c.project(o + d * t[..., None])[1].astype(np.float32))
    with AssetWriter(out, rig.cameras, rig.surface, rig_spec=rig.spec) as w:
        w.add_frame(np.stack(rgb), np.stack(z))
    return out


def test_the_depth_aperture_is_stored_and_a_player_searches_none(with_depth, tmp_path, monkeypatch):
    """``tune_focus(..., focus=False)`` (what capture runs) stores the depth-mode aperture that
    an untuned Player would choose on its first depth render; a Player of the tuned asset
    renders depth mode without any cross-validation, with that aperture."""
    from lfplay.playback import crossval

    a = tmp_path / "a"
    shutil.copytree(with_depth, a)
    untuned = lfplay.open(a)
    chosen = untuned.depth_aperture
    recs = tune_focus(a, focus=False)
    ap = recs["depth_aperture"]
    assert recs["focus"] is None and "focus" not in json.loads((a / MANIFEST).read_text())
    assert (ap["radius"], ap["exponent"], ap["scores"]) == (chosen["radius"], chosen["exponent"], chosen["scores"])
    assert ap["method"] == "cross-validation" and ap["cameras"] and all(isinstance(n, str) for n in ap["cameras"])
    assert json.loads((a / MANIFEST).read_text())["depth_aperture"] == ap

    def no_search(*_a, **_k):
        raise AssertionError("a Player cross-validated the depth aperture")

    monkeypatch.setattr(crossval, "choose", no_search)
    player = lfplay.open(a)
    pose = player.default_pose
    f = player.render(pose, 32, 32, focus="depth")
    assert player.depth_aperture["radius"] == ap["radius"] and f.coverage.mean() > 0.5
    kw = dict(aperture_radius=ap["radius"] * untuned.state(0, need_depth=True).spacing, aperture_exponent=ap["exponent"])
    assert np.array_equal(f.rgb, untuned.render(pose, 32, 32, focus="depth", **kw).rgb)


def test_the_noise_estimate_is_stored_and_a_player_estimates_none(with_depth, tmp_path, monkeypatch):
    """``tune_focus`` stores the colour's noise estimate that an untuned Player would make on
    its first depth render; a Player of the tuned asset makes none, and renders the same."""
    import lfplay.playback.choices as choices_mod

    a = tmp_path / "a"
    shutil.copytree(with_depth, a)
    untuned = lfplay.open(a)
    sigma = untuned.noise_sigma
    pose = untuned.default_pose
    want = untuned.render(pose, 32, 32, focus="depth").rgb
    recs = tune_focus(a, focus=False)
    assert recs["noise_sigma"] == pytest.approx(sigma, rel=1e-12, abs=0.0)
    assert json.loads((a / MANIFEST).read_text())["noise_sigma"] == recs["noise_sigma"]

    def no_estimate(*_a, **_k):
        raise AssertionError("a Player estimated the noise")

    monkeypatch.setattr(choices_mod, "estimate_sigma", no_estimate)
    player = lfplay.open(a)
    assert player.noise_sigma == recs["noise_sigma"]
    assert np.array_equal(player.render(pose, 32, 32, focus="depth").rgb, want)


@pytest.mark.parametrize("value,message", [(-0.1, "noise_sigma"), (1.5, "noise_sigma"), ("0.01", "noise_sigma"),
                                           (float("nan"), "noise_sigma")])
def test_the_noise_estimate_is_validated_when_read(with_depth, tmp_path, value, message):
    a = tmp_path / "a"
    shutil.copytree(with_depth, a)
    m = json.loads((a / MANIFEST).read_text())
    m["noise_sigma"] = value
    (a / MANIFEST).write_text(json.dumps(m))
    with pytest.raises(Error, match=message):
        read_asset(a)


@pytest.mark.parametrize("field,value,message", [
    ("radius", 0.0, "depth_aperture.radius"), ("radius", "2", "depth_aperture.radius"),
    ("exponent", -1.0, "depth_aperture.exponent"), ("method", "guess", "depth_aperture.method"),
    ("pixels", -3, "depth_aperture.pixels"), ("scores", [float("nan")], r"depth_aperture.scores\[0\]"),
    ("cameras", [3], "depth_aperture.cameras"),
])
def test_the_depth_aperture_record_is_validated_when_read(with_depth, tmp_path, field, value, message):
    a = tmp_path / "a"
    shutil.copytree(with_depth, a)
    tune_focus(a, focus=False)
    m = json.loads((a / MANIFEST).read_text())
    m["depth_aperture"][field] = value
    (a / MANIFEST).write_text(json.dumps(m))
    with pytest.raises(Error, match=message):
        read_asset(a)


@pytest.mark.parametrize("field,value,message", [
    ("distance", float("nan"), "focus.distance"), ("distance", -1.0, "focus.distance"),
    ("distance", "2", "focus.distance"), ("method", "guess", "focus.method"),
    ("range", [2.0, 1.0], "focus.range"), ("range", [0.0, 1.0], r"focus.range\[0\]"),
    ("range", [1.0, float("inf")], r"focus.range\[1\]"), ("psnr_db", None, "focus.psnr_db"),
    ("candidates", [[1.0]], r"focus.candidates\[0\]"), ("candidates", [[-1.0, 30.0]], r"focus.candidates\[0\]\[0\]"),
    ("cameras", [3], "focus.cameras"),
])
def test_the_focus_record_is_validated_when_read(synthetic, tmp_path, field, value, message):
    a = tmp_path / "a"
    shutil.copytree(synthetic, a)
    tune_focus(a)
    m = json.loads((a / MANIFEST).read_text())
    m["focus"][field] = value
    (a / MANIFEST).write_text(json.dumps(m))
    with pytest.raises(Error, match=message):
        read_asset(a)


def test_focus_distance_and_record_must_agree_and_focus_range_is_checked(synthetic, tmp_path):
    a = tmp_path / "a"
    shutil.copytree(synthetic, a)
    tune_focus(a)
    m = json.loads((a / MANIFEST).read_text())
    (a / MANIFEST).write_text(json.dumps({**m, "focus_distance": m["focus"]["distance"] * 2}))
    with pytest.raises(Error, match="focus.distance.*differs from focus_distance"):
        read_asset(a)
    (a / MANIFEST).write_text(json.dumps({**m, "focus_range": [3.0, -1.0]}))
    with pytest.raises(Error, match=r"focus_range\[1\]"):
        read_asset(a)


def test_lfplay_tune_prints_the_candidates_and_updates_the_asset_atomically(synthetic, tmp_path, capsys, monkeypatch):
    from lfplay.cli.app import main

    a = tmp_path / "a"
    shutil.copytree(synthetic, a)
    before = (a / MANIFEST).read_text()
    assert "focus" not in json.loads(before)
    assert main(["tune", str(a)]) == 0
    out = capsys.readouterr().out
    planes = [ln for ln in out.splitlines() if ln.strip().startswith("plane ")]
    m = json.loads((a / MANIFEST).read_text())
    assert len(planes) == len(m["focus"]["candidates"]) and "chose" in out
    assert m["focus_distance"] == m["focus"]["distance"]
    assert main(["info", str(a)]) == 0
    assert "from cross-validation on" in capsys.readouterr().out
    # a write that fails its check replaces nothing and leaves nothing beside the asset
    now = (a / MANIFEST).read_text()
    import lfplay.asset.writer as W

    def broken(folder, **kw):
        raise Error(f"{folder}: broken on purpose")

    monkeypatch.setattr(W, "validate_folder", broken)
    assert main(["tune", str(a)]) == 2
    err = capsys.readouterr().err
    assert "nothing was replaced" in err and "Traceback" not in err
    assert (a / MANIFEST).read_text() == now and sorted(p.name for p in tmp_path.iterdir()) == ["a"]
    monkeypatch.undo()
    # bad input: exit 2, one line, no traceback
    assert main(["tune", str(tmp_path / "missing")]) == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err and "missing" in err
    m["focus"]["distance"] = -1
    (a / MANIFEST).write_text(json.dumps(m))
    assert main(["tune", str(a)]) == 2
    err = capsys.readouterr().err
    assert "focus.distance" in err and "Traceback" not in err


def test_a_manifest_update_decodes_frames_only_where_they_could_have_changed(synthetic, tmp_path, monkeypatch):
    """``update_manifest`` of the tune's fields over hard-linked files checks the manifest alone;
    where a file had to be copied, or another field changes, the frames are decoded too, and a
    broken copy still replaces nothing."""
    import os

    import lfplay.asset.writer as W

    a = tmp_path / "a"
    shutil.copytree(synthetic, a)
    seen = []
    real = W.validate_folder

    def spy(folder, **kw):
        seen.append(kw.get("frames", True))
        return real(folder, **kw)

    monkeypatch.setattr(W, "validate_folder", spy)
    W.update_manifest(a, {"focus_distance": 0.7})
    assert seen == [False] and read_asset(a).manifest["focus_distance"] == 0.7
    W.update_manifest(a, {"focus_distance": 0.8, "fps": 12.0})
    assert seen == [False, True] and read_asset(a).manifest["fps"] == 12.0

    def no_link(src, dst):
        raise OSError("no hard links here")

    monkeypatch.setattr(os, "link", no_link)
    W.update_manifest(a, {"focus_distance": 0.9})
    assert seen == [False, True, True] and read_asset(a).manifest["focus_distance"] == 0.9
    # a copied frame file that does not decode: the update replaces nothing
    before = (a / MANIFEST).read_text()
    real_copy = shutil.copy2

    def bad_copy(src, dst, **kw):
        real_copy(src, dst, **kw)
        if str(src).endswith(".png") and "color" in os.path.basename(str(src)):
            with open(dst, "r+b") as f:
                f.truncate(64)

    monkeypatch.setattr(shutil, "copy2", bad_copy)
    with pytest.raises(Error, match="nothing was replaced"):
        W.update_manifest(a, {"focus_distance": 1.1})
    assert (a / MANIFEST).read_text() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a"]
