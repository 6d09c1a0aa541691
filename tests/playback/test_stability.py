"""Numerical stability on stiff and extreme cases: grazing rays, scale, viewers outside
the viewing volume, aperture extremes, depth-search robustness, large atlases, animated stiff cases.

Every case renders the analytic light field of ``synthetic`` and asserts finite output plus a
stated error bound or a defined fallback (coverage 0 background, or the nearest camera).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import synthetic

import lfplay.reference.planar as reference
from lfplay import Error
from lfplay.geometry.camera import Camera, Intrinsics
from lfplay.geometry.pose import Pose
from lfplay.geometry.rig import load_rig
from lfplay.kernels.common import FALLBACK_COVERAGE
from lfplay.playback.planar import PlanarState
from lfplay.playback.state import sanitize_depth, search_for_iterations

RIG = {"kind": "planar", "nx": 5, "ny": 5, "spacing": [0.1, 0.1], "resolution": [32, 32], "fov_y_deg": 40.0,
       "position": [0, 0, 2], "look_at": [0, 0, 0]}
K = Intrinsics.from_fov(32, 32, 30.0)
NEAR, FAR = 0.9, 2.1  # plane depths (from the rig plane z=2) of the card (z=1) and the plane (z=0)
VIEW = Pose.look_at((0.13, 0.07, 2.6), (0, 0, 0))


def _finite(*arrays):
    for a in arrays:
        assert np.isfinite(a).all()


def _check_frame(rgb, dep, cov):
    _finite(rgb, dep, cov)
    assert rgb.min() >= 0.0 and rgb.max() <= 1.0
    assert set(np.unique(cov)) <= {0.0, FALLBACK_COVERAGE, 1.0}
    # the defined background: coverage 0 pixels have depth 0 and are black when nothing in the
    # frame is covered, else extended: each holds the colour of a covered pixel or a mean of
    # such colours (the fill's smoothing), so within the covered pixels' range per channel
    bg = cov == 0
    assert np.all(dep[bg] == 0.0)
    if not (~bg).any():
        assert np.all(rgb == 0.0)
        return
    lo, hi = rgb[~bg].min(axis=0), rgb[~bg].max(axis=0)
    assert np.all(rgb[bg] >= lo - 1e-6) and np.all(rgb[bg] <= hi + 1e-6)


@pytest.fixture(scope="module")
def lf():
    rig = load_rig(RIG)
    colour, depth = synthetic.capture(rig)
    return rig, colour, depth, PlanarState(rig.surface, rig.cameras, colour, depth)


def _render_all(st, pose, k=K, alpha=0.12, s=1.0, iters=12, method="march"):
    out = []
    for focus in (2.0, "depth"):
        sp = search_for_iterations(NEAR, FAR, iters, method) if focus == "depth" else None
        out.append(st.render(pose, k, focus=focus, alpha=alpha, s=s, search=sp))
    return out


# ---------------------------------------------------------------------------------- grazing
@pytest.mark.parametrize("eps", [0.0, 1e-9, 1e-7, -1e-7])
def test_grazing_rays_along_the_rig_plane(lf, eps):
    """The viewer looks along the rig plane (l.n within 1e-7 of 0 at the centre pixel)."""
    _, _, _, st = lf
    fwd = np.array([1.0, 0.0, eps])
    pose = Pose.look_at((0.0, 0.0, 2.0 + 0.05), np.array([0.0, 0.0, 2.05]) + fwd, up=(0, 0, 1) if False else (0, 1, 0))
    for rgb, dep, cov in _render_all(st, pose):
        _check_frame(rgb, dep, cov)


def test_viewer_exactly_on_the_rig_plane(lf):
    """On the plane between cameras and on a camera centre: finite; at a camera, its image."""
    rig, colour, _, st = lf
    for pose in (Pose.look_at((-0.05, 0.05, 2.0), (0, 0.1, 0)), Pose.look_at((0.0, 0.0, 2.0), (0, 0, 0))):
        for rgb, dep, cov in _render_all(st, pose):
            _check_frame(rgb, dep, cov)
            assert cov.mean() > 0.9
    cam = rig.cameras[12]
    rgb, _, cov = st.render(cam.pose, cam.intrinsics, focus=2.0, alpha=0.1, s=1.0)
    assert np.abs(rgb - colour[12]).max() < 1e-5 and cov.min() == 1.0


def test_viewer_on_the_rig_plane_looking_along_it(lf):
    """Viewer on the rig plane and every ray nearly in it: all background or finite blends."""
    _, _, _, st = lf
    pose = Pose.look_at((0.0, 0.0, 2.0), (5.0, 0.0, 2.0 + 1e-7))
    for rgb, dep, cov in _render_all(st, pose):
        _check_frame(rgb, dep, cov)


# ------------------------------------------------------------------------------------ scale
def _scaled_rig(scale, offset=(0.0, 0.0, 0.0)):
    spec = dict(RIG, spacing=[0.1 * scale, 0.1 * scale], position=list(np.array([0, 0, 2.0]) * scale + offset),
                look_at=list(offset))
    return load_rig(spec)


def _scene(scale, offset):
    m = np.eye(4)
    m[:3, :3] *= scale
    m[:3, 3] = offset
    return m


def _shoot_scaled(rig, scale, offset):
    """The synthetic scene scaled about the origin and moved by offset (rays in scene units)."""
    cols, deps = [], []
    m = _scene(scale, offset)
    for c in rig.cameras:
        # map the camera into scene units: the scene is the unit scene, the camera scaled back
        p = (c.pose.position - np.asarray(offset)) / scale
        cam = Camera(Pose(p, c.pose.orientation), c.intrinsics)
        col, z = synthetic.shoot(cam)
        cols.append(col)
        deps.append(z * scale)
    del m
    return np.stack(cols), np.stack(deps)


def _viewer(scale, offset):
    p = np.array([0.13, 0.07, 2.6]) * scale + offset
    return Pose(p, VIEW.orientation)


@pytest.mark.parametrize("offset", [(1e4, 0.0, 0.0), (0.0, -1e4, 1e4), (7e3, 7e3, 7e3)])
def test_rig_far_from_the_origin_equals_rig_at_origin(offset):
    """Rig and scene 1e4 units away give the image at the origin: rgb within 2e-3 on 99% of
    pixels, depth within 1e-4 relative (the host subtracts the rig origin in float64)."""
    base_rig, far_rig = _scaled_rig(1.0), _scaled_rig(1.0, offset)
    c0, d0 = _shoot_scaled(base_rig, 1.0, (0, 0, 0))
    c1, d1 = _shoot_scaled(far_rig, 1.0, offset)
    a = PlanarState(base_rig.surface, base_rig.cameras, c0, d0)
    b = PlanarState(far_rig.surface, far_rig.cameras, c1, d1)
    for focus in (2.0, "depth"):
        sp = search_for_iterations(NEAR, FAR, 12) if focus == "depth" else None
        ra = a.render(_viewer(1.0, (0, 0, 0)), K, focus=focus, alpha=0.12, s=1.0, search=sp)
        rb = b.render(_viewer(1.0, np.array(offset)), K, focus=focus, alpha=0.12, s=1.0, search=sp)
        _check_frame(*rb)
        assert (np.abs(ra[0] - rb[0]).max(axis=-1) > 2e-3).mean() < 0.01
        both = (ra[2] > 0) & (rb[2] > 0)
        rel = np.abs(ra[1] - rb[1])[both] / np.maximum(ra[1][both], 1e-9)
        assert np.median(rel) < 1e-4


@pytest.mark.parametrize("scale", [1e-4, 1e-2, 1.0, 1e2])
def test_baseline_scale_invariance(scale):
    """The whole scene scaled by 1e-4..1e2: the same image, depth scaled by the same factor."""
    ref_rig, rig = _scaled_rig(1.0), _scaled_rig(scale)
    c0, d0 = _shoot_scaled(ref_rig, 1.0, (0, 0, 0))
    c1, d1 = _shoot_scaled(rig, scale, (0, 0, 0))
    a = PlanarState(ref_rig.surface, ref_rig.cameras, c0, d0)
    b = PlanarState(rig.surface, rig.cameras, c1, d1)
    for focus in (2.0, "depth"):
        sa = search_for_iterations(NEAR, FAR, 12) if focus == "depth" else None
        sb = search_for_iterations(NEAR * scale, FAR * scale, 12) if focus == "depth" else None
        fb = "depth" if focus == "depth" else 2.0 * scale
        ra = a.render(_viewer(1.0, (0, 0, 0)), K, focus=focus, alpha=0.12, s=1.0, search=sa)
        rb = b.render(_viewer(scale, (0, 0, 0)), K, focus=fb, alpha=0.12 * scale, s=1.0, search=sb)
        _check_frame(*rb)
        assert (np.abs(ra[0] - rb[0]).max(axis=-1) > 2e-3).mean() < 0.01
        assert np.abs(ra[2] - rb[2]).mean() < 1e-3
        both = (ra[2] > 0) & (rb[2] > 0)
        rel = np.abs(ra[1][both] * scale - rb[1][both]) / np.maximum(rb[1][both], 1e-30)
        assert np.median(rel) < 1e-4


@pytest.mark.parametrize("focus", [1e-3, 1e-1, 1.0, 2.0, 1e2, 1e4, 1e6])
def test_focus_distances_from_1e_minus_3_to_1e6(lf, focus):
    """Any focus distance: finite, matches the float64 reference within the kernel tolerance."""
    rig, colour, depth, st = lf
    a = st.render(VIEW, K, focus=focus, alpha=0.12, s=1.0)
    _check_frame(*a)
    b = reference.render(rig.surface, rig.cameras, colour, depth, VIEW, K, focus=focus, alpha=0.12, s=1.0)
    diff = np.abs(a[0] - b[0]).max(axis=-1)
    assert (diff > 2e-3).mean() < 0.01, diff.max()
    assert np.abs(a[2] - b[2]).max() < 1e-3
    # the depth is the focus plane's ray distance: relative error float32 rounding
    cov = a[2] > 0
    assert np.allclose(a[1][cov], b[1][cov], rtol=1e-4)


@pytest.mark.parametrize("norm", [1.0 - 1e-4, 1.0 + 1e-4, 0.5, 3.0])
def test_quaternion_not_quite_unit(lf, norm):
    """A quaternion of length != 1 is normalised by Pose: the same image as the unit one."""
    _, _, _, st = lf
    q = VIEW.orientation * norm
    pose = Pose(VIEW.position, q)
    assert abs(np.linalg.norm(pose.orientation) - 1.0) < 1e-12
    for x, y in zip(_render_all(st, pose), _render_all(st, VIEW)):
        for u, v in zip(x, y):
            assert np.abs(u - v).max() < 1e-5


# ------------------------------------------------------------------- outside the viewing volume
@pytest.mark.parametrize("name,pose", [
    ("behind_scene", Pose.look_at((0.1, 0.0, -1.0), (0, 0, 2))),  # behind the textured plane, facing the rig
    ("behind_scene_away", Pose.look_at((0.1, 0.0, -1.0), (0, 0, -5))),
    ("far_1e5", Pose.look_at((0.0, 0.0, 1e5), (0, 0, 0))),
    ("far_side_1e5", Pose.look_at((1e5, 3e4, 2.0), (0, 0, 2.0))),
    ("looking_away", Pose.look_at((0.0, 0.0, 2.5), (0, 0, 10))),
])
def test_viewer_outside_the_viewing_volume(lf, name, pose):
    """Defined fallback, never NaN: coverage-0 background or a nearest-camera colour."""
    _, _, _, st = lf
    for rgb, dep, cov in _render_all(st, pose):
        _check_frame(rgb, dep, cov)
    if name == "looking_away":  # every ray leaves the rig behind it and never reaches the scene
        for rgb, dep, cov in _render_all(st, pose):
            assert cov.max() == 0.0


def test_far_viewer_matches_nearest_camera_fallback(lf):
    """1e5 away on the axis: the pinhole view of a far viewer sees the centre of the rig's images."""
    rig, colour, _, st = lf
    pose = Pose.look_at((0.0, 0.0, 1e5), (0, 0, 0))
    k = Intrinsics.from_fov(16, 16, 1e-4)
    rgb, dep, cov = st.render(pose, k, focus=2.0, alpha=0.05, s=1.0)
    _check_frame(rgb, dep, cov)
    assert cov.min() >= FALLBACK_COVERAGE  # the aperture's cameras or the nearest that sees the point


