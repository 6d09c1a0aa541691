"""The path tracer against its golden images (see golden.py: stored mean and per-pixel variance)."""

from __future__ import annotations

import numpy as np
import pytest

import golden as G


@pytest.mark.parametrize("name,frame", G.cases())
def test_tracer_stays_in_the_golden_band(name, frame, tmp_path):
    mean, var = G.load(name)
    assert mean.shape == (G.SIZE, G.SIZE, 3) and var.shape == mean.shape and np.all(var >= 0)
    img = G.render(name, frame, G.TEST_SEED)
    st = G.check(img, mean, var)
    if not st["ok"]:  # leave the evidence where a person can look at it
        from lfplay.asset.images import write_png

        write_png(tmp_path / f"{name}_render.png", img.astype(np.float32))
        write_png(tmp_path / f"{name}_z.png", np.clip(np.abs(st["z"]) / 8.0, 0, 1).astype(np.float32))
    assert st["ok"], (f"{name}: {st['large_fraction']:.2%} of pixels beyond {G.Z_LARGE} sigma, mean z {st['mean_z']:+.3f}, "
                      f"images in {tmp_path}; regenerate with 'python tests/capture/golden.py --generate' if the change is meant")


@pytest.mark.parametrize("gain", [0.99, 1.01])
def test_band_catches_a_one_percent_shading_change(gain):
    """A render scaled by 1 % (what a small albedo or light change does) leaves the band."""
    name, frame = "occlusion", 0
    mean, var = G.load(name)
    assert not G.check(G.render(name, frame, G.TEST_SEED) * gain, mean, var)["ok"]


def test_band_admits_another_seed():
    """The band is statistical, not a bit-for-bit copy: another seed than the test's passes too."""
    mean, var = G.load("plane")
    assert G.check(G.render("plane", 0, G.TEST_SEED + 1), mean, var)["ok"]
