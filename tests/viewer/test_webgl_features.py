"""The WebGL2 page's animated assets, WebXR, camera paths and click-to-focus, in headless Chromium.

- An H.264-packed animated capture plays in the page, and after a seek the page's frame at t is
  ``Player.render`` at t.
- With Meta's WebXR emulation runtime (the ``iwer`` npm package, installed by ``.ci/run`` into
  ``$LFPLAY_NPM_DIR``, default ``~/.cache/lfplay-npm``) as a Quest 3: "Enter VR" starts an
  immersive session, both eyes are drawn every frame, the eyes differ by the parallax of the
  IPD, and moving the emulated head changes the image.
- A path made through ``window.lfplay`` and saved gives, through ``lfplay play --path``, the
  frames the page shows at the same times; the page's Export MP4 gives ``lfplay play``'s video.
- A click focuses at the clicked depth and keeps the chosen mode.

Skips as ``test_webgl.py`` does (``LFPLAY_REQUIRE_BROWSER=1`` makes a missing piece a failure).
"""

from __future__ import annotations

import base64
import json
import os
import time
from pathlib import Path

import numpy as np
import pytest

import sys

from analytic_assets import planar_card
from headless import need, psnr, u8

sys.path.insert(0, str(Path(__file__).resolve().parent))
from test_webgl import FLOOR, browser  # noqa: E402, F401 - browser: the same module-scoped fixture
from lfplay import Pose
from lfplay.viewer.webgl import serve

NPM_DIR = Path(os.environ.get("LFPLAY_NPM_DIR", Path.home() / ".cache" / "lfplay-npm"))
IWER = NPM_DIR / "node_modules" / "iwer" / "build" / "iwer.min.js"
XR_DEVICE = """(() => {
  const d = new IWER.XRDevice(IWER.metaQuest3);
  d.stereoEnabled = true;
  d.installRuntime({forceInstall: true});
  d.position.set(0, 1.6, 0);
  window.__xrDevice = d;
})();"""
ANIM_RIG = {"kind": "planar", "nx": 3, "ny": 3, "spacing": [0.15, 0.15], "resolution": [32, 32], "fov_y_deg": 40.0,
            "position": [0, 0, 3], "look_at": [0, 0, 0], "up": [0, 1, 0]}


@pytest.fixture(scope="module")
def assets(tmp_path_factory):
    from lfplay.capture.rig_capture import capture

    root = tmp_path_factory.mktemp("webgl_features")
    anim = root / "animated.lf"
    capture("animated", ANIM_RIG, anim, spp=2, frames=4, references=False, progress=False, codec="h264", crf=18,
            pix_fmt="yuv444p")
    return {"anim": anim, "planar": planar_card(root)}


@pytest.fixture(scope="module")
def servers(assets):
    out = {k: serve(v) for k, v in assets.items()}
    yield out
    for s in out.values():
        s.close()


def _open(browser, server, view="32x32", scripts=(), window=None):
    page = browser.new_page(**({"viewport": window} if window else {}))
    errors = []
    page.on("pageerror", lambda e: errors.append(str(e)))
    for s in scripts:
        page.add_init_script(**s)
    page.goto(server.url + ("&" if "?" in server.url else "?") + f"view={view}")
    page.evaluate("() => window.lfplay.ready")
    assert not errors, errors
    return page


def _pixels(page, expr: str, arg=None):
    """[w, h, RGBA uint8 (h, w, 4)] of an expression giving {width, height, data}."""
    w, h, b64 = page.evaluate(
        f"""async (arg) => {{
             const f = await ({expr});
             let s = "";
             for (let i = 0; i < f.data.length; i += 8192) s += String.fromCharCode.apply(null, f.data.subarray(i, i + 8192));
             return [f.width, f.height, btoa(s)];
           }}""", arg)
    return np.frombuffer(base64.b64decode(b64), np.uint8).reshape(h, w, 4)


def _set(page, pose: Pose, fov: float, focus):
    page.evaluate("([pos, rot, fov, focus]) => { lfplay.setPose({position: pos, rotation: rot, fov_y_deg: fov}); "
                  "lfplay.setFocus({focus}); }", [pose.position.tolist(), pose.rotation.reshape(-1).tolist(), fov, focus])


