"""``--depth estimate``: the Warp plane sweep against its NumPy reference, the estimate on an
analytic two-plane scene and on downscaled HCI scenes (benchmark metrics), and the playback it gives."""

import json
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import shared_data

import lfplay
from lfplay import Camera, Intrinsics, Pose
from lfplay.asset.images import write_png
from lfplay.asset.reader import read_asset
from lfplay.depth import estimate, match, propagate, settings, sweep, views
from lfplay.depth import filter as dfilter
from lfplay.eval.depth_metrics import hci_metrics
from lfplay.importers import import_transforms

REPO = Path(__file__).resolve().parents[2]


def texture(x, y, seed=0.0):
    return np.clip(np.stack([0.5 + 0.3 * np.sin(23 * x + 1 + seed) * np.cos(17 * y),
                             0.5 + 0.3 * np.sin(19 * y - 11 * x + seed),
                             0.5 + 0.25 * np.cos(29 * x + 13 * y)], -1), 0, 1)


CARD = (-0.6, 0.12)  # z and half-size of the near card; the background plane is at z = -1.5


def two_planes(cam):
    """(rgb, z-depth) of a textured card at z = -0.6 in front of a background plane at z = -1.5."""
    o, d = cam.rays()
    tb = (-1.5 - o[..., 2]) / d[..., 2]
    tc = (CARD[0] - o[..., 2]) / d[..., 2]
    pb = o + d * tb[..., None]
    pc = o + d * tc[..., None]
    card = (np.abs(pc[..., 0]) < CARD[1]) & (np.abs(pc[..., 1]) < CARD[1])
    rgb = np.where(card[..., None], texture(pc[..., 0], pc[..., 1], 2.0), texture(pb[..., 0], pb[..., 1]))
    p = np.where(card[..., None], pc, pb)
    return rgb.astype(np.float32), cam.project(p)[1].astype(np.float32)


def grid(n=5, spacing=0.04, res=40, f=40.0):
    k = Intrinsics(res, res, f, f, res / 2, res / 2)
    return [Camera(Pose(((c - (n - 1) / 2) * spacing, ((n - 1) / 2 - r) * spacing, 0.0)), k, f"cam_{r:02d}_{c:02d}")
            for r in range(n) for c in range(n)]


def test_warp_sweep_matches_numpy_reference():
    cams = grid(3, res=20)
    imgs = [two_planes(c)[0] for c in cams]
    s = settings.EstimateSettings(neighbours=8)
    nbs = views.neighbours(cams, 4, 8, 0.0)
    assert sorted(nbs) == [0, 1, 2, 3, 5, 6, 7, 8]
    iz = views.inverse_planes(0.5, 2.0, 7)
    a = sweep.cost_volume(imgs[4], cams[4], [imgs[j] for j in nbs], [cams[j] for j in nbs], iz, s)
    b = sweep.cost_volume(imgs[4], cams[4], [imgs[j] for j in nbs], [cams[j] for j in nbs], iz, s, impl="numpy")
    assert a.shape == (7, 20, 20) and np.isfinite(a).all()
    np.testing.assert_allclose(a, b, atol=1e-5)
    g = imgs[4].mean(-1)
    np.testing.assert_allclose(dfilter.guided_filter(g, a, 3, 1e-3), dfilter.guided_filter(g, a, 3, 1e-3, impl="numpy"), atol=2e-5)


