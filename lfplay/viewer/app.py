"""The web viewer: a viser server whose browser cameras drive ``lfplay.Session`` renders.

Each browser tab is a client with its own camera, controls and Session. A camera change
submits a preview request (the session drops any request still waiting, so no stale pose
queues); the session sizes previews from their measured cost for ``PREVIEW_FPS`` a second,
and once the camera rests it refines the newest pose in passes, each sent as it finishes,
a pass in progress abandoned the moment the camera moves again (``lfplay.playback.session``).
Every finished frame is sent to that tab as the background image at once (the message is
flushed rather than left for viser's send window) and, with ``stats``, logged as one JSON
line (``StatsLog``). The kernels compile and the capture's one-off choices are made on a
thread while the page is served; until then each tab's panel says what is happening.
"""

from __future__ import annotations

import json
import math
import os
import socket
import threading
import time
from collections import deque
from pathlib import Path

import numpy as np

from lfplay.errors import Error
from lfplay.geometry.pose import Pose
from lfplay.geometry.surfaces import typical_spacing
from lfplay.playback.player import Player
from lfplay.playback.settings import DEFAULT_APERTURE
from lfplay.playback.session import Session
from lfplay.viewer.convert import (PathRecorder, display_image, focus_distance_at, pose_from_viser, ray_depth_at, render_size,
                      viser_from_pose)

# previews while the camera moves: sized from their measured cost to come PREVIEW_FPS a second,
# up to the full size (a fast device previews at full size)
PREVIEW_FPS = 30.0
PREVIEW_MAX_SCALE = 1.0
REFINE_AFTER = 0.1  # seconds of rest before the full-size render
MAX_FRUSTUMS = 400  # bigger rigs are drawn as points


def record_folder(record_dir) -> Path:
    """``--record-dir``: an existing folder (its real path); recordings are written only inside it."""
    p = Path(record_dir).expanduser()
    if not p.is_dir():
        raise Error(f"--record-dir {record_dir}: not a folder (give an existing folder for recorded paths)")
    return Path(os.path.realpath(p))


def check_port(host: str, port: int) -> None:
    """Raise ``lfplay.Error`` when ``host:port`` cannot be bound (in use, or a bad host)."""
    if not (isinstance(port, int) and 0 <= port <= 65535):
        raise Error(f"--port: expected 0..65535, got {port!r}")
    try:
        infos = socket.getaddrinfo(host, port, type=socket.SOCK_STREAM)
    except socket.gaierror as e:
        raise Error(f"--host {host}: cannot resolve ({e.strerror})") from None
    fam, _, _, _, addr = infos[0]
    s = socket.socket(fam, socket.SOCK_STREAM)
    try:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)  # as the server binds: TIME_WAIT is no conflict
        s.bind(addr)
    except OSError as e:
        if port and e.errno in (98, 48, 10048):  # EADDRINUSE on Linux, macOS, Windows
            raise Error(f"--port {port}: address {host}:{port} is already in use (choose another with --port)") from None
        raise Error(f"--host {host} --port {port}: cannot listen there ({e.strerror or e})") from None
    finally:
        s.close()


