"""The one "no surface" rule (lfplay.asset.depth): sky (>= 1e9, Cycles' 1e10), 0, negative,
NaN and Inf are nothing there, through every importer, pack, the asset reader and the kernels' upload."""

import json
import math
import subprocess
import sys

import numpy as np
import pytest

import lfplay
from lfplay import Camera, Error, Intrinsics, Pose
from lfplay.asset.depth import SKY_DEPTH, DepthStats, clean_depth, no_surface, surface_range
from lfplay.asset.images import read_exr, write_exr, write_png
from lfplay.asset.reader import read_asset
from lfplay.capture.pack import pack_folder
from lfplay.geometry.rig import load_rig
from lfplay.importers import import_hci, import_transforms
from lfplay.playback.state import sanitize_depth

BAD = [0.0, -1.0, math.nan, math.inf, -math.inf, 1e9, 1e10, 3e38]


def test_rule_values():
    d = np.array(BAD + [0.5, 2.0, 9.9e8], np.float32)
    assert no_surface(d).tolist() == [True] * len(BAD) + [False] * 3
    c = clean_depth(d)
    assert np.all(np.isposinf(c[: len(BAD)])) and c[len(BAD):].tolist() == pytest.approx([0.5, 2.0, 9.9e8])
    st = DepthStats().add(d)
    assert (st.texels, st.sky, st.invalid, st.surface) == (11, 4, 4, 3)  # inf, 1e9, 1e10, 3e38 are sky
    assert surface_range(d, 0.0) == pytest.approx((0.5, 9.9e8))
    assert surface_range(np.full(4, 1e10), 0.0) is None
    # the kernels' upload: every no-surface texel becomes FAR (1e30), the rest untouched
    s = sanitize_depth(d)
    assert np.all(s[: len(BAD)] == np.float32(1e30)) and s[len(BAD)] == np.float32(0.5)


# ---------------------------------------------------------------- a small analytic scene
def texture(x, y):
    return np.clip(np.stack([0.5 + 0.3 * np.sin(9 * x + 1), 0.5 + 0.3 * np.sin(8 * y - 5 * x),
                             0.5 + 0.2 * np.cos(6 * x + 9 * y)], -1), 0, 1)


def grid(n=3, spacing=0.05, res=24):
    k = Intrinsics(res, res, 30.0, 30.0, res / 2, res / 2)
    return [Camera(Pose(((c - (n - 1) / 2) * spacing, ((n - 1) / 2 - r) * spacing, 0.0)), k, f"cam_{r:02d}_{c:02d}")
            for r in range(n) for c in range(n)]


def view_with_sky(cam, z_plane=-1.0, sky_rows=6):
    """The plane z = z_plane, with the top ``sky_rows`` rows looking at 'sky' (Cycles' 1e10)."""
    o, d = cam.rays()
    t = (z_plane - o[..., 2]) / d[..., 2]
    p = o + d * t[..., None]
    _, z = cam.project(p)
    rgb = texture(p[..., 0], p[..., 1]).astype(np.float32)
    z = z.astype(np.float32)
    z[:sky_rows] = 1e10
    rgb[:sky_rows] = 0.8
    return rgb, z


def write_transforms(root, cams, depth_fn):
    (root / "images").mkdir(parents=True)
    k = cams[0].intrinsics
    data = {"fl_x": k.fx, "fl_y": k.fy, "cx": k.cx, "cy": k.cy, "w": k.width, "h": k.height, "frames": []}
    for i, cam in enumerate(cams):
        rgb, z = depth_fn(cam)
        write_png(root / "images" / f"f{i}.png", rgb)
        write_exr(root / "images" / f"d{i}.exr", {"Z": z})
        data["frames"].append({"file_path": f"images/f{i}.png", "depth_file_path": f"images/d{i}.exr",
                               "transform_matrix": cam.pose.matrix().tolist()})
    (root / "transforms.json").write_text(json.dumps(data))
    return root / "transforms.json"


