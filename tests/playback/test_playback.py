"""Playback against ground truth: the built-in path tracer's direct renders."""

from __future__ import annotations

import numpy as np
import pytest

import lfplay
from lfplay.capture import scenes
from lfplay.eval.metrics import psnr
from lfplay.geometry.camera import Camera


@pytest.mark.slow  # the occlusion capture fixture takes ~13 s
def test_capture_camera_pose_reproduces_its_image(plane_asset, occlusion_asset):
    for path in (plane_asset, occlusion_asset):
        p = lfplay.open(path)
        colour = p.asset.load_color(0)
        for c in (0, 7, 12):
            cam = p.asset.cameras[c]
            for focus in ("depth", "plane"):
                f = p.render(cam.pose, intrinsics=cam.intrinsics, focus=focus)
                assert psnr(f.rgb, colour[c]) >= 50.0, (path.name, c, focus)


def test_focus_plane_at_true_depth(plane_asset):
    p = lfplay.open(plane_asset)
    assert p.focus_distance == pytest.approx(2.0)
    vals = []
    for ref in p.asset.references:
        f = p.render(ref.camera.pose, intrinsics=ref.camera.intrinsics, focus=2.0)
        vals.append(psnr(f.rgb, ref.load()))
    assert min(vals) >= 40.0, vals


@pytest.mark.slow  # the occlusion capture fixture takes ~13 s
def test_depth_focus_beats_every_single_focus_plane(occlusion_asset):
    p = lfplay.open(occlusion_asset)
    refs = p.asset.references
    names = {r.name for r in refs}
    assert {"between", "behind"} <= names
    depth = {r.name: psnr(p.render(r.camera.pose, intrinsics=r.camera.intrinsics, focus="depth").rgb, r.load()) for r in refs}
    assert min(depth.values()) >= 32.0, depth
    near, far = p.asset.depth_range
    for f in np.geomspace(near, far, 7):
        plane = [psnr(p.render(r.camera.pose, intrinsics=r.camera.intrinsics, focus=float(f)).rgb, r.load()) for r in refs]
        assert np.mean(plane) < np.mean(list(depth.values())) - 3.0


@pytest.mark.slow  # the occlusion capture fixture takes ~13 s
def test_occlusion_aware_search_beats_the_seeds_bisection(occlusion_asset):
    p = lfplay.open(occlusion_asset)
    ours, seed = [], []
    for r in p.asset.references:
        gt = r.load()
        ours.append(psnr(p.render(r.camera.pose, intrinsics=r.camera.intrinsics, focus="depth").rgb, gt))
        seed.append(psnr(p.render(r.camera.pose, intrinsics=r.camera.intrinsics, focus="depth", search="bisect",
                                  occlusion=False).rgb, gt))
    assert np.mean(ours) > np.mean(seed) + 0.5, (ours, seed)


@pytest.mark.slow  # the occlusion capture fixture takes ~13 s
def test_depth_output_matches_the_scene(occlusion_asset):
    p = lfplay.open(occlusion_asset)
    ref = next(r for r in p.asset.references if r.name == "behind")
    f = p.render(ref.camera.pose, intrinsics=ref.camera.intrinsics, focus="depth")
    _, z = scenes.render(scenes.get("occlusion"), Camera(ref.camera.pose, ref.camera.intrinsics), spp=1)
    _, d = Camera(ref.camera.pose, ref.camera.intrinsics).rays()
    gt = z / (d @ ref.camera.pose.forward)
    ok = np.isfinite(gt) & (f.coverage > 0.5)
    rel = np.abs(f.depth[ok] - gt[ok]) / gt[ok]
    assert np.median(rel) < 0.01
    assert np.isfinite(f.depth).all() and np.isfinite(f.rgb).all()


@pytest.mark.slow  # the occlusion capture fixture takes ~13 s
def test_render_is_deterministic_and_well_formed(occlusion_asset):
    p = lfplay.open(occlusion_asset)
    pose = lfplay.Pose.look_at((0.03, 0.02, 3.2), (0, 0, 0))
    a = p.render(pose, width=64, height=48, fov_y_deg=35.0, focus="depth")
    b = p.render(pose, width=64, height=48, fov_y_deg=35.0, focus="depth")
    assert a.rgb.shape == (48, 64, 3) and a.depth.shape == (48, 64) and a.coverage.shape == (48, 64)
    assert a.rgb.dtype == np.float32
    assert np.array_equal(a.rgb, b.rgb) and np.array_equal(a.depth, b.depth) and np.array_equal(a.coverage, b.coverage)
    assert 0.0 <= a.rgb.min() and a.rgb.max() <= 1.0 and 0.0 <= a.coverage.min() and a.coverage.max() <= 1.0


@pytest.mark.parametrize("kwargs,field", [
    (dict(width=0), "width"), (dict(height=-3), "height"), (dict(fov_y_deg=0.0), "fov_y_deg"),
    (dict(fov_y_deg=float("nan")), "fov_y_deg"), (dict(focus="sharp"), "focus"), (dict(focus=-1.0), "focus"),
    (dict(focus=float("inf")), "focus"), (dict(aperture_radius=0.0), "aperture_radius"),
    (dict(aperture_exponent=-1.0), "aperture_exponent"), (dict(iterations=0), "iterations"),
    (dict(t=float("nan")), "t"), (dict(search="newton"), "search"),
])
def test_bad_render_arguments_raise_error_naming_them(plane_asset, kwargs, field):
    p = lfplay.open(plane_asset)
    with pytest.raises(lfplay.Error, match=field):
        p.render(p.default_pose, **kwargs)


def test_bad_poses_raise_error():
    with pytest.raises(lfplay.Error, match="position"):
        lfplay.Pose((0, float("nan"), 0))
    with pytest.raises(lfplay.Error, match="orientation"):
        lfplay.Pose((0, 0, 0), (0, 0, 0, 0))
    with pytest.raises(lfplay.Error):
        lfplay.Pose.look_at((0, 0, 0), (0, 0, 0))
