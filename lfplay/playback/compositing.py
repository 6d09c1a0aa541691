"""Depth compositing of real-time objects with a light-field frame (Cordingley 2017, section 9.1):
``lfplay.composite(frame, rgba, depth)``."""

from __future__ import annotations

import numpy as np

from lfplay.errors import Error


def composite(frame, rgba, depth):
    """Merge an object's render into a light-field frame by depth test.

    Args:
        frame: an :class:`lfplay.Frame` (rgb, depth along each view ray, coverage).
        rgba: (H, W, 4) the object's premultiplied colour and coverage (alpha) in [0, 1],
            in the frame's colour space, seen through the same view rays.
        depth: (H, W) the object's distance along each view ray (inf or NaN: no object).

    Returns:
        A new Frame: where the object is nearer than the light field (pixels the light field
        does not cover, coverage 0, count as infinitely far), ``rgb = obj + (1 - alpha) lf``;
        depth is the nearer of the two, coverage ``max(coverage, alpha)`` there.
    """
    from lfplay.playback.player import Frame

    if not isinstance(frame, Frame):
        raise Error(f"frame: expected an lfplay.Frame, got {type(frame).__name__}")
    h, w = frame.rgb.shape[:2]
    rgba = np.asarray(rgba, np.float32)
    if rgba.shape != (h, w, 4):
        raise Error(f"rgba: expected shape {(h, w, 4)} to match the frame, got {rgba.shape}")
    d = np.asarray(depth, np.float64)
    if d.shape != (h, w):
        raise Error(f"depth: expected shape {(h, w)} to match the frame, got {d.shape}")
    rgba = np.clip(np.nan_to_num(rgba, nan=0.0, posinf=1.0, neginf=0.0), 0.0, 1.0)
    a = rgba[..., 3]
    d = np.where(np.isnan(d) | (a <= 0), np.inf, d)
    lf_d = np.where(frame.coverage > 0, frame.depth.astype(np.float64), np.inf)
    front = (d < lf_d) & (a > 0)
    rgb = frame.rgb.copy()
    rgb[front] = np.clip(rgba[front, :3] + (1.0 - a[front, None]) * frame.rgb[front], 0.0, 1.0)
    dep = frame.depth.copy()
    dep[front] = np.where(a[front] > 0, d[front], dep[front]).astype(np.float32)
    cov = frame.coverage.copy()
    cov[front] = np.maximum(cov[front], a[front])
    return Frame(rgb, dep, cov, frame.t, frame.frame, frame.ms, frame.stale)
