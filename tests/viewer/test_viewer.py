"""``lfplay view``: the web viewer in a real headless browser.

Debian's ``chromium`` driven by Playwright opens the viewer on tiny assets built here. The
checks read the browser's own pixels (a screenshot of the canvas, after JPEG encoding,
transport and WebGL drawing) and compare them with ``player.render`` of the same pose.
The browser tests skip where viser, Playwright or chromium is missing, unless
``LFPLAY_REQUIRE_BROWSER=1`` (CI sets it): then a missing piece is a failure.
"""

from __future__ import annotations

import json
import math
import os
import shutil
import socket
import subprocess
import sys
import time
from pathlib import Path

import imageio.v3 as iio
import numpy as np
import pytest

import lfplay
from lfplay import Pose
from lfplay.asset.writer import AssetWriter
from lfplay.cli import main
from lfplay.geometry.rig import load_rig
from lfplay.playback.session import Session
from lfplay.viewer.convert import (PathRecorder, focus_distance_at, pose_from_viser, ray_depth_at, render_size,
                                   viser_from_pose)

import synthetic
from headless import CHROMIUM, chromium, need, psnr, u8
from headless import have as _have

ARGS = ["--no-sandbox", "--use-gl=swiftshader", "--enable-unsafe-swiftshader"]
W, H = 480, 300  # browser viewport = render size, so the canvas shows the render 1:1
# canvas pixels compared with renders: left of the floating control panel, above the axes gizmo
CMP = (slice(0, 230), slice(60, 205))
ROOT = Path(__file__).resolve().parents[2]


def _need(what: str, ok: bool):
    need(what, ok, "pip install -e '.[viewer]' playwright; apt-get install -y chromium")


def matches(name: str, shot: np.ndarray, rgb: np.ndarray, floor: float = 30.0) -> float:
    """PSNR of the browser's pixels against a render (the compared region), asserted >= floor."""
    got = psnr(shot[CMP], u8(rgb)[CMP])
    print(f"{name}: browser vs player.render {got:.1f} dB")
    assert got >= floor, f"{name}: browser vs player.render {got:.1f} dB < {floor} dB"
    return got


# ------------------------------------------------------------------------------ assets
def _write(out, spec, shoot, frames=1, fps=8.0):
    rig = load_rig(spec)
    with AssetWriter(out, rig.cameras, rig.surface, rig_spec=rig.spec, fps=fps) as w:
        for f in range(frames):
            views = [shoot(c, f) for c in rig.cameras]
            w.add_frame(np.stack([v[0] for v in views]), np.stack([v[1] for v in views]))
    return out


def _ball_view(cam, radius, inside):
    """A textured sphere about the origin: seen from outside (``inside`` False) or from within."""
    o, d = cam.rays()
    b = (o * d).sum(-1)
    c = (o * o).sum(-1) - radius ** 2
    disc = np.maximum(b * b - c, 0)
    t = -b + np.sqrt(disc) if inside else -b - np.sqrt(disc)
    p = o + d * t[..., None]
    n = p / radius
    col = np.stack([0.5 + 0.4 * np.sin(6 * n[..., 0]), 0.5 + 0.4 * np.sin(5 * n[..., 1] + 1),
                    0.5 + 0.4 * np.cos(4 * n[..., 2])], -1)
    z = t * (d @ cam.pose.forward)
    hit = disc > 0 if not inside else np.ones_like(disc, bool)
    return np.where(hit[..., None], col, 0.1).astype(np.float32), np.where(hit, z, np.inf).astype(np.float32)


@pytest.fixture(scope="module")
def occlusion(tmp_path_factory):
    """The built-in occlusion scene path-traced through its 5x5 rig at 64 px, 16 spp (about 2 s)."""
    from lfplay.capture import scenes
    from lfplay.capture.rig_capture import capture

    out = tmp_path_factory.mktemp("viewer") / "occlusion.lf"
    return Path(capture("occlusion", dict(scenes.get("occlusion").suggested_rig, resolution=[64, 64]), out, spp=16,
                        progress=False))


