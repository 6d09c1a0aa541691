"""``lfplay play``'s default (depth seeded by the last frame, decode ahead, a writer thread)
against ``--full-search``: within 0.5 dB of it against the true views, every frame written."""

from __future__ import annotations

import json
import math

import imageio.v3 as iio
import numpy as np
import pytest

from lfplay import Camera, Intrinsics
from lfplay.asset.writer import AssetWriter
from lfplay.cli import main
from lfplay.geometry.paths import load_path
from lfplay.geometry.rig import load_rig
from lfplay.playback.output import read_video

import synthetic

RIG = {"kind": "planar", "nx": 5, "ny": 5, "spacing": [0.08, 0.08], "resolution": [48, 48], "fov_y_deg": 40.0,
       "position": [0, 0, 3], "look_at": [0, 0, 0]}
W, H, FOV, FPS = 64, 48, 36.0, 8.0


@pytest.fixture(scope="module")
def scene(tmp_path_factory):
    root = tmp_path_factory.mktemp("play")
    rig = load_rig(RIG)
    out = root / "card.lf"
    with AssetWriter(out, rig.cameras, rig.surface, rig_spec=rig.spec, fps=FPS) as w:
        views = [synthetic.shoot(c) for c in rig.cameras]
        w.add_frame(np.stack([v[0] for v in views]), np.stack([v[1] for v in views]))
    path = root / "path.json"
    path.write_text(json.dumps({"keyframes": [{"t": 0.0, "position": [-0.06, -0.02, 2.95], "look_at": [0, 0, 0]},
                                              {"t": 1.0, "position": [0.06, 0.03, 2.9], "look_at": [0.02, 0, 0]}]}))
    return out, path


def _psnr(a, b):
    mse = np.mean((a.astype(np.float64) - b.astype(np.float64)) ** 2)
    return 99.0 if mse == 0 else 10 * math.log10(255.0 ** 2 / mse)


def test_default_is_within_half_a_db_of_the_full_search(scene, tmp_path):
    asset, path = scene
    common = ["play", str(asset), "--path", str(path), "--size", f"{W}x{H}", "--fov", str(FOV), "--fps", str(FPS)]
    assert main(common + ["--out", str(tmp_path / "fast")]) == 0
    assert main(common + ["--out", str(tmp_path / "full"), "--full-search"]) == 0
    assert main(common + ["--out", str(tmp_path / "old"), "--temporal"]) == 0  # the old flag: the default now
    cam_path = load_path(path)
    times = cam_path.sample_times(FPS)
    fast = sorted((tmp_path / "fast").glob("frame_*.png"))
    assert len(fast) == len(times) == len(list((tmp_path / "full").glob("frame_*.png")))
    gaps = []
    for f, t in zip(fast, times):
        truth = synthetic.shoot(Camera(cam_path.pose_at(t), Intrinsics.from_fov(W, H, FOV)))[0]
        truth = (np.clip(truth, 0, 1) * 255 + 0.5).astype(np.uint8)
        a, b = iio.imread(f), iio.imread(tmp_path / "full" / f.name)
        np.testing.assert_array_equal(a, iio.imread(tmp_path / "old" / f.name))
        gaps.append(_psnr(b, truth) - _psnr(a, truth))
    print("dB below the full search per frame:", np.round(gaps, 3))
    assert max(gaps) <= 0.5


def test_every_frame_reaches_the_mp4(scene, tmp_path):
    asset, path = scene
    out = tmp_path / "play.mp4"
    assert main(["play", str(asset), "--path", str(path), "--size", f"{W}x{H}", "--fps", "12", "--out", str(out)]) == 0
    assert len(read_video(out)) == len(load_path(path).sample_times(12))


def test_the_viewer_export_renders_the_path_as_play_does(scene, tmp_path):
    """The WebGL page's Export MP4 (``lfplay.viewer.webgl.render_path``) in depth focus: the
    frames of ``lfplay play``'s default (each depth search seeded by the last frame)."""
    import lfplay
    from lfplay.viewer.webgl import render_path

    asset, path = scene
    assert main(["play", str(asset), "--path", str(path), "--size", f"{W}x{H}", "--fov", str(FOV), "--fps", str(FPS),
                 "--focus", "depth", "--out", str(tmp_path / "play.mp4")]) == 0
    player = lfplay.open(asset)
    render_path(player, load_path(path), tmp_path / "export.mp4", width=W, height=H, fov_y_deg=FOV, focus="depth",
                fps=FPS)
    mine, theirs = read_video(tmp_path / "export.mp4"), read_video(tmp_path / "play.mp4")
    assert len(mine) == len(theirs) == len(load_path(path).sample_times(FPS))
    assert all(np.array_equal(a, b) for a, b in zip(mine, theirs))
