"""The WebGL2 viewer (``lfplay.viewer.webgl``) in a real headless browser.

Debian's ``chromium`` (SwiftShader: WebGL2 on the CPU) driven by Playwright opens the page
on tiny assets built here (the synthetic planar card scene; sphere rigs facing in and out on
``lfplay.reference.sphere``'s object and room scenes) and reads ``window.lfplay.frame`` at
SIZE x SIZE from three poses each, with the focus plane and with depth-based focusing; each
frame is compared with ``Player.render`` of the same pose and settings. So are frames where
the kernels' corrective rules change most pixels: the focus-plane blend's reliability rule
(cameras that disagree) and the de-ringed Catmull-Rom sample of depth mode (sub-pixel lights
far brighter than the capture's range). Then: with WebGL2 taken away the page shows
server-rendered frames and says so; the server refuses foreign origins and hosts and, off
loopback, requests without the token.

The browser tests skip where Playwright or chromium is missing, unless
``LFPLAY_REQUIRE_BROWSER=1`` (CI sets it): then a missing piece is a failure.
"""

from __future__ import annotations

import http.client
import math
import os
import re
from pathlib import Path

import numpy as np
import pytest

from lfplay import Pose
from lfplay.asset.writer import AssetWriter
from lfplay.geometry.rig import load_rig
from lfplay.viewer.webgl import glsl_constants, kernel_constants, serve

import synthetic
from analytic_assets import planar_card, sphere
from headless import CHROMIUM, chromium, have, need, psnr, u8

ARGS = ["--no-sandbox", "--use-gl=swiftshader", "--enable-unsafe-swiftshader", "--headless=new",
        "--disable-background-networking", "--disable-component-update", "--no-first-run"]
SIZE = 256
FLOOR = {"plane": 38.0, "depth": 34.0}  # PSNR (dB) against Player.render
# the page does the kernels' arithmetic in float32: its frames are Player.render's but for
# rounding (a few pixels one 8-bit step off, where a value lies on a rounding boundary); a
# frame below this has drifted from the kernels
DRIFT = 60.0
NO_WEBGL2 = """(() => {
  const get = HTMLCanvasElement.prototype.getContext;
  HTMLCanvasElement.prototype.getContext = function (type, ...rest) {
    return type === "webgl2" ? null : get.call(this, type, ...rest);
  };
})();"""


# ------------------------------------------------------------------------------ assets
def _moved(pose: Pose, dx: float, dy: float, back: float) -> Pose:
    r = pose.rotation
    return Pose(pose.position + dx * r[:, 0] + dy * r[:, 1] + back * r[:, 2], pose.orientation)


def _poses(kind: str, player) -> tuple[float, list[Pose]]:
    """(vertical fov, three poses): the default one, one moved off it, one at or past the rig's
    edge (fallback and uncovered pixels)."""
    dp = player.default_pose
    if kind == "planar":
        return 40.0, [dp, _moved(dp, 0.03, -0.02, 0.2),
                      Pose.look_at((0.32, 0.12, 2.3), (0.8, 0.3, 0.0), (0, 1, 0))]
    if kind == "sphere_in":
        return 30.0, [dp, Pose.look_at((0.0, 0.3, 3.5), (0.0, 0.0, 0.0), (0, 1, 0)),
                      Pose.look_at((1.8, 0.2, 0.5), (-2.0, -1.0, 0.0), (0, 1, 0))]
    return 60.0, [dp, _moved(dp, 0.03, 0.02, 0.05), Pose.look_at((0.25, 0.02, 0.0), (1.0, -0.5, 0.4), (0, 1, 0))]