# ------------------------------------------------------------------------------ video
def test_animated_video_asset_plays_and_seeks_frame_exactly(servers, browser):
    server = servers["anim"]
    player = server.player
    assert player.frames == 4
    page = _open(browser, server)
    decode = page.evaluate("() => lfplay.stats().decode")
    assert decode in ("browser", "server")  # who decodes the video, said on the page
    assert ("decoded in this browser" if decode == "browser" else "decoded on the server") in page.inner_text("#status")
    print(f"colour video decoded by the {decode}: {page.evaluate('() => lfplay.stats().decode_why')}")
    pose = player.default_pose
    _set(page, pose, 40.0, "plane")
    page.evaluate("() => lfplay.play()")
    start = page.evaluate("() => lfplay.stats().frames")
    page.wait_for_function(f"() => lfplay.stats().frames > {start} + 2 && lfplay.playing()")
    page.evaluate("() => lfplay.pause()")
    assert not page.evaluate("() => lfplay.playing()")
    shots = []
    for t in (2.5 / player.fps, 0.5 / player.fps, 1.0 / player.fps + player.frames / player.fps):  # the last loops
        page.evaluate("(t) => lfplay.setTime(t)", t)
        got = _pixels(page, "lfplay.frame({width: 48, height: 48})")
        ref = player.render(pose, 48, 48, 40.0, focus="plane", t=t)
        score = psnr(got[..., :3], u8(ref.rgb))
        assert score >= FLOOR["depth"], f"t={t}: {score:.1f} dB"
        shots.append(got)
    assert np.abs(shots[0].astype(int) - shots[1]).mean() > 0.5  # frames 2 and 0 differ
    # the scrub bar seeks: its input event sets the time
    page.evaluate("() => { const s = document.getElementById('time'); s.value = String(1.5 / %r); "
                  "s.dispatchEvent(new Event('input')); }" % float(player.fps))
    assert "frame 2/4" in page.inner_text("#time-label")
    page.close()


# ------------------------------------------------------------------------------ WebXR
def test_enter_vr_draws_both_eyes_with_parallax_and_follows_the_head(servers, browser):
    need(f"iwer (npm install --prefix {NPM_DIR} iwer)", IWER.is_file())
    server = servers["planar"]
    page = _open(browser, server, view="64x32", scripts=[{"path": str(IWER)}, {"script": XR_DEVICE}],
                 window={"width": 96, "height": 48})  # the emulator sizes the canvas to the window: 48 x 48 eyes
    page.evaluate("() => lfplay.setFocus({focus: 'plane'})")
    page.wait_for_selector("#enter-vr", state="visible", timeout=20000)
    page.locator("#enter-vr").dispatch_event("click")
    page.wait_for_function("() => lfplay.stats().xr && lfplay.stats().eyes.left >= 2 && lfplay.stats().eyes.right >= 2",
                           timeout=60000)
    st = page.evaluate("() => lfplay.stats()")
    assert abs(st["eyes"]["left"] - st["eyes"]["right"]) <= 1  # each frame draws both

    def eyes():
        out = page.evaluate("""async () => (await lfplay.xrEyes()).map((e) => {
            let s = ""; for (let i = 0; i < e.data.length; i += 8192) s += String.fromCharCode.apply(null, e.data.subarray(i, i + 8192));
            return [e.eye, e.width, e.height, btoa(s), e.position]; })""")
        return {e: (np.frombuffer(base64.b64decode(b), np.uint8).reshape(h, w, 4), pos) for e, w, h, b, pos in out}

    a = eyes()
    assert set(a) == {"left", "right"}
    (left, pl), (right, pr) = a["left"], a["right"]
    ipd = float(np.linalg.norm(np.subtract(pl, pr)))
    assert 0.04 < ipd < 0.09  # the headset's IPD in metres, one world unit a metre
    assert np.abs(left.astype(int) - right).mean() > 0.5  # parallax
    # the default viewpoint at head height: the eyes straddle the asset's default pose
    mid = (np.add(pl, pr)) / 2
    assert np.allclose(mid, server.player.default_pose.position, atol=0.02), (mid, server.player.default_pose.position)
    page.evaluate("() => { window.__xrDevice.position.set(0.15, 1.65, -0.3); "
                  "window.__xrDevice.quaternion.set(0, 0.0998, 0, 0.995); }")
    time.sleep(0.3)
    b = eyes()
    assert np.abs(b["left"][0].astype(int) - left).mean() > 0.5
    assert not np.allclose(b["left"][1], pl)
    page.evaluate("() => lfplay.exitVR()")
    page.wait_for_function("() => !lfplay.stats().xr")
    page.close()


