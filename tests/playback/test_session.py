"""VR-style playback: stereo parallax and the application-loop Session."""

import threading
import time

import numpy as np
import pytest

import lfplay
from lfplay import Error, Pose, StereoRig
from lfplay.asset.writer import AssetWriter
from lfplay.geometry.rig import load_rig
from lfplay.playback.session import Session


# ---------------------------------------------------------------- a tiny analytic asset
def texture(x, y):
    r = 0.5 + 0.25 * np.sin(37.0 * x + 1.1) + 0.2 * np.sin(23.0 * y + 9.0 * x)
    g = 0.5 + 0.3 * np.sin(29.0 * y - 13.0 * x + 0.5)
    b = 0.5 + 0.2 * np.cos(17.0 * x + 31.0 * y) + 0.1 * np.sin(53.0 * x)
    return np.clip(np.stack([r, g, b], -1), 0, 1)


def plane_view(cam, z_plane):
    """(rgb, z-depth) of a textured plane z = z_plane seen by ``cam`` (numpy ray casting)."""
    o, d = cam.rays()
    t = (z_plane - o[..., 2]) / d[..., 2]
    p = o + d * t[..., None]
    _, z = cam.project(p)
    return texture(p[..., 0], p[..., 1]).astype(np.float32), z.astype(np.float32)


def make_plane_asset(out, n=5, res=64, dist=1.0, frames=1, spacing=0.05, fov=40.0):
    rig = load_rig({"kind": "planar", "nx": n, "ny": n, "spacing": [spacing, spacing], "resolution": [res, res],
                    "fov_y_deg": fov, "position": [0, 0, 0], "look_at": [0, 0, -1]})
    with AssetWriter(out, rig.cameras, rig.surface, rig_spec=rig.spec, fps=24) as w:
        for f in range(frames):
            views = [plane_view(c, -(dist + 0.1 * f)) for c in rig.cameras]
            w.add_frame(np.stack([v[0] for v in views]), np.stack([v[1] for v in views]))
    return out


@pytest.fixture(scope="module")
def near_far_assets(tmp_path_factory):
    root = tmp_path_factory.mktemp("stereo")
    return {z: make_plane_asset(root / f"plane_{z}", dist=z) for z in (1.0, 2.0)}


def _shift_x(a, b, max_shift=12):
    """Horizontal shift s (pixels) such that a(x) ~ b(x - s): correlation peak, parabolic sub-pixel."""
    a = a.mean(-1)[16:-16]
    b = b.mean(-1)[16:-16]
    w = a.shape[1]
    core = slice(max_shift + 2, w - max_shift - 2)
    scores = []
    for s in range(-max_shift, max_shift + 1):
        x = a[:, core] - a[:, core].mean()
        y = b[:, core.start - s: core.stop - s]
        y = y - y.mean()
        scores.append(float((x * y).sum() / np.sqrt((x * x).sum() * (y * y).sum())))
    i = int(np.argmax(scores))
    assert 0 < i < len(scores) - 1
    l, c, r = scores[i - 1], scores[i], scores[i + 1]
    return (i - max_shift) + 0.5 * (l - r) / (l - 2 * c + r)


@pytest.mark.parametrize("z", [1.0, 2.0])
@pytest.mark.parametrize("focus", ["depth", "plane_at_z"])
def test_stereo_parallax_matches_ipd_and_depth(near_far_assets, z, focus):
    player = lfplay.open(near_far_assets[z])
    ipd = 0.063
    head = Pose((0.0, 0.0, 0.0))
    kw = dict(width=64, height=64, fov_y_deg=40.0, focus="depth" if focus == "depth" else z)
    left, right = player.render_stereo(head, 0.0, ipd, **kw)
    fx = 32.0 / np.tan(np.radians(20.0))
    expected = fx * ipd / z  # the left eye sees the plane further right
    measured = _shift_x(left.rgb, right.rgb)
    assert measured == pytest.approx(expected, abs=0.15), (measured, expected)
    for f in (left, right):
        assert np.isfinite(f.rgb).all() and f.coverage[16:-16, 16:-16].min() > 0
    # each eye is the view from its own pose
    le, re_ = StereoRig(ipd).eyes(head)
    np.testing.assert_array_equal(left.rgb, player.render(le, **kw).rgb)
    np.testing.assert_allclose(re_.position - le.position, [ipd, 0, 0], atol=1e-15)