def test_warp_band_and_splat_match_numpy_reference():
    """The refinement's per-pixel planes (``band_cost``) and the depth carried to another camera
    (``splat_inverse_depth``) against their NumPy references."""
    cams = grid(3, res=20)
    imgs, zs = zip(*[two_planes(c) for c in cams])
    s = settings.EstimateSettings(neighbours=8)
    nbs = views.neighbours(cams, 4, 8, 0.0)
    coarse = 1.0 / zs[4][::2, ::2]
    planes = match.band_planes(coarse, (20, 20), 0.05, 5, 1 / 2.0, 1 / 0.5)
    assert planes.shape == (5, 20, 20) and (np.diff(planes, axis=0) >= 0).all()
    a = sweep.cost_volume(imgs[4], cams[4], [imgs[j] for j in nbs], [cams[j] for j in nbs], planes, s)
    b = sweep.cost_volume(imgs[4], cams[4], [imgs[j] for j in nbs], [cams[j] for j in nbs], planes, s, impl="numpy")
    assert a.shape == (5, 20, 20) and np.isfinite(a).all()
    np.testing.assert_allclose(a, b, atol=1e-5)
    wa = propagate.warp_inverse_depth(cams[4], 1.0 / zs[4], cams[5])
    wb = propagate.warp_inverse_depth(cams[4], 1.0 / zs[4], cams[5], impl="numpy")
    assert (np.isnan(wa) == np.isnan(wb)).mean() > 0.99 and np.isnan(wb).mean() < 0.3
    both = np.isfinite(wa) & np.isfinite(wb)
    np.testing.assert_allclose(wa[both], wb[both], rtol=1e-5)


def test_warp_pick_matches_numpy_reference():
    """The winner and the 3x3 median (``winner_band``, ``median3x3``) against their NumPy
    references: each pixel's own planes (a band, split at an edge) and planes shared by all."""
    rng = np.random.default_rng(3)
    coarse = np.full((8, 10), 1.0)
    coarse[:, 5:] = 2.0
    planes = match.band_planes(coarse, (16, 20), 0.1, 7, 0.5, 3.0)
    vol = rng.random((7, 16, 20)).astype(np.float32)
    vol[:, :, :4] = ((planes[:, :, :4] - 1.04) ** 2).astype(np.float32)  # a clear minimum between planes
    a = dfilter.pick(vol, planes, 0.6, 2.5)
    b = dfilter.pick(vol, planes, 0.6, 2.5, impl="numpy")
    assert a.shape == (16, 20) and np.isfinite(a).all() and a.min() >= 0.6 and a.max() <= 2.5
    np.testing.assert_allclose(a, b, atol=1e-5)
    np.testing.assert_allclose(a[2:-2, 1:3], 1.04, atol=1e-4)
    uni = views.inverse_planes(0.5, 2.0, 9)
    vol9 = rng.random((9, 16, 20)).astype(np.float32)
    np.testing.assert_allclose(dfilter.pick(vol9, uni, 0.6, 1.8), dfilter.pick(vol9, uni, 0.6, 1.8, impl="numpy"),
                               atol=1e-5)


def test_band_planes_split_at_edges_and_winner_per_pixel():
    coarse = np.full((6, 6), 1.0)
    coarse[:, 3:] = 2.0  # an edge between columns 2 and 3
    planes = match.band_planes(coarse, (12, 12), 0.1, 7, 0.5, 3.0)
    assert planes.shape == (7, 12, 12)
    np.testing.assert_allclose(planes[:, 0, 0], 1.0 + 0.1 * np.arange(-3, 4))  # flat: a band around it
    edge = planes[:, 0, 5]  # next to the edge: both sides
    assert np.isclose(edge, 1.0, atol=0.11).sum() == 3 and np.isclose(edge, 2.0, atol=0.11).sum() == 3
    # the winner: a parabola within a band, none across the gap between the two
    vol = (planes - 1.04) ** 2
    w = dfilter.winner(vol, planes)
    assert abs(w[0, 0] - 1.04) < 1e-6 and abs(w[0, 5] - 1.0) < 0.11
    filled = propagate.fill_background(np.array([[np.nan, 2.0, np.nan, np.nan, 1.0, np.nan]]))
    np.testing.assert_allclose(filled, [[2.0, 2.0, 1.0, 1.0, 1.0, 1.0]])


