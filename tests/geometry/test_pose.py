"""Pose algebra: look_at, matrices, composition, inversion, slerp, stereo."""

import numpy as np
import pytest

import lfplay
from lfplay.geometry.pose import Pose, StereoRig


def test_look_at_points_the_camera_at_the_target():
    p = Pose.look_at((1, 2, 3), (0, 0, 0))
    fwd = -np.array([1, 2, 3]) / np.linalg.norm([1, 2, 3])
    assert np.allclose(p.forward, fwd)
    assert abs(np.dot(p.up, [0, 1, 0])) > 0.5
    assert np.allclose(p.rotation @ p.rotation.T, np.eye(3), atol=1e-12)


@pytest.mark.parametrize("eye,target", [((0, 5, 0), (0, 0, 0)), ((0, -5, 0), (0, 0, 0)), ((0, 1e-9, 0), (0, 0, 0))])
def test_look_at_copes_with_up_parallel_to_view(eye, target):
    p = Pose.look_at(eye, target, up=(0, 1, 0))
    assert np.all(np.isfinite(p.rotation))
    assert np.allclose(p.forward, -np.sign(eye[1]) * np.array([0, 1, 0]), atol=1e-9)
    assert np.isclose(np.linalg.det(p.rotation), 1.0)


def test_matrix_round_trip_and_orthonormalisation(rng):
    for _ in range(20):
        q = rng.normal(size=4)
        p = Pose(rng.normal(size=3), q)
        m = p.matrix()
        assert Pose.from_matrix(m).orientation == pytest.approx(p.orientation, abs=1e-12)
        noisy = m.copy()
        noisy[:3, :3] += 1e-6 * rng.normal(size=(3, 3))
        assert np.allclose(Pose.from_matrix(noisy).rotation, p.rotation, atol=1e-5)


def test_from_matrix_rejects_bad_matrices():
    with pytest.raises(lfplay.Error, match="shape"):
        Pose.from_matrix(np.eye(3))
    m = np.eye(4)
    m[0, 0] = -1
    with pytest.raises(lfplay.Error, match="reflection"):
        Pose.from_matrix(m)
    m = np.eye(4)
    m[1, 1] = np.nan
    with pytest.raises(lfplay.Error, match="NaN"):
        Pose.from_matrix(m)


def test_composition_and_inverse(rng):
    a = Pose(rng.normal(size=3), rng.normal(size=4))
    b = Pose(rng.normal(size=3), rng.normal(size=4))
    assert np.allclose((a @ b).matrix(), a.matrix() @ b.matrix(), atol=1e-12)
    ident = a @ a.inverse()
    assert np.allclose(ident.matrix(), np.eye(4), atol=1e-12)


def test_not_quite_unit_quaternions_are_normalised():
    p = Pose((0, 0, 0), (1.0000003, 0.0, 0.0, 0.0))
    assert np.linalg.norm(p.orientation) == pytest.approx(1.0, abs=1e-15)
    assert np.allclose(p.rotation, np.eye(3))


def test_slerp_end_points_and_midpoint():
    a = Pose((0, 0, 0), (1, 0, 0, 0))
    b = Pose((2, 0, 0), (np.cos(np.pi / 4), 0, np.sin(np.pi / 4), 0))  # 90 degrees about y
    m = a.slerp(b, 0.5)
    assert np.allclose(m.position, (1, 0, 0))
    ang = 2 * np.degrees(np.arccos(m.orientation[0]))
    assert ang == pytest.approx(45.0)
    assert a.slerp(b, 0.0) == a


def test_stereo_eyes_are_ipd_apart_along_head_x():
    head = Pose.look_at((0, 1, 2), (0, 1, 0))
    left, right = StereoRig(0.064).eyes(head)
    assert np.linalg.norm(right.position - left.position) == pytest.approx(0.064)
    assert np.allclose((right.position - left.position) / 0.064, head.right)
    with pytest.raises(lfplay.Error, match="ipd"):
        StereoRig(-0.01)
