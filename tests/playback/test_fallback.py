"""The one fallback order: never black where a capture camera saw the point.

Views past the rig's edge of the analytic light field (``synthetic``): where the aperture
holds no camera, the nearest camera that sees the point fills in (coverage
FALLBACK_COVERAGE); where no camera saw it, the extension pass (coverage 0). Planar and
sphere kernels follow the same order (the same cameras played through both), and the
NumPy references are held to the kernels with stated tolerances.
"""

from __future__ import annotations

import numpy as np
import pytest
import synthetic

import lfplay.reference.fill as ref_fill
import lfplay.reference.planar as ref_planar
import lfplay.reference.sphere as ref_sphere
from lfplay.geometry.camera import Camera, Intrinsics
from lfplay.geometry.pose import Pose
from lfplay.geometry.rig import load_rig
from lfplay.geometry.surfaces import SphereSurface
from lfplay.kernels.common import FALLBACK_COVERAGE
from lfplay.playback.planar import PlanarState
from lfplay.playback.sphere import SphereState
from lfplay.playback.state import search_for_iterations, warp

RIG = {"kind": "planar", "nx": 5, "ny": 5, "spacing": [0.1, 0.1], "resolution": [40, 40], "fov_y_deg": 40.0,
       "position": [0, 0, 2], "look_at": [0, 0, 0]}
K = Intrinsics.from_fov(40, 40, 40.0)
SEARCH = search_for_iterations(0.9, 2.1, 16)
# Views past the rig's edge (it spans +-0.2): from beside the rig, from in front looking
# sideways, and from behind its corner looking out across the scene.
EDGE_POSES = {
    "beside": Pose.look_at((0.45, 0.0, 2.2), (0.5, 0.0, 0.0)),
    "front_sideways": Pose.look_at((0.1, 0.05, 1.6), (0.9, 0.2, 0.0)),
    "corner": Pose.look_at((-0.3, 0.3, 2.5), (-0.8, 0.7, 0.0)),
}
# a sphere of this radius through the rig plane plays the planar rig's cameras (facing in)
BIG = 1.0e3
# Stated tolerances, Warp float32 against the float64 NumPy references: rgb and depth within
# ATOL / RTOL except at near-ties that flip a camera choice or a search step.
ATOL = 2e-4
RTOL = 1e-4
MAX_FLIPPED = 0.01


@pytest.fixture(scope="module")
def lf():
    rig = load_rig(RIG)
    colour, depth = synthetic.capture(rig)
    return rig, colour, depth, PlanarState(rig.surface, rig.cameras, colour, depth)


@pytest.fixture(scope="module")
def as_sphere(lf):
    rig, colour, depth, _ = lf
    surface = SphereSurface(np.array([0.0, 0.0, 2.0 - BIG]), BIG, "in")
    return surface, SphereState(surface, rig.cameras, colour, depth)


def _seen(rig, depth, pose, k, tol=0.02):
    """Per pixel of the view: whether a capture camera saw its true surface point (a pixel
    or more inside its image, the capture depth there within tol of the point's z-depth)."""
    cam = Camera(pose, k)
    _, z = synthetic.shoot(cam)
    o, d = cam.rays()
    p = o + d * (z / (d @ pose.forward))[..., None]
    seen = np.zeros(z.shape, bool)
    for c, rc in enumerate(rig.cameras):
        q = (p - rc.pose.position) @ rc.pose.rotation
        zc = -q[..., 2]
        kk = rc.intrinsics
        u = kk.fx * q[..., 0] / zc + kk.cx
        v = kk.cy - kk.fy * q[..., 1] / zc
        ok = (zc > 0) & (u >= 1) & (v >= 1) & (u < kk.width - 1) & (v < kk.height - 1)
        dc = depth[c][np.clip(v.astype(int), 0, kk.height - 1), np.clip(u.astype(int), 0, kk.width - 1)]
        seen |= ok & (np.abs(dc - zc) <= tol * zc)
    return seen


