"""Per-photo exposure gains (lfplay.depth.exposure) and their use at import: recovered from
co-visible pixels, left alone on a consistent capture, applied before the depth estimate."""

from __future__ import annotations

import json

import numpy as np

from lfplay.asset.reader import read_asset
from lfplay.depth.exposure import APPLY_RMS, apply_gains, exposure_gains
from lfplay.geometry.rig import load_rig

from tests import synthetic
from tests.transforms_scene import grid, two_planes, write_transforms

GAINS = np.array([1.0, 0.86, 1.12, 0.93, 1.05, 0.9, 1.15, 0.97, 1.02])


def _rig():
    return load_rig({"kind": "planar", "nx": 3, "ny": 3, "spacing": 0.06, "resolution": [64, 48], "fov_y_deg": 40,
                     "position": [0, 0, 3], "look_at": [0, 0, 0], "up": [0, 1, 0]})


def test_gains_of_a_consistent_capture_are_one_and_not_applied():
    r = _rig()
    c, d = synthetic.capture(r)
    g, info = exposure_gains(r.cameras, list(c), list(d))
    assert info["pairs"] >= len(r.cameras) and not info["apply"]
    assert np.abs(np.log(g)).max() < 0.01 and info["rms"] < APPLY_RMS


def test_gains_are_recovered_and_correct_the_photos():
    r = _rig()
    c, d = synthetic.capture(r)
    varied = [np.clip(im * k, 0, 1).astype(np.float32) for im, k in zip(c, GAINS)]
    g, info = exposure_gains(r.cameras, varied, list(d))
    assert info["apply"] and info["residual"] < 0.01
    truth = GAINS / np.exp(np.log(GAINS).mean())  # against the neighbourhood's: here all nine photos
    assert np.abs(np.log(g.mean(axis=1) / truth)).max() < 0.02  # clipped texels bias the brightest a little
    fixed = [apply_gains(im, q) for im, q in zip(varied, g)]
    mean = np.exp(np.log(GAINS).mean())
    before = np.mean([np.abs(v - x * mean).mean() for v, x in zip(varied, c)])
    after = np.mean([np.abs(f - x * mean).mean() for f, x in zip(fixed, c)])
    assert after < 0.2 * before
    # a photo without depth is compared only as a neighbour; the others still fit
    g2, info2 = exposure_gains(r.cameras, varied, [None] + list(d[1:]))
    assert info2["apply"] and np.abs(np.log(g2.mean(axis=1)[1:] / g.mean(axis=1)[1:])).max() < 0.01


def test_import_corrects_varied_exposure_and_keeps_a_consistent_set(tmp_path):
    from lfplay.importers.transforms import import_transforms

    cams = grid(3, spacing=0.1, res=48, f=48.0)
    imgs = [two_planes(c) for c in cams]
    import_transforms(write_transforms(tmp_path / "a", cams, imgs), tmp_path / "A", holdout=["f04"], depth="estimate")
    varied = [np.clip(im * k, 0, 1).astype(np.float32) for im, k in zip(imgs, GAINS)]
    import_transforms(write_transforms(tmp_path / "b", cams, varied), tmp_path / "B", holdout=["f04"], depth="estimate")
    mb = json.loads((tmp_path / "B" / "lightfield.json").read_text())["import"]["exposure"]
    ma = json.loads((tmp_path / "A" / "lightfield.json").read_text())["import"]["exposure"]
    assert not ma["corrected"] and mb["corrected"] and mb["gain_max"] / mb["gain_min"] > 1.2
    ca, cb = read_asset(tmp_path / "A").load_color(0), read_asset(tmp_path / "B").load_color(0)
    kept = [i for i in range(9) if i != 4]  # the asset's cameras, in order
    # the corrected photos agree with the consistent ones (up to their neighbourhood's exposure,
    # here the eight kept photos', and 8 bits)
    scale = np.exp(np.log(GAINS[kept]).mean())
    err = np.abs(cb.astype(np.float64) - np.clip(ca * scale, 0, 1)).mean()
    raw = np.mean([np.abs(np.asarray(varied[i], np.float64) - np.clip(imgs[i] * scale, 0, 1)).mean() for i in kept])
    assert cb.shape[0] == len(kept)
    assert err < 0.25 * raw


def test_a_smooth_drift_of_exposure_is_left_as_it_is():
    """Exposure that drifts across the rig (what a photo taken there would show as well) is not
    a departure from the neighbourhood: nothing is corrected; a jitter on top of it is."""
    r = load_rig({"kind": "planar", "nx": 6, "ny": 6, "spacing": 0.06, "resolution": [64, 48], "fov_y_deg": 40,
                  "position": [0, 0, 3], "look_at": [0, 0, 0], "up": [0, 1, 0]})
    c, d = synthetic.capture(r)
    x = np.array([cam.pose.position[0] for cam in r.cameras])
    drift = np.exp(0.5 * (x - x.mean()))  # about 1.5 % a camera spacing, 8 % across the rig
    g, info = exposure_gains(r.cameras, [np.clip(im * k, 0, 1) for im, k in zip(c, drift)], list(d))
    assert info["drift_rms"] > 0.04 and not info["apply"]
    jitter = drift * np.where(np.arange(len(x)) % 2, 1.12, 0.9)
    g, info = exposure_gains(r.cameras, [np.clip(im * k, 0, 1) for im, k in zip(c, jitter)], list(d))
    assert info["apply"]
