"""Warp planar kernels against the NumPy reference, on an analytic light field."""

from __future__ import annotations

import numpy as np
import pytest
import synthetic

import lfplay.reference.planar as reference
from lfplay.geometry.camera import Camera, Intrinsics
from lfplay.geometry.pose import Pose
from lfplay.geometry.rig import load_rig
from lfplay.kernels.common import FALLBACK_COVERAGE
from lfplay.playback.planar import PlanarState
from lfplay.playback.state import search_for_iterations

RIG = {"kind": "planar", "nx": 5, "ny": 5, "spacing": [0.1, 0.1], "resolution": [48, 48], "fov_y_deg": 40.0,
       "position": [0, 0, 2], "look_at": [0, 0, 0]}
K = Intrinsics.from_fov(40, 40, 30.0)
POSES = [
    Pose.look_at((0.13, 0.07, 2.6), (0, 0, 0)),  # behind the rig
    Pose.look_at((-0.05, 0.05, 2.0), (0, 0.1, 0)),  # on the rig plane, between cameras
    Pose.look_at((0.02, -0.11, 1.7), (0, 0, 0)),  # in front of the rig
]
# Stated tolerances: float32 Warp against float64 NumPy. Colour differs by rounding only,
# except where a near-tie flips a search decision (a few pixels at edges).
ATOL = 2e-4
MAX_FLIPPED = 0.005


@pytest.fixture(scope="module")
def lf():
    rig = load_rig(RIG)
    colour, depth = synthetic.capture(rig)
    return rig, colour, depth, PlanarState(rig.surface, rig.cameras, colour, depth)


def _compare(a, b):
    for x, y, name in zip(a, b, ("rgb", "depth", "coverage")):
        diff = np.abs(np.asarray(x, np.float64) - y)
        if diff.ndim == 3:
            diff = diff.max(axis=-1)
        assert np.isfinite(x).all(), name
        assert (diff > ATOL * max(1.0, float(np.abs(y).max()))).mean() <= MAX_FLIPPED, (name, diff.max())


@pytest.mark.parametrize("pose", POSES, ids=["behind", "between", "front"])
@pytest.mark.parametrize("alpha,s", [(0.1, 1.0), (0.25, 4.0), (0.05, 0.0)])
def test_focus_plane_matches_reference(lf, pose, alpha, s):
    rig, colour, depth, st = lf
    a = st.render(pose, K, focus=2.0, alpha=alpha, s=s)
    b = reference.render(rig.surface, rig.cameras, colour, depth, pose, K, focus=2.0, alpha=alpha, s=s)
    _compare(a, b)


@pytest.mark.parametrize("pose", POSES, ids=["behind", "between", "front"])
@pytest.mark.parametrize("method,occlusion", [("march", True), ("bisect", False), ("march", False)])
def test_depth_matches_reference(lf, pose, method, occlusion):
    rig, colour, depth, st = lf
    sp = search_for_iterations(0.9, 2.1, 12, method, occlusion=occlusion)
    a = st.render(pose, K, focus="depth", alpha=0.12, s=1.0, search=sp)
    b = reference.render(rig.surface, rig.cameras, colour, depth, pose, K, focus="depth", alpha=0.12, s=1.0, search=sp)
    _compare(a, b)


def test_depth_mode_recovers_true_depth(lf):
    rig, colour, depth, st = lf
    pose = POSES[0]
    sp = search_for_iterations(0.9, 2.1, 24)
    rgb, dep, cov = st.render(pose, K, focus="depth", alpha=0.12, s=1.0, search=sp)
    gt_rgb, gt_z = synthetic.shoot(Camera(pose, K))
    _, d = Camera(pose, K).rays()
    gt_range = gt_z / (d @ pose.forward)
    inner = (cov > 0.99)
    rel = np.abs(dep - gt_range)[inner] / gt_range[inner]
    assert np.median(rel) < 1e-3
    assert (rel < 0.02).mean() > 0.97  # the rest are pixels on the card's silhouette


def test_camera_pose_reproduces_its_image(lf):
    rig, colour, depth, st = lf
    c = 12
    cam = rig.cameras[c]
    for focus in (2.0, "depth"):
        sp = search_for_iterations(0.9, 2.1, 16) if focus == "depth" else None
        rgb, _, cov = st.render(cam.pose, cam.intrinsics, focus=focus, alpha=rig.spacing, s=1.0, search=sp)
        assert np.abs(rgb - colour[c]).max() < 1e-5
        assert cov.min() == 1.0


