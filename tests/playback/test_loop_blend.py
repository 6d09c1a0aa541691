"""The loop's fade at the wrap point (``Player.loop_weight``, ``Player.render``): the last
``loop_blend`` frames of a looping animated asset cross-fade into frame 0; static assets,
non-looping renders, assets whose manifest asks for no fade and ``frames.loop_blend`` 0 are
unchanged."""

from __future__ import annotations

import json

import numpy as np
import pytest

import lfplay
from lfplay import Pose
from lfplay.asset.writer import AssetWriter
from lfplay.geometry.rig import load_rig

import synthetic

RIG = {"kind": "planar", "nx": 3, "ny": 3, "spacing": [0.1, 0.1], "resolution": [32, 32], "fov_y_deg": 40.0,
       "position": [0, 0, 3], "look_at": [0, 0, 0]}
FRAMES, FPS = 8, 8.0
POSE = Pose((0.02, 0.01, 3.0))
KW = dict(width=40, height=30, fov_y_deg=40.0, focus="depth")


def _sliding(out, frames=FRAMES, loop_blend=None):
    rig = load_rig(RIG)
    with AssetWriter(out, rig.cameras, rig.surface, rig_spec=rig.spec, fps=FPS, loop_blend=loop_blend) as w:
        for f in range(frames):
            m = np.eye(4)
            m[0, 3] = 0.04 * f
            views = [synthetic.shoot(c, m) for c in rig.cameras]
            w.add_frame(np.stack([v[0] for v in views]), np.stack([v[1] for v in views]))
    return out


@pytest.fixture(scope="module")
def anim(tmp_path_factory):
    return _sliding(tmp_path_factory.mktemp("loop") / "anim.lf", loop_blend=1)


def _with_blend(src, dst, value):
    import shutil

    shutil.copytree(src, dst)
    m = json.loads((dst / "lightfield.json").read_text())
    m["frames"]["loop_blend"] = value
    (dst / "lightfield.json").write_text(json.dumps(m))
    return dst


def test_the_last_frame_fades_into_frame_0_at_the_wrap(anim):
    p = lfplay.open(anim)
    assert p.loop_blend == 1  # as the manifest asks
    plain = {i: p.render(POSE, t=(i + 0.25) / FPS, loop=False, **KW).rgb for i in range(FRAMES)}
    # before the fade, and at t = 0, frames are as captured
    for i in (0, 5, 6):
        np.testing.assert_array_equal(p.render(POSE, t=(i + 0.25) / FPS, **KW).rgb, plain[i])
    f0 = p.render(POSE, t=0.0, **KW).rgb
    # inside the last frame: the weight of frame 0 grows linearly with time to 1 at the wrap
    for x, w in ((7.0, 0.0), (7.25, 0.25), (7.5, 0.5), (7.9, 0.9)):
        assert p.loop_weight(x / FPS) == pytest.approx(w, abs=1e-9)
        got = p.render(POSE, t=x / FPS, **KW)
        np.testing.assert_allclose(got.rgb, (1 - w) * plain[7] + w * f0, atol=2e-6)
        assert got.frame == (0 if w >= 0.5 else 7)
    # the wrap itself and the next loop: frame 0, then as the first loop
    np.testing.assert_array_equal(p.render(POSE, t=FRAMES / FPS, **KW).rgb, f0)
    np.testing.assert_allclose(p.render(POSE, t=(FRAMES + 7.5) / FPS, **KW).rgb, 0.5 * plain[7] + 0.5 * f0, atol=2e-6)
    # continuity: just before the wrap the view is (almost) frame 0, much closer than the last frame is
    near = p.render(POSE, t=(FRAMES - 0.01) / FPS, **KW).rgb
    assert np.abs(near - f0).mean() < 0.05 * np.abs(plain[7] - f0).mean()


def test_no_fade_where_the_asset_does_not_loop(anim, tmp_path):
    p = lfplay.open(anim)
    last = p.render(POSE, t=7.5 / FPS, loop=False, **KW)
    assert p.loop_weight(7.5 / FPS, loop=False) == 0.0 and last.frame == 7
    off = lfplay.open(_with_blend(anim, tmp_path / "off.lf", 0))
    assert off.loop_blend == 0 and off.loop_weight(7.9 / FPS) == 0.0
    np.testing.assert_array_equal(off.render(POSE, t=7.5 / FPS, **KW).rgb, last.rgb)
    plain = lfplay.open(_sliding(tmp_path / "plain.lf"))  # a manifest that asks for no fade
    assert plain.loop_blend == 0 and plain.loop_weight(7.9 / FPS) == 0.0
    np.testing.assert_array_equal(plain.render(POSE, t=7.5 / FPS, **KW).rgb, last.rgb)
    still = lfplay.open(_sliding(tmp_path / "still.lf", frames=1))
    assert still.loop_blend == 0 and still.loop_weight(0.99) == 0.0


@pytest.mark.parametrize("value", [-1, 8, 1.5, True, "2"])
def test_a_bad_loop_blend_names_the_field(anim, tmp_path, value):
    bad = _with_blend(anim, tmp_path / "bad.lf", value)
    with pytest.raises(lfplay.Error, match="frames.loop_blend"):
        lfplay.open(bad)
