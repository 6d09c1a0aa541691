"""Playback of a grouped asset (``lfplay.asset.groups``): per frame, a kernel state of only
the camera groups the view's rays reach.

For each render, ``GroupedFrames.state``:

1. works out the groups the pose's rays can reach (``Geometry.needed``: cameras within the
   aperture radius plus the fallback reach of where the view's rays cross the rig surface,
   the camera nearest each crossing, and on a planar rig the blend's fallback: the camera
   nearest each crossing that has the ray's focus point in its image, at the focus plane or
   across the depth search's bracket, however far from the view);
2. asks the decoders (``lfplay.asset.group_stream.GroupStream``) for them; then for the next
   frame's copy of the same groups (decoded while this frame renders); then for the groups
   the head will reach over the next ``prefetch_s`` seconds, from its velocity and turn
   rate between the last two renders (worked out at a few of those poses); everything else
   wanted before is dropped;
3. waits for the view's groups (offline: all of them; real time: ``wait`` seconds, then
   whatever has arrived, at least one group), copying each group's tiles into the kernel
   state's buffers as it arrives (the stream then drops its copy), and builds the state from
   exactly those groups' cameras, in camera order. A group that is late is left out: its
   pixels come from the nearest decoded cameras, through the kernels' own fallback, never
   from another frame; the Frame names it (``Frame.missing_groups``). A second view of the
   same frame (the other eye) copies the groups a kept state holds from it.

At most ``MAX_STATES`` kernel states are kept, and only of the frame on screen (and a loop
fade's other frame), so what playback holds beyond the stream's cache (``GroupStream``:
prefetched tiles and decoders within ``cache_mb``) is that many views' tiles, each frame's
tiles in memory once.

The state depends only on the pose, the settings and (real time) what arrived, never on
what else happens to be cached, so seeking gives the same frames as sequential playback.
With every group reached the state is the single-stream asset's, camera for camera.
"""

from __future__ import annotations

import math
import threading
import time
import weakref
from collections import OrderedDict
from dataclasses import dataclass
from types import SimpleNamespace

import numpy as np

from lfplay.asset.depth import KernelDepth
from lfplay.asset.groups import Geometry
from lfplay.asset.images import ColourAtlas
from lfplay.asset.group_stream import DEFAULT_GROUP_CACHE_MB, GroupStream
from lfplay.errors import Error
from lfplay.geometry.camera import Intrinsics
from lfplay.geometry.pose import Pose, matrix_to_quat
from lfplay.parallel import run_tasks
from lfplay.playback import crossval
from lfplay.playback.sphere import FALLBACK_REACH

MARGIN_SPACINGS = 1.0  # selection margin beyond the aperture: the planar lookup's window rounding
PREFETCH_SHARE = 0.75  # of the decoded-tile cache that prefetch may ask for
PREFETCH_RAYS = 9  # rays a side of the predicted views' selection (a hint: the frame's own uses 17)
PREFETCH_SAMPLES = 3  # predicted poses whose groups are worked out (``_predicted_needs``)
BRACKET_SAMPLES = 6  # depths of the depth search's bracket the fallback cameras are found for
MAX_STATES = 2  # kernel states kept, of this frame or a loop fade's two (``_keeps``): each holds a copy of its groups' tiles
POOL_BUFFERS = MAX_STATES + 2  # tile buffers kept for reuse (``GroupedFrames._buffers``)


def _claimed():  # the owner of a buffer taken while its state is built: never free
    return True


@dataclass(frozen=True)
class Kept:
    """A kept kernel state of ``frame`` and the groups ``groups`` (their cameras ``cameras``,
    sorted), with the tile buffers it reads: ``colour`` (N, h, w, 3) uint8 and ``depth``
    (N, h, w) float32 or None, row i camera ``cameras[i]``."""

    state: object
    frame: int
    groups: tuple
    cameras: np.ndarray
    colour: np.ndarray
    depth: np.ndarray | None


