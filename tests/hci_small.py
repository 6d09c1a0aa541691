"""Downscaled copies of HCI benchmark scenes for fast tests (images, parameters.cfg and ground truth scaled)."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from lfplay.asset.images import read_image, write_png
from lfplay.importers.common import read_pfm


def write_pfm(path: Path, a: np.ndarray) -> None:
    a = np.asarray(a, "<f4")[::-1]
    h, w = a.shape
    path.write_bytes(f"Pf\n{w} {h}\n-1.0\n".encode() + a.tobytes())


def downscale_hci(src: Path, dst: Path, factor: int) -> Path:
    """``src`` scene at 1/factor resolution: the same cameras (focal length in mm kept, so
    pixels scale), box-filtered images, ground-truth disparity in the new pixels."""
    dst.mkdir(parents=True, exist_ok=True)
    cfg = (src / "parameters.cfg").read_text()
    w = int(re.search(r"image_resolution_x_px\s*=\s*(\d+)", cfg).group(1))
    h = int(re.search(r"image_resolution_y_px\s*=\s*(\d+)", cfg).group(1))
    cfg = re.sub(r"(image_resolution_x_px\s*=\s*)\d+", lambda m: f"{m.group(1)}{w // factor}", cfg)
    cfg = re.sub(r"(image_resolution_y_px\s*=\s*)\d+", lambda m: f"{m.group(1)}{h // factor}", cfg)
    # disparity ranges are in pixels: they scale too
    for key in ("disp_min", "disp_max", "frustum_disp_min", "frustum_disp_max"):
        cfg = re.sub(rf"(\n{key}\s*=\s*)(-?[0-9.]+)", lambda m: f"{m.group(1)}{float(m.group(2)) / factor:g}", cfg)
    (dst / "parameters.cfg").write_text(cfg)
    for f in sorted(src.glob("input_Cam*.png")):
        img = read_image(f)
        small = img[: h // factor * factor, : w // factor * factor].reshape(h // factor, factor, w // factor, factor, 3)
        write_png(dst / f.name, small.mean(axis=(1, 3)))
    gt = src / "gt_disp_lowres.pfm"
    if gt.is_file():
        d = read_pfm(gt)
        write_pfm(dst / gt.name, d.reshape(h // factor, factor, w // factor, factor).mean(axis=(1, 3)) / factor)
    return dst
