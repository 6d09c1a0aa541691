"""Camera paths (keyframe JSON, head-trace CSV) and the Pose algebra they rely on."""

import json
import math

import numpy as np
import pytest

from lfplay import Error, Pose
from lfplay.geometry.paths import CameraPath, load_path, path_from_json


def _kf(t, pos, **kw):
    return {"t": t, "position": list(pos), **kw}


def test_keyframes_are_interpolated_exactly_at_their_times():
    data = {"keyframes": [
        _kf(0.0, (0, 0, 2), look_at=[0, 0, 0]),
        _kf(1.0, (1, 0, 2), look_at=[0, 0, 0]),
        _kf(2.5, (1, 1, 1), orientation=[0.9238795, 0, 0.3826834, 0]),
        _kf(3.0, (0, 1, 1), orientation=[1, 0, 0, 0], up=[0, 1, 0]) | {},
    ]}
    data["keyframes"][3].pop("up")
    path = path_from_json(data)
    for kf, pose in zip(data["keyframes"], path.poses):
        p = path.pose_at(kf["t"])
        np.testing.assert_allclose(p.position, kf["position"], atol=1e-12)
        np.testing.assert_allclose(p.orientation, pose.orientation, atol=1e-12)
    # clamped outside the span
    assert path.pose_at(-1.0) == path.poses[0] and path.pose_at(9.0) == path.poses[-1]
    assert path.duration == 3.0


def test_spline_is_smooth_and_does_not_overshoot_collinear_keys():
    # uneven spacing on a line: centripetal Catmull-Rom stays on the segment, monotone
    xs = [0.0, 0.1, 1.0, 1.05, 3.0]
    path = path_from_json({"keyframes": [_kf(i, (x, 0, 0), orientation=[1, 0, 0, 0]) for i, x in enumerate(xs)]})
    ts = np.linspace(0, 4, 801)
    px = np.array([path.pose_at(t).position for t in ts])
    assert np.allclose(px[:, 1:], 0, atol=1e-12)
    assert np.all(np.diff(px[:, 0]) >= -1e-12), "overshoot: position went backwards"
    # C1 through an interior key of a curved path: left and right velocities agree
    curve = path_from_json({"keyframes": [_kf(i, (math.cos(i), math.sin(i), 0.1 * i), look_at=[0, 0, -5])
                                          for i in range(5)]})
    h = 1e-5
    for k in (1, 2, 3):
        vl = (curve.pose_at(k).position - curve.pose_at(k - h).position) / h
        vr = (curve.pose_at(k + h).position - curve.pose_at(k).position) / h
        np.testing.assert_allclose(vl, vr, rtol=0.05, atol=0.05)


def test_orientation_is_slerped():
    q1 = [math.cos(math.radians(45)), 0, math.sin(math.radians(45)), 0]  # 90 deg about y
    path = path_from_json({"keyframes": [_kf(0, (0, 0, 0), orientation=[1, 0, 0, 0]), _kf(2, (0, 0, 0), orientation=q1)]})
    mid = path.pose_at(1.0)
    expect = [math.cos(math.radians(22.5)), 0, math.sin(math.radians(22.5)), 0]
    np.testing.assert_allclose(mid.orientation, expect, atol=1e-9)
    # look_at keys: the forward axis points at the target
    p = path_from_json({"keyframes": [_kf(0, (1, 2, 3), look_at=[1, 2, 0])]}).pose_at(0)
    np.testing.assert_allclose(p.forward, [0, 0, -1], atol=1e-12)


def test_head_trace_csv(tmp_path):
    f = tmp_path / "trace.csv"
    f.write_text("t,x,y,z,qw,qx,qy,qz\n# a comment\n0,0,0,0,1,0,0,0\n0.5,1,0,0,1,0,0,0\n1.0,1,1,0,0.7071068,0,0.7071068,0\n")
    path = load_path(f)
    assert not path.spline and len(path.times) == 3
    np.testing.assert_allclose(path.pose_at(0.25).position, [0.5, 0, 0], atol=1e-12)  # linear between samples
    np.testing.assert_allclose(path.pose_at(0.75).position, [1, 0.5, 0], atol=1e-12)
    np.testing.assert_allclose(path.sample_times(4), [0, 0.25, 0.5, 0.75, 1.0])