def _animated(root: Path) -> Path:
    """The card scene sliding along x, two frames at 8 fps."""
    rig = load_rig({"kind": "planar", "nx": 3, "ny": 3, "spacing": [0.1, 0.1], "resolution": [32, 32],
                    "fov_y_deg": 40.0, "position": [0.0, 0.0, 2.5], "look_at": [0.0, 0.0, 0.0]})
    out = root / "anim.lf"
    with AssetWriter(out, rig.cameras, rig.surface, rig_spec=rig.spec, fps=8.0) as w:
        for f in range(2):
            m = np.eye(4)
            m[0, 3] = 0.15 * f
            views = [synthetic.shoot(c, m) for c in rig.cameras]
            w.add_frame(np.stack([v[0] for v in views]), np.stack([v[1] for v in views]))
    return out


# sub-pixel lights on a dark plane (as tests/playback/test_deringing.py builds them): light centres
# on the plane z = 0, each a disc of radius LIGHT_R (a fraction of a texel) of radiance LIGHT,
# on a background of BG plus a faint texture
LIGHTS = np.array([[-0.15, 0.1], [0.05, -0.02], [0.2, 0.18], [-0.05, -0.2]])
LIGHT_R = 0.006
LIGHT = 50.0
BG = 0.05
LIGHTS_RIG = {"kind": "planar", "nx": 5, "ny": 5, "spacing": [0.08, 0.08], "resolution": [48, 48],
              "fov_y_deg": 40.0, "position": [0.0, 0.0, 2.0], "look_at": [0.0, 0.0, 0.0]}
LIGHTS_POSE = Pose.look_at((0.04, -0.03, 2.0), (0.04, -0.03, 0.0))  # between cameras: several blend


def _light_plane(cam):
    """rgb, z-depth of the lights' plane seen by ``cam``, 4x4 supersampled (a light covers part
    of a texel: in 8-bit tiles, a clipped one)."""
    from lfplay.geometry.camera import Camera

    k, ss = cam.intrinsics, 4
    o, d = Camera(cam.pose, k.scaled(k.width * ss, k.height * ss)).rays()
    p = o + d * (-o[..., 2] / d[..., 2])[..., None]
    col = BG + 0.01 * np.sin(40.0 * p[..., :1]) * np.ones(3)
    lit = np.zeros(p.shape[:-1], bool)
    for c in LIGHTS:
        lit |= np.hypot(p[..., 0] - c[0], p[..., 1] - c[1]) < LIGHT_R
    col = np.where(lit[..., None], LIGHT, col).reshape(k.height, ss, k.width, ss, 3).mean(axis=(1, 3))
    o, d = cam.rays()
    z = (-o[..., 2] / d[..., 2]) * (d @ cam.pose.forward)
    return col.astype(np.float32), z.astype(np.float32)


def _lights(root: Path, encoding: str) -> Path:
    """The lights' plane from LIGHTS_RIG: 8-bit PNG tiles (the lights clipped to 1.0) or float
    EXR ones (their radiance kept)."""
    rig = load_rig(LIGHTS_RIG)
    colour, depth = (np.stack(a) for a in zip(*[_light_plane(c) for c in rig.cameras]))
    out = root / f"lights_{encoding}.lf"
    with AssetWriter(out, rig.cameras, rig.surface, rig_spec=rig.spec, color_encoding=encoding) as w:
        w.add_frame(colour, depth)
    return out


def _near_lights(pose: Pose, size: int, fov: float, texels: float) -> np.ndarray:
    """Pixels of a size x size view at ``pose`` whose point on the lights' plane lies within
    ``texels`` capture texels (at the rig's distance) of a light's centre."""
    from lfplay.geometry.camera import Camera, Intrinsics

    o, d = Camera(pose, Intrinsics.from_fov(size, size, fov)).rays()
    p = o + d * (-o[..., 2] / d[..., 2])[..., None]
    half = math.tan(math.radians(LIGHTS_RIG["fov_y_deg"] / 2.0))
    texel = 2.0 * LIGHTS_RIG["position"][2] * half / LIGHTS_RIG["resolution"][1]
    dist = np.min([np.hypot(p[..., 0] - c[0], p[..., 1] - c[1]) for c in LIGHTS], axis=0)
    return dist < texels * texel