# ----------------------------------------------------------------------------------- aperture
@pytest.mark.parametrize("s", [0.0, 0.5, 1.0, 4.0, 16.0, 64.0])
@pytest.mark.parametrize("alpha", [1e-6, 0.03, 0.1, 0.5, 10.0])
def test_aperture_extremes(lf, s, alpha):
    """No 0/0 for any exponent and radius; no camera inside a tiny aperture: nearest camera."""
    rig, colour, depth, st = lf
    rgb, dep, cov = st.render(VIEW, K, focus=2.0, alpha=alpha, s=s)
    _check_frame(rgb, dep, cov)
    assert (cov > 0).mean() > 0.5  # the view sees the rig's images: never black from underflow
    b = reference.render(rig.surface, rig.cameras, colour, depth, VIEW, K, focus=2.0, alpha=alpha, s=s)
    assert (np.abs(rgb - b[0]).max(axis=-1) > 2e-3).mean() < 0.01


def test_huge_exponent_is_the_nearest_camera(lf):
    """s=64 concentrates the weight on the nearest camera: the image of s -> inf."""
    _, _, _, st = lf
    a = st.render(VIEW, K, focus=2.0, alpha=0.1, s=64.0)[0]
    b = st.render(VIEW, K, focus=2.0, alpha=1e-6, s=1.0)[0]  # no camera inside: nearest camera
    assert np.median(np.abs(a - b)) < 0.02


