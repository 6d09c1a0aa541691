"""The Player: open an asset, render any pose (Cordingley 2017, sections 7.3-7.6) to a Frame."""

from __future__ import annotations

import dataclasses
import math
import threading
import time
from collections import OrderedDict
from dataclasses import dataclass

import numpy as np

import lfplay.validate as V
from lfplay.asset.reader import Asset, read_asset
from lfplay.device import is_cpu
from lfplay.device import resolve as resolve_device
from lfplay.errors import Error
from lfplay.geometry.camera import Intrinsics
from lfplay.geometry.pose import Pose, StereoRig, matrix_to_quat
from lfplay.parallel import cancel_when, current_cancel, default_threads, eye_pool, reserve
from lfplay.playback.choices import CaptureChoices, stored_aperture, stored_sigma
from lfplay.playback.sphere import default_pose as sphere_default_pose
from lfplay.playback.settings import DEFAULT, RenderSettings
from lfplay.playback.settings import FIELDS as SETTING_FIELDS
from lfplay.playback.state import search_for_iterations
from lfplay.playback.states import make_state
from lfplay.playback.temporal import TemporalDepth, render_single

def loop_blend_frames(asset) -> int:
    """Frames over which ``asset`` cross-fades into frame 0 at its loop's wrap point: the
    manifest's ``frames.loop_blend`` (0 to frames - 1, checked by the reader), 0 (no fade)
    where the manifest gives none: a sequence captured to loop seamlessly stays as captured."""
    fr = asset.manifest.get("frames") if isinstance(asset.manifest, dict) else None
    if isinstance(fr, dict) and "loop_blend" in fr:
        return int(fr["loop_blend"])
    return 0


@dataclass
class Frame:
    """One rendered view.

    Attributes:
        rgb: (H, W, 3) float32 in [0, 1], in the colour space of the asset's images.
        depth: (H, W) float32 distance along each view ray (0 where coverage is 0).
        coverage: (H, W) float32, which step of the one fallback order gave the pixel: 1 where
            cameras inside the aperture saw the point, FALLBACK_COVERAGE (0.5) where the
            nearest camera that sees it did, 0 where no camera saw it (the pixel is extended
            from the nearest covered pixels, smoothed away from them; its depth is 0). See README "How it works".
        t: the time rendered (seconds); frame: the asset frame index used.
        ms: wall time of the render in milliseconds.
    """

    rgb: np.ndarray
    depth: np.ndarray
    coverage: np.ndarray
    t: float = 0.0
    frame: int = 0
    ms: float = 0.0
    stale: bool = False  # set by lfplay.playback.session: rendered from an older decoded frame than t asks for
    # grouped assets (lfplay.asset.groups): the camera groups this frame was drawn from, and the
    # groups its rays reach that were not decoded in time (drawn from the nearest decoded cameras)
    groups: tuple = ()
    missing_groups: tuple = ()