@pytest.fixture(scope="module")
def servers(tmp_path_factory):
    root = tmp_path_factory.mktemp("webgl")
    out = {"planar": serve(planar_card(root)), "sphere_in": serve(sphere(root, "in", count=60, resolution=32)),
           "sphere_out": serve(sphere(root, "out", count=60, resolution=32)), "anim": serve(_animated(root)),
           "lights_png": serve(_lights(root, "png")), "lights_exr": serve(_lights(root, "exr"))}
    yield out
    for s in out.values():
        s.close()


@pytest.fixture(scope="module")
def browser():
    need("Playwright", have("playwright"))
    need("chromium", os.path.exists(CHROMIUM))
    yield from chromium(ARGS)


def _open(browser, server, init_script: str | None = None, view: str = "16x16"):
    page = browser.new_page()
    errors = []
    page.on("pageerror", lambda e: errors.append(str(e)))
    if init_script:
        page.add_init_script(init_script)
    page.goto(server.url + ("&" if "?" in server.url else "?") + f"view={view}")
    page.evaluate("() => window.lfplay.ready")
    assert not errors, errors
    return page


def _frame(page, pose: Pose, fov: float, focus, size: int = SIZE, aperture: float | None = None) -> np.ndarray:
    """The page's frame (RGBA) at ``pose``; ``aperture``: the aperture radius (None: the default)."""
    data = page.evaluate(
        """async ([pos, rot, fov, focus, size, aperture]) => {
             lfplay.setPose({position: pos, rotation: rot, fov_y_deg: fov});
             lfplay.setFocus({focus: focus, aperture_radius: aperture});
             const f = await lfplay.frame({width: size, height: size});
             let s = "";
             for (let i = 0; i < f.data.length; i += 8192) s += String.fromCharCode.apply(null, f.data.subarray(i, i + 8192));
             return [f.width, f.height, btoa(s)];
           }""", [pose.position.tolist(), pose.rotation.reshape(-1).tolist(), fov, focus, size, aperture])
    import base64

    w, h, b64 = data
    return np.frombuffer(base64.b64decode(b64), np.uint8).reshape(h, w, 4)


# ----------------------------------------------------------------------------- browser
def _check(got, ref, what: str, floor: float, tmp_path) -> float:
    """PSNR of the page's frame ``got`` against Player.render's ``ref``, printed; below
    max(floor, DRIFT) both images go to tmp_path and the test fails."""
    assert got.shape == ref.rgb.shape[:2] + (4,) and (got[..., 3] == 255).all()
    score = psnr(got[..., :3], u8(ref.rgb))
    print(f"{what}: {score:.1f} dB (coverage 0.5: {np.mean(ref.coverage == 0.5):.3f}, "
          f"0: {np.mean(ref.coverage == 0):.3f})")
    need = max(floor, DRIFT)
    if score < need:
        import imageio.v3 as iio

        name = re.sub(r"\W+", "_", what)
        iio.imwrite(tmp_path / f"{name}.png", np.concatenate([got[..., :3], u8(ref.rgb)], 1))
    assert score >= need, f"{what}: {score:.1f} dB < {need} dB (images in {tmp_path})"
    return score


@pytest.mark.parametrize("focus", ["plane", "depth"])
@pytest.mark.parametrize("kind", ["planar", "sphere_in", "sphere_out"])
def test_webgl_frames_match_player_render(kind, focus, servers, browser, tmp_path):
    """Three poses, SIZE x SIZE: the page's WebGL2 frame against Player.render (PSNR floor per
    focus mode, and DRIFT)."""
    server = servers[kind]
    page = _open(browser, server)
    assert page.evaluate("() => lfplay.stats().renderer") == "webgl2"
    player = server.player
    fov, poses = _poses(kind, player)
    for q, pose in enumerate(poses):
        got = _frame(page, pose, fov, focus)
        ref = player.render(pose, SIZE, SIZE, fov, focus=focus)
        _check(got, ref, f"{kind} {focus} pose {q}", FLOOR[focus], tmp_path)
    st = page.evaluate("() => lfplay.stats()")
    assert st["renderer"] == "webgl2" and st["frames"] >= 3 and st["frame_ms"] > 0
    page.close()


