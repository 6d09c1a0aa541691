"""Streaming decode: frame-accurate seek, loop, pacing, bounded memory, damaged files, Player."""

from __future__ import annotations

import gc
import time
import tracemalloc
import warnings

import numpy as np
import pytest

import lfplay
from lfplay.asset.reader import read_asset
from lfplay.asset.stream import StreamReader
from lfplay.asset.writer import AssetWriter
from lfplay.geometry.rig import load_rig

FPS = 24


def tiny_rig(w=32, h=24, nx=2, ny=2):
    return load_rig({"kind": "planar", "nx": nx, "ny": ny, "spacing": 0.05, "resolution": [w, h], "fov_y_deg": 40,
                     "position": [0, 0, 0], "look_at": [0, 0, -1], "up": [0, 1, 0]})


def stamped(i: int, c: int, h: int, w: int):
    """Colour whose red channel encodes the frame index, depth whose value does too."""
    y, x = np.mgrid[0:h, 0:w] / max(h, w)
    colour = np.empty((c, h, w, 3), np.float32)
    colour[..., 0] = (i * 5 + 2) / 255.0
    colour[..., 1] = 0.3 + 0.4 * x
    colour[..., 2] = 0.3 + 0.4 * y
    depth = np.full((c, h, w), 1.0 + 0.1 * i, np.float32)
    return colour, depth


def make(tmp_path, frames=10, codec="ffv1", name="a", rig=None, **kw):
    r = rig or tiny_rig()
    k = r.cameras[0].intrinsics
    with AssetWriter(tmp_path / name, r.cameras, r.surface, rig_spec=r.spec, fps=FPS, color_encoding="video",
                     codec=codec, depth_encoding="ffv1", depth_range=(0.5, 10.0), **kw) as wr:
        for i in range(frames):
            wr.add_frame(*stamped(i, len(r.cameras), k.height, k.width))
    return read_asset(tmp_path / name)


def index_of(f):
    """The frame index stamped in a decoded colour frame (and check the depth agrees)."""
    i = int(round(float(np.median(f.color[..., 0])) * 255.0 - 2) / 5)
    if f.depth is not None:
        assert np.allclose(f.depth, 1.0 + 0.1 * i, rtol=1e-3), "depth must come from the same time as colour"
    return i


def test_frame_at_is_frame_accurate_after_seeks_and_loops(tmp_path):
    a = make(tmp_path, frames=10, gop=4)
    with StreamReader(a, depth=True, queue_depth=3) as r:
        # forwards, backwards, repeated, across the loop, negative time
        for t in [0.0, 0.2, 0.05, 0.39, 0.4, 0.41, 0.01, 0.3, 0.3, 1.0, 10 / FPS, 17 / FPS + 1e-3, -1 / FPS, 0.0]:
            f = r.frame_at(t)
            want = int(np.floor(t * FPS + 1e-9)) % 10
            assert f.index == want and index_of(f) == want, (t, f.index, want)
            assert f.t == pytest.approx(want / FPS)
            assert np.array_equal(f.color, a.load_color(want))  # bit exact against independent random access
        r.seek(0.3)
        assert r.frame_at(0.1).index == 2  # frame_at after a seek elsewhere


def test_frame_at_after_seek_lossy_codec_bit_exact(tmp_path):
    a = make(tmp_path, frames=12, codec="h264", gop=4, pix_fmt="yuv420p")
    seq = [a.load_color(i) for i in range(12)]
    with StreamReader(a, queue_depth=2) as r:
        for i in [5, 11, 0, 7, 6, 3, 11, 2]:
            assert np.array_equal(r.frame(i).color, seq[i]), i


