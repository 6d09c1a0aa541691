"""Spherical light fields: rigs, the stable ray-sphere helper, the cube-map lookup, and
playback against exact ground truth (analytic NumPy scenes, 2x2 supersampled, no noise)."""

from __future__ import annotations

import dataclasses
import math
import os
from pathlib import Path

import numpy as np
import pytest

import lfplay
import lfplay.playback.sphere as S
import lfplay.reference.sphere as R
from lfplay.kernels.search import EXTRA_SEARCH
from lfplay.asset.writer import AssetWriter
from lfplay.geometry.camera import Camera, Intrinsics
from lfplay.geometry.pose import Pose
from lfplay.geometry.rig import load_rig
from lfplay.playback import crossval
from lfplay.playback.state import search_for_iterations, warp

IN_SPEC = {"kind": "sphere", "facing": "in", "count": 200, "radius": 2.0, "center": [0.0, 0.0, 0.0],
           "resolution": [48, 48], "fov_y_deg": 50.0, "layout": "fibonacci"}
OUT_SPEC = {"kind": "sphere", "facing": "out", "count": 200, "radius": 0.3, "center": [0.0, 0.0, 0.0],
            "resolution": [48, 48], "fov_y_deg": 90.0, "layout": "fibonacci"}


def psnr(a, b, mask=None) -> float:
    e = (np.asarray(a, np.float64) - np.asarray(b, np.float64)) ** 2
    if mask is not None:
        e = e[mask]
    return 10 * math.log10(1.0 / max(float(e.mean()), 1e-20))


class Captured:
    def __init__(self, spec, scene, centre=(0.0, 0.0, 0.0)):
        spec = dict(spec, center=list(centre))
        self.rig = load_rig(spec)
        self.scene = scene
        self.colour, self.depth = scene.capture(self.rig.cameras)
        self.state = S.SphereState(self.rig.surface, self.rig.cameras, self.colour, self.depth)
        fin = self.depth[np.isfinite(self.depth)]
        self.near, self.far = float(fin.min()), float(fin.max())
        self.search = search_for_iterations(self.near, self.far, 16)

    def render(self, pose, k, focus="depth", alpha=None, s=1.0):
        a = self.state.spacing if alpha is None else alpha
        return self.state.render(pose, k, focus=focus, alpha=a, s=s, search=self.search)


@pytest.fixture(scope="module")
def inward():
    return Captured(IN_SPEC, R.object_scene())


@pytest.fixture(scope="module")
def outward():
    return Captured(OUT_SPEC, R.room_scene())


# ------------------------------------------------------------------------------- rigs
@pytest.mark.parametrize("count", [12, 200, 3000])
def test_fibonacci_count_names_and_uniformity(count):
    rig = load_rig(dict(IN_SPEC, count=count, resolution=[8, 8]))
    assert len(rig) == count
    names = [c.name for c in rig.cameras]
    assert names == [f"cam_{i:04d}" for i in range(count)]
    pos = np.array([c.pose.position for c in rig.cameras])
    assert np.allclose(np.linalg.norm(pos, axis=1), 2.0)
    nn = S._nn_angles(pos / 2.0)
    assert nn.max() / nn.min() < 2.2  # near-uniform
    # inward: every camera looks at the centre
    fwd = np.array([c.pose.forward for c in rig.cameras])
    assert np.allclose(fwd, -pos / 2.0, atol=1e-9)


def test_geodesic_hemisphere_band_and_outward():
    rig = load_rig(dict(OUT_SPEC, layout="geodesic", count=162))
    assert len(rig) == 162  # 10 n^2 + 2 with n = 4
    pos = np.array([c.pose.position for c in rig.cameras]) / 0.3
    assert np.allclose([c.pose.forward for c in rig.cameras], pos, atol=1e-9)  # outward
    hemi = load_rig(dict(IN_SPEC, hemisphere=True, count=100, up=[0, 0, 1]))
    z = np.array([c.pose.position for c in hemi.cameras])[:, 2]
    assert len(hemi) == 100 and z.min() >= -1e-9
    band = load_rig(dict(IN_SPEC, band=[-20, 40], layout="geodesic", count=300))
    lat = np.degrees(np.arcsin(np.array([c.pose.position for c in band.cameras])[:, 1] / 2.0))
    assert lat.min() >= -20 - 1e-6 and lat.max() <= 40 + 1e-6 and 200 < len(band) < 400
    again = load_rig(dict(IN_SPEC, band=[-20, 40], layout="geodesic", count=300))
    assert [c.pose for c in again.cameras] == [c.pose for c in band.cameras]  # stable order


