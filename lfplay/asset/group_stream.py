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

    The cache holds at most ``cache_mb`` MiB of decoded tiles. Past it, entries go in this
    order: frames already shown, then entries nobody wants, farthest from the view point
    first, then wanted ones, least urgent first; the current frame's wanted groups stay (a
    cache smaller than one view's groups holds that view and no more).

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
        self.peak_bytes = 0
        self.requested: dict = {}  # (group, frame) -> priority, as the last want() asked
        self.wanted: dict = {}  # what of it is not decoded yet
        self.current = 0
        self.point = None  # the view's surface point (eviction by distance)
        self.busy: set = set()  # groups a worker is decoding
        self.failed: dict = {}  # (group, frame) -> Error
        self.decoded = 0  # (group, frame) decodes done, for stats
        self.decoded_groups: set = set()  # groups ever decoded
        self.max_open = max_open
        self._readers: dict = {}  # group -> {kind: VideoReader}, least recently used first
        self._use: dict = {}
        self.stop = False
        w, h = asset.tile
        per = w * h * (3 + (4 if self.want_depth else 0))
        self.group_bytes = [len(g.cameras) * per for g in asset.groups]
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
            self.wanted = {k: p for k, p in self.requested.items() if k not in self.cache}
            self.current = current
            if point is not None:
                self.point = np.asarray(point, np.float64)
            if centres is not None:
                self._centres = np.asarray(centres, np.float64)
            for k in list(self.failed):
                if k[1] != current:
                    del self.failed[k]
            self.cv.notify_all()

    def get(self, frame: int, groups, timeout: float | None = None) -> tuple[dict, dict]:
        """({group: GroupTiles} of ``frame`` decoded within ``timeout`` seconds (None: all of
        them, however long), {group: Error} of those that failed to decode)."""
        groups = list(groups)
        deadline = None if timeout is None else time.monotonic() + timeout
        with self.cv:
            while True:
                got = {g: self.cache[(g, frame)] for g in groups if (g, frame) in self.cache}
                bad = {g: self.failed[(g, frame)] for g in groups if (g, frame) in self.failed}
                if len(got) + len(bad) == len(groups) or self.stop:
                    return got, bad
                for g in groups:
                    if (g, frame) not in got and (g, frame) not in bad:
                        self.wanted.setdefault((g, frame), 0)
                        self.requested.setdefault((g, frame), 0)
                left = None if deadline is None else deadline - time.monotonic()
                if left is not None and left <= 0:
                    return got, bad
                self.cv.wait(0.5 if left is None else min(left, 0.5))

    def cached(self, frame: int) -> list[int]:
        """Groups of ``frame`` in the cache now."""
        with self.cv:
            return sorted(g for g, f in self.cache if f == frame)

    def close(self) -> None:
        GroupStream._shutdown(self.cv, self)
        for t in self._threads:
            if t is not threading.current_thread():
                t.join(timeout=10)

    def shutdown(self) -> None:  # what _stop_all calls at exit
        GroupStream._shutdown(self.cv, self)

    @staticmethod
    def _shutdown(cv, self) -> None:
        with cv:
            self.stop = True
            cv.notify_all()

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
                    else:
                        self.failed[(g, f)] = err
                    self.cv.notify_all()
        finally:
            with self.cv:
                for rs in self._readers.values():
                    for r in rs.values():
                        r.close()
                self._readers.clear()

    def _decode(self, g: int, f: int) -> GroupTiles:
        from lfplay.asset.reader import group_tiles
        from lfplay.asset.video import VideoReader

        a = self.asset
        gr = a.groups[g]
        with self.cv:
            rs = self._readers.pop(g, None) or {}
            self._readers[g] = rs  # most recently used last
            self._close_idle()
        if "color" not in rs:
            rs["color"] = VideoReader(a.video_source("color", g), gr.color, "color", threads=1)
        colour = group_tiles(a, g, rs["color"].read(f), "color", kernels=True)
        depth = None
        if self.want_depth:
            if gr.depth is not None:
                if "depth" not in rs:
                    rs["depth"] = VideoReader(a.video_source("depth", g), gr.depth, "depth", threads=1)
                depth = group_tiles(a, g, rs["depth"].read(f), "depth", kernels=True)
            else:  # per-frame EXR depth of the whole rig beside grouped colour: its cameras of it
                from lfplay.asset.depth import KernelDepth, no_surface

                d = a.load_depth(f)[gr.cameras]
                depth = np.where(no_surface(d), KernelDepth.FAR, d).astype(np.float32)
        return GroupTiles(g, f, colour, depth, colour.nbytes + (0 if depth is None else depth.nbytes))

    def _close_idle(self) -> None:
        """Close the decoders of the least recently used groups past ``max_open`` (not busy)."""
        while len(self._readers) > self.max_open:
            g = next((q for q in self._readers if q not in self.busy), None)
            if g is None:
                return
            for r in self._readers.pop(g).values():
                r.close()

    def _evict(self) -> None:
        """Drop entries until the cache is within its size (the order in the class docstring)."""
        if self.bytes <= self.limit:
            return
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

        for k in sorted((k for k in self.cache if not (k[1] == self.current and self.requested.get(k) == 0)),
                        key=order):
            if self.bytes <= self.limit:
                break
            self.bytes -= self.cache.pop(k).nbytes
