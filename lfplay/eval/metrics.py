"""Image error metrics: PSNR and SSIM (Wang et al. 2004, Gaussian window), NumPy only."""

from __future__ import annotations

import numpy as np

from lfplay.errors import Error


def _pair(a, b, border: int):
    a = np.asarray(a, np.float64)
    b = np.asarray(b, np.float64)
    if a.shape != b.shape:
        raise Error(f"metrics: image shapes differ, {a.shape} vs {b.shape}")
    if border:
        if 2 * border >= min(a.shape[:2]):
            raise Error(f"metrics: border {border} leaves no pixels of a {a.shape[1]}x{a.shape[0]} image")
        a = a[border:-border, border:-border]
        b = b[border:-border, border:-border]
    return a, b


def psnr(a, b, border: int = 0, peak: float = 1.0) -> float:
    """PSNR in dB of images in [0, peak]; ``border`` pixels are left out on each side.
    Identical images give 100 dB (a finite cap, so tables and JSON stay finite)."""
    a, b = _pair(a, b, border)
    mse = float(np.mean((a - b) ** 2))
    if mse <= 1e-10 * peak * peak:
        return 100.0
    return float(10.0 * np.log10(peak * peak / mse))


def _blur(x: np.ndarray, sigma: float = 1.5) -> np.ndarray:
    r = int(3 * sigma + 0.5)
    g = np.exp(-0.5 * (np.arange(-r, r + 1) / sigma) ** 2)
    g /= g.sum()
    pad = np.pad(x, ((r, r), (r, r)) + ((0, 0),) * (x.ndim - 2), mode="reflect")
    y = sum(g[i] * pad[i : i + x.shape[0]] for i in range(2 * r + 1))
    return sum(g[i] * y[:, i : i + x.shape[1]] for i in range(2 * r + 1))


def ssim(a, b, border: int = 0, peak: float = 1.0) -> float:
    """Mean SSIM over the image (per channel, then averaged)."""
    a, b = _pair(a, b, border)
    c1 = (0.01 * peak) ** 2
    c2 = (0.03 * peak) ** 2
    mu_a, mu_b = _blur(a), _blur(b)
    saa = _blur(a * a) - mu_a**2
    sbb = _blur(b * b) - mu_b**2
    sab = _blur(a * b) - mu_a * mu_b
    s = ((2 * mu_a * mu_b + c1) * (2 * sab + c2)) / ((mu_a**2 + mu_b**2 + c1) * (saa + sbb + c2))
    return float(np.mean(s))
