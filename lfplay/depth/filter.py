"""Filtering and picking: from a cost volume to one inverse depth per pixel.

The guided filter (He et al.) smooths every cost slice with the reference's grey image as
the guide (cost-volume filtering, Hosni et al.: the support follows colour edges instead of
blurring depth across them); :func:`winner` takes the least cost per pixel with a parabola
between planes; :func:`median3` is the final 3x3 median. Used by
:mod:`lfplay.depth.match` after the sweep (:mod:`lfplay.depth.sweep`)."""

from __future__ import annotations

import numpy as np

from lfplay import warp_init
from lfplay.device import DEFAULT_DEVICE
from lfplay.errors import Error
from lfplay.parallel import default_threads, run_bands


def box_mean(a: np.ndarray, r: int) -> np.ndarray:
    """Mean over a (2r+1)^2 window of the last two axes (windows clipped at the borders)."""
    def along(x, axis):
        n = x.shape[axis]
        c = np.cumsum(x, axis=axis, dtype=np.float64)
        pad = [(0, 0)] * x.ndim
        pad[axis] = (1, 0)
        c = np.pad(c, pad)
        idx = np.arange(n)
        hi = np.minimum(idx + r + 1, n)
        lo = np.maximum(idx - r, 0)
        return (np.take(c, hi, axis=axis) - np.take(c, lo, axis=axis)) / (hi - lo).reshape(
            [-1 if i == axis % x.ndim else 1 for i in range(x.ndim)])
    return along(along(a, -1), -2).astype(np.float32)


def guided_filter(guide: np.ndarray, vol: np.ndarray, r: int, eps: float, *, impl: str = "warp") -> np.ndarray:
    """Guided filter (He et al.) of each slice of ``vol`` (D, H, W) with the grey ``guide`` (H, W)
    (Warp kernels; ``impl="numpy"``: the NumPy reference)."""
    g = np.ascontiguousarray(guide, np.float32)
    mg = box_mean(g, r)
    vg = box_mean(g * g, r) - mg * mg
    if impl == "warp":
        out = np.empty(vol.shape, np.float32)
        parts = min(default_threads(), vol.shape[0])

        def part(d0, d1):  # slices are independent: split them over the thread pool
            out[d0:d1] = _guided_warp(g, mg, vg, vol[d0:d1], r, eps)

        run_bands(part, vol.shape[0], parts, split=1)
        return out
    mp = box_mean(vol, r)
    cov = box_mean(vol * g[None], r) - mg[None] * mp
    a = cov / (vg[None] + eps)
    b = mp - a * mg[None]
    return box_mean(a, r) * g[None] + box_mean(b, r)


def _guided_warp(g: np.ndarray, mg: np.ndarray, vg: np.ndarray, vol: np.ndarray, r: int, eps: float) -> np.ndarray:
    """The guided filter's Warp launches for slices ``vol`` given the guide's window mean and variance."""
    wp = warp_init.init()
    from lfplay.kernels import depth_estimate as kd

    dev = DEFAULT_DEVICE
    dn, h, w = vol.shape
    gw, mgw, vgw = (wp.array(x, dtype=float, device=dev) for x in (g, mg, vg))
    p = wp.array(np.ascontiguousarray(vol, np.float32), dtype=float, device=dev)
    t1, t2, a, b = (wp.empty((dn, h, w), dtype=float, device=dev) for _ in range(4))
    # box(p), box(p g), a and b; box(a), box(b), the output: two running means per pass
    wp.launch(kd.box_rows_pg, dim=(dn, h), inputs=[p, gw, int(r), t1, t2], device=dev)
    wp.launch(kd.box_cols_ab, dim=(dn, w), inputs=[t1, t2, mgw, vgw, float(eps), int(r), a, b], device=dev)
    wp.launch(kd.box_rows_2, dim=(dn, h), inputs=[a, b, int(r), t1, t2], device=dev)
    wp.launch(kd.box_cols_out, dim=(dn, w), inputs=[t1, t2, gw, int(r), p], device=dev)
    wp.synchronize_device(dev)
    return p.numpy()


