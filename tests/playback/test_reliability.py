"""The focus-plane blend's reliability rule (``kernels/reliability.py``, twin
``lfplay.reference.reliability``): the Warp rule against its twin, the three plane-mode blends
(refocus fast path, run form, general kernel) and the sphere's against the NumPy reference on a
light field whose cameras disagree, the default render at least as good as the nearest camera
reprojected where the blend ghosts, and frames of a consistent light field unchanged."""

from __future__ import annotations

import math

import numpy as np
import pytest

import lfplay.reference.planar as RP
import lfplay.reference.sphere as RS
from lfplay.geometry.camera import Camera, Intrinsics
from lfplay.geometry.pose import Pose
from lfplay.geometry.rig import load_rig
from lfplay.geometry.surfaces import PlaneSurface
from lfplay.kernels.reliability import NEAR_POWER, SPREAD_HI, SPREAD_LO
from lfplay.playback.planar import PlanarState
from lfplay.playback.sphere import SphereState
from lfplay.playback.state import warp
from lfplay.reference import common as RC
from lfplay.reference.common import bilinear
from lfplay.reference.reliability import near_weight, ramp, reliable

CAPTURE_K = Intrinsics.from_fov(40, 40, 70.0)  # wide capture cameras: every focus point of the view is seen
VIEW_K = CAPTURE_K
RIG_Z = 3.0  # the rig plane z = 3 looks down at the textured plane z = 0


def _psnr(a, b):
    return 10 * math.log10(1.0 / max(float(np.mean((np.asarray(a, np.float64) - b) ** 2)), 1e-20))


def _stripes(p):
    """Fine colour texture on the plane z = 0 (periods of 7 to 10 pixels in the views)."""
    return np.stack([0.5 + 0.45 * np.sin(9 * p[..., 0]), 0.5 + 0.45 * np.sin(8 * p[..., 1] + 1.0),
                     0.5 + 0.4 * np.sin(6 * (p[..., 0] + p[..., 1]))], -1)


def _shoot(cam: Camera, texture=_stripes):
    o, d = cam.rays()
    t = -o[..., 2] / d[..., 2]
    return texture(o + d * t[..., None]).astype(np.float32)


def _scattered(seed=0, n=12, half=0.45):
    """Parallel cameras at scattered points of the rig plane (no grid), and a view beside the first."""
    rng = np.random.default_rng(seed)
    xy = rng.uniform(-half, half, (n, 2))
    cams = [Camera(Pose.look_at((x, y, RIG_Z), (x, y, 0.0), (0, 1, 0)), CAPTURE_K, f"c{i}") for i, (x, y) in enumerate(xy)]
    v = xy[0] + (0.02, -0.015)
    view = Pose.look_at((v[0], v[1], RIG_Z), (v[0], v[1], 0.0), (0, 1, 0))
    surface = PlaneSurface(np.array([0.0, 0.0, RIG_Z]), np.array([0.0, 0.0, 1.0]), np.array([1.0, 0.0, 0.0]),
                           np.array([0.0, 1.0, 0.0]))
    return surface, cams, view


def _paths(st: PlanarState, pose, focus, alpha, s):
    """{path: rgb} of the refocus fast path, the run form and the general kernel."""
    out = {"refocus": st.render(pose, VIEW_K, focus=focus, alpha=alpha, s=s)[0]}
    assert st._refocus_shifts(pose, VIEW_K, focus, alpha, s) is not None
    st.allow_refocus = False
    try:
        out["run form"] = st.render(pose, VIEW_K, focus=focus, alpha=alpha, s=s)[0]
        st.run_form = False
        out["general"] = st.render(pose, VIEW_K, focus=focus, alpha=alpha, s=s)[0]
    finally:
        st.run_form = True
        st.allow_refocus = True
    return out


def _plain_reference(*args, **kw):
    """The planar reference without the rule (the aperture blend's weighted mean alone)."""
    blend = RC.blend
    RP.blend = lambda *a, **k: blend(*a, **{**k, "reliability": False})
    try:
        return RP.render(*args, **kw)
    finally:
        RP.blend = blend