@pytest.mark.parametrize("name", sorted(EDGE_POSES))
def test_never_black_where_a_camera_saw_the_surface(lf, name):
    rig, colour, depth, st = lf
    pose = EDGE_POSES[name]
    seen = _seen(rig, depth, pose, K)
    assert 0.2 < seen.mean() < 1.0  # the view runs past what the rig saw
    rgb, dep, cov = st.render(pose, K, focus="depth", alpha=0.12, s=1.0, search=SEARCH)
    assert set(np.unique(cov)) <= {0.0, FALLBACK_COVERAGE, 1.0}
    # every pixel whose surface point some camera saw is blended or taken from a camera, but
    # for deep disocclusions that only cameras far across the rig see; those and what no camera
    # saw are extended, so never black
    assert (cov[seen] > 0).mean() > 0.97, (cov[seen] > 0).mean()
    assert (cov == FALLBACK_COVERAGE).any()  # the aperture alone would leave holes here
    # and nothing is black: what no camera saw is extended from covered pixels
    assert (rgb.max(axis=-1) > 0.02).all()
    gt, _ = synthetic.shoot(Camera(pose, K))
    err = np.abs(rgb - gt).max(axis=-1)
    assert np.median(err[seen & (cov == FALLBACK_COVERAGE)]) < 0.05  # the fallback camera shows the point


@pytest.mark.parametrize("name", sorted(EDGE_POSES))
def test_focus_plane_falls_back_to_cameras_that_see_the_focus_point(lf, name):
    """Focus-plane mode (and assets without depth): 'sees' is 'has the focus point in view'."""
    rig, colour, _, _ = lf
    st = PlanarState(rig.surface, rig.cameras, colour, None)  # no depth
    pose = EDGE_POSES[name]
    rgb, dep, cov = st.render(pose, K, focus=2.0, alpha=0.12, s=1.0)
    cam = Camera(pose, K)
    o, d = cam.rays()
    n = rig.surface.normal
    t = (-2.0 - (o - rig.surface.origin) @ n) / (d @ n)
    p = o + d * t[..., None]
    in_view = np.zeros(t.shape, bool)
    for rc in rig.cameras:
        q = (p - rc.pose.position) @ rc.pose.rotation
        zc = -q[..., 2]
        kk = rc.intrinsics
        u = kk.fx * q[..., 0] / zc + kk.cx
        v = kk.cy - kk.fy * q[..., 1] / zc
        in_view |= (t > 0) & (zc > 0) & (u > 0.01) & (v > 0.01) & (u < kk.width - 0.01) & (v < kk.height - 0.01)
    assert np.array_equal(cov > 0, in_view | (cov > 0)) and (cov[in_view] > 0).all()
    assert (cov[~in_view] == 0).all()
    assert (rgb.max(axis=-1) > 0.02).all()


@pytest.mark.parametrize("name", sorted(EDGE_POSES))
@pytest.mark.parametrize("focus", [2.0, "depth"])
def test_references_match_kernels_past_the_edge(lf, as_sphere, name, focus):
    rig, colour, depth, st = lf
    surface, sst = as_sphere
    pose = EDGE_POSES[name]
    sp = SEARCH if focus == "depth" else None
    cases = [(st.render(pose, K, focus=focus, alpha=0.12, s=1.0, search=sp),
              ref_planar.render(rig.surface, rig.cameras, colour, depth, pose, K, focus=focus, alpha=0.12, s=1.0,
                                search=sp))]
    sf = focus if focus == "depth" else 2.0  # the focus sphere through the focus plane's centre
    cases.append((sst.render(pose, K, focus=sf, alpha=0.12, s=1.0, search=sp),
                  ref_sphere.render(surface, rig.cameras, colour, depth, pose, K, focus=sf, alpha=0.12, s=1.0,
                                    search=sp)))
    for a, b in cases:
        drgb = np.abs(a[0] - b[0]).max(axis=-1)
        assert (drgb > ATOL).mean() <= MAX_FLIPPED, (drgb > ATOL).mean()
        ddep = np.abs(a[1] - b[1])
        assert (ddep > ATOL + RTOL * np.abs(b[1])).mean() <= MAX_FLIPPED
        assert (a[2] != b[2]).mean() <= MAX_FLIPPED


