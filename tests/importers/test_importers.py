"""Importers: transforms.json (written here), the HCI 4D benchmark and the Stanford archive (../shared/data)."""

import json
import math
from pathlib import Path

import numpy as np
import pytest
from lfplay.importers import (
    fit_surface,
    import_hci,
    import_stanford,
    import_transforms,
    parse_holdout,
    read_hci_config,
    read_pfm,
)

import lfplay
from lfplay import Camera, Error, Intrinsics, Pose
from lfplay.asset.images import read_exr, write_exr, write_png
from lfplay.asset.reader import read_asset

from conftest import SHARED_DATA as DATA  # noqa: E402  (LFPLAY_SHARED_DATA or ../shared/data)
HCI = DATA / "hci"
STANFORD = DATA / "stanford_lego_knights"


def psnr(a, b, border=16):
    a, b = a[border:-border, border:-border], b[border:-border, border:-border]
    return float(10 * np.log10(1.0 / np.mean((np.asarray(a, np.float64) - b) ** 2)))


# ----------------------------------------------------------------- analytic test scene
def texture(x, y):
    r = 0.5 + 0.25 * np.sin(9.0 * x + 1.1) + 0.2 * np.sin(7.0 * y + 3.0 * x)
    g = 0.5 + 0.3 * np.sin(8.0 * y - 5.0 * x + 0.5)
    b = 0.5 + 0.2 * np.cos(6.0 * x + 9.0 * y)
    return np.clip(np.stack([r, g, b], -1), 0, 1)


def plane_view(cam, z_plane=-1.0):
    o, d = cam.rays()
    t = (z_plane - o[..., 2]) / d[..., 2]
    p = o + d * t[..., None]
    _, z = cam.project(p)
    return texture(p[..., 0], p[..., 1]).astype(np.float32), z.astype(np.float32)


def write_transforms(root: Path, cams, depth="exr", per_frame_intrinsics=False, extension=False):
    """A nerfstudio-style transforms.json with images (and depth) of the analytic plane."""
    root.mkdir(parents=True, exist_ok=True)
    (root / "images").mkdir(exist_ok=True)
    k = cams[0].intrinsics
    data = {"camera_model": "OPENCV", "frames": []}
    if not per_frame_intrinsics:
        data.update(fl_x=k.fx, fl_y=k.fy, cx=k.cx, cy=k.cy, w=k.width, h=k.height)
    if depth == "png":
        data["depth_unit_scale_factor"] = 1e-4
    for i, cam in enumerate(cams):
        rgb, z = plane_view(cam)
        write_png(root / "images" / f"frame_{i:03d}.png", rgb)
        fr = {"file_path": f"images/frame_{i:03d}" + (".png" if extension else ""), "transform_matrix": cam.pose.matrix().tolist()}
        if per_frame_intrinsics:
            ki = cam.intrinsics
            fr.update(fl_x=ki.fx, fl_y=ki.fy, cx=ki.cx, cy=ki.cy, w=ki.width, h=ki.height)
        if depth == "exr":
            write_exr(root / "images" / f"depth_{i:03d}.exr", {"Z": z})
            fr["depth_file_path"] = f"images/depth_{i:03d}.exr"
        elif depth == "png":
            import imageio.v3 as iio

            iio.imwrite(root / "images" / f"depth_{i:03d}.png", np.round(z / 1e-4).astype(np.uint16))
            fr["depth_file_path"] = f"images/depth_{i:03d}.png"
        data["frames"].append(fr)
    (root / "transforms.json").write_text(json.dumps(data))
    return root / "transforms.json"


def grid_cameras(n=3, spacing=0.05, res=40):
    k = Intrinsics(res, res, 50.0, 50.0, res / 2, res / 2)
    return [Camera(Pose(((c - (n - 1) / 2) * spacing, ((n - 1) / 2 - r) * spacing, 0.0)), k, f"c{r}{c}")
            for r in range(n) for c in range(n)]


