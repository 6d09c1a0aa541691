"""The light field drawn on the viewer's own GPU: a small HTTP server for the WebGL2 page.

    server = serve("scene.lf")            # 127.0.0.1, any free port
    print(server.url)                     # open it in a browser
    server.close()

The page (``lfplay/viewer/static/``: no build step, nothing loaded from the internet) runs the
kernels' algorithm in a WebGL2 fragment shader, a thread per pixel: the planar or spherical
surface, the focus surface with the aperture weights (alpha - |x - c|)^s normalised by the
nearest camera and the focus-plane blend's reliability rule (towards the nearest cameras'
sample where the aperture's cameras disagree), depth-based focusing (the disparity march,
bisection and extra search against the cameras' depth; the depth-consistent sample, its
Catmull-Rom de-ringed), the one fallback order with its coverage, and the extension of
uncovered pixels. Where the browser has no WebGL2 (or no ``EXT_color_buffer_float``), the page shows
frames this server renders with ``Player.render`` (``/render``) and says so; so it does for
depth mode on planar assets whose depth search runs against depth proxies (the shader
searches the cameras' own depth).

What the server hands the page is what the kernels read, taken from the Player's own kernel
state (so both sides use one set of numbers): cameras relative to the rig origin (subtracted in
float64 on this side, as the kernels' host does), their surface coordinates, the lookup cells
(the planar grid, the sphere's cube-map lists for an aperture), the colour tiles and the
sanitised float32 depth tiles of each frame, the focus and search settings the Player would use
(default focus distance, camera spacing, default apertures, the depth mode's cross-validated
aperture and resampling weight), and the kernels' constants (``/constants.js``, generated from
the Python modules on every start: never copied numbers).

Endpoints (GET, but the export's POST):

- ``/`` and ``/static/NAME``: the page and its scripts and shaders (``static/``);
- ``/constants.js``: ``window.LFPLAY_CONSTANTS`` (numbers) and ``window.LFPLAY_GLSL_CONSTANTS``
  (a GLSL ``#define`` block), from ``lfplay.kernels`` and ``lfplay.playback``;
- ``/api/scene``: JSON, the rig, cameras, frames and settings (``scene_json``);
- ``/api/lookup?alpha=A``: JSON, the camera lookup lists for aperture radius A (sphere rigs
  build theirs per aperture; planar rigs have one grid);
- ``/api/frame/N/colour``: the colour tiles of frame N, (C, H, W, 3) row-major, uint8 for 8-bit
  assets (PNG or video atlases: the stored values, decoded here so that no browser colour
  management touches them), float32 little-endian for float (EXR) assets;
- ``/api/gop/K``: the stored packets of the colour video's GOP of keyframe K, in decode order,
  each tagged with its frame index (``BrowserVideo.gop_bytes``; only where ``scene.video``);
- ``/api/frame/N/depth``: (C, H, W) float32 little-endian z-depth, 'nothing there' as the
  kernels' FAR_DEPTH;
- ``/render?...``: one frame from ``Player.render`` as raw RGBA bytes, top row first (the
  server-rendered fallback; parameters in ``_render``);
- ``POST /api/export`` (JSON: ``path``, the keyframe JSON ``lfplay play --path`` reads,
  ``width``, ``height``, ``fov_y_deg``, ``focus``, optional ``fps``, ``aperture_radius``,
  ``aperture_exponent``): renders the path as ``lfplay play`` does (``render_path``) on a worker
  thread into a new MP4 in a folder this server made for its exports (removed on close; no
  other file is ever written), answering ``{"id": N}``; ``/api/export/N``: JSON ``{state:
  "running" | "done" | "failed", done, total, error}``; ``/api/export/N/file``: the finished
  MP4 as a download.

Animated assets: the page's frame at time t is the frame ``Player.render`` uses at t (frame
floor(t * fps), looped), and where the manifest has ``frames.loop_blend`` its last frames
cross-fade into frame 0 with ``Player.loop_weight``'s weight (``scene.loop_blend``), mixed
after each view's fill as ``Player.render`` mixes them. Where the colour is one H.264 stream
(``BrowserVideo``: ``scene.video`` gives the codec string, the ``avcC`` description and the
keyframes) and the browser's WebCodecs decodes it, the page decodes the atlas video itself from
the stored packets (``/api/gop/K``; a seek decodes from the keyframe at or before the frame)
and converts Y'CbCr to RGB as the Player does; else (FFV1, H.265, AV1, grouped streams, no
WebCodecs) each frame's colour tiles come from the Player's own decode
(``/api/frame/N/colour``). The page says which one runs, fetches the depth tiles alongside and
a few frames ahead while playing.

Cross-site protection: every request whose ``Host`` is not this server's own (``HOST:PORT``,
or a loopback alias ``localhost``, ``127.0.0.1``, ``[::1]`` with this port, when bound to
loopback) or whose ``Origin``, when present, is not ``http://`` + such a host, is refused with
HTTP 403. Bound to any other address than loopback, the server also requires a token: the
``token`` query parameter (printed in ``url``), after which the page keeps it in a
same-site cookie; a request without it gets HTTP 403.
"""

