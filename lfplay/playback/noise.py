"""How noisy an asset's colour is, and the resampling filter that follows.

Path-traced captures carry per-texel noise. Where a camera's footprint is clean, the
depth-mode blend samples it with Catmull-Rom (sharper than bilinear, texture detail kept),
but Catmull-Rom also passes more of the noise: averaged over sub-texel offsets a bilinear
sample keeps (2/3)^2 = 0.44 of the texel noise variance, a Catmull-Rom one 0.66 (1.5x; 1.64x
at half-texel offsets). The sharpness gain is fixed by the scene, the noise cost grows with
sigma^2: past some sigma bilinear wins, so the Player weighs the two samples by the capture's
noise (``cubic_weight``).

The noise estimate is Immerkaer's ("Fast noise variance estimation", CVIU 1996): the
luminance convolved with the 3x3 mask [1 -2 1; -2 4 -2; 1 -2 1] (the difference of two
Laplacians, blind to planes and ramps), whose response to white noise of deviation sigma has
deviation 6 sigma. The sigma of a tile is taken from the median of |response| (0.6745 x 6
sigma for Gaussian noise) rather than Immerkaer's mean, so that edges and texture (a minority
of large responses) move it less; only texels whose 3x3 neighbourhood all has a surface
(no sky: a world background is noise-free) count; an asset's sigma is the median over its
cameras.
"""

from __future__ import annotations

import numpy as np

from lfplay.asset.depth import no_surface

# luminance weights (Rec. 709) of the colour atlases as stored (sRGB-encoded, [0, 1])
LUMA = np.array([0.2126, 0.7152, 0.0722], np.float32)
MIN_TEXELS = 64  # a camera with fewer usable texels gives no estimate
# cubic_weight's ramp (sigma in [0, 1] units of the stored colour): Catmull-Rom in full up to
# SIGMA_CUBIC, bilinear from SIGMA_LINEAR on, linear in between: about the estimated sigma at
# which Catmull-Rom stops paying on path-traced captures with noise added (benchmarks/README.md,
# "Noise-aware resampling"); the estimate counts fine texture as noise too, so on smoother
# scenes the ramp errs towards Catmull-Rom.
SIGMA_CUBIC = 0.025
SIGMA_LINEAR = 0.035


def tile_sigma(lum: np.ndarray, mask: np.ndarray | None = None) -> float:
    """Noise deviation of one (H, W) luminance tile, NaN with under MIN_TEXELS usable texels.
    ``mask`` (H, W): texels that may be used (a response counts where its 3x3 all may)."""
    y = np.asarray(lum, np.float32)
    if y.shape[0] < 3 or y.shape[1] < 3:
        return float("nan")
    r = (y[:-2, :-2] + y[:-2, 2:] + y[2:, :-2] + y[2:, 2:] - 2.0 * (y[:-2, 1:-1] + y[1:-1, :-2] + y[1:-1, 2:]
                                                                + y[2:, 1:-1]) + 4.0 * y[1:-1, 1:-1])
    r = np.abs(r)
    if mask is not None:
        m = np.asarray(mask, bool)
        ok = np.ones(r.shape, bool)
        for dy in range(3):
            for dx in range(3):
                ok &= m[dy:dy + r.shape[0], dx:dx + r.shape[1]]
        r = r[ok]
    if r.size < MIN_TEXELS:
        return float("nan")
    return float(np.median(r)) / (0.6745 * 6.0)


def estimate_sigma(colour: np.ndarray, depth: np.ndarray | None = None) -> float:
    """Noise deviation of an asset's colour atlas (C, H, W, 3): the median over its cameras of
    ``tile_sigma`` of their luminance, texels without a surface left out where ``depth``
    (C, H, W) is given. 0.0 when no camera has enough usable texels."""
    colour = np.asarray(colour)
    sig = []
    for c in range(colour.shape[0]):
        lum = np.asarray(colour[c], np.float32) @ LUMA
        mask = None if depth is None else ~no_surface(np.asarray(depth[c]))
        s = tile_sigma(lum, mask)
        if np.isfinite(s):
            sig.append(s)
    return float(np.median(sig)) if sig else 0.0


def cubic_weight(sigma: float) -> float:
    """Weight of the Catmull-Rom sample over the bilinear one for a capture of noise
    deviation ``sigma``: 1 up to SIGMA_CUBIC, 0 from SIGMA_LINEAR on, linear in between."""
    return float(np.clip((SIGMA_LINEAR - sigma) / (SIGMA_LINEAR - SIGMA_CUBIC), 0.0, 1.0))