class Viewer:
    """Serves ``player`` to browsers at ``url``.

    Args:
        player: an opened :class:`lfplay.Player`.
        host, port: where to listen (port 0: any free port).
        size: (width, height) box of the full-size render; the render takes the browser
            canvas' aspect inside it.
        record_dir: folder for recorded camera paths.
    """

    def __init__(self, player: Player, host: str = "127.0.0.1", port: int = 8080, size=(512, 512),
                 record_dir=".", verbose: bool = False, token: str | None = None, stats=None):
        import viser

        from lfplay.viewer.guard import Guard

        check_port(host, port)
        self.player = player
        self.asset = player.asset
        self.size = (int(size[0]), int(size[1]))
        self.record_dir = record_folder(record_dir)
        a = self.asset
        self.need_depth = a.has_depth
        st = player.state(0, need_depth=self.need_depth)  # a corrupt first frame fails here, before serving
        self.spacing = float(st.spacing)
        self.default_pose = player.default_pose
        self.up = np.asarray(self.default_pose.up, np.float64)
        self.fov_deg = float(a.cameras[len(a.cameras) // 2].intrinsics.fov_y_deg)
        self.focus_default = float(player.focus_distance)
        if a.depth_range:
            near, far = a.depth_range
        else:
            near, far = 0.5 * self.focus_default, 2.0 * self.focus_default
        self.focus_range = (max(1e-3, 0.5 * near), 2.0 * far if math.isfinite(far) else 4.0 * self.focus_default)
        self.stats_log = StatsLog(stats) if stats is not None else None
        self.ready = threading.Event()  # kernels compiled and the capture's one-off choices made
        self.status = "starting"  # what the page says until ready
        from lfplay import kernel_cache
        from lfplay.warmup import modules

        modules()  # every kernel module imported: warmup compiles all of them, the estimate counts them all
        self._todo = kernel_cache.pending(player.device)
        if not self._todo:  # nothing to compile: load before serving, so the page loads on a quiet machine
            self._load()
            self.ready.set()

        self.guard = Guard(host, port, token)  # the websocket's Origin, and the token where there is one
        with self.guard.serving():
            self.server = viser.ViserServer(host=host, port=port, label="lfplay", verbose=verbose)
        self.guard.port = self.server.get_port()
        if port and self.server.get_port() != port:  # viser moves to the next free port; we do not
            self.server.stop()
            raise Error(f"--port {port}: address {host}:{port} is already in use (choose another with --port)")
        self.host, self.port = host, self.server.get_port()
        self.server.scene.set_up_direction(tuple(float(v) for v in self.up))
        self.server.scene.world_axes.visible = False
        cam = self.server.initial_camera
        look = self.default_pose.position + self.default_pose.forward * self._look_distance()
        cam.position = tuple(float(v) for v in self.default_pose.position)
        cam.look_at = tuple(float(v) for v in look)
        cam.up = tuple(float(v) for v in self.up)
        cam.fov = math.radians(self.fov_deg)
        self.clients: dict[int, ClientView] = {}
        self._lock = threading.Lock()
        self._closed = False
        self.server.on_client_connect(self._connect)
        self.server.on_client_disconnect(self._disconnect)
        self._ticker = threading.Thread(target=self._tick, name="lfplay-viewer-play", daemon=True)
        self._ticker.start()
        if not self.ready.is_set():
            self._warmer = threading.Thread(target=self._warm, name="lfplay-viewer-warm", daemon=True)
            self._warmer.start()

    @property
    def url(self) -> str:
        host = "127.0.0.1" if self.host in ("0.0.0.0", "") else self.host
        token = f"/?token={self.guard.token}" if self.guard.token else ""
        return f"http://{host}:{self.port}{token}"

    def _look_distance(self) -> float:
        s = self.asset.surface
        if s.kind == "sphere" and s.facing == "in":
            return float(np.linalg.norm(self.default_pose.position - s.center))
        return self.focus_default

    def _load(self) -> None:
        """The capture's one-off choices (noise estimate, depth aperture) and frame 0 decoded,
        each kernel the first frame needs loaded, so the first browser's first frame costs a
        frame and nothing more."""
        for focus in (["depth"] if self.need_depth else []) + [self.focus_default]:
            self.player.render(self.default_pose, 16, 16, self.fov_deg, focus=focus)

    def _warm(self) -> None:
        """Where kernels are not in Warp's cache, on its own thread while the page is served:
        compile them (``lfplay.warmup``; the page says how long it expects), then ``_load``.
        Tabs that connect meanwhile wait for ``ready``. (With a warm cache ``__init__`` loads
        before serving instead: the page's own load then has the machine to itself.)"""
        from lfplay import kernel_cache
        from lfplay.warmup import warmup

        try:
            cores = max(1, os.cpu_count() or 1)
            est = kernel_cache.SECONDS_PER_MODULE * len(self._todo) / cores
            self._say(f"compiling {len(self._todo)} kernel modules (first run on this machine only), about {est:.0f} s")
            kernel_cache.notice(self.player.device, "viewer")
            warmup(self.player.device)
            self._say("loading the light field")
            self._load()
        except Error as e:  # the tabs show it; rendering will say it again on each frame
            self._say(f"cannot render: {e}")
        with self._lock:
            self.status = ""
            self.ready.set()
            views = list(self.clients.values())
        for v in views:
            v.begin()

    def _say(self, text: str) -> None:
        """The page's status line until the kernels are ready (every tab)."""
        with self._lock:
            self.status = text
            views = list(self.clients.values())
        for v in views:
            v.show_status(text)

    def _connect(self, client) -> None:
        view = ClientView(self, client)
        with self._lock:
            if self._closed:
                return
            self.clients[client.client_id] = view
            ready, status = self.ready.is_set(), self.status
        view.start()
        if ready:
            view.begin()
        else:
            view.show_status(status)

    def _disconnect(self, client) -> None:
        with self._lock:
            view = self.clients.pop(client.client_id, None)
        if view is not None:
            view.close()

    def _tick(self) -> None:
        """Advance the clock of every playing tab, at the asset's frame rate."""
        dt = 1.0 / max(1.0, min(self.player.fps, 60.0))
        while not self._closed:
            time.sleep(dt)
            with self._lock:
                views = list(self.clients.values())
            for v in views:
                v.tick()

    def stop(self) -> None:
        with self._lock:
            self._closed = True
            views = list(self.clients.values())
            self.clients.clear()
        for v in views:
            v.close()
        self.server.stop()
        if self.stats_log is not None:
            self.stats_log.close()


def check_stats_path(path) -> Path:
    """``--stats FILE``: a file that can be appended to (a new one in an existing folder, or
    an existing regular file); raises ``lfplay.Error`` naming the option."""
    p = Path(path).expanduser()
    if p.is_dir():
        raise Error(f"--stats {path}: is a folder (give a file name for the JSON lines)")
    if p.exists() and not p.is_file():
        raise Error(f"--stats {path}: not a regular file")
    if not p.parent.is_dir():
        raise Error(f"--stats {path}: folder {p.parent} does not exist")
    return p


class StatsLog:
    """``--stats FILE``: one JSON line per image sent to a browser (``Viewer.stats_log``).

    Fields: ``t_pose`` (when the server received the camera pose the image answers,
    ``time.time()`` seconds), ``t_sent`` (when the image was handed to the browser's
    connection, same clock), ``width``, ``height``, ``kind`` ("preview" while the camera
    moves, "refine" at rest), ``final`` (the last refinement of that pose), ``render_ms``
    and ``client`` (the tab's id). Lines are flushed as written, so a reader sees each
    image as it goes."""

    def __init__(self, path):
        self.path = check_stats_path(path)
        try:
            self._f = open(self.path, "a", encoding="utf-8")  # noqa: SIM115 - closed by close()
        except OSError as e:
            raise Error(f"--stats {path}: cannot open for writing ({e.strerror or e})") from None
        self._lock = threading.Lock()

    def write(self, record: dict) -> None:
        line = json.dumps(record, separators=(",", ":"))
        with self._lock:
            if not self._f.closed:
                self._f.write(line + "\n")
                self._f.flush()

    def close(self) -> None:
        with self._lock:
            self._f.close()


class ClientView:
    """One browser tab: its camera, controls, Session and recorded path."""

    def __init__(self, viewer: Viewer, client):
        self.v = viewer
        self.client = client
        self.player = viewer.player
        a = viewer.asset
        self.frames = a.frames
        self.frame_index = 0
        self.playing = False
        self._play_start = (0.0, 0)  # (wall time, frame) when play started
        self.recorder: PathRecorder | None = None
        self._rec_start = 0.0
        self.frames_sent = 0
        self.last_sent = None  # (uint8 image, Frame, Session.latest_request) of the newest frame sent
        self._times = deque(maxlen=20)
        self.last_recording: Path | None = None
        self._quiet = False  # True while the server itself sets a control
        self._lock = threading.Lock()
        self._closed = False
        self._begun = False  # the first frame was asked for (the viewer was ready)
        self._rig_nodes = []
        self._build_gui()
        focus = "depth" if viewer.need_depth else viewer.focus_default
        self._t_pose: dict[int, float] = {}  # request seq -> time.time() the server got its pose
        self.session = Session(self.player, *viewer.size, viewer.fov_deg, preview_scale=PREVIEW_MAX_SCALE,
                               preview_fps=PREVIEW_FPS, refine_after=REFINE_AFTER, hold_errors=True, on_frame=self._on_frame,
                               on_error=lambda m: self._message(f"{m} (showing the last good frame)"), focus=focus)

    # ------------------------------------------------------------------------- GUI
    def _build_gui(self) -> None:
        gui, v = self.client.gui, self.v
        self.stats_md = gui.add_markdown("starting ...")
        self.message_md = gui.add_markdown("")
        if self.frames > 1:
            with gui.add_folder("Time"):
                self.play_btn = gui.add_button("Play")
                self.time_slider = gui.add_slider("Frame", 0, self.frames - 1, 1, 0,
                                                  hint=f"{self.frames} frames at {self.player.fps:g} fps")
            self.play_btn.on_click(lambda _: self._toggle_play())
            self.time_slider.on_update(self._on_time)
        else:
            self.play_btn = self.time_slider = None
        with gui.add_folder("Focus"):
            modes = ("depth", "plane") if v.need_depth else ("plane",)
            self.focus_mode = gui.add_dropdown("Focus mode", modes, initial_value=modes[0])
            lo, hi = v.focus_range
            step = 10 ** math.floor(math.log10(max((hi - lo) / 500, 1e-6)))
            self.focus_dist = gui.add_slider("Focus distance", float(lo), float(hi), float(step),
                                             float(min(max(v.focus_default, lo), hi)),
                                             hint="focus plane (or sphere) distance from the rig surface")
            self.click_focus = gui.add_checkbox("Click to focus", True,
                                                hint="a click sets the focus plane to the depth under the cursor")
        with gui.add_folder("Aperture"):
            sp = v.spacing
            self.aperture = gui.add_slider("Radius", float(0.1 * sp), float(8 * sp), float(0.01 * sp),
                                           float(DEFAULT_APERTURE * sp), hint="world units on the rig surface")
            self.exponent = gui.add_slider("Exponent", 0.0, 16.0, 0.1, 4.0, hint="s of (alpha - |x - c|)^s")
        with gui.add_folder("Stereo"):
            self.stereo = gui.add_checkbox("Side by side", False)
            self.ipd = gui.add_slider("IPD", 0.01, 0.2, 0.001, 0.063)
        with gui.add_folder("Overlays"):
            self.show_rig = gui.add_checkbox("Rig cameras", False)
            self.show_cov = gui.add_checkbox("Coverage", False, hint="magenta where the light field has no rays")
        with gui.add_folder("Record"):
            self.record_btn = gui.add_button("Record path")
            self.record_md = gui.add_markdown("")
        for h in (self.focus_mode, self.focus_dist, self.aperture, self.exponent, self.stereo, self.ipd, self.show_cov):
            h.on_update(lambda _: None if self._quiet else self.submit(False))
        self.show_rig.on_update(lambda _: self._update_rig())
        self.record_btn.on_click(lambda _: self._toggle_record())

    def start(self) -> None:
        self.client.camera.on_update(self._on_camera)
        self.client.scene.on_click()(self._on_click)

    def begin(self) -> None:
        """Once the viewer is ready: the first frame, a preview first (it costs a fraction of
        the full size, so the page shows an image sooner), refined as the camera rests."""
        with self._lock:
            if self._begun:
                return
            self._begun = True
        self.stats_md.content = "rendering ..."
        self.submit(True)

    def show_status(self, text: str) -> None:
        self.stats_md.content = f"⏳ {text}" if text else ""

    # -------------------------------------------------------------------- requests
    def pose(self) -> Pose:
        c = self.client.camera
        return pose_from_viser(c.wxyz, c.position)

    def time(self) -> float:
        return self.frame_index / self.player.fps if self.frames > 1 else 0.0

    def settings(self) -> dict:
        """This tab's render settings, as ``Session.submit`` takes them."""
        c = self.client.camera
        stereo = bool(self.stereo.value)
        aspect = float(c.aspect) if c.aspect and math.isfinite(c.aspect) else 1.0
        w, h = render_size(self.v.size, aspect)
        if stereo:
            w = max(1, w // 2)
        focus = "depth" if self.focus_mode.value == "depth" else float(self.focus_dist.value)
        return dict(width=w, height=h, fov_y_deg=math.degrees(float(c.fov)), focus=focus,
                    aperture_radius=float(self.aperture.value), aperture_exponent=float(self.exponent.value),
                    stereo=stereo, ipd=float(self.ipd.value))

    def submit(self, preview: bool, t_pose: float | None = None) -> None:
        """Submit this tab's current pose and settings; ``t_pose``: when the server got the
        pose (``time.time()``; default now), for the stats. Before the viewer is ready,
        nothing (``begin`` submits the first request)."""
        if self._closed or not self._begun:
            return
        t_pose = time.time() if t_pose is None else t_pose
        try:
            seq = self.session.submit(self.pose(), self.time(), preview=preview, **self.settings())
        except Error as e:
            self._message(f"cannot render: {e}")
            return
        with self._lock:
            self._t_pose[seq] = t_pose
            while len(self._t_pose) > 64:  # only the newest requests can still be shown
                self._t_pose.pop(next(iter(self._t_pose)))

    def _on_camera(self, camera) -> None:
        t_pose = time.time()
        if self.recorder is not None:
            self.recorder.add(time.perf_counter() - self._rec_start, self.pose())
        self.submit(True, t_pose)

    # ---------------------------------------------------------------------- frames
    def _on_frame(self, frame, stats) -> None:
        """On the session's worker: encode and send the newest frame to this tab, flushed at
        once (viser otherwise holds messages for its send window), then log it (--stats)."""
        if self._closed:
            return
        cov = frame.coverage if self.show_cov.value else None
        img = display_image(frame.rgb, self.v.asset.color_space, cov)
        req = self.session.latest_request  # this frame's request: on_frame runs before the next render
        req["coverage"] = cov is not None
        preview = req["stage"] == "preview"
        self.client.scene.set_background_image(img, format="jpeg", jpeg_quality=80 if preview else 95)
        self.client.flush()
        t_sent = time.time()
        now = time.perf_counter()
        if preview:
            self._times.append(now)
        with self._lock:
            self.last_sent = (img, frame, req)
            self.frames_sent += 1
            t_pose = self._t_pose.get(req["seq"], float("nan"))
        h, w = img.shape[:2]
        log = self.v.stats_log
        if log is not None:
            log.write({"t_pose": t_pose, "t_sent": t_sent, "width": w, "height": h,
                       "kind": "preview" if preview else "refine", "final": bool(req["final"]),
                       "render_ms": round(frame.ms, 2), "client": self.client.client_id})
        self._show_stats(frame, stats, req, w, h, (t_sent - t_pose) * 1e3)

    def _show_stats(self, frame, stats, req, w, h, latency_ms) -> None:
        """The page's stats panel: the figures of the --stats line of the newest image."""
        ts = self._times
        fps = (len(ts) - 1) / (ts[-1] - ts[0]) if len(ts) > 1 and ts[-1] > ts[0] else float("nan")
        fr = f" · frame {frame.frame + 1}/{self.frames}" if self.frames > 1 else ""
        kind = {"preview": "preview", "fast": "refine (fast pass)", "full": "refine"}.get(req["stage"], "")
        held = " · **held**" if frame.stale else ""
        self.stats_md.content = (f"**{frame.ms:.1f} ms** render · {w}x{h} {kind}{fr}{held}  \n"
                                 f"pose → sent {latency_ms:.0f} ms · previews {fps:.1f} /s · "
                                 f"dropped {stats.dropped} · abandoned {stats.abandoned}")

    def _message(self, text: str) -> None:
        self.message_md.content = f"⚠ {text}"
        try:
            self.client.add_notification("lfplay", text, color="red", auto_close_seconds=8.0)
        except Exception:  # notifications are a nicety; the markdown line stays
            pass

    # ------------------------------------------------------------------------ time
    def _toggle_play(self) -> None:
        self.playing = not self.playing
        self._play_start = (time.perf_counter(), self.frame_index)
        self.play_btn.label = "Pause" if self.playing else "Play"

    def _on_time(self, event) -> None:
        if self._quiet:
            return
        self.frame_index = int(round(self.time_slider.value))
        self._play_start = (time.perf_counter(), self.frame_index)
        self.submit(False)

    def tick(self) -> None:
        if not self.playing or self._closed:
            return
        t0, f0 = self._play_start
        f = (f0 + int((time.perf_counter() - t0) * self.player.fps)) % self.frames
        if f != self.frame_index:
            self.frame_index = f
            self._quiet = True
            try:
                self.time_slider.value = f
            finally:
                self._quiet = False
            self.submit(False)

    # ---------------------------------------------------------------------- focus
    def _on_click(self, event) -> None:
        if not self.click_focus.value or self._closed:
            return
        if not self.v.need_depth:
            self._message("click to focus needs depth; this asset has none: set the focus distance")
            return
        s = self.settings()
        w, h = s["width"], s["height"]
        k = min(1.0, 128.0 / max(w, h))
        pose = self.pose()
        try:  # a small depth-based render of the current view finds the surface under the cursor
            f = self.player.render(pose, max(8, round(w * k)), max(8, round(h * k)), s["fov_y_deg"], focus="depth",
                                   t=self.time())
        except Error as e:
            self._message(f"click to focus: {e}")
            return
        x, y = event.screen_pos
        d = ray_depth_at(f.depth, f.coverage, (x, y))
        if d is None:
            self._message("click to focus: no surface under the cursor")
            return
        ray = np.asarray(event.ray_direction, np.float64)
        ray = ray / np.linalg.norm(ray)
        point = pose.position + d * ray
        dist = focus_distance_at(self.v.asset.surface, point)
        if dist is None:
            self._message("click to focus: that surface is not in front of the rig")
            return
        lo, hi = self.v.focus_range
        self._quiet = True
        try:
            self.focus_dist.value = float(min(max(dist, lo), hi))
            self.focus_mode.value = "plane"
        finally:
            self._quiet = False
        self.message_md.content = f"focus plane at {dist:.3f} (the surface under the cursor)"
        self.submit(False)

    # -------------------------------------------------------------------- overlays
    def _update_rig(self) -> None:
        for n in self._rig_nodes:
            n.remove()
        self._rig_nodes = []
        if not self.show_rig.value:
            return
        cams = self.v.asset.cameras
        pos = np.array([c.pose.position for c in cams], np.float32)
        if len(cams) > MAX_FRUSTUMS:
            self._rig_nodes.append(self.client.scene.add_point_cloud(
                "/rig/points", pos, colors=(255, 160, 0), point_size=0.2 * typical_spacing(pos)))
            return
        scale = 0.3 * self.v.spacing
        for i, c in enumerate(cams):
            wxyz, p = viser_from_pose(c.pose)
            k = c.intrinsics
            self._rig_nodes.append(self.client.scene.add_camera_frustum(
                f"/rig/cam{i}", fov=math.radians(k.fov_y_deg), aspect=k.width / k.height, scale=scale,
                wxyz=tuple(wxyz), position=tuple(p), color=(255, 160, 0), thickness=1.5, thickness_units="screen"))

    # ---------------------------------------------------------------------- record
    def _toggle_record(self) -> None:
        if self.recorder is None:
            self.recorder = PathRecorder()
            self._rec_start = time.perf_counter()
            self.recorder.add(0.0, self.pose())
            self.record_btn.label = "Stop and save"
            self.record_md.content = "recording: fly the camera"
            return
        rec, self.recorder = self.recorder, None
        rec.stop(time.perf_counter() - self._rec_start)
        self.record_btn.label = "Record path"
        name = time.strftime("lfplay-path-%Y%m%d-%H%M%S.json")
        try:
            p = rec.save_new(self.v.record_dir, name)
        except (Error, OSError) as e:
            self._message(f"record path: {e}")
            return
        self.last_recording = p
        self.record_md.content = f"saved {len(rec.keys)} keyframes to `{p}`  \n`lfplay play ASSET --path {p.name} ...`"
        try:
            self.client.send_file_download(name, p.read_bytes())
        except Exception:
            pass

    def close(self) -> None:
        self._closed = True
        self.session.close()
