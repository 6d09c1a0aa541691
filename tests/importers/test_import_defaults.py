"""Defaults that fit the data: photo-consistent focus, the surface that covers the views,
the capture's up, lens models undistorted at import."""

import math
import re

import numpy as np
import pytest
from conftest import shared_data

import lfplay
from lfplay import Camera, Intrinsics, Pose
from lfplay.asset.images import read_image
from lfplay.asset.reader import read_asset
from lfplay.geometry.paths import path_from_json
from lfplay.importers import fit_surface, import_hci, import_transforms
from lfplay.importers.lens import distort, undistort_image
from transforms_scene import grid, plane_rgb, two_planes, write_transforms


def psnr(a, b, border=4):
    e = (np.asarray(a, np.float64) - b)[border:-border, border:-border]
    return float(10 * np.log10(1 / np.mean(e ** 2)))


# -------------------------------------------------------------------------------- focus
@pytest.mark.parametrize("z_plane", [-4.0, -0.5])
def test_depthless_import_focuses_on_the_scene_whatever_its_scale(tmp_path, z_plane):
    """A depthless transforms import (--depth none) focuses on the scene, not at a fixed 1.0,
    whatever its scale."""
    cams = grid(spacing=0.1 * abs(z_plane))
    js = write_transforms(tmp_path / "src", cams, [plane_rgb(c, z_plane) for c in cams])
    rep = import_transforms(js, tmp_path / "a", holdout=["f04"], depth="none")
    assert rep.focus["distance"] == pytest.approx(abs(z_plane), rel=0.03)
    assert "leave-one-out" in rep.focus["criterion"] and "default focus" in rep.summary()
    player = lfplay.open(tmp_path / "a")
    assert player.focus_distance == pytest.approx(abs(z_plane), rel=0.03)
    ref = read_asset(tmp_path / "a").references[0]
    f = player.render(ref.camera.pose, intrinsics=ref.camera.intrinsics, focus="plane",
                      aperture_radius=0.15 * abs(z_plane))
    assert psnr(f.rgb, ref.load()) > 35


# ------------------------------------------------------------------------------ surface
def ring(n=24, radius=2.0, heights=3, arc=2 * math.pi, facing="in", res=24):
    k = Intrinsics(res, res, 30.0, 30.0, res / 2, res / 2)
    cams = []
    for i in range(n):
        phi = arc * i / n
        th = math.pi / 2 - (0.3 * (i % heights) / max(heights - 1, 1) if heights > 1 else 0.0)
        p = radius * np.array([math.sin(th) * math.cos(phi), math.cos(th), math.sin(th) * math.sin(phi)])
        target = np.zeros(3) if facing == "in" else 2 * p
        cams.append(Camera(Pose.look_at(p, target, (0, 1, 0)), k, f"r{i:02d}"))
    return cams


def test_surface_is_the_one_that_covers_the_views():
    _, name, _, fit = fit_surface(grid())
    assert name == "plane" and fit["reason"].startswith("plane")
    for facing in ("in", "out"):
        _, name, _, fit = fit_surface(ring(facing=facing))
        cov = fit["coverage"]
        assert name == f"sphere-{facing}" and cov[name] > cov["plane"] + 0.2, fit
        assert "covers the cameras' views better" in fit["reason"] and f"sphere-{facing}" in fit["reason"]
    # an arc at one height around an object (the fox): the choice is the better-covering one, said why
    _, name, _, fit = fit_surface(ring(n=30, heights=1, arc=math.pi / 2))
    cov = fit["coverage"]
    assert name == "sphere-in" and cov["sphere-in"] > cov["plane"] + 0.2 and f"{100 * cov[name]:.0f} %" in fit["reason"]
    # the user's choice wins, and says so
    _, name, _, fit = fit_surface(ring(), "plane")
    assert name == "plane" and "chosen by the user" in fit["reason"]


def test_import_report_says_why(tmp_path):
    cams = ring(n=16, facing="in")
    imgs = [np.full((24, 24, 3), 0.1 + 0.05 * (i % 5), np.float32) for i in range(len(cams))]
    js = write_transforms(tmp_path / "src", cams, imgs)
    rep = import_transforms(js, tmp_path / "a")
    assert rep.surface == "sphere-in" and "surface choice: sphere-in" in rep.summary()
    assert read_asset(tmp_path / "a").manifest["import"]["surface_reason"] == rep.surface_reason