def test_no_camera_in_aperture_falls_back_to_nearest(lf):
    rig, colour, depth, st = lf
    pose = POSES[0]
    rgb, _, cov = st.render(pose, K, focus=2.0, alpha=1e-6, s=1.0)
    assert np.isfinite(rgb).all()
    # the nearest camera that sees the point covers the view, never black; coverage says so
    assert (cov == FALLBACK_COVERAGE).mean() > 0.9 and set(np.unique(cov)) <= {0.0, FALLBACK_COVERAGE}


def test_tilted_rig_equals_untilted_with_viewer_moved():
    """The rig plane tilted by 30 degrees in world space (and the scene with it) gives the same
    image as the untilted rig seen by the viewer moved to match: the general ray-plane test."""
    ang = np.radians(30.0)
    rot = np.array([[1, 0, 0], [0, np.cos(ang), -np.sin(ang)], [0, np.sin(ang), np.cos(ang)]])
    world_from_scene = np.eye(4)
    world_from_scene[:3, :3] = rot
    world_from_scene[:3, 3] = (0.3, -0.2, 0.5)
    m = Pose.from_matrix(world_from_scene)
    flat = load_rig(RIG)
    spec = dict(RIG)
    spec.pop("look_at")
    spec["position"] = m.transform_point(RIG["position"]).tolist()
    spec["orientation"] = (m @ Pose.look_at(RIG["position"], RIG["look_at"])).orientation.tolist()
    tilted = load_rig(spec)
    assert abs(np.dot(tilted.surface.normal, [0, 0, 1]) - np.cos(ang)) < 1e-9
    colour, depth = synthetic.capture(flat)
    colour_t, depth_t = synthetic.capture(tilted, world_from_scene)
    assert np.abs(colour - colour_t).max() < 1e-4  # the tilted rig saw the same images
    a = PlanarState(flat.surface, flat.cameras, colour, depth)
    b = PlanarState(tilted.surface, tilted.cameras, colour_t, depth_t)
    for pose in POSES:
        moved = m @ pose
        for focus in (2.0, "depth"):
            sp = search_for_iterations(0.9, 2.1, 12) if focus == "depth" else None
            ra = a.render(pose, K, focus=focus, alpha=0.12, s=1.0, search=sp)
            rb = b.render(moved, K, focus=focus, alpha=0.12, s=1.0, search=sp)
            assert (np.abs(ra[0] - rb[0]).max(axis=-1) > 1e-3).mean() < 0.003
            assert np.abs(ra[2] - rb[2]).mean() < 1e-3


def test_threads_do_not_change_the_image(lf):
    rig, colour, depth, st = lf
    sp = search_for_iterations(0.9, 2.1, 12)
    a = st.render(POSES[0], K, focus="depth", alpha=0.12, s=1.0, search=sp, threads=1)
    b = st.render(POSES[0], K, focus="depth", alpha=0.12, s=1.0, search=sp, threads=2)
    c = st.render(POSES[0], K, focus="depth", alpha=0.12, s=1.0, search=sp, threads=3)
    for x, y, z in zip(a, b, c):
        assert np.array_equal(x, y) and np.array_equal(x, z)
    # a frame tall enough that each thread's bands hold blocks of rows from all down the frame
    tall = Intrinsics.from_fov(24, 150, 60.0)
    for focus in ("depth", 2.0):
        one = st.render(POSES[0], tall, focus=focus, alpha=0.12, s=1.0, search=sp, threads=1)
        for threads in (2, 3):
            for x, y in zip(one, st.render(POSES[0], tall, focus=focus, alpha=0.12, s=1.0, search=sp, threads=threads)):
                assert np.array_equal(x, y)