# ------------------------------------------------------------------------- transforms
@pytest.mark.parametrize("depth", ["exr", "png", None])
def test_transforms_planar_grid(tmp_path, depth):
    cams = grid_cameras()
    js = write_transforms(tmp_path / "src", cams, depth=depth, per_frame_intrinsics=(depth == "png"),
                          extension=(depth is None))
    rep = import_transforms(js, tmp_path / "asset", holdout=["frame_004"], depth="none" if depth is None else "auto")
    assert rep.surface == "plane" and rep.residual < 1e-9 and rep.cameras == 8 and rep.holdout == ["frame_004"]
    a = read_asset(tmp_path / "asset")
    assert len(a.cameras) == 8 and len(a.references) == 1
    assert a.manifest["import"]["format"] == "transforms" and a.manifest["import"]["surface"] == "plane"
    kept = [c for i, c in enumerate(cams) if i != 4]
    for got, want in zip(a.cameras, kept):
        np.testing.assert_allclose(got.pose.matrix(), want.pose.matrix(), atol=1e-9)
        assert got.intrinsics == want.intrinsics
    np.testing.assert_allclose(a.surface.normal, [0, 0, 1], atol=1e-9)
    ref = a.references[0]
    if depth is None:
        assert a.depth_files is None and a.focus_modes == ["plane"]
    else:
        d = a.load_depth(0)
        want = np.stack([plane_view(c)[1] for c in kept])
        tol = 1e-6 if depth == "exr" else 1e-4
        np.testing.assert_allclose(d, want, atol=tol)
    # the held-out centre from the other 8, focused on the plane (1 m)
    player = lfplay.open(tmp_path / "asset")
    f = player.render(ref.camera.pose, intrinsics=ref.camera.intrinsics, focus=1.0, aperture_radius=0.075,
                      aperture_exponent=4)
    assert psnr(f.rgb, ref.load(), border=4) > 40
    if depth is not None:
        f = player.render(ref.camera.pose, intrinsics=ref.camera.intrinsics, focus="depth", aperture_radius=0.075)
        assert psnr(f.rgb, ref.load(), border=4) > 40


def _ring(facing, n=24, radius=2.0, centre=(0.5, 0.2, -1.0)):
    cams = []
    k = Intrinsics(24, 24, 30.0, 30.0, 12.0, 12.0)
    c = np.asarray(centre)
    for i in range(n):
        phi = 2 * math.pi * i / n
        th = 0.5 + 0.6 * (i % 3) / 2  # several heights: not coplanar
        p = c + radius * np.array([math.sin(th) * math.cos(phi), math.cos(th), math.sin(th) * math.sin(phi)])
        target = c if facing == "in" else 2 * p - c
        cams.append(Camera(Pose.look_at(p, target), k, f"r{i}"))
    return cams


@pytest.mark.parametrize("facing", ["in", "out"])
def test_transforms_sphere_fit(tmp_path, facing):
    cams = _ring(facing)
    surf, name, resid, fit = fit_surface(cams)
    assert name == f"sphere-{facing}" and resid < 1e-9
    np.testing.assert_allclose(surf.center, [0.5, 0.2, -1.0], atol=1e-9)
    assert surf.radius == pytest.approx(2.0)
    assert fit["plane"]["rms"] > 0.1
    js = write_transforms(tmp_path / "src", cams, depth=None)
    rep = import_transforms(js, tmp_path / "asset")
    assert rep.surface == f"sphere-{facing}"
    a = read_asset(tmp_path / "asset")  # a valid asset even where no sphere kernels are registered
    assert a.surface.kind == "sphere" and a.surface.facing == facing and a.manifest["import"]["fit"]["sphere"]
    # --surface overrides the choice
    rep = import_transforms(js, tmp_path / "asset2", surface="plane")
    assert rep.surface == "plane" and read_asset(tmp_path / "asset2").surface.kind == "plane"


