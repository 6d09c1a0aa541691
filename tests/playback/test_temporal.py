"""The session fast path: depth search seeded by the previous frame's depth.

Stated bound: along a head path at 90 Hz (0.5 m/s, 60 deg/s) every frame is within
40 dB PSNR of the full single-frame render of its pose (the benchmark reports the figure on
the captured scenes), and it scores within 0.5 dB of the full render against ground truth;
after a jump (no useful prior) within 0.5 dB against ground truth and 35 dB of the full render.
"""

from __future__ import annotations

import numpy as np
import pytest
import synthetic

import lfplay
from lfplay.eval.metrics import psnr
from lfplay.geometry.camera import Camera, Intrinsics
from lfplay.geometry.pose import Pose
from lfplay.geometry.rig import load_rig
from lfplay.playback.planar import PlanarState
from lfplay.playback.state import search_for_iterations
from lfplay.playback.temporal import TemporalDepth

RIG = {"kind": "planar", "nx": 7, "ny": 7, "spacing": [0.05, 0.05], "resolution": [64, 64], "fov_y_deg": 40.0,
       "position": [0, 0, 2], "look_at": [0, 0, 0]}
K = Intrinsics.from_fov(64, 64, 30.0)
MIN_DB_VS_FULL = 40.0


def head_path(n, start=(0.0, 0.0, 2.3), speed=0.5, turn_deg_s=60.0, hz=90.0):
    """Poses 1/hz apart: moving along +x at ``speed`` m/s, turning about y at ``turn_deg_s``."""
    out = []
    for f in range(n):
        ang = np.radians(turn_deg_s * f / hz) - 0.1
        pos = np.asarray(start) + np.array([speed * f / hz - 0.03, 0.0, 0.0])
        out.append(Pose.look_at(pos, pos + np.array([np.sin(ang), 0.0, -np.cos(ang)]) * 2.0))
    return out


@pytest.fixture(scope="module")
def lf():
    rig = load_rig(RIG)
    colour, depth = synthetic.capture(rig)
    st = PlanarState(rig.surface, rig.cameras, colour, depth)
    return rig, st, search_for_iterations(0.9, 2.1, 16)


def test_seeded_frames_match_the_full_render_along_a_head_path(lf):
    rig, st, sp = lf
    tm = TemporalDepth()
    kw = dict(alpha=1.5 * st.spacing, s=4.0, search=sp)
    for f, pose in enumerate(head_path(8)):
        full = st.render(pose, K, focus="depth", **kw)
        fast = tm.render(st, pose, K, **kw)
        assert np.isfinite(fast[0]).all() and np.isfinite(fast[1]).all()
        assert psnr(fast[0], full[0]) >= MIN_DB_VS_FULL, f"frame {f}"
        if f == 0:  # nothing to start from: the coarse grid searches in full, the rest from it
            assert 0.25 <= tm.stats.full_fraction < 1.0
            assert tm.stats.coarse_fraction == 0.0
        else:
            assert tm.stats.full_fraction < 0.2, f"frame {f}: the prior was not used"
            assert tm.stats.coarse_fraction > 0.3, f"frame {f}: the coarse grid was not used"
        gt = synthetic.shoot(Camera(pose, K))[0]
        assert psnr(fast[0], gt) >= psnr(full[0], gt) - 0.5


