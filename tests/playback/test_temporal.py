"""The session fast path (issue 14): depth search seeded by the previous frame's depth.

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
from lfplay.playback.planar import PlanarGPUState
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
    st = PlanarGPUState(rig.surface, rig.cameras, colour, depth)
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
        if f == 0:
            assert tm.stats.full_fraction == 1.0  # nothing to start from
        else:
            assert tm.stats.full_fraction < 0.2, f"frame {f}: the prior was not used"
        gt = synthetic.shoot(Camera(pose, K))[0]
        assert psnr(fast[0], gt) >= psnr(full[0], gt) - 0.5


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
    st = PlanarGPUState(rig.surface, rig.cameras, colour, depth)
    tm = TemporalDepth()
    kw = dict(alpha=1.5 * st.spacing, s=4.0, search=sp)
    for f, pose in enumerate(head_path(5)):
        full = st.render(pose, K, focus="depth", **kw)
        fast = tm.render(st, pose, K, **kw)
        assert psnr(fast[0], full[0]) >= MIN_DB_VS_FULL, f"frame {f}"
    assert (tm.status == 2).mean() > 0.05  # sky confirmed without the full search
    assert tm.stats.full_fraction < 0.2


def test_sphere_rig_seeded_frames_match_the_full_render():
    """The same fast path on an inward sphere rig (the sphere family's kernels)."""
    import lfplay.playback.sphere as S
    import lfplay.reference.sphere as R

    rig = load_rig({"kind": "sphere", "facing": "in", "count": 200, "radius": 2.0, "center": [0.0, 0.0, 0.0],
                    "resolution": [48, 48], "fov_y_deg": 50.0, "layout": "fibonacci"})
    colour, depth = R.object_scene().capture(rig.cameras)
    st = S.SphereGPUState(rig.surface, rig.cameras, colour, depth)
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
