"""A playback session for an application loop (VR-style): submit head poses, take the newest frame.

    with lfplay.playback.session.Session(player, 1024, 1024, fov_y_deg=90, focus="depth") as s:
        while running:
            s.submit(head_pose, t)          # returns at once
            frame, stats = s.latest()       # newest finished Frame (or None) and SessionStats
            show(frame.rgb)

``submit`` never blocks: it replaces any request still waiting (the stale one is dropped and
counted) and wakes a render worker. The worker renders the newest request. If the asset
frame for ``t`` is not decoded yet, it renders with the last decoded frame, marks the
result ``frame.stale = True``, and a decoder thread decodes the wanted frame meanwhile;
only the very first render waits for a decode, since there is nothing to show before it.

For an interactive viewer (``lfplay view``) a session can also refine: with
``preview_scale`` set, ``submit(pose, t, preview=True)`` renders a preview (the camera is
moving): at ``preview_scale`` of the size, or, with ``preview_fps``, at the largest size whose
measured cost (render plus ``on_frame``, per pixel, from the previews so far) fits that rate,
up to ``preview_scale``. Once no new request has come for ``refine_after`` seconds the worker
refines the newest request in passes, each shown as it is done and each closer to the full
frame: where the depth fast path applies and the last refined frame was seen from close
by (``FAST_MAX_PARALLAX``, ``FAST_MAX_TURN_DEG``), a full-size frame from it (seeded by that
frame, so it costs a fraction of a full search), then the full search (the frame a
still viewer keeps: ``Player.render`` of the request). A request submitted without
``preview`` starts at the first of those passes. A refinement pass is abandoned between its
row bands the moment a new request arrives (``lfplay.parallel.cancel_when``): it is never
shown, counted in ``abandoned``, and the worker renders the new request at once. A frame
rendered stale is rendered again once its decode is done. Refinements only ever re-render
the newest request, so no stale pose is queued. ``submit`` can also change the render
settings of one request (any field of ``lfplay.RenderSettings``: ``focus=``,
``aperture_radius=``, ``stereo=``, ``ipd=``, ``width=``, ...), and ``hold_errors=True`` keeps
the worker alive when a frame fails: the last good frame stays ``latest()``, and ``errors`` /
``last_error`` say what failed.
"""

from __future__ import annotations

import dataclasses
import math
import threading
import time
from collections import deque
from dataclasses import dataclass, field

import numpy as np

import lfplay.validate as V
from lfplay.errors import Error
from lfplay.geometry.pose import Pose, StereoRig
from lfplay.parallel import Cancelled, cancel_when
from lfplay.playback.settings import FIELDS as SETTING_FIELDS
from lfplay.playback.settings import RenderSettings
from lfplay.playback.player import Frame, Player
from lfplay.playback.temporal import TemporalDepth


@dataclass
class SessionStats:
    """Counters of a session.

    Attributes:
        submitted: requests submitted; rendered: frames finished; dropped: requests replaced
            by a newer one before the worker took them.
        stale: finished frames that used an older decoded frame than their t asks for.
        latency_ms: submit-to-finish time of the newest frame (ms); mean_latency_ms over the
            last 64 frames; render_ms: render time of the newest frame.
        refined: extra renders of the newest request (full size after a preview, or the
            right frame after a stale one); not counted in ``rendered``.
        errors: requests whose render or decode failed (``hold_errors=True``).
        abandoned: refinement passes dropped part-way for a newer request (never shown).
        preview_scale: the size factor of the newest preview.
    """

    submitted: int = 0
    rendered: int = 0
    dropped: int = 0
    stale: int = 0
    latency_ms: float = float("nan")
    mean_latency_ms: float = float("nan")
    render_ms: float = float("nan")
    refined: int = 0
    errors: int = 0
    abandoned: int = 0
    preview_scale: float = float("nan")


@dataclass
class _Request:
    seq: int
    pose: Pose
    t: float
    submitted: float
    width: int = 0
    height: int = 0
    fov: float = 0.0
    stereo: StereoRig | None = None
    settings: RenderSettings = field(default_factory=RenderSettings)
    need_depth: bool = True
    preview: bool = False
    # what to render: "first" (as submitted), "fast" or "full" (refinement passes), "stale" (the
    # pass ``redo_stage`` again once the frame it wants is decoded)
    stage: str = "first"
    scale: float = 1.0  # size factor the preview was rendered at
    redo_stage: str = "full"
    final: bool = False  # set once rendered: no further pass of it will come