@pytest.mark.parametrize("text,match", [
    ("0,0,0,0,1,0,0,0\n0,1,0,0,1,0,0,0\n", "not after"),
    ("0,0,0,0,1,0,0,0\n1,1,0,0,1,0,0\n", "line 2"),
    ("0,0,0,0,0,0,0,0\n", "line 1"),
    ("t,x\n", "no samples"),
    ("0,0,0,0,1,0,0,0\nfoo,1,0,0,1,0,0,0\n", "line 2"),
])
def test_bad_trace_is_an_error_naming_the_line(tmp_path, text, match):
    f = tmp_path / "bad.csv"
    f.write_text(text)
    with pytest.raises(Error, match=match) as e:
        load_path(f)
    assert "bad.csv" in str(e.value)


@pytest.mark.parametrize("data,match", [
    ({}, "keyframes"),
    ({"keyframes": []}, "non-empty"),
    ({"keyframes": [{"position": [0, 0, 0], "look_at": [0, 0, -1]}]}, r"keyframes\[0\].*'t'"),
    ({"keyframes": [{"t": 0, "look_at": [0, 0, -1]}]}, "position"),
    ({"keyframes": [{"t": 0, "position": [0, 0], "look_at": [0, 0, -1]}]}, "position"),
    ({"keyframes": [{"t": 0, "position": [0, 0, 0]}]}, "exactly one"),
    ({"keyframes": [{"t": 0, "position": [0, 0, 0], "look_at": [0, 0, -1], "orientation": [1, 0, 0, 0]}]}, "exactly one"),
    ({"keyframes": [{"t": 0, "position": [0, 0, 0], "look_at": [0, 0, 0]}]}, r"keyframes\[0\]"),
    ({"keyframes": [{"t": 0, "position": [0, 0, 0], "orientation": [0, 0, 0, 0]}]}, "zero length"),
    ({"keyframes": [{"t": 1, "position": [0, 0, 0], "orientation": [1, 0, 0, 0]},
                    {"t": 0.5, "position": [0, 0, 0], "orientation": [1, 0, 0, 0]}]}, "keyframe 1"),
    ({"keyframes": [{"t": "0", "position": [0, 0, 0], "orientation": [1, 0, 0, 0]}]}, r"\.t"),
])
def test_bad_keyframes_are_errors(tmp_path, data, match):
    f = tmp_path / "p.json"
    f.write_text(json.dumps(data))
    with pytest.raises(Error, match=match):
        load_path(f)


def test_bad_files(tmp_path):
    with pytest.raises(Error, match="not found"):
        load_path(tmp_path / "none.json")
    f = tmp_path / "p.json"
    f.write_text("{not json")
    with pytest.raises(Error, match="invalid JSON"):
        load_path(f)
    with pytest.raises(Error, match="fps"):
        path_from_json({"keyframes": [_kf(0, (0, 0, 0), orientation=[1, 0, 0, 0])]}).sample_times(0)


def test_pose_algebra():
    rng = np.random.default_rng(3)
    for _ in range(20):
        a = Pose(rng.normal(size=3), rng.normal(size=4))
        b = Pose(rng.normal(size=3), rng.normal(size=4))
        ident = a @ a.inverse()
        np.testing.assert_allclose(ident.position, 0, atol=1e-12)
        np.testing.assert_allclose(ident.orientation, [1, 0, 0, 0], atol=1e-12)
        np.testing.assert_allclose((a @ b).matrix(), a.matrix() @ b.matrix(), atol=1e-12)
        p = rng.normal(size=3)
        np.testing.assert_allclose(a.inverse().transform_point(a.transform_point(p)), p, atol=1e-12)
        assert a.slerp(b, 0.0) == a or np.allclose(a.slerp(b, 0).matrix(), a.matrix())
        np.testing.assert_allclose(a.slerp(b, 1.0).matrix(), b.matrix(), atol=1e-9)


def test_single_keyframe_path():
    path = CameraPath(np.array([0.0]), [Pose((1, 2, 3))])
    assert path.pose_at(5) == Pose((1, 2, 3))
    assert len(path.sample_times(30)) == 1