@pytest.mark.parametrize("focus", [0.8, 0.5])
def test_webgl_matches_where_the_reliability_rule_moves_the_blend(focus, servers, browser, tmp_path, monkeypatch):
    """The planar card scene (its plane 2.5 from the rig, the card 1.5) with the focus plane
    far in front of both and an aperture of three camera spacings: the aperture's cameras see
    different surface points, and the reliability rule moves most pixels most of the way
    towards the nearest cameras' sample (its NumPy twin's t, recorded: above 1/2 at most
    pixels). The page's frame against Player.render, at the default pose and one off it."""
    import lfplay.reference.common as ref_common
    import lfplay.reference.planar as reference
    from lfplay.geometry.camera import Intrinsics

    server = servers["planar"]
    player = server.player
    alpha = 3.0 * server.scene.spacing
    fov, poses = _poses("planar", player)
    moved = []
    rule = ref_common.reliable

    def recorded(*args):
        rgb, t = rule(*args)
        moved.append(t)
        return rgb, t

    monkeypatch.setattr(ref_common, "reliable", recorded)
    page = _open(browser, server)
    for q, pose in enumerate(poses[:2]):
        moved.clear()
        ref = player.render(pose, SIZE, SIZE, fov, focus=focus, aperture_radius=alpha)
        twin = reference.render(player.asset.surface, player.asset.cameras, server.scene.state0.colour_tiles(), None,
                                pose, Intrinsics.from_fov(SIZE, SIZE, fov), focus=focus, alpha=alpha,
                                s=float(server.scene.settings["aperture_exponent"]))[0]
        assert psnr(u8(twin), u8(ref.rgb)) >= 50.0  # the twin renders this frame
        t = np.concatenate(moved)
        assert t.size == SIZE * SIZE and np.mean(t > 0.5) > 0.5, np.mean(t > 0.5)  # the rule moves most pixels
        got = _frame(page, pose, fov, focus, aperture=alpha)
        _check(got, ref, f"reliability focus {focus} pose {q} (t > 1/2: {np.mean(t > 0.5):.2f})", FLOOR["plane"],
               tmp_path)
    page.close()


@pytest.mark.parametrize("encoding", ["png", "exr"])
def test_webgl_matches_where_de_ringing_clamps(encoding, servers, browser, tmp_path):
    """Depth mode on sub-pixel lights of radiance LIGHT on a dark plane (8-bit tiles: clipped
    to 1.0; float tiles: kept), where Catmull-Rom's lobes would ring dark round every light:
    de-ringed, no pixel round them falls below the background's texture, and the lights stay
    lit. The page's frame against Player.render, at
    two zooms (the view upsamples the captures)."""
    server = servers[f"lights_{encoding}"]
    page = _open(browser, server)
    for fov in (30.0, 20.0):
        got = _frame(page, LIGHTS_POSE, fov, "depth")
        ref = server.player.render(LIGHTS_POSE, SIZE, SIZE, fov, focus="depth")
        ring = _near_lights(LIGHTS_POSE, SIZE, fov, 5.0) & ~_near_lights(LIGHTS_POSE, SIZE, fov, 0.5)
        assert ring.any() and got[ring][:, :3].min() / 255.0 >= BG - 0.015, got[ring][:, :3].min() / 255.0
        assert got[_near_lights(LIGHTS_POSE, SIZE, fov, 0.5)][:, :3].max() >= 254
        _check(got, ref, f"de-ringing {encoding} fov {fov:g}", FLOOR["depth"], tmp_path)
    page.close()


