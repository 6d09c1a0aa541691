"""The viewer's pure parts (no viser): browser camera <-> Pose, render sizes, focus from a
clicked point, display images, and the recorded camera path.

viser's cameras use OpenCV axes (x right, y down, looking down +z); lfplay's poses use
OpenGL axes (x right, y up, looking down -z), both ``world_from_camera``. The two differ by
a half turn about the camera's x axis.
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path

import numpy as np

from lfplay.errors import Error
from lfplay.geometry.pose import Pose, matrix_to_quat, quat_to_matrix

_FLIP = np.diag([1.0, -1.0, -1.0])  # OpenCV camera axes <-> OpenGL camera axes


def pose_from_viser(wxyz, position) -> Pose:
    """lfplay Pose of a viser camera (``wxyz``: world_from_camera rotation in OpenCV axes)."""
    r = quat_to_matrix(np.asarray(wxyz, np.float64)) @ _FLIP
    return Pose(np.asarray(position, np.float64), matrix_to_quat(r))


def viser_from_pose(pose: Pose) -> tuple[np.ndarray, np.ndarray]:
    """(wxyz, position) of a viser camera or frustum at ``pose``."""
    return matrix_to_quat(pose.rotation @ _FLIP), np.array(pose.position)


def render_size(box: tuple[int, int], aspect: float) -> tuple[int, int]:
    """The largest (width, height) with the browser canvas' ``aspect`` inside ``box`` (--size)."""
    bw, bh = box
    if not (math.isfinite(aspect) and aspect > 0):
        return bw, bh
    if aspect >= bw / bh:
        return bw, max(1, min(bh, round(bw / aspect)))
    return max(1, min(bw, round(bh * aspect))), bh


def focus_distance_at(surface, point) -> float | None:
    """The focus distance (from the rig surface, as ``Player.render(focus=...)`` takes it)
    that puts the focus plane or sphere through ``point``; None when the point is on the
    wrong side of the rig."""
    p = np.asarray(point, np.float64)
    if surface.kind == "plane":
        d = float((surface.origin - p) @ surface.normal)  # the scene lies along -normal
    else:
        r = float(np.linalg.norm(p - surface.center))
        d = surface.radius - r if surface.facing == "in" else r - surface.radius
    return d if math.isfinite(d) and d > 0 else None


def display_image(rgb: np.ndarray, color_space: str, coverage: np.ndarray | None = None) -> np.ndarray:
    """(H, W, 3) uint8 sRGB for the browser; with ``coverage``, pixels the light field does
    not cover are tinted magenta in proportion (the coverage overlay)."""
    a = np.nan_to_num(np.asarray(rgb, np.float32), nan=0.0, posinf=1.0, neginf=0.0)
    if color_space == "linear":
        from lfplay.capture.pack import srgb_encode

        a = srgb_encode(a)
    a = np.clip(a, 0.0, 1.0)
    if coverage is not None:
        c = np.clip(np.nan_to_num(coverage, nan=0.0), 0.0, 1.0)[..., None]
        a = a * c + (1.0 - c) * np.array([1.0, 0.0, 1.0], np.float32) * (0.35 + 0.65 * a.mean(-1, keepdims=True))
    return (a * 255.0 + 0.5).astype(np.uint8)


def ray_depth_at(depth: np.ndarray, coverage: np.ndarray, screen_pos) -> float | None:
    """The rendered depth (distance along the view ray) under a click at ``screen_pos``
    ((x, y) in [0, 1], OpenCV image coordinates), the median of a 5x5 window of covered
    pixels (any coverage above 0: the aperture or a fallback camera saw them); None where
    nothing is covered."""
    h, w = depth.shape
    x = min(max(int(float(screen_pos[0]) * w), 0), w - 1)
    y = min(max(int(float(screen_pos[1]) * h), 0), h - 1)
    d = depth[max(0, y - 2): y + 3, max(0, x - 2): x + 3]
    c = coverage[max(0, y - 2): y + 3, max(0, x - 2): x + 3]
    ok = np.isfinite(d) & (d > 0) & (c > 0)  # coverage 0: filled by extension, no depth of its own
    return float(np.median(d[ok])) if ok.any() else None


class PathRecorder:
    """The flown camera path, as keyframe JSON that ``lfplay play --path`` reads.

    ``add(t, pose)`` keeps at most ``rate`` keyframes per second (the newest pose of each
    interval is kept by ``stop``)."""

    def __init__(self, rate: float = 10.0):
        self.rate = rate
        self.keys: list[tuple[float, Pose]] = []
        self._last: tuple[float, Pose] | None = None

    def add(self, t: float, pose: Pose) -> None:
        self._last = (t, pose)
        if not self.keys or t - self.keys[-1][0] >= 1.0 / self.rate:
            self.keys.append((t, pose))

    def stop(self, t: float | None = None) -> None:
        """Keep the newest pose (at time ``t``, default: when it was added)."""
        if self._last is not None:
            lt, pose = self._last
            t = lt if t is None else max(t, lt)
            if not self.keys or t > self.keys[-1][0] + 1e-6:
                self.keys.append((t, pose))

    def to_json(self) -> dict:
        return {"keyframes": [{"t": round(t, 4), "position": [float(v) for v in p.position],
                               "orientation": [float(v) for v in p.orientation]} for t, p in self.keys]}

    def save_new(self, folder, name: str) -> Path:
        """Write the path as a new file in ``folder`` (an existing folder): ``name``, or
        ``STEM-2.json``, ``STEM-3.json``, ... when that is taken; never replacing a file, never
        outside ``folder`` (``name`` is one plain file name the viewer made)."""
        if not self.keys:
            raise Error("record path: no camera poses recorded")
        import lfplay.validate as V

        V.file_name(name, "record path: file name")
        folder = Path(os.path.realpath(folder))
        tmp = folder / f".{name}.tmp-{os.getpid()}"
        tmp.write_text(json.dumps(self.to_json(), indent=1))
        try:
            stem, suffix = os.path.splitext(name)
            for i in range(1, 1000):
                p = folder / (name if i == 1 else f"{stem}-{i}{suffix}")
                try:
                    os.link(tmp, p)  # atomic, and refused where anything (a file, a link) is there
                    return p
                except FileExistsError:
                    continue
            raise Error(f"record path: {folder} already holds 999 recordings named {stem}*")
        finally:
            tmp.unlink(missing_ok=True)

    def save(self, path) -> Path:
        if not self.keys:
            raise Error("record path: no camera poses recorded")
        p = Path(path)
        p.parent.mkdir(parents=True, exist_ok=True)
        tmp = p.with_name(f".{p.name}.tmp{os.getpid()}")
        tmp.write_text(json.dumps(self.to_json(), indent=1))
        os.replace(tmp, p)
        return p