# ------------------------------------------------------------------------------ paths
def test_a_path_made_in_the_page_plays_the_same_with_lfplay_play(servers, browser, tmp_path):
    import imageio.v3 as iio
    from lfplay.cli.app import main
    from lfplay.playback.output import read_video

    server = servers["anim"]
    player = server.player
    page = _open(browser, server)
    dp = player.default_pose
    keys = [(0.0, dp), (0.25, Pose.look_at(dp.position + [0.08, 0.03, -0.1], (0, 0, 0), (0, 1, 0))),
            (0.5, Pose.look_at(dp.position + [-0.05, -0.04, 0.1], (0.05, 0, 0), (0, 1, 0)))]
    for t, pose in keys:
        _set(page, pose, 40.0, "plane")
        page.evaluate("(t) => lfplay.addKeyframe({t})", t)
    saved = page.evaluate("() => lfplay.savePath()")
    assert [k["t"] for k in saved["keyframes"]] == [0.0, 0.25, 0.5]
    path_file = tmp_path / "path.json"
    path_file.write_text(json.dumps(saved))
    fps = 8.0
    out = tmp_path / "frames"
    assert main(["play", str(server.player.asset.path), "--path", str(path_file), "--out", str(out), "--size",
                 "40x40", "--fov", "40", "--focus", "plane", "--fps", str(fps)]) == 0
    pngs = sorted(out.glob("*.png"))
    assert len(pngs) == 5
    for q, png in enumerate(pngs):
        page.evaluate("(t) => lfplay.previewPath(t)", q / fps)
        got = _pixels(page, "lfplay.frame({width: 40, height: 40})")
        ref = iio.imread(png)
        score = psnr(got[..., :3], ref[..., :3])
        assert score >= FLOOR["plane"], f"frame {q}: {score:.1f} dB"
    # a saved path loads back to the same poses
    assert page.evaluate("(p) => lfplay.loadPath(JSON.stringify(p))", saved) == 3
    assert page.evaluate("() => lfplay.savePath()") == saved
    # Export MP4: lfplay play's frames, from the server, into its own folder
    res = page.evaluate("() => lfplay.exportMp4({width: 40, height: 40, fps: 8, focus: 'plane'})")
    job = server._exports[res["id"]]
    assert job["state"] == "done" and job["done"] == 5 and job["file"].parent.name.startswith("lfplay-view-exports-")
    assert page.evaluate("() => document.getElementById('export-link').style.display") == "inline"
    assert main(["play", str(server.player.asset.path), "--path", str(path_file), "--out", str(tmp_path / "o.mp4"),
                 "--size", "40x40", "--fov", "40", "--focus", "plane", "--fps", "8"]) == 0
    mine, theirs = read_video(job["file"]), read_video(tmp_path / "o.mp4")
    # the same frames through two H.264 encodes: equal but for the encoder's own rounding
    assert len(mine) == len(theirs) == 5
    assert all(np.array_equal(a, b) or psnr(a, b) >= 45.0 for a, b in zip(mine, theirs)), \
        [psnr(a, b) for a, b in zip(mine, theirs)]
    page.close()