def test_propagation_order_starts_at_the_centre_and_restarts_far_away():
    cams = grid(3)
    order = propagate.propagation_order(cams, range(9), 1.5)
    assert order[0] == (4, []) and sorted(i for i, _ in order) == list(range(9))
    done = set()
    for i, src in order:
        assert set(src) <= done and len(src) <= 2
        done.add(i)
    assert all(src for _, src in order[1:])
    far = cams + [Camera(Pose((5.0, 0.0, 0.0)), cams[0].intrinsics, "far_a"),
                  Camera(Pose((5.04, 0.0, 0.0)), cams[0].intrinsics, "far_b")]
    o2 = dict(propagate.propagation_order(far, range(11), 1.5))
    assert sum(1 for src in o2.values() if not src) == 2  # the centre and one of the far pair
    # in waves of two: every camera's sources estimated before its wave began
    for cs in (cams, far):
        o = propagate.propagation_order(cs, range(len(cs)), 1.5, lanes=2)
        assert sorted(i for i, _ in o) == list(range(len(cs))) and o[0][1] == []
        ws = propagate.waves(o, 2)
        assert all(1 <= len(w) <= 2 for w in ws) and sum(len(w) for w in ws) == sum(1 for _, src in o if src)
        done = {i for i, src in o if not src}
        for w in ws:
            assert all(set(src) <= done and 1 <= len(src) <= 2 for _, src in w)
            done |= {i for i, _ in w}
        assert sum(len(w) == 2 for w in ws) >= len(ws) - 2  # nearly all cameras two at a time


def test_estimate_depth_every_camera_recovers_two_planes(capsys):
    """Every camera of the grid, the first by the full sweep, the others from their neighbours'
    depth (a band of planes around it): the median within the full sweep's bound, the fraction
    within 5 % a little below it (the card's edges, carried from camera to camera); a plain
    progress line per stage when stderr is not a terminal."""
    cams = grid()
    imgs, zs = zip(*[two_planes(c) for c in cams])
    out = estimate.estimate_depth(cams, imgs, 0.4, 3.0, progress=True)
    assert sorted(out) == list(range(len(cams)))
    inner = (slice(4, -4), slice(4, -4))
    for i, z in out.items():
        assert z.shape == (40, 40) and z.dtype == np.float32
        rel = (np.abs(z - zs[i]) / zs[i])[inner]
        assert np.median(rel) < 0.02 and np.mean(rel < 0.05) > 0.8, (i, np.median(rel), np.mean(rel < 0.05))
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 2 and all(ln.startswith("depth estimate: stage ") and ln.endswith(" s") for ln in lines)
    assert "1/2 full sweep" in lines[0] and "2/2 band" in lines[1]
    # two cameras at a time (waves): every camera within the same bounds
    out2 = estimate.estimate_depth(cams, imgs, 0.4, 3.0, settings.EstimateSettings(lanes=2))
    for i, z in out2.items():
        rel = (np.abs(z - zs[i]) / zs[i])[inner]
        assert np.median(rel) < 0.02 and np.mean(rel < 0.05) > 0.8, (i, np.median(rel), np.mean(rel < 0.05))


def test_spread_neighbours_take_longer_baselines():
    cams = grid(5)
    near = views.neighbours(cams, 12, 8, 0.0)
    far = views.neighbours(cams, 12, 8, 2.9)
    assert len(far) == 8 and len(set(far)) == 8 and 12 not in far
    p = np.array([c.pose.position for c in cams])
    dist = lambda ids: np.linalg.norm(p[ids] - p[12], axis=1)  # noqa: E731
    assert dist(far).min() > dist(near).max() - 1e-9  # the ring two steps out
    ang = np.sort(np.arctan2(*(p[far] - p[12])[:, 1::-1].T))
    assert np.diff(ang).max() < np.pi / 2  # every direction


