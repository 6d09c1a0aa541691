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
"""

from __future__ import annotations

import threading
import time
from collections import deque
from dataclasses import dataclass

import numpy as np

import lfplay.validate as V
from lfplay.errors import Error
from lfplay.geometry.pose import Pose, StereoRig
from lfplay.playback.player import Frame, Player


@dataclass
class SessionStats:
    """Counters of a session.

    Attributes:
        submitted: requests submitted; rendered: frames finished; dropped: requests replaced
            by a newer one before the worker took them.
        stale: finished frames that used an older decoded frame than their t asks for.
        latency_ms: submit-to-finish time of the newest frame (ms); mean_latency_ms over the
            last 64 frames; render_ms: render time of the newest frame.
    """

    submitted: int = 0
    rendered: int = 0
    dropped: int = 0
    stale: int = 0
    latency_ms: float = float("nan")
    mean_latency_ms: float = float("nan")
    render_ms: float = float("nan")


@dataclass
class _Request:
    seq: int
    pose: Pose
    t: float
    submitted: float


class Session:
    """Renders the newest submitted head pose on a worker thread.

    Args:
        player: an opened :class:`lfplay.Player`.
        width, height: output size (per eye); fov_y_deg: vertical field of view.
        stereo: render both eyes (``frame.rgb`` is then left and right side by side).
        ipd: interpupillary distance for stereo.
        **render_kw: passed to ``Player.render`` (focus, aperture_radius, iterations, ...).
    """

    def __init__(self, player: Player, width: int, height: int, fov_y_deg: float = 90.0, *, stereo: bool = False,
                 ipd: float = 0.063, loop: bool = True, **render_kw):
        if not isinstance(player, Player):
            raise Error(f"player: expected lfplay.Player, got {type(player).__name__}")
        self.player = player
        self.width, self.height, self.fov = width, height, fov_y_deg
        self.stereo = StereoRig(ipd) if stereo else None
        self.loop = loop
        self.kw = dict(render_kw)
        focus = self.kw.get("focus", "depth")
        player._focus(focus)  # bad focus -> Error now, not on the worker
        self.need_depth = focus == "depth"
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
    def submit(self, head_pose: Pose, t: float = 0.0) -> int:
        """Queue ``head_pose`` at time ``t`` for rendering; returns its sequence number at once."""
        if not isinstance(head_pose, Pose):
            raise Error(f"head_pose: expected lfplay.Pose, got {type(head_pose).__name__}")
        t = V.number(t, "t")
        with self._cv:
            if self._closed:
                raise Error("session is closed")
            if self._error is not None:
                raise Error(f"session worker failed: {self._error}")
            if self._pending is not None:
                self.stats.dropped += 1
            seq = self._seq
            self._seq += 1
            self._pending = _Request(seq, head_pose, t, time.perf_counter())
            self.stats.submitted += 1
            self._cv.notify_all()
        return seq

    def latest(self) -> tuple[Frame | None, SessionStats]:
        """The newest finished frame (None before the first) and a copy of the stats."""
        with self._cv:
            if self._error is not None:
                raise Error(f"session worker failed: {self._error}")
            return self._latest, SessionStats(**vars(self.stats))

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
                want = self._want_decode
            try:
                self.player.state(want, need_depth=self.need_depth)
            except BaseException as e:  # surfaced to the caller by submit/latest
                with self._cv:
                    self._error = e
                    self._cv.notify_all()
                return
            with self._cv:
                self._decoded = want
                if self._want_decode == want:
                    self._want_decode = None
                self._cv.notify_all()

    def _run(self) -> None:
        while True:
            with self._cv:
                self._cv.wait_for(lambda: self._closed or self._pending is not None)
                if self._closed:
                    return
                req, self._pending = self._pending, None
            try:
                frame = self._render(req)
            except BaseException as e:
                with self._cv:
                    self._error = e
                    self._cv.notify_all()
                return
            done = time.perf_counter()
            with self._cv:
                lat = (done - req.submitted) * 1e3
                self._lat.append(lat)
                self.stats.rendered += 1
                self.stats.stale += int(frame.stale)
                self.stats.latency_ms = lat
                self.stats.mean_latency_ms = float(np.mean(self._lat))
                self.stats.render_ms = frame.ms
                self._latest = frame
                self._latest_seq = req.seq
                self._cv.notify_all()

    def _render(self, req: _Request) -> Frame:
        p = self.player
        want = p.frame_index(req.t, self.loop)
        use = want
        if not p.has_state(want, self.need_depth):
            with self._cv:
                have = self._decoded
                if self._want_decode != want:
                    self._want_decode = want
                    self._cv.notify_all()
            if have is not None and p.has_state(have, self.need_depth):
                use = have
            else:  # nothing decoded yet: the first frame must wait for its decode
                with self._cv:
                    self._cv.wait_for(lambda: self._closed or self._error is not None
                                      or p.has_state(want, self.need_depth))
                    if self._error is not None:
                        raise self._error
        t_use = req.t if use == want else (use + 0.5) / p.fps
        kw = dict(self.kw, width=self.width, height=self.height, fov_y_deg=self.fov, loop=self.loop)
        t0 = time.perf_counter()
        if self.stereo is not None:
            left, right = (p.render(e, t=t_use, **kw) for e in self.stereo.eyes(req.pose))
            f = Frame(np.concatenate([left.rgb, right.rgb], axis=1), np.concatenate([left.depth, right.depth], axis=1),
                      np.concatenate([left.coverage, right.coverage], axis=1), req.t, use, 0.0)
        else:
            f = p.render(req.pose, t=t_use, **kw)
        f.t = req.t
        f.frame = use
        f.ms = (time.perf_counter() - t0) * 1e3
        f.stale = use != want
        return f