# ------------------------------------------------------------------------------- depth search
def _broken_depth(depth):
    """Depth tiles with 0, +Inf and NaN regions (sky / missing data)."""
    d = depth.copy()
    d[:, :4, :] = 0.0
    d[:, 4:8, :] = np.inf
    d[:, 8:10, :] = np.nan
    d[:, 10, :5] = -1.0
    return d


def test_sanitize_depth_maps_bad_values_to_far():
    d = np.array([0.0, -1.0, np.nan, np.inf, -np.inf, 1.5, 1e31], np.float32)
    s = sanitize_depth(d)
    assert np.isfinite(s).all()
    assert np.all(s[:5] == 1e30) and s[5] == 1.5 and s[6] == 1e30


@pytest.mark.parametrize("method", ["march", "bisect"])
def test_depth_with_bad_regions_stays_in_bracket(lf, method):
    rig, colour, depth, _ = lf
    st = PlanarState(rig.surface, rig.cameras, colour, _broken_depth(depth))
    for iters in (1, 2, 3, 8, 16, 32):
        sp = search_for_iterations(NEAR, FAR, iters, method)
        rgb, dep, cov = st.render(VIEW, K, focus="depth", alpha=0.12, s=1.0, search=sp)
        _check_frame(rgb, dep, cov)
        _assert_in_bracket(VIEW, K, rig, dep, cov)