def test_set_time_draws_that_frame_of_an_animated_asset(servers, browser):
    server = servers["anim"]
    page = _open(browser, server)
    pose = server.player.default_pose
    shots = []
    for t in (0.0, 1.0 / 8.0):
        page.evaluate("(t) => lfplay.setTime(t)", t)
        got = _frame(page, pose, 40.0, "depth", 64)
        ref = server.player.render(pose, 64, 64, 40.0, focus="depth", t=t)
        assert psnr(got[..., :3], u8(ref.rgb)) >= max(FLOOR["depth"], DRIFT)
        shots.append(got)
    assert np.abs(shots[0].astype(int) - shots[1]).mean() > 1.0  # the card moved
    page.close()


def test_page_shows_the_renderer_and_frame_time(servers, browser, tmp_path):
    page = _open(browser, servers["planar"], view="192x144")
    page.wait_for_function("() => lfplay.stats().frames >= 1 && /ms/.test(document.getElementById('status').textContent)")
    text = page.inner_text("#status")
    assert "WebGL2" in text and re.search(r"\d+(\.\d+)? ms", text), text
    # a drag orbits the view: a new frame from another pose
    before = page.evaluate("() => lfplay.stats().frames")
    box = page.locator("#view").bounding_box()
    page.mouse.move(box["x"] + 90, box["y"] + 70)
    page.mouse.down()
    page.mouse.move(box["x"] + 120, box["y"] + 80, steps=3)
    page.mouse.up()
    page.wait_for_function(f"() => lfplay.stats().frames > {before}")
    page.screenshot(path=str(tmp_path / "webgl.png"))
    page.close()


def test_without_webgl2_the_page_shows_server_frames_and_says_so(servers, browser):
    server = servers["planar"]
    page = _open(browser, server, NO_WEBGL2)
    assert page.evaluate("() => lfplay.stats().renderer") == "server"
    page.wait_for_function("() => /server/.test(document.getElementById('status').textContent)")
    assert "WebGL2 is not available" in page.inner_text("#status")
    fov, poses = _poses("planar", server.player)
    got = _frame(page, poses[1], fov, "plane", 64)
    ref = server.player.render(poses[1], 64, 64, fov, focus="plane")
    assert psnr(got[..., :3], u8(ref.rgb)) >= 50.0
    page.close()


# ------------------------------------------------------------------------- no browser
def _get(server, path: str, headers: dict | None = None, host: str | None = None) -> int:
    c = http.client.HTTPConnection("127.0.0.1", server.port, timeout=30)
    try:
        c.putrequest("GET", path, skip_host=True)
        c.putheader("Host", host or f"127.0.0.1:{server.port}")
        for k, v in (headers or {}).items():
            c.putheader(k, v)
        c.endheaders()
        r = c.getresponse()
        r.read()
        return r.status
    finally:
        c.close()


def test_server_refuses_foreign_origins_and_hosts(servers):
    s = servers["planar"]
    assert s.url.startswith("http://127.0.0.1:") and "token" not in s.url
    assert _get(s, "/api/scene") == 200
    assert _get(s, "/api/scene", {"Origin": f"http://localhost:{s.port}"}, host=f"localhost:{s.port}") == 200
    assert _get(s, "/api/scene", {"Origin": "http://evil.example"}) == 403
    assert _get(s, "/api/frame/0/colour", {"Origin": "null"}) == 403
    assert _get(s, "/", host=f"evil.example:{s.port}") == 403  # DNS rebinding
    assert _get(s, "/", host="127.0.0.1:1") == 403
    assert _get(s, "/static/../webgl.py") == 404 and _get(s, "/api/frame/9/colour") == 404


def test_off_loopback_a_token_is_required(servers):
    s = serve(servers["planar"].player.asset.path, host="0.0.0.0")
    try:
        token = s.token
        assert token and s.url.endswith(f"?token={token}")
        host = f"192.0.2.1:{s.port}"  # any name the machine is reached by, with the token
        assert _get(s, "/api/scene", host=host) == 403
        assert _get(s, "/api/scene?token=wrong", host=host) == 403
        assert _get(s, f"/api/scene?token={token}", host=host) == 200
        assert _get(s, "/static/lfplay.js", {"Cookie": f"lfplay_token={token}"}, host=host) == 200
        assert _get(s, f"/api/scene?token={token}", {"Origin": "http://evil.example"}, host=host) == 403
    finally:
        s.close()


