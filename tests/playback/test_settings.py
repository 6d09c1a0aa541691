"""RenderSettings: one checked value for focus, aperture, search and resampling, taken by
Player.render and Session in place of (or beside) the single keywords."""

from __future__ import annotations

import math

import numpy as np
import pytest

import lfplay
from lfplay.errors import Error
from lfplay.playback.settings import DEFAULT, FIELDS, RenderSettings


@pytest.mark.parametrize("field,value,words", [
    ("focus", "sharp", "focus"), ("focus", -1.0, "focus"), ("focus", math.nan, "focus"),
    ("aperture_radius", 0.0, "aperture_radius"), ("aperture_exponent", -2.0, "aperture_exponent"),
    ("iterations", 0, "iterations"), ("iterations", 2.5, "iterations"), ("iterations", True, "iterations"),
    ("search", "grid", "search"), ("resample", "lanczos", "resample"), ("occlusion", "yes", "occlusion"),
])
def test_bad_settings_name_their_field(field, value, words):
    with pytest.raises(Error, match=words):
        RenderSettings(**{field: value})


def test_defaults_and_replace():
    s = RenderSettings()
    assert s.focus == "depth" and s.depth and s.aperture_radius is None and s.iterations == 32
    t = s.replace(focus=2.0, aperture_radius=0.3)
    assert t.focus == 2.0 and not t.depth and t.aperture_radius == 0.3 and s.focus == "depth"
    with pytest.raises(Error, match="unknown setting 'focal'"):
        s.replace(focal=2.0)
    assert RenderSettings.of(t, focus=DEFAULT, iterations=16) == t.replace(iterations=16)
    assert RenderSettings.of(t, aperture_radius=None).aperture_radius is None
    with pytest.raises(Error, match="resample"):
        RenderSettings.of(t, resample=None)
    assert set(FIELDS) == {"focus", "aperture_radius", "aperture_exponent", "iterations", "search", "occlusion", "resample",
                           "coarse"}
    assert s.coarse and not s.replace(coarse=False).coarse
    with pytest.raises(Error, match="coarse"):
        s.replace(coarse="yes")


@pytest.fixture(scope="module")
def player(tmp_path_factory):
    import synthetic

    from lfplay.asset.writer import AssetWriter
    from lfplay.geometry.rig import load_rig

    rig = load_rig({"kind": "planar", "nx": 3, "ny": 3, "spacing": [0.1, 0.1], "resolution": [32, 32],
                    "fov_y_deg": 40.0, "position": [0.0, 0.0, 2.5], "look_at": [0.0, 0.0, 0.0]})
    colour, depth = synthetic.capture(rig)
    out = tmp_path_factory.mktemp("settings") / "a.lf"
    with AssetWriter(out, rig.cameras, rig.surface, rig_spec=rig.spec) as w:
        w.add_frame(colour, depth)
    return lfplay.open(out)


def test_render_with_settings_equals_render_with_keywords(player):
    pose = player.default_pose
    s = lfplay.RenderSettings(focus="depth", aperture_radius=0.2, aperture_exponent=2.0, iterations=16,
                              resample="bilinear")
    a = player.render(pose, 24, 24, settings=s)
    b = player.render(pose, 24, 24, focus="depth", aperture_radius=0.2, aperture_exponent=2.0, iterations=16,
                      resample="bilinear")
    assert np.array_equal(a.rgb, b.rgb) and np.array_equal(a.depth, b.depth)
    # a keyword replaces its field of the settings: focus plane, not depth
    c = player.render(pose, 24, 24, settings=s, focus="plane")
    d = player.render(pose, 24, 24, focus="plane", aperture_radius=0.2, aperture_exponent=2.0)
    assert np.array_equal(c.rgb, d.rgb) and not np.array_equal(c.rgb, a.rgb)
    with pytest.raises(Error, match="settings: expected lfplay.RenderSettings"):
        player.render(pose, 24, 24, settings={"focus": "plane"})


def test_session_takes_settings_and_refuses_unknown_keywords(player):
    s = lfplay.RenderSettings(focus="plane", aperture_radius=0.25)
    with lfplay.Session(player, 24, 24, 40.0, settings=s, reuse_depth=False) as sess:
        f = sess.wait(sess.submit(player.default_pose))
        req = sess.latest_request
        assert req["settings"] == s and req["focus"] == "plane" and req["aperture_radius"] == 0.25
        g = player.render(player.default_pose, 24, 24, 40.0, settings=s)
        assert np.array_equal(f.rgb, g.rgb)
        sess.wait(sess.submit(player.default_pose, aperture_radius=0.15))
        assert sess.latest_request["aperture_radius"] == 0.15 and sess.latest_request["focus"] == "plane"
    with pytest.raises(Error, match="unknown setting 'aperture'"):
        lfplay.Session(player, 24, 24, aperture=0.2)