@pytest.fixture(scope="module")
def assets(tmp_path_factory):
    """Analytic assets (no path tracer): the sliding card (3 frames), a copy with frame 2
    corrupt, and a textured ball seen by sphere rigs facing in and out."""
    root = tmp_path_factory.mktemp("viewer")
    planar = {"kind": "planar", "nx": 5, "ny": 5, "spacing": [0.1, 0.1], "resolution": [48, 48], "fov_y_deg": 40.0,
              "position": [0, 0, 3], "look_at": [0, 0, 0]}

    def moving(cam, f):  # the synthetic card scene, sliding along x from frame to frame
        m = np.eye(4)
        m[0, 3] = 0.15 * f
        return synthetic.shoot(cam, m)

    anim = _write(root / "anim.lf", planar, moving, frames=3)
    bad = shutil.copytree(anim, root / "anim_bad.lf")
    (bad / "frames" / "color_000002.png").write_bytes(b"\x89PNG\r\n\x1a\n not a png")
    sph = {"count": 40, "radius": 2.0, "center": [0, 0, 0], "resolution": [32, 32], "layout": "fibonacci"}
    s_in = _write(root / "sphere_in.lf", dict(sph, kind="sphere", facing="in", fov_y_deg=50.0),
                  lambda c, f: _ball_view(c, 0.6, False))
    s_out = _write(root / "sphere_out.lf", dict(sph, kind="sphere", facing="out", fov_y_deg=70.0),
                   lambda c, f: _ball_view(c, 5.0, True))
    return {"anim": anim, "anim_bad": bad, "sphere-in": s_in, "sphere-out": s_out}


# ------------------------------------------------------------------------ no browser
def test_camera_conversion_round_trip_and_axes():
    pose = Pose.look_at((0.3, -0.2, 2.0), (0.1, 0.0, 0.0), (0, 1, 0))
    wxyz, pos = viser_from_pose(pose)
    back = pose_from_viser(wxyz, pos)
    np.testing.assert_allclose(back.matrix(), pose.matrix(), atol=1e-12)
    from lfplay.geometry.pose import quat_to_matrix

    r = quat_to_matrix(wxyz)  # viser (OpenCV): +z looks forward, +y points down
    np.testing.assert_allclose(r[:, 2], pose.forward, atol=1e-12)
    np.testing.assert_allclose(r[:, 1], -pose.up, atol=1e-12)


def test_render_size_keeps_the_canvas_aspect_inside_the_box():
    assert render_size((512, 512), 2.0) == (512, 256)
    assert render_size((512, 512), 0.5) == (256, 512)
    assert render_size((480, 300), 1.6) == (480, 300)
    assert render_size((64, 64), float("nan")) == (64, 64)


def test_focus_distance_and_depth_under_the_cursor():
    rig = load_rig({"kind": "planar", "nx": 3, "ny": 3, "spacing": [0.1, 0.1], "resolution": [8, 8],
                    "fov_y_deg": 40.0, "position": [0, 0, 3], "look_at": [0, 0, 0]})
    assert focus_distance_at(rig.surface, (0.2, 0.1, 1.0)) == pytest.approx(2.0)
    assert focus_distance_at(rig.surface, (0, 0, 3.5)) is None  # behind the rig
    sph = load_rig({"kind": "sphere", "facing": "in", "count": 12, "radius": 2.0, "resolution": [8, 8]})
    assert focus_distance_at(sph.surface, (0.5, 0, 0)) == pytest.approx(1.5)
    depth = np.full((10, 10), 2.0, np.float32)
    depth[:, 5:] = 3.0
    cov = np.ones_like(depth)
    assert ray_depth_at(depth, cov, (0.1, 0.5)) == 2.0 and ray_depth_at(depth, cov, (0.95, 0.5)) == 3.0
    assert ray_depth_at(depth, np.zeros_like(cov), (0.5, 0.5)) is None


def test_recorded_path_is_keyframe_json_that_play_reads(tmp_path):
    rec = PathRecorder(rate=10)
    poses = [Pose.look_at((0.05 * i, 0, 3), (0, 0, 0)) for i in range(6)]
    for i, p in enumerate(poses):
        rec.add(0.03 * i, p)  # 33 Hz: thinned to 10 Hz
    rec.stop(0.5)
    out = rec.save(tmp_path / "p.json")
    path = lfplay.load_path(out)
    assert len(path.times) < len(poses) + 1 and path.times[0] == 0.0 and path.times[-1] == 0.5
    np.testing.assert_allclose(path.pose_at(0.5).position, poses[-1].position, atol=1e-9)
    with pytest.raises(lfplay.Error, match="no camera poses"):
        PathRecorder().save(tmp_path / "empty.json")