@pytest.mark.parametrize("alpha,s", [(0.15, 4.0), (0.5, 0.0), (1e-6, 1.0), (0.12, 64.0)])
@pytest.mark.parametrize("focus", [1.0, 2.0, 3.0])
def test_refocus_fast_path_matches_the_general_kernel(lf, alpha, s, focus):
    """A viewer on the rig plane with the cameras' orientation and intrinsics takes the
    refocus fast path (constant per-camera shifts); it must give the general kernel's image."""
    rig, colour, depth, st = lf
    assert st.parallel is not None
    for c in (12, 0):
        cam = rig.cameras[c]
        for pose in (cam.pose, cam.pose.translated((0.03, -0.05, 0.0))):
            assert st._refocus_shifts(pose, cam.intrinsics, focus, alpha, s) is not None
            fast = st.render(pose, cam.intrinsics, focus=focus, alpha=alpha, s=s)
            st.allow_refocus = False
            try:
                general = st.render(pose, cam.intrinsics, focus=focus, alpha=alpha, s=s)
            finally:
                st.allow_refocus = True
            for x, y in zip(fast, general):
                assert np.abs(x - y).max() < 1e-4


def test_refocus_fast_path_only_where_it_applies(lf):
    rig, colour, depth, st = lf
    cam = rig.cameras[12]
    assert st._refocus_shifts(cam.pose.translated((0, 0, 0.01)), cam.intrinsics, 2.0, 0.15, 4.0) is None  # off the plane
    assert st._refocus_shifts(POSES[1], cam.intrinsics, 2.0, 0.15, 4.0) is None  # turned
    assert st._refocus_shifts(cam.pose, K, 2.0, 0.15, 4.0) is None  # other intrinsics


def test_a_tilted_rig_stored_in_single_precision_counts_as_parallel():
    """A parallel rig looking down at a slant, its poses rounded to float32 as a stored capture's
    are (a Blender capture's camera axis and plane normal differ by 1.4e-7), still gets the
    joint field of view (``PARALLEL_TOL``), and with it the same frames as without (focus plane
    and depth, a view turned 40 degrees, partly past the capture); a camera toed in by 1e-4 rad
    does not."""
    rig = load_rig({"kind": "planar", "nx": 5, "ny": 4, "spacing": [0.05, 0.05], "resolution": [48, 48],
                    "fov_y_deg": 40.0, "position": [0, 1.5, 2], "look_at": [0, 1.2, -8]})
    from lfplay.geometry.pose import matrix_to_quat

    def turned_x(rot, a):
        return rot @ np.array([[1.0, 0.0, 0.0], [0.0, np.cos(a), -np.sin(a)], [0.0, np.sin(a), np.cos(a)]])

    # the capture's rounding: float32 centres, every camera's axis 1.4e-7 rad off the plane's normal
    cams = [Camera(Pose(np.float32(c.pose.position), matrix_to_quat(turned_x(c.pose.rotation, 1.4e-7))), c.intrinsics)
            for c in rig.cameras]
    assert np.abs(cams[0].pose.rotation[:, 2] - rig.surface.normal).max() > 1e-8  # what a 1e-9 test refused
    colour, depth = synthetic.capture(rig)
    st = PlanarState(rig.surface, cams, colour, depth)
    st.extend = False
    assert st.rig.view_ok == 1
    a = np.radians(40.0)
    pose = Pose.look_at((0.02, 1.51, 2.3), (0.02 + np.sin(a), 1.4, 2.3 - np.cos(a)))
    _same_with_and_without_joint_view(st, pose, 3.0, search_for_iterations(0.9, 12.0, 12), covered=0.05)
    toed = [cams[0], Camera(Pose(cams[1].pose.position, matrix_to_quat(turned_x(cams[1].pose.rotation, 1e-4))),
                            cams[1].intrinsics)] + cams[2:]
    assert PlanarState(rig.surface, toed, colour, depth).rig.view_ok == 0


def test_joint_field_of_view_test_changes_no_pixel():
    """The planar blend's joint field of view (``in_view``: coverage 0 at once where no camera of
    a parallel rig can have the point in its image) gives the same frames as looking at every
    camera, on a view turned partly past the capture, in focus-plane and depth mode."""

    rig = load_rig({"kind": "planar", "nx": 5, "ny": 4, "spacing": [0.05, 0.05], "resolution": [48, 48],
                    "fov_y_deg": 40.0, "position": [0, 0, 2], "look_at": [0, 0, 0]})
    colour, depth = synthetic.capture(rig)
    st = PlanarState(rig.surface, rig.cameras, colour, depth)
    st.extend = False  # compare the kernels' own coverage
    assert st.rig.view_ok == 1
    pose = Pose.look_at((0.02, 0.01, 2.3), (0.9, 0.2, 0.0))
    _same_with_and_without_joint_view(st, pose, 2.0, search_for_iterations(0.9, 2.1, 12), covered=0.2)