def test_estimate_recovers_two_planes():
    cams = grid()
    imgs, zs = zip(*[two_planes(c) for c in cams])
    z = estimate.estimate_camera(12, cams, imgs, 0.4, 3.0)
    truth = zs[12]
    rel = np.abs(z - truth) / truth
    inner = (slice(4, -4), slice(4, -4))
    assert np.median(rel[inner]) < 0.02
    assert np.mean(rel[inner] < 0.05) > 0.85  # edges of the card may blur by a pixel or two
    near, far = estimate.auto_bracket(cams, imgs)
    assert near < 0.6 * 0.98 and far > 1.5 * 1.02 and far < 10 and near > 0.1


def write_scene(root, cams):
    (root / "images").mkdir(parents=True)
    k = cams[0].intrinsics
    data = {"fl_x": k.fx, "fl_y": k.fy, "cx": k.cx, "cy": k.cy, "w": k.width, "h": k.height, "frames": []}
    for cam in cams:
        write_png(root / "images" / f"{cam.name}.png", two_planes(cam)[0])
        data["frames"].append({"file_path": f"images/{cam.name}.png", "transform_matrix": cam.pose.matrix().tolist()})
    (root / "transforms.json").write_text(json.dumps(data))
    return root / "transforms.json"


def psnr(a, b, border=4):
    e = (np.asarray(a, np.float64) - b)[border:-border, border:-border]
    return float(10 * np.log10(1 / np.mean(e ** 2)))


def test_estimated_depth_playback_beats_every_focus_plane(tmp_path):
    """Import a depthless capture with --depth estimate, play the held-out centre with depth."""
    cams = grid()
    js = write_scene(tmp_path / "src", cams)
    rep = import_transforms(js, tmp_path / "a", holdout=["cam_02_02"], depth="estimate")
    assert rep.depth.startswith("per-camera (estimated") and rep.estimate["near"] < 0.6 < 1.5 < rep.estimate["far"]
    a = read_asset(tmp_path / "a")
    assert a.depth_files is not None and a.focus_modes == ["plane", "depth"]
    ref = a.references[0]
    gt = ref.load()
    player = lfplay.open(tmp_path / "a")
    kw = dict(intrinsics=ref.camera.intrinsics, aperture_radius=0.06, aperture_exponent=4.0)
    depth = psnr(player.render(ref.camera.pose, focus="depth", **kw).rgb, gt)
    planes = [psnr(player.render(ref.camera.pose, focus=float(z), **kw).rgb, gt) for z in np.geomspace(0.5, 2.0, 15)]
    assert depth > max(planes) + 1.0, (depth, max(planes))
    # --depth none on the same data: no depth, focus-plane only
    import_transforms(js, tmp_path / "b", depth="none")
    assert read_asset(tmp_path / "b").depth_files is None