# ----------------------------------------------------------------------------------- up
def test_z_up_capture_plays_upright(tmp_path):
    """A COLMAP/Blender-style z-up capture: an arc of cameras around the origin, up +z."""
    k = Intrinsics(24, 24, 30.0, 30.0, 12.0, 12.0)
    cams = []
    for i in range(12):
        a = math.radians(-40 + 80 * i / 11)
        p = np.array([3 * math.cos(a), 3 * math.sin(a), 0.8 + 0.1 * (i % 2)])
        cams.append(Camera(Pose.look_at(p, (0, 0, 0), up=(0, 0, 1)), k, f"c{i}"))
    rng = np.random.default_rng(0)
    js = write_transforms(tmp_path / "src", cams, [rng.random((24, 24, 3)).astype(np.float32) for _ in cams])
    import_transforms(js, tmp_path / "a")
    player = lfplay.open(tmp_path / "a")
    assert player.up @ np.array([0, 0, 1.0]) > 0.95
    assert player.default_pose.rotation[:, 1] @ player.up > 0.9  # not sideways
    path = path_from_json({"keyframes": [{"t": 0, "position": [4, 0, 1], "look_at": [0, 0, 0]},
                                         {"t": 1, "position": [4, 1, 1], "look_at": [0, 0, 0]}]}, up=player.up)
    assert path.pose_at(0.5).rotation[:, 1] @ np.array([0, 0, 1.0]) > 0.95
    assert player.look_at([4, 0, 1], [0, 0, 0]).rotation[:, 1] @ np.array([0, 0, 1.0]) > 0.95
    # Pose.look_at keeps its explicit up (+y by default); paths without an asset too
    assert Pose.look_at([4, 0, 1], [0, 0, 0]).rotation[:, 1] @ np.array([0, 1.0, 0]) > 0.95
    p0 = path_from_json({"keyframes": [{"t": 0, "position": [4, 0, 1], "look_at": [0, 0, 0]}]})
    assert p0.pose_at(0).rotation[:, 1] @ np.array([0, 1.0, 0]) > 0.95


def test_hci_records_its_up(tmp_path):
    src = shared_data("hci/antinous")
    from hci_small import downscale_hci  # tests/ is on the path (conftest)

    from lfplay.importers.hci import read_hci_config

    small = downscale_hci(src, tmp_path / "s", 8)
    import_hci(small, tmp_path / "a", depth="none")
    player = lfplay.open(tmp_path / "a")
    want = read_hci_config(small).center_pose.rotation[:, 1]
    np.testing.assert_allclose(player.up, want, atol=1e-9)
    assert want[2] > 0.9  # Blender's world is z-up: the HCI cameras' up is about +z
    assert player.default_pose.rotation[:, 1] @ want > 0.999


# --------------------------------------------------------------------------------- lens
def distorted_view(cam, lens, z_plane=-1.0):
    """The plane seen through ``lens``: each distorted pixel's undistorted ray, by fixed-point iteration."""
    k = cam.intrinsics
    uu, vv = np.meshgrid(np.arange(k.width) + 0.5, np.arange(k.height) + 0.5)
    xd, yd = (uu - k.cx) / k.fx, (vv - k.cy) / k.fy
    x, y = xd.copy(), yd.copy()
    for _ in range(200):  # x <- x + (target - distort(x))
        dx, dy = distort(x, y, lens)
        x, y = x + (xd - dx), y + (yd - dy)
    d = np.stack([x, -y, -np.ones_like(x)], -1) @ cam.pose.rotation.T
    d /= np.linalg.norm(d, axis=-1, keepdims=True)
    o = np.broadcast_to(cam.pose.position, d.shape)
    return plane_rgb(cam, z_plane, (o, d))


@pytest.mark.parametrize("model,coef", [("OPENCV", {"k1": -0.25, "k2": 0.08, "p1": 0.004, "p2": -0.003, "k3": -0.01}),
                                        ("OPENCV_FISHEYE", {"k1": 0.12, "k2": -0.03, "k3": 0.01, "k4": -0.002})])
def test_lens_models_undistorted_at_import(tmp_path, model, coef):
    cams = grid(res=48, f=44.0)
    lens = {"model": model, **coef}
    raw = [distorted_view(c, lens) for c in cams]
    js = write_transforms(tmp_path / "src", cams, raw, extra={"camera_model": model, **coef})
    rep = import_transforms(js, tmp_path / "a")
    assert any("undistorted in 9 of 9" in n for n in rep.notes)
    got = read_asset(tmp_path / "a").load_color(0)
    for i in (0, 4, 8):
        want = plane_rgb(cams[i], -1.0)
        assert psnr(got[i], want, 6) > 33, psnr(got[i], want, 6)
        assert psnr(raw[i], want, 6) < psnr(got[i], want, 6) - 8  # the raw photo is far off
    # undistort_image is the identity without a lens model
    assert undistort_image(raw[0], cams[0].intrinsics, None) is raw[0]