def _same_with_and_without_joint_view(st, pose, focus, sp, covered):
    """Focus-plane and depth frames of ``pose`` (40x32, 50 degrees) with the state's joint field
    of view and without it (view_ok = 0): the same to the bit, each frame with more than 5 %
    of its pixels uncovered and more than ``covered`` covered (both kinds of pixel)."""
    k = Intrinsics.from_fov(40, 32, 50.0)
    kw = dict(alpha=1.5 * st.spacing, s=4.0)
    with_test = [st.render(pose, k, focus=focus, **kw), st.render(pose, k, focus="depth", search=sp, **kw)]
    st.rig.view_ok = 0
    without = [st.render(pose, k, focus=focus, **kw), st.render(pose, k, focus="depth", search=sp, **kw)]
    for a, b in zip(with_test, without):
        assert (a[2] == 0).mean() > 0.05 and (a[2] > 0).mean() > covered, (a[2] > 0).mean()
        for x, y in zip(a, b):
            np.testing.assert_array_equal(x, y)


def test_negligible_cameras_are_left_out_of_the_weights():
    """Host twin of the kernels' weights: the nearest aperture camera weighs 1, a camera under
    MIN_WEIGHT_FRACTION of it 0, one just above it keeps its weight."""
    from lfplay.kernels.blend import MIN_WEIGHT_FRACTION
    from lfplay.playback.aperture import aperture_weights

    alpha, s = 1.0, 4.0
    r_cut = MIN_WEIGHT_FRACTION ** (1 / s)  # (alpha - d) / (alpha - dmin) at the cut
    dmin = 0.2
    d_below = alpha - 0.9 * r_cut * (alpha - dmin)
    d_above = alpha - 1.1 * r_cut * (alpha - dmin)
    inside, w = aperture_weights(np.array([dmin, d_above, d_below, 1.2]), alpha, s)
    assert inside.tolist() == [True, True, True, False]
    assert w[0] == 1.0 and w[1] > MIN_WEIGHT_FRACTION and w[2] == 0.0 and w[3] == 0.0


def _converged_rig(n=7, spacing=0.08, jitter=0.0, seed=0):
    """A planar rig of n x n cameras that all look at one point (no two parallel), the
    centres jittered in the plane by ``jitter`` spacings, with their captures."""
    rng = np.random.default_rng(seed)
    rig = load_rig({"kind": "planar", "nx": n, "ny": n, "spacing": [spacing, spacing], "resolution": [40, 36],
                    "fov_y_deg": 45.0, "position": [0, 0, 2], "look_at": [0, 0, 0]})
    cams = []
    for cam in rig.cameras:
        p = np.asarray(cam.pose.position, float) + np.r_[rng.uniform(-jitter, jitter, 2) * spacing, 0.0]
        cams.append(Camera(Pose.look_at(p, (0.05, -0.03, 0.0)), cam.intrinsics))
    rig.cameras = cams
    colour, depth = synthetic.capture(rig)
    return rig, colour, depth


FAST_POSES = {
    "behind": Pose.look_at((0.13, 0.07, 2.6), (0, 0, 0)),
    "between": Pose.look_at((-0.05, 0.05, 2.0), (0, 0.1, 0)),
    "front": Pose.look_at((0.02, -0.11, 1.7), (0, 0, 0)),
    "grazing": Pose.look_at((0.0, 0.0, 2.05), (1.0, 0.2, 2.05)),
    "far": Pose.look_at((30.0, -20.0, 120.0), (0, 0, 0)),
    "turned": Pose.look_at((0.02, 0.01, 2.3), (0.9, 0.2, 0.0)),
}


