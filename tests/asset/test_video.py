"""Video-packed atlases: codec round trips, depth quantisation, manifest validation, packing."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest

import lfplay
from lfplay.asset.images import to_uint8
from lfplay.asset.reader import read_asset
from lfplay.asset.video import (
    VideoReader,
    depth_error_bound,
    dequantise_depth,
    psnr,
    quantise_depth,
)
from lfplay.asset.writer import AssetWriter
from lfplay.capture.transcode import pack_asset
from lfplay.geometry.rig import load_rig

H, W, FRAMES = 48, 64, 6


def tiny_rig():
    return load_rig({"kind": "planar", "nx": 3, "ny": 2, "spacing": 0.05, "resolution": [W, H], "fov_y_deg": 40,
                     "position": [0, 0, 0], "look_at": [0, 0, -1], "up": [0, 1, 0]})


def synthetic(i: int, c: int):
    """Smooth moving colour tiles (C, H, W, 3) in [0, 1] and depth (C, H, W) with some sky (inf)."""
    y, x = np.mgrid[0:H, 0:W] / 40.0
    cam = np.arange(c)[:, None, None]
    colour = np.stack([0.5 + 0.4 * np.sin(x * 3 + i * 0.4 + k + cam * 0.3) * np.cos(y * 2 + k) for k in range(3)], -1)
    depth = 1.0 + 2.0 * (0.5 + 0.5 * np.sin(x + i * 0.2 + cam * 0.1)) * (0.5 + 0.5 * np.cos(y))
    depth = np.broadcast_to(depth, (c, H, W)).astype(np.float32).copy()
    depth[:, :4, :6] = np.inf
    return colour.astype(np.float32), depth


def write(out, frames=FRAMES, **kw):
    r = tiny_rig()
    with AssetWriter(out, r.cameras, r.surface, rig_spec=r.spec, fps=24, **kw) as w:
        for i in range(frames):
            w.add_frame(*synthetic(i, len(r.cameras)))
    return read_asset(out)


def quantised(colour):
    """What an 8-bit atlas holds for float colour: the reference for lossless codecs."""
    return to_uint8(colour).astype(np.float32) / 255.0


# codec, pix_fmt, crf, PSNR floor (dB) against the 8-bit source; None: exact
CASES = [
    ("h264", "yuv444p", 18, 36.0),
    ("h264", "yuv420p", 18, 32.0),
    ("h265", "yuv444p", 20, 36.0),
    ("h265", "yuv420p", 20, 32.0),
    ("av1", "yuv420p", 30, 32.0),
    ("ffv1", None, None, None),
]


@pytest.mark.parametrize("codec,pix_fmt,crf,floor", CASES, ids=[f"{c[0]}-{c[1]}" for c in CASES])
def test_codec_round_trip(tmp_path, codec, pix_fmt, crf, floor):
    policy = os.sched_getscheduler(0) if hasattr(os, "sched_getscheduler") else None
    a = write(tmp_path / "a", color_encoding="video", codec=codec, pix_fmt=pix_fmt, crf=crf, gop=3,
              depth_encoding="ffv1")
    # SVT-AV1 switches the thread that starts it to real-time scheduling where it may (as root):
    # the writer puts it back, or every process started later (a browser in the viewer tests)
    # would inherit SCHED_FIFO
    assert policy is None or os.sched_getscheduler(0) == policy, f"{codec}: the encoder changed the thread's scheduling"
    c = len(a.cameras)
    assert a.color_video["codec"] == codec and a.color_video["frame_count"] == FRAMES
    for i in [4, 0, 5, 2, 2, 1, 3]:  # random access, backwards and repeated
        got = a.load_color(i)
        assert got.shape == (c, H, W, 3) and got.dtype == np.float32 and np.isfinite(got).all()
        ref = quantised(synthetic(i, c)[0])
        if floor is None:
            assert np.array_equal(got, ref), f"{codec} is lossless: frame {i} must round-trip exactly"
        else:
            assert psnr(got, ref) >= floor, f"{codec} {pix_fmt} frame {i}: {psnr(got, ref):.2f} dB < {floor}"


def test_random_access_is_bit_exact(tmp_path):
    """A frame decoded after a seek equals the same frame decoded in sequence."""
    a = write(tmp_path / "a", frames=8, color_encoding="video", codec="h264", pix_fmt="yuv420p", gop=3)
    seq = [a.load_color(i) for i in range(8)]
    b = read_asset(tmp_path / "a")
    for i in [7, 1, 5, 0, 6, 3, 3, 2, 4]:
        assert np.array_equal(b.load_color(i), seq[i]), i


def test_depth_round_trip_within_bound(tmp_path):
    a = write(tmp_path / "a", color_encoding="video", codec="ffv1", depth_encoding="ffv1")
    q = a.depth_video["quantisation"]
    assert q["kind"] == "inverse" and q["bits"] == 16 and 0 < q["near"] < q["far"]
    bound = depth_error_bound(q["near"], q["far"])
    assert math.isclose(q["max_rel_error"], bound)
    c = len(a.cameras)
    for i in range(FRAMES):
        z = synthetic(i, c)[1]
        got = a.load_depth(i)
        fin = np.isfinite(z)
        assert got.shape == (c, H, W)
        assert np.isinf(got[~fin]).all(), "sky must stay 'no surface'"
        rel = np.abs(got[fin] - z[fin]) / z[fin]
        assert rel.max() <= bound * 1.001 + 1e-7, (rel.max(), bound)


def test_quantisation_bound_is_tight():
    near, far = 0.25, 40.0
    z = np.geomspace(near, far, 200001)
    back = dequantise_depth(quantise_depth(z, near, far), near, far)
    rel = np.abs(back - z) / z
    bound = depth_error_bound(near, far)
    assert rel.max() <= bound * 1.001 + 1e-7
    assert rel.max() >= 0.9 * bound  # the bound is the real worst case, at the far plane
    # near surfaces keep their precision: the error falls with depth
    assert rel[z < 1.0].max() < 0.05 * bound
    assert quantise_depth(np.array([np.inf, np.nan, 0.0, -1.0]), near, far).tolist() == [0, 0, 0, 0]


def test_manifest_records_streams(tmp_path):
    write(tmp_path / "a", color_encoding="video", codec="h265", pix_fmt="yuv444p", crf=22, depth_encoding="ffv1")
    m = json.loads((tmp_path / "a" / "lightfield.json").read_text())
    col, dep = m["color"], m["depth"]
    assert col["encoding"] == "video" and col["codec"] == "h265" and col["pix_fmt"] == "yuv444p" and col["crf"] == 22
    assert col["fps"] == 24 and col["frame_count"] == FRAMES and len(col["time_base"]) == 2
    assert col["width"] >= m["tile"]["width"] * m["atlas"]["columns"]
    assert col["color_matrix"] == "bt709" and col["color_range"] == "full"
    assert dep["encoding"] == "ffv1-gray16" and dep["pix_fmt"] == "gray16le"
    assert dep["quantisation"]["kind"] == "inverse" and dep["quantisation"]["bits"] == 16


@pytest.mark.parametrize("field,value,needle", [
    ("codec", "mpeg2", "color.codec"),
    ("frame_count", 99, "color.frame_count"),
    ("pix_fmt", "rgb48", "color.pix_fmt"),
    ("time_base", [1], "color.time_base"),
    ("file", "../x.mkv", "escapes"),
    ("file", "frames/missing.mkv", "not found"),
    ("width", 8, "smaller than"),
])
def test_bad_manifest_fields_raise(tmp_path, field, value, needle):
    write(tmp_path / "a", frames=2, color_encoding="video", codec="h264")
    mp = tmp_path / "a" / "lightfield.json"
    m = json.loads(mp.read_text())
    m["color"][field] = value
    mp.write_text(json.dumps(m))
    with pytest.raises(lfplay.Error, match=needle.replace(".", r"\.")):
        read_asset(tmp_path / "a")


def test_bad_depth_quantisation_raises(tmp_path):
    write(tmp_path / "a", frames=2, color_encoding="video", codec="ffv1", depth_encoding="ffv1")
    mp = tmp_path / "a" / "lightfield.json"
    m = json.loads(mp.read_text())
    m["depth"]["quantisation"]["near"] = 5.0
    m["depth"]["quantisation"]["far"] = 1.0
    mp.write_text(json.dumps(m))
    with pytest.raises(lfplay.Error, match="quantisation"):
        read_asset(tmp_path / "a")


@pytest.mark.parametrize("kw,needle", [
    (dict(codec="vp8"), "codec"),
    (dict(codec="av1", pix_fmt="yuv444p"), "pix_fmt"),
    (dict(codec="h264", crf=99), "crf"),
])
def test_bad_writer_options_raise(tmp_path, kw, needle):
    r = tiny_rig()
    with pytest.raises(lfplay.Error, match=needle):
        AssetWriter(tmp_path / "a", r.cameras, r.surface, color_encoding="video", **kw)


def test_truncated_file_names_file_and_frame(tmp_path):
    a = write(tmp_path / "a", frames=12, color_encoding="video", codec="ffv1")
    f = a.color_files[0]
    f.write_bytes(f.read_bytes()[: f.stat().st_size // 2])
    r = VideoReader(f, a.color_video, "color")
    assert 0 < r.readable < 12
    with pytest.raises(lfplay.Error, match=rf"color\.mkv: frame {r.readable} failed"):
        r.read(r.readable)
    assert r.read(r.readable - 1).shape[2] == 3  # frames before the cut still decode


def test_pack_asset_reports_ratio_and_psnr(tmp_path):
    src = write(tmp_path / "src", color_encoding="png")
    rep = pack_asset(tmp_path / "src", tmp_path / "vid", codec="h264", crf=18, pix_fmt="yuv444p", depth="ffv1")
    assert rep["ratio"] > 1.0 and rep["psnr_db"] >= 36.0 and rep["psnr_min_db"] <= rep["psnr_db"]
    assert rep["depth_max_rel_error"] <= rep["depth_bound"] * 1.001 + 1e-7
    b = read_asset(tmp_path / "vid")
    assert b.frames == src.frames and b.depth_range == src.depth_range and b.color_video["codec"] == "h264"
    rep2 = pack_asset(tmp_path / "src", tmp_path / "lossless", codec="ffv1", depth="exr")
    assert rep2["psnr_min_db"] == math.inf
    c = read_asset(tmp_path / "lossless")
    assert np.array_equal(c.load_color(3), src.load_color(3)) and np.array_equal(c.load_depth(3), src.load_depth(3))


def test_static_png_asset_never_imports_av(tmp_path):
    write(tmp_path / "a", frames=1, color_encoding="png")
    code = textwrap.dedent(f"""
        import sys, lfplay
        p = lfplay.open({str(tmp_path / 'a')!r})
        f = p.render(p.default_pose, 16, 16, focus="plane")
        assert f.rgb.shape == (16, 16, 3)
        assert p._stream is None, "a static asset must not start a stream"
        assert "av" not in sys.modules, "PyAV was imported for a PNG asset"
        print("ok")
    """)
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert res.returncode == 0 and "ok" in res.stdout, res.stderr[-2000:]
