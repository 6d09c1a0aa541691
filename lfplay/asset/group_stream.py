"""Decoding the camera groups of a grouped asset (``lfplay.asset.groups``): worker threads
that decode the (group, frame) pairs the player wants, most urgent first, into a decoded-tile
cache of fixed size (``GroupStream``). The single-stream reader is ``lfplay.asset.stream``.
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass

import numpy as np

from lfplay.asset.stream import track
from lfplay.errors import Error

DEFAULT_GROUP_CACHE_MB = 256
DECODER_FRAMES = 8  # frames an open decoder is counted as holding (references, the one decoding, the converted picture)
IDLE_SECONDS = 1.0  # a group nobody has wanted for this long (in want() calls at the asset's rate) has its decoders closed


@dataclass
class GroupTiles:
    """One camera group's decoded frame: colour (n, H, W, 3) uint8 and depth (n, H, W)
    float32 in the kernels' form (1e30: no surface) or None; nbytes: what the cache counts."""

    group: int
    frame: int
    color: np.ndarray
    depth: np.ndarray | None
    nbytes: int


class GroupStream:
    """Decoders of a grouped asset's camera groups (``lfplay.asset.groups``) on worker
    threads, with a decoded-tile cache of fixed size.

    The player says, once a frame, which (group, frame) pairs it wants and how urgently
    (``want``: 0 for the frame on screen, higher for prefetch further ahead); everything
    else wanted before is dropped. Workers decode the most urgent first, each group's
    decoders owned by one worker at a time (PyAV is not thread-safe), so every group
    reads its frames in order and a seek costs at most a GOP per group.

    ``cache_mb`` MiB bound what the stream holds: the decoded tiles (``bytes``) plus the open
    decoders (``decoder_bytes``: ``DECODER_FRAMES`` frames of each open video). Prefetch opens
    no decoder past half of it. Past it, decoders close first: of groups nobody wants, then
    of groups wanted only for frames ahead (least urgent first), then tile
    entries go in this order: frames already shown, then entries nobody wants, farthest from
    the view point first, then wanted ones, least urgent first. What the current frame's
    wanted groups need stays, their tiles and decoders (a cache smaller than one view's
    groups holds that view and no more). A group nobody has wanted for ``IDLE_SECONDS`` of
    ``want`` calls (at the asset's frame rate) has its decoders closed, and at most
    ``max_open`` groups have decoders open.

    Decoding is single-threaded per video (``thread_count`` 1): the workers are the
    parallelism, one group each, and a small group's frame gains nothing from FFmpeg's
    threads. The depth code lookup runs once per decoded group frame, in the worker.

    Args:
        asset: a grouped ``Asset``; depth: decode the depth videos too.
        cache_mb: the cache's size; workers: decode threads.
    """

    def __init__(self, asset, *, depth: bool = True, cache_mb: float = DEFAULT_GROUP_CACHE_MB, workers: int = 2,
                 max_open: int = 64):
        if asset.groups is None:
            raise Error(f"{asset.path}: not a grouped asset (no camera groups)")
        if isinstance(cache_mb, bool) or not isinstance(cache_mb, (int, float)) or not cache_mb > 0:
            raise Error(f"cache_mb: expected a positive size in MiB, got {cache_mb!r}")
        if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
            raise Error(f"workers: expected a positive integer, got {workers!r}")
        self.asset = asset
        self.want_depth = bool(depth) and asset.depth_files is not None
        self.limit = int(cache_mb * 2**20)
        self.cv = threading.Condition()
        self.cache: dict = {}  # (group, frame) -> GroupTiles
        self.bytes = 0
        self.peak_bytes = 0  # the most tile bytes held
        self.peak_held = 0  # the most tile and decoder bytes held together
        self.requested: dict = {}  # (group, frame) -> priority, as the last want() asked
        self.taken: set = set()  # requested (group, frame) delivered and released (``release``)
        self.awaited: dict = {}  # (group, frame) -> get() calls waiting for it: never evicted
        self.wanted: dict = {}  # what of it is not decoded yet
        self.current = 0
        self.point = None  # the view's surface point (eviction by distance)
        self.busy: set = set()  # groups a worker is decoding
        self.failed: dict = {}  # (group, frame) -> Error
        self.decoded = 0  # (group, frame) decodes done, for stats
        self.decoded_groups: set = set()  # groups ever decoded
        self.max_open = max_open
        self._readers: dict = {}  # group -> {kind: VideoReader}, least recently used first
        # group -> (frame, its depth tiles) where the next frame's depth packet is the same
        # (``VideoReader.same_picture``): that frame's depth is these tiles, undecoded
        self._last_depth: dict = {}
        self._use: dict = {}
        self.decoder_bytes = 0  # DECODER_FRAMES frames of every open video
        self.wants = 0  # want() calls so far
        self._last_want: dict = {}  # group -> self.wants when it was last requested
        self.idle_wants = max(1, int(round(IDLE_SECONDS * asset.fps)))
        self.stop = False
        w, h = asset.tile
        per = w * h * (3 + (4 if self.want_depth else 0))
        self.group_bytes = [len(g.cameras) * per for g in asset.groups]
        self._video_bytes = {}  # (group, kind) -> what an open decoder of it is counted as
        for g in asset.groups:
            self._video_bytes[(g.index, "color")] = DECODER_FRAMES * int(g.color["width"]) * int(g.color["height"]) * 3 // 2
            if g.depth is not None:
                self._video_bytes[(g.index, "depth")] = DECODER_FRAMES * int(g.depth["width"]) * int(g.depth["height"]) * 2
        self._centres = None
        self._threads = [threading.Thread(target=self._run, name=f"lfplay-groups-{q}", daemon=True)
                         for q in range(workers)]
        for t in self._threads:
            t.start()
            track(self, t)

    # ----------------------------------------------------------------------- consumer
    def want(self, requests: dict, current: int, point=None, centres=None) -> None:
        """Replace what the workers decode: ``requests`` maps (group, frame) -> priority; the
        wanted groups of frame ``current`` from before are kept (a second eye's). ``point``
        (with the groups' ``centres`` (G, 3)): the view's surface point, for eviction."""
        with self.cv:
            keep = {k: p for k, p in self.requested.items() if k[1] == current and p == 0}
            self.requested = {**requests, **keep}
            self.taken = {k for k in self.taken if k in self.requested}
            self.wanted = {k: p for k, p in self.requested.items() if k not in self.cache and k not in self.taken}
            self.current = current
            self.wants += 1
            for g, _ in self.requested:
                self._last_want[g] = self.wants
            self._close_idle()
            if point is not None:
                self.point = np.asarray(point, np.float64)
            if centres is not None:
                self._centres = np.asarray(centres, np.float64)
            self._evict()
            for k in list(self.failed):
                if k[1] != current:
                    del self.failed[k]
            self.cv.notify_all()

    def get(self, frame: int, groups, timeout: float | None = None, first: bool = False) -> tuple[dict, dict]:
        """({group: GroupTiles} of ``frame`` decoded within ``timeout`` seconds (None: all of
        them, however long), {group: Error} of those that failed to decode); with ``first``,
        as soon as one of them is decoded or has failed."""
        groups = list(groups)
        deadline = None if timeout is None else time.monotonic() + timeout
        with self.cv:
            keys = [(g, frame) for g in groups]
            for k in keys:  # never evicted while awaited here (``_evict``)
                self.awaited[k] = self.awaited.get(k, 0) + 1
            try:
                return self._get(frame, groups, deadline, first)
            finally:
                for k in keys:
                    self.awaited[k] -= 1
                    if not self.awaited[k]:
                        del self.awaited[k]

    def _get(self, frame: int, groups: list, deadline, first: bool) -> tuple[dict, dict]:
        """``get``'s wait (under ``cv``; the awaited tiles are not evicted: a cache over its size
        would otherwise drop a tile of a frame already shown as soon as it is decoded)."""
        while True:
            got = {g: self.cache[(g, frame)] for g in groups if (g, frame) in self.cache}
            bad = {g: self.failed[(g, frame)] for g in groups if (g, frame) in self.failed}
            if len(got) + len(bad) == len(groups) or (first and (got or bad)) or self.stop:
                return got, bad
            for g in groups:
                if (g, frame) not in got and (g, frame) not in bad:
                    self.taken.discard((g, frame))
                    self.wanted.setdefault((g, frame), 0)
                    self.requested.setdefault((g, frame), 0)
            left = None if deadline is None else deadline - time.monotonic()
            if left is not None and left <= 0:
                return got, bad
            self.cv.wait(0.5 if left is None else min(left, 0.5))

    def release(self, frame: int, groups) -> None:
        """Drop ``groups``' tiles of ``frame``: the caller keeps a copy (a kernel state holds
        them). They stay requested, as delivered (``taken``: not decoded again by ``want``,
        their decoders kept as for the frame on screen); a ``get`` of them decodes them again."""
        with self.cv:
            for g in groups:
                k = (g, frame)
                tiles = self.cache.pop(k, None)
                if tiles is not None:
                    self.bytes -= tiles.nbytes
                    self.taken.add(k)
                self.wanted.pop(k, None)

    def close(self) -> None:
        self.shutdown()
        for t in self._threads:
            if t is not threading.current_thread():
                t.join(timeout=10)

    def shutdown(self) -> None:  # what _stop_all calls at exit
        with self.cv:
            self.stop = True
            self.cv.notify_all()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False

    # ------------------------------------------------------------------------ workers
    def _next(self):
        """The most urgent wanted (group, frame) no worker is on and not cached, or None."""
        best = None
        for k, p in self.wanted.items():
            if k[0] in self.busy or k in self.cache or k in self.failed:
                continue
            if p > 0 and k[0] not in self._readers and 2 * (self.decoder_bytes + self._decoders_of(k[0])) > self.limit:
                continue  # prefetch opens no decoder past half the cache
            key = (p, self._ahead(k[1]), k[0])
            if best is None or key < best[0]:
                best = (key, k)
        return None if best is None else best[1]

    def _ahead(self, f: int) -> int:
        return (f - self.current) % max(1, self.asset.frames)

    def _run(self) -> None:
        try:
            while True:
                with self.cv:
                    while not self.stop and (job := self._next()) is None:
                        self.cv.wait(0.2)
                    if self.stop:
                        return
                    g, f = job
                    self.busy.add(g)
                try:
                    tiles, err = self._decode(g, f), None
                except Error as e:
                    tiles, err = None, e
                with self.cv:
                    self.busy.discard(g)
                    self.wanted.pop((g, f), None)
                    if tiles is not None:
                        self.cache[(g, f)] = tiles
                        self.bytes += tiles.nbytes
                        self.decoded += 1
                        self.decoded_groups.add(g)
                        self._evict()
                        self.peak_bytes = max(self.peak_bytes, self.bytes)
                        self.peak_held = max(self.peak_held, self.bytes + self.decoder_bytes)
                    else:
                        self.failed[(g, f)] = err
                    self.cv.notify_all()
        finally:
            with self.cv:
                for g in list(self._readers):
                    if g not in self.busy:
                        self._close(g)

    def _decode(self, g: int, f: int) -> GroupTiles:
        from lfplay.asset.reader import group_tiles

        a = self.asset
        gr = a.groups[g]
        with self.cv:
            rs = self._readers.pop(g, None) or {}
            self._readers[g] = rs  # most recently used last
            self._close_idle()
        colour = group_tiles(a, g, self._reader(rs, g, "color").read(f), "color", kernels=True, threads=1)
        depth = None
        if self.want_depth:
            if gr.depth is not None:
                r = self._reader(rs, g, "depth")
                last = self._last_depth.pop(g, None)
                if last is not None and r.same_picture(last[0], f):  # the same packet: no decode
                    depth = last[1]
                else:
                    depth = group_tiles(a, g, r.read(f), "depth", kernels=True, threads=1)
                if r.same_picture(f, f + 1):  # kept for the next frame only where it repeats
                    self._last_depth[g] = (f, depth)
            else:  # per-frame EXR depth of the whole rig beside grouped colour: its cameras of it
                from lfplay.asset.depth import KernelDepth, no_surface

                d = a.load_depth(f)[gr.cameras]
                depth = np.where(no_surface(d), KernelDepth.FAR, d).astype(np.float32)
        return GroupTiles(g, f, colour, depth, colour.nbytes + (0 if depth is None else depth.nbytes))

    def _reader(self, rs: dict, g: int, kind: str):
        """Group ``g``'s open decoder of ``kind`` (opened here on first use; the caller owns ``g``)."""
        if kind not in rs:
            r = self.asset.open_group_video(g, kind)
            with self.cv:
                rs[kind] = r
                self.decoder_bytes += self._video_bytes[(g, kind)]
        return rs[kind]

    def _decoders_of(self, g: int) -> int:
        """What group ``g``'s decoders count as, open."""
        return sum(v for k, v in self._video_bytes.items() if k[0] == g and (k[1] == "color" or self.want_depth))

    def _close(self, g: int) -> None:
        """Close group ``g``'s decoders (under ``cv``; ``g`` not busy)."""
        self._last_depth.pop(g, None)
        for kind, r in self._readers.pop(g, {}).items():
            r.close()
            self.decoder_bytes -= self._video_bytes[(g, kind)]

    def _close_idle(self) -> None:
        """Close the decoders (not busy) of groups nobody has wanted for ``idle_wants`` want()
        calls, then of the least recently used groups past ``max_open`` (under ``cv``)."""
        for g in [q for q in self._readers if q not in self.busy
                  and self.wants - self._last_want.get(q, 0) > self.idle_wants]:
            self._close(g)
        while len(self._readers) > self.max_open:
            g = next((q for q in self._readers if q not in self.busy), None)
            if g is None:
                return
            self._close(g)

    def _evict(self) -> None:
        """Close decoders and drop entries until the cache is within its size (the order in the
        class docstring)."""
        if self.bytes + self.decoder_bytes <= self.limit:
            return
        urgency: dict = {}  # group -> its most urgent request
        for (q, _), p in self.requested.items():
            urgency[q] = min(p, urgency.get(q, p))
        for g in sorted((q for q in self._readers if q not in self.busy and urgency.get(q) != 0),
                        key=lambda q: -urgency.get(q, float("inf"))):
            if self.bytes + self.decoder_bytes <= self.limit:
                return
            self._close(g)
        half = self.asset.frames // 2

        def order(k):
            g, f = k
            if self._ahead(f) > half:  # behind the current frame: shown already
                return (0, 0.0)
            p = self.requested.get(k)
            if p is None:
                dist = 0.0 if self.point is None or self._centres is None else float(
                    np.linalg.norm(self._centres[g] - self.point))
                return (1, -dist)
            return (2, -p)

        for k in sorted((k for k in self.cache if not (k[1] == self.current and self.requested.get(k) == 0)
                         and k not in self.awaited), key=order):
            if self.bytes + self.decoder_bytes <= self.limit:
                break
            self.bytes -= self.cache.pop(k).nbytes