from __future__ import annotations

import json
import math
import shutil
import socket
import tempfile
import threading
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path
from urllib.parse import parse_qs, urlsplit

import numpy as np

from lfplay.viewer.guard import LOOPBACK_NAMES, is_loopback, new_token, token_ok
from lfplay.viewer.webgl_scene import SceneData

STATIC = Path(__file__).resolve().parent / "static"
CONTENT_TYPES = {".html": "text/html; charset=utf-8", ".js": "text/javascript; charset=utf-8",
                 ".glsl": "text/plain; charset=utf-8", ".css": "text/css; charset=utf-8"}
TOKEN_COOKIE = "lfplay_token"
MAX_RENDER_SIDE = 4096  # /render's largest width or height
MAX_POST_BYTES = 1 << 20  # the largest request body (an export's path JSON)
MAX_EXPORTS = 16  # finished exports kept (the oldest file goes first)


# --------------------------------------------------------------------------- constants
def kernel_constants() -> dict:
    """The numbers the page's shader and fill share with the kernels, read from the Python
    modules that define them (name -> value)."""
    from lfplay.kernels import blend, common, fill, lookup, planar, reliability, sampling, search, sphere
    from lfplay.playback import settings

    return {
        "FAR_DEPTH": float(common.FAR_DEPTH), "GRAZING_EPS": float(common.GRAZING_EPS),
        "FALLBACK_COVERAGE": float(common.FALLBACK_COVERAGE), "MIN_WEIGHT_FRACTION": float(blend.MIN_WEIGHT_FRACTION),
        "APERTURE2_SLACK": float(lookup.APERTURE2_SLACK), "OCCLUDER_SLACK": float(sampling.OCCLUDER_SLACK),
        "OCCLUDER_FLOOR": float(sampling.OCCLUDER_FLOOR), "CUBIC_MIN": float(sampling.CUBIC_MIN),
        "CLIPPED": float(sampling.CLIPPED), "CLIP_CONTRAST": float(sampling.CLIP_CONTRAST),
        "SPREAD_LO": float(reliability.SPREAD_LO), "SPREAD_HI": float(reliability.SPREAD_HI),
        # the squared spread threshold as the kernel holds it (3 SPREAD_LO^2, rounded once)
        "SPREAD_LO2": float(reliability._LO2), "NEAR_POWER": int(reliability.NEAR_POWER),
        "EXTRA_SEARCH": int(search.EXTRA_SEARCH), "EXTRA_CLEAR": int(search.EXTRA_CLEAR),
        "CLEAR_SHARE": float(search.CLEAR_SHARE), "SEGMENT_MARGIN": float(search.SEGMENT_MARGIN),
        "SEGMENT_SLACK_REL": float(planar.SEGMENT_SLACK_REL), "SEGMENT_SLACK_ABS": float(planar.SEGMENT_SLACK_ABS),
        "QUARTER_PI_INV": float(sphere.QUARTER_PI_INV), "OUTSIDE": float(sphere.OUTSIDE),
        "FILL_REACH": float(fill.REACH), "FILL_SLACK": float(fill.SLACK), "FILL_SPREAD": float(fill.SPREAD),
        "FILL_RADIUS": int(fill.RADIUS),
        "DEFAULT_APERTURE": float(settings.DEFAULT_APERTURE), "DEFAULT_EXPONENT": float(settings.DEFAULT_EXPONENT),
        "DEFAULT_ITERATIONS": int(settings.DEFAULT_ITERATIONS),
    }