@pytest.mark.parametrize("name", sorted(EDGE_POSES))
@pytest.mark.parametrize("alpha", [1e-6, 0.12])
def test_planar_and_sphere_follow_one_fallback_order(lf, as_sphere, name, alpha):
    """The planar rig's cameras played as a planar rig and as a sphere of radius 1e3 through
    the rig plane: the same cameras in the aperture and the same fallback cameras, so the same
    coverage class and colour (but for camera-distance near-ties and the sphere's curvature)."""
    rig, colour, depth, st = lf
    _, sst = as_sphere
    pose = EDGE_POSES[name]
    for focus in (2.0, "depth"):
        sp = SEARCH if focus == "depth" else None
        a = st.render(pose, K, focus=focus, alpha=alpha, s=1.0, search=sp)
        b = sst.render(pose, K, focus=focus, alpha=alpha, s=1.0, search=sp)
        assert (a[2] != b[2]).mean() <= 0.01, (focus, (a[2] != b[2]).mean())
        drgb = np.abs(a[0] - b[0]).max(axis=-1)
        assert (drgb > 2e-3).mean() <= 0.02, (focus, (drgb > 2e-3).mean())
        if alpha < 1e-3:  # no camera in any aperture: fallback cameras or extension only
            assert set(np.unique(a[2])) <= {0.0, FALLBACK_COVERAGE} and (a[2] > 0).mean() > 0.3


def test_fill_kernel_matches_numpy_twin(rng):
    """The extension pass against its NumPy twin on random holes, a corner block with no
    covered pixel in its rows and columns, an empty frame, and holes in a few columns only
    (the passes work only in the box that holds the pixels to fill): the same pixels, exactly."""
    from lfplay.kernels import fill

    wp = warp()
    h, w = 24, 32
    for case in range(7):
        cov = (rng.random((h, w)) > (0.3, 0.8, 0.97, 1.0, 0.0, 0.0, 0.0)[case]).astype(np.float32)
        if case == 1:
            cov[:10, :12] = 0.0
            cov[:10, :] = 0.0
            cov[:, :12] = 0.0
        if case == 4:  # a strip past the rig's right edge
            cov[:, 29:] = 0.0
        if case == 5:  # a small disocclusion and a strip, fallback coverage among the sources
            cov[rng.random((h, w)) < 0.3] = 0.5
            cov[9:12, 4:7] = 0.0
            cov[3:20, 25:27] = 0.0
        if case == 6:  # past two edges: the corner (no covered pixel in its rows or columns) takes the second round
            cov[18:, :] = 0.0
            cov[:, 26:] = 0.0
        dep = np.where(cov > 0, rng.uniform(1, 3, (h, w)), 0).astype(np.float32)
        rgb = np.where(cov[..., None] > 0, rng.random((h, w, 3)), 0).astype(np.float32)
        out = [wp.array(rgb, dtype=wp.vec3), wp.array(dep, dtype=float), wp.array(cov, dtype=float)]
        st = PlanarState.__new__(PlanarState)
        got = st._finish(out)[0]
        want = np.clip(ref_fill.extend(rgb, dep, cov), 0, 1)
        assert np.array_equal(got, want), case
        if cov.any():
            assert (got.max(axis=-1) > 0).all()
        assert fill.REACH >= 1.0


def test_fill_corner_takes_the_nearer_covered_pixel():
    """A corner whose rows and columns hold no covered pixel (a view past two edges of the
    rig) takes the colour whose way back to a covered pixel is shorter, as a clamped texture
    lookup would: not the column stretched down from a covered pixel far above."""
    h, w = 20, 20
    cov = np.ones((h, w), np.float32)
    cov[15:, :] = 0.0  # bottom strip
    cov[:, :5] = 0.0  # left strip
    cov[4:, 5] = 0.0  # column 5 covered only at its top: its stretch down runs from row 3
    rgb = np.zeros((h, w, 3), np.float32)
    rgb[cov > 0] = (0.2, 0.6, 0.2)
    rgb[:4, 5] = (0.9, 0.9, 1.0)  # far up: what the long stretch would bring down
    dep = np.where(cov > 0, 2.0, 0.0).astype(np.float32)
    wp = warp()
    st = PlanarState.__new__(PlanarState)
    got = st._finish([wp.array(rgb, dtype=wp.vec3), wp.array(dep, dtype=float), wp.array(cov, dtype=float)])[0]
    want = np.clip(ref_fill.extend(rgb, dep, cov), 0, 1)
    assert np.array_equal(got, want)
    corner = got[15:, :5]
    assert np.allclose(corner, (0.2, 0.6, 0.2)), corner.reshape(-1, 3)[:5]


