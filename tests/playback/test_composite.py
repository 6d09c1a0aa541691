"""Depth compositing: lfplay.composite and the demo's thrown ball."""

from __future__ import annotations

import numpy as np
import pytest

import lfplay
import objects_assets
from lfplay.capture import scenes
from lfplay.demo_objects import Throw, mesh_penetration, run, simulate
from lfplay.errors import Error


def _frame(h=4, w=5):
    rgb = np.full((h, w, 3), 0.5, np.float32)
    depth = np.full((h, w), 2.0, np.float32)
    cov = np.ones((h, w), np.float32)
    cov[0, 0] = 0.0  # the light field does not cover this pixel
    depth[0, 0] = 0.0
    return lfplay.Frame(rgb, depth, cov)


def test_composite_depth_test_and_premultiplied_blend():
    fr = _frame()
    rgba = np.zeros((4, 5, 4), np.float32)
    dep = np.full((4, 5), np.inf)
    rgba[1, 1] = [0.2, 0.1, 0.0, 0.5]  # half-covered, in front
    dep[1, 1] = 1.0
    rgba[2, 2] = [1.0, 0.0, 0.0, 1.0]  # behind the light field's surface
    dep[2, 2] = 3.0
    rgba[0, 0] = [0.0, 1.0, 0.0, 1.0]  # far away, but the light field has nothing there
    dep[0, 0] = 1e6
    out = lfplay.composite(fr, rgba, dep)
    assert np.allclose(out.rgb[1, 1], [0.2 + 0.25, 0.1 + 0.25, 0.25])
    assert out.depth[1, 1] == 1.0 and out.coverage[1, 1] == 1.0
    assert np.allclose(out.rgb[2, 2], 0.5) and out.depth[2, 2] == 2.0
    assert np.allclose(out.rgb[0, 0], [0, 1, 0]) and out.coverage[0, 0] == 1.0
    assert np.allclose(out.rgb[3], 0.5)  # no object: unchanged
    assert np.allclose(fr.rgb, 0.5)  # the input frame is left alone


def test_composite_bad_input():
    fr = _frame()
    with pytest.raises(Error, match="rgba"):
        lfplay.composite(fr, np.zeros((4, 5, 3)), np.zeros((4, 5)))
    with pytest.raises(Error, match="depth"):
        lfplay.composite(fr, np.zeros((4, 5, 4)), np.zeros((5, 4)))
    with pytest.raises(Error, match="frame"):
        lfplay.composite(np.zeros((4, 5, 3)), np.zeros((4, 5, 4)), np.zeros((4, 5)))
    out = lfplay.composite(fr, np.full((4, 5, 4), np.nan), np.full((4, 5), np.nan))
    assert np.all(np.isfinite(out.rgb))


@pytest.mark.slow  # the shared occlusion capture
def test_demo_ball_never_sinks_into_the_mesh(tmp_path_factory):
    pl = lfplay.open(objects_assets.occlusion_probes(tmp_path_factory))
    th = Throw()
    frames = 72
    _, sub, bounces = simulate(pl, th, frames, 24.0)
    sink = mesh_penetration(scenes.get("occlusion"), sub, th.radius)
    print(f"demo ball: {bounces} bounces, deepest into the true mesh {sink.max() / th.radius:.4f} of its radius "
          f"over {len(sub)} substeps")
    assert bounces >= 2
    assert sink.max() <= 0.05 * th.radius
    assert sub[:, 1].min() > -0.5  # it stays above the ground the whole way
    pl.close()


@pytest.mark.slow
def test_demo_composite_video(tmp_path_factory, tmp_path):
    from lfplay.demo import demo_path

    asset = objects_assets.occlusion_probes(tmp_path_factory)
    r = run(tmp_path, asset, frames=72, size=64, poses=demo_path(lfplay.open(asset), 72), echo=lambda s: None)
    hidden = np.array([np.nan if h is None else h for h in r["hidden"]])
    assert (tmp_path / "composite.mp4").stat().st_size > 1000
    assert np.isfinite(hidden).all()  # in view all the way
    assert (hidden > 0.5).sum() >= 10  # the scene's objects hide the ball for a while
    assert (hidden[:10] == 0).all() and (hidden[-10:] < 0.5).all()  # in plain view before and after