def test_loop_and_no_loop(tmp_path):
    a = make(tmp_path, frames=5)
    with StreamReader(a, queue_depth=2, start=3 / FPS) as r:
        got = [next(r).index for _ in range(12)]
    assert got == [3, 4, 0, 1, 2, 3, 4, 0, 1, 2, 3, 4]
    with StreamReader(a, queue_depth=2, loop=False, start=2 / FPS) as r:
        assert [f.index for f in r] == [2, 3, 4]
        assert r.frame_at(100.0).index == 4  # clamped
    with StreamReader(a, depth=True) as r:
        r.seek(4 / FPS)
        assert [index_of(next(r)) for _ in range(3)] == [4, 0, 1]


def test_only_requested_streams_are_decoded(tmp_path):
    a = make(tmp_path, frames=3)
    with StreamReader(a, color=True, depth=False) as r:
        f = r.frame(1)
        assert f.color is not None and f.depth is None
    with StreamReader(a, color=False, depth=True) as r:
        f = r.frame(2)
        assert f.color is None and np.allclose(f.depth, 1.2, rtol=1e-3)


def test_realtime_pacing(tmp_path):
    """A real-time reader hands frames out no faster than the asset's rate (a lower bound on
    wall time, which load cannot break; how fast a free-running reader is belongs to benchmarks/)."""
    a = make(tmp_path, frames=8)
    with StreamReader(a, realtime=True) as r:
        next(r)
        t0 = time.perf_counter()
        for _ in range(6):
            next(r)
        paced = time.perf_counter() - t0
    assert paced >= 6 / FPS * 0.95


def test_memory_is_bounded_by_queue_depth(tmp_path):
    rig = tiny_rig(64, 64, 2, 2)
    frames = 48
    a = make(tmp_path, frames=frames, rig=rig)
    frame_bytes = 4 * 64 * 64 * (3 + 1) * 4  # colour + depth float32
    depth_q = 2
    with StreamReader(a, depth=True, queue_depth=depth_q) as r:
        time.sleep(0.3)  # let the worker fill the queue: it must stop there
        assert r.queued <= depth_q
        next(r)
        gc.collect()
        tracemalloc.start()
        try:
            for _ in range(2 * frames):
                f = next(r)
                assert r.queued <= depth_q
            del f
            _, peak = tracemalloc.get_traced_memory()
        finally:
            tracemalloc.stop()
    # queue + the one being built + the one handed out + the held last frame, plus slack
    assert peak < (depth_q + 4) * frame_bytes, (peak, frame_bytes)
    assert peak < 0.25 * frames * frame_bytes