def test_stereo_eyes_follow_the_head_axes():
    head = Pose.look_at((1, 2, 3), (1, 2, 0)) @ Pose((0, 0, 0), (np.cos(0.3), 0, np.sin(0.3), 0))
    left, right = StereoRig(0.07).eyes(head)
    np.testing.assert_allclose(right.position - left.position, 0.07 * head.right, atol=1e-12)
    np.testing.assert_allclose(0.5 * (left.position + right.position), head.position, atol=1e-12)
    assert left.orientation.tolist() == head.orientation.tolist()
    with pytest.raises(Error, match="ipd"):
        StereoRig(-1.0)


# --------------------------------------------------------------------------- Session
@pytest.fixture(scope="module")
def animated(tmp_path_factory):
    return make_plane_asset(tmp_path_factory.mktemp("anim") / "anim", n=3, res=32, frames=3)


def test_session_renders_newest_pose_and_is_deterministic(animated):
    player = lfplay.open(animated)
    pose = Pose((0.01, 0.0, 0.1))
    # reuse_depth=False: a seeded frame depends on the frames before it (tests/playback/test_temporal.py)
    with Session(player, 48, 40, fov_y_deg=40.0, focus="depth", reuse_depth=False) as s:
        frame, stats = s.latest()
        assert frame is None and stats.rendered == 0
        seq = s.submit(pose, 0.0)
        f = s.wait(seq)
        assert f.rgb.shape == (40, 48, 3) and not f.stale and f.frame == 0
        direct = player.render(pose, 48, 40, 40.0, focus="depth", t=0.0)
        np.testing.assert_array_equal(f.rgb, direct.rgb)
        again = s.wait(s.submit(pose, 0.0))
        np.testing.assert_array_equal(again.rgb, f.rgb)
        _, stats = s.latest()
        assert stats.rendered == 2 and stats.latency_ms > 0 and np.isfinite(stats.mean_latency_ms)


def test_session_submit_never_blocks_and_drops_stale_requests(animated):
    player = lfplay.open(animated)
    with Session(player, 160, 160, fov_y_deg=40.0, focus="depth", reuse_depth=False) as s:  # exact: no depth history
        s.wait(s.submit(Pose((0, 0, 0.1)), 0.0))  # warm: decoded, kernels loaded
        times = []
        poses = [Pose((0.002 * i, 0, 0.1)) for i in range(30)]
        for p in poses:
            t0 = time.perf_counter()
            s.submit(p, 0.0)
            times.append(time.perf_counter() - t0)
        last = s.wait()
        _, stats = s.latest()
        assert max(times) < 0.005, f"submit blocked for {max(times) * 1e3:.1f} ms"
        assert stats.dropped > 0 and stats.rendered + stats.dropped == stats.submitted
        # the newest pose is the one rendered last
        np.testing.assert_array_equal(last.rgb, player.render(poses[-1], 160, 160, 40.0, focus="depth").rgb)


def test_session_uses_last_decoded_frame_and_flags_it(animated):
    player = lfplay.open(animated)
    decode_started = threading.Event()
    release = threading.Event()
    real_state = player.state

    def slow_state(frame, need_depth=True):
        if frame == 2 and not player.has_state(2, need_depth):
            decode_started.set()
            release.wait(10)  # a slow decoder: frame 2 is not ready until released
        return real_state(frame, need_depth)

    player.state = slow_state
    pose = Pose((0, 0, 0.1))
    with Session(player, 32, 32, fov_y_deg=40.0, focus="depth") as s:
        s.wait(s.submit(pose, 0.0))
        t2 = 2.5 / player.fps  # frame 2
        t0 = time.perf_counter()
        f = s.wait(s.submit(pose, t2), timeout=10)
        assert time.perf_counter() - t0 < 5
        assert f.stale and f.frame == 0 and f.t == t2
        assert decode_started.wait(5)
        release.set()
        for _ in range(200):  # once decoded, the same t renders frame 2, not stale
            f = s.wait(s.submit(pose, t2))
            if not f.stale:
                break
            time.sleep(0.01)
        assert not f.stale and f.frame == 2
        # a new asset frame has no prior: the session's frame is the full search's
        np.testing.assert_array_equal(f.rgb, player.render(pose, 32, 32, 40.0, focus="depth", t=t2, coarse=False).rgb)
        _, stats = s.latest()
        assert stats.stale >= 1