def test_cli_import_prints_stage_lines_when_piped(tmp_path):
    """``lfplay import ... --depth estimate`` with stderr captured (not a terminal): a plain line
    per stage of the estimate (the bracket, the photos' exposure, the full sweep, the band),
    none of a terminal's carriage returns."""
    import subprocess

    js = write_scene(tmp_path / "src", grid(3, res=24))
    p = subprocess.run([sys.executable, "-m", "lfplay.cli", "import", "transforms", str(js), "--out",
                        str(tmp_path / "a"), "--depth", "estimate"], capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stderr
    lines = [ln for ln in p.stderr.splitlines() if ln.startswith("depth estimate: stage ")]
    assert [ln.split(" ... ")[0] for ln in lines] == [
        "depth estimate: stage 1/4 bracket", "depth estimate: stage 2/4 exposure",
        "depth estimate: stage 3/4 full sweep (1 camera)",
        "depth estimate: stage 4/4 band around the neighbours' depth (8 cameras)"], p.stderr
    assert all(ln.endswith(" s") for ln in lines) and "\r" not in p.stderr


# ------------------------------------------------------------------ HCI (downscaled x4)
@pytest.mark.parametrize("scene,bounds", [("antinous", (3.0, 45.0)),
                                          pytest.param("backgammon", (3.0, 40.0), marks=pytest.mark.slow)])
def test_hci_estimate_metrics_downscaled(tmp_path, scene, bounds):
    """The centre camera's estimate from all 81 views (ground truth ignored) on the scene at
    128 x 128 px: MSE x 100 and BadPix 0.07 (in the downscaled pixels) within bounds measured
    on it; the full-resolution numbers are in benchmarks/depth_estimate.py's output."""
    src = shared_data(f"hci/{scene}")
    sys.path.insert(0, str(REPO))
    from benchmarks.depth_estimate import metrics
    from hci_small import downscale_hci

    small = downscale_hci(src, tmp_path / scene, 4)
    m = metrics(small)
    assert m["mse_x100"] < bounds[0] and m["badpix_007"] < bounds[1], m
    # and far better than a constant disparity (the median of the ground truth)
    from lfplay.importers.common import read_pfm

    gt = read_pfm(small / "gt_disp_lowres.pfm")
    flat = hci_metrics(np.full_like(gt, np.median(gt)), gt)
    assert m["mse_x100"] < 0.5 * flat["mse_x100"] and m["badpix_007"] < flat["badpix_007"] - 15


def test_hci_metrics_definition():
    gt = np.zeros((60, 60))
    d = gt.copy()
    d[:, :30] = 0.1  # half the pixels off by 0.1 px
    m = hci_metrics(d, gt, boundary=0)
    assert m["badpix_007"] == pytest.approx(50.0) and m["mse_x100"] == pytest.approx(100 * 0.01 / 2)
    d[0, 40] = np.nan
    assert hci_metrics(d, gt, boundary=0)["badpix_007"] > 50.0
    assert hci_metrics(d, gt)["boundary"] == 2  # 15 px at 512, scaled


def test_pack_depth_estimate_and_cli(tmp_path):
    """``lfplay pack --depth estimate`` on a plain folder without depth files; bad values exit 2."""
    import subprocess

    from lfplay.geometry.rig import load_rig

    rig = {"kind": "planar", "nx": 3, "ny": 3, "spacing": [0.04, 0.04], "resolution": [40, 40], "fov_y_deg": 53.13,
           "position": [0, 0, 0], "look_at": [0, 0, -1]}
    r = load_rig(rig)
    (tmp_path / "imgs").mkdir()
    truth = {}
    for cam in r.cameras:
        rgb, z = two_planes(cam)
        write_png(tmp_path / "imgs" / f"{cam.name}.png", rgb)
        truth[cam.name] = z
    (tmp_path / "rig.json").write_text(json.dumps(rig))
    cmd = [sys.executable, "-m", "lfplay.cli", "pack", str(tmp_path / "imgs"), "--rig", str(tmp_path / "rig.json")]
    p = subprocess.run(cmd + ["--out", str(tmp_path / "a"), "--depth", "estimate"], capture_output=True, text=True,
                       timeout=600)
    assert p.returncode == 0, p.stderr
    assert "depth estimate: stage 2/2 band around the neighbours' depth (8 cameras) ... " in p.stderr  # piped: plain lines
    a = read_asset(tmp_path / "a")
    assert a.depth_files is not None and a.manifest["depth_estimate"]["near"] < 0.6
    d = a.load_depth(0)
    centre = [c.name for c in a.cameras].index("cam_01_01")
    rel = np.abs(d[centre] - truth["cam_01_01"]) / truth["cam_01_01"]
    assert np.median(rel[4:-4, 4:-4]) < 0.03
    p = subprocess.run(cmd + ["--out", str(tmp_path / "b"), "--depth", "guess"], capture_output=True, text=True,
                       timeout=300)
    assert p.returncode == 2 and "--depth" in p.stderr and "Traceback" not in p.stderr
    assert not (tmp_path / "b").exists()