def stack3(a: np.ndarray) -> np.ndarray:
    p = np.pad(a, 1, mode="edge")
    h, w = a.shape
    return np.stack([p[i:i + h, j:j + w] for i in range(3) for j in range(3)])


def median3(a: np.ndarray) -> np.ndarray:
    return np.median(stack3(a), axis=0)


def winner(vol: np.ndarray, inv_z: np.ndarray) -> np.ndarray:
    """Per-pixel inverse depth of the least cost, refined by a parabola through its neighbours.

    ``inv_z`` (D,): the planes of every pixel, uniform; (D, H, W): each pixel's own, ascending,
    where the parabola is fitted only between planes evenly spaced about the winner (a band's
    planes; not across the gap between two bands of an edge pixel)."""
    d = np.argmin(vol, axis=0)
    n = len(inv_z)
    dc = np.clip(d, 1, n - 2)
    c0 = np.take_along_axis(vol, dc[None], 0)[0]
    cm = np.take_along_axis(vol, (dc - 1)[None], 0)[0]
    cp = np.take_along_axis(vol, (dc + 1)[None], 0)[0]
    den = cm - 2 * c0 + cp
    off = np.where(den > 1e-12, 0.5 * (cm - cp) / np.maximum(den, 1e-12), 0.0)
    off = np.where((d == dc) & (n >= 3), np.clip(off, -0.5, 0.5), 0.0)
    inv_z = np.asarray(inv_z, np.float64)
    if inv_z.ndim == 1:
        idx = d + off
        step = (inv_z[-1] - inv_z[0]) / max(n - 1, 1)
        return (inv_z[0] + idx * step).astype(np.float64)
    z0 = np.take_along_axis(inv_z, d[None], 0)[0]
    if n < 3:
        return z0
    zm = np.take_along_axis(inv_z, (dc - 1)[None], 0)[0]
    zp = np.take_along_axis(inv_z, (dc + 1)[None], 0)[0]
    sm, sp = np.take_along_axis(inv_z, dc[None], 0)[0] - zm, zp - np.take_along_axis(inv_z, dc[None], 0)[0]
    even = (sp > 0) & (np.abs(sp - sm) <= 1e-3 * sp)
    return z0 + np.where(even, off, 0.0) * sp


def pick(vol: np.ndarray, inv_z: np.ndarray, lo: float, hi: float, *, impl: str = "warp") -> np.ndarray:
    """(H, W) inverse depth from the filtered cost ``vol`` (D, H, W) at planes ``inv_z``:
    :func:`winner`, then :func:`median3`, clipped to [lo, hi].

    Warp kernels ``winner_band`` (each pixel's own planes, (D, H, W)) and ``median3x3``;
    ``impl="numpy"``: their NumPy reference. Planes shared by every pixel ((D,), the full
    sweep) take the NumPy winner and the Warp median: the kernel reads each pixel's planes,
    and broadcasting the full sweep's would allocate another volume for one camera."""
    if impl == "numpy":
        return np.clip(median3(winner(vol, inv_z)), lo, hi)
    if impl != "warp":
        raise Error(f"depth estimate impl: expected 'warp' or 'numpy', got {impl!r}")
    wp = warp_init.init()
    from lfplay.kernels import depth_estimate as kd

    dev = DEFAULT_DEVICE
    h, w = vol.shape[1:]
    if np.ndim(inv_z) == 1:
        win = wp.array(np.ascontiguousarray(winner(vol, inv_z), np.float32), dtype=float, device=dev)
    else:
        win = wp.empty((h, w), dtype=float, device=dev)
        wp.launch(kd.winner_band, dim=(h, w), device=dev,
                  inputs=[wp.array(np.ascontiguousarray(vol, np.float32), dtype=float, device=dev),
                          wp.array(np.ascontiguousarray(inv_z, np.float32), dtype=float, device=dev), win])
    out = wp.empty((h, w), dtype=float, device=dev)
    wp.launch(kd.median3x3, dim=(h, w), device=dev, inputs=[win, float(lo), float(hi), out])
    wp.synchronize_device(dev)
    return out.numpy().astype(np.float64)
