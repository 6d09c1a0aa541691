"""Per-photo exposure of a capture: one gain per photo and channel, from the pixels that
neighbouring photos see in common, so that a photo set shot at varying exposure (a phone's
auto-exposure, a camera left on automatic) blends without seams and matches better in the
depth estimate.

For each photo and its ``NEIGHBOURS`` nearest, about ``SAMPLES`` of its pixels with a depth are
carried into the neighbour (``Camera.project``); where the neighbour's own depth there agrees
(the point is seen, not hidden) and both colours are neither near black nor clipped, the
logarithm of their ratio is one sample of the pair's gain. A pair's gain is the median of its
samples (robust to view-dependent highlights and depth errors); the photos' log-gains are the
least-squares fit to every pair's. What is corrected is each photo's departure from its
neighbourhood's exposure (the mean over its ``TREND`` nearest photos and itself): exposure
that drifts smoothly over the set is what a photo taken there would show too (and what a
held-out photo shows), so it stays; a photo brighter or darker than those around it (the
seams) is brought to theirs. A consistent capture (a render, a camera on manual) fits
departures within noise of 0: below ``APPLY_RMS`` the photos are left as they are, bit for
bit. So are photos whose departures are small beside the drift (under ``JITTER_SHARE`` of
it): a neighbourhood's mean is biased where the drift bends or ends (the ends of a sweep, a
gap such as a held-out photo), by about what such departures are, so correcting them would
trade seams for a bias.

Gains are multiplicative in whatever encoding the photos are in: an exposure change scales
linear light, and a power-law encoding (sRGB's, near enough) keeps that a scaling.
"""

from __future__ import annotations

import numpy as np

NEIGHBOURS = 4  # photos each photo is compared with (nearest camera centres)
SAMPLES = 8000  # pixels of a photo carried into each neighbour (about: every STEP-th a side)
MIN_SAMPLES = 200  # a pair's samples (per channel) for its gain to count
DARK, BRIGHT = 0.03, 0.97  # colours outside are near black or clipped: not used
AGREE = 0.02  # relative z-depth difference within which the neighbour sees the same point
APPLY_RMS = 0.01  # RMS log-gain (against the trend) below which the photos are left as they are
TREND = 8  # photos (nearest camera centres) whose mean exposure, with the photo's own, is its neighbourhood's
JITTER_SHARE = 0.5  # departures smaller than this share of the drift are left: the trend is not known well enough


def _pairs(cameras, images, depths, i: int, j: int) -> np.ndarray | None:
    """(3,) median log(colour_j / colour_i) over photo i's pixels that photo j sees too (where
    j has no depth, ``depths[j]`` None: every pixel that lands in its image), per channel (NaN
    where too few), or None where none."""
    ci, cj = cameras[i], cameras[j]
    full = np.asarray(depths[i])
    step = max(1, int(round(np.sqrt(full.shape[0] * full.shape[1] / SAMPLES))))
    d = np.asarray(full, np.float64)[::step, ::step]
    h, w = d.shape
    ki = ci.intrinsics
    ys, xs = np.mgrid[0:h, 0:w]
    px, py = xs * step + 0.5, ys * step + 0.5
    ok = np.isfinite(d) & (d > 0)
    if not ok.any():
        return None
    z = d[ok]
    pc = np.stack([z * (px[ok] - ki.cx) / ki.fx, -z * (py[ok] - ki.cy) / ki.fy, -z], axis=-1)
    world = pc @ ci.pose.rotation.T + ci.pose.position
    uv, zj = cj.project(world)
    kj = cj.intrinsics
    u = np.floor(uv[:, 0]).astype(np.int64, copy=False) if len(uv) else np.zeros(0, np.int64)
    v = np.floor(uv[:, 1]).astype(np.int64, copy=False) if len(uv) else np.zeros(0, np.int64)
    inside = (zj > 0) & np.isfinite(uv).all(axis=1) & (u >= 0) & (u < kj.width) & (v >= 0) & (v < kj.height)
    if not inside.any():
        return None
    u, v, zj = u[inside], v[inside], zj[inside]
    if depths[j] is None:
        seen = np.ones(len(u), bool)
    else:
        dj = np.asarray(depths[j])[v, u]
        seen = np.isfinite(dj) & (np.abs(dj - zj) <= AGREE * zj)
    if not seen.any():
        return None
    a = np.asarray(images[i])[::step, ::step][ok][inside][seen].astype(np.float64)
    b = np.asarray(images[j])[v[seen], u[seen]].astype(np.float64)
    out = np.full(3, np.nan)
    for ch in range(3):
        m = (a[:, ch] > DARK) & (a[:, ch] < BRIGHT) & (b[:, ch] > DARK) & (b[:, ch] < BRIGHT)
        if m.sum() >= MIN_SAMPLES:
            out[ch] = float(np.median(np.log(b[m, ch] / a[m, ch])))
    return out