def test_transforms_sky_is_nothing_there(tmp_path):
    cams = grid()
    js = write_transforms(tmp_path / "src", cams, view_with_sky)
    rep = import_transforms(js, tmp_path / "a", holdout=["f4"])
    st = rep.depth_stats
    assert st["sky"] == 6 * 24 * 9 and st["invalid"] == 0 and st["texels"] == 24 * 24 * 9
    assert "sky" in rep.summary()
    a = read_asset(tmp_path / "a")
    near, far = a.depth_range  # real surfaces only: the plane at 1 m, seen at z 1 (no 1e10)
    assert 0.9 < near < 1.0 < far < 1.1
    d = a.load_depth(0)
    assert np.all(np.isposinf(d[:, :6])) and np.all(np.isfinite(d[:, 6:]))
    assert a.manifest["import"]["depth_stats"]["sky"] == st["sky"]
    # depth playback of the held-out view holds on the plane below the sky
    ref = a.references[0]
    f = lfplay.open(tmp_path / "a").render(ref.camera.pose, intrinsics=ref.camera.intrinsics, focus="depth",
                                           aperture_radius=0.075)
    assert np.isfinite(f.rgb).all()
    err = np.abs(f.rgb - ref.load())[8:-2, 2:-2].mean()
    assert err < 0.02


