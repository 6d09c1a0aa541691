"""The built-in Warp path tracer and scenes (lfplay.capture.scenes)."""

import math

import numpy as np
import pytest

from lfplay.capture import scenes
from lfplay.errors import Error
from lfplay.geometry.camera import Camera, Intrinsics
from lfplay.geometry.pose import Pose


def _cam(pose, res=32, fov=40.0):
    return Camera(pose, Intrinsics.from_fov(res, res, fov))


def _default_cam(scene, res=32):
    return _cam(scene.default_view, res, scene.suggested_rig["fov_y_deg"])


def test_registry():
    ns = scenes.names()
    assert ns[0] == "occlusion"
    assert set(ns) >= {"occlusion", "plane", "animated", "object", "room"}
    for n in ns:
        s = scenes.get(n)
        assert s.name == n and s.description
        assert s.frames >= 1 and s.fps > 0
        near, far = s.depth_range
        assert 0 < near < far
        assert isinstance(s.default_view, Pose)
        r = s.suggested_rig
        assert r["kind"] in ("planar", "sphere")
        assert len(r["resolution"]) == 2 and r["fov_y_deg"] > 0
    assert scenes.get("animated").frames == 48 and scenes.get("animated").fps == 24.0
    assert scenes.get("object").suggested_rig["facing"] == "in"
    assert scenes.get("room").suggested_rig["facing"] == "out"
    assert scenes.get("occlusion").suggested_rig["kind"] == "planar"
    with pytest.raises(Error, match="occlusion"):
        scenes.get("nope")


def test_deterministic_finite_and_in_range():
    s = scenes.get("occlusion")
    cam = _default_cam(s)
    a, da = scenes.render(s, cam, spp=8, seed=3)
    b, db = scenes.render(s, cam, spp=8, seed=3, threads=1)
    assert a.dtype == np.float32 and a.shape == (32, 32, 3)
    assert da.dtype == np.float32 and da.shape == (32, 32)
    assert np.array_equal(a, b) and np.array_equal(da, db)
    assert np.all(np.isfinite(a)) and a.min() >= 0.0 and a.max() <= 1.0
    assert 0.1 < a.mean() < 0.9  # neither black nor blown out
    c, _ = scenes.render(s, cam, spp=8, seed=4)
    assert not np.array_equal(a, c)


def test_all_scenes_render():
    for n in scenes.names():
        s = scenes.get(n)
        frames = [0, s.frames - 1]
        imgs = []
        for f in frames:
            rgb, d = scenes.render(s, _default_cam(s, 24), spp=2, frame=f, bounces=1)
            assert np.all(np.isfinite(rgb)) and 0.0 <= rgb.min() and rgb.max() <= 1.0
            assert 0.05 < rgb.mean() < 0.95, n
            assert not np.any(np.isnan(d)) and np.all(d > 0)
            fin = d[np.isfinite(d)]
            assert fin.size > 0, n
            near, far = s.depth_range
            assert near <= fin.min() and fin.max() <= far, n  # default views lie near the rig
            imgs.append(rgb)
        if s.frames > 1:
            assert not np.array_equal(imgs[0], imgs[1])


def test_plane_depth_fronto_parallel():
    s = scenes.get("plane")
    dist = s.plane_distance
    assert dist == pytest.approx(2.0)
    cam = Camera(Pose.look_at((0.1, -0.05, dist), (0.1, -0.05, 0.0)), Intrinsics.from_fov(48, 40, 40.0))
    _, d = scenes.render(s, cam, spp=1, bounces=0)
    assert np.all(np.isfinite(d))
    np.testing.assert_allclose(d, dist, rtol=1e-4)
    _, r = scenes.render(s, cam, spp=1, bounces=0, depth_kind="range")
    _, dirs = cam.rays()
    cosang = -(dirs @ cam.pose.rotation)[..., 2]  # cos of angle to the optical axis
    np.testing.assert_allclose(r * cosang, dist, rtol=1e-4)
    assert r.max() > d.max() * 1.05


def test_plane_depth_tilted():
    s = scenes.get("plane")
    eye = np.array([0.0, 0.0, 2.0])
    cam = Camera(Pose.look_at(eye, (0.6, 0.2, 0.0)), Intrinsics.from_fov(32, 32, 30.0))
    _, z = scenes.render(s, cam, spp=1, bounces=0)
    _, t = scenes.render(s, cam, spp=1, bounces=0, depth_kind="range")
    o, dirs = cam.rays()
    # Exact ray-plane intersection with z = 0.
    t_true = -o[..., 2] / dirs[..., 2]
    np.testing.assert_allclose(t, t_true, rtol=1e-4)
    cos_to_axis = dirs @ cam.pose.forward
    np.testing.assert_allclose(z, t_true * cos_to_axis, rtol=1e-4)
    # Tilted: z-depth varies across the image, unlike the fronto-parallel case.
    assert z.max() - z.min() > 0.1


