"""Lens models of ``transforms.json`` (as COLMAP and nerfstudio write them), undistorted at import.

- ``OPENCV`` (and ``PINHOLE``/``SIMPLE_*`` with distortion terms): radial ``k1 k2 [k3]`` and
  tangential ``p1 p2``:
  ``x_d = x (1 + k1 r^2 + k2 r^4 + k3 r^6) + 2 p1 x y + p2 (r^2 + 2 x^2)``,
  ``y_d = y (1 + ...) + p1 (r^2 + 2 y^2) + 2 p2 x y``;
- ``OPENCV_FISHEYE``: equidistant ``k1..k4``: ``theta_d = theta (1 + k1 theta^2 + ... + k4 theta^8)``,
  ``x_d = x theta_d / r`` with ``theta = atan(r)``.

(x, y) are normalised coordinates ``((u - cx) / fx, (v - cy) / fy)``, v down. The undistorted
image keeps the same pinhole intrinsics: each of its pixels samples the source image where
the lens model sends it (bilinear for colour, nearest for depth, clamped at the border).
"""

from __future__ import annotations

import numpy as np

import lfplay.validate as V
from lfplay.geometry.camera import Intrinsics

RADIAL = ("k1", "k2", "k3", "k4")
TANGENTIAL = ("p1", "p2")
FISHEYE_MODELS = ("OPENCV_FISHEYE", "FISHEYE")


def lens_from_json(frame: dict, top: dict, where: str) -> dict | None:
    """The frame's lens model ({"model", k1..k4, p1, p2}), frame fields over top-level ones; None when pinhole."""
    model = frame.get("camera_model", top.get("camera_model", "OPENCV"))
    if not isinstance(model, str):
        model = "OPENCV"
    coef = {}
    for key in RADIAL + TANGENTIAL:
        src, w = (frame, where) if key in frame else (top, "transforms.json")
        if key in src:
            coef[key] = V.number(src[key], f"{w}.{key}")
    if not any(abs(v) > 0 for v in coef.values()):
        return None
    fisheye = model.upper() in FISHEYE_MODELS
    if fisheye and any(abs(coef.get(k, 0.0)) > 0 for k in TANGENTIAL):
        coef.pop("p1", None)
        coef.pop("p2", None)
    return {"model": "OPENCV_FISHEYE" if fisheye else "OPENCV", **coef}


def distort(x: np.ndarray, y: np.ndarray, lens: dict) -> tuple[np.ndarray, np.ndarray]:
    """Normalised undistorted (x, y) -> distorted (x_d, y_d) under ``lens``."""
    k1, k2, k3, k4 = (lens.get(k, 0.0) for k in RADIAL)
    if lens["model"] == "OPENCV_FISHEYE":
        r = np.sqrt(x * x + y * y)
        th = np.arctan(r)
        t2 = th * th
        thd = th * (1 + t2 * (k1 + t2 * (k2 + t2 * (k3 + t2 * k4))))
        with np.errstate(divide="ignore", invalid="ignore"):
            s = np.where(r > 1e-12, thd / np.maximum(r, 1e-12), 1.0)
        return x * s, y * s
    p1, p2 = lens.get("p1", 0.0), lens.get("p2", 0.0)
    r2 = x * x + y * y
    rad = 1 + r2 * (k1 + r2 * (k2 + r2 * k3))
    return (x * rad + 2 * p1 * x * y + p2 * (r2 + 2 * x * x),
            y * rad + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y)


def undistort_image(img: np.ndarray, k: Intrinsics, lens: dict | None, *, nearest: bool = False) -> np.ndarray:
    """``img`` as a pinhole camera with intrinsics ``k`` would have seen it."""
    if lens is None:
        return img
    h, w = img.shape[:2]
    uu, vv = np.meshgrid(np.arange(w) + 0.5, np.arange(h) + 0.5)
    xd, yd = distort((uu - k.cx) / k.fx, (vv - k.cy) / k.fy, lens)
    u = np.clip(xd * k.fx + k.cx - 0.5, 0, w - 1)
    v = np.clip(yd * k.fy + k.cy - 0.5, 0, h - 1)
    if nearest:
        return img[np.round(v).astype(np.int64), np.round(u).astype(np.int64)]
    x0 = np.clip(np.floor(u).astype(np.int64), 0, max(w - 2, 0))
    y0 = np.clip(np.floor(v).astype(np.int64), 0, max(h - 2, 0))
    x1, y1 = np.minimum(x0 + 1, w - 1), np.minimum(y0 + 1, h - 1)
    fx, fy = u - x0, v - y0
    if img.ndim == 3:
        fx, fy = fx[..., None], fy[..., None]
    a = img[y0, x0] * (1 - fx) + img[y0, x1] * fx
    b = img[y1, x0] * (1 - fx) + img[y1, x1] * fx
    return (a * (1 - fy) + b * fy).astype(img.dtype)