def exposure_gains(cameras, images, depths) -> tuple[np.ndarray, dict]:
    """((C, 3) gains, info) of photos ``images`` ((H, W, 3) float in [0, 1]) of ``cameras``
    with z-depths ``depths`` ((H, W), inf or NaN where none; None for a photo without: it is
    compared only as a neighbour): photo i is ``gain[i]`` times its neighbourhood's exposure
    (the trend over its ``TREND`` nearest photos). info: "rms" (RMS log-gain against the
    trend), "drift_rms" (RMS log-gain against the set's median), "pairs" (pairs fitted),
    "residual" (RMS misfit of the pairs' log-gains), "apply" (whether the departures are worth
    correcting)."""
    n = len(cameras)
    pos = np.array([c.pose.position for c in cameras], np.float64)
    dist = np.linalg.norm(pos[:, None] - pos[None], axis=2)  # (C, C) between camera centres
    trend_order = np.argsort(dist, axis=1)  # each photo's nearest, itself among them
    np.fill_diagonal(dist, np.inf)
    others = np.argsort(dist, axis=1)[:, :min(NEIGHBOURS, n - 1)]  # each photo's nearest others
    rows, rhs = [], []
    for i in range(n):
        if depths[i] is None:
            continue
        for j in others[i]:
            m = _pairs(cameras, images, depths, i, int(j))
            if m is not None and np.isfinite(m).any():
                rows.append((i, int(j)))
                rhs.append(m)
    x = np.zeros((n, 3))
    resid = 0.0
    if rows:
        a = np.zeros((len(rows) + 1, n))
        for r, (i, j) in enumerate(rows):
            a[r, i], a[r, j] = -1.0, 1.0
        a[-1] = 1.0  # the gauge: log-gains sum to 0 (then shifted to median 0)
        b = np.array(rhs)
        res = []
        for ch in range(3):
            use = np.append(np.isfinite(b[:, ch]), True)
            y = np.append(np.nan_to_num(b[:, ch]), 0.0)
            sol = np.linalg.lstsq(a[use], y[use], rcond=None)[0]
            x[:, ch] = sol - np.median(sol)
            res.append((a[use][:-1] @ sol - y[use][:-1]) if use[:-1].any() else np.zeros(0))
        allres = np.concatenate(res)
        resid = float(np.sqrt(np.mean(allres ** 2))) if len(allres) else 0.0
    # the trend: each photo's mean log-gain over its TREND nearest photos and itself. Exposure
    # that drifts smoothly over the set (a camera turning from a bright side to a dark one) is
    # what a photo taken there would show too, so it stays; what is corrected is each photo's
    # departure from its neighbourhood (the seams between neighbours)
    trend = np.zeros_like(x)
    for i in range(n):
        trend[i] = x[trend_order[i][:TREND + 1]].mean(axis=0)
    dev = x - trend
    rms = float(np.sqrt(np.mean(dev ** 2)))
    drift = float(np.sqrt(np.mean(x ** 2)))
    info = {"rms": rms, "drift_rms": drift, "pairs": len(rows), "residual": resid,
            "apply": bool(rows) and rms > APPLY_RMS and rms > JITTER_SHARE * drift and n >= 3}
    return np.exp(dev), info


def apply_gains(image: np.ndarray, gain: np.ndarray) -> np.ndarray:
    """``image`` at its neighbourhood's exposure: divided by its ``gain`` (3,), clipped to [0, 1]."""
    return np.clip(np.asarray(image, np.float32) / np.asarray(gain, np.float32), 0.0, 1.0)