def test_transforms_bad_input(tmp_path):
    cams = grid_cameras(2)
    js = write_transforms(tmp_path / "src", cams, depth=None)
    data = json.loads(js.read_text())
    # a frame of another size
    import imageio.v3 as iio

    iio.imwrite(tmp_path / "src" / "images" / "frame_002.png", np.zeros((20, 30, 3), np.uint8))
    d2 = dict(data)
    d2.pop("w"), d2.pop("h")
    js.write_text(json.dumps(d2))
    with pytest.raises(Error, match=r"frames\[2\].*frame_002.png is 30x20.*one resolution"):
        import_transforms(js, tmp_path / "out")
    assert not (tmp_path / "out").exists()
    cases = [
        ({"frames": []}, "non-empty 'frames'"),
        ({**data, "frames": [{"file_path": "images/frame_000"}]}, r"frames\[0\].*transform_matrix"),
        ({**data, "frames": [{"file_path": "images/nope", "transform_matrix": np.eye(4).tolist()}]}, "nope.*not found"),
        ({**data, "frames": [{"file_path": "images/frame_000", "transform_matrix": [[1, 0], [0, 1]]}]}, r"frames\[0\]\.transform_matrix"),
        ({k: v for k, v in data.items() if k != "fl_x"}, "focal length"),
    ]
    for bad, match in cases:
        js.write_text(json.dumps(bad))
        with pytest.raises(Error, match=match):
            import_transforms(js, tmp_path / "out")
    js.write_text("{oops")
    with pytest.raises(Error, match="invalid JSON"):
        import_transforms(js, tmp_path / "out")
    with pytest.raises(Error, match="not found"):
        import_transforms(tmp_path / "missing.json", tmp_path / "out")


def test_parse_holdout():
    names = ["a", "b", "c", "d"]
    grid = {(0, 0): 0, (0, 1): 1, (1, 0): 2, (1, 1): 3}
    assert parse_holdout(["1,1", "a", "2"], names, grid) == [3, 0, 2]
    assert parse_holdout(["b;c"], names) == [1, 2]
    for bad, match in ((["5,5"], "no camera"), (["zz"], "camera name"), (["9"], "out of range"),
                       (["a", "b", "c", "d"], "every camera")):
        with pytest.raises(Error, match=match):
            parse_holdout(bad, names, grid)


def test_read_pfm(tmp_path):
    img = np.arange(12, dtype=np.float32).reshape(3, 4) - 5.5
    for endian, scale in (("<", -1.0), (">", 1.0)):
        f = tmp_path / f"x{scale}.pfm"
        f.write_bytes(f"Pf\n4 3\n{scale}\n".encode() + img[::-1].astype(endian + "f4").tobytes())
        np.testing.assert_array_equal(read_pfm(f), img)
    f.write_bytes(b"Pf\n4 3\n-1.0\n" + b"\0" * 10)
    with pytest.raises(Error, match="truncated"):
        read_pfm(f)
    f.write_bytes(b"P6\n4 3\n255\n")
    with pytest.raises(Error, match="not a PFM"):
        read_pfm(f)


# -------------------------------------------------------------------------------- HCI
def _need_hci(scene):
    if not (HCI / scene / "parameters.cfg").is_file():
        pytest.skip(f"HCI scene {scene!r} not found under {HCI} (../shared/data is not present)")
    return HCI / scene