# the smallest preview size factor preview_fps may choose, and the one it starts from before
# any preview was measured
MIN_PREVIEW_SCALE = 1.0 / 16.0
FIRST_PREVIEW_SCALE = 0.25
COST_SAMPLES = 16  # recent previews the cost model is fitted to
# the refinement's fast pass runs only where the last refined frame was seen from close by:
# moved by at most this fraction of the nearest depth (parallax: disocclusions and moved
# edges) and turned by at most this many degrees (pixels new at the border). Farther, most
# pixels run the full search anyway, and the fast pass would only delay the full one.
FAST_MAX_PARALLAX = 0.02
FAST_MAX_TURN_DEG = 8.0
# previews of at most this many pixels (per eye) render on the calling thread alone: a frame's
# launches hand off to the band pool several times (splat, merge, passes, fill), each a wait
# for a pool thread to be scheduled, which on a busy machine costs more than a small frame's
# pixels do on one core
ONE_THREAD_PIXELS = 160 * 160


def preview_factor(cost, pixels: int, fps: float, hi: float, lo: float = MIN_PREVIEW_SCALE) -> float:
    """The size factor in [lo, hi] at which a frame of ``pixels`` full-size pixels costs
    ``1 / fps`` seconds, from ``cost``: recent (pixels, ms) samples. The model is
    ms = a + b * pixels, least squares where the samples' sizes differ enough to separate a
    fixed cost from a per-pixel one, else b alone: a fixed cost (a launch, an encode, a message)
    read as a per-pixel one would shrink the previews for nothing, round after round."""
    if not cost:
        return min(hi, FIRST_PREVIEW_SCALE)
    px = np.array([c[0] for c in cost], np.float64)
    ms = np.array([c[1] for c in cost], np.float64)
    a, b = 0.0, float(np.sum(ms) / max(np.sum(px), 1.0))
    if px.max() > 1.3 * px.min() and len(px) >= 4:
        slope, icpt = np.polyfit(px, ms, 1)
        if slope > 0 and icpt >= 0:
            a, b = float(icpt), float(slope)
    budget = 1e3 / fps - a
    if budget <= 0 or b <= 0:
        return lo if budget <= 0 else hi
    return float(min(hi, max(lo, math.sqrt(budget / (b * max(1, pixels))))))