def test_rule_matches_its_numpy_twin():
    """The Warp rule (``spread_add`` per camera, then ``spread_out``) gives the twin's output on
    random samples whose spreads cover the ramp, with and without a camera at the view."""
    wp = warp()
    from lfplay.kernels import reliability as K

    @wp.kernel
    def run(smp: wp.array2d(dtype=wp.vec3), wgt: wp.array2d(dtype=float), ratio: wp.array2d(dtype=float),
            dist: wp.array2d(dtype=float), out: wp.array(dtype=wp.vec3)):
        i = wp.tid()
        sp = K.Spread()
        acc = wp.vec3(0.0)
        wsum = float(0.0)
        for c in range(smp.shape[1]):
            wt = wgt[i, c]
            if wt > 0.0:
                acc += smp[i, c] * wt
                wsum += wt
                sp = K.spread_add(sp, smp[i, c], wt, ratio[i, c], dist[i, c])
        out[i] = K.spread_out(acc / wsum, wsum, sp)

    rng = np.random.default_rng(4)
    n, c = 4000, 5
    base = rng.uniform(0.2, 0.8, (n, 1, 3))
    amp = rng.uniform(0.0, 2.5 * SPREAD_HI, (n, 1, 1))
    smp = np.clip(base + amp * rng.standard_normal((n, c, 3)), 0, 1)
    dist = rng.uniform(0.0, 1.0, (n, c))
    dist[: n // 2, 0] = 0.0  # a camera at the view: the whole gain
    alpha = 1.05
    dmin = dist.min(axis=1, keepdims=True)
    ratio = (alpha - dist) / (alpha - dmin)
    wgt = ratio ** 4
    wgt[wgt < 0.05] = 0.0
    out = wp.empty(n, dtype=wp.vec3)
    run_args = [wp.array(smp.astype(np.float32), dtype=wp.vec3), wp.array(wgt.astype(np.float32)),
                wp.array(ratio.astype(np.float32)), wp.array(dist.astype(np.float32)), out]
    wp.launch(run, dim=n, inputs=run_args[:4], outputs=[out])
    want, t = reliable(smp, wgt, near_weight(ratio), dist)
    assert np.abs(out.numpy() - want).max() < 2e-5
    # the ramp's ends and the spread the rule starts at
    assert ramp(SPREAD_LO) == 0.0 and ramp(SPREAD_HI) == 1.0 and 0 < ramp(0.5 * (SPREAD_LO + SPREAD_HI)) < 1
    assert (t == 0).any() and (t > 0.99).any() and ((t > 0.05) & (t < 0.95)).any()
    assert near_weight(0.5) == 0.5 ** NEAR_POWER


def test_rule_keeps_the_mean_where_cameras_agree_or_are_equally_near():
    """No change (the very same colour) below SPREAD_LO, and none where every camera is as near
    as the nearest (their mean is then the near sample itself)."""
    rng = np.random.default_rng(1)
    smp = 0.5 + 0.5 * SPREAD_LO * rng.uniform(-1, 1, (200, 4, 3))
    w = np.ones((200, 4))
    out, t = reliable(smp, w, w, np.full((200, 4), 0.3))
    assert (t == 0).all() and np.allclose(out, smp.mean(axis=1))
    wild = rng.uniform(0, 1, (200, 4, 3))
    out, t = reliable(wild, w, w, np.full((200, 4), 0.3))
    assert (t == 0).all()


@pytest.fixture(scope="module")
def scattered():
    surface, cams, view = _scattered()
    colour = np.stack([_shoot(c) for c in cams])
    st = PlanarState(surface, cams, colour, None)
    return surface, cams, view, colour, st


def test_where_the_blend_ghosts_the_render_is_at_least_the_nearest_camera_reprojected(scattered):
    """Scattered cameras, a wide uniform aperture, texture and the focus plane far from the
    surface (the aperture blend ghosts): every plane-mode path gives the reference's frame, and
    that frame is at least as close to the truth as the nearest camera's image reprojected
    through the plane, and closer than the blend's weighted mean alone."""
    surface, cams, view, colour, st = scattered
    gt = _shoot(Camera(view, VIEW_K))
    focus = 1.6  # the textured plane lies RIG_Z from the rig
    alpha, s = 2.5 * st.spacing, 0.0  # a wide, uniform aperture: far cameras weigh as much as the nearest
    ref = RP.render(surface, cams, colour, None, view, VIEW_K, focus=focus, alpha=alpha, s=s)
    plain = _plain_reference(surface, cams, colour, None, view, VIEW_K, focus=focus, alpha=alpha, s=s)[0]
    for name, rgb in _paths(st, view, focus, alpha, s).items():
        assert np.abs(rgb - ref[0]).max() < 1e-4, name
    assert (ref[2] == 1).all()  # every pixel from the aperture's blend
    o, d = Camera(view, VIEW_K).rays()
    t = (RIG_Z - focus - o[..., 2]) / d[..., 2]
    uv, _ = cams[0].project(o + d * t[..., None])
    rep = bilinear(colour[0], uv[..., 0].ravel(), uv[..., 1].ravel()).reshape(gt.shape)
    p_render, p_rep, p_plain = _psnr(ref[0], gt), _psnr(rep, gt), _psnr(plain, gt)
    assert p_render >= p_rep - 0.05 and p_render > p_plain + 1.0, (p_render, p_rep, p_plain)


def test_a_consistent_light_field_plays_as_before(scattered):
    """The focus plane on the surface: the cameras agree, and every path's frame is the aperture
    blend's weighted mean (the reference without the rule) within 1e-4."""
    surface, cams, view, colour, st = scattered
    alpha, s = 1.5 * st.spacing, 4.0
    for pose in (view, cams[3].pose.translated((0.011, 0.017, 0.0))):
        plain = _plain_reference(surface, cams, colour, None, pose, VIEW_K, focus=RIG_Z, alpha=alpha, s=s)[0]
        for name, rgb in _paths(st, pose, RIG_Z, alpha, s).items():
            assert np.abs(rgb - plain).max() < 1e-4, name


def test_the_rule_on_grid_and_sphere_rigs_matches_the_reference():
    """Cameras that disagree everywhere (each camera's own noise image): the planar kernels
    (off the plane: the run form and the general kernel) and the sphere's focus-sphere kernel
    give the reference's frames, the rule at work on most pixels."""
    rng = np.random.default_rng(2)
    rig = load_rig({"kind": "planar", "nx": 4, "ny": 4, "spacing": [0.1, 0.1], "resolution": [24, 24],
                    "fov_y_deg": 40.0, "position": [0, 0, 2], "look_at": [0, 0, 0]})
    colour = rng.uniform(0, 1, (16, 24, 24, 3)).astype(np.float32)
    st = PlanarState(rig.surface, rig.cameras, colour, None)
    k = Intrinsics.from_fov(20, 20, 30.0)
    pose = Pose.look_at((0.03, -0.02, 2.4), (0, 0, 0))
    ref = RP.render(rig.surface, rig.cameras, colour, None, pose, k, focus=1.5, alpha=0.15, s=2.0)
    plain = _plain_reference(rig.surface, rig.cameras, colour, None, pose, k, focus=1.5, alpha=0.15, s=2.0)[0]
    assert (np.abs(ref[0] - plain).max(axis=-1) > 1e-3).mean() > 0.5
    for run_form in (True, False):
        st.run_form = run_form
        a = st.render(pose, k, focus=1.5, alpha=0.15, s=2.0)
        assert np.abs(a[0] - ref[0]).max() < 1e-4, run_form
    srig = load_rig({"kind": "sphere", "facing": "in", "count": 60, "radius": 2.0, "center": [0.0, 0.0, 0.0],
                     "resolution": [24, 24], "fov_y_deg": 50.0, "layout": "fibonacci"})
    colour = rng.uniform(0, 1, (60, 24, 24, 3)).astype(np.float32)
    ss = SphereState(srig.surface, srig.cameras, colour, None)
    pose = Pose.look_at((1.2, 0.9, 1.2), (0.0, 0.1, 0.0))
    a = ss.render(pose, k, focus=1.2, alpha=ss.spacing, s=4.0)
    b = RS.render(srig.surface, srig.cameras, colour, None, pose, k, focus=1.2, alpha=ss.spacing, s=4.0)
    drgb = np.abs(a[0] - b[0]).max(axis=-1)
    assert (drgb > 1e-4).mean() <= 0.005 and np.array_equal(a[2], b[2])
