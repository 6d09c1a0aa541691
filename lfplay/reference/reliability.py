"""NumPy twin of ``lfplay.kernels.reliability``: the focus-plane blend's reliability rule.

Where the aperture's cameras disagree at a pixel (the weighted per-channel RMS spread of their
samples above ``SPREAD_LO``), the output moves from their weighted mean towards the nearest
cameras' sample (weights r^NEAR_POWER of the aperture ratio r), by a smoothstep of the spread
(1 from ``SPREAD_HI``) times the geometric gain 1 - (D_near / D)^2 (the weighted mean aperture
distances of the near cameras and of the blend's: a camera's error grows with its distance).
The reasons for each choice are in the kernel module's text.
"""

from __future__ import annotations

import numpy as np

from lfplay.kernels.reliability import NEAR_POWER, SPREAD_HI, SPREAD_LO


def near_weight(r):
    """r^NEAR_POWER for aperture ratios r in [0, 1]."""
    return np.asarray(r, np.float64) ** NEAR_POWER


def ramp(spread):
    """0 up to SPREAD_LO, 1 from SPREAD_HI, a smoothstep between, for per-channel RMS spreads."""
    x = np.clip((np.asarray(spread, np.float64) - SPREAD_LO) / (SPREAD_HI - SPREAD_LO), 0.0, 1.0)
    return x * x * (3.0 - 2.0 * x)


def reliable(samples, weights, near, dist):
    """The rule for N pixels from their cameras' samples, in two passes (the kernels' sums in one
    pass give the same values).

    ``samples`` (N, C, 3) the colours of C cameras, ``weights`` (N, C) their aperture weights
    (0: not in the blend), ``near`` (N, C) their near weights (0 where the weight is 0),
    ``dist`` (N, C) their aperture distances. Returns (rgb (N, 3), t (N,)): the output and how
    far it moved towards the near sample; pixels without weight get 0."""
    s = np.asarray(samples, np.float64)
    w = np.asarray(weights, np.float64)
    v = np.where(w > 0, np.asarray(near, np.float64), 0.0)
    d = np.asarray(dist, np.float64)
    wsum = w.sum(axis=1)
    vsum = v.sum(axis=1)
    ok = (wsum > 0) & (vsum > 0)
    mean = np.zeros((len(s), 3))
    m = wsum > 0
    mean[m] = (s[m] * w[m, :, None]).sum(axis=1) / wsum[m, None]
    var = np.zeros(len(s))
    var[m] = (w[m] * ((s[m] - mean[m, None]) ** 2).sum(axis=-1)).sum(axis=1) / wsum[m] / 3.0
    with np.errstate(divide="ignore", invalid="ignore"):
        err_mean = ((w * d).sum(axis=1) / wsum) ** 2
        err_near = ((v * d).sum(axis=1) / vsum) ** 2
        gain = np.clip(1.0 - err_near / err_mean, 0.0, 1.0)
    t = np.where(ok & (err_mean > 0), ramp(np.sqrt(var)) * np.nan_to_num(gain), 0.0)
    near_rgb = np.zeros((len(s), 3))
    near_rgb[vsum > 0] = (s[vsum > 0] * v[vsum > 0, :, None]).sum(axis=1) / vsum[vsum > 0, None]
    return mean + (near_rgb - mean) * t[:, None], t