@pytest.mark.parametrize("layout", ["parallel", "converged", "jittered"])
@pytest.mark.parametrize("alpha,s", [(0.15, 4.0), (0.05, 0.0), (0.12, 7.3), (0.3, 300.0), (0.9, 1.0)])
def test_focus_plane_fast_kernel_matches_the_general_one(lf, layout, alpha, s):
    """The focus-plane kernel's run-of-pixels form (``render_focus_fast``: the default on planar
    rigs) gives the general kernel's frames: parallel and converged rigs, jittered centres,
    viewers behind, on and in front of the plane, along it and far away; apertures from one
    with fallback pixels to one that reaches more cameras than a run lists; exponents 0 to
    300; a width that is no multiple of the run."""
    from lfplay.playback.planar import FOCUS_SPAN

    if layout == "parallel":
        rig, colour, depth, st = lf
    else:
        rig, colour, depth = _converged_rig(jitter=0.3 if layout == "jittered" else 0.0)
        st = PlanarState(rig.surface, rig.cameras, colour, depth)
    st.extend = False  # the kernels' own coverage
    k = Intrinsics.from_fov(FOCUS_SPAN + 13, 37, 50.0)
    try:
        for name, pose in FAST_POSES.items():
            for focus in (0.7, 2.0):
                fast = st.render(pose, k, focus=focus, alpha=alpha, s=s)
                st.run_form = False
                try:
                    general = st.render(pose, k, focus=focus, alpha=alpha, s=s)
                finally:
                    st.run_form = True
                assert np.isfinite(fast[0]).all() and np.isfinite(fast[1]).all()
                off = np.abs(fast[0] - general[0]).max(axis=-1) > 1e-4
                assert off.mean() <= 0.005, (name, focus, off.mean())
                assert (fast[2] != general[2]).mean() <= 0.005, name
                close = np.isclose(fast[1], general[1], rtol=1e-4, atol=1e-6)
                assert close.mean() >= 0.995, name
    finally:
        st.extend = True


@pytest.mark.parametrize("nx,jitter", [(9, 0.0), (9, 0.3), (17, 0.0), (23, 0.0)])
def test_focus_plane_fast_kernel_past_the_capture_takes_the_general_fallback_camera(nx, jitter):
    """Views turned past the capture, where pixels fall back to the nearest camera that has the
    focus point in view, far across the rig: the run form looks for it among the cameras
    that can see any focus point of the run (``run_mask``; 81 and 289 cameras: three and ten
    words of the mask) and gives the general kernel's frames; a rig of more than MASK_CAMS
    cameras (529) keeps the window walk and gives them too."""
    from lfplay.kernels.lookup import MASK_CAMS

    spec = dict(RIG, nx=nx, ny=nx, spacing=[0.4 / nx, 0.4 / nx], resolution=[16, 16], fov_y_deg=100.0)
    rig = load_rig(spec)
    if jitter:
        rng = np.random.default_rng(5)
        rig.cameras = [Camera(c.pose.translated(np.r_[rng.uniform(-jitter, jitter, 2) * 0.4 / nx, 0.0]), c.intrinsics)
                       for c in rig.cameras]
    assert (len(rig.cameras) > MASK_CAMS) == (nx == 23)
    colour, depth = synthetic.capture(rig)
    st = PlanarState(rig.surface, rig.cameras, colour, depth)
    st.extend = False
    k = Intrinsics.from_fov(70, 31, 50.0)
    for yaw in (20.0, 40.0):
        a = np.radians(yaw)
        pose = Pose.look_at((0.03, -0.02, 2.6), (0.03 + np.sin(a), -0.02 + 0.1, 2.6 - np.cos(a)))
        for alpha in (0.6 * 0.4 / nx, 1.5 * 0.4 / nx):
            fast = st.render(pose, k, focus=1.0, alpha=alpha, s=4.0)
            st.run_form = False
            try:
                general = st.render(pose, k, focus=1.0, alpha=alpha, s=4.0)
            finally:
                st.run_form = True
            fb = (general[2] > 0) & (general[2] < 1)
            assert fb.mean() > 0.15, (yaw, fb.mean())  # most far across the rig from their camera
            off = np.abs(fast[0] - general[0]).max(axis=-1) > 1e-4
            assert off.mean() <= 0.005, (nx, yaw, alpha, off.mean())
            assert (fast[2] != general[2]).mean() <= 0.005, (nx, yaw, alpha)