def _wait_final(s, seq=None, timeout=30.0):
    """(frame, request) of the session's final frame of request ``seq`` (default: the newest) or later."""
    seq = s._seq - 1 if seq is None else seq
    end = time.time() + timeout
    while time.time() < end:
        r = s.latest_request
        if r is not None and r["final"] and r["seq"] >= seq:
            return s.latest()[0], r
        time.sleep(0.01)
    raise AssertionError("no final frame")


def _wait_shown(s, shown, timeout=30.0):
    """Wait until ``on_frame`` has recorded the final frame of the newest request in ``shown``
    (entries whose first item is ``latest_request`` read in ``on_frame``). The session publishes
    a frame (``latest``, ``latest_request``) before it calls ``on_frame`` with it, so
    ``_wait_final`` may return while that call is still to come; once it is recorded, no
    further call comes until the next submit."""
    seq = s._seq - 1
    end = time.time() + timeout
    while time.time() < end:
        if any(r["final"] and r["seq"] >= seq for r, *_ in list(shown)):
            return seq
        time.sleep(0.01)
    raise AssertionError("on_frame was not called with the final frame")


def test_session_previews_while_moving_then_refines(assets):
    player = lfplay.open(assets["anim"])
    frames = []
    with Session(player, 64, 48, 40.0, focus="depth", preview_scale=0.25, refine_after=0.05,
                 on_frame=lambda f, st: frames.append((s.latest_request, f.rgb.shape))) as s:
        s.wait(s.submit(Pose((0, 0, 3)), 0.0))
        _wait_final(s)
        for i in range(5):
            s.submit(Pose((0.005 * i, 0, 3)), 0.0, preview=True)
        s.wait()
        frame, req = _wait_final(s)
        _wait_shown(s, frames)
        stats = s.latest()[1]
        assert frame.rgb.shape == (48, 64, 3) and req["stage"] == "full"
        assert ((12, 16, 3), "preview") in [(shape, r["stage"]) for r, shape in frames]  # a quarter of the size
        # at rest: the fast pass (seeded by the last refined frame), then the full search
        stages = [r["stage"] for r, _ in frames]
        last = len(stages) - 1 - stages[::-1].index("preview")
        assert stages[last + 1:] == ["fast", "full"] and stats.refined >= 2
        # the final refinement is the newest pose, at full size: Player.render's full search
        np.testing.assert_array_equal(frame.rgb, player.render(Pose((0.02, 0, 3)), 64, 48, 40.0, focus="depth",
                                                               coarse=False).rgb)
        assert stats.rendered + stats.dropped == stats.submitted
        # per-request settings
        f = s.wait(s.submit(Pose((0, 0, 3)), 0.0, width=20, height=10, focus=2.0, stereo=True, ipd=0.05))
        assert f.rgb.shape == (10, 40, 3)
        with pytest.raises(lfplay.Error, match="aperture_radius"):
            s.submit(Pose(), 0.0, aperture_radius=-1.0)
        with pytest.raises(lfplay.Error, match="unknown setting"):
            s.submit(Pose(), 0.0, colour="red")
        with pytest.raises(lfplay.Error, match="preview_fps"):
            Session(player, 8, 8, preview_scale=0.5, preview_fps=0)


@pytest.mark.parametrize("stereo", [False, True])
def test_session_abandons_a_refinement_when_a_new_pose_arrives(assets, stereo):
    """A refinement in progress stops between row bands once a newer request waits: the newer
    pose's frame comes next, and nothing of the abandoned pass is ever shown (a stereo pair's
    eyes render on their own threads and stop with it)."""
    import threading

    player = lfplay.open(assets["anim"])
    a_pose, b_pose = Pose((0.02, 0, 3)), Pose((-0.03, 0.01, 3))
    real = player.render
    armed, started = threading.Event(), threading.Event()

    def render(pose, *args, **kw):  # pose A's first full-size pass: tell the test, give it time to submit B
        if kw.get("width") == 96 and armed.is_set():
            armed.clear()
            started.set()
            time.sleep(0.2)
        return real(pose, *args, **kw)

    player.render = render
    shown = []
    with Session(player, 96, 72, 40.0, focus="depth", preview_scale=0.25, refine_after=0.02, stereo=stereo,
                 on_frame=lambda f, st: shown.append((s.latest_request, f))) as s:
        s.wait(s.submit(Pose((0.0, 0.0, 3.0)), 0.0, preview=True))  # every one-off choice made
        _wait_final(s)
        shown.clear()
        armed.set()
        s.submit(a_pose, 0.0, preview=True)
        assert started.wait(20)
        s.submit(b_pose, 0.0, preview=True)
        frame, req = _wait_final(s)
        stats = s.latest()[1]
    assert stats.abandoned >= 1
    assert _same_pose(req["pose"], b_pose)
    if stereo:
        want = np.concatenate([real(e, 96, 72, 40.0, focus="depth", coarse=False).rgb
                               for e in lfplay.StereoRig(0.063).eyes(b_pose)], 1)
    else:
        want = real(b_pose, 96, 72, 40.0, focus="depth", coarse=False).rgb
    np.testing.assert_array_equal(frame.rgb, want)
    # pose A was shown only as its preview: its refinement never reached on_frame
    a_shown = [r["stage"] for r, _ in shown if _same_pose(r["pose"], a_pose)]
    assert a_shown == ["preview"]