def test_constants_come_from_the_kernels():
    from lfplay.kernels import blend, common, reliability, sampling, search

    c = kernel_constants()
    assert c["FAR_DEPTH"] == common.FAR_DEPTH and c["FALLBACK_COVERAGE"] == common.FALLBACK_COVERAGE
    assert c["MIN_WEIGHT_FRACTION"] == blend.MIN_WEIGHT_FRACTION and c["EXTRA_SEARCH"] == search.EXTRA_SEARCH
    assert c["SPREAD_LO"] == reliability.SPREAD_LO and c["SPREAD_HI"] == reliability.SPREAD_HI
    assert c["NEAR_POWER"] == reliability.NEAR_POWER and c["SPREAD_LO2"] == reliability._LO2
    assert c["CLIPPED"] == sampling.CLIPPED and c["CLIP_CONTRAST"] == sampling.CLIP_CONTRAST
    block = glsl_constants(c)
    found = dict(re.findall(r"#define (\w+) (\S+)", block))
    assert set(found) == set(c)
    assert all(float(found[k]) == pytest.approx(v, rel=1e-8) for k, v in c.items())


def test_view_serves_webgl_by_default_and_server_on_request(monkeypatch, capsys, tmp_path):
    """``lfplay view``: the WebGL2 page unless ``--render server``; --host, --port and --no-token
    reach it as they reach the viser viewer (a token off loopback unless --no-token)."""
    import lfplay.viewer.app as app
    import lfplay.viewer.command as command
    import lfplay.viewer.webgl as webgl
    from lfplay.cli.app import build_parser, main

    assert build_parser().parse_args(["view", "x.lf"]).render == "webgl"
    started = []

    class FakeServer:
        def __init__(self, asset, host, port, token=None, device=None, no_token=False):
            started.append(dict(kind="webgl", host=host, port=port, token=token, no_token=no_token))
            self.url = f"http://{host}:{port}/" + (f"?token={token}" if token else "")

        def close(self):
            pass

    class FakeViewer:
        def __init__(self, player, host, port, size, record_dir, token, **kw):
            started.append(dict(kind="server", host=host, token=token))
            self.url = f"http://{host}:{port}/"

        def stop(self):
            pass

    class FakePlayer:
        def close(self):
            pass

    import lfplay.playback.player as player_mod

    monkeypatch.setattr(webgl, "serve", FakeServer)
    monkeypatch.setattr(app, "Viewer", FakeViewer)
    monkeypatch.setattr(app, "check_port", lambda h, p: None)
    monkeypatch.setattr(player_mod, "open", lambda *a, **k: FakePlayer())
    monkeypatch.setattr(command.time, "sleep", lambda s: (_ for _ in ()).throw(KeyboardInterrupt))
    assert main(["view", "x.lf", "--port", "9000", "--size", "320x240"]) == 0
    out = capsys.readouterr().out
    assert started[-1] == dict(kind="webgl", host="127.0.0.1", port=9000, token=None, no_token=False)
    assert "view=320x240" in out and "WebGL2" in out
    assert main(["view", "x.lf", "--host", "0.0.0.0"]) == 0
    out, err = capsys.readouterr()
    assert started[-1]["token"] and started[-1]["token"] in out and "warning" in err
    assert main(["view", "x.lf", "--host", "0.0.0.0", "--no-token"]) == 0
    assert started[-1]["token"] is None and started[-1]["no_token"] is True
    pytest.importorskip("viser")
    assert main(["view", "x.lf", "--render", "server"]) == 0
    assert started[-1] == dict(kind="server", host="127.0.0.1", token=None)