class Player(CaptureChoices):
    """Plays an asset back from any pose.

    Attributes:
        asset: the validated asset.
        frames: frame count; fps: frame rate (frames per second).
        default_pose: a good pose to look from (the rig centre, looking into the scene).
    """

    def __init__(self, asset: Asset, cache_frames: int = 2, *, realtime: bool = False, queue_depth: int = 4,
                 device: str | None = None, group_cache_mb: float | None = None, group_wait: float | None = None,
                 prefetch_s: float = 0.3):
        """``realtime``: on a frame that fails to decode, warn and hold the last good frame
        (else raise ``lfplay.Error``). ``queue_depth``: frames a video asset decodes ahead.
        ``device``: where the kernels run: "cpu" (default), "cuda", "cuda:N" or "auto"
        (a GPU where Warp finds one, see ``lfplay.device.resolve``).

        Grouped assets (``lfplay.asset.groups``) decode only the camera groups a view's rays
        reach (``lfplay.playback.groups``): ``group_cache_mb`` bounds the decoded tiles held
        (default ``lfplay.asset.group_stream.DEFAULT_GROUP_CACHE_MB``); ``group_wait`` is how long
        a real-time render waits for a late group before drawing its pixels from the nearest
        decoded cameras (default one frame period; offline renders wait for every group);
        ``prefetch_s``: how far ahead, in seconds of the head's motion, groups are decoded."""
        self.device = resolve_device(device)
        self.asset = asset
        self.realtime = bool(realtime)
        self.queue_depth = queue_depth
        self._stream = None  # StreamReader, created on the first render of a video asset
        self.frames = asset.frames
        self.fps = asset.fps
        self._cache: OrderedDict[int, object] = OrderedDict()
        self._cache_size = max(1, int(cache_frames))
        self._lock = threading.Lock()
        # the manifest's stored estimate (``tune_focus``), else estimate_sigma of the first frame
        # loaded with depth
        self._noise_sigma = stored_sigma(asset)
        # the manifest's stored choice (``tune_focus``), else crossval.choose of the first frame
        # rendered in depth mode
        self._depth_aperture = stored_aperture(asset)
        self.loop_blend = loop_blend_frames(asset)
        if self.loop_blend:
            self._cache_size = max(self._cache_size, 3)  # the blend's two frames and the next one
        self._grouped = None  # lfplay.playback.groups.GroupedFrames of a grouped asset, made on first use
        self._group_opts = {"cache_mb": group_cache_mb, "wait": group_wait, "prefetch_s": prefetch_s}

    # ---------------------------------------------------------------------- properties
    @property
    def default_pose(self) -> Pose:
        dp = self.asset.manifest.get("default_pose")
        if isinstance(dp, dict):
            try:
                return Pose(dp.get("position"), dp.get("orientation"))
            except Error:
                pass
        s = self.asset.surface
        if s.kind == "plane":  # at the rig centre, looking along -normal, upright in the asset's up
            up = self.up
            x = np.cross(up, s.normal)
            if np.linalg.norm(x) < 1e-6:  # up along the view: keep the rig's own axes
                rot = np.stack([s.u_axis, s.v_axis, s.normal], axis=1)
            else:
                x = x / np.linalg.norm(x)
                rot = np.stack([x, np.cross(s.normal, x), s.normal], axis=1)
            return Pose(s.origin, matrix_to_quat(rot))
        if s.kind == "sphere":  # inward: outside looking at the centre; outward: at the centre
            return sphere_default_pose(self.asset)
        raise Error("default_pose: unsupported surface")

    @property
    def up(self) -> np.ndarray:
        """The asset's world up (``Asset.up``: recorded by importers, else the rig's, else the
        cameras' mean up). Default poses and camera paths without an up use it."""
        return self.asset.up

    def look_at(self, eye, target, up=None) -> Pose:
        """``Pose.look_at`` with this asset's up unless ``up`` is given."""
        return Pose.look_at(eye, target, self.up if up is None else up)

    def frame_index(self, t: float, loop: bool = True) -> int:
        """Frame shown at time t: floor(t * fps), looped or clamped to the sequence.

        Where the asset loops (``loop``, more than one frame, ``loop_blend`` > 0), the last
        ``loop_blend`` frames also show frame 0, cross-faded in (``loop_weight``); the index
        stays this captured frame (``render`` decodes frame 0 besides it)."""
        t = V.number(t, "t")
        if self.frames == 1:
            return 0
        x = t * self.fps + 1e-9
        if not math.isfinite(x) or abs(x) > 2**62:
            raise Error(f"t: {t!r} s at {self.fps:g} fps is beyond any frame index")
        i = math.floor(x)
        return i % self.frames if loop else min(max(i, 0), self.frames - 1)

    def loop_weight(self, t: float, loop: bool = True) -> float:
        """Weight of frame 0 in the view at time ``t`` (0: none). The loop's wrap point would
        jump from the last frame to the first; instead the last ``loop_blend`` frames fade
        into frame 0, its weight growing linearly with time from 0 where the fade begins
        (``frames - loop_blend`` frames in) to 1 at the wrap, where frame 0 then shows alone:
        the sequence runs on continuous across the wrap, frame 0 is shown at t = 0 as it was
        captured, and the period stays ``frames / fps``. Fading into the first frames as they
        play (rather than into frame 0 held) would need frames before frame 0 to start from.
        A static asset, a non-looping render and ``loop_blend`` 0 have no fade."""
        if not loop or self.frames == 1 or not self.loop_blend:
            return 0.0
        x = (V.number(t, "t") * self.fps) % self.frames
        start = self.frames - self.loop_blend
        if x < start:
            return 0.0
        return float(min(1.0, (x - start) / self.loop_blend))

    def has_state(self, frame: int, need_depth: bool = True) -> bool:
        """True when ``state(frame, need_depth)`` is cached (returns without decoding)."""
        key = (frame, bool(need_depth and self.asset.depth_files is not None))
        with self._lock:
            return key in self._cache

    def state(self, frame: int, need_depth: bool = True):
        """Uploaded kernel inputs for a frame (cached, least recently used out)."""
        return self._state(frame, need_depth)[0]

    def _state(self, frame: int, need_depth: bool = True):
        """(state, frame index actually shown: another one only when a real-time player holds
        the last good frame in place of one that failed to decode)."""
        key = (frame, bool(need_depth and self.asset.depth_files is not None))
        with self._lock:
            if key in self._cache:
                self._cache.move_to_end(key)
                return self._cache[key], frame
        a = self.asset
        if a.is_video:  # decoded ahead on the stream's thread; only the streams this render needs
            f = self._reader(key[1]).frame(frame)
            colour, depth = f.color, (f.depth if key[1] else None)
            if f.held:
                return make_state(a, colour, depth, self.device), f.index
        else:
            colour = a.load_color(frame)
            depth = a.load_depth(frame) if key[1] else None
        st = make_state(a, colour, depth, self.device)
        with self._lock:
            self._cache[key] = st
            while len(self._cache) > self._cache_size:
                self._cache.popitem(last=False)
        return st, frame

    def _reader(self, need_depth: bool):
        from lfplay.asset.stream import StreamReader

        with self._lock:
            r = self._stream
            if r is None or (need_depth and not r.want_depth):
                if r is not None:
                    r.close()
                # frames as the kernels read them: the 8-bit colour atlas in place, depth in one pass
                r = self._stream = StreamReader(self.asset, color=True, depth=need_depth, queue_depth=self.queue_depth,
                                                realtime=self.realtime, loop=True, layout="kernels")
            return r

    def close(self) -> None:
        """Stop the background decoder of a video asset (if one was started)."""
        with self._lock:
            if self._stream is not None:
                self._stream.close()
                self._stream = None
            if self._grouped is not None:
                self._grouped.close()
                self._grouped = None
            self._cache.clear()

    # ------------------------------------------------------------------------- render
    def render(self, pose: Pose, width: int = 512, height: int = 512, fov_y_deg: float = 40.0, focus=DEFAULT,
               t: float = 0.0, *, settings: RenderSettings | None = None, aperture_radius=DEFAULT,
               aperture_exponent=DEFAULT, iterations=DEFAULT, search=DEFAULT, occlusion=DEFAULT, resample=DEFAULT,
               coarse=DEFAULT, intrinsics: Intrinsics | None = None,
               loop: bool = True, threads: int | None = None, temporal=None) -> Frame:
        """Render the view from ``pose``.

        Args:
            pose: ``world_from_camera`` of the viewer.
            width, height: output size in pixels; fov_y_deg: vertical field of view.
            t: time in seconds (animated assets), looped unless ``loop`` is False.
            settings: a ``lfplay.RenderSettings`` (focus, aperture, depth search, resampling);
                default ``RenderSettings()``. Each of ``focus``, ``aperture_radius``,
                ``aperture_exponent``, ``iterations``, ``search``, ``occlusion``, ``resample`` and
                ``coarse`` given here replaces that field of ``settings`` (``DEFAULT``: not given):
            focus: "depth" (depth-based focusing, Cordingley 2017, section 7.6.1; the default),
                "plane" (the default focus distance), or a focus-plane distance in world units
                from the rig plane.
            aperture_radius: virtual aperture radius alpha in world units on the rig
                surface. Default in focus-plane modes: 1.5 x the rig's camera spacing (so
                that a view between cameras, or at a camera missing from the grid, blends its
                neighbours); in depth mode, with ``aperture_exponent`` also left out: the
                radius and exponent ``depth_aperture`` chose for this capture by
                cross-validation on its own cameras (1.5 to 3 spacings,
                ``lfplay.playback.crossval``).
            aperture_exponent: exponent s of the aperture weight (alpha - |x - c|)^s
                (default 4; in depth mode with no radius given, ``depth_aperture``'s).
            iterations: depth-search iterations (1-64; default 32: 16 march steps, 16 bisections).
            search: "march" (first surface, then bisection; the default) or "bisect" (the seed's).
            occlusion: leave out cameras whose own depth shows an occluder (default True).
            resample: how the depth-mode blend samples a camera whose footprint is clean:
                "bicubic" (Catmull-Rom: sharper), "bilinear" (passes less capture noise) or
                "auto" (default: a weight between the two from the capture's noise,
                ``noise_sigma`` and ``lfplay.playback.noise.cubic_weight``).
            coarse: a depth-focused frame with no last frame to seed it (planar rigs) searches
                a grid of pixels in full and seeds the rest from it (default True;
                ``RenderSettings.coarse``); False: every pixel searches in full.
            intrinsics: full pinhole intrinsics instead of width/height/fov.
            threads: CPU threads for this frame's bands (default: all cores).
            temporal: a ``lfplay.playback.temporal.TemporalDepth`` (what a Session passes):
                depth focusing seeded by the previous frame's depth where it applies.

        Returns:
            Frame with rgb (H, W, 3), depth (H, W), coverage (H, W). Where an animated asset
            loops, its last ``loop_blend`` frames cross-fade into frame 0 (``loop_weight``):
            rgb is the weighted mix of the two frames' renders, depth and coverage are the
            dominant one's (``frame``), the two rendered with the same settings, ``temporal``
            included (the same pose: one frame's depth is the other's best prior).
        """
        rs = RenderSettings.of(settings, focus=focus, aperture_radius=aperture_radius,
                               aperture_exponent=aperture_exponent, iterations=iterations, search=search,
                               occlusion=occlusion, resample=resample, coarse=coarse)
        if not isinstance(pose, Pose):
            raise Error(f"pose: expected lfplay.Pose, got {type(pose).__name__}")
        if intrinsics is None:
            k = Intrinsics.from_fov(V.size(width, "width"), V.size(height, "height"), fov_y_deg)
        elif isinstance(intrinsics, Intrinsics):
            k = intrinsics
            V.size(k.width, "intrinsics.width")
            V.size(k.height, "intrinsics.height")
        else:
            raise Error(f"intrinsics: expected lfplay.Intrinsics, got {type(intrinsics).__name__}")
        mode, fdist = self._focus(rs.focus)
        if threads is not None:
            threads = V.integer(threads, "threads", lo=1, hi=1024)
        t = V.number(t, "t")
        frame = self.frame_index(t, loop)
        t0 = time.perf_counter()
        # every argument is checked before any decode, upload or kernel
        alpha, s = rs.aperture_radius, rs.aperture_exponent
        sp = None
        if mode == "depth":
            near, far = self.asset.depth_range
            sp = search_for_iterations(near, far, rs.iterations, rs.search, occlusion=rs.occlusion)
        used = missing = ()
        if self.asset.groups is not None:  # only the camera groups this view reaches
            gf = self._groups()
            # the capture's one-off choices: from a fixed state (sp: depth mode only)
            alpha, s = self._aperture(sp, rs.resample, alpha, s, lambda: gf.reference_state(True), gf.spacing)
            gf.drop_reference()  # the choices are kept: its tiles need not be
            st, frame, used, missing = gf.state(frame, mode == "depth", pose, k, alpha, t, focus=fdist)
        else:
            st, frame = self._state(frame, need_depth=(mode == "depth"))
            alpha, s = self._aperture(sp, rs.resample, alpha, s, st, st.spacing)
        if mode == "depth" and temporal is not None and temporal.supports(st, sp):
            rgb, depth, cov = temporal.render(st, pose, k, alpha=alpha, s=s, search=sp, threads=threads)
        elif mode == "depth" and rs.coarse and st.surface.kind == "plane" and TemporalDepth.supports(st, sp):
            # planar rigs (a sphere rig's frames keep the full search of every pixel)
            rgb, depth, cov = render_single(st, pose, k, alpha=alpha, s=s, search=sp, threads=threads)
        else:
            rgb, depth, cov = st.render(pose, k, focus="depth" if mode == "depth" else fdist, alpha=alpha, s=s, search=sp,
                                        threads=threads)
        out = Frame(rgb, depth, cov, t, frame, 0.0, groups=tuple(used), missing_groups=tuple(missing))
        w0 = self.loop_weight(t, loop)
        if w0 > 0.0 and frame != 0:  # the loop's fade into frame 0: the same view of frame 0 at this wrap
            wrap = math.floor(t * self.fps / self.frames) * self.frames / self.fps
            f0 = self.render(pose, settings=rs, intrinsics=k, t=wrap, loop=loop, threads=threads, temporal=temporal)
            rgb = (1.0 - w0) * rgb + w0 * f0.rgb
            out = f0 if w0 >= 0.5 else out
            out = dataclasses.replace(out, rgb=rgb.astype(np.float32, copy=False), t=t)
        out.ms = (time.perf_counter() - t0) * 1e3
        return out

    def _groups(self):
        """The grouped asset's frame builder (``lfplay.playback.groups.GroupedFrames``)."""
        from lfplay.playback.groups import GroupedFrames

        with self._lock:
            if self._grouped is None:
                o = self._group_opts
                self._grouped = GroupedFrames(self, make_state, cache_mb=o["cache_mb"], wait=o["wait"], prefetch_s=o["prefetch_s"])
            return self._grouped

    def _focus(self, focus):
        """(mode, focus-plane distance) of a ``RenderSettings.focus`` (checked there): "depth"
        needs an asset with depth."""
        if focus == "depth":
            if not self.asset.has_depth:
                raise Error(f"focus='depth': asset {self.asset.path} has no depth; use focus='plane' or a distance")
            return "depth", None
        if focus == "plane":
            return "plane", self.focus_distance
        return "plane", float(focus)

    # ---------------------------------------- real-time objects in the light field
    @property
    def probes(self) -> np.ndarray:
        """(P, 3) world positions of the asset's light probes ((0, 3) without probes)."""
        from lfplay.playback.probes import field_of

        f = field_of(self.asset)
        return np.zeros((0, 3)) if f is None else f.positions.copy()

    def radiance_sh(self, points, t: float = 0.0, loop: bool = True) -> np.ndarray:
        """(N, 9, 3) incident-radiance harmonics at world points, interpolated from the probes."""
        from lfplay.playback.probes import query

        return query(self.asset, "radiance_sh", points, None, self.frame_index(t, loop))

    def irradiance(self, points, normals, t: float = 0.0, loop: bool = True) -> np.ndarray:
        """(N, 3) linear irradiance at world points on surfaces with the given normals."""
        from lfplay.playback.probes import query

        return query(self.asset, "irradiance", points, normals, self.frame_index(t, loop))

    def raycast(self, origins, directions, t: float = 0.0, max_distance=np.inf, *, loop: bool = True, **kw):
        """(distance (N,), inf on a miss; normal (N, 3)) of rays against the light field's depth."""
        from lfplay.playback.geometry_query import raycast

        return raycast(self._state(self.frame_index(t, loop))[0], origins, directions, max_distance, **kw)

    def collide_sphere(self, centres, radii, t: float = 0.0, *, loop: bool = True, **kw):
        """Contacts (point, normal, penetration depth, hit) of spheres with the light field's depth."""
        from lfplay.playback.geometry_query import collide_sphere

        return collide_sphere(self._state(self.frame_index(t, loop))[0], centres, radii, **kw)

    def render_stereo(self, head_pose: Pose, t: float = 0.0, ipd: float = 0.063, **kw) -> tuple[Frame, Frame]:
        """Render both eyes of a head pose; eyes offset by +-ipd/2 along the head's x axis."""
        return self.render_eyes(StereoRig(ipd).eyes(head_pose), t=t, **kw)

    def render_eyes(self, eyes, t: float = 0.0, *, temporal=(None, None), threads: int | None = None,
                    **kw) -> tuple[Frame, Frame]:
        """Render two eye poses with the same settings (``render``'s); ``temporal``: each eye's
        ``TemporalDepth`` (a Session's), or None.

        On the CPU with two or more threads, once this frame is loaded and the capture's one-off
        choices (noise estimate, depth aperture) are made, the two eyes render at once, each on
        half the threads: the same frames, with one wait for the threads per frame instead of one
        per eye and pass. The first such frame renders its eyes one after the other."""
        if threads is not None:
            threads = V.integer(threads, "threads", lo=1, hi=1024)
        if not (isinstance(temporal, (tuple, list)) and len(temporal) == 2):
            raise Error(f"temporal: expected a pair (left eye's, right eye's TemporalDepth or None), got {temporal!r}")
        eyes = tuple(eyes)
        if len(eyes) != 2:
            raise Error(f"eyes: expected two poses (left, right), got {len(eyes)}")
        n = default_threads() if threads is None else threads
        if n >= 2 and is_cpu(self.device) and self._settled(t, kw):
            reserve(n)  # both eyes' launches share the band pool
            kw1 = dict(kw, threads=max(1, n // 2))
            check = current_cancel()  # a caller's cancel scope holds on the eyes' threads too

            def eye(q):
                with cancel_when(check):
                    return self.render(eyes[q], t=t, temporal=temporal[q], **kw1)

            return tuple(eye_pool().map(eye, (0, 1)))
        return tuple(self.render(e, t=t, temporal=tm, threads=threads, **kw) for e, tm in zip(eyes, temporal))

    def _settled(self, t, kw) -> bool:
        """Whether a render with these settings at time t would load nothing and choose nothing
        once (its frame cached, the noise estimate and depth aperture it needs made): then two
        may run at once without doing either twice."""
        try:
            rs = RenderSettings.of(kw.get("settings"), **{k: kw[k] for k in SETTING_FIELDS if k in kw})
            mode, _ = self._focus(rs.focus)
            frame = self.frame_index(t, kw.get("loop", True))
        except Error:
            return False  # the render itself says what is wrong
        depth = mode == "depth"
        if not self.has_state(frame, depth):
            return False
        if depth and rs.resample == "auto" and self._noise_sigma is None:
            return False
        if depth and rs.aperture_radius is None and rs.aperture_exponent is None:
            return self._depth_aperture is not None
        return True


def tune_focus(path, *, device: str | None = None, progress=None, focus: bool = True) -> dict:
    """Choose the default focus plane of the asset at ``path`` by cross-validation
    (``Player.choose_focus``) and, where it has per-camera depth, the depth-mode aperture
    (``Player.choose_depth_aperture``) and the colour's noise (``Player.noise_sigma``, which
    sets depth mode's resampling), and store them in its manifest (``focus`` and
    ``focus_distance``, ``depth_aperture``, ``noise_sigma``) through
    ``lfplay.asset.writer.update_manifest``:
    atomically, the old asset kept whole on any error. ``focus=False``: the aperture and the
    noise alone (a capture, whose default focus comes from its depth). Returns the stored
    records: {"focus": ... or None, "depth_aperture": ... or None, "noise_sigma": ... or None}."""
    from lfplay.asset.writer import update_manifest

    player = open(path, device=device)
    try:
        rec = player.choose_focus(progress) if focus else None
        ap = player.choose_depth_aperture() if player.asset.has_depth else None
        sigma = player.estimate_noise() if player.asset.has_depth else None
    finally:
        player.close()
        player.asset.files.close()
    fields = {} if rec is None else {"focus": rec, "focus_distance": rec["distance"]}
    if ap is not None:
        fields["depth_aperture"] = ap
    if sigma is not None:
        fields["noise_sigma"] = sigma
    if fields:
        update_manifest(player.asset.path, fields)
    return {"focus": rec, "depth_aperture": ap, "noise_sigma": sigma}


def open(path, *, realtime: bool = False, device: str | None = None) -> Player:  # noqa: A001 - the public name is lfplay.open
    """Open the asset folder at ``path`` (a folder with lightfield.json) for playback.

    ``realtime``: a frame of a video asset that fails to decode is replaced by the last good
    one, with a warning (else ``lfplay.Error`` names the file and frame).
    ``device``: "cpu" (default), "cuda", "cuda:N" or "auto" (checked before the asset is read)."""
    device = resolve_device(device)
    return Player(read_asset(path), realtime=realtime, device=device)