@pytest.mark.parametrize("scene", ["antinous", "backgammon"])
def test_hci_camera_model_matches_the_benchmark_disparity(scene):
    src = _need_hci(scene)
    sc = read_hci_config(src)
    cams = sc.cameras()
    assert len(cams) == 81 and sc.focal_px == pytest.approx(100 / 35 * 512)
    cfg_baseline = {"antinous": 0.1, "backgammon": 0.03}[scene]
    assert sc.baseline == pytest.approx(cfg_baseline)
    centre = cams[40]
    assert centre.name == "cam_04_04"
    np.testing.assert_allclose(centre.pose.position, [float(sc.cfg["extrinsics"][f"center_cam_{a}_m"]) for a in "xyz"])
    # neighbours one baseline apart along the centre camera's x (columns) and -y (rows); parallel
    np.testing.assert_allclose(cams[41].pose.position - centre.pose.position, sc.baseline * centre.pose.right, atol=1e-12)
    np.testing.assert_allclose(cams[49].pose.position - centre.pose.position, -sc.baseline * centre.pose.up, atol=1e-12)
    assert all(np.allclose(c.pose.orientation, centre.pose.orientation) for c in cams)
    # shifted sensors: principal point offset per step = f b / F (the cfg's "offset" where given)
    shift = cams[41].intrinsics.cx - centre.intrinsics.cx
    assert shift == pytest.approx(sc.focal_px * sc.baseline / sc.focus_distance)
    if "offset" in sc.cfg["extrinsics"]:
        assert shift == pytest.approx(float(sc.cfg["extrinsics"]["offset"]))
    # the README's disparity convention, numerically: back-project the centre's disparity
    # to points and project them into view (r, c): (x - d (c-4), y - d (r-4))
    disp = read_pfm(src / "gt_disp_lowres.pfm")
    z = sc.depth_from_disparity(disp)
    np.testing.assert_allclose(sc.disparity_from_depth(z), disp, atol=1e-4)
    k = centre.intrinsics
    jj, ii = np.meshgrid(np.arange(512) + 0.5, np.arange(512) + 0.5)
    pts = np.stack([(jj - k.cx) / k.fx * z, -(ii - k.cy) / k.fy * z, -z], -1) @ centre.pose.rotation.T + centre.pose.position
    for r, c in ((0, 0), (4, 3), (8, 2), (3, 4), (6, 8)):
        uv, zc = cams[9 * r + c].project(pts)
        np.testing.assert_allclose(uv[..., 0], jj - disp * (c - 4), atol=1e-4)
        np.testing.assert_allclose(uv[..., 1], ii - disp * (r - 4), atol=1e-4)
        np.testing.assert_allclose(zc, z, rtol=1e-9)


# floors from the issue (plain NumPy baselines) and the nearest-view copy
FLOORS = {"antinous": dict(depth=43.1, plane=32.4, nearest=33.5), "backgammon": dict(depth=36.5, plane=35.7, nearest=31.6)}
# render settings that worked best: an aperture just over the camera spacing (so that the
# four neighbours of a grid position count, with the diagonals weighted down), exponent 4
TUNED = dict(aperture_exponent=4.0, iterations=16)


@pytest.fixture(scope="module")
def hci_assets(tmp_path_factory):
    root = tmp_path_factory.mktemp("hci")
    cache = {}

    def get(scene):
        if scene not in cache:
            src = _need_hci(scene)
            cache[scene] = (import_hci(src, root / scene), root / scene)
        return cache[scene]

    return get


@pytest.mark.slow
@pytest.mark.slow
@pytest.mark.parametrize("scene", ["antinous", "backgammon"])
def test_hci_held_out_centre_view(hci_assets, scene, capsys):
    rep, path = hci_assets(scene)
    assert rep.cameras == 80 and rep.holdout == ["cam_04_04"] and rep.surface == "plane" and rep.residual < 1e-9
    a = read_asset(path)
    assert len(a.cameras) == 80 and len(a.proxies) == 1 and a.depth_files is not None
    assert a.manifest["import"]["format"] == "hci"
    near, far = a.depth_range
    z = read_exr(a.proxy_files[0], "Z")
    assert near < z.min() and far > z.max() and near > 0.9 * z.min() and far < 1.1 * z.max()
    ref = a.references[0]
    sc = read_hci_config(HCI / scene)
    np.testing.assert_allclose(ref.camera.pose.matrix(), sc.camera(4, 4).pose.matrix(), atol=1e-12)
    assert ref.camera.intrinsics == sc.camera(4, 4).intrinsics
    gt = ref.load()
    player = lfplay.open(path)
    b = a.manifest["hci"]["baseline_m"]
    kw = dict(intrinsics=ref.camera.intrinsics, aperture_radius=1.5 * b, **TUNED)
    depth = player.render(ref.camera.pose, focus="depth", **kw)
    depth_plain = player.render(ref.camera.pose, focus="depth", occlusion=False, **kw)
    z_med = a.manifest["hci"]["median_depth"]
    plane = player.render(ref.camera.pose, focus=z_med, **dict(kw, aperture_radius=1.01 * b))
    auto = player.render(ref.camera.pose, focus="plane", **dict(kw, aperture_radius=1.01 * b))
    nearest = np.asarray(__import__("imageio.v3").v3.imread(HCI / scene / "input_Cam039.png"), np.float32) / 255
    got = {"depth (occlusion-aware)": psnr(depth.rgb, gt), "depth (no occlusion test)": psnr(depth_plain.rgb, gt),
           "plane at median disparity": psnr(plane.rgb, gt), "plane (default focus)": psnr(auto.rgb, gt),
           "nearest view copy": psnr(nearest, gt)}
    with capsys.disabled():
        print(f"\n{scene}: " + ", ".join(f"{k} {v:.2f} dB" for k, v in got.items()))
    for f in (depth, depth_plain, plane, auto):
        assert np.isfinite(f.rgb).all() and np.isfinite(f.depth).all()
    fl = FLOORS[scene]
    assert got["depth (occlusion-aware)"] >= fl["depth"]
    assert got["depth (occlusion-aware)"] > got["depth (no occlusion test)"]
    assert got["depth (no occlusion test)"] >= fl["depth"] - 0.1  # the NumPy 4-neighbour warp, to rounding
    assert got["plane at median disparity"] >= fl["plane"] - 0.01
    assert got["plane (default focus)"] > fl["nearest"]
    assert got["nearest view copy"] == pytest.approx(fl["nearest"], abs=0.05)
    # depth-based focusing recovers the proxy's depth along each ray (z-depth here = ray depth * cos)
    o, dirs = ref.camera.rays()
    zray = depth.depth * (-(dirs @ ref.camera.pose.rotation)[..., 2])
    inner = (slice(16, -16), slice(16, -16))
    assert np.median(np.abs(zray - z)[inner] / z[inner]) < 2e-3