class GroupedFrames:
    """A player's kernel states of a grouped asset (see the module docstring).

    Attributes:
        geometry: the cameras' and groups' places on the surface; spacing: the rig's camera
            spacing (aperture radii are in its units); stream: the GroupStream (None until
            the first render); missing_frames: renders that had a missing group.
    """

    def __init__(self, player, build, *, cache_mb=None, wait=None, prefetch_s: float = 0.3, workers: int = 2):
        """``build(asset_like, colour, depth, device)``: the player's ``make_state``."""
        self.player = player
        self.build = build
        self.asset = a = player.asset
        self.geometry = Geometry(a)
        self.spacing = self.geometry.spacing
        self.cache_mb = DEFAULT_GROUP_CACHE_MB if cache_mb is None else cache_mb
        self.wait = 1.0 / a.fps if wait is None else float(wait)
        if not (math.isfinite(self.wait) and self.wait >= 0):
            raise Error(f"group_wait: expected a non-negative number of seconds, got {wait!r}")
        if isinstance(prefetch_s, bool) or not isinstance(prefetch_s, (int, float)) or not 0 <= prefetch_s <= 10:
            raise Error(f"prefetch_s: expected 0 to 10 seconds, got {prefetch_s!r}")
        self.prefetch_s = float(prefetch_s)
        self.workers = workers
        self.stream: GroupStream | None = None
        self._states: OrderedDict = OrderedDict()
        self._ref: dict = {}
        self._last = None  # (t, pose) of the last render: the head's velocity
        self.missing_frames = 0
        self._pool: list = []  # tile buffers (``_buffers``)
        self._pool_lock = threading.Lock()
        self._lock = threading.Lock()  # state()

    # ------------------------------------------------------------------------ streams
    def _stream(self, depth: bool) -> GroupStream:
        s = self.stream
        if s is None or (depth and not s.want_depth and self.asset.depth_files is not None):
            if s is not None:
                s.close()
            s = self.stream = GroupStream(self.asset, depth=depth or self.asset.depth_files is not None,
                                          cache_mb=self.cache_mb, workers=self.workers)
        return s

    def close(self) -> None:
        if self.stream is not None:
            self.stream.close()
            self.stream = None
        self._states.clear()
        self._ref.clear()
        with self._pool_lock:
            self._pool.clear()

    # ---------------------------------------------------------------------- selection
    def reach(self, alpha: float) -> float:
        """Selection radius on the surface for aperture radius ``alpha``: the aperture (a
        sphere's fallback looks ``FALLBACK_REACH`` apertures out) plus a spacing of margin."""
        r = alpha * (FALLBACK_REACH if self.asset.surface.kind == "sphere" else 1.0)
        return r + MARGIN_SPACINGS * self.spacing

    def depths(self, depth: bool, focus=None) -> list[float]:
        """Plane depths behind the rig where a render's focus points lie, for the selection's
        fallback cameras (``Geometry.needed``): the focus plane's (``focus``), or with
        ``depth`` the depth search's bracket (the asset's depth range) at ``BRACKET_SAMPLES``
        depths even in inverse depth."""
        if not depth:
            return [] if focus is None else [float(focus)]
        near, far = self.asset.depth_range
        return [1.0 / v for v in np.linspace(1.0 / near, 1.0 / far, BRACKET_SAMPLES)]

    def needed(self, pose: Pose, k: Intrinsics, alpha: float, depths=None, rays: int = 17) -> list[int]:
        """Groups a render of ``pose`` reads (``Geometry.needed`` on ``rays`` x ``rays`` of its
        rays, with the ``reach`` of ``alpha`` and the fallback cameras of the focus points at
        ``depths``)."""
        return self.geometry.needed(pose, k, self.reach(alpha), n=rays, depths=depths,
                                    margin=MARGIN_SPACINGS * self.spacing, search=bool(depths) and len(depths) > 1)

    def _predicted(self, pose: Pose, t: float):
        """Poses at t + j / fps (j = 1, 2, ...) up to ``prefetch_s`` ahead, moving on at the
        velocity and turn rate between the last render and this one (none: staying put)."""
        fps = self.asset.fps
        n = int(math.ceil(self.prefetch_s * fps))
        v = np.zeros(3)
        axis, rate = np.array([0.0, 0.0, 1.0]), 0.0
        last = self._last
        if last is not None and 0 < t - last[0] <= 0.5:
            dt = t - last[0]
            v = (pose.position - last[1].position) / dt
            rel = pose.rotation @ last[1].rotation.T
            ang = math.acos(max(-1.0, min(1.0, (np.trace(rel) - 1.0) / 2.0)))
            w = np.array([rel[2, 1] - rel[1, 2], rel[0, 2] - rel[2, 0], rel[1, 0] - rel[0, 1]])
            if ang > 1e-9 and np.linalg.norm(w) > 1e-12:
                axis, rate = w / np.linalg.norm(w), ang / dt
        for j in range(1, n + 1):
            tau = j / fps
            a = rate * tau
            kx = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
            rot = np.eye(3) + math.sin(a) * kx + (1 - math.cos(a)) * (kx @ kx)
            yield j, Pose(pose.position + v * tau, matrix_to_quat(rot @ pose.rotation))

    def _predicted_needs(self, pose: Pose, t: float, k: Intrinsics, alpha: float, zs, need):
        """(j, groups) for the predicted poses j frames ahead (``_predicted``): the groups are
        worked out (``needed``, ``PREFETCH_RAYS`` a side) at ``PREFETCH_SAMPLES`` of those poses
        spread evenly to the last one, and a frame between two samples asks for both samples'
        groups (before the first sample: this frame's ``need`` and the first's). The head's
        reach between samples overlaps (the selection's radius spans several spacings), and
        each frame's own render still works out and waits for exactly its own groups."""
        preds = list(self._predicted(pose, t))
        if not preds:
            return
        step = max(1, math.ceil(len(preds) / PREFETCH_SAMPLES))
        marks = list(range(step - 1, len(preds), step))
        if marks[-1] != len(preds) - 1:
            marks.append(len(preds) - 1)
        last, q0 = set(need), 0
        for m in marks:
            here = self.needed(preds[m][1], k, alpha, zs, rays=PREFETCH_RAYS)
            both = sorted(last.union(here))
            for q in range(q0, m + 1):
                yield preds[q][0], (here if q == m else both)
            last, q0 = set(here), m + 1

    # ---------------------------------------------------------------------------- state
    def state(self, frame: int, depth: bool, pose: Pose, k: Intrinsics, alpha: float, t: float, focus=None):
        """(kernel state, frame, groups used, groups missing) for a render of ``pose``;
        ``focus``: the focus plane's distance of a focus-plane render (None: the aperture's
        reach alone). One at a time (a stereo pair's eyes: the second finds the first's tiles
        in its state)."""
        with self._lock:
            return self._state(frame, depth, pose, k, alpha, t, focus)

    def _state(self, frame: int, depth: bool, pose: Pose, k: Intrinsics, alpha: float, t: float, focus):
        a = self.asset
        stream = self._stream(depth)
        zs = self.depths(depth, focus)
        need = self.needed(pose, k, alpha, zs)
        reqs = {(g, frame): 0 for g in need}
        budget = PREFETCH_SHARE * stream.limit
        used_bytes = sum(stream.group_bytes[g] for g in need)
        if self.prefetch_s > 0 and a.frames > 1:  # the next frame of this view's groups: the likeliest next need
            for g in need:
                if used_bytes < budget:
                    reqs.setdefault((g, (frame + 1) % a.frames), 1)
                    used_bytes += stream.group_bytes[g]
        for j, groups in self._predicted_needs(pose, t, k, alpha, zs, need):
            f = (frame + j) % a.frames
            if used_bytes >= budget:
                break
            for g in groups:
                if (g, f) not in reqs and used_bytes < budget:
                    reqs[(g, f)] = j
                    used_bytes += stream.group_bytes[g]
        self._last = (float(t), pose)
        # this frame's groups that a kept state holds are copied from it: the stream dropped
        # them as that state took them (``GroupStream.release``: they stay requested, decoded)
        held = self._held(frame, depth)
        stream.want(reqs, frame, self.geometry.view_point(pose), self.geometry.centres)
        kept = self._states.get((frame, depth, tuple(need)))
        if kept is not None:  # every group of this view, in a kept state (a repeated view)
            self._states.move_to_end((frame, depth, tuple(need)))
            return kept.state, frame, list(need), []
        kept = self._assemble(frame, depth, need, held, stream, pose)
        missing = sorted(set(need) - set(kept.groups))
        if missing:
            self.missing_frames += 1
        return kept.state, frame, list(kept.groups), missing

    def _held(self, frame: int, depth: bool) -> dict:
        """{group: its tiles of ``frame`` in a kept state} (per camera: views of the state's
        buffers; ``source``, the state, stays alive while they are copied)."""
        want_depth = bool(depth and self.asset.depth_files is not None)
        out = {}
        for kept in self._states.values():
            if kept.frame != frame or (want_depth and kept.depth is None):
                continue
            for g in kept.groups:
                if g not in out:
                    pos = np.searchsorted(kept.cameras, self.asset.groups[g].cameras)
                    out[g] = SimpleNamespace(color=[kept.colour[p] for p in pos], source=kept,
                                             depth=None if kept.depth is None else [kept.depth[p] for p in pos])
        return out

    def _assemble(self, frame: int, depth: bool, need: list[int], held: dict, stream: GroupStream, pose,
                  reference: bool = False) -> "Kept":
        """The kept state of ``frame`` for the groups ``need``: their tiles copied into one view's
        tile buffers as each group arrives (from ``held``, then from the decoders, each dropped
        from the stream once copied, so a frame's tiles are in memory once). Offline every group
        is waited for (a decode error raises); in real time for ``wait`` seconds, then whatever
        has arrived (at least one group: the nearest to the view is waited for where none has),
        the rows of the missing groups' cameras closed up. The kept states of other frames (but
        a loop fade's partner, ``_keeps``) go first, then the oldest past ``MAX_STATES``, so
        their buffers may be reused (a state ``held`` copies from stays alive until copied).
        A ``reference`` state (``reference_state``) is waited for whole and not kept here."""
        a = self.asset
        if not reference:
            fade = getattr(self.player, "loop_blend", 0)
            for old in [q for q in self._states if not self._keeps(q[0], frame, fade)]:
                del self._states[old]
            while len(self._states) >= MAX_STATES:
                self._states.popitem(last=False)
        idx = np.sort(np.concatenate([a.groups[g].cameras for g in need]))
        w, h = a.tile
        entry = self._buffers(len(idx), h, w, bool(depth and a.depth_files is not None))
        colour = entry["colour"][:len(idx)]
        dep = None if entry["depth"] is None else entry["depth"][:len(idx)]

        def put(g, tiles):
            for j, p in enumerate(np.searchsorted(idx, a.groups[g].cameras)):
                colour[p] = tiles.color[j]
                if dep is not None:
                    dep[p] = tiles.depth[j]

        try:
            here = [g for g in need if g in held]
            run_tasks(lambda q: put(here[q], held[here[q]]), len(here))
            got = set(here)
            todo = [g for g in need if g not in got]
            realtime = self.player.realtime and not reference
            deadline = time.monotonic() + self.wait if realtime else None
            bad: dict = {}
            while todo:
                left = None if deadline is None else max(0.0, deadline - time.monotonic())
                arrived, failed = stream.get(frame, todo, left, first=True)
                if failed and not realtime:
                    raise next(iter(failed.values()))
                for g, tiles in arrived.items():
                    put(g, tiles)
                stream.release(frame, list(arrived))
                got.update(arrived)
                bad.update(failed)
                todo = [g for g in todo if g not in arrived and g not in failed]
                if not arrived and not failed:
                    break  # the wait is over
            if not got:  # nothing in time: the group nearest the view (never a black frame)
                point = self.geometry.view_point(pose)
                for g in sorted((g for g in need if g not in bad),
                                key=lambda g: float(np.linalg.norm(self.geometry.centres[g] - point))):
                    arrived, _ = stream.get(frame, [g], None)
                    if arrived:
                        put(g, arrived[g])
                        stream.release(frame, [g])
                        got.add(g)
                        break
                if not got:
                    raise Error(f"{a.path}: frame {frame}: no camera group of this view could be decoded "
                                f"({'; '.join(str(e) for e in bad.values()) or 'decoder stopped'})")
            used = sorted(got)
            if len(used) < len(need):  # close up the missing groups' rows (each moves down, in order)
                keep = np.flatnonzero(np.isin(idx, np.concatenate([a.groups[g].cameras for g in used])))
                for d, s in enumerate(keep):
                    if d != s:
                        colour[d] = colour[s]
                        if dep is not None:
                            dep[d] = dep[s]
                idx, colour = idx[keep], colour[:len(keep)]
                dep = None if dep is None else dep[:len(keep)]
            kept = None if reference else self._states.get((frame, depth, tuple(used)))
            if kept is not None:  # the same groups as a kept state (the same late ones)
                entry["owner"] = None
                return kept
            kept = self._finish(entry, used, idx, colour, dep, frame)
        except BaseException:
            entry["owner"] = None
            raise
        if not reference:
            self._states[(frame, depth, tuple(used))] = kept
        return kept

    def _keeps(self, kept: int, frame: int, fade: int) -> bool:
        """Whether a state of frame ``kept`` stays when one of ``frame`` is made: the same frame
        (a second eye's view), or the two frames of a loop's fade (frame 0 and one of the last
        ``fade`` frames, rendered in turn). A state of any other frame is not asked for again
        in playback, and each holds its view's tiles."""
        if kept == frame:
            return True
        last = self.asset.frames - fade
        return fade > 0 and ((kept == 0 and frame >= last) or (frame == 0 and kept >= last))

    def _finish(self, entry: dict, used: list[int], idx: np.ndarray, colour: np.ndarray, dep, frame: int) -> "Kept":
        """The kernel state of cameras ``idx`` whose tiles are in ``colour`` and ``dep`` (views of
        the buffers ``entry``, which the state then owns)."""
        a = self.asset
        w, h = a.tile
        sub = SimpleNamespace(surface=a.surface, cameras=[a.cameras[i] for i in idx], proxies=a.proxies,
                              load_proxy_depth=a.load_proxy_depth, path=a.path)
        atlas = ColourAtlas(colour.reshape(len(idx) * h, w, 3), len(idx), 1, h, w, str(a.path))
        st = self.build(sub, atlas, None if dep is None else KernelDepth(dep), self.player.device)
        entry["owner"] = weakref.ref(st)
        return Kept(st, frame, tuple(used), idx, colour, dep)

    def _buffers(self, n: int, h: int, w: int, depth: bool) -> dict:
        """Tile buffers for a state of ``n`` cameras: {"colour": (N, h, w, 3) uint8, "depth":
        (N, h, w) float32 or None, "owner"}, N >= n, from the pool where no live state holds
        one (its ``owner`` gone), else new. A view's buffers are that many megabytes: taking
        them from the pool spares the page faults of fresh memory on every frame, and the pool
        keeps no more buffers than the states that may be alive (MAX_STATES, a state copied
        from while it is evicted, the reference state)."""
        with self._pool_lock:
            free = [e for e in self._pool if (e["owner"] is None or e["owner"]() is None)
                    and (e["depth"] is not None) == depth and e["colour"].shape[1:3] == (h, w)]
            fit = [e for e in free if len(e["colour"]) >= n]
            if fit:
                e = min(fit, key=lambda e: len(e["colour"]))
            else:
                if free:  # too small: replaced by a larger one
                    self._pool = [x for x in self._pool if x is not free[0]]
                e = {"colour": np.empty((n, h, w, 3), np.uint8),
                     "depth": np.empty((n, h, w), np.float32) if depth else None, "owner": None}
                if len(self._pool) < POOL_BUFFERS:
                    self._pool.append(e)
            e["owner"] = _claimed
            return e

    def drop_reference(self) -> None:
        """Forget the reference states (``reference_state`` makes them again when asked)."""
        self._ref.clear()

    def reference_state(self, depth: bool):
        """The state the capture's one-off choices are made from (noise estimate, depth
        aperture): frame 0 of the groups the default pose reaches with the widest aperture
        candidate. Fixed, so those choices do not depend on where playback starts."""
        depth = bool(depth and self.asset.depth_files is not None)
        if depth not in self._ref:
            widest = max(r for r, _ in crossval.CANDIDATES) * self.spacing
            need = self.needed(self.player.default_pose, Intrinsics.from_fov(64, 64, 40.0), widest,
                               self.depths(depth))
            with self._lock:
                kept = self._assemble(0, depth, need, {}, self._stream(depth), self.player.default_pose,
                                      reference=True)
            self._ref[depth] = kept.state
        return self._ref[depth]
