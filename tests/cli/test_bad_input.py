"""Bad input loses nothing: manifest, files, API arguments, interrupted writes.

Every case raises ``lfplay.Error`` naming the field or file, before any decode (manifest) or
before any kernel runs (API); a writer killed halfway leaves the previous asset intact.
"""

from __future__ import annotations

import json
import math
import os
import shutil
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
import synthetic

import lfplay
from lfplay import Error
from lfplay.asset.reader import read_asset
from lfplay.asset.writer import AssetWriter
from lfplay.geometry.pose import Pose
from lfplay.geometry.rig import load_rig

RIG = {"kind": "planar", "nx": 2, "ny": 2, "spacing": [0.1, 0.1], "resolution": [8, 8], "fov_y_deg": 40.0,
       "position": [0, 0, 2], "look_at": [0, 0, 0]}


def write_small(out, frames=1, enc="png", shift=0.0):
    rig = load_rig(RIG)
    with AssetWriter(out, rig.cameras, rig.surface, rig_spec=rig.spec, fps=10.0, color_encoding=enc) as wr:
        for f in range(frames):
            m = np.eye(4)
            m[0, 3] = shift + 0.01 * f
            wr.add_frame(*synthetic.capture(rig, m))
    return Path(out)


@pytest.fixture(scope="module")
def good(tmp_path_factory):
    return write_small(tmp_path_factory.mktemp("good") / "a.lf", frames=2)


@pytest.fixture
def asset(good, tmp_path):
    p = tmp_path / "a.lf"
    shutil.copytree(good, p)
    return p


def _manifest(p):
    return json.loads((p / "lightfield.json").read_text())


def _write_manifest(p, m):
    (p / "lightfield.json").write_text(json.dumps(m))


@pytest.fixture
def no_decode(monkeypatch):
    """Any image decode during read_asset fails the test."""
    import lfplay.asset.reader as A

    def boom(*a, **k):
        raise AssertionError("decoded an image while validating the manifest")

    monkeypatch.setattr(A, "read_image", boom)
    monkeypatch.setattr(A, "read_exr", boom)


def _set(m, path, value):
    d = m
    for k in path[:-1]:
        d = d[k]
    if value is KeyError:
        del d[path[-1]]
    else:
        d[path[-1]] = value


MUTATIONS = [
    # (path, new value (KeyError: delete), text the message must contain)
    (("version",), KeyError, "version"),
    (("version",), 2, "version"),
    (("version",), "1", "version"),
    (("format",), "nope", "format"),
    (("tile",), KeyError, "tile"),
    (("tile", "width"), -8, "tile.width"),
    (("tile", "width"), 0, "tile.width"),
    (("tile", "height"), 8.5, "tile.height"),
    (("tile", "width"), True, "tile.width"),
    (("cameras",), KeyError, "cameras"),
    (("cameras",), [], "cameras"),
    (("cameras",), "four", "cameras"),
    (("cameras", 0, "position"), [0, 0], "cameras[0].position"),
    (("cameras", 1, "orientation"), [0, 0, 0, 0], "cameras[1].orientation"),
    (("cameras", 1, "orientation"), [1, "x", 0, 0], "cameras[1].orientation"),
    (("cameras", 2, "fx"), KeyError, "fx"),
    (("cameras", 2, "width"), -8, "width"),
    (("cameras", 3, "width"), 16, "cameras[3]"),
    (("atlas", "columns"), 1, "atlas"),  # 1x2 tiles cannot hold 4 cameras
    (("atlas", "rows"), 9, "atlas"),  # too many rows for 4 cameras
    (("atlas", "columns"), -2, "atlas.columns"),
    (("atlas",), KeyError, "atlas"),
    (("frames", "count"), 3, "color.files"),  # 3 frames, 2 files
    (("frames", "count"), -1, "frames.count"),
    (("frames", "fps"), 0, "frames.fps"),
    (("frames", "fps"), "fast", "frames.fps"),
    (("color", "encoding"), "jpeg", "color.encoding"),
    (("color", "space"), "p3", "color.space"),
    (("color", "files"), "frames/color_000000.png", "color.files"),
    (("color", "files", 0), "../../etc/passwd", "color.files[0]"),
    (("color", "files", 0), "/etc/passwd", "color.files[0]"),
    (("color", "files", 1), "frames/../../a.lf/frames/color_000000.png", "color.files[1]"),
    (("color", "files", 0), 7, "color.files[0]"),
    (("color", "files", 0), "frames/missing.png", "color.files[0]"),
    (("depth", "files", 1), "../../etc/passwd", "depth.files[1]"),
    (("depth", "kind"), "range", "depth.kind"),
    (("depth", "encoding"), "png", "depth.encoding"),
    (("depth",), 5, "depth"),
    (("depth_range",), [2.0, 1.0], "depth_range"),
    (("depth_range",), KeyError, "depth_range"),
    (("depth_range",), [0.0, math.inf], "depth_range"),
    (("parameterisation", "kind"), "cylinder", "parameterisation.kind"),
    (("parameterisation", "normal"), [0, 0, 0], "parameterisation.normal"),
    (("parameterisation",), KeyError, "parameterisation"),
]