def glsl_constants(consts: dict) -> str:
    """``#define`` lines for ``kernel_constants`` (floats with a decimal point and exponent, as GLSL wants)."""
    lines = []
    for k, v in consts.items():
        lines.append(f"#define {k} {v:d}" if isinstance(v, int) else f"#define {k} {v:.9e}")
    return "\n".join(lines) + "\n"


def constants_js() -> str:
    c = kernel_constants()
    return (f"window.LFPLAY_CONSTANTS = {json.dumps(c)};\n"
            f"window.LFPLAY_GLSL_CONSTANTS = {json.dumps(glsl_constants(c))};\n")


# ----------------------------------------------------------------------------- server
class WebGLServer:
    """The page's HTTP server on its own thread (``serve``). Attributes: ``url`` (with the token
    where one is required), ``host``, ``port``, ``token`` (None on loopback without one)."""

    def __init__(self, asset_path, host: str = "127.0.0.1", port: int = 0, token: str | None = None,
                 device: str | None = None, no_token: bool = False):
        from lfplay.playback.player import open as open_player

        self.player = open_player(asset_path, device=device)
        try:
            self.scene = SceneData(self.player)
        except BaseException:
            self.player.close()
            raise
        self._render_lock = self.scene.lock  # one lock for every use of the player
        self._exports: dict[int, dict] = {}
        self._export_dir: Path | None = None
        self.loopback = is_loopback(host)
        self.token = token if (token or self.loopback or no_token) else new_token()
        self.host = host
        self._constants = constants_js().encode()
        handler = type("Handler", (_Handler,), {"app": self})
        server_cls = ThreadingHTTPServer
        if ":" in host:  # an IPv6 address
            server_cls = type("Server6", (ThreadingHTTPServer,), {"address_family": socket.AF_INET6})
        self.httpd = server_cls((host.strip("[]"), int(port)), handler)
        self.httpd.daemon_threads = True
        self.port = int(self.httpd.server_address[1])
        shown = f"[{host.strip('[]')}]" if ":" in host else host
        self.url = f"http://{shown}:{self.port}/" + (f"?token={self.token}" if self.token else "")
        self._thread = threading.Thread(target=self.httpd.serve_forever, name="lfplay-webgl", daemon=True)
        self._thread.start()

    def allowed_hosts(self) -> set[str]:
        """Host header values this server answers to (loopback binding; any host else, with the token)."""
        hosts = {f"{self.host}:{self.port}", f"[{self.host.strip('[]')}]:{self.port}"}
        if self.loopback:
            hosts |= {f"{n}:{self.port}" for n in LOOPBACK_NAMES}
        return hosts

    def close(self) -> None:
        """Stop serving, wait for running exports, remove the exports' folder, close the player."""
        self.httpd.shutdown()
        self.httpd.server_close()
        self._thread.join(timeout=5)
        for job in list(self._exports.values()):
            job["cancel"] = True
            job["thread"].join(timeout=60)
        if self._export_dir is not None:
            shutil.rmtree(self._export_dir, ignore_errors=True)
        self.player.close()

    def start_export(self, req: dict) -> int:
        """Check an export request (``POST /api/export``) and start it on a worker thread; its id."""
        from lfplay.geometry.paths import path_from_json

        if not isinstance(req, dict):
            raise ValueError("expected a JSON object")
        path = path_from_json(req.get("path"), "path", up=self.player.up)
        w, h = (int(_num({"v": [req.get(k)]}, "v")) for k in ("width", "height"))
        if not (1 <= w <= MAX_RENDER_SIDE and 1 <= h <= MAX_RENDER_SIDE):
            raise ValueError(f"width, height: expected 1 to {MAX_RENDER_SIDE}")
        fov = _num({"v": [req.get("fov_y_deg", 40.0)]}, "v")
        fps = _num({"v": [req.get("fps") or self.player.fps]}, "v")
        if not (0 < fov < 180 and fps > 0):
            raise ValueError("fov_y_deg: expected 0 to 180, fps: expected a positive number")
        focus = req.get("focus", "plane")
        if focus not in ("plane", "depth"):
            focus = _num({"v": [focus]}, "v")
        if focus == "depth" and not self.player.asset.has_depth:
            raise ValueError("focus 'depth': this asset has no depth")
        kw = {k: _num({"v": [req[k]]}, "v") for k in ("aperture_radius", "aperture_exponent")
              if req.get(k) is not None}
        times = path.sample_times(fps)
        with self._render_lock:
            running = [j for j in self._exports.values() if j["state"] == "running"]
            if running:
                raise ValueError("an export is running: wait for it to finish")
            if self._export_dir is None:
                self._export_dir = Path(tempfile.mkdtemp(prefix="lfplay-view-exports-"))
            done = sorted(k for k, j in self._exports.items() if j["state"] != "running")
            while len(done) >= MAX_EXPORTS:
                old = self._exports.pop(done.pop(0))
                old["file"].unlink(missing_ok=True)
            jid = max(self._exports, default=0) + 1
            job = {"state": "running", "done": 0, "total": int(len(times)), "error": None, "cancel": False,
                   "file": self._export_dir / f"export-{jid}.mp4"}
            self._exports[jid] = job

        def work():
            try:
                render_path(self.player, path, job["file"], width=w, height=h, fov_y_deg=fov, focus=focus, fps=fps,
                            lock=self._render_lock, progress=job, **kw)
                job["state"] = "done"
            except Exception as e:  # the page shows it
                job["state"], job["error"] = "failed", str(e) or type(e).__name__
                job["file"].unlink(missing_ok=True)

        job["thread"] = threading.Thread(target=work, name=f"lfplay-export-{jid}", daemon=True)
        job["thread"].start()
        return jid

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def serve(asset_path, host: str = "127.0.0.1", port: int = 0, token: str | None = None,
          device: str | None = None, no_token: bool = False) -> WebGLServer:
    """Serve the WebGL2 viewer of the asset at ``asset_path`` on ``host:port`` (0: any free port)
    and return the running server (``.url``, ``.close()``). Bound to anything but loopback, a
    token is required (``token``, else a random one, in ``.url``) unless ``no_token`` (as
    ``lfplay view --no-token``: anyone who reaches the address may use it); with a ``token`` on
    loopback, it is required there too. ``device``: where the server-rendered fallback's and
    the exports' kernels run (``lfplay.device.resolve``)."""
    return WebGLServer(asset_path, host, port, token, device, no_token)