def _cut(a, kind="color"):
    f = a.color_files[0] if kind == "color" else a.depth_files[0]
    f.write_bytes(f.read_bytes()[: f.stat().st_size // 2])
    return f


def test_truncated_offline_raises_naming_file_and_frame(tmp_path):
    make(tmp_path, frames=12)
    a = read_asset(tmp_path / "a")
    f = _cut(a)
    a = read_asset(tmp_path / "a")
    with StreamReader(a) as r:
        good = [next(r).index for _ in range(3)]
        assert good == [0, 1, 2]
        with pytest.raises(lfplay.Error, match=r"color\.mkv: frame (\d+) failed") as e:
            for _ in range(12):
                next(r)
    n = int(e.value.frame)
    assert 3 <= n < 12 and str(f) in str(e.value)


def test_truncated_realtime_holds_last_good_frame(tmp_path):
    make(tmp_path, frames=12)
    a = read_asset(tmp_path / "a")
    _cut(a, "depth")  # damage only the depth stream: colour and depth must still agree
    a = read_asset(tmp_path / "a")
    with StreamReader(a, depth=True, realtime=True) as r:
        r2 = StreamReader(read_asset(tmp_path / "a"), depth=True)
        last_good = None
        with pytest.warns(RuntimeWarning, match=r"depth\.mkv: frame \d+ failed.*holding frame"):
            for i in range(11):
                f = r.frame(i)
                if not f.held:
                    last_good = f
                    assert index_of(f) == i
                else:
                    assert f.index == last_good.index and np.array_equal(f.color, last_good.color)
                    assert index_of(f) == last_good.index  # colour and depth of the same (held) time
        assert r.errors and all("depth.mkv" in str(e) for e in r.errors)
        r2.close()
    # offline, the same frame raises
    with StreamReader(a, depth=True) as r, pytest.raises(lfplay.Error, match=r"depth\.mkv: frame \d+"):
        for i in range(12):
            r.frame(i)


def test_corrupt_bytes_never_give_a_garbage_frame(tmp_path):
    a = make(tmp_path, frames=12, codec="h264", gop=4, pix_fmt="yuv444p")
    seq = [a.load_color(i) for i in range(12)]
    f = a.color_files[0]
    b = bytearray(f.read_bytes())
    o = len(b) // 2
    b[o : o + 64] = np.random.default_rng(1).integers(0, 256, 64, dtype=np.uint8).tobytes()
    f.write_bytes(bytes(b))
    a = read_asset(tmp_path / "a")
    failed = 0
    with StreamReader(a, queue_depth=2) as r:
        for i in range(12):
            try:
                got = r.frame(i)
            except lfplay.Error as e:
                assert "color.mkv" in str(e) and f"frame {i}" in str(e)
                failed += 1
                continue
            assert np.array_equal(got.color, seq[i]), f"frame {i} decoded to something else"
    assert failed >= 1


def test_player_same_pose_same_t_bit_identical_after_seeks(tmp_path):
    rig = tiny_rig(32, 24, 3, 3)
    make(tmp_path, frames=8, codec="h264", gop=3, pix_fmt="yuv420p", rig=rig)
    p = lfplay.open(tmp_path / "a")
    pose = p.default_pose
    kw = dict(width=24, height=24, focus="plane")
    first = p.render(pose, t=5 / FPS + 0.01, **kw)
    assert first.frame == 5 and np.isfinite(first.rgb).all()
    assert p._stream is not None and not p._stream.want_depth  # no depth stream for a focus-plane render
    for t in [0.0, 7 / FPS, 2 / FPS, 1.0, 6 / FPS, 0.1]:  # seeks both ways and across the loop
        p.render(pose, t=t, **kw)
    again = p.render(pose, t=5 / FPS + 0.01, **kw)
    assert again.frame == 5 and np.array_equal(first.rgb, again.rgb)
    d1 = p.render(pose, t=3 / FPS, **{**kw, "focus": "depth"})
    assert p._stream.want_depth and np.isfinite(d1.depth).all()
    p.render(pose, t=7 / FPS, **{**kw, "focus": "depth"})
    p.render(pose, t=0.0, **{**kw, "focus": "depth"})
    p.render(pose, t=1 / FPS, **{**kw, "focus": "depth"})
    d2 = p.render(pose, t=3 / FPS, **{**kw, "focus": "depth"})
    assert np.array_equal(d1.rgb, d2.rgb) and np.array_equal(d1.depth, d2.depth)
    p.close()


def test_player_realtime_holds_on_truncated_video(tmp_path):
    make(tmp_path, frames=12, codec="ffv1")
    a = read_asset(tmp_path / "a")
    _cut(a)
    p = lfplay.open(tmp_path / "a", realtime=True)
    kw = dict(width=16, height=16, focus="plane")
    shown = []
    with warnings.catch_warnings(record=True) as w:
        warnings.simplefilter("always")
        for i in range(12):
            shown.append(p.render(p.default_pose, t=i / FPS, **kw).frame)
    assert any("failed" in str(x.message) for x in w)
    n = shown.index(shown[-1])
    assert shown[: n + 1] == list(range(n + 1)) and set(shown[n:]) == {n}  # holds the last good frame
    p.close()
    p = lfplay.open(tmp_path / "a")
    with pytest.raises(lfplay.Error, match=r"color\.mkv: frame \d+ failed"):
        for i in range(12):
            p.render(p.default_pose, t=i / FPS, **kw)
    p.close()
