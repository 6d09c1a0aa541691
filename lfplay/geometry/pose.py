"""Rigid poses: position + unit quaternion (w, x, y, z), ``world_from_camera``.

Camera axes follow OpenGL and Blender: x right, y up, the camera looks down -z.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from lfplay.errors import Error


def _finite_vec(name: str, value, n: int) -> np.ndarray:
    try:
        arr = np.asarray(value, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError):
        raise Error(f"{name}: expected {n} numbers, got {value!r}") from None
    if arr.shape != (n,):
        raise Error(f"{name}: expected {n} numbers, got {arr.size}")
    if not np.all(np.isfinite(arr)):
        raise Error(f"{name}: expected finite numbers, got {arr.tolist()}")
    return arr


def quat_normalize(q, name: str = "orientation") -> np.ndarray:
    """Normalise a quaternion (w, x, y, z); rejects zero length and non-finite values."""
    q = _finite_vec(name, q, 4)
    big = float(np.max(np.abs(q)))
    if not big > 0:
        raise Error(f"{name}: quaternion has zero length")
    q = q / big  # first to the largest component: the norm of (1e308, ...) would overflow to inf
    n = float(np.linalg.norm(q))
    if not n > 1e-12 or big < 1e-300:
        raise Error(f"{name}: quaternion has zero length")
    q = q / n
    # One sign for each rotation, so that equal rotations compare equal.
    if q[0] < 0.0:
        q = -q
    return q


def quat_to_matrix(q: np.ndarray) -> np.ndarray:
    """Rotation matrix (3, 3) of a unit quaternion (w, x, y, z)."""
    w, x, y, z = q
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ],
        dtype=np.float64,
    )


def matrix_to_quat(m: np.ndarray) -> np.ndarray:
    """Unit quaternion (w, x, y, z) of a rotation matrix (3, 3) (Shepperd's method)."""
    m = np.asarray(m, dtype=np.float64)
    tr = m[0, 0] + m[1, 1] + m[2, 2]
    if tr > 0:
        s = math.sqrt(tr + 1.0) * 2
        q = [0.25 * s, (m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s]
    elif m[0, 0] > m[1, 1] and m[0, 0] > m[2, 2]:
        s = math.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2]) * 2
        q = [(m[2, 1] - m[1, 2]) / s, 0.25 * s, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s]
    elif m[1, 1] > m[2, 2]:
        s = math.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2]) * 2
        q = [(m[0, 2] - m[2, 0]) / s, (m[0, 1] + m[1, 0]) / s, 0.25 * s, (m[1, 2] + m[2, 1]) / s]
    else:
        s = math.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1]) * 2
        q = [(m[1, 0] - m[0, 1]) / s, (m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, 0.25 * s]
    return quat_normalize(q)


def quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product a * b of quaternions (w, x, y, z)."""
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return np.array(
        [
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ]
    )


def slerp_quat(a: np.ndarray, b: np.ndarray, u: float) -> np.ndarray:
    """Spherical linear interpolation between unit quaternions, shortest arc."""
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    d = float(np.dot(a, b))
    if d < 0.0:
        b, d = -b, -d
    if d > 0.9995:  # nearly equal: lerp is exact to float precision and avoids 0/0
        q = a + u * (b - a)
    else:
        th = math.acos(min(1.0, d))
        s = math.sin(th)
        q = (math.sin((1 - u) * th) / s) * a + (math.sin(u * th) / s) * b
    return q / np.linalg.norm(q)


@dataclass(frozen=True, init=False)
class Pose:
    """A rigid ``world_from_camera`` transform.

    Attributes:
        position: (3,) float64, the camera centre in world coordinates.
        orientation: (4,) float64 unit quaternion (w, x, y, z), camera axes to world axes.
    """

    position: np.ndarray
    orientation: np.ndarray

    def __init__(self, position=(0.0, 0.0, 0.0), orientation=(1.0, 0.0, 0.0, 0.0)):
        p = _finite_vec("pose position", position, 3)
        q = quat_normalize(orientation, "pose orientation")
        p.setflags(write=False)
        q.setflags(write=False)
        object.__setattr__(self, "position", p)
        object.__setattr__(self, "orientation", q)

    # --- constructors -----------------------------------------------------------------
    @classmethod
    def look_at(cls, eye, target, up=(0.0, 1.0, 0.0)) -> "Pose":
        """A camera at ``eye`` looking at ``target`` with ``up`` as near to its y axis as possible.

        When ``up`` is parallel to the view direction, another up is chosen (world z, then x),
        so the result is always a valid rotation.
        """
        eye = _finite_vec("look_at eye", eye, 3)
        target = _finite_vec("look_at target", target, 3)
        up = _finite_vec("look_at up", up, 3)
        fwd = target - eye
        n = np.linalg.norm(fwd)
        if not n > 1e-12 * max(1.0, np.abs(eye).max()):
            raise Error("look_at: eye and target are the same point")
        fwd = fwd / n
        z = -fwd
        for cand in (up, np.array([0.0, 0.0, 1.0]), np.array([1.0, 0.0, 0.0])):
            cn = np.linalg.norm(cand)
            if cn == 0:
                continue
            x = np.cross(cand / cn, z)
            xn = np.linalg.norm(x)
            if xn > 1e-6:
                break
        x = x / xn
        y = np.cross(z, x)
        return cls(eye, matrix_to_quat(np.stack([x, y, z], axis=1)))

    @classmethod
    def from_matrix(cls, m) -> "Pose":
        """From a 4x4 (or 3x4) ``world_from_camera`` matrix in OpenGL camera axes.

        The rotation part is orthonormalised (nearest rotation), so slightly
        non-orthogonal matrices from files are accepted.
        """
        try:
            m = np.asarray(m, dtype=np.float64)
        except (TypeError, ValueError):
            raise Error("pose matrix: expected a 4x4 array of numbers") from None
        if m.shape not in ((4, 4), (3, 4)):
            raise Error(f"pose matrix: expected shape (4, 4) or (3, 4), got {m.shape}")
        if not np.all(np.isfinite(m)):
            raise Error("pose matrix: contains NaN or Inf")
        r = m[:3, :3]
        u, s, vt = np.linalg.svd(r)
        if s.min() < 1e-9 * max(s.max(), 1e-300):
            raise Error("pose matrix: rotation part is singular")
        r = u @ vt
        if np.linalg.det(r) < 0:
            raise Error("pose matrix: rotation part is a reflection (determinant < 0)")
        return cls(m[:3, 3], matrix_to_quat(r))

    # --- accessors --------------------------------------------------------------------
    @property
    def rotation(self) -> np.ndarray:
        """(3, 3) rotation matrix ``world_from_camera``."""
        return quat_to_matrix(self.orientation)

    def matrix(self) -> np.ndarray:
        """(4, 4) ``world_from_camera`` matrix."""
        m = np.eye(4)
        m[:3, :3] = self.rotation
        m[:3, 3] = self.position
        return m

    @property
    def forward(self) -> np.ndarray:
        """(3,) unit view direction in world space (the camera's -z axis)."""
        return -self.rotation[:, 2]

    @property
    def right(self) -> np.ndarray:
        return self.rotation[:, 0]

    @property
    def up(self) -> np.ndarray:
        return self.rotation[:, 1]

    # --- algebra ----------------------------------------------------------------------
    def __matmul__(self, other: "Pose") -> "Pose":
        """Composition: ``(a @ b)`` maps b's frame through a, like matrices."""
        if not isinstance(other, Pose):
            return NotImplemented
        return Pose(
            self.position + self.rotation @ other.position,
            quat_mul(self.orientation, other.orientation),
        )

    def inverse(self) -> "Pose":
        r = self.rotation
        q = self.orientation * np.array([1.0, -1.0, -1.0, -1.0])
        return Pose(-(r.T @ self.position), q)

    def transform_point(self, p) -> np.ndarray:
        return self.rotation @ np.asarray(p, dtype=np.float64) + self.position

    def slerp(self, other: "Pose", u: float) -> "Pose":
        """Interpolate: position linearly, orientation by slerp; u in [0, 1]."""
        return Pose(
            (1 - u) * self.position + u * other.position,
            slerp_quat(self.orientation, other.orientation, u),
        )

    def translated(self, offset_camera) -> "Pose":
        """This pose moved by ``offset_camera`` (3,), given in the camera's own axes."""
        return Pose(self.position + self.rotation @ np.asarray(offset_camera, float), self.orientation)

    def __eq__(self, other):
        if not isinstance(other, Pose):
            return NotImplemented
        return bool(np.array_equal(self.position, other.position) and np.array_equal(self.orientation, other.orientation))

    def __hash__(self):
        return hash((self.position.tobytes(), self.orientation.tobytes()))

    def __repr__(self):
        p = ", ".join(f"{v:.6g}" for v in self.position)
        q = ", ".join(f"{v:.6g}" for v in self.orientation)
        return f"Pose(({p}), ({q}))"

    def to_json(self) -> dict:
        return {"position": [float(v) for v in self.position], "orientation": [float(v) for v in self.orientation]}


@dataclass(frozen=True)
class StereoRig:
    """Two eyes on a head: each offset by half the IPD along the head's x axis.

    Attributes:
        ipd: interpupillary distance in world units (metres), > 0.
    """

    ipd: float = 0.063

    def __post_init__(self):
        ok = isinstance(self.ipd, (int, float, np.integer, np.floating)) and not isinstance(self.ipd, bool)
        if not (ok and math.isfinite(self.ipd) and self.ipd > 0):
            raise Error(f"ipd: expected a positive finite distance, got {self.ipd!r}")

    def eyes(self, head: Pose) -> tuple[Pose, Pose]:
        """(left, right) eye poses ``world_from_eye`` for a ``world_from_head`` pose."""
        h = 0.5 * self.ipd
        return head.translated((-h, 0.0, 0.0)), head.translated((h, 0.0, 0.0))
