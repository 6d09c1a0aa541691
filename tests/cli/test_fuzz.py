"""Fuzz the manifest reader and the camera-path / head-trace parsers: only
``lfplay.Error`` escapes, never another exception."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest
import synthetic
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from lfplay import Error
from lfplay.asset.reader import read_asset
from lfplay.asset.writer import AssetWriter
from lfplay.geometry.rig import load_rig

RIG = {"kind": "planar", "nx": 2, "ny": 2, "spacing": [0.1, 0.1], "resolution": [8, 8], "fov_y_deg": 40.0,
       "position": [0, 0, 2], "look_at": [0, 0, 0]}
SETTINGS = settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture,
                                                                             HealthCheck.too_slow])

json_values = st.recursive(
    st.none() | st.booleans() | st.integers(-2**40, 2**40) | st.floats(allow_nan=True, allow_infinity=True)
    | st.text(max_size=12) | st.sampled_from(["../../etc/passwd", "/etc/passwd", "frames/color_000000.png", "", "plane",
                                              "sphere", "z", "exr", "png", "video", "srgb"]),
    lambda c: st.lists(c, max_size=5) | st.dictionaries(st.text(max_size=8), c, max_size=4),
    max_leaves=12,
)


@pytest.fixture(scope="module")
def good(tmp_path_factory):
    rig = load_rig(RIG)
    out = tmp_path_factory.mktemp("fuzz") / "a.lf"
    with AssetWriter(out, rig.cameras, rig.surface, rig_spec=rig.spec, fps=10.0) as wr:
        wr.add_frame(*synthetic.capture(rig))
    return out


def _paths(node, prefix=()):
    yield prefix
    if isinstance(node, dict):
        for k, v in node.items():
            yield from _paths(v, prefix + (k,))
    elif isinstance(node, list):
        for i, v in enumerate(node):
            yield from _paths(v, prefix + (i,))


def _mutate(m, path, op, value):
    if not path:
        return value
    d = m
    for k in path[:-1]:
        d = d[k]
    if op == "delete":
        if isinstance(d, dict):
            del d[path[-1]]
        else:
            d.pop(path[-1])
    else:
        d[path[-1]] = value
    return m


@SETTINGS
@given(data=st.data())
def test_manifest_mutations_raise_only_error(good, tmp_path_factory, data):
    base = json.loads((good / "lightfield.json").read_text())
    paths = list(_paths(base))
    m = json.loads(json.dumps(base))
    for _ in range(data.draw(st.integers(1, 3))):
        paths = list(_paths(m)) if isinstance(m, (dict, list)) else [()]
        path = data.draw(st.sampled_from(paths))
        op = data.draw(st.sampled_from(["set", "delete"])) if path else "set"
        m = _mutate(m, path, op, data.draw(json_values))
    d = tmp_path_factory.mktemp("m")
    shutil.copytree(good, d / "a.lf")
    (d / "a.lf" / "lightfield.json").write_text(json.dumps(m))
    try:
        a = read_asset(d / "a.lf")
    except Error:
        return
    try:  # a manifest that validates must decode or fail with Error
        a.load_color(0)
        a.load_depth(0)
    except Error:
        pass


@SETTINGS
@given(text=st.text(max_size=200) | st.binary(max_size=200).map(lambda b: b.decode("latin-1")))
def test_manifest_text_raises_only_error(good, tmp_path_factory, text):
    d = tmp_path_factory.mktemp("t")
    shutil.copytree(good, d / "a.lf")
    (d / "a.lf" / "lightfield.json").write_text(text, encoding="utf-8", errors="surrogateescape")
    with pytest.raises(Error):
        read_asset(d / "a.lf")


paths_mod = pytest.importorskip("lfplay.geometry.paths", reason="lfplay/paths.py (camera paths, head traces) not present")

keyframe = st.fixed_dictionaries({}, optional={
    "t": json_values | st.floats(-10, 10), "time": json_values | st.floats(-10, 10),
    "position": json_values | st.lists(st.floats(-5, 5), min_size=3, max_size=3),
    "orientation": json_values | st.lists(st.floats(-1, 1), min_size=4, max_size=4),
    "look_at": json_values | st.lists(st.floats(-5, 5), min_size=3, max_size=3),
})


@SETTINGS
@given(doc=json_values | st.fixed_dictionaries({"keyframes": st.lists(keyframe, max_size=4)}) | st.lists(keyframe, max_size=4))
def test_camera_path_json_raises_only_error(doc):
    try:
        p = paths_mod.path_from_json(doc, "fuzz.json")
    except Error:
        return
    for t in (p.start, p.end, 0.5 * (p.start + p.end), -1e9, 1e9):
        try:
            pose = p.pose_at(t)
        except Error:
            continue
        assert np.isfinite(pose.position).all() and np.isfinite(pose.orientation).all()


csv_cell = st.sampled_from(["0", "1", "-1", "0.5", "nan", "inf", "", "x", "1e308", "1e-300"]) | st.floats().map(str)


@SETTINGS
@given(header=st.sampled_from(["t,x,y,z,qw,qx,qy,qz", "time,px,py,pz,qw,qx,qy,qz", "", "t,x,y", "a,b,c"]),
       rows=st.lists(st.lists(csv_cell, min_size=0, max_size=9), max_size=5), raw=st.text(max_size=60))
def test_head_trace_csv_raises_only_error(header, rows, raw):
    for text in (header + "\n" + "\n".join(",".join(r) for r in rows), raw):
        try:
            p = paths_mod.trace_from_csv(text, "fuzz.csv")
        except Error:
            continue
        pose = p.pose_at(p.start)
        assert np.isfinite(pose.position).all()
