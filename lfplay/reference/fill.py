"""NumPy twin of ``lfplay.kernels.fill``: extend uncovered pixels from the nearest covered
ones, the far side first (see that module for the rule)."""

from __future__ import annotations

import numpy as np

from lfplay.kernels.fill import RADIUS, REACH, SLACK, SPREAD


def _last_covered(cov: np.ndarray) -> np.ndarray:
    """Per pixel, the column of the nearest covered pixel strictly left of it in its row (-1: none)."""
    h, w = cov.shape
    idx = np.where(cov, np.arange(w)[None, :], -1)
    run = np.maximum.accumulate(idx, axis=1)
    out = np.full((h, w), -1, np.int64)
    out[:, 1:] = run[:, :-1]
    return out


def extend(rgb: np.ndarray, depth: np.ndarray, cov: np.ndarray, smooth: bool = True) -> np.ndarray:
    """rgb (H, W, 3) with every coverage-0 pixel filled from a covered neighbour (a copy):
    a round from the covered pixels, and a second from those and the first round's; then
    the filled pixels smoothed along rows, then columns (``smooth``; False: the plain
    extension, a copy of the chosen covered pixel, for comparison)."""
    rgb = np.array(rgb, copy=True)
    src = cov > 0
    if not src.any():
        return rgb
    gap = np.zeros(cov.shape)
    for _ in range(2):
        if src.all():
            break
        rgb, src, gap = _round(rgb, depth, src, gap)
    if not smooth:
        return rgb
    filled = ~(cov > 0)
    rad = np.where(filled, np.minimum(RADIUS, np.floor(np.float32(SPREAD) * gap.astype(np.float32))), 0).astype(np.int64)
    return _smooth(_smooth(rgb, filled, rad, 1, gap), filled, rad, 0, gap)



def _smooth(rgb, filled, rad, axis, gap):
    """Each filled pixel with rad > 0: the mean of the filled pixels within rad of it along
    ``axis`` (1: its row, 0: its column) whose gap is at most its own plus SLACK,
    summed in float32 in the kernel's order."""
    src = np.asarray(rgb, np.float32)
    out = src.copy()
    if not (rad > 0).any():
        return out
    n = filled.shape[axis]
    pos = np.arange(n)[None, :] if axis == 1 else np.arange(n)[:, None]
    acc = np.zeros(src.shape, np.float32)
    cnt = np.zeros(filled.shape, np.float32)
    lim = gap.astype(np.float32) + np.float32(SLACK)
    gap = gap.astype(np.float32)
    for t in range(-int(rad.max()), int(rad.max()) + 1):
        q = pos + t
        ok = (q >= 0) & (q < n) & (abs(t) <= rad)
        qc = np.clip(q, 0, n - 1)
        nb_filled = np.take_along_axis(filled, np.broadcast_to(qc, filled.shape), axis)
        nb = np.take_along_axis(src, np.broadcast_to(qc, filled.shape)[..., None], axis)
        g = np.take_along_axis(gap, np.broadcast_to(qc, filled.shape), axis)
        ok = ok & nb_filled & (g <= lim)
        acc = acc + np.where(ok[..., None], nb, np.float32(0.0))
        cnt = cnt + ok.astype(np.float32)
    sel = filled & (rad > 0)
    out[sel] = acc[sel] / cnt[sel, None]
    return out


def _round(rgb, depth, cov, gap):
    """One round: (rgb, sources, gaps) after it; a source's distance is its own plus its gap."""
    h, w = cov.shape
    left = _last_covered(cov)
    right = w - 1 - _last_covered(cov[:, ::-1])[:, ::-1]
    right[right == w] = -1
    up = _last_covered(cov.T).T
    down = h - 1 - _last_covered(cov[::-1, :].T).T[::-1, :]
    down[down == h] = -1
    ii, jj = np.mgrid[0:h, 0:w]
    cand = [(ii, left, np.abs(left - jj)), (ii, right, np.abs(right - jj)),
            (up, jj, np.abs(up - ii)), (down, jj, np.abs(down - ii))]
    have = [(left >= 0), (right >= 0), (up >= 0), (down >= 0)]
    dist = np.stack([np.where(m, c[2] + gap[np.clip(c[0], 0, h - 1), np.clip(c[1], 0, w - 1)], np.inf)
                     for c, m in zip(cand, have)])  # (4, H, W)
    dmin = dist.min(axis=0)
    lim = REACH * dmin + SLACK
    best = np.full((h, w), -1)
    best_z = np.full((h, w), -1.0)
    best_d = np.full((h, w), np.inf)
    for q, (si, sj, _) in enumerate(cand):
        ok = have[q] & (dist[q] <= lim)
        z = np.where(ok, depth[np.clip(si, 0, h - 1), np.clip(sj, 0, w - 1)], -np.inf)
        take = ok & ((best < 0) | (z > best_z) | ((z == best_z) & (dist[q] < best_d)))
        best = np.where(take, q, best)
        best_z = np.where(take, z, best_z)
        best_d = np.where(take, dist[q], best_d)
    fill = ~cov & (best >= 0)
    out = rgb.copy()
    gap_out = gap.copy()
    for q, (si, sj, _) in enumerate(cand):
        m = fill & (best == q)
        out[m] = rgb[si[m], sj[m]]
        gap_out[m] = dist[q][m]
    return out, cov | fill, gap_out
