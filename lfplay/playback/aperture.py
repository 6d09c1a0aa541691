"""The seed's aperture weights on the host (NumPy twin of ``lfplay.kernels.common.aperture_weight``),
used by the NumPy references and the planar refocus path."""

from __future__ import annotations

import numpy as np

from lfplay.kernels.blend import MIN_WEIGHT_FRACTION


def aperture_weights(dist: np.ndarray, alpha: float, s: float) -> tuple[np.ndarray, np.ndarray]:
    """Aperture weights of Cordingley 2017, section 7.4: (alpha - |x - c|)^s for distances (..., C) to the cameras,
    normalised by the nearest camera inside the aperture (as the kernels: huge exponents never
    underflow to 0/0), 0 below ``MIN_WEIGHT_FRACTION`` (a negligible camera); returns
    (inside (..., C) bool, weights (..., C), 0 outside)."""
    dist = np.asarray(dist, np.float64)
    inside = dist < alpha
    dmin = np.where(inside, dist, alpha).min(axis=-1, keepdims=True)
    r = np.clip((alpha - dist) / np.maximum(alpha - dmin, 1e-30), 0.0, 1.0)
    if s == 0:
        wgt = np.ones_like(r)
    else:
        with np.errstate(divide="ignore"):
            wgt = np.where(r > 0, np.exp(s * np.log(np.maximum(r, 1e-300))), 0.0)
    return inside, np.where(inside & (wgt >= MIN_WEIGHT_FRACTION), wgt, 0.0)
