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
``preview_scale`` set, ``submit(pose, t, preview=True)`` renders at that fraction of the
size (the camera is moving), and once no new request has come for ``refine_after`` seconds
the worker renders the newest request again at full size; a frame rendered stale is
rendered again once its decode is done. Refinements only ever re-render the newest
request, so no stale pose is queued. ``submit`` can also change the render settings of one
request (any field of ``lfplay.RenderSettings``: ``focus=``, ``aperture_radius=``, ``stereo=``, ``ipd=``, ``width=``, ...), and
``hold_errors=True`` keeps the worker alive when a frame fails: the last good frame stays
``latest()``, and ``errors`` / ``last_error`` say what failed.
"""

from __future__ import annotations

import dataclasses
import threading
import time
from collections import deque
from dataclasses import dataclass, field

import numpy as np

import lfplay.validate as V
from lfplay.errors import Error
from lfplay.geometry.pose import Pose, StereoRig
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
        preview_scale: size factor (0, 1] of ``submit(..., preview=True)`` requests; None:
            previews are rendered at full size and nothing is refined.
        refine_after: seconds without a new request before a preview is refined.
        hold_errors: a failed render or decode is counted and kept in ``last_error`` and the
            worker goes on (the last good frame stays ``latest()``); else the session fails.
        on_frame: called on the worker thread with (frame, stats) after every finished frame.
        on_error: with ``hold_errors``, called with the message of every failure it holds.
        settings: the session's ``lfplay.RenderSettings`` (focus, aperture, depth search,
            resampling); each of those fields given as a keyword (``focus=``,
            ``aperture_radius=``, ...) replaces that field of it.
    """

    def __init__(self, player: Player, width: int, height: int, fov_y_deg: float = 90.0, *, stereo: bool = False,
                 ipd: float = 0.063, loop: bool = True, preview_scale: float | None = None, refine_after: float = 0.15,
                 hold_errors: bool = False, on_frame=None, on_error=None, reuse_depth: bool = True,
                 settings: RenderSettings | None = None, **render_kw):
        if not isinstance(player, Player):
            raise Error(f"player: expected lfplay.Player, got {type(player).__name__}")
        self.player = player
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
        (full size, per eye), ``fov_y_deg``, ``ipd`` (None: not stereo) and the render settings
        (each field of ``settings``, and ``settings`` itself)."""
        with self._cv:
            r = self._latest_req
            if r is None:
                return None
            return dict(dataclasses.asdict(r.settings), settings=r.settings, seq=r.seq, pose=r.pose, t=r.t, preview=r.preview, width=r.width, height=r.height,
                        fov_y_deg=r.fov, ipd=None if r.stereo is None else r.stereo.ipd)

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

    def _next(self) -> tuple[_Request | None, bool]:
        """(request, is a refinement) to render next, waiting for one; (None, _) when closed."""
        with self._cv:
            while True:
                if self._closed:
                    return None, False
                if self._pending is not None:
                    req, self._pending = self._pending, None
                    return req, False
                timeout = None
                r = self._redo
                if r is not None:
                    if r.preview:
                        left = self.refine_after - (time.perf_counter() - self._last_submit)
                        if left <= 0:
                            self._redo = None
                            return _Request(**dict(vars(r), preview=False)), True
                        timeout = left
                    else:
                        want = self.player.frame_index(r.t, self.loop)
                        if self.player.has_state(want, r.need_depth) or want in self._failed:
                            self._redo = None
                            return r, True
                self._cv.wait(timeout)

    def _run(self) -> None:
        while True:
            req, refine = self._next()
            if req is None:
                return
            try:
                frame = self._render(req, refine)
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
                if self.preview_scale is not None and self._pending is None and (req.preview or (
                        frame.stale and self.player.frame_index(req.t, self.loop) not in self._failed)):
                    self._redo = req
                self.stats.latency_ms = lat
                self.stats.mean_latency_ms = float(np.mean(self._lat))
                self.stats.render_ms = frame.ms
                self._latest = frame
                self._latest_seq = req.seq
                self._latest_req = req
                stats = SessionStats(**vars(self.stats))
                self._cv.notify_all()
            if self.on_frame is not None:
                try:
                    self.on_frame(frame, stats)
                except Exception as e:  # a failing callback must not stop the session
                    self._held(f"on_frame: {e}")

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

    def _render(self, req: _Request, refine: bool = False) -> Frame:
        """Render one request; a refinement (the pose at rest) searches in full: the frame a
        still viewer keeps is the single-frame render, with no depth history in it."""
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
            w, h = (max(1, round(v * self.preview_scale)) for v in (w, h))
        kw = dict(settings=req.settings, width=w, height=h, fov_y_deg=req.fov, loop=self.loop)
        t0 = time.perf_counter()
        tmp = [None, None] if refine or self.temporal is None else self.temporal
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