# ---------------------------------------------------------------------- HCI default focus
@pytest.mark.slow
@pytest.mark.parametrize("scene", ["backgammon", "antinous"])
def test_hci_default_focus_at_least_the_median_disparity_plane(tmp_path, scene, capsys):
    """The leave-one-out default focus plane is at least as good as the median-disparity plane."""
    src = shared_data(f"hci/{scene}")
    from lfplay.importers.common import read_pfm
    from lfplay.importers.hci import read_hci_config

    rep = import_hci(src, tmp_path / "a", depth="none")
    sc = read_hci_config(src)
    a = read_asset(tmp_path / "a")
    ref = a.references[0]
    gt = ref.load()
    player = lfplay.open(tmp_path / "a")
    med = float(sc.depth_from_disparity(np.array([np.median(read_pfm(src / "gt_disp_lowres.pfm"))]))[0])
    kw = dict(intrinsics=ref.camera.intrinsics, aperture_radius=1.01 * sc.baseline, aperture_exponent=4.0)
    p_def = psnr(player.render(ref.camera.pose, focus="plane", **kw).rgb, gt, 16)
    p_med = psnr(player.render(ref.camera.pose, focus=med, **kw).rgb, gt, 16)
    with capsys.disabled():
        print(f"\n{scene}: default focus {rep.focus['distance']:.4g} m {p_def:.2f} dB, "
              f"median-disparity plane {med:.4g} m {p_med:.2f} dB")
    assert p_def >= p_med - 0.1
    assert read_image(src / "input_Cam040.png").shape == gt.shape


# ------------------------------------------------------------------------ --depth auto
@pytest.fixture(scope="module")
def depthless(tmp_path_factory):
    cams = grid(n=5, spacing=0.05, res=48, f=48.0)
    return write_transforms(tmp_path_factory.mktemp("auto") / "src", cams, [two_planes(c) for c in cams])


def test_depth_auto_estimates_a_quick_overlapping_capture_and_it_helps(depthless, tmp_path):
    """The default (--depth auto) on photos with no depth: predicted fast here and the views
    overlap, so depth is estimated, and the held-out view scores better in depth mode than
    the same import's focus plane."""
    rep = import_transforms(depthless, tmp_path / "a", holdout=["f12"])
    da = rep.depth_auto
    assert da["estimated"] and da["overlap"] >= 0.9 and 0 < da["predicted_s"] <= da["max_s"], da
    assert rep.depth.startswith("per-camera (estimated") and any("--depth auto" in n for n in rep.notes)
    a = read_asset(tmp_path / "a")
    assert a.has_depth and a.manifest["import"]["depth_auto"] == da
    ref = a.references[0]
    gt = ref.load()
    p = lfplay.open(tmp_path / "a")
    k = ref.camera.intrinsics
    db_depth = psnr(p.render(ref.camera.pose, intrinsics=k, focus="depth").rgb, gt)
    db_plane = psnr(p.render(ref.camera.pose, intrinsics=k, focus="plane").rgb, gt)
    assert db_depth > db_plane + 1.0, (db_depth, db_plane)


def test_depth_auto_says_what_an_estimate_would_take_where_it_does_not_run(depthless, tmp_path, monkeypatch):
    """Predicted slower than AUTO_ESTIMATE_S (here: a limit of 0 s): no estimate, and a note
    names --depth estimate and its predicted time; --depth none neither estimates nor predicts."""
    from lfplay.importers import common

    monkeypatch.setattr(common, "AUTO_ESTIMATE_S", 0.0)
    rep = import_transforms(depthless, tmp_path / "a")
    assert rep.depth == "none" and not rep.depth_auto["estimated"] and rep.depth_auto["predicted_s"] > 0
    note = next(n for n in rep.notes if "--depth estimate takes about" in n)
    said = float(re.search(r"takes about ([0-9.]+) s here", note)[1])
    assert abs(said - rep.depth_auto["predicted_s"]) <= 0.51 and "photo sets" in note
    assert not read_asset(tmp_path / "a").has_depth
    rep = import_transforms(depthless, tmp_path / "b", depth="none")
    assert rep.depth_auto is None and rep.depth == "none"


def _ring():
    """Eight cameras on a ring, each looking straight out (45 degrees apart, 40 degree field of view)."""
    k = Intrinsics(48, 48, 48 / (2 * math.tan(math.radians(20))), 48 / (2 * math.tan(math.radians(20))), 24, 24)
    ring = []
    for i in range(8):
        a = 2 * math.pi * i / 8
        eye = np.array([0.1 * math.sin(a), 0.0, -0.1 * math.cos(a)])
        ring.append(Camera(Pose.look_at(eye, 2 * eye, [0, 1, 0]), k, f"r{i}"))
    return ring


def test_view_overlap_tells_a_grid_from_cameras_looking_apart():
    from lfplay.depth.cost import view_overlap

    assert view_overlap(grid(n=5, spacing=0.05, res=48, f=48.0), 2.0) == 1.0
    ring = _ring()
    assert view_overlap(ring, 2.0) < 0.2


def test_depth_auto_never_fails_an_import_of_views_that_cannot_be_matched(tmp_path):
    """Eight photos on a ring, each looking straight out (no two see the same scene): the
    default import succeeds colour-only and says why no depth was estimated."""
    ring = _ring()
    rng = np.random.default_rng(1)
    js = write_transforms(tmp_path / "src", ring, [rng.random((48, 48, 3)).astype(np.float32) for _ in ring])
    rep = import_transforms(js, tmp_path / "a")
    assert rep.depth == "none" and rep.depth_auto["estimated"] is False
    assert any("--depth estimate" in n or "no estimate" in n for n in rep.notes), rep.notes
    assert not read_asset(tmp_path / "a").has_depth