def test_export_refuses_bad_requests(servers):
    import http.client

    s = servers["planar"]

    def post(body: bytes, ctype="application/json", origin=None):
        c = http.client.HTTPConnection("127.0.0.1", s.port, timeout=30)
        h = {"Content-Type": ctype, "Host": f"127.0.0.1:{s.port}"}
        if origin:
            h["Origin"] = origin
        c.request("POST", "/api/export", body, h)
        r = c.getresponse()
        r.read()
        c.close()
        return r.status

    good = json.dumps({"path": {"keyframes": [{"t": 0, "position": [0, 0, 2.5], "look_at": [0, 0, 0]}]},
                       "width": 8, "height": 8, "focus": "plane"}).encode()
    assert post(good, origin="http://evil.example") == 403
    assert post(good, ctype="text/plain") == 400
    assert post(b'{"path": {"keyframes": []}, "width": 8, "height": 8}') == 400
    assert post(b"not json") == 400


# ------------------------------------------------------------------------------ mends
def test_click_focus_keeps_the_mode_and_the_view_is_beside_the_panel(servers, browser):
    server = servers["planar"]
    page = _open(browser, server, view="96x96")
    page.evaluate("() => lfplay.setFocus({focus: 'depth'})")
    r = page.evaluate("() => lfplay.focusAt(48, 48)")
    assert r["focus"] == "depth" and r["distance"] is not None and r["distance"] > 0  # still depth mode
    page.evaluate("() => lfplay.setFocus({focus: 'plane'})")
    r2 = page.evaluate("() => lfplay.focusAt(48, 48)")
    assert r2["focus"] == pytest.approx(r["distance"], rel=1e-6)  # a focus plane at the clicked depth
    view, panel = page.locator("#view").bounding_box(), page.locator("#panel").bounding_box()
    overlap_x = min(view["x"] + view["width"], panel["x"] + panel["width"]) - max(view["x"], panel["x"])
    overlap_y = min(view["y"] + view["height"], panel["y"] + panel["height"]) - max(view["y"], panel["y"])
    assert overlap_x <= 0 or overlap_y <= 0  # the view is never under the controls
    # looking away from the captured volume: the page says so
    page.evaluate("() => lfplay.setPose({position: [0, 0, 2.5], look_at: [0, 0, 5]})")
    page.wait_for_function("() => lfplay.stats().out_of_coverage && "
                           "/outside the captured volume/.test(document.getElementById('status').textContent)",
                           timeout=30000)
    page.evaluate("() => lfplay.setPose({position: [0, 0, 2.5], look_at: [0, 0, 0]})")
    page.wait_for_function("() => !lfplay.stats().out_of_coverage", timeout=30000)
    st = page.evaluate("() => lfplay.stats()")
    assert st["presents"] >= 1 and st["draws"] >= st["presents"]
    page.close()


# ------------------------------------------------------------------ browser decode, loop fade
FADE_RIG = {"kind": "planar", "nx": 3, "ny": 3, "spacing": [0.1, 0.1], "resolution": [32, 32], "fov_y_deg": 40.0,
            "position": [0, 0, 3], "look_at": [0, 0, 0]}
FADE_FRAMES, FADE_FPS = 6, 8.0
NO_WEBCODECS = "delete window.VideoDecoder; delete window.EncodedVideoChunk;"


@pytest.fixture(scope="module")
def fade(tmp_path_factory):
    """The sliding card scene (tests/playback/test_loop_blend.py's) as an H.264 4:2:0 video,
    two GOPs of three frames, its last frame cross-fading into frame 0 (loop_blend=1)."""
    import synthetic
    from lfplay.asset.writer import AssetWriter
    from lfplay.geometry.rig import load_rig

    rig = load_rig(FADE_RIG)
    out = tmp_path_factory.mktemp("webgl_fade") / "fade.lf"
    with AssetWriter(out, rig.cameras, rig.surface, rig_spec=rig.spec, fps=FADE_FPS, loop_blend=1,
                     color_encoding="video", codec="h264", pix_fmt="yuv420p", gop=3, crf=12) as w:
        for f in range(FADE_FRAMES):
            m = np.eye(4)
            m[0, 3] = 0.04 * f
            views = [synthetic.shoot(c, m) for c in rig.cameras]
            w.add_frame(np.stack([v[0] for v in views]), np.stack([v[1] for v in views]))
    server = serve(out)
    yield server
    server.close()