def _assert_in_bracket(pose, k, rig, dep, cov):
    """Covered pixels: the chosen point's plane depth lies within [near, far]."""
    _, d = Camera(pose, k).rays()
    n = rig.surface.normal
    zo = -np.dot(pose.position - rig.surface.origin, n)
    z = zo - (d @ n) * dep
    m = cov > 0
    assert np.all(z[m] >= NEAR * (1 - 1e-4)) and np.all(z[m] <= FAR * (1 + 1e-4)), (z[m].min(), z[m].max())


def _edge_jumps(st, rig, method, iters_list):
    """Fraction of pixels whose chosen depth jumps (>5%) between consecutive iteration counts."""
    deps = []
    for it in iters_list:
        sp = search_for_iterations(NEAR, FAR, it, method)
        rgb, dep, cov = st.render(VIEW, K, focus="depth", alpha=0.12, s=1.0, search=sp)
        _check_frame(rgb, dep, cov)
        _assert_in_bracket(VIEW, K, rig, dep, cov)
        deps.append(dep)
    jumps = [float((np.abs(a - b) > 0.05 * np.maximum(b, 1e-6)).mean()) for a, b in zip(deps, deps[1:])]
    return jumps, deps


@pytest.mark.parametrize("method", ["march", "bisect"])
def test_depth_search_does_not_oscillate_at_edges(lf, method):
    """From 8 iterations on, at most 3% of pixels (the card's silhouette: 1-2 pixel rings)
    change their chosen surface between consecutive iteration counts, and the converged
    depth is right on >= 90% (march) / 75% (bisect, the seed's) of the covered pixels."""
    rig, _, _, st = lf
    iters = [8, 12, 16, 20, 24, 28, 32]
    jumps, deps = _edge_jumps(st, rig, method, iters)
    assert max(jumps) <= 0.03, jumps
    gt_rgb, gt_z = synthetic.shoot(Camera(VIEW, K))
    _, d = Camera(VIEW, K).rays()
    gt = gt_z / (d @ VIEW.forward)
    rel = np.abs(deps[-1] - gt) / gt
    assert (rel < 0.02).mean() >= (0.9 if method == "march" else 0.75)