@pytest.mark.parametrize("rig_kind", ["planar", "sphere"])
def test_fill_past_the_rig_keeps_the_local_mean_of_the_border(lf, rig_kind):
    """Past the rig's joint field of view (what no camera saw), a noisy capture's border
    texels copied one by one carry their noise into every pixel of the stretch; the smoothed
    extension (kernels/fill.py ``smooth``) is nearer the analytic scene there than the plain
    copy, on planar and sphere rigs alike, with the kernel equal to its NumPy twin, coverage
    0 and finite output."""
    rig = lf[0]
    colour, depth = synthetic.capture(rig)
    noisy = np.clip(colour + np.random.default_rng(1).normal(0.0, 0.05, colour.shape), 0, 1).astype(np.float32)
    if rig_kind == "planar":
        st = PlanarState(rig.surface, rig.cameras, noisy, depth)
    else:
        st = SphereState(SphereSurface(np.array([0.0, 0.0, 2.0 - BIG]), BIG, "in"), rig.cameras, noisy, depth)
    for name, pose in EDGE_POSES.items():
        st.extend = False
        rgb, dep, cov = st.render(pose, K, focus="depth", alpha=0.12, s=1.0, search=SEARCH)
        st.extend = True
        got, _, cov2 = st.render(pose, K, focus="depth", alpha=0.12, s=1.0, search=SEARCH)
        assert np.array_equal(cov, cov2) and np.isfinite(got).all()
        new = np.clip(ref_fill.extend(rgb, dep, cov), 0, 1)
        old = np.clip(ref_fill.extend(rgb, dep, cov, smooth=False), 0, 1)
        assert np.array_equal(got, new), name
        gt, _ = synthetic.shoot(Camera(pose, K))
        past = cov <= 0
        assert past.mean() > 0.2, name
        err_new, err_old = (((x - gt) ** 2).mean(axis=-1)[past].mean() for x in (new, old))
        assert err_new < 0.995 * err_old, (name, err_new, err_old)


def _sees_kernel():
    wp = warp()
    from lfplay.kernels.search import sees_segment

    @wp.kernel(enable_backward=False)
    def sees(o: wp.array(dtype=wp.vec3), d: wp.array(dtype=wp.vec3), t_lo: wp.array(dtype=float),
             t_hi: wp.array(dtype=float), pos: wp.array(dtype=wp.vec3), rot: wp.array(dtype=wp.mat33),
             ks: wp.array(dtype=wp.vec4), w: int, h: int, out: wp.array(dtype=float)):
        i = wp.tid()
        out[i] = sees_segment(o[i], d[i], t_lo[i], t_hi[i], 0, pos, rot, ks, w, h)

    return sees