@pytest.mark.parametrize("field,value", [("facing", "sideways"), ("count", 0), ("radius", -1.0), ("layout", "grid"),
                                         ("band", [50, 10]), ("up", [0, 0, 0]), ("center", [0, 1])])
def test_rig_bad_input(field, value):
    with pytest.raises(lfplay.Error, match=field):
        load_rig(dict(IN_SPEC, **{field: value}))


def test_presets_load():
    from lfplay.rigs import preset_names

    names = [n for n in preset_names() if n.startswith("sphere-")]
    assert any(n.startswith("sphere-in") for n in names) and any(n.startswith("sphere-out") for n in names)
    for n in names:
        rig = load_rig(n)
        assert rig.kind == "sphere" and len(rig) >= 12


# ------------------------------------------------------------------------ ray-sphere
def _warp_ray_sphere(o, d, c, r):
    wp = warp()
    from lfplay.kernels import sphere as ks

    n = len(o)
    out = wp.empty(n, dtype=wp.vec3)
    wp.launch(ks.intersect_spheres, dim=n, inputs=[wp.array(o.astype(np.float32), dtype=wp.vec3),
                                                   wp.array(d.astype(np.float32), dtype=wp.vec3),
                                                   wp.array(c.astype(np.float32), dtype=wp.vec3),
                                                   wp.array(r.astype(np.float32), dtype=float)],
              outputs=[out], device="cpu")
    return out.numpy()