@pytest.mark.parametrize("path,value,field", MUTATIONS, ids=[f"{'.'.join(map(str, p))}={v!r}"[:40] for p, v, _ in MUTATIONS])
def test_manifest_errors_name_the_field(asset, no_decode, path, value, field):
    m = _manifest(asset)
    _set(m, path, value)
    _write_manifest(asset, m)
    with pytest.raises(Error) as e:
        read_asset(asset)
    assert field in str(e.value), str(e.value)


@pytest.mark.parametrize("text,what", [("", "empty"), ("{", "invalid JSON"), ("[1, 2]", "JSON object"),
                                       ("\xff\xfe", "lightfield.json"), ("[" * 100000, "lightfield.json")])
def test_manifest_text_errors(asset, no_decode, text, what):
    (asset / "lightfield.json").write_bytes(text.encode("latin-1"))
    with pytest.raises(Error, match=what):
        read_asset(asset)


def test_missing_folder_and_manifest(tmp_path):
    with pytest.raises(Error, match="not found"):
        read_asset(tmp_path / "nope")
    with pytest.raises(Error, match="lightfield.json"):
        read_asset(tmp_path)


# -------------------------------------------------------------------------------------- files
def _corrupt(path: Path, how: str):
    data = path.read_bytes()
    if how == "truncated":
        path.write_bytes(data[: len(data) // 2])
    elif how == "garbage":
        path.write_bytes(os.urandom(len(data)))
    elif how == "header":  # a valid signature, then garbage
        path.write_bytes(data[:16] + b"\0" * (len(data) - 16))
    elif how == "missing":
        path.unlink()
    elif how == "empty":
        path.write_bytes(b"")


@pytest.mark.parametrize("kind", ["color", "depth"])
@pytest.mark.parametrize("how", ["truncated", "garbage", "header", "missing", "empty"])
def test_corrupt_data_files_name_the_file(asset, kind, how):
    f = asset / "frames" / ("color_000001.png" if kind == "color" else "depth_000001.exr")
    _corrupt(f, how)
    try:
        a = read_asset(asset)  # missing/empty: caught here, naming the manifest field
    except Error as e:
        assert f"{kind}.files[1]" in str(e) and how in ("missing", "empty")
        return
    a.load_color(0), a.load_depth(0)  # the intact frame still decodes
    with pytest.raises(Error) as e:
        a.load_color(1) if kind == "color" else a.load_depth(1)
    assert f.name in str(e.value)


def test_wrong_channel_count_png(asset):
    import imageio.v3 as iio

    f = asset / "frames" / "color_000000.png"
    img = iio.imread(f)
    iio.imwrite(f, img[..., :2])  # grey + alpha (plain grey is expanded to RGB by design)
    with pytest.raises(Error, match="color_000000.png"):
        read_asset(asset).load_color(0)


def test_wrong_channel_exr(asset):
    from lfplay.asset.images import read_exr, write_exr

    f = asset / "frames" / "depth_000000.exr"
    d = read_exr(f, "Z")
    write_exr(f, {"Y": d})
    with pytest.raises(Error, match="depth_000000.exr"):
        read_asset(asset).load_depth(0)


def test_mismatched_colour_depth_resolution(asset):
    from lfplay.asset.images import read_exr, write_exr

    f = asset / "frames" / "depth_000000.exr"
    d = read_exr(f, "Z")
    write_exr(f, {"Z": d[: d.shape[0] // 2, : d.shape[1] // 2].copy()})
    with pytest.raises(Error, match="depth_000000.exr"):
        read_asset(asset).load_depth(0)


# ----------------------------------------------------------------------------------------- API
@pytest.fixture
def player(good):
    return lfplay.open(good)


@pytest.fixture
def no_kernel(monkeypatch):
    """Any kernel launch fails the test: errors must come first."""
    import lfplay.playback.state as R

    def boom(*a, **k):
        raise AssertionError("a kernel ran before the argument check")

    monkeypatch.setattr(R, "run_rows", boom)
    import lfplay.playback.player as P

    monkeypatch.setattr(P, "make_state", boom)


@pytest.mark.parametrize("bad", [(math.nan, 0, 2), (0, math.inf, 2), (0, 0, -math.inf)])
def test_nan_inf_pose_position(bad):
    with pytest.raises(Error, match="position"):
        Pose(bad, (1, 0, 0, 0))


@pytest.mark.parametrize("q", [(math.nan, 0, 0, 0), (1, math.inf, 0, 0), (0, 0, 0, 0)])
def test_nan_inf_pose_orientation(q):
    with pytest.raises(Error, match="orientation"):
        Pose((0, 0, 2), q)


@pytest.mark.parametrize("kw,field", [
    (dict(width=0), "width"), (dict(width=-4), "width"), (dict(height=0), "height"), (dict(height=-1), "height"),
    (dict(width=8.5), "width"), (dict(fov_y_deg=0.0), "fov"), (dict(fov_y_deg=-10.0), "fov"),
    (dict(fov_y_deg=math.nan), "fov"), (dict(fov_y_deg=180.0), "fov"), (dict(focus="blurry"), "focus"),
    (dict(focus=-1.0), "focus"), (dict(focus=math.nan), "focus"), (dict(focus=0.0), "focus"),
    (dict(t=math.nan), "t"), (dict(aperture_radius=0.0), "aperture_radius"),
    (dict(aperture_radius=math.inf), "aperture_radius"), (dict(aperture_exponent=-1.0), "aperture_exponent"),
    (dict(iterations=0), "iterations"), (dict(iterations=65), "iterations"), (dict(search="newton"), "search"),
    (dict(intrinsics="k"), "intrinsics"), (dict(resample="lanczos"), "resample"), (dict(resample=None), "resample"),
])
def test_render_arguments_rejected_before_any_kernel(player, no_kernel, kw, field):
    args = dict(width=8, height=8)
    args.update(kw)
    with pytest.raises(Error, match=field):
        player.render(player.default_pose, **args)


def test_pose_must_be_a_pose(player, no_kernel):
    with pytest.raises(Error, match="pose"):
        player.render(np.eye(4), 8, 8)


# ------------------------------------------------------------------------------------ writing
WRITER = textwrap.dedent("""
    import sys, time
    sys.path.insert(0, {tests!r})
    from pathlib import Path
    import numpy as np
    import synthetic
    from lfplay.asset.writer import AssetWriter
    from lfplay.geometry.rig import load_rig

    rig = load_rig({rig!r})
    with AssetWriter(Path({out!r}), rig.cameras, rig.surface, rig_spec=rig.spec, fps=10.0) as wr:
        m = np.eye(4); m[0, 3] = 0.3
        wr.add_frame(*synthetic.capture(rig, m))
        print("HALFWAY", flush=True)
        time.sleep(60)
        wr.add_frame(*synthetic.capture(rig, m))
""")


def test_writer_killed_halfway_leaves_previous_asset(tmp_path):
    out = write_small(tmp_path / "a.lf", frames=2)
    before = read_asset(out).load_color(1)
    script = WRITER.format(tests=str(Path(__file__).resolve().parents[1]), rig=RIG, out=str(out))
    proc = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, text=True)
    try:
        line = proc.stdout.readline()
        assert line.strip() == "HALFWAY"
        proc.send_signal(signal.SIGKILL)
    finally:
        proc.wait(timeout=30)
    assert proc.returncode == -signal.SIGKILL
    a = read_asset(out)
    assert a.frames == 2 and np.array_equal(a.load_color(1), before)
    # the killed writer's temp folder sits beside the asset, never inside it
    assert not any(p.name.startswith(".") for p in out.iterdir())


def test_writer_error_leaves_previous_asset(tmp_path):
    out = write_small(tmp_path / "a.lf", frames=1)
    before = (out / "lightfield.json").read_text()
    rig = load_rig(RIG)
    with pytest.raises(Error):
        with AssetWriter(out, rig.cameras, rig.surface, fps=10.0) as wr:
            wr.add_frame(np.zeros((3, 8, 8, 3)), None)  # wrong camera count
    assert (out / "lightfield.json").read_text() == before
    read_asset(out).load_color(0)
    assert [p.name for p in tmp_path.iterdir()] == ["a.lf"]


@pytest.mark.parametrize("enc", ["png", "exr"])
def test_a_frame_with_bad_depth_writes_nothing_of_that_frame(tmp_path, enc):
    """add_frame checks colour and depth before it writes either (the colour file is encoded on
    a thread beside the depth): a bad depth leaves no colour file of that frame, and the writer
    still takes a good frame after it."""
    rig = load_rig(RIG)
    colour, depth = synthetic.capture(rig)
    with AssetWriter(tmp_path / "a.lf", rig.cameras, rig.surface, fps=10.0, color_encoding=enc) as wr:
        wr.add_frame(colour, depth)
        with pytest.raises(Error, match="frame 1: depth shape"):
            wr.add_frame(colour, depth[:, :4])
        with pytest.raises(Error, match="frame 1: every frame needs depth"):
            wr.add_frame(colour, None)
        assert sorted(p.name for p in (wr.tmp / "frames").iterdir()) == [f"color_000000.{enc}", "depth_000000.exr"]
        wr.add_frame(colour, depth)
    a = read_asset(tmp_path / "a.lf")
    assert a.frames == 2 and np.allclose(a.load_color(1), a.load_color(0))


def test_cli_exits_2_on_corrupt_asset(asset):
    (asset / "lightfield.json").write_text("{")
    for cmd in (["info", str(asset)],):
        r = subprocess.run([sys.executable, "-m", "lfplay.cli", *cmd], capture_output=True, text=True, timeout=60)
        assert r.returncode == 2, r.stderr
        assert "Traceback" not in r.stderr and "lightfield.json" in r.stderr