def test_session_stereo_and_bad_input(animated):
    player = lfplay.open(animated)
    with pytest.raises(Error, match="focus"):
        Session(player, 32, 32, focus="sideways")
    with Session(player, 24, 16, fov_y_deg=40.0, stereo=True, ipd=0.05, focus=1.0) as s:
        f = s.wait(s.submit(Pose((0, 0, 0.1)), 0.0))
        assert f.rgb.shape == (16, 48, 3)
        with pytest.raises(Error, match="head_pose"):
            s.submit("not a pose", 0.0)
        with pytest.raises(Error, match="t"):
            s.submit(Pose(), float("nan"))
        with pytest.raises(Error, match=r"resample: expected one of \['auto', 'bilinear', 'bicubic'\], got 'sharp'"):
            s.submit(Pose(), 0.0, resample="sharp")
    with pytest.raises(Error, match="closed"):
        s.submit(Pose(), 0.0)


def test_render_eyes_at_once_gives_the_frames_of_one_after_the_other(near_far_assets, monkeypatch):
    """``Player.render_eyes`` on two threads renders a stereo pair's eyes at once (each on half the
    threads) once the frame is loaded and the capture's one-off choices are made: the same
    frames as the eyes one after the other on one thread, with and without a Session's depth
    history; the first pair, before those choices, one after the other."""
    from lfplay.playback.player import Player
    from lfplay.playback.temporal import TemporalDepth

    player = lfplay.open(near_far_assets[1.0])
    names = []
    orig = Player.render

    def render(self, *a, **kw):
        names.append((threading.current_thread().name, kw.get("threads")))
        return orig(self, *a, **kw)

    monkeypatch.setattr(Player, "render", render)
    rig = StereoRig(0.06)
    kw = dict(width=40, height=32, fov_y_deg=50.0, focus="depth")
    for seeded in (False, True):
        one, both = ([TemporalDepth(), TemporalDepth()] if seeded else [None, None] for _ in range(2))
        for q in range(4):
            eyes = rig.eyes(Pose((0.01 * q, 0.005 * q, 0.3)))
            ref = [orig(player, e, temporal=tm, threads=1, **kw) for e, tm in zip(eyes, one)]
            names.clear()
            got = player.render_eyes(eyes, temporal=both, threads=2, **kw)
            for a, b in zip(ref, got):
                assert np.array_equal(a.rgb, b.rgb) and np.array_equal(a.depth, b.depth)
                assert np.array_equal(a.coverage, b.coverage)
            assert [t for _, t in names] == [1, 1]  # each eye on half the threads
            assert all(n.startswith("lfplay-eye") for n, _ in names)
    # a first render of a frame (nothing chosen yet): one eye after the other, on this thread
    fresh = lfplay.open(near_far_assets[2.0])
    names.clear()
    fresh.render_eyes(rig.eyes(Pose((0.0, 0.0, 0.3))), threads=2, **kw)
    assert [n for n, _ in names] == [threading.current_thread().name] * 2
    with pytest.raises(Error, match="threads"):
        player.render_eyes(rig.eyes(Pose()), threads=0, **kw)
    with pytest.raises(Error, match="temporal: expected a pair"):
        player.render_eyes(rig.eyes(Pose()), temporal=TemporalDepth(), **kw)
    with pytest.raises(Error, match="eyes: expected two poses"):
        player.render_eyes([Pose()], **kw)