def test_a_large_first_frame_starts_from_the_coarser_grid(lf):
    """A frame with no last one and a short side of COARSER_SIDE pixels or more: a sixteenth of
    its pixels search in full (every 4th row and column), the rest seeded level by level, and it
    stays within MIN_DB_VS_FULL of the full search and within 0.5 dB of it against the truth."""
    from lfplay.playback.temporal import COARSER_SIDE

    rig, st, sp = lf
    k = Intrinsics.from_fov(COARSER_SIDE, COARSER_SIDE, 30.0)
    kw = dict(alpha=1.5 * st.spacing, s=4.0, search=sp)
    pose = head_path(3)[2]
    tm = TemporalDepth()
    fast = tm.render(st, pose, k, **kw)
    full = st.render(pose, k, focus="depth", **kw)
    assert 1 / 16 <= tm.stats.full_fraction < 0.25 and tm.stats.coarse_fraction == 0.0
    assert np.isfinite(fast[0]).all() and psnr(fast[0], full[0]) >= MIN_DB_VS_FULL
    gt = synthetic.shoot(Camera(pose, k))[0]
    assert psnr(fast[0], gt) >= psnr(full[0], gt) - 0.5
    # the smaller frame starts from every 2nd row and column
    small = TemporalDepth()
    small.render(st, pose, Intrinsics.from_fov(COARSER_SIDE // 2, COARSER_SIDE // 2, 30.0), **kw)
    assert small.stats.full_fraction >= 0.25


def _bars(cam, shift=0.0):
    """(rgb, distance along the ray, bar mask) of a textured plane z=0 behind thin vertical
    bars at z=0.6, each 0.02 wide: about 1.3 pixels in the captures and 1.4 in K's view (so
    that every bar is in every row of it: no aliasing); ``shift``: the bars moved along x."""
    o, d = cam.rays()
    t = -o[..., 2] / d[..., 2]
    p = o + d * t[..., None]
    tb = (0.6 - o[..., 2]) / d[..., 2]
    pb = o + d * tb[..., None]
    xs = np.arange(-0.26, 0.27, 0.13) + shift
    bar = (np.abs(pb[..., 0:1] - xs).min(-1) < 0.01) & (np.abs(pb[..., 1]) < 0.3) & (tb > 0)
    col = np.where(bar[..., None], np.array([0.95, 0.9, 0.2], np.float32), synthetic.texture(p))
    dist = np.where(bar, tb, t)
    return col.astype(np.float32), dist, bar


def test_coarse_grid_keeps_thin_surfaces_and_the_single_pass_quality():
    """The two-pass frame (a quarter of the pixels search, the rest take their neighbours'
    depth where it is smooth and matches their own prior) keeps bars about a pixel wide in
    front of a far background, where both grid neighbours of a bar pixel see the background:
    those pixels' own prior (the last frame's bar, splatted) sends them to the search. Its
    frames stay within 40 dB of the single-pass session's and score as well against ground
    truth."""
    rig = load_rig(RIG)
    shots = [_bars(c) for c in rig.cameras]
    colour = np.stack([a for a, _, _ in shots])
    zdepth = np.stack([t * (c.rays()[1] @ c.pose.forward) for (_, t, _), c in zip(shots, rig.cameras)])
    st = PlanarState(rig.surface, rig.cameras, colour, zdepth.astype(np.float32))
    sp = search_for_iterations(0.5, 2.1, 16)
    kw = dict(alpha=1.5 * st.spacing, s=4.0, search=sp)
    two, one = TemporalDepth(), TemporalDepth(coarse=False)
    k = K
    for f, pose in enumerate(head_path(8)):
        a = two.render(st, pose, k, **kw)
        b = one.render(st, pose, k, **kw)
        gt, dist, bar = _bars(Camera(pose, k))
        assert bar.sum() > 60, "the bars are in view"
        if f == 0:
            continue
        assert two.stats.coarse_fraction > 0.2, f"frame {f}"
        on = lambda r: (np.abs(r[1] - dist) < 0.05 * dist)[bar].mean()  # bar pixels found at the bar's depth
        assert on(a) >= on(b) - 0.02 and on(a) > 0.6, (f, on(a), on(b))
        assert psnr(a[0], b[0]) >= MIN_DB_VS_FULL, f"frame {f}"
        assert psnr(a[0], gt) >= psnr(b[0], gt) - 0.1, f"frame {f}"


def test_coarse_grid_follows_thin_surfaces_moving_across_asset_frames():
    """Each pose a new asset frame in which the thin bars have moved (a little over a pixel
    a frame): the two-pass frame still runs (its grid pixels confirm their priors against the
    new frame's depth), finds the moved bars as the single pass does and scores as well
    against ground truth (not against the single pass's frame: where a moved bar lands
    between the captures' texels the searches differ, and neither is the truth)."""
    rig = load_rig(RIG)
    sp = search_for_iterations(0.5, 2.1, 16)
    two, one = TemporalDepth(), TemporalDepth(coarse=False)
    for f, pose in enumerate(head_path(6)):
        shots = [_bars(c, 0.004 * f) for c in rig.cameras]
        zdepth = np.stack([t * (c.rays()[1] @ c.pose.forward) for (_, t, _), c in zip(shots, rig.cameras)])
        st = PlanarState(rig.surface, rig.cameras, np.stack([a for a, _, _ in shots]), zdepth.astype(np.float32))
        kw = dict(alpha=1.5 * st.spacing, s=4.0, search=sp)
        a = two.render(st, pose, K, **kw)
        b = one.render(st, pose, K, **kw)
        gt, dist, bar = _bars(Camera(pose, K), 0.004 * f)
        if f == 0:
            continue
        assert two.stats.coarse_fraction > 0.2, f"frame {f}: the coarse grid was not used"
        on = lambda r: (np.abs(r[1] - dist) < 0.05 * dist)[bar].mean()  # noqa: E731
        assert on(a) >= on(b) - 0.02 and on(a) > 0.6, (f, on(a), on(b))
        assert psnr(a[0], gt) >= psnr(b[0], gt) - 0.1, f"frame {f}"


def test_from_coarse_takes_the_grid_only_where_it_is_smooth_and_matches_the_prior():
    """``from_coarse`` (the second pass's rule): a pixel takes its grid neighbours' mean depth
    (status 4) only where all were refined (status 0), their depths agree to the bracket's
    width and the mean lies inside the pixel's own prior bracket; no surface (6) only where
    all found none and the last frame found none here; else it searches (-1)."""
    import warp as wp

    from lfplay.kernels import temporal as kt

    @wp.kernel
    def probe(status: wp.array2d(dtype=wp.int8), t: wp.array2d(dtype=float), ij: wp.vec2i, t0: float, sky: int,
              out: wp.array(dtype=wp.vec2)):
        r = kt.from_coarse(status, t, ij[0], ij[1], t0, sky, 0.04, 0.5, 10.0)
        out[0] = wp.vec2(r[0], r[1])

    def run(ij, t0=2.0, sky=0, st=0, tv=2.0, edit=None, shape=(3, 3)):
        status = np.full(shape, st, np.int8)
        t = np.full(shape, tv, np.float32)
        if edit:
            edit(status, t)
        out = wp.zeros(1, dtype=wp.vec2)
        wp.launch(probe, dim=1, inputs=[wp.array(status, dtype=wp.int8), wp.array(t, dtype=float), wp.vec2i(*ij),
                                        float(t0), int(sky), out])
        return tuple(out.numpy()[0])

    def tilt(status, t):  # a smooth ramp: corners 1.98 .. 2.02
        t[:] = 1.98 + 0.01 * np.add.outer(np.arange(3), np.arange(3))

    assert run((1, 1)) == pytest.approx((2.0, 4.0))  # four corners
    assert run((1, 1), edit=tilt) == pytest.approx((2.0, 4.0))
    assert run((0, 1), t0=2.05) == pytest.approx((2.0, 4.0))  # left and right; the prior within 4 %
    assert run((1, 0)) == pytest.approx((2.0, 4.0))  # above and below
    assert run((1, 1), t0=2.2)[1] == -1  # the last frame saw another surface here (a thin one)
    assert run((1, 1), t0=1.0e30)[1] == -1  # no prior: a disocclusion
    assert run((1, 1), edit=lambda s_, t: t.__setitem__((2, 2), 2.2))[1] == -1  # an edge between
    assert run((1, 1), edit=lambda s_, t: s_.__setitem__((0, 2), 1))[1] == -1  # a neighbour searched in full
    assert run((0, 1), edit=lambda s_, t: s_.__setitem__((2, 2), 1)) == pytest.approx((2.0, 4.0))  # not its neighbour
    assert run((3, 0), shape=(4, 4))[1] == -1  # the last row of an even height: no row below
    assert run((0, 3), shape=(4, 4))[1] == -1
    assert run((1, 1), t0=1.0e30, sky=1, st=2) == pytest.approx((10.0, 6.0))  # sky all round and here
    assert run((1, 1), t0=2.0, sky=1, st=2)[1] == -1  # but a surface was splatted here
    assert run((1, 1), t0=1.0e30, sky=0, st=2)[1] == -1
    assert run((1, 1), t0=1.0e30, sky=1, st=3)[1] == -1  # the full search found nothing: not confirmed


def test_a_jump_falls_back_to_the_full_search(lf):
    rig, st, sp = lf
    tm = TemporalDepth()
    kw = dict(alpha=1.5 * st.spacing, s=4.0, search=sp)
    tm.render(st, Pose.look_at((0.1, 0.05, 2.3), (0.4, 0, 0)), K, **kw)
    pose = Pose.look_at((-0.1, -0.05, 2.6), (-0.3, 0.1, 0))  # far from the last pose: no useful prior
    fast = tm.render(st, pose, K, **kw)
    full = st.render(pose, K, focus="depth", **kw)
    assert tm.stats.full_fraction > 0.3
    # pixels whose stale prior still brackets a true surface are refined there: as good as the full search
    gt = synthetic.shoot(Camera(pose, K))[0]
    assert psnr(fast[0], gt) >= psnr(full[0], gt) - 0.5
    assert psnr(fast[0], full[0]) >= 35.0


def test_session_reuses_depth_and_stays_close(tmp_path, lf):
    from lfplay.asset.writer import AssetWriter
    from lfplay.playback.session import Session

    rig = load_rig(RIG)
    colour, depth = synthetic.capture(rig)
    with AssetWriter(tmp_path / "a.lf", rig.cameras, rig.surface, rig_spec=rig.spec, fps=24.0) as w:
        w.add_frame(colour, depth)
    player = lfplay.open(tmp_path / "a.lf")
    poses = head_path(5)
    frames = {}
    for reuse in (True, False):
        with Session(player, 48, 48, 30.0, focus="depth", reuse_depth=reuse) as s:
            frames[reuse] = [s.wait(s.submit(p)).rgb.copy() for p in poses]
            if reuse:
                assert s.temporal[0].stats.frames == len(poses) and s.temporal[0].stats.full_fraction < 0.2
            else:
                assert s.temporal is None
    for a, b in zip(frames[True], frames[False]):
        assert psnr(a, b) >= MIN_DB_VS_FULL
    player.close()


def test_no_surface_pixels_are_confirmed_cheaply_and_match(lf):
    """Rays that hit nothing (sky: infinite depth) are checked against the nearest cameras only
    when the last frame found nothing there either; frames still match the full render."""
    rig, _, sp = lf
    colour, depth = synthetic.capture(rig)
    sky = np.zeros(depth.shape, bool)
    sky[:, :20] = True  # the top rows of every camera see sky
    depth[sky] = np.inf
    colour[sky] = (0.4, 0.6, 0.9)
    st = PlanarState(rig.surface, rig.cameras, colour, depth)
    tm = TemporalDepth()
    kw = dict(alpha=1.5 * st.spacing, s=4.0, search=sp)
    for f, pose in enumerate(head_path(5)):
        full = st.render(pose, K, focus="depth", **kw)
        fast = tm.render(st, pose, K, **kw)
        assert psnr(fast[0], full[0]) >= MIN_DB_VS_FULL, f"frame {f}"
    assert np.isin(tm.status, (2, 6)).mean() > 0.05  # sky confirmed without the full search
    assert tm.stats.full_fraction < 0.2


def test_sphere_rig_seeded_frames_match_the_full_render():
    """The same fast path on an inward sphere rig (the sphere family's kernels)."""
    import lfplay.playback.sphere as S
    import lfplay.reference.sphere as R

    rig = load_rig({"kind": "sphere", "facing": "in", "count": 200, "radius": 2.0, "center": [0.0, 0.0, 0.0],
                    "resolution": [48, 48], "fov_y_deg": 50.0, "layout": "fibonacci"})
    colour, depth = R.object_scene().capture(rig.cameras)
    st = S.SphereState(rig.surface, rig.cameras, colour, depth)
    fin = depth[np.isfinite(depth)]
    sp = search_for_iterations(float(fin.min()), float(fin.max()), 16)
    tm = TemporalDepth()
    kw = dict(alpha=st.spacing, s=4.0, search=sp)
    assert TemporalDepth.supports(st, sp)
    for f, pose in enumerate(head_path(5, start=(0.3, 0.2, 2.6))):
        full = st.render(pose, K, focus="depth", **kw)
        fast = tm.render(st, pose, K, **kw)
        assert psnr(fast[0], full[0]) >= MIN_DB_VS_FULL, f"frame {f}"
    assert tm.stats.full_fraction < 0.35  # a 64x64 view of a small object: its edges are a large share


def test_views_turned_past_the_capture_are_confirmed_and_match(lf):
    """A head turned so that part of the frame lies outside every camera's view (coverage 0
    there, depth 0 in the output): those pixels reproject as directions and are confirmed as
    'no surface' without the full search, and frames still match the full render."""
    rig, st, sp = lf
    tm = TemporalDepth()
    kw = dict(alpha=1.5 * st.spacing, s=4.0, search=sp)
    turned = [Pose.look_at(p.position, p.position + np.array([np.sin(a), 0.0, -np.cos(a)]))
              for p, a in zip(head_path(6), np.radians(35.0 + np.arange(6) * 60.0 / 90.0))]
    for f, pose in enumerate(turned):
        full = st.render(pose, K, focus="depth", **kw)
        fast = tm.render(st, pose, K, **kw)
        assert psnr(fast[0], full[0]) >= MIN_DB_VS_FULL, f"frame {f}"
    assert (full[2] == 0).mean() > 0.1  # the path really leaves the capture
    assert (tm.status == 3).mean() < 0.02  # nothing there, and the last frame said so
    assert tm.stats.full_fraction < 0.2


def _rigs():
    """The module's parallel rig, a converged one (every camera looks at one point) with
    jittered centres, and a sparse wide one (its crossings' windows hold few cameras)."""
    yield "parallel", load_rig(RIG)
    conv = load_rig(dict(RIG, nx=6, ny=5))
    rng = np.random.default_rng(3)
    conv.cameras = [Camera(Pose.look_at(np.asarray(c.pose.position) + np.r_[rng.uniform(-0.3, 0.3, 2) * 0.05, 0.0],
                                        (0.04, -0.02, 0.0)), c.intrinsics) for c in conv.cameras]
    yield "converged", conv
    yield "sparse", load_rig(dict(RIG, nx=3, ny=2, spacing=[0.3, 0.2]))


@pytest.mark.parametrize("occlusion", [True, False])
def test_run_form_kernel_gives_the_per_pixel_kernels_frames(occlusion):
    """The planar session kernel's run form (a thread per run of pixels, the cameras listed
    once a run: the CPU default) finds the same depths, statuses and frames as the per-pixel
    kernel along a head path that turns past the capture, on parallel, converged and sparse
    rigs and two apertures (one with pixels that no aperture camera sees)."""
    sp = search_for_iterations(0.9, 2.1, 16, occlusion=occlusion)
    k = Intrinsics.from_fov(45, 29, 40.0)  # a width that is no multiple of the run
    for name, rig in _rigs():
        colour, depth = synthetic.capture(rig)
        st = PlanarState(rig.surface, rig.cameras, colour, depth)
        st.extend = False
        for alpha in (1.5 * st.spacing, 0.3 * st.spacing):
            runs, pixel = TemporalDepth(), TemporalDepth()
            for f, pose in enumerate(head_path(10)):
                a = runs.render(st, pose, k, alpha=alpha, s=4.0, search=sp)
                st.run_form = False
                try:
                    b = pixel.render(st, pose, k, alpha=alpha, s=4.0, search=sp)
                finally:
                    st.run_form = True
                assert np.array_equal(runs.status, pixel.status), (name, f)
                np.testing.assert_allclose(a[1], b[1], rtol=1e-6, atol=1e-6, err_msg=f"{name} frame {f}")
                assert np.array_equal(a[2], b[2]), (name, f)
                assert np.abs(a[0] - b[0]).max() < 1e-5, (name, f)
                assert (a[2] > 0).mean() > 0.3, (name, f)  # a view, not an empty frame


def test_run_lists_pick_the_cameras_k_nearest_picks():
    """``run_k_list`` / ``list_k_nearest`` (the run form's k-nearest) against ``k_nearest`` for
    points in random boxes over and past a regular and a jittered rig, kmax 1 to 4: the same
    cameras in the same order wherever a box gets a list, and many boxes get one."""
    import warp as wp

    from lfplay.kernels import planar as kp

    @wp.kernel
    def check(rig: kp.PlanarRig, dep: wp.array3d(dtype=float), boxes: wp.array(dtype=wp.vec4),
              pts: wp.array2d(dtype=wp.vec2), kmax: int, listed: wp.array(dtype=int), got: wp.array2d(dtype=wp.vec4i),
              want: wp.array2d(dtype=wp.vec4i)):
        b = wp.tid()
        bx = boxes[b]
        kl = kp.run_k_list(rig, wp.vec2(bx[0], bx[1]), wp.vec2(bx[2], bx[3]), kmax, 0.0)
        listed[b] = kl.n
        for q in range(pts.shape[1]):
            x = wp.vec3(pts[b, q][0], pts[b, q][1], 0.0)
            want[b, q] = kp._family.k_nearest(rig, x, kmax, dep)
            if kl.n >= 0:
                got[b, q] = kp.list_k_nearest(rig, kl, x, kmax)

    rng = np.random.default_rng(7)
    for jitter in (0.0, 0.35):
        rig = load_rig(RIG)
        sp_ = 0.05
        rig.cameras = [Camera(c.pose.translated(np.r_[rng.uniform(-jitter, jitter, 2) * sp_, 0.0]), c.intrinsics)
                       for c in rig.cameras]
        colour = np.zeros((len(rig.cameras), 4, 4, 3), np.float32)
        st = PlanarState(rig.surface, rig.cameras, colour, np.ones(colour.shape[:3], np.float32))
        n = 400
        lo = rng.uniform(-0.22, 0.22, (n, 2))  # the rig spans +-0.15
        size = rng.uniform(0.0, 0.5 * sp_, (n, 2)) * (rng.random((n, 1)) < 0.9)
        hi = lo + size
        pts = lo[:, None, :] + rng.random((n, 12, 2)) * size[:, None, :]
        pts[:, 0], pts[:, 1] = lo, hi  # the corners too
        for kmax in (1, 2, 3, 4):
            listed = wp.zeros(n, dtype=int)
            got = wp.full((n, 12), wp.vec4i(-7, -7, -7, -7), dtype=wp.vec4i)
            want = wp.zeros((n, 12), dtype=wp.vec4i)
            wp.launch(check, dim=n, inputs=[st.rig, st.depth, wp.array(np.c_[lo, hi].astype(np.float32), dtype=wp.vec4),
                                            wp.array(pts.astype(np.float32), dtype=wp.vec2), kmax, listed, got, want])
            ok = listed.numpy() >= 0
            assert ok.mean() > 0.3, (jitter, kmax, ok.mean())
            np.testing.assert_array_equal(got.numpy()[ok], want.numpy()[ok])


def test_render_refuses_what_it_cannot_seed(lf):
    """Depth proxies (the full render searches them, not the cameras) and an asset without
    per-camera depth get a clear error from ``TemporalDepth.render``, not a frame that differs
    from the full render."""
    rig, st, sp = lf
    colour, depth = synthetic.capture(rig)
    proxy = PlanarState(rig.surface, rig.cameras, colour, depth, proxies=[rig.cameras[0]], proxy_depth=depth[:1])
    assert not TemporalDepth.supports(proxy, sp)
    with pytest.raises(lfplay.Error, match="depth proxies"):
        TemporalDepth().render(proxy, head_path(1)[0], K, alpha=0.05, s=4.0, search=sp)
    flat = PlanarState(rig.surface, rig.cameras, colour, None)
    with pytest.raises(lfplay.Error, match="no per-camera depth"):
        TemporalDepth().render(flat, head_path(1)[0], K, alpha=0.05, s=4.0, search=sp)


def test_single_frame_coarse_to_fine_keeps_thin_bars_and_the_full_search_quality(lf):
    """``render_single`` (no last frame: a quarter of the pixels search in full, the rest refine
    their grid neighbours' depth where it agrees, after their nearest camera's march up to it):
    bars about a pixel wide in front of a far background, whose grid neighbours see the
    background, are found at the bars' depth as often as by the full search; on the bars and on
    the smooth synthetic scene its frames stay within 40 dB of the full search's and score
    within 0.1 dB of it against ground truth."""
    from lfplay.playback.temporal import render_single

    rig = load_rig(RIG)
    shots = [_bars(c) for c in rig.cameras]
    colour = np.stack([a for a, _, _ in shots])
    zdepth = np.stack([t * (c.rays()[1] @ c.pose.forward) for (_, t, _), c in zip(shots, rig.cameras)])
    bars = PlanarState(rig.surface, rig.cameras, colour, zdepth.astype(np.float32))
    cases = [(bars, search_for_iterations(0.5, 2.1, 16), _bars), (lf[1], lf[2], None)]
    for st, sp, truth in cases:
        kw = dict(alpha=1.5 * st.spacing, s=4.0, search=sp)
        for f, pose in enumerate(head_path(6)[::2]):
            a = render_single(st, pose, K, **kw)
            b = st.render(pose, K, focus="depth", **kw)
            if truth is not None:
                gt, dist, bar = truth(Camera(pose, K))
                on = lambda r: (np.abs(r[1] - dist) < 0.05 * dist)[bar].mean()  # noqa: E731
                assert on(a) >= on(b) - 0.02, (f, on(a), on(b))
            else:
                gt = synthetic.shoot(Camera(pose, K))[0]
            assert psnr(a[0], b[0]) >= MIN_DB_VS_FULL, f"frame {f}"
            assert psnr(a[0], gt) >= psnr(b[0], gt) - 0.1, f"frame {f}"