def test_transforms_all_invalid_depth_refused(tmp_path):
    cams = grid()

    def broken(cam):
        rgb, z = view_with_sky(cam)
        return rgb, np.where(np.arange(z.size).reshape(z.shape) % 2 == 0, 1e10, -1.0).astype(np.float32)

    js = write_transforms(tmp_path / "src", cams, broken)
    with pytest.raises(Error, match=r"d0\.exr.*no valid depth anywhere.*--depth none"):
        import_transforms(js, tmp_path / "a")
    assert not (tmp_path / "a").exists()
    rep = import_transforms(js, tmp_path / "b", depth="none")
    assert rep.depth == "none" and read_asset(tmp_path / "b").depth_files is None
    # the CLI: exit 2, one line naming the file; --depth none imports the colour
    r = subprocess.run([sys.executable, "-m", "lfplay.cli", "import", "transforms", str(js), "--out",
                        str(tmp_path / "c")], capture_output=True, text=True, timeout=300)
    assert r.returncode == 2 and "d0.exr" in r.stderr and "Traceback" not in r.stderr
    r = subprocess.run([sys.executable, "-m", "lfplay.cli", "import", "transforms", str(js), "--out",
                        str(tmp_path / "c"), "--depth", "none"], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr


RIG = {"kind": "planar", "nx": 3, "ny": 3, "spacing": [0.05, 0.05], "resolution": [24, 24], "fov_y_deg": 43.6,
       "position": [0, 0, 0], "look_at": [0, 0, -1]}


def test_pack_sky_is_nothing_there(tmp_path):
    rig = load_rig(RIG)
    (tmp_path / "imgs").mkdir()
    for cam in rig.cameras:
        rgb, z = view_with_sky(cam)
        z[7, 3] = np.nan
        z[8, 3] = -2.0
        write_png(tmp_path / "imgs" / f"{cam.name}.png", rgb)
        write_exr(tmp_path / "imgs" / f"{cam.name}_depth.exr", {"Z": z})
    pack_folder(tmp_path / "imgs", RIG, tmp_path / "a")
    a = read_asset(tmp_path / "a")
    assert a.manifest["depth_stats"]["sky"] == 6 * 24 * 9 and a.manifest["depth_stats"]["invalid"] == 2 * 9
    near, far = a.depth_range
    assert 0.9 < near < 1.0 < far < 1.1
    d = a.load_depth(0)
    assert np.all(np.isposinf(d[:, :6])) and np.isposinf(d[:, 7, 3]).all() and np.isposinf(d[:, 8, 3]).all()
    # --depth none drops it; all-sky depth is refused, naming a file
    pack_folder(tmp_path / "imgs", RIG, tmp_path / "b", depth="none")
    assert read_asset(tmp_path / "b").depth_files is None
    for cam in rig.cameras:
        write_exr(tmp_path / "imgs" / f"{cam.name}_depth.exr", {"Z": np.full((24, 24), 1e10, np.float32)})
    with pytest.raises(Error, match=r"_depth\.exr.*no valid depth anywhere"):
        pack_folder(tmp_path / "imgs", RIG, tmp_path / "c")
    assert not (tmp_path / "c").exists()


def test_reader_fixes_an_old_asset_with_sky_in_its_range(tmp_path):
    """An asset written before the rule (1e10 in the depth atlas, range 0.95 .. 1e10)."""
    rig = load_rig(RIG)
    (tmp_path / "imgs").mkdir()
    for cam in rig.cameras:
        rgb, z = view_with_sky(cam)
        write_png(tmp_path / "imgs" / f"{cam.name}.png", rgb)
        write_exr(tmp_path / "imgs" / f"{cam.name}_depth.exr", {"Z": z})
    pack_folder(tmp_path / "imgs", RIG, tmp_path / "a")
    m = json.loads((tmp_path / "a" / "lightfield.json").read_text())
    f = tmp_path / "a" / m["depth"]["files"][0]
    atlas = read_exr(f, "Z")
    atlas[np.isposinf(atlas)] = 1e10
    write_exr(f, {"Z": atlas})
    m["depth_range"] = [0.95, 1.0e10]
    (tmp_path / "a" / "lightfield.json").write_text(json.dumps(m))
    a = read_asset(tmp_path / "a")
    assert a.depth_range[1] < 1.1 and a.depth_range[0] > 0.9
    assert np.isposinf(a.load_depth(0)[:, :6]).all()


def write_hci(root, n=3, res=24, disp_fn=None):
    """A tiny HCI-style scene (n x n shifted-sensor cameras) of the analytic plane."""
    from lfplay.importers.hci import read_hci_config

    root.mkdir(parents=True)
    cfg = f"""[intrinsics]
focal_length_mm = 50.0
image_resolution_x_px = {res}
image_resolution_y_px = {res}
sensor_size_mm = 36.0
[extrinsics]
num_cams_x = {n}
num_cams_y = {n}
baseline_mm = 50.0
focus_distance_m = 1.0
center_cam_x_m = 0
center_cam_y_m = 0
center_cam_z_m = 0
[meta]
frustum_disp_min = -1.0
frustum_disp_max = 1.0
"""
    (root / "parameters.cfg").write_text(cfg)
    sc = read_hci_config(root)
    for i, cam in enumerate(sc.cameras()):
        o, d = cam.rays()
        t = (-1.5 - o[..., 2]) / d[..., 2]
        p = o + d * t[..., None]
        write_png(root / f"input_Cam{i:03d}.png", texture(p[..., 0], p[..., 1]))
    z = np.full((res, res), 1.5)
    disp = sc.disparity_from_depth(z).astype(np.float32)
    if disp_fn is not None:
        disp = disp_fn(sc, disp)
    a = np.asarray(disp, "<f4")[::-1]
    (root / "gt_disp_lowres.pfm").write_bytes(f"Pf\n{res} {res}\n-1.0\n".encode() + a.tobytes())
    return sc


def test_hci_depth_at_infinity_is_nothing_there(tmp_path):
    def with_sky(sc, disp):
        disp = disp.copy()
        disp[:5] = -1.01 * sc.focal_px * sc.baseline / sc.focus_distance  # 1/Z < 0: beyond infinity
        disp[5, :3] = np.nan
        return disp

    write_hci(tmp_path / "s", disp_fn=with_sky)
    rep = import_hci(tmp_path / "s", tmp_path / "a", holdout=())
    assert rep.depth_stats["sky"] == 5 * 24 and rep.depth_stats["invalid"] == 3
    a = read_asset(tmp_path / "a")
    near, far = a.depth_range
    assert 1.4 < near < 1.5 < far < 1.6
    assert np.isposinf(a.load_proxy_depth()[0, :5]).all()
    assert np.isfinite(a.load_depth(0)).any()
    # the kernels never see sky as a surface
    assert SKY_DEPTH == 1e9


def test_holdout_none_keeps_every_camera():
    from lfplay.importers import parse_holdout

    names = [f"cam_{r:02d}_{c:02d}" for r in range(3) for c in range(3)]
    grid_ = {(r, c): 3 * r + c for r in range(3) for c in range(3)}
    assert parse_holdout(["none"], names, grid_) == []
    assert parse_holdout(["1,1"], names, grid_) == [4]
    assert parse_holdout(["none"], ["none", "b"]) == [0]  # a camera named "none" is that camera