def render_path(player, path, out, *, width: int, height: int, fov_y_deg: float, focus, fps: float,
                aperture_radius=None, aperture_exponent=None, lock=None, progress: dict | None = None) -> Path:
    """Render the camera path ``path`` (``lfplay.geometry.paths.CameraPath``) to the video
    ``out`` as ``lfplay play --path`` does: its frame times (``sample_times(fps)``), the pose at
    each, asset time ``t - path.start``, ``Player.render`` with the player's default depth
    iterations and resampling (in depth focus each frame's search seeded by the last frame's,
    play's default), ``open_output`` (written beside and renamed when complete).
    ``lock``: held around each frame's render; ``progress``: a dict whose ``done`` counts the
    frames written (a true ``cancel`` there stops the export with an error)."""
    from lfplay.errors import Error
    from lfplay.playback.output import open_output
    from lfplay.playback.settings import DEFAULT_ITERATIONS

    kw = dict(width=width, height=height, fov_y_deg=fov_y_deg, focus=focus, aperture_radius=aperture_radius,
              aperture_exponent=aperture_exponent, iterations=DEFAULT_ITERATIONS, resample="auto")
    times = path.sample_times(fps)
    if focus == "depth":
        from lfplay.playback.temporal import TemporalDepth

        kw["temporal"] = TemporalDepth()
    with open_output(out, fps=fps) as video:
        for t in times:
            if progress is not None and progress.get("cancel"):
                raise Error("export cancelled: the server is closing")
            with lock if lock is not None else _nolock():
                f = player.render(path.pose_at(t), t=float(t - path.start), **kw)
            video.write(f.rgb)
            if progress is not None:
                progress["done"] += 1
    return Path(out)


class _nolock:
    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False