def test_sees_segment_is_sound_and_matches_numpy():
    """The extra depth search skips a camera only where no point of the ray's bracket lies in
    front of it and inside its image (a march there can find nothing): random segments through,
    past, behind and across a turned camera (some cross its plane), against 4000 points along
    each; where it says yes, a point lies within the slack of the image, and the share it gives
    is the share of the sampled points there. Warp as its NumPy twin."""
    wp = warp()
    from lfplay.kernels.search import SEGMENT_MARGIN
    from lfplay.reference.common import in_image, project, sees_segment

    rng = np.random.default_rng(7)
    cam = Camera(Pose.look_at((0.1, -0.2, 0.3), (0.6, 0.1, -2.0)), Intrinsics.from_fov(48, 32, 50.0))
    n = 3000
    o = rng.uniform(-2.0, 2.0, (n, 3))
    d = rng.normal(size=(n, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    t_lo = rng.uniform(0.01, 1.0, n)
    t_hi = t_lo + rng.uniform(0.01, 6.0, n)
    k = cam.intrinsics
    f32 = lambda a, t: wp.array(np.asarray(a, np.float32), dtype=t)  # noqa: E731
    out = wp.zeros(n, dtype=float)
    wp.launch(_sees_kernel(), dim=n, inputs=[f32(o, wp.vec3), f32(d, wp.vec3), f32(t_lo, float), f32(t_hi, float),
                                             f32([cam.pose.position], wp.vec3), f32([cam.pose.rotation.T], wp.mat33),
                                             f32([[k.fx, k.fy, k.cx, k.cy]], wp.vec4), k.width, k.height, out])
    share = out.numpy()
    twin = sees_segment(o, d, t_lo, t_hi, np.zeros(n, int), [cam], k.width, k.height)
    got = share >= 0
    assert (got != (twin >= 0)).mean() <= 0.002
    both = got & (twin >= 0)
    assert np.abs(share[both] - twin[both]).max() < 1e-3
    s = np.linspace(0.0, 1.0, 4000)
    inside, near = np.zeros(n, bool), np.zeros(n, bool)
    frac = np.zeros(n)
    for i in range(n):
        p = o[i] + d[i] * (t_lo[i] + s[:, None] * (t_hi[i] - t_lo[i]))
        u, v, z = project(p, cam)
        inside[i] = in_image(u, v, z, k.width, k.height).any()
        m = 1.5 * SEGMENT_MARGIN
        near[i] = ((z > 0) & (u >= -m) & (v >= -m) & (u <= k.width + m) & (v <= k.height + m)).any()
    # the share, where the whole bracket lies in front of the camera (its projection a plain
    # segment): of points evenly spaced along the projected segment, those inside the slack
    ua, va, za = project(o + d * t_lo[:, None], cam)
    ub, vb, zb = project(o + d * t_hi[:, None], cam)
    front = (za > 0) & (zb > 0)
    m = SEGMENT_MARGIN
    for i in np.flatnonzero(got & front):
        u, v = ua[i] + (ub[i] - ua[i]) * s, va[i] + (vb[i] - va[i]) * s
        frac[i] = ((u >= -m) & (v >= -m) & (u <= k.width + m) & (v <= k.height + m)).mean()
    assert 0.1 < got.mean() < 0.9  # both answers occur
    assert not (inside & ~got).any()  # sound: never skips a camera that could find a crossing
    assert not (got & ~near).any()  # and says yes only where the segment comes that close
    sel = got & front
    assert sel.sum() > 100 and np.abs(share[sel] - frac[sel]).max() < 0.01


_BUFFER_SCRIPT = """
import sys, numpy as np
sys.path.insert(0, {tests!r})
from playback.test_fallback import edge_renders
np.savez({out!r}, *edge_renders())
"""


def edge_renders():
    """Depth renders of views past the edge of planar rigs (the fixture's 5x5, and a 9x9 of
    half its spacing), where the extra depth search runs: rgb, depth and coverage of each."""
    out = []
    for spacing, n in ((0.1, 5), (0.05, 9)):
        rig = load_rig(dict(RIG, nx=n, ny=n, spacing=[spacing, spacing]))
        colour, depth = synthetic.capture(rig)
        st = PlanarState(rig.surface, rig.cameras, colour, depth)
        for name in sorted(EDGE_POSES):
            out.extend(st.render(EDGE_POSES[name], K, focus="depth", alpha=0.12, s=1.0, search=SEARCH))
    return out


def test_extra_search_past_its_buffer_finds_the_same_cameras(tmp_path):
    """The extra search takes its cameras from a buffer of those near the foot, and past the
    buffer from ``nearest_after``: with a buffer of one camera (LFPLAY_EXTRA_BUFFER, in a
    process of its own: it is compiled in) every view renders exactly as with the default."""
    import os
    import subprocess
    import sys
    from pathlib import Path

    tests = str(Path(__file__).resolve().parents[1])
    out = tmp_path / "small_buffer.npz"
    env = dict(os.environ, LFPLAY_EXTRA_BUFFER="1")
    subprocess.run([sys.executable, "-c", _BUFFER_SCRIPT.format(tests=tests, out=str(out))], env=env, check=True,
                   timeout=600)
    small = np.load(out)
    mine = edge_renders()
    assert len(small.files) == len(mine) == 18
    for i, a in enumerate(mine):
        np.testing.assert_array_equal(a, small[f"arr_{i}"])