# --------------------------------------------------------------------------- Stanford
@pytest.mark.slow
@pytest.mark.slow
def test_stanford_lego_knights(tmp_path, capsys):
    if not STANFORD.is_dir() or not any(STANFORD.glob("out_*")):
        pytest.skip(f"Stanford Lego Knights not found under {STANFORD} (../shared/data is not present)")
    # the default (--depth auto): the archive holds no depth, the estimate is quick here and the
    # gantry's views overlap, so depth is estimated
    rep = import_stanford(STANFORD, tmp_path / "lego", holdout=["8,8"])
    assert rep.cameras == 288 and rep.holdout == ["cam_08_08"] and rep.surface == "plane"
    assert rep.depth.startswith("per-camera (estimated") and rep.depth_auto["estimated"], rep.depth_auto
    a = read_asset(tmp_path / "lego")
    assert "depth" in a.focus_modes and a.tile == (256, 256)
    ref = a.references[0]
    pos = {c.name: c.pose.position for c in a.cameras}
    # ~8.6 gantry units (mm) between neighbours; columns to +x, rows to -y
    dx = pos["cam_08_09"] - pos["cam_08_07"]
    dy = pos["cam_09_08"] - pos["cam_07_08"]
    assert 0.015 < dx[0] < 0.019 and abs(dx[1]) < 0.002 and -0.019 < dy[1] < -0.015
    assert a.cameras[0].intrinsics.fov_y_deg == pytest.approx(40.0)
    player = lfplay.open(tmp_path / "lego")
    f = player.render(ref.camera.pose, intrinsics=ref.camera.intrinsics, focus="plane", aperture_radius=0.013,
                      aperture_exponent=4.0)
    gt = ref.load()
    copy = np.asarray(__import__("imageio.v3").v3.imread(next(STANFORD.glob("out_08_07_*"))), np.float32) / 255
    p_lf, p_copy = psnr(f.rgb, gt, 8), psnr(copy, gt, 8)
    with capsys.disabled():
        print(f"\nlego knights centre view: focus plane {p_lf:.2f} dB, nearest view copy {p_copy:.2f} dB")
    assert p_lf > p_copy
    fd = player.render(ref.camera.pose, intrinsics=ref.camera.intrinsics, focus="depth")
    p_depth = psnr(fd.rgb, gt, 8)
    with capsys.disabled():
        print(f"lego knights centre view: estimated depth (the default import) {p_depth:.2f} dB")
    assert p_depth > p_lf + 3.0
    with pytest.raises(Error, match="no Stanford archive images"):
        import_stanford(tmp_path, tmp_path / "x")
