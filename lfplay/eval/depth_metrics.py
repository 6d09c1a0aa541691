"""Depth-estimate metrics of the HCI 4D Light Field Benchmark (Honauer et al. 2016), as in its tables.

- ``mse_x100``: mean squared disparity error times 100;
- ``badpix_007``: percentage of pixels whose disparity error exceeds 0.07 px.

Both on the centre view against the ground-truth disparity, ignoring a boundary of 15 px
(the benchmark toolkit's ``BOUNDARY_OFFSET``, scaled for downscaled scenes).
"""

from __future__ import annotations

import numpy as np

from lfplay.errors import Error

BOUNDARY = 15  # px at the benchmark's 512 x 512


def hci_metrics(disp, gt, boundary: int | None = None, threshold: float = 0.07) -> dict:
    """{"mse_x100", "badpix_007", "pixels"} of a disparity map ``disp`` against ``gt`` (same shape)."""
    d = np.asarray(disp, np.float64)
    g = np.asarray(gt, np.float64)
    if d.shape != g.shape or d.ndim != 2:
        raise Error(f"hci_metrics: expected two disparity maps of one (H, W) shape, got {d.shape} and {g.shape}")
    b = round(BOUNDARY * min(d.shape) / 512) if boundary is None else int(boundary)
    if b:
        d, g = d[b:-b, b:-b], g[b:-b, b:-b]
    e = d - g
    ok = np.isfinite(e)
    e = np.where(ok, e, np.inf)  # a missing estimate is a bad pixel
    fin = e[ok]
    return {"mse_x100": float(100 * np.mean(fin ** 2)) if fin.size else float("inf"),
            "badpix_007": float(100 * np.mean(np.abs(e) > threshold)), "pixels": int(e.size), "boundary": b}
