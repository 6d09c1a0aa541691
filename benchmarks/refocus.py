"""Shift-and-sum refocusing on HCI 9x9 light fields: our NumPy version, and plenpy's in its own venv.

plenpy 0.9.2 ``LightField.get_refocus(slope)`` (read from its source): for a light field
L[u, v, s, t, ch] it sums ``aperture[u, v] * L(u, v, s - u_slope[u] * slope, t - v_slope[v] * slope)``
with ``u_slope = linspace(-0.5, 0.5, u_max) * u_max`` (so view u is shifted by
``(u - (u_max-1)/2) * u_max / (u_max - 1) * slope`` pixels, not by ``(u - 4) * slope``), the
aperture normalised to sum 1 (all ones by default), and ``scipy.interpolate.interp2d(kind="linear")``,
i.e. bilinear interpolation on the pixel grid, clamped to the border outside it (FITPACK's
``bispev`` clamps its arguments to the knot range). With u = view row, v = view column,
s = y and t = x, refocusing at disparity ``d`` (pixels per camera step, the HCI convention:
centre (x, y) <-> view (r, c) at (x - d (c-4), y - d (r-4))) is ``slope = d * (u_max-1) / u_max``.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

PLENPY_PINS = ["plenpy==0.9.2", "numpy<2", "scipy==1.11.4"]


def load_hci_views(folder) -> np.ndarray:
    """(ny, nx, H, W, 3) float32 views in [0, 1] of an HCI scene folder (input_CamNNN.png, row-major)."""
    import imageio.v3 as iio

    folder = Path(folder)
    files = sorted(folder.glob("input_Cam*.png"))
    n = int(round(len(files) ** 0.5))
    if n * n != len(files) or n == 0:
        raise ValueError(f"{folder}: expected a square grid of input_CamNNN.png, found {len(files)}")
    imgs = [iio.imread(folder / f"input_Cam{i:03d}.png")[..., :3] for i in range(n * n)]
    return (np.stack(imgs).reshape(n, n, *imgs[0].shape[:2], 3).astype(np.float32) / 255.0)


def _axis_taps(n: int, shift: float):
    """Bilinear taps of coordinates ``arange(n) - shift`` clamped to [0, n-1]: (i0, i1, f)."""
    x = np.clip(np.arange(n, dtype=np.float64) - shift, 0.0, n - 1.0)
    i0 = np.floor(x).astype(np.int64)
    i1 = np.minimum(i0 + 1, n - 1)
    return i0, i1, (x - i0)[:, None]


def shift_and_sum(views: np.ndarray, disparity: float) -> np.ndarray:
    """Refocus at ``disparity`` (pixels per camera step) with a full, uniform aperture.

    Args:
        views: (ny, nx, H, W, 3) float views.
        disparity: d; view (r, c) is sampled at (x - d (c - cx), y - d (r - cy)), bilinear,
            coordinates clamped to the image (plenpy's and interp2d's border handling).

    Returns:
        (H, W, 3) float64 mean of the shifted views.
    """
    ny, nx, h, w, _ = views.shape
    cy, cx = (ny - 1) / 2, (nx - 1) / 2
    out = np.zeros((h, w, 3))
    for r in range(ny):
        y0, y1, fy = _axis_taps(h, disparity * (r - cy))
        fy = fy[:, :, None]
        for c in range(nx):
            x0, x1, fx = _axis_taps(w, disparity * (c - cx))
            img = views[r, c]
            top, bot = img[y0], img[y1]
            rows = top * (1 - fy) + bot * fy  # (H, W, 3) before the x taps
            out += rows[:, x0] * (1 - fx) + rows[:, x1] * fx
    return out / (ny * nx)


# ------------------------------------------------------------------------------ plenpy
PLENPY_SCRIPT = r'''
import json, sys, time, warnings
import numpy as np
warnings.filterwarnings("ignore")
import plenpy
from plenpy.lightfields import LightField
src, slope, out, repeats = sys.argv[1], float(sys.argv[2]), sys.argv[3], int(sys.argv[4])
views = np.load(src)  # (u, v, s, t, ch) float32
lf = LightField(views.astype(np.float64))
times = []
for _ in range(repeats):
    t0 = time.perf_counter()
    img = lf.get_refocus(slope)
    times.append(time.perf_counter() - t0)
np.save(out, np.asarray(img, np.float64))
print(json.dumps({"times_s": times, "plenpy": getattr(plenpy, "__version__", "?"), "numpy": np.__version__,
                  "scipy": __import__("scipy").__version__, "shape": list(np.shape(img))}))
'''


def ensure_plenpy_venv(venv: Path, log=print) -> tuple[Path | None, str]:
    """A venv with plenpy 0.9.2, numpy<2 and scipy 1.11.4 (created once, reused). Returns (python, note)."""
    py = venv / "bin" / "python"
    ok_marker = venv / ".lfplay-bench-ok"
    if py.exists() and ok_marker.exists():
        return py, f"reused {venv}"
    try:
        if not py.exists():
            log(f"  creating plenpy venv at {venv}")
            subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True, capture_output=True, text=True, timeout=300)
        r = subprocess.run([str(py), "-m", "pip", "install", "-q", *PLENPY_PINS], capture_output=True, text=True, timeout=900)
        if r.returncode != 0:
            tail = (r.stderr or r.stdout).strip().splitlines()[-3:]
            return None, "pip install failed: " + " | ".join(tail)
        r = subprocess.run([str(py), "-c", "import plenpy.lightfields, scipy.interpolate"], capture_output=True, text=True, timeout=120)
        if r.returncode != 0:
            return None, "plenpy import failed: " + (r.stderr.strip().splitlines() or ["?"])[-1]
        ok_marker.write_text(" ".join(PLENPY_PINS) + "\n")
        return py, f"created {venv}"
    except (OSError, subprocess.SubprocessError) as e:
        return None, f"venv creation failed: {type(e).__name__}: {e}"


def run_plenpy(py: Path, views: np.ndarray, disparity: float, work: Path, repeats: int = 1) -> tuple[np.ndarray, dict]:
    """plenpy's get_refocus at the slope matching ``disparity``; returns (image (H, W, 3), info)."""
    ny, nx = views.shape[:2]
    if ny != nx:
        raise ValueError("plenpy's slope scaling differs per axis for non-square grids; use a square grid")
    slope = disparity * (nx - 1) / nx
    work.mkdir(parents=True, exist_ok=True)
    src, out, script = work / "views.npy", work / "plenpy_out.npy", work / "plenpy_refocus.py"
    np.save(src, views)
    script.write_text(PLENPY_SCRIPT)
    env = dict(os.environ, OMP_NUM_THREADS="1", PYTHONWARNINGS="ignore")
    t0 = time.perf_counter()
    r = subprocess.run([str(py), str(script), str(src), repr(slope), str(out), str(repeats)], capture_output=True, text=True,
                       timeout=1800, env=env)
    wall = time.perf_counter() - t0
    if r.returncode != 0:
        raise RuntimeError("plenpy run failed: " + (r.stderr.strip().splitlines() or ["?"])[-1])
    info = json.loads(r.stdout.strip().splitlines()[-1])
    info.update(slope=slope, subprocess_wall_s=wall)
    img = np.load(out)
    src.unlink(missing_ok=True)
    return img, info
