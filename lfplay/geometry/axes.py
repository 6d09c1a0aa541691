"""Blender's axes and lfplay's: the one conversion, used when packing a Blender capture.

Blender's world is z-up, lfplay's is y-up; both are right-handed, and both camera frames
are x right, y up, looking down -z, so only the world is rotated::

    lfplay (x, y, z) = Blender (x, z, -y)        (a +90 degree turn about x)

A Blender camera's ``matrix_world`` (``blender_world_from_camera``) therefore becomes the
lfplay pose ``LFPLAY_FROM_BLENDER @ matrix_world`` with no change on the camera side.
``rigs/blender_capture.py`` (which cannot import lfplay) writes Blender-native matrices
and holds the same constant; a test checks that the two agree.
"""

from __future__ import annotations

import numpy as np

from lfplay.errors import Error
from lfplay.geometry.pose import Pose

# (3, 3): lfplay_point = LFPLAY_FROM_BLENDER @ blender_point. A rotation (det +1).
LFPLAY_FROM_BLENDER = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])
BLENDER_FROM_LFPLAY = LFPLAY_FROM_BLENDER.T

AXES = {
    "world": "y_up",
    "source": "blender",
    "lfplay_from_blender": LFPLAY_FROM_BLENDER.tolist(),
    "camera": "x right, y up, looking down -z (Blender and lfplay agree)",
    "note": "lfplay (x, y, z) = Blender (x, z, -y)",
}


def point_from_blender(p) -> np.ndarray:
    """Blender world points (..., 3) -> lfplay world points (..., 3)."""
    return np.asarray(p, np.float64) @ LFPLAY_FROM_BLENDER.T


def point_to_blender(p) -> np.ndarray:
    """lfplay world points (..., 3) -> Blender world points (..., 3)."""
    return np.asarray(p, np.float64) @ BLENDER_FROM_LFPLAY.T


def pose_from_blender(matrix_world, where: str = "matrix_world") -> Pose:
    """lfplay ``world_from_camera`` of a Blender camera's ``matrix_world`` (4, 4).

    Object scale is removed (the nearest rotation is taken); a mirrored matrix is refused.
    """
    try:
        m = np.asarray(matrix_world, np.float64)
    except (TypeError, ValueError):
        raise Error(f"{where}: expected a 4x4 array of numbers") from None
    if m.shape != (4, 4) or not np.all(np.isfinite(m)):
        raise Error(f"{where}: expected a finite 4x4 matrix, got shape {m.shape}")
    out = np.eye(4)
    out[:3, :4] = LFPLAY_FROM_BLENDER @ m[:3, :4]
    try:
        return Pose.from_matrix(out)
    except Error as e:
        raise Error(f"{where}: {e}") from None


def pose_to_blender(pose: Pose) -> np.ndarray:
    """Blender ``matrix_world`` (4, 4) of an lfplay ``world_from_camera`` pose."""
    m = np.eye(4)
    m[:3, :4] = BLENDER_FROM_LFPLAY @ pose.matrix()[:3, :4]
    return m