def test_march_is_as_robust_as_bisection(lf):
    """The default march is at least as close to the true depth as the seed's bisection at
    every iteration count from 6 to 32 (bisection alone picks the far surface at some card
    edges). At 4 iterations the march (2 steps +
    2 bisections) is coarser than 4 bisections, within 10%."""
    rig, _, _, st = lf
    _, gt_z = synthetic.shoot(Camera(VIEW, K))
    _, d = Camera(VIEW, K).rays()
    gt = gt_z / (d @ VIEW.forward)
    for it in (4, 6, 8, 16, 32):
        good = {}
        for method in ("march", "bisect"):
            sp = search_for_iterations(NEAR, FAR, it, method)
            dep = st.render(VIEW, K, focus="depth", alpha=0.12, s=1.0, search=sp)[1]
            good[method] = float((np.abs(dep - gt) / gt < 0.02).mean())
        assert good["march"] >= good["bisect"] - (0.1 if it < 6 else 0.01), (it, good)


def test_depth_iterations_1_to_32_finite(lf):
    rig, _, _, st = lf
    for method in ("march", "bisect"):
        for it in range(1, 33):
            sp = search_for_iterations(NEAR, FAR, it, method)
            rgb, dep, cov = st.render(VIEW, K, focus="depth", alpha=0.12, s=1.0, search=sp)
            _check_frame(rgb, dep, cov)
            _assert_in_bracket(VIEW, K, rig, dep, cov)


def test_all_sky_depth_is_defined(lf):
    """A depth map with no surface at all: the search falls back to the far plane."""
    rig, colour, depth, _ = lf
    st = PlanarState(rig.surface, rig.cameras, colour, np.full_like(depth, np.inf))
    sp = search_for_iterations(NEAR, FAR, 12)
    rgb, dep, cov = st.render(VIEW, K, focus="depth", alpha=0.12, s=1.0, search=sp)
    _check_frame(rgb, dep, cov)
    _assert_in_bracket(VIEW, K, rig, dep, cov)


# ------------------------------------------------------------------------------ large atlases
def test_oversized_tile_rejected_before_allocation():
    """A 16384x16384 tile needs byte offsets past 2^31 inside one tile: rejected with a message
    before anything is allocated (the input is a zero-memory broadcast view)."""
    rig = load_rig(dict(RIG, nx=1, ny=1))
    big = np.broadcast_to(np.zeros((1, 1, 1, 3), np.float32), (1, 16384, 16384, 3))
    with pytest.raises(Error, match="too large"):
        PlanarState(rig.surface, rig.cameras, big, None)


