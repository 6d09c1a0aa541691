"""A textured plane seen by a grid of pinhole cameras, written as a ``transforms.json`` capture
(the importers' and the focus tuner's tests)."""

from __future__ import annotations

import json

import numpy as np

from lfplay import Camera, Intrinsics, Pose
from lfplay.asset.images import write_png


def texture(x, y):
    return np.clip(np.stack([0.5 + 0.3 * np.sin(13 * x + 1) * np.cos(7 * y), 0.5 + 0.3 * np.sin(11 * y - 5 * x),
                             0.5 + 0.25 * np.cos(9 * x + 12 * y)], -1), 0, 1)


def plane_rgb(cam, z_plane, rays=None):
    o, d = cam.rays() if rays is None else rays
    t = (z_plane - o[..., 2]) / d[..., 2]
    p = o + d * t[..., None]
    return texture(p[..., 0], p[..., 1]).astype(np.float32)


def write_transforms(root, cams, images, extra=None, frame_extra=None):
    (root / "images").mkdir(parents=True)
    k = cams[0].intrinsics
    data = {"fl_x": k.fx, "fl_y": k.fy, "cx": k.cx, "cy": k.cy, "w": k.width, "h": k.height, "frames": [],
            **(extra or {})}
    for i, (cam, img) in enumerate(zip(cams, images)):
        write_png(root / "images" / f"f{i:02d}.png", img)
        data["frames"].append({"file_path": f"images/f{i:02d}.png", "transform_matrix": cam.pose.matrix().tolist(),
                               **((frame_extra or {}).get(i, {}))})
    (root / "transforms.json").write_text(json.dumps(data))
    return root / "transforms.json"


def grid(n=3, spacing=0.1, res=40, f=40.0, z=0.0):
    k = Intrinsics(res, res, f, f, res / 2, res / 2)
    return [Camera(Pose(((c - (n - 1) / 2) * spacing, ((n - 1) / 2 - r) * spacing, z)), k, f"f{r * n + c:02d}")
            for r in range(n) for c in range(n)]


def two_planes(cam, rays=None):
    """A textured plane at z = -2 with a nearer textured band at z = -1.4 across its middle
    (depth for an estimate to find)."""
    o, d = cam.rays() if rays is None else rays
    far = plane_rgb(cam, -2.0)
    t = (-1.4 - o[..., 2]) / d[..., 2]
    p = o + d * t[..., None]
    near = np.abs(p[..., 1]) < 0.15
    return np.where(near[..., None], texture(3 * p[..., 0] + 1, 3 * p[..., 1]), far).astype(np.float32)