def test_run_mask_holds_every_camera_that_sees_a_focus_point_of_the_run():
    """``run_mask`` (the focus-plane run form's fallback candidates) against brute force: for
    every run of views turned past the capture of a jittered converged 9x9 rig, every camera
    that has one of the run's focus points in its image (``look``, as the general kernel's
    fallback) is in the mask, and it holds few others."""
    import warp as wp

    from lfplay.kernels import focus_fast as kf
    from lfplay.kernels import lookup as kl
    from lfplay.kernels import rays as kr
    from lfplay.kernels import planar as kp

    @wp.kernel
    def check(view: kr.View, rig: kp.PlanarRig, dep: wp.array3d(dtype=float), focus: float, span: int, width: int,
              w: int, h: int, counts: wp.array(dtype=int)):
        i, jb = wp.tid()
        j0 = jb * span
        j1 = wp.min(j0 + span, width)
        o = view.origin
        n = rig.n
        da = kr.pixel_dir(i, float(j0), view.rot, view.k)
        db = view.rot * wp.vec3(1.0 / view.k[0], 0.0, 0.0)
        nda = wp.dot(da, n)
        ndb = wp.dot(db, n)
        dn1 = nda + float(j1 - 1 - j0) * ndb
        if nda * dn1 <= 0.0:
            return
        m = kf.run_mask(rig.cams, o, da, db, nda, ndb, -focus - wp.dot(o, n), wp.where(nda > 0.0, 1.0, -1.0),
                        float(j1 - 1 - j0), w, h)
        for c in range(rig.cams.pos.shape[0]):
            inm = (m[c / 32] >> (c % 32)) & 1
            vis = int(0)
            for j in range(j0, j1):
                du = kr.pixel_ray(i, j, view.rot, view.k)
                t = kp.focus_t(rig, o, du, focus)
                if t > 0.0 and t < 1.0e29:
                    if kl.look(rig.cams, c, o + du * t, w, h, dep, 0.0, 1)[2] > 0.0:
                        vis = 1
            if vis == 1 and inm == 0:
                wp.atomic_add(counts, 0, 1)
            wp.atomic_add(counts, 1, vis)
            wp.atomic_add(counts, 2, inm)
            wp.atomic_add(counts, 3, 1)

    rig = load_rig(dict(RIG, nx=9, ny=9, spacing=[0.045, 0.045], resolution=[16, 16], fov_y_deg=100.0))
    rng = np.random.default_rng(11)
    rig.cameras = [Camera(Pose.look_at(np.asarray(c.pose.position) + np.r_[rng.uniform(-0.3, 0.3, 2) * 0.045, 0.0],
                                       (0.05, -0.03, 0.0)), c.intrinsics) for c in rig.cameras]
    colour, depth = synthetic.capture(rig)
    st = PlanarState(rig.surface, rig.cameras, colour, depth)
    k = Intrinsics.from_fov(70, 31, 50.0)
    span = 16
    for yaw in (10.0, 30.0, 50.0):
        a = np.radians(yaw)
        for back in (0.2, 0.6):
            pose = Pose.look_at((0.03, -0.02, 2 + back), (0.03 + np.sin(a), 0.08, 2 + back - np.cos(a)))
            for focus in (0.5, 1.0, 3.0):
                counts = wp.zeros(4, dtype=int)
                wp.launch(check, dim=(k.height, -(-k.width // span)), inputs=[st._view(pose, k, 0), st.rig, st.depth,
                                                                           focus, span, k.width, 16, 16, counts])
                missed, seen, kept, total = counts.numpy()
                assert missed == 0, (yaw, back, focus, missed)
                # and little more: the cameras it holds that see none of the run's points are few
                assert seen > 0 and kept <= 1.25 * seen + 0.02 * total, (yaw, back, focus, seen, kept, total)


@pytest.mark.parametrize("shifted", [False, True])
def test_segment_view_never_turns_away_a_ray_a_camera_sees(shifted):
    """``segment_in_view`` (a parallel rig's joint field of view for a ray's search bracket: where
    False the depth search ends at once) against brute force on a 5x4 rig, its sensors centred or
    shifted: no bracket it turns away has a point (of 400 along it, uniform in 1/t) in any
    camera's image (views turned away, sideways, in front of the rig, from behind it). With
    centred sensors the joint view is exact, and it turns away nearly all of those that have
    none; shifted ones widen its bounds (the extreme shifts of any two cameras)."""
    import warp as wp

    from lfplay.kernels import rays as kr
    from lfplay.kernels import search as ks
    from lfplay.kernels import planar as kp

    @wp.kernel
    def check(view: kr.View, rig: kp.PlanarRig, sp: ks.Search, w: int, h: int, counts: wp.array(dtype=int)):
        i, j = wp.tid()
        o = view.origin
        d = kr.pixel_ray(i, j, view.rot, view.k)
        x = kp.surface(rig, o, d)
        br = kp.bracket(rig, o, d, x[3], sp)
        if not (br[0] > 0.0 and br[1] > br[0]):
            return
        ok = kp.segment_in_view(rig, o, d, br[0], br[1])
        vis = int(0)
        for m in range(401):
            t = ks.march_t(br[0], br[1], m, 400)
            for c in range(rig.cams.pos.shape[0]):
                if kr.in_image(kr.project(o + d * t, rig.cams.pos[c], rig.cams.rot[c], rig.cams.k[c]), w, h):
                    vis = 1
        if vis == 1 and not ok:
            wp.atomic_add(counts, 0, 1)
        if vis == 0:
            wp.atomic_add(counts, 1, 1)
            if not ok:
                wp.atomic_add(counts, 2, 1)
        wp.atomic_add(counts, 3, 1)

    base = load_rig(dict(RIG, nx=5, ny=4, resolution=[24, 20], fov_y_deg=50.0))
    rng = np.random.default_rng(3)
    cams = []
    for c in base.cameras:
        k0 = c.intrinsics
        shift = rng.uniform(-6, 6, 2) if shifted else np.zeros(2)
        cams.append(Camera(c.pose, Intrinsics(k0.width, k0.height, k0.fx, k0.fy, k0.cx + shift[0], k0.cy + shift[1])))
    colour, depth = synthetic.capture(base)
    st = PlanarState(base.surface, cams, colour, depth)
    assert st.rig.view_ok == 1
    sp = st._search(search_for_iterations(0.5, 6.0, 16, "march"))
    k = Intrinsics.from_fov(48, 36, 60.0)
    turned = 0
    for pos in ((0.05, -0.02, 2.3), (0.4, 0.1, 2.0), (-0.1, 0.0, 1.5)):
        for yaw in (0.0, 35.0, 60.0, 90.0, 150.0):
            a = np.radians(yaw)
            pose = Pose.look_at(pos, (pos[0] + np.sin(a), pos[1] + 0.1, pos[2] - np.cos(a)))
            counts = wp.zeros(4, dtype=int)
            wp.launch(check, dim=(k.height, k.width), inputs=[st._view(pose, k, 0), st.rig, sp, 24, 20, counts])
            wrong, unseen, away, total = counts.numpy()
            assert wrong == 0, (pos, yaw, wrong)
            if not shifted:
                assert away >= 0.9 * unseen, (pos, yaw, away, unseen, total)
            turned += away
    assert turned > (0.15 if shifted else 0.2) * 15 * k.width * k.height, turned


@pytest.mark.parametrize("layout", ["parallel", "converged", "jittered"])
@pytest.mark.parametrize("method,occlusion", [("march", True), ("bisect", False), ("march", False)])
def test_depth_kernel_run_form_matches_the_per_pixel_one(lf, layout, method, occlusion):
    """The depth kernel's run form (``render_depth_runs``: the CPU default on planar rigs, the
    nearest cameras and the blend's listed once per run of pixels) finds the per-pixel kernel's
    depths and coverage and its colour within rounding, for every pose of the focus-plane test
    and two apertures (one with pixels that no aperture camera sees)."""
    from lfplay.playback.planar import DEPTH_SPAN

    if layout == "parallel":
        rig, colour, depth, st = lf
    else:
        rig, colour, depth = _converged_rig(jitter=0.3 if layout == "jittered" else 0.0)
        st = PlanarState(rig.surface, rig.cameras, colour, depth)
    st.extend = False
    sp = search_for_iterations(0.9, 2.1, 12, method, occlusion=occlusion)
    k = Intrinsics.from_fov(DEPTH_SPAN + 9, 31, 50.0)
    try:
        for name, pose in FAST_POSES.items():
            for alpha in (1.5 * st.spacing, 0.3 * st.spacing):
                runs = st.render(pose, k, focus="depth", alpha=alpha, s=4.0, search=sp)
                st.run_form = False
                try:
                    pixel = st.render(pose, k, focus="depth", alpha=alpha, s=4.0, search=sp)
                finally:
                    st.run_form = True
                np.testing.assert_array_equal(runs[1], pixel[1], err_msg=name)
                np.testing.assert_array_equal(runs[2], pixel[2], err_msg=name)
                assert np.abs(runs[0] - pixel[0]).max() < 1e-5, name
    finally:
        st.extend = True