def _tiles(page, i: int) -> np.ndarray:
    b64 = page.evaluate("""async (i) => { const t = await lfplay._internals.colour(i); let s = "";
        for (let q = 0; q < t.length; q += 8192) s += String.fromCharCode.apply(null, t.subarray(q, q + 8192));
        return btoa(s); }""", i)
    return np.frombuffer(base64.b64decode(b64), np.uint8)


def _server_tiles(server, i: int) -> np.ndarray:
    return np.frombuffer(server.scene.frame_bytes(i, "colour"), np.uint8)


def test_server_offers_the_h264_stream_and_its_gops(fade, servers):
    v = fade.scene.scene_json()["video"]
    assert v["codec"].startswith("avc1.") and v["keys"] == [0, 3] and v["frames"] == FADE_FRAMES
    assert fade.scene.scene_json()["loop_blend"] == 1
    body = fade.scene.video.gop_bytes(3)
    n = int.from_bytes(body[:4], "little")
    head = json.loads(body[4:4 + n])
    assert sorted(f for f, _, _ in head) == [3, 4, 5] and head[0][:2] == [3, 1]  # decode order, the keyframe first
    assert len(body) == 4 + n + sum(size for _, _, size in head)
    with pytest.raises(KeyError):
        fade.scene.video.gop_bytes(4)  # not a keyframe
    assert servers["planar"].scene.scene_json()["video"] is None  # PNG tiles: nothing to decode


def test_browser_decodes_the_video_frame_exactly_after_seeks(fade, browser):
    page = _open(browser, fade)
    stats = page.evaluate("() => lfplay.stats()")
    if stats["decode"] != "browser":
        assert "decoded on the server" in page.inner_text("#status")
        pytest.skip(f"this Chromium cannot decode H.264 with WebCodecs: {stats['decode_why']}")
    assert "decoded in this browser" in page.inner_text("#status")
    for i in (4, 1, 5, 0, 3):  # across GOPs, backwards and forwards: each from its keyframe
        got, ref = _tiles(page, i), _server_tiles(fade, i)
        assert got.shape == ref.shape
        err = np.abs(got.astype(int) - ref)
        # the same Y'CbCr planes (H.264 decodes bit-exactly), converted to RGB here and by swscale
        assert psnr(got, ref) >= 40.0 and err.max() <= 16, (i, psnr(got, ref), err.max())
    assert page.evaluate("() => lfplay.stats().gops") >= 2
    page.close()


@pytest.mark.parametrize("decode", ["browser", "server"])
def test_page_mirrors_the_loop_fade_into_frame_0(fade, browser, decode):
    page = _open(browser, fade, scripts=[{"script": NO_WEBCODECS}] if decode == "server" else ())
    stats = page.evaluate("() => lfplay.stats()")
    if decode == "server":
        assert stats["decode"] == "server" and "decoded on the server" in page.inner_text("#status")
    elif stats["decode"] != "browser":
        pytest.skip(f"this Chromium cannot decode H.264 with WebCodecs: {stats['decode_why']}")
    player = fade.player
    pose = Pose((0.02, 0.01, 3.0))
    last = (FADE_FRAMES - 1) / FADE_FPS
    times = (last + 0.25 / FADE_FPS, last + 0.75 / FADE_FPS) if decode == "browser" else (last + 0.6 / FADE_FPS,)
    for t in times:
        w0 = player.loop_weight(t)
        assert 0 < w0 < 1
        for focus in ("depth", "plane"):
            _set(page, pose, 40.0, focus)
            page.evaluate("(t) => lfplay.setTime(t)", t)
            assert page.evaluate("() => lfplay.stats().loop_weight") == pytest.approx(w0, abs=1e-9)
            got = _pixels(page, "lfplay.frame({width: 40, height: 30})")
            ref = player.render(pose, 40, 30, 40.0, focus=focus, t=t)
            score = psnr(got[..., :3], u8(ref.rgb))
            assert score >= FLOOR[focus], f"{decode} t={t} {focus}: {score:.1f} dB"
            if focus == "depth":  # the fade is there: neither the last frame nor frame 0 alone
                alone = player.render(pose, 40, 30, 40.0, focus=focus, t=t, loop=False)
                assert psnr(got[..., :3], u8(alone.rgb)) < score
    page.close()