def test_ray_sphere_stable_in_float32():
    rng = np.random.default_rng(1)
    # 1. a small sphere far from the ray origin: the naive b^2 - c form loses every digit
    o = np.zeros((64, 3))
    c = np.tile([0.0, 0.0, -1000.0], (64, 1))
    r = np.full(64, 1e-2)
    off = rng.uniform(-0.7, 0.7, (64, 2)) * 1e-2
    tgt = c + np.concatenate([off, np.zeros((64, 1))], 1)
    d = (tgt - o) / np.linalg.norm(tgt - o, axis=1, keepdims=True)
    d = d.astype(np.float32).astype(np.float64)  # the kernel sees the float32 direction
    t0, t1, hit = R.ray_sphere(o, d, c, 1e-2)
    out = _warp_ray_sphere(o, d, c, r)
    assert hit.all() and (out[:, 2] == 1).all()
    # float32 ulp at t = 1000 is 6e-5: errors stay within a few ulps, chord length (t1 - t0) too
    assert np.abs(out[:, 0] - t0).max() < 3e-4 and np.abs(out[:, 1] - t1).max() < 3e-4
    assert np.abs((out[:, 1] - out[:, 0]) - (t1 - t0)).max() < 3e-4
    # 2. origins on the sphere: one root exactly 0
    u = rng.normal(size=(64, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    o = (2.0 * u).astype(np.float32).astype(np.float64)
    d = -u + 0.3 * rng.normal(size=(64, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    out = _warp_ray_sphere(o, d, np.zeros((64, 3)), np.full(64, 2.0))
    assert (out[:, 2] == 1).all() and np.abs(out[:, 0]).max() < 1e-5
    t0, t1, _ = R.ray_sphere(o, d, np.zeros(3), 2.0)
    assert np.allclose(out[:, 1], t1, atol=1e-5)
    # 3. tangent and near-tangent rays: no NaN, hit flag consistent with the geometry
    o = np.tile([0.0, 1.0, 5.0], (3, 1))
    d = np.tile([0.0, 0.0, -1.0], (3, 1))
    out = _warp_ray_sphere(o, d, np.zeros((3, 3)), np.array([1.0, 1.0 + 1e-5, 1.0 - 1e-5]))
    assert np.isfinite(out).all()
    assert out[1, 2] == 1 and out[2, 2] == 0
    assert abs(out[1, 0] - 5.0) < 1e-2 and abs(out[1, 1] - 5.0) < 1e-2


# ------------------------------------------------------------------------- the lookup
@pytest.mark.parametrize("count,layout", [(200, "fibonacci"), (642, "geodesic")])
def test_lookup_lists_hold_neighbours(count, layout):
    rig = load_rig(dict(IN_SPEC, count=count, layout=layout, resolution=[8, 8]))
    dirs = np.array([c.pose.position for c in rig.cameras]) / 2.0
    spacing = 2.0 * float(np.median(S._nn_angles(dirs)))
    lk = S.SphereLookup(dirs, 2.0, spacing)
    rng = np.random.default_rng(2)
    q = rng.normal(size=(4000, 3))
    q = np.concatenate([q, dirs, [[0, 1, 0], [0, -1, 0], [1, 1, 1], [1, 0, 0], [0, 0, -1]]])  # + poles and cube seams
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    cells = R.cube_cell(q, lk.grid)
    chord = 2.0 * np.linalg.norm(q[:, None] - dirs[None], axis=-1)
    order = np.argsort(chord, axis=1)
    for i in range(len(q)):
        cell = cells[i]
        full = lk.cell_items[lk.cell_start[cell]:lk.cell_start[cell + 1]]
        lst = set(full.tolist())
        assert {order[i, 0], order[i, 1]} <= lst
        assert set(np.flatnonzero(chord[i] < S.FALLBACK_REACH * spacing).tolist()) <= lst
        # the aperture list: every camera inside the aperture, a subset of the full list, in index order
        ap = lk.cell_items_a[lk.cell_start_a[cell]:lk.cell_start_a[cell + 1]]
        assert set(np.flatnonzero(chord[i] < spacing).tolist()) <= set(ap.tolist()) <= lst
        assert np.all(np.diff(ap) > 0)
        # the k-nearest list: the query's four nearest of the full list, a subset of it, in index order
        kl = lk.cell_items_k[lk.cell_start_k[cell]:lk.cell_start_k[cell + 1]]
        near4 = full[np.argsort(chord[i, full], kind="stable")[:4]]
        assert set(near4.tolist()) <= set(kl.tolist()) <= lst
        assert np.all(np.diff(kl) > 0)
        # the extra search's list: the EXTRA_SEARCH cameras nearest the cell's centre, nearest
        # first; they include the query's nearest few
        xl = lk.cell_items_x[lk.cell_start_x[cell]:lk.cell_start_x[cell + 1]]
        assert len(xl) == min(EXTRA_SEARCH, len(dirs)) and len(set(xl.tolist())) == len(xl)
        assert set(order[i, :4].tolist()) <= set(xl.tolist())
    assert lk.mean_list < 40  # bounded by the aperture, not the camera count
    assert lk.mean_list_aperture < 0.5 * lk.mean_list  # the blend walks far fewer cameras


@pytest.mark.parametrize("rig_name", ["inward", "outward"])
def test_short_lists_render_what_the_full_lists_render(rig_name, request):
    """The blend's aperture lists and the k-nearest lists change no pixel: the same frames as a
    rig whose windows all name the full lists (focus sphere and depth, apertures with and
    without fallback pixels, a view outside the rig and one inside)."""
    cap = request.getfixturevalue(rig_name)
    st = cap.state
    poses = _inward_poses()[:3] if rig_name == "inward" else [
        (Pose.look_at((0.05, 0.02, 0.0), (1.0, 0.2, 0.3)), Intrinsics.from_fov(48, 40, 80.0)),
        (Pose.look_at((0.0, 0.1, 0.1), (-0.4, -1.0, 0.2)), Intrinsics.from_fov(40, 48, 100.0))]
    for ap in (0.7, 1.5, 3.0):
        alpha = ap * st.spacing
        lk, rig = st.lookup(alpha)
        full = st.kernels.SphereRig()
        for f in ("radius", "facing", "cams", "grid", "reach", "reach_a", "x_cells"):
            setattr(full, f, getattr(rig, f))
        full.aperture_cells = full.k_cells = 0  # every window: the full list of its cell
        for pose, k in poses:
            for focus in ("depth", 0.5 * cap.near):
                st._lookups[float(alpha)] = (lk, rig)
                a = cap.render(pose, k, focus=focus, alpha=alpha, s=4.0)
                st._lookups[float(alpha)] = (lk, full)
                b = cap.render(pose, k, focus=focus, alpha=alpha, s=4.0)
                st._lookups[float(alpha)] = (lk, rig)
                for x, y in zip(a, b):
                    assert np.array_equal(x, y)


# --------------------------------------------------------------------------- playback
@pytest.mark.parametrize("rig_name", ["inward", "outward"])
def test_capture_pose_reproduces_capture(rig_name, request):
    cap = request.getfixturevalue(rig_name)
    for idx in (0, 57, 199):  # 0 and 199: the cameras nearest the poles
        cam = cap.rig.cameras[idx]
        # an aperture inside the camera spacing: only this camera contributes
        rgb, depth, cov = cap.render(cam.pose, cam.intrinsics, alpha=0.5 * cap.state.spacing)
        assert np.isfinite(rgb).all() and cov.min() == 1.0
        assert psnr(rgb, cap.colour[idx]) >= 50.0
        rgb_f, _, _ = cap.render(cam.pose, cam.intrinsics, focus=0.7 * cap.near, alpha=0.5 * cap.state.spacing)
        assert psnr(rgb_f, cap.colour[idx]) >= 50.0  # at a camera centre, focus does not matter


def _inward_poses():
    out = []
    for dist, eye in [(2.6, (0.0, 0.2, 1.0)), (3.0, (0.3, 0.5, 1.0)), (4.0, (-1.0, 0.2, 0.4)), (5.0, (1.0, -0.3, -0.5)),
                      (3.5, (-0.4, -1.0, 0.3))]:
        e = np.asarray(eye) / np.linalg.norm(eye) * dist
        k = Intrinsics.from_fov(64, 64, math.degrees(2 * math.atan(0.7 / dist)))  # the object fills the view
        out.append((Pose.look_at(e, (0.0, 0.0, 0.0), (0.0, 1.0, 0.0)), k))
    return out


def test_inward_novel_views(inward):
    vals = []
    for pose, k in _inward_poses():
        rgb, depth, cov = inward.render(pose, k)
        gt, _ = inward.scene.render(Camera(pose, k))
        assert np.isfinite(rgb).all() and np.isfinite(depth).all()
        assert cov.mean() > 0.9
        vals.append(psnr(rgb, gt))
    print("inward PSNR (dB):", [round(v, 2) for v in vals])
    assert min(vals) >= 30.0


def test_outward_novel_views(outward):
    rng = np.random.default_rng(5)
    k = Intrinsics.from_fov(64, 64, 60.0)
    vals = []
    for i in range(6):
        head = rng.normal(size=3)
        head *= 0.6 * 0.3 * (0.4 + 0.6 * i / 5) / np.linalg.norm(head)  # up to 60 % of the radius
        q = rng.normal(size=4)
        pose = Pose(head, q / np.linalg.norm(q))  # arbitrary orientation
        rgb, depth, cov = outward.render(pose, k)
        gt, _ = outward.scene.render(Camera(pose, k))
        assert np.isfinite(rgb).all() and np.isfinite(depth).all()
        assert cov.mean() > 0.9
        vals.append(psnr(rgb, gt))
    print("outward PSNR (dB):", [round(v, 2) for v in vals])
    assert min(vals) >= 30.0


def _no_line(err: np.ndarray, name: str):
    """No artefact line along a seam or through a pole: a line would raise the error along
    most of a row or column, so each row's and column's median error stays small
    (silhouette errors are local and do not move a median)."""
    e = err.mean(axis=-1)
    for axis, what in ((1, "row"), (0, "column")):
        m = np.median(e, axis=axis)
        assert m.max() < 0.01, f"{name}: artefact {what} {int(np.argmax(m))} (median error {m.max():.3f})"
    if SAVE:
        from lfplay.asset.images import write_png

        SAVE.mkdir(parents=True, exist_ok=True)
        write_png(SAVE / f"{name}.png", np.clip(np.kron(err * 4, np.ones((4, 4, 1))), 0, 1))


SAVE = Path(os.environ["LFPLAY_SPHERE_SAVE"]) if os.environ.get("LFPLAY_SPHERE_SAVE") else None  # error images of pole/seam views


@pytest.mark.parametrize("layout", ["fibonacci", "geodesic"])
def test_poles_and_seams(layout, inward, outward):
    k = Intrinsics.from_fov(64, 64, 60.0)
    caps = (inward, outward) if layout == "fibonacci" else (
        Captured(dict(IN_SPEC, layout="geodesic", count=252), R.object_scene()),)
    for cap in caps:
        inward_rig = cap.rig.surface.facing == "in"
        for sgn in (1.0, -1.0):  # north and south pole
            if inward_rig:
                pose = Pose.look_at((0.0, 3.0 * sgn, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 1.0))
                kk = Intrinsics.from_fov(64, 64, math.degrees(2 * math.atan(0.7 / 3.0)))
            else:
                pose = Pose.look_at((0.02, 0.05 * sgn, -0.03), (0.02, 5.0 * sgn, -0.03), (0.0, 0.0, 1.0))
                kk = k
            rgb, depth, cov = cap.render(pose, kk)
            gt, _ = cap.scene.render(Camera(pose, kk))
            name = f"{cap.rig.surface.facing}-{layout}-{'north' if sgn > 0 else 'south'}"
            assert np.isfinite(rgb).all() and np.isfinite(depth).all() and np.isfinite(cov).all(), name
            assert cov.min() > 0.0, name  # every pixel is covered by some camera
            assert psnr(rgb, gt) >= 30.0, (name, psnr(rgb, gt))
            _no_line(np.abs(rgb - gt), name)
    # an outward view across a cube-map seam and the Fibonacci spiral's start (yaw sweep)
    for yaw in np.linspace(0, 2 * math.pi, 5)[:-1]:
        pose = Pose.look_at((0.05, 0.0, 0.0), (0.05 + math.cos(yaw), 0.7, math.sin(yaw)))
        rgb, _, cov = outward.render(pose, k)
        gt, _ = outward.scene.render(Camera(pose, k))
        assert np.isfinite(rgb).all() and psnr(rgb, gt) >= 30.0
        _no_line(np.abs(rgb - gt), f"yaw {yaw:.2f}")


@pytest.mark.parametrize("rig_name", ["inward", "outward"])
def test_reference_matches_warp(rig_name, request):
    cap = request.getfixturevalue(rig_name)
    k = Intrinsics.from_fov(32, 32, 40.0)
    if rig_name == "inward":
        pose = Pose.look_at((1.2, 0.9, 2.6), (0.0, 0.1, 0.0))
    else:
        pose = Pose.look_at((0.08, -0.05, 0.1), (1.0, 0.3, -1.0))
    alpha = cap.state.spacing
    # cubic: the depth-mode blend's Catmull-Rom weight (1 by default; 0.4 a blend with bilinear)
    for focus, s, cubic in (("depth", 1.0, 1.0), ("depth", 0.0, 1.0), ("depth", 1.0, 0.4), (0.8 * cap.near, 3.0, 1.0)):
        sp = dataclasses.replace(cap.search, cubic=cubic)
        a = cap.state.render(pose, k, focus=focus, alpha=alpha, s=s, search=sp)
        b = R.render(cap.rig.surface, cap.rig.cameras, cap.colour, cap.depth, pose, k, focus=focus, alpha=alpha, s=s,
                     search=sp)
        drgb = np.abs(a[0] - b[0]).max(axis=-1)
        # float32 vs float64: a depth-search step may flip on a few pixels, nothing more
        assert (drgb > 2e-3).mean() <= 0.01, (focus, (drgb > 2e-3).mean())
        assert drgb.mean() < 1e-3
        dd = np.abs(a[1] - b[1]) / np.maximum(b[1], 1e-6)
        assert (dd > 1e-3).mean() <= 0.01
        assert (np.abs(a[2] - b[2]) > 1e-3).mean() <= 0.01


def test_player_roundtrip_and_default_pose(inward, outward, tmp_path):
    for cap in (inward, outward):
        out = tmp_path / f"asset-{cap.rig.surface.facing}"
        with AssetWriter(out, cap.rig.cameras, cap.rig.surface, rig_spec=cap.rig.spec) as w:
            w.add_frame(cap.colour, cap.depth)
        player = lfplay.open(out)
        pose = player.default_pose
        c = cap.rig.surface
        dist = np.linalg.norm(pose.position - c.center)
        if c.facing == "in":
            assert dist > c.radius
            assert np.allclose(pose.forward, (c.center - pose.position) / dist, atol=1e-9)
        else:
            assert dist < 1e-9
        fov = 30.0 if c.facing == "in" else 50.0  # inward: rays inside the capture cameras' cones
        for focus in ("depth", "plane"):
            f = player.render(pose, 48, 48, fov, focus=focus)
            assert np.isfinite(f.rgb).all() and (f.coverage > 0).mean() > 0.99
            assert f.rgb.std() > 0.02  # an image, not a flat fill
        gt, _ = cap.scene.render(Camera(pose, Intrinsics.from_fov(48, 48, fov)))
        assert psnr(player.render(pose, 48, 48, fov).rgb, gt) >= 30.0  # through the 8-bit PNG atlas
        ch = player.depth_aperture  # the default depth-mode aperture, cross-validated on sphere cameras too
        assert ch["pixels"] >= crossval.MIN_PIXELS and (ch["radius"], ch["exponent"]) in crossval.CANDIDATES, ch
        assert len(ch["cameras"]) == crossval.HELD_OUT and np.all(np.isfinite(ch["scores"])), ch


def test_outward_viewer_outside_the_rig(outward):
    """A viewer outside an outward rig (twice its radius from the centre) looking away from it:
    most view lines miss the camera sphere. Each crosses it at its closest approach
    (kernels.sphere.surface), so the cameras that look that way are searched and blended
    (coverage > 0) instead of the picture being extended from a few covered pixels."""
    r = outward.rig.surface.radius
    k = Intrinsics.from_fov(48, 48, 70.0)
    poses = [Pose.look_at((2 * r, 0.0, 0.0), (3.0, 0.4, 0.2), (0.0, 1.0, 0.0)),
             Pose.look_at((0.0, -1.5 * r, 1.5 * r), (0.3, -0.8, 3.0), (0.0, 1.0, 0.0))]
    for pose in poses:
        o, d = (np.asarray(v, np.float64) for v in R.pixel_rays(pose, k, np.zeros(3)))
        miss = ~R.ray_sphere(o, d, np.zeros(3), r)[2]
        assert miss.mean() > 0.3  # the case under test: many lines miss the rig sphere
        rgb, depth, cov = outward.render(pose, k)
        gt, _ = outward.scene.render(Camera(pose, k))
        assert np.isfinite(rgb).all() and np.isfinite(depth).all()
        assert (cov.reshape(-1)[miss] > 0).mean() > 0.95
        print("outside viewer PSNR (dB):", round(psnr(rgb, gt), 2), "missing lines", round(float(miss.mean()), 2))
        assert psnr(rgb, gt) >= 28.0
        b = R.render(outward.rig.surface, outward.rig.cameras, outward.colour, outward.depth, pose, k, focus="depth",
                     alpha=outward.state.spacing, s=1.0, search=outward.search)
        drgb = np.abs(rgb - b[0]).max(axis=-1)
        # float32 vs float64 (the room's walls are seen at grazing angles from out here)
        assert drgb.mean() < 2e-3 and (drgb > 2e-2).mean() <= 0.01 and np.abs(cov - b[2]).max() < 1e-3


def _views(specs, size: int):
    """(pose, intrinsics) of square views from (eye, target, vertical fov) with y up."""
    return [(Pose.look_at(eye, target, (0.0, 1.0, 0.0)), Intrinsics.from_fov(size, size, fov)) for eye, target, fov in specs]


def test_inward_viewer_outside_the_rig_floor():
    """Viewers 1.6-1.95 radii from an inward rig's centre, over a floor that runs on past the
    sphere (objects on a floor): lines that miss the rig sphere cross it at their closest
    approach, and the extra depth search consults the cameras nearest to the foot that have
    the ray in view on the far side of the centre, which look across at what the cameras near
    the view line do not see (kernels.sphere.foot_view), then the near side's where the far
    side's find nothing (the rig's 50-degree cameras see the floor and walls out here only
    obliquely)."""
    cap = Captured(IN_SPEC, R.floor_scene())
    vals = []
    for pose, k in _views([((0.0, 1.8, 3.4), (0.0, -0.3, 0.0), 60.0), ((2.8, 0.6, -1.5), (0.0, -0.2, 0.0), 70.0),
                           ((-1.0, 3.2, 2.0), (0.0, 0.0, 0.0), 55.0)], 48):
        o, d = R.pixel_rays(pose, k, np.zeros(3))
        assert (~R.ray_sphere(o, d, np.zeros(3), 2.0)[2]).mean() > 0.05  # some lines miss the sphere
        rgb, depth, cov = cap.render(pose, k)
        gt, _ = cap.scene.render(Camera(pose, k))
        assert np.isfinite(rgb).all() and np.isfinite(depth).all() and cov.min() > 0.0
        vals.append(psnr(rgb, gt))
        if len(vals) == 1:
            b = R.render(cap.rig.surface, cap.rig.cameras, cap.colour, cap.depth, pose, k, focus="depth",
                         alpha=cap.state.spacing, s=1.0, search=cap.search)
            drgb = np.abs(rgb - b[0]).max(axis=-1)
            assert drgb.mean() < 1e-3 and (drgb > 2e-2).mean() <= 0.01 and np.abs(cov - b[2]).max() < 1e-3
    print("inward, viewer outside, floor PSNR (dB):", [round(v, 2) for v in vals])
    assert vals[0] >= 18.5 and vals[1] >= 16.9 and vals[2] >= 29.0 and np.mean(vals) >= 21.5


def test_default_search_steps_find_the_floor_from_inside_the_rig():
    """Viewers inside an inward rig, over a floor that runs on past it (the corpus's front views):
    8 march steps across the depth range step over surfaces; the default 32 iterations (16 steps,
    16 bisections) render closer to the truth."""
    from lfplay.playback.settings import DEFAULT_ITERATIONS

    cap = Captured(IN_SPEC, R.floor_scene())
    gain = []
    for pose, k in _views([((0.0, 0.6, 1.2), (0.0, -0.3, 0.0), 70.0), ((1.0, 0.3, -0.6), (0.0, -0.2, 0.0), 70.0),
                           ((-0.5, 1.0, 0.7), (0.0, 0.0, 0.0), 60.0)], 64):
        gt, _ = cap.scene.render(Camera(pose, k))
        q = []
        for it in (16, DEFAULT_ITERATIONS):
            sp = search_for_iterations(cap.near, cap.far, it)
            rgb = cap.state.render(pose, k, focus="depth", alpha=1.5 * cap.state.spacing, s=4.0, search=sp)[0]
            assert np.isfinite(rgb).all()
            q.append(psnr(rgb, gt))
        gain.append(q[1] - q[0])
    assert DEFAULT_ITERATIONS == 32 and min(gain) > -0.1 and np.mean(gain) >= 0.5, gain