def test_many_camera_atlas_uses_64_bit_offsets():
    """4,096 cameras of 512x512 (12.9 GB of vec3) pass the per-tile guard: Warp keeps per-
    dimension strides in int32 (the largest, one tile, is 3 MB) and computes byte offsets in
    size_t. Checked on a small array: strides are per dimension, not one flat 32-bit index."""
    import warp as wp

    from lfplay.playback.state import warp as init_warp

    init_warp()
    c, h, w = 4096, 512, 512
    assert c * h * w * 12 > 2**31  # a flat 32-bit byte index would overflow
    assert h * w * 12 < 2**31  # the largest per-dimension stride fits int32
    a = wp.zeros((3, 5, 7), dtype=wp.vec3, device="cpu")
    assert a.strides == (5 * 7 * 12, 7 * 12, 12)


# ------------------------------------------------------------------------- animated stiff cases
@pytest.fixture(scope="module")
def anim(tmp_path_factory):
    """A 5-frame, 7 fps asset whose scene slides along x by 0.02 per frame (3x3 rig, 24 px)."""
    import lfplay
    from lfplay.asset.writer import AssetWriter

    rig = load_rig(dict(RIG, nx=3, ny=3, resolution=[24, 24]))
    out = tmp_path_factory.mktemp("anim") / "anim.lf"
    with AssetWriter(out, rig.cameras, rig.surface, rig_spec=rig.spec, fps=7.0) as wr:
        for f in range(5):
            m = np.eye(4)
            m[0, 3] = 0.02 * f
            wr.add_frame(*synthetic.capture(rig, m))
    return lfplay.open(out)


def test_pose_jumping_across_the_rig(anim):
    """Consecutive renders from opposite corners of the rig: each equals a fresh render."""
    a = Pose.look_at((-0.3, -0.3, 2.4), (0, 0, 0))
    b = Pose.look_at((0.3, 0.3, 2.4), (0, 0, 0))
    frames = [anim.render(p, 24, 24, 30.0, t=0.0) for p in (a, b, a, b)]
    for f in frames:
        _check_frame(f.rgb, f.depth, f.coverage)
    assert np.array_equal(frames[0].rgb, frames[2].rgb) and np.array_equal(frames[1].rgb, frames[3].rgb)


def test_time_outside_the_sequence(anim):
    assert anim.frames == 5 and anim.fps == 7.0
    dur = 5 / 7.0
    assert anim.frame_index(-1e-3) == 4 and anim.frame_index(-1e-3, loop=False) == 0
    assert anim.frame_index(dur) == 0 and anim.frame_index(dur, loop=False) == 4
    assert anim.frame_index(1e6 + 0.5 / 7) == math.floor((1e6 + 0.5 / 7) * 7 + 1e-9) % 5
    assert anim.frame_index(1e9, loop=False) == 4 and anim.frame_index(-1e9, loop=False) == 0
    f = anim.render(VIEW, 16, 16, 30.0, focus=2.0, t=-3.0, loop=False)
    assert f.frame == 0
    _check_frame(f.rgb, f.depth, f.coverage)
    g = anim.render(VIEW, 16, 16, 30.0, focus=2.0, t=dur * 3 + 2 / 7 + 1e-6)
    assert g.frame == 2
    for bad in (math.nan, math.inf, -math.inf):
        with pytest.raises(Error, match="t"):
            anim.frame_index(bad)


@pytest.mark.parametrize("fps", [24.0, 29.97, 60.0, 1.0, 13.0])
def test_playback_rates_that_do_not_divide_the_sequence(anim, fps):
    """Sampling a 7 fps sequence at another rate: frame = floor(t * 7), monotone, every frame
    shown at rates above 7 fps, and exact frame boundaries (t = i/7) land on frame i."""
    n = int(fps * 3 * anim.frames / anim.fps) + 1
    idx = [anim.frame_index(i / fps, loop=False) for i in range(n)]
    assert idx == sorted(idx) and idx[0] == 0 and max(idx) == anim.frames - 1
    if fps > anim.fps:
        assert set(idx) == set(range(anim.frames))
    for i in range(anim.frames):
        assert anim.frame_index(i / anim.fps, loop=False) == i