def test_session_refinement_improves_toward_the_full_frame(assets):
    """Each pass shown at rest is closer to the full frame than the one before: the preview
    (scaled up), the fast pass (seeded by the last refined frame, seen from close by), then the
    full frame itself; after a long move, the preview and then the full frame."""
    player = lfplay.open(assets["anim"])
    shown = []
    with Session(player, 96, 72, 40.0, focus="depth", preview_scale=0.25, refine_after=0.05,
                 on_frame=lambda f, st: shown.append((s.latest_request, f.rgb))) as s:
        s.wait(s.submit(Pose((0.02, 0.01, 3)), 0.0))
        _wait_shown(s, shown)  # every pass of the first request shown before the list is cleared
        shown.clear()
        pose = Pose((-0.01, -0.005, 3.01))
        near_seq = s.submit(pose, 0.0, preview=True)
        _wait_shown(s, shown)
        near_shown = [(r["seq"], r["stage"], rgb) for r, rgb in shown]
        # seeded from far away the fast pass would search most pixels anyway: straight to the full search
        far = Pose((0.3, 0.1, 2.9))
        shown.clear()
        far_seq = s.submit(far, 0.0, preview=True)
        _wait_shown(s, shown)
        assert [(r["seq"], r["stage"]) for r, _ in shown] == [(far_seq, "preview"), (far_seq, "full")]
    full = player.render(pose, 96, 72, 40.0, focus="depth", coarse=False).rgb
    assert [(sq, st) for sq, st, _ in near_shown] == [(near_seq, "preview"), (near_seq, "fast"), (near_seq, "full")]
    up = [np.kron(rgb, np.ones((full.shape[0] // rgb.shape[0], full.shape[1] // rgb.shape[1], 1), np.float32))
          if rgb.shape != full.shape else rgb for _, _, rgb in near_shown]
    errs = [float(np.mean((u - full) ** 2)) for u in up]
    print("refinement MSE against the full frame:", errs)
    assert errs[0] > errs[1] > errs[2] == 0.0


def test_preview_size_follows_the_measured_cost():
    """preview_factor: a cost per pixel sets the size for the frame rate; a fixed cost is not
    read as a per-pixel one."""
    from lfplay.playback.session import FIRST_PREVIEW_SCALE, MIN_PREVIEW_SCALE, preview_factor

    full = 512 * 512
    assert preview_factor([], full, 30.0, 1.0) == FIRST_PREVIEW_SCALE
    per_px = [(n, n * 1e-3) for n in (4000, 6000, 9000, 12000)]  # 1 ms per 1000 pixels
    k = preview_factor(per_px, full, 30.0, 1.0)
    assert k * k * full * 1e-3 == pytest.approx(1e3 / 30.0, rel=1e-6)
    fixed = [(n, 10.0 + n * 1e-3) for n in (4000, 6000, 9000, 12000)]  # plus 10 ms whatever the size
    k2 = preview_factor(fixed, full, 30.0, 1.0)
    assert 10.0 + k2 * k2 * full * 1e-3 == pytest.approx(1e3 / 30.0, rel=1e-6)
    assert preview_factor([(100, 1e3)], full, 30.0, 1.0) == MIN_PREVIEW_SCALE  # too slow: the smallest
    assert preview_factor([(100, 1e-6)], full, 30.0, 0.5) == 0.5  # fast: capped


def test_session_holds_the_last_good_frame_when_a_frame_fails(assets):
    player = lfplay.open(assets["anim_bad"])
    with Session(player, 32, 24, 40.0, focus="depth", preview_scale=0.5, hold_errors=True) as s:
        good = s.wait(s.submit(Pose((0, 0, 3)), 1.0 / player.fps))
        s.submit(Pose((0, 0, 3)), 2.0 / player.fps)  # frame 2 is corrupt
        t_end = time.time() + 20
        while s.stats.errors == 0 and time.time() < t_end:
            time.sleep(0.01)
        assert s.stats.errors >= 1 and "color_000002.png" in s.last_error
        f = s.wait()
        assert f.frame == good.frame == 1 and f.stale  # held
        s.submit(Pose((0.02, 0, 3)), 0.0)  # and the session goes on: frame 0 (refined once decoded)
        t_end = time.time() + 20
        while not (s.latest()[0].frame == 0 and not s.latest()[0].stale) and time.time() < t_end:
            time.sleep(0.01)
        assert s.latest()[0].frame == 0 and not s.latest()[0].stale


# --------------------------------------------------------------------------- CLI input
def test_view_bad_input_exits_2_with_one_line(assets, capsys, tmp_path):
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        assert main(["view", str(assets["anim"]), "--port", str(port)]) == 2
        err = capsys.readouterr().err.strip()
        assert err.count("\n") == 0 and f"--port {port}" in err and "in use" in err
    assert main(["view", str(tmp_path / "missing.lf"), "--port", "0"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "missing.lf" in err
    assert main(["view", str(assets["anim"]), "--device", "tpu"]) == 2
    assert "--device" in capsys.readouterr().err
    assert main(["view", str(assets["anim"]), "--size", "big"]) == 2
    assert "--size" in capsys.readouterr().err
    assert main(["view", str(assets["anim"]), "--render", "server", "--port", "0", "--stats", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "--stats" in err and "folder" in err
    assert main(["view", str(assets["anim"]), "--render", "server", "--port", "0", "--stats",
                 str(tmp_path / "no" / "such" / "stats.jsonl")]) == 2
    assert "--stats" in capsys.readouterr().err


def test_view_corrupt_first_frame_exits_2(assets, tmp_path):
    _need("viser", _have("viser"))
    bad = shutil.copytree(assets["anim"], tmp_path / "bad0.lf")
    (bad / "frames" / "color_000000.png").write_bytes(b"garbage")
    r = subprocess.run([sys.executable, "-m", "lfplay.cli", "view", str(bad), "--port", "0"], capture_output=True,
                       text=True, timeout=120, cwd=tmp_path)
    assert r.returncode == 2, r.stderr
    lines = [ln for ln in r.stderr.splitlines() if ln.startswith("lfplay:")]
    assert len(lines) == 1 and "color_000000.png" in lines[0] and "Traceback" not in r.stderr


# ----------------------------------------------------------------------------- browser
@pytest.fixture(scope="module")
def browser():
    _need("viser", _have("viser"))
    _need("playwright", _have("playwright"))
    _need("chromium", Path(CHROMIUM).exists())
    yield from chromium(ARGS)


class Tab:
    """One browser tab on a viewer, and the server's view of it."""

    def __init__(self, viewer, browser, w=W, h=H):
        self.viewer = viewer
        known = set(viewer.clients)
        # kernels not in Warp's cache compile first (the page says so meanwhile): not a tab's time
        assert viewer.ready.wait(600), "the viewer's kernels did not load"
        t_start = time.perf_counter()
        self.page = browser.new_page(viewport={"width": w, "height": h})
        self.page.goto(viewer.url)
        end = time.time() + 30
        while time.time() < end and not set(viewer.clients) - known:
            time.sleep(0.05)
        (cid,) = set(viewer.clients) - known
        self.view = viewer.clients[cid]
        t0 = time.perf_counter()
        self.frame()  # the first full-size frame
        print(f"tab: connected in {t0 - t_start:.1f} s, first frame {time.perf_counter() - t0:.1f} s later")
        for b in self.page.locator(".mantine-Notification-root button").all():  # "software WebGL" notice
            b.click()

    def frame(self, pred=lambda img, f, req: True, timeout=30.0):
        """Wait for a final full-size frame (the full search: the last refinement pass) that
        satisfies ``pred`` and after which the tab is quiet."""
        end = time.time() + timeout
        while time.time() < end:
            v = self.view
            n = v.frames_sent
            sent = v.last_sent
            if sent is not None and sent[2]["final"] and pred(*sent):
                time.sleep(0.25)  # quiet: no newer frame on its way to the browser
                if v.frames_sent == n:
                    time.sleep(0.15)  # drawn
                    return sent
            time.sleep(0.03)
        raise AssertionError(f"no such frame within {timeout} s (frames sent: {self.view.frames_sent})")

    def pixels(self) -> np.ndarray:
        return iio.imread(self.page.screenshot())[..., :3]

    def shown(self, pred=lambda img, f, req: True, timeout=30.0):
        """(frame as sent, browser pixels) of a frame that satisfies ``pred``: no newer frame
        was sent while the screenshot was taken."""
        end = time.time() + timeout
        while True:
            sent = self.frame(pred, max(1.0, end - time.time()))
            n = self.view.frames_sent
            shot = self.pixels()
            if self.view.frames_sent == n and self.view.last_sent is sent:
                return sent, shot
            if time.time() > end:
                raise AssertionError("the frames kept changing")

    def render(self, pose, t=0.0, **kw):
        c = self.view.client.camera
        kw = dict(dict(width=self.view.settings()["width"], height=self.view.settings()["height"],
                       fov_y_deg=math.degrees(c.fov), focus="depth"), **kw)
        return self.viewer.player.render(pose, t=t, **kw)


def _same_pose(a: Pose, b: Pose) -> bool:
    return np.allclose(a.position, b.position, atol=1e-6) and abs(abs(a.orientation @ b.orientation) - 1) < 1e-9


@pytest.mark.slow
def test_viewer_in_browser(occlusion, browser, tmp_path):
    from lfplay.viewer import Viewer

    player = lfplay.open(occlusion)
    viewer = Viewer(player, port=0, size=(W, H), record_dir=tmp_path)
    try:
        tab = Tab(viewer, browser)
        cam = tab.view.client.camera
        # starts at the asset's default pose, with its up axis
        d = player.default_pose
        np.testing.assert_allclose(tab.view.pose().position, d.position, atol=1e-6)
        np.testing.assert_allclose(tab.view.pose().forward, d.forward, atol=1e-6)
        np.testing.assert_allclose(cam.up_direction, d.up, atol=1e-6)
        (img, frame, req), shot0 = tab.shown()
        assert frame.rgb.shape == (H, W, 3)
        matches("default pose", shot0, tab.render(req["pose"]).rgb)

        # move the camera: the new frame in the browser is player.render of the new pose
        eye, target = np.array([0.25, 0.12, 2.4]), np.array([0.0, 0.0, 0.0])
        cam.position, cam.look_at = tuple(eye), tuple(target)
        new = Pose.look_at(eye, target, d.up)
        (img, frame, req), shot = tab.shown(lambda i, f, r: _same_pose(r["pose"], new))
        moved = matches("camera moved", shot, tab.render(new).rgb)
        assert psnr(shot[CMP], shot0[CMP]) < moved - 6  # the view did change
        assert tab.view.session.latest()[1].refined >= 1  # previews while moving, then the full size

        # a mouse drag orbits the camera: new poses, previews, then a refined frame
        before = tab.view.pose()
        tab.page.mouse.move(120, 150)
        tab.page.mouse.down()
        for i in range(8):
            tab.page.mouse.move(120 + 6 * i, 150 + 2 * i)
            time.sleep(0.03)
        tab.page.mouse.up()
        (img, frame, req), shot = tab.shown(lambda i, f, r: not _same_pose(r["pose"], before)
                                            and _same_pose(r["pose"], tab.view.pose()))
        matches("mouse drag", shot, tab.render(req["pose"]).rgb)

        # click to focus: the depth under the cursor sets the focus plane
        f0 = float(tab.view.focus_dist.value)
        pose = tab.view.pose()
        probe = tab.render(pose)
        x, y = 110, 160
        dray = probe.depth[y, x]
        o, dirs = lfplay.Camera(pose, lfplay.Intrinsics.from_fov(W, H, math.degrees(cam.fov))).rays()
        want = focus_distance_at(player.asset.surface, pose.position + dray * dirs[y, x])
        tab.page.mouse.click(x + 0.5, y + 0.5)
        (img, frame, req), shot = tab.shown(lambda i, f, r: r["focus"] != "depth")
        got = float(tab.view.focus_dist.value)
        assert req["focus"] == got
        print(f"click to focus: {f0:.3f} -> {got:.3f} (depth under the cursor gives {want:.3f})")
        assert abs(got - f0) > 0.05 and got == pytest.approx(want, rel=0.05), (f0, got, want)
        plane = tab.render(req["pose"], focus=got)
        matches("click to focus", shot, plane.rgb)

        # overlays and stereo, from the browser's own controls
        tab.page.get_by_label("Rig cameras").check()
        end = time.time() + 10
        while len(tab.view._rig_nodes) != len(player.asset.cameras) and time.time() < end:
            time.sleep(0.05)
        assert len(tab.view._rig_nodes) == len(player.asset.cameras)
        tab.page.get_by_label("Coverage").check()  # magenta where the light field has no rays
        img, frame, req = tab.frame(lambda i, f, r: r["coverage"])
        hole = frame.coverage < 0.01
        assert hole.mean() > 0.02
        px = img[hole].astype(int)
        assert (px[:, 0] > px[:, 1] + 40).mean() > 0.95 and (px[:, 2] > px[:, 1] + 40).mean() > 0.95
        tab.page.get_by_label("Coverage").uncheck()
        tab.page.get_by_label("Side by side").check()
        img, frame, req = tab.frame(lambda i, f, r: f.rgb.shape[1] == 2 * (W // 2))
        tab.page.get_by_label("Side by side").uncheck()
        tab.frame(lambda i, f, r: f.rgb.shape[1] == W)

        # record a path while flying; lfplay play reads it
        tab.page.get_by_role("button", name="Record path").click()
        time.sleep(0.3)
        for eye in ([0.1, 0.0, 2.8], [0.2, 0.1, 2.6]):
            cam.position, cam.look_at = tuple(eye), (0.0, 0.0, 0.0)
            time.sleep(0.4)
        tab.page.get_by_role("button", name="Stop and save").click()
        end = time.time() + 10
        while tab.view.last_recording is None and time.time() < end:
            time.sleep(0.05)
        rec = tab.view.last_recording
        keys = json.loads(rec.read_text())["keyframes"]
        assert len(keys) >= 3 and np.allclose(keys[-1]["position"], [0.2, 0.1, 2.6], atol=1e-6)
        assert main(["play", str(occlusion), "--path", str(rec), "--out", str(tmp_path / "play"),
                     "--size", "16x16", "--fps", "4"]) == 0

        # a second tab has its own camera (and takes the README's screenshot, at 720x405)
        viewer.size = (720, 405)
        tab2 = Tab(viewer, browser, 720, 405)
        assert np.allclose(tab2.view.pose().position, d.position, atol=1e-6)
        c2 = tab2.view.client.camera
        tab2.view.show_rig.value = True  # set from the server: the panel keeps its scroll for the screenshot
        c2.position, c2.look_at = (0.15, 0.1, 3.8), (0.0, 0.0, 0.0)  # behind the rig, so its cameras show
        (img, frame, req), shot = tab2.shown(lambda i, f, r: np.allclose(r["pose"].position, (0.15, 0.1, 3.8)))
        assert np.allclose(tab.view.pose().position, [0.2, 0.1, 2.6], atol=1e-6)
        # the README's screenshot (a full-size frame): written into the repo only when asked,
        # LFPLAY_UPDATE_SCREENSHOT=1, so a test run leaves the tree as it was
        shot_dir = ROOT / "docs" if os.environ.get("LFPLAY_UPDATE_SCREENSHOT") == "1" else tmp_path
        iio.imwrite(shot_dir / "viewer.png", shot)
    finally:
        viewer.stop()
        player.close()


@pytest.mark.slow
def test_viewer_time_slider_play_and_a_corrupt_frame(assets, browser):
    from lfplay.viewer import Viewer

    player = lfplay.open(assets["anim_bad"])  # frames 0 and 1 are good, frame 2 is corrupt
    viewer = Viewer(player, port=0, size=(W, H))
    try:
        tab = Tab(viewer, browser)
        (img, frame, req), shot0 = tab.shown()
        assert frame.frame == 0
        slider = tab.page.get_by_role("slider").first  # "Frame", the first control
        slider.focus()
        slider.press("ArrowRight")
        (img, frame, req), shot1 = tab.shown(lambda i, f, r: f.frame == 1 and not f.stale)
        assert req["t"] == pytest.approx(1.0 / player.fps)
        matches("time slider, frame 1", shot1, tab.render(req["pose"], t=req["t"]).rgb)
        assert psnr(shot1[CMP], shot0[CMP]) < 25  # the frame changed
        # frame 2 fails to decode: a message in the page, the last good frame held
        slider.press("ArrowRight")
        end = time.time() + 20
        while "color_000002.png" not in tab.view.message_md.content and time.time() < end:
            time.sleep(0.05)
        assert "color_000002.png" in tab.view.message_md.content
        tab.page.get_by_text("last good frame").first.wait_for(timeout=10000)
        img, frame, req = tab.frame(lambda i, f, r: abs(r["t"] - 2.0 / player.fps) < 1e-9)  # asked for frame 2
        assert frame.frame == 1 and frame.stale  # shows frame 1
        # the server goes on: back to frame 0, and play advances the frames
        slider.press("Home")
        tab.frame(lambda i, f, r: f.frame == 0 and not f.stale)
        tab.page.get_by_role("button", name="Play").click()
        seen = set()
        end = time.time() + 20
        while time.time() < end and not {0, 1} <= seen:
            seen.add(tab.view.frame_index)
            time.sleep(0.02)
        tab.page.get_by_role("button", name="Pause").click()
        assert {0, 1} <= seen
    finally:
        viewer.stop()
        player.close()


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["sphere-in", "sphere-out"])
def test_viewer_sphere_assets_start_at_the_default_pose(assets, browser, kind):
    from lfplay.viewer import Viewer

    player = lfplay.open(assets[kind])
    viewer = Viewer(player, port=0, size=(W, H))
    try:
        tab = Tab(viewer, browser)
        d = player.default_pose
        np.testing.assert_allclose(tab.view.pose().position, d.position, atol=1e-6)
        np.testing.assert_allclose(tab.view.pose().forward, d.forward, atol=1e-6)
        (img, frame, req), shot = tab.shown()
        assert frame.coverage.mean() > 0.3
        matches(kind, shot, tab.render(req["pose"]).rgb)
    finally:
        viewer.stop()
        player.close()


@pytest.mark.slow
def test_viewer_stats_file_from_a_browser_drag(assets, browser, tmp_path):
    """``--stats``: a JSON line per image sent, previews while the mouse drags, then the
    refinement passes; the page's stats panel shows the newest line's figures."""
    from lfplay.viewer import Viewer

    stats = tmp_path / "stats.jsonl"
    player = lfplay.open(assets["anim"])
    viewer = Viewer(player, port=0, size=(W, H), stats=stats)
    try:
        t_open = time.time()
        tab = Tab(viewer, browser)
        n0 = tab.view.frames_sent
        tab.page.mouse.move(110, 170)
        tab.page.mouse.down()
        t_down = time.time()
        for i in range(12):
            tab.page.mouse.move(110 + 5 * i, 170 + 2 * i, steps=2)
            time.sleep(0.03)
        tab.page.mouse.up()
        img, frame, req = tab.frame(lambda i, f, r: _same_pose(r["pose"], tab.view.pose()))
        assert tab.view.frames_sent > n0
        panel = tab.view.stats_md.content
    finally:
        viewer.stop()
        player.close()
    rows = [json.loads(x) for x in stats.read_text().splitlines()]
    assert len(rows) == tab.view.frames_sent
    keys = {"t_pose", "t_sent", "width", "height", "kind", "client", "final", "render_ms"}
    for r in rows:
        assert keys <= set(r), r
        assert r["kind"] in ("preview", "refine") and r["client"] == tab.view.client.client_id
        assert t_open <= r["t_pose"] <= r["t_sent"] <= time.time()
        assert 1 <= r["width"] <= W and 1 <= r["height"] <= H
        assert not r["final"] or r["kind"] == "refine"
    during = [r for r in rows if r["t_pose"] >= t_down]
    assert any(r["kind"] == "preview" for r in during)
    assert any(r["kind"] == "preview" and r["width"] < W for r in rows)  # previews are smaller
    last = rows[-1]
    full = img.shape[1], img.shape[0]  # the canvas' aspect inside --size
    assert last["kind"] == "refine" and last["final"] and (last["width"], last["height"]) == full
    # the page's panel: this image's size, kind and pose -> sent latency
    assert f"{full[0]}x{full[1]} refine" in panel and "pose → sent" in panel
    ms = 1e3 * (last["t_sent"] - last["t_pose"])
    shown = float(panel.split("pose → sent ")[1].split(" ms")[0])
    assert shown == pytest.approx(ms, abs=1.0)
