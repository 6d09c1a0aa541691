"""Every frame holds rgb in [0, 1] and no NaN: the kernels clamp what they write (HDR tiles from
EXR assets, Catmull-Rom overshoot at edges), the extension only mixes such values."""

from __future__ import annotations

import numpy as np
import pytest
import synthetic

import lfplay.reference.sphere as R
from lfplay.geometry.camera import Intrinsics
from lfplay.geometry.pose import Pose
from lfplay.geometry.rig import load_rig
from lfplay.playback.planar import PlanarState
from lfplay.playback.sphere import SphereState
from lfplay.playback.state import search_for_iterations
from lfplay.playback.temporal import TemporalDepth

K = Intrinsics.from_fov(40, 32, 36.0)


def hdr(colour, rng):
    """Linear HDR tiles: up to 4, with hard edges (Catmull-Rom overshoots both ways there)."""
    c = np.asarray(colour, np.float32) * 4.0
    c[rng.random(c.shape[:3]) < 0.05] = 0.0
    return c


def check(frame, name):
    rgb, depth, cov = frame
    assert np.isfinite(rgb).all() and np.isfinite(depth).all(), name
    assert rgb.min() >= 0.0 and rgb.max() <= 1.0, (name, rgb.min(), rgb.max())
    assert rgb.max() == 1.0, name  # the HDR tiles reach past 1: clamped, not rescaled


@pytest.mark.parametrize("run_form", [True, False], ids=["run-form", "per-pixel"])
def test_planar_frames_are_in_unit_range(rng, run_form):
    rig = load_rig({"kind": "planar", "nx": 4, "ny": 4, "spacing": [0.1, 0.1], "resolution": [32, 32], "fov_y_deg": 40.0,
                    "position": [0, 0, 2], "look_at": [0, 0, 0]})
    colour, depth = synthetic.capture(rig)
    st = PlanarState(rig.surface, rig.cameras, hdr(colour, rng), depth)
    st.run_form = run_form
    sp = search_for_iterations(0.9, 2.1, 16)
    kw = dict(alpha=1.5 * st.spacing, s=4.0)
    # past the rig's edge (the extension fills what no camera saw), and inside it
    for pose in (Pose.look_at((0.6, 0.1, 2.6), (1.2, 0.0, 0.0)), Pose.look_at((0.1, 0.05, 2.4), (0, 0, 0))):
        check(st.render(pose, K, focus=2.0, **kw), "plane")
        check(st.render(pose, K, focus="depth", search=sp, **kw), "depth")
        check(TemporalDepth().render(st, pose, K, search=sp, **kw), "session")
    cam = rig.cameras[5]
    pose = Pose(cam.pose.position + 0.02 * rig.surface.u_axis, cam.pose.orientation)
    assert st._refocus_shifts(pose, cam.intrinsics, 2.0, kw["alpha"], 4.0) is not None
    check(st.render(pose, cam.intrinsics, focus=2.0, **kw), "refocus")


def test_sphere_frames_are_in_unit_range(rng):
    rig = load_rig({"kind": "sphere", "facing": "in", "count": 80, "radius": 2.0, "center": [0.0, 0.0, 0.0],
                    "resolution": [32, 32], "fov_y_deg": 50.0, "layout": "fibonacci"})
    colour, depth = R.object_scene().capture(rig.cameras)
    st = SphereState(rig.surface, rig.cameras, hdr(colour, rng), depth)
    fin = depth[np.isfinite(depth)]
    sp = search_for_iterations(float(fin.min()), float(fin.max()), 16)
    pose = Pose.look_at((0.3, 0.4, 2.6), (0, 0, 0))
    check(st.render(pose, K, focus=0.5, alpha=1.5 * st.spacing, s=4.0), "sphere plane")
    check(st.render(pose, K, focus="depth", alpha=1.5 * st.spacing, s=4.0, search=sp), "sphere depth")
