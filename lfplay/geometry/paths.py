"""Camera paths for playback: keyframe JSON and recorded head traces (CSV).

Keyframe JSON::

    {"keyframes": [
        {"t": 0.0, "position": [x, y, z], "look_at": [x, y, z], "up": [0, 1, 0]},
        {"t": 1.0, "position": [x, y, z], "orientation": [qw, qx, qy, qz]}]}

Each keyframe has a time ``t`` (seconds, strictly increasing), a ``position`` and either a
``look_at`` target (with an optional ``up``; default the ``up`` the loader is given, which the
CLI sets to the asset's ``player.up``, else +y) or an ``orientation`` quaternion
(w, x, y, z, ``world_from_camera``). Positions are interpolated with a centripetal
Catmull-Rom spline through the keyframes (smooth, no overshoot or cusps on uneven spacing),
orientations with slerp between neighbouring keyframes.

Head trace CSV: one sample per line, ``t, x, y, z, qw, qx, qy, qz`` (an optional header
line, ``#`` comments). Traces are dense, so they are interpolated linearly (position) and
by slerp (orientation) between samples.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

import lfplay.validate as V
from lfplay import limits
from lfplay.errors import Error
from lfplay.geometry.pose import Pose, slerp_quat


def _catmull_rom(p0, p1, p2, p3, u: float, alpha: float = 0.5) -> np.ndarray:
    """Centripetal (alpha = 0.5) Catmull-Rom between p1 and p2 at u in [0, 1] (Barry-Goldman)."""

    def knot(a, b):
        return max(float(np.linalg.norm(b - a)) ** alpha, 1e-9)

    t0 = 0.0
    t1 = t0 + knot(p0, p1)
    t2 = t1 + knot(p1, p2)
    t3 = t2 + knot(p2, p3)
    if np.linalg.norm(p2 - p1) < 1e-12:
        return p1.copy()
    t = t1 + u * (t2 - t1)
    a1 = (t1 - t) / (t1 - t0) * p0 + (t - t0) / (t1 - t0) * p1
    a2 = (t2 - t) / (t2 - t1) * p1 + (t - t1) / (t2 - t1) * p2
    a3 = (t3 - t) / (t3 - t2) * p2 + (t - t2) / (t3 - t2) * p3
    b1 = (t2 - t) / (t2 - t0) * a1 + (t - t0) / (t2 - t0) * a2
    b2 = (t3 - t) / (t3 - t1) * a2 + (t - t1) / (t3 - t1) * a3
    return (t2 - t) / (t2 - t1) * b1 + (t - t1) / (t2 - t1) * b2


@dataclass
class CameraPath:
    """A timed camera path.

    Attributes:
        times: (N,) float64 strictly increasing key times in seconds.
        poses: N ``world_from_camera`` poses.
        spline: True for keyframes (centripetal Catmull-Rom positions), False for traces (linear).
        source: where it came from (file name), for messages.
    """

    times: np.ndarray
    poses: list[Pose]
    spline: bool = True
    source: str = "path"

    def __post_init__(self):
        self.times = np.asarray(self.times, dtype=np.float64).reshape(-1)
        if len(self.times) == 0 or len(self.times) != len(self.poses):
            raise Error(f"{self.source}: expected at least one keyframe with a time and a pose")
        if not np.all(np.isfinite(self.times)):
            raise Error(f"{self.source}: keyframe times must be finite")
        bad = np.nonzero(np.diff(self.times) <= 0)[0]
        if bad.size:
            i = int(bad[0]) + 1
            raise Error(f"{self.source}: keyframe {i}: time {self.times[i]:g} is not after the previous one "
                        f"({self.times[i - 1]:g}); times must increase")
        self._pos = np.array([p.position for p in self.poses])

    @property
    def start(self) -> float:
        return float(self.times[0])

    @property
    def end(self) -> float:
        return float(self.times[-1])

    @property
    def duration(self) -> float:
        return self.end - self.start

    def pose_at(self, t: float) -> Pose:
        """The pose at time ``t`` (clamped to the path's time span)."""
        t = float(t)
        if not math.isfinite(t):
            raise Error(f"{self.source}: time must be finite, got {t!r}")
        n = len(self.times)
        if n == 1 or t <= self.times[0]:
            return self.poses[0]
        if t >= self.times[-1]:
            return self.poses[-1]
        i = int(np.searchsorted(self.times, t, side="right")) - 1
        i = min(max(i, 0), n - 2)
        u = (t - self.times[i]) / (self.times[i + 1] - self.times[i])
        q = slerp_quat(self.poses[i].orientation, self.poses[i + 1].orientation, u)
        p1, p2 = self._pos[i], self._pos[i + 1]
        if self.spline and n > 2:
            # phantom end points by reflection keep the end segments natural
            p0 = self._pos[i - 1] if i > 0 else 2 * p1 - p2
            p3 = self._pos[i + 2] if i + 2 < n else 2 * p2 - p1
            p = _catmull_rom(p0, p1, p2, p3, u)
        else:
            p = (1 - u) * p1 + u * p2
        return Pose(p, q)

    def sample_times(self, fps: float) -> np.ndarray:
        """Frame times from start to end inclusive at ``fps`` (at least one)."""
        if isinstance(fps, bool) or not (isinstance(fps, (int, float)) and math.isfinite(fps) and fps > 0):
            raise Error(f"fps: expected a positive frame rate, got {fps!r}")
        limits.check("frames", self.duration * fps + 1,
                     f"{self.source}: frames to render ({self.duration:g} s x {fps:g} fps)")
        n = int(math.floor(self.duration * fps + 1e-9)) + 1
        return self.start + np.arange(n) / float(fps)


def _vec(kf: dict, key: str, n: int, where: str) -> np.ndarray:
    v = kf[key]
    if not isinstance(v, (list, tuple)) or len(v) != n or not all(
        isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x) for x in v
    ):
        raise Error(f"{where}.{key}: expected {n} finite numbers, got {v!r}")
    return np.asarray(v, dtype=np.float64)