def test_sky_is_inf_depth():
    s = scenes.get("occlusion")
    cam = _cam(Pose.look_at((0, 0, 3), (0, 10, 3.01)), 16, 30.0)  # straight up
    rgb, d = scenes.render(s, cam, spp=2, bounces=0)
    assert np.all(np.isinf(d))
    assert rgb.mean() > 0.05 and rgb[..., 2].mean() > rgb[..., 0].mean()  # blue-ish sky
    _, d2 = scenes.render(s, _default_cam(s), spp=1, bounces=0)
    assert np.isinf(d2[0]).any() and np.isfinite(d2[-1]).all()  # sky above the wall, ground below


def test_noise_between_seeds_is_small():
    s = scenes.get("occlusion")
    cam = _default_cam(s, 32)
    a, _ = scenes.render(s, cam, spp=64, seed=0)
    b, _ = scenes.render(s, cam, spp=64, seed=1)
    rmse = float(np.sqrt(np.mean((a - b) ** 2)))
    assert 0 < rmse < 0.012
    p = scenes.get("plane")
    cam = _default_cam(p, 32)
    a, _ = scenes.render(p, cam, spp=32, seed=0)
    b, _ = scenes.render(p, cam, spp=32, seed=1)
    assert float(np.sqrt(np.mean((a - b) ** 2))) < 0.005


def test_sunlit_brighter_than_shadow():
    s = scenes.get("occlusion")
    # Look straight down at the ground near the tall box; the sun comes from +x, +y, +z, so
    # the box's shadow falls towards -x, -z of it.
    sun = np.array(s.lighting.sun_direction, float)
    sun /= np.linalg.norm(sun)
    box = np.array([-0.15, -0.5, -1.4])
    # ground point in the shadow: go from the box centre (0.7 m up) away from the sun to the ground
    top = box + np.array([0, 0.7, 0])
    t = 0.7 / sun[1]
    shadow_pt = top - sun * t
    lit_pt = box + np.array([1.2, 0.0, 0.8])
    vals = []
    for pt in (shadow_pt, lit_pt):
        cam = _cam(Pose.look_at(pt + np.array([0.0, 0.8, 0.0]), pt, up=(0, 0, -1)), 8, 5.0)
        rgb, d = scenes.render(s, cam, spp=16)
        assert np.allclose(d, 0.8, rtol=0.05)
        vals.append(rgb.mean())
    assert vals[1] > vals[0] + 0.15


def test_sun_facing_face_brighter():
    # The plane facing the sun (from +z) is lit; seen from behind it is in its own shadow.
    s = scenes.get("plane")
    front, _ = scenes.render(s, _cam(Pose.look_at((0, 0, 1), (0, 0, 0)), 8), spp=8)
    back, _ = scenes.render(s, _cam(Pose.look_at((0, 0, -1), (0, 0, 0)), 8), spp=8)
    assert front.mean() > back.mean() + 0.2


def test_bad_arguments():
    s = scenes.get("plane")
    cam = _cam(Pose(), 8)
    for kw, name in [
        (dict(spp=0), "spp"),
        (dict(spp=2.5), "spp"),
        (dict(frame=1), "frame"),
        (dict(frame=-1), "frame"),
        (dict(bounces=-1), "bounces"),
        (dict(seed=-3), "seed"),
        (dict(threads=0), "threads"),
        (dict(depth_kind="euclid"), "depth_kind"),
    ]:
        with pytest.raises(Error, match=name):
            scenes.render(s, cam, **kw)
    with pytest.raises(Error, match="camera"):
        scenes.render(s, "not a camera")
    with pytest.raises(Error, match="scene"):
        scenes.render(42, cam)
    with pytest.raises(Error, match="frame"):
        scenes.render(scenes.get("animated"), cam, frame=48)
    assert issubclass(Error, ValueError)


def test_animated_frames_differ_and_are_cached():
    s = scenes.get("animated")
    cam = _default_cam(s, 24)
    a, da = scenes.render(s, cam, spp=2, frame=0, bounces=0)
    b, db = scenes.render(s, cam, spp=2, frame=24, bounces=0)
    assert np.abs(a - b).mean() > 0.01
    assert not np.array_equal(da, db)  # geometry moved
    assert s.geometry(0) is s.geometry(0)


def test_object_fits_and_room_is_closed():
    obj = scenes.get("object")
    pts = obj.geometry(0).arrays[0].numpy()
    assert np.linalg.norm(pts, axis=1).max() < 0.65
    room = scenes.get("room")
    for k in range(6):
        a = 2 * math.pi * k / 6
        cam = _cam(Pose.look_at((0, 0.2, 0), (math.cos(a), 0.5 * math.sin(3 * a), math.sin(a))), 8, 60.0)
        rgb, d = scenes.render(room, cam, spp=1, bounces=0)
        assert np.all(np.isfinite(d)) and d.max() < 4.0