class _Handler(BaseHTTPRequestHandler):
    app: WebGLServer = None
    server_version = "lfplay"
    protocol_version = "HTTP/1.1"

    def log_message(self, fmt, *args):  # quiet: the CLI prints the URL, errors go back as status codes
        pass

    def _send(self, code: int, body: bytes, ctype: str = "text/plain; charset=utf-8", headers: dict | None = None):
        self.send_response(code)
        self.send_header("Content-Type", ctype)
        self.send_header("Content-Length", str(len(body)))
        self.send_header("Cache-Control", "no-store")
        self.send_header("X-Content-Type-Options", "nosniff")
        self.send_header("Referrer-Policy", "no-referrer")
        for k, v in (headers or {}).items():
            self.send_header(k, v)
        self.end_headers()
        self.wfile.write(body)

    def _allowed(self, query: dict) -> tuple[bool, str]:
        app = self.app
        host = self.headers.get("Host", "")
        if app.loopback and host not in app.allowed_hosts():
            return False, "foreign Host"
        origin = self.headers.get("Origin")
        if origin is not None and origin != f"http://{host}":
            return False, "foreign Origin"
        if app.token and not token_ok(app.token, query, self.headers.get("Cookie"), TOKEN_COOKIE):
            return False, "missing or wrong token"
        return True, ""

    def do_POST(self):  # noqa: N802 - http.server's name
        """``/api/export`` only, with a JSON body (``application/json``: another site's form
        cannot send one without the Origin check refusing it)."""
        parts = urlsplit(self.path)
        query = parse_qs(parts.query)
        ok, why = self._allowed(query)
        n = int(self.headers.get("Content-Length") or 0)
        if not ok:
            self._send(403, f"forbidden: {why}\n".encode())
            self.close_connection = True
            return
        if parts.path != "/api/export":
            self._send(405, b"POST only to /api/export\n", headers={"Allow": "GET"})
            self.close_connection = True
            return
        if not (self.headers.get("Content-Type") or "").startswith("application/json") or not 0 < n <= MAX_POST_BYTES:
            self._send(400, f"expected a JSON body of at most {MAX_POST_BYTES} bytes\n".encode())
            self.close_connection = True
            return
        body = self.rfile.read(n)
        from lfplay.errors import Error

        try:
            import lfplay.validate as V

            jid = self.app.start_export(V.parse_json(body.decode("utf-8"), "export request"))
        except (Error, ValueError, UnicodeDecodeError) as e:
            self._send(400, f"{e}\n".encode())
            return
        self._send(200, json.dumps({"id": jid}).encode(), "application/json")

    def do_GET(self):  # noqa: N802 - http.server's name
        parts = urlsplit(self.path)
        query = parse_qs(parts.query)
        ok, why = self._allowed(query)
        if not ok:
            self._send(403, f"forbidden: {why}\n".encode())
            return
        try:
            self._route(parts.path, query)
        except (KeyError, ValueError) as e:
            self._send(404 if isinstance(e, KeyError) else 400, f"{type(e).__name__}: {e}\n".encode())
        except Exception as e:  # an lfplay.Error from a render, or a decode failure: the page shows it
            from lfplay.errors import Error

            if not isinstance(e, Error):
                raise
            self._send(500, f"{e}\n".encode())

    def _route(self, path: str, query: dict):
        app = self.app
        if path in ("/", "/index.html"):
            headers = {}
            if app.token:
                headers["Set-Cookie"] = f"{TOKEN_COOKIE}={app.token}; Path=/; HttpOnly; SameSite=Strict"
            self._send(200, (STATIC / "index.html").read_bytes(), CONTENT_TYPES[".html"], headers)
        elif path.startswith("/static/"):
            name = path[len("/static/"):]
            files = {p.name: p for p in STATIC.iterdir() if p.is_file() and p.suffix in CONTENT_TYPES}
            if name not in files:
                raise KeyError(name)
            self._send(200, files[name].read_bytes(), CONTENT_TYPES[files[name].suffix])
        elif path == "/constants.js":
            self._send(200, app._constants, CONTENT_TYPES[".js"])
        elif path == "/api/scene":
            self._send(200, json.dumps(app.scene.scene_json()).encode(), "application/json")
        elif path == "/api/lookup":
            alpha = _num(query, "alpha", app.scene.settings["aperture_radius"])
            if not (math.isfinite(alpha) and alpha > 0):
                raise ValueError(f"alpha: expected a positive number, got {alpha!r}")
            self._send(200, json.dumps(app.scene.lookup(alpha)).encode(), "application/json")
        elif path.startswith("/api/frame/"):
            rest = path[len("/api/frame/"):].split("/")
            if len(rest) != 2 or not rest[0].isdigit() or rest[1] not in ("colour", "depth"):
                raise KeyError(path)
            self._send(200, app.scene.frame_bytes(int(rest[0]), rest[1]), "application/octet-stream")
        elif path.startswith("/api/gop/"):
            rest = path[len("/api/gop/"):]
            if not rest.isdigit() or app.scene.video is None:
                raise KeyError(path)
            self._send(200, app.scene.video.gop_bytes(int(rest)), "application/octet-stream")
        elif path == "/render":
            self._render(query)
        elif path.startswith("/api/export/"):
            rest = path[len("/api/export/"):].split("/")
            if not rest[0].isdigit() or int(rest[0]) not in app._exports or len(rest) > 2 or rest[1:] not in ([], ["file"]):
                raise KeyError(path)
            job = app._exports[int(rest[0])]
            if len(rest) == 1:
                self._send(200, json.dumps({k: job[k] for k in ("state", "done", "total", "error")}).encode(),
                           "application/json")
            elif job["state"] != "done":
                raise KeyError("not finished")
            else:
                self._send(200, job["file"].read_bytes(), "video/mp4",
                           {"Content-Disposition": f'attachment; filename="lfplay-path-{rest[0]}.mp4"'})
        else:
            raise KeyError(path)

    def _render(self, query: dict):
        """``/render?px,py,pz`` (world position), ``rot`` (9 numbers, world_from_camera row by
        row), ``w``, ``h``, ``fov`` (vertical, degrees), ``focus`` ("plane", "depth" or a
        distance), optional ``aperture``, ``exponent``, ``t``: ``Player.render``'s frame as RGBA
        bytes, top row first (the values PNG output writes: ``to_uint8`` of the render)."""
        from lfplay.asset.images import to_uint8
        from lfplay.geometry.pose import Pose, matrix_to_quat

        app = self.app
        pos = [_num(query, k) for k in ("px", "py", "pz")]
        rot = np.array([float(v) for v in (query.get("rot") or [""])[0].split(",")], np.float64)
        if rot.shape != (9,) or not np.isfinite(rot).all():
            raise ValueError("rot: expected 9 comma-separated numbers")
        u, _, vt = np.linalg.svd(rot.reshape(3, 3))  # the nearest rotation (the page sends float64 rounding)
        r = u @ vt
        w, h = int(_num(query, "w")), int(_num(query, "h"))
        if not (1 <= w <= MAX_RENDER_SIDE and 1 <= h <= MAX_RENDER_SIDE):
            raise ValueError(f"w, h: expected 1 to {MAX_RENDER_SIDE}")
        focus = (query.get("focus") or ["plane"])[0]
        if focus not in ("plane", "depth"):
            focus = float(focus)
        kw = {}
        if "aperture" in query:
            kw["aperture_radius"] = _num(query, "aperture")
        if "exponent" in query:
            kw["aperture_exponent"] = _num(query, "exponent")
        with app._render_lock:
            f = app.player.render(Pose(pos, matrix_to_quat(r)), w, h, _num(query, "fov", 40.0), focus=focus,
                                  t=_num(query, "t", 0.0), **kw)
        rgba = np.empty((h, w, 4), np.uint8)
        rgba[..., :3] = to_uint8(f.rgb)
        rgba[..., 3] = 255
        self._send(200, rgba.tobytes(), "application/octet-stream", {"X-Lfplay-Ms": f"{f.ms:.3f}"})


def _num(query: dict, key: str, default: float | None = None) -> float:
    v = query.get(key)
    if not v:
        if default is None:
            raise ValueError(f"{key}: missing")
        return float(default)
    x = float(v[0])
    if not math.isfinite(x):
        raise ValueError(f"{key}: expected a finite number, got {v[0]!r}")
    return x