def path_from_json(data, source: str = "path", up=None) -> CameraPath:
    """A keyframe path from its parsed JSON (see the module docstring); ``up`` as in :func:`load_path`."""
    default_up = (0.0, 1.0, 0.0) if up is None else tuple(float(v) for v in np.asarray(up, np.float64).reshape(3))
    if not isinstance(data, dict) or "keyframes" not in data:
        raise Error(f"{source}: expected a JSON object with a 'keyframes' list")
    kfs = data["keyframes"]
    if not isinstance(kfs, list) or not kfs:
        raise Error(f"{source}.keyframes: expected a non-empty list of keyframes")
    limits.check("keyframes", len(kfs), f"{source}.keyframes: keyframe count")
    times, poses = [], []
    for i, kf in enumerate(kfs):
        where = f"{source}.keyframes[{i}]"
        if not isinstance(kf, dict):
            raise Error(f"{where}: expected an object, got {type(kf).__name__}")
        if "t" not in kf:
            raise Error(f"{where}: missing field 't' (time in seconds)")
        t = kf["t"]
        if isinstance(t, bool) or not isinstance(t, (int, float)) or not math.isfinite(t):
            raise Error(f"{where}.t: expected a finite number, got {t!r}")
        if "position" not in kf:
            raise Error(f"{where}: missing field 'position'")
        pos = _vec(kf, "position", 3, where)
        has_la, has_q = "look_at" in kf, "orientation" in kf
        if has_la == has_q:
            raise Error(f"{where}: expected exactly one of 'look_at' or 'orientation'")
        try:
            if has_q:
                pose = Pose(pos, _vec(kf, "orientation", 4, where))
            else:
                up = _vec(kf, "up", 3, where) if "up" in kf else default_up
                pose = Pose.look_at(pos, _vec(kf, "look_at", 3, where), up)
        except Error as e:
            if str(e).startswith(where):
                raise
            raise Error(f"{where}: {e}") from None
        times.append(float(t))
        poses.append(pose)
    return CameraPath(np.array(times), poses, spline=True, source=source)


def trace_from_csv(text: str, source: str = "trace") -> CameraPath:
    """A head trace from CSV text: ``t, x, y, z, qw, qx, qy, qz`` per line."""
    limits.check("file_bytes", len(text), f"{source}: text size")
    limits.check("trace_samples", text.count("\n") + 1, f"{source}: lines (one sample per line)")
    times, poses = [], []
    first = True
    for ln, line in enumerate(text.splitlines(), 1):
        s = line.strip()
        if not s or s.startswith("#"):
            continue
        header_ok, first = first, False
        parts = [p.strip() for p in s.replace(";", ",").split(",")]
        try:
            vals = [float(p) for p in parts]
        except ValueError:
            if header_ok:
                continue  # a header line (the first line that is not a comment)
            raise Error(f"{source}: line {ln}: expected 8 numbers (t, x, y, z, qw, qx, qy, qz), got {s!r}") from None
        if len(vals) != 8:
            raise Error(f"{source}: line {ln}: expected 8 numbers (t, x, y, z, qw, qx, qy, qz), got {len(vals)}")
        try:
            poses.append(Pose(vals[1:4], vals[4:8]))
        except Error as e:
            raise Error(f"{source}: line {ln}: {e}") from None
        times.append(vals[0])
    if not times:
        raise Error(f"{source}: no samples (expected lines of t, x, y, z, qw, qx, qy, qz)")
    return CameraPath(np.array(times), poses, spline=False, source=source)


def load_path(path, up=None) -> CameraPath:
    """A camera path from a keyframe ``.json`` file or a head-trace ``.csv`` file.

    ``up``: the world up of ``look_at`` keyframes that give none (pass the asset's
    ``player.up``); default +y."""
    p = Path(path)
    if not p.is_file():
        raise Error(f"{p}: camera path file not found")
    # size (and JSON nesting) checked against lfplay.limits before the text is parsed
    text = V.read_text(p, str(p), kind="CSV" if p.suffix.lower() == ".csv" else "JSON")
    if p.suffix.lower() == ".csv":
        return trace_from_csv(text, str(p))
    return path_from_json(V.parse_json(text, str(p)), str(p), up)