class Session:
    """Renders the newest submitted head pose on a worker thread.

    Args:
        player: an opened :class:`lfplay.Player`.
        width, height: output size (per eye); fov_y_deg: vertical field of view.
        stereo: render both eyes (``frame.rgb`` is then left and right side by side).
        ipd: interpupillary distance for stereo.
        reuse_depth: seed each pixel's depth search from the previous frame's depth
            reprojected to the new pose (``lfplay.playback.temporal``; planar and sphere assets with
            depth); colour is never reused. False: every frame searches in full.
        preview_scale: size factor (0, 1] of ``submit(..., preview=True)`` requests (with
            ``preview_fps``: the largest); None: previews are rendered at full size and nothing
            is refined.
        preview_fps: previews a second to aim for: each preview's size is chosen from the
            measured cost per pixel of the previews before it (render and ``on_frame``), so
            that one costs ``1 / preview_fps`` seconds; None: always ``preview_scale``.
        refine_after: seconds without a new request before a preview is refined.
        hold_errors: a failed render or decode is counted and kept in ``last_error`` and the
            worker goes on (the last good frame stays ``latest()``); else the session fails.
        on_frame: called on the worker thread with (frame, stats) after every finished frame.
        on_error: with ``hold_errors``, called with the message of every failure it holds.
        settings: the session's ``lfplay.RenderSettings`` (focus, aperture, depth search,
            resampling); each of those fields given as a keyword (``focus=``,
            ``aperture_radius=``, ...) replaces that field of it.
        threads: CPU threads for each frame's bands (default: all cores, ``Player.render``'s).
    """

    def __init__(self, player: Player, width: int, height: int, fov_y_deg: float = 90.0, *, stereo: bool = False,
                 ipd: float = 0.063, loop: bool = True, preview_scale: float | None = None,
                 preview_fps: float | None = None, refine_after: float = 0.15,
                 hold_errors: bool = False, on_frame=None, on_error=None, reuse_depth: bool = True,
                 settings: RenderSettings | None = None, threads: int | None = None, **render_kw):
        if not isinstance(player, Player):
            raise Error(f"player: expected lfplay.Player, got {type(player).__name__}")
        self.player = player
        self.threads = None if threads is None else V.integer(threads, "threads", lo=1, hi=1024)
        self.width, self.height, self.fov = width, height, fov_y_deg
        self.stereo = StereoRig(ipd) if stereo else None
        self.loop = loop
        unknown = sorted(set(render_kw) - set(SETTING_FIELDS))
        if unknown:
            raise Error(f"Session: unknown setting {unknown[0]!r} (expected one of {', '.join(SETTING_FIELDS)})")
        self.settings = RenderSettings.of(settings, **render_kw)
        player._focus(self.settings.focus)  # focus='depth' on an asset without depth -> Error now, not on the worker
        self.need_depth = self.settings.depth
        # one depth history per eye (left or mono, right); requests may switch focus and stereo
        self.temporal = [TemporalDepth(), TemporalDepth()] if reuse_depth else None
        self.preview_scale = None if preview_scale is None else V.number(preview_scale, "preview_scale", lo=0.0,
                                                                          hi=1.0, lo_open=True)
        self.refine_after = V.number(refine_after, "refine_after", lo=0.0)
        self.preview_fps = None if preview_fps is None else V.number(preview_fps, "preview_fps", lo=0.0, lo_open=True)
        self._cost: deque = deque(maxlen=COST_SAMPLES)  # (pixels, ms) of recent previews, render + on_frame
        # the refinement's fast pass has its own depth history (full-size frames), apart from the previews'
        # (its full pass, with no prior, searches every pixel in full: Player.render's coarse=False)
        self._refine_tm = [TemporalDepth(first_coarse=False), TemporalDepth(first_coarse=False)] if reuse_depth else None
        self.hold_errors = bool(hold_errors)
        self.on_frame = on_frame
        self.on_error = on_error
        self.last_error: str | None = None
        self._failed: dict[int, BaseException] = {}  # frames whose decode failed (hold_errors)
        self._redo: _Request | None = None  # the newest request, to refine
        self._last_submit = 0.0
        self._latest_req: _Request | None = None
        self.stats = SessionStats()
        self._lat = deque(maxlen=64)
        self._cv = threading.Condition()
        self._pending: _Request | None = None
        self._latest: Frame | None = None
        self._latest_seq = -1
        self._error: BaseException | None = None
        self._closed = False
        self._decoded: int | None = None  # newest frame index known decoded
        self._want_decode: int | None = None
        self._seq = 0
        self._worker = threading.Thread(target=self._run, name="lfplay-session-render", daemon=True)
        self._decoder = threading.Thread(target=self._decode_loop, name="lfplay-session-decode", daemon=True)
        self._worker.start()
        self._decoder.start()

    # --------------------------------------------------------------------------- API
    def submit(self, head_pose: Pose, t: float = 0.0, *, preview: bool = False, **settings) -> int:
        """Queue ``head_pose`` at time ``t`` for rendering; returns its sequence number at once.

        ``preview``: render at ``preview_scale`` (the viewer is moving) and refine later.
        ``settings``: this request's width, height, fov_y_deg, stereo, ipd, focus,
        aperture_radius, aperture_exponent, iterations, search, occlusion or resample, in place of
        the session's own (checked here, so a bad value raises ``lfplay.Error`` at once).
        """
        if not isinstance(head_pose, Pose):
            raise Error(f"head_pose: expected lfplay.Pose, got {type(head_pose).__name__}")
        t = V.number(t, "t")
        req = self._request(head_pose, t, bool(preview), settings)
        with self._cv:
            if self._closed:
                raise Error("session is closed")
            if self._error is not None:
                raise Error(f"session worker failed: {self._error}")
            if self._pending is not None:
                self.stats.dropped += 1
            seq = req.seq = self._seq
            self._seq += 1
            self._last_submit = req.submitted = time.perf_counter()
            self._pending = req
            self._redo = None
            self.stats.submitted += 1
            self._cv.notify_all()
        return seq

    def _request(self, pose: Pose, t: float, preview: bool, settings: dict) -> _Request:
        unknown = sorted(set(settings) - set(SETTING_FIELDS) - {"width", "height", "fov_y_deg", "stereo", "ipd"})
        if unknown:
            raise Error(f"submit: unknown setting {unknown[0]!r}")
        w = V.size(settings.get("width", self.width), "width")
        h = V.size(settings.get("height", self.height), "height")
        fov = V.number(settings.get("fov_y_deg", self.fov), "fov_y_deg", lo=0.0, hi=179.0, lo_open=True)
        stereo = self.stereo
        if "stereo" in settings or "ipd" in settings:
            on = settings.get("stereo", stereo is not None)
            stereo = StereoRig(settings.get("ipd", stereo.ipd if stereo is not None else 0.063)) if on else None
        rs = self.settings.replace(**{k: settings[k] for k in SETTING_FIELDS if k in settings})
        self.player._focus(rs.focus)
        return _Request(-1, pose, t, 0.0, w, h, fov, stereo, rs, rs.depth, preview and self.preview_scale is not None)

    def latest(self) -> tuple[Frame | None, SessionStats]:
        """The newest finished frame (None before the first) and a copy of the stats."""
        with self._cv:
            if self._error is not None:
                raise Error(f"session worker failed: {self._error}")
            return self._latest, SessionStats(**vars(self.stats))

    @property
    def latest_request(self) -> dict | None:
        """What the newest finished frame was asked for (None before the first): its ``seq``,
        ``pose``, ``t``, ``preview`` (rendered at ``preview_scale``), ``width``, ``height``
        (full size, per eye), ``fov_y_deg``, ``ipd`` (None: not stereo), ``stage`` ("preview",
        "fast": the refinement's depth fast pass, "full": the full search, or "first": a
        request of a session that does not refine), ``final`` (no further pass of this request
        will come: the frame a still viewer keeps, or the held frame where the one asked for
        failed to decode), ``scale`` (the size factor it was rendered
        at) and the render settings (each field of ``settings``, and ``settings`` itself)."""
        with self._cv:
            r = self._latest_req
            if r is None:
                return None
            stage = "preview" if r.preview else r.stage
            final = r.final
            return dict(dataclasses.asdict(r.settings), settings=r.settings, seq=r.seq, pose=r.pose, t=r.t,
                        preview=r.preview, width=r.width, height=r.height, fov_y_deg=r.fov,
                        ipd=None if r.stereo is None else r.stereo.ipd, stage=stage, final=final, scale=r.scale)

    def wait(self, seq: int | None = None, timeout: float = 60.0) -> Frame:
        """Block until the frame of request ``seq`` (default: the newest submitted) or a newer one is done."""
        with self._cv:
            target = self._seq - 1 if seq is None else seq
            ok = self._cv.wait_for(lambda: self._latest_seq >= target or self._error is not None or self._closed,
                                   timeout)
            if self._error is not None:
                raise Error(f"session worker failed: {self._error}")
            if not ok or self._latest is None:
                raise TimeoutError(f"session: frame {target} not done after {timeout} s")
            return self._latest

    def close(self) -> None:
        """Stop the threads (waits for a render in progress to finish)."""
        with self._cv:
            self._closed = True
            self._cv.notify_all()
        for th in (self._worker, self._decoder):
            if th.is_alive() and th is not threading.current_thread():
                th.join(timeout=30)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False

    # ----------------------------------------------------------------------- workers
    def _decode_loop(self) -> None:
        while True:
            with self._cv:
                self._cv.wait_for(lambda: self._closed or self._want_decode is not None)
                if self._closed:
                    return
                want, need_depth = self._want_decode
            try:
                self.player.state(want, need_depth=need_depth)
            except BaseException as e:  # surfaced to the caller by submit/latest
                with self._cv:
                    if self.hold_errors and isinstance(e, Exception):
                        self._failed[want] = e
                        if self._want_decode == (want, need_depth):
                            self._want_decode = None
                    else:
                        self._error = e
                    self._cv.notify_all()
                if self._error is e:
                    return
                self._held(f"frame {want}: {e}")
                continue
            with self._cv:
                self._decoded = want
                if self._want_decode == (want, need_depth):
                    self._want_decode = None
                self._cv.notify_all()

    def _fast_ok(self, req: _Request) -> bool:
        """Whether the depth fast path would render ``req`` (depth focus, a rig kind and frame
        it supports), judged on its frame where decoded, else the newest decoded one."""
        if self._refine_tm is None or not req.need_depth or not self._refine_tm[0].has_history:
            return False  # with no refined frame to seed it, the fast pass would cost a full search
        p = self.player
        last = self._refine_tm[0].last_pose
        pose = req.pose if req.stereo is None else req.stereo.eyes(req.pose)[0]
        near = p.asset.depth_range[0] if p.asset.depth_range else 1.0
        turn = math.degrees(2.0 * math.acos(min(1.0, abs(float(np.dot(last.orientation, pose.orientation))))))
        if (np.linalg.norm(pose.position - last.position) > FAST_MAX_PARALLAX * max(near, 1e-6)
                or turn > FAST_MAX_TURN_DEG):
            return False  # seeded from too far away, most pixels would search in full: straight to the full search
        for i in (p.frame_index(req.t, self.loop), self._decoded):
            if i is not None and p.has_state(i, True):
                return TemporalDepth.supports(p.state(i, True), True)
        return False

    def _first_pass(self, req: _Request) -> _Request:
        """A refining session's first pass of a full-size request: the fast one where it applies."""
        return dataclasses.replace(req, preview=False, stage="fast" if self._fast_ok(req) else "full")

    def _next(self) -> tuple[_Request | None, bool]:
        """(request, is a refinement) to render next, waiting for one; (None, _) when closed."""
        with self._cv:
            while True:
                if self._closed:
                    return None, False
                if self._pending is not None:
                    req, self._pending = self._pending, None
                    if not req.preview and self.preview_scale is not None:
                        req = self._first_pass(req)
                    return req, False
                timeout = None
                r = self._redo
                if r is not None:
                    if r.preview:  # a preview, refined once the camera rests
                        left = self.refine_after - (time.perf_counter() - self._last_submit)
                        if left <= 0:
                            self._redo = None
                            return self._first_pass(r), True
                        timeout = left
                    else:  # the next pass, or this one again once its frame is decoded
                        want = self.player.frame_index(r.t, self.loop)
                        if r.stage != "stale" or self.player.has_state(want, r.need_depth) or want in self._failed:
                            self._redo = None
                            return (dataclasses.replace(r, stage=r.redo_stage) if r.stage == "stale" else r), True
                self._cv.wait(timeout)

    def _after(self, req: _Request, frame: Frame) -> _Request | None:
        """What to render of ``req`` after this frame of it, in a refining session (None: nothing)."""
        if self.preview_scale is None:
            return None
        if req.preview:
            return req
        if frame.stale and self.player.frame_index(req.t, self.loop) not in self._failed:
            r = dataclasses.replace(req, stage="stale")
            r.redo_stage = req.stage
            return r
        if req.stage == "fast":
            return dataclasses.replace(req, stage="full")
        return None

    def _run(self) -> None:
        while True:
            req, refine = self._next()
            if req is None:
                return
            try:
                if refine:  # dropped between row bands once a newer request waits
                    with cancel_when(lambda: self._pending is not None or self._closed):
                        frame = self._render(req)
                else:
                    frame = self._render(req)
            except Cancelled:
                with self._cv:
                    self.stats.abandoned += 1
                continue
            except BaseException as e:
                with self._cv:
                    if not (self.hold_errors and isinstance(e, Exception)):
                        self._error = e
                        self._cv.notify_all()
                        return
                self._held(str(e))
                continue
            done = time.perf_counter()
            with self._cv:
                lat = (done - req.submitted) * 1e3
                self._lat.append(lat)
                if refine:
                    self.stats.refined += 1
                else:
                    self.stats.rendered += 1
                self.stats.stale += int(frame.stale)
                nxt = self._after(req, frame)
                req.final = nxt is None  # no further pass of this request will come
                if self._pending is None:
                    self._redo = nxt
                self.stats.latency_ms = lat
                self.stats.mean_latency_ms = float(np.mean(self._lat))
                self.stats.render_ms = frame.ms
                if req.preview:
                    self.stats.preview_scale = req.scale
                self._latest = frame
                self._latest_seq = req.seq
                self._latest_req = req
                stats = SessionStats(**vars(self.stats))
                self._cv.notify_all()
            t_cb = time.perf_counter()
            if self.on_frame is not None:
                try:
                    self.on_frame(frame, stats)
                except Exception as e:  # a failing callback must not stop the session
                    self._held(f"on_frame: {e}")
            if req.preview:  # the preview's whole cost: its render and what on_frame does with it
                px = frame.rgb.shape[0] * frame.rgb.shape[1]
                self._cost.append((px, frame.ms + (time.perf_counter() - t_cb) * 1e3))

    def _held(self, message: str) -> None:
        """Count and keep a failure that ``hold_errors`` lets the session live through."""
        with self._cv:
            self.stats.errors += 1
            self.last_error = message
            self._cv.notify_all()
        if self.on_error is not None:
            try:
                self.on_error(message)
            except Exception:  # noqa: S110 - the message is in last_error; the session goes on
                pass

    def _render(self, req: _Request) -> Frame:
        """Render one pass of a request: a preview (scaled, the previews' depth history), the
        fast pass (full size, the refinements' own depth history) or the full search (no depth
        history: the frame a still viewer keeps is the single-frame render); a request of a
        session that does not refine uses the session's depth history at full size."""
        p = self.player
        want = p.frame_index(req.t, self.loop)
        use = want
        if not p.has_state(want, req.need_depth):
            with self._cv:
                have = self._decoded
                if want not in self._failed and self._want_decode != (want, req.need_depth):
                    self._want_decode = (want, req.need_depth)
                    self._cv.notify_all()
            if have is not None and p.has_state(have, req.need_depth):
                use = have
            else:  # nothing decoded yet: the first frame must wait for its decode
                with self._cv:
                    self._cv.wait_for(lambda: self._closed or self._error is not None or want in self._failed
                                      or p.has_state(want, req.need_depth))
                    if self._error is not None:
                        raise self._error
                    if want in self._failed:
                        raise Error(f"frame {want}: {self._failed[want]}")
        t_use = req.t if use == want else (use + 0.5) / p.fps
        w, h = req.width, req.height
        if req.preview:
            k = self.preview_scale
            if self.preview_fps is not None:
                k = preview_factor(list(self._cost), w * h * (2 if req.stereo is not None else 1), self.preview_fps,
                                   self.preview_scale)
            req.scale = k
            w, h = (max(1, round(v * k)) for v in (w, h))
        kw = dict(settings=req.settings, width=w, height=h, fov_y_deg=req.fov, loop=self.loop, threads=self.threads)
        if req.preview and w * h <= ONE_THREAD_PIXELS:
            kw["threads"] = 1
        t0 = time.perf_counter()
        if self.temporal is None:
            tmp = [None, None]
        elif req.stage == "full":  # with no prior every pixel searches in full (Player.render's full
            for tm in self._refine_tm:  # search, coarse=False, to the bit); it seeds the next fast pass
                tm.reset()
            tmp = self._refine_tm
        elif req.stage == "fast":
            tmp = self._refine_tm
        else:
            tmp = self.temporal
        if req.stereo is not None:
            left, right = p.render_eyes(req.stereo.eyes(req.pose), t=t_use, temporal=tmp, **kw)
            f = Frame(np.concatenate([left.rgb, right.rgb], axis=1), np.concatenate([left.depth, right.depth], axis=1),
                      np.concatenate([left.coverage, right.coverage], axis=1), req.t, use, 0.0)
        else:
            f = p.render(req.pose, t=t_use, temporal=tmp[0], **kw)
        f.t = req.t
        f.frame = use
        f.ms = (time.perf_counter() - t0) * 1e3
        f.stale = use != want
        return f
