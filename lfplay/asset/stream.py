"""Streaming playback of an animated asset: decode ahead on a background thread.

    reader = StreamReader(asset, depth=True, queue_depth=4, realtime=False)
    for f in reader:                # frames in playback order (paced at fps when realtime)
        f.index, f.t, f.color, f.depth
    reader.seek(1.5)                # next frames start at floor(1.5 * fps)
    f = reader.frame_at(0.25)       # exactly frame floor(0.25 * fps) (looped), from the queue or by seeking
    reader.close()

One worker thread owns the decoders (PyAV containers are not thread-safe) and pushes
frames, colour and depth decoded together for the same index, into a queue of at most
``queue_depth`` entries: decoded frames held at once are at most queue_depth + 2 (the one
the worker is building and the last one handed out), whatever the sequence length.

A frame that fails to decode (truncated or corrupt file) arrives as an error naming the
file and the frame: offline (``realtime=False``) the reader raises ``lfplay.Error``;
real time, it warns and hands out the last good frame again (``held=True``).
"""

from __future__ import annotations

import atexit
import math
import queue
import threading
import time
import warnings
import weakref
from dataclasses import dataclass

import numpy as np

from lfplay.errors import Error


@dataclass
class StreamFrame:
    """One decoded time step.

    Attributes:
        index: frame index in the sequence; t: its start time (index / fps).
        color: (C, H, W, 3) float32 tiles, or None if colour was not asked for; with
            ``layout="kernels"``, a colour video's frames as decoded (``ColourAtlas``).
        depth: (C, H, W) float32 z-depth tiles (inf: no surface), or None; with
            ``layout="kernels"``, a depth video's as the kernels read them (``KernelDepth``).
        held: True when this is the last good frame repeated in place of one that failed.
    """

    index: int
    t: float
    color: np.ndarray | None
    depth: np.ndarray | None
    held: bool = False


@dataclass
class _Item:
    gen: int
    index: int
    frame: StreamFrame | None
    error: Exception | None = None  # an Error (bad or damaged input), or a bug raised in the worker


_END = "end"

# every running worker -> its thread: stopped and joined at interpreter exit, so no decoder is
# still inside FFmpeg while the interpreter tears down (that aborted the process, SIGABRT)
_LIVE: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def _stop_all(timeout: float = 10.0) -> None:
    """Stop every background decoder and wait for its thread (run at interpreter exit)."""
    items = list(_LIVE.items())
    for w, _ in items:
        w.shutdown()
    deadline = time.monotonic() + timeout
    for _, t in items:
        if t is not threading.current_thread():
            t.join(max(0.0, deadline - time.monotonic()))


atexit.register(_stop_all)


class StreamReader:
    """Background decoder of an asset's frames with a bounded queue, seek and loop.

    Args:
        asset: an ``lfplay.asset.reader.Asset`` (video, PNG or EXR streams).
        color, depth: which streams to decode (only these are opened).
        queue_depth: decoded frames buffered ahead (>= 1).
        realtime: pace iteration at the sequence rate and hold the last good frame on a
            decode error (with a warning); False: as fast as possible, errors raise.
        loop: wrap around at the end (else iteration stops, ``frame_at`` clamps).
        start: time in seconds of the first frame.
        layout: "tiles" (float32 tiles) or "kernels", the player's choice: a colour video's
            frames stay the 8-bit atlas they decode to (``lfplay.asset.images.ColourAtlas``),
            which the playback kernels read in place (no float32 conversion per frame), and a
            depth video's become the kernels' depth tiles in one pass
            (``lfplay.asset.depth.KernelDepth``: no copy at upload); PNG and EXR streams give
            float32 tiles either way.
    """

    def __init__(self, asset, *, color: bool = True, depth: bool = False, queue_depth: int = 4,
                 realtime: bool = False, loop: bool = True, start: float = 0.0, layout: str = "tiles"):
        if layout not in ("tiles", "kernels"):
            raise Error(f"layout: expected 'tiles' or 'kernels', got {layout!r}")
        if isinstance(queue_depth, bool) or not isinstance(queue_depth, int) or queue_depth < 1:
            raise Error(f"queue_depth: expected a positive integer, got {queue_depth!r}")
        if depth and asset.depth_files is None:
            raise Error(f"{asset.path}: depth was asked for but the asset has no depth stream")
        self.asset = asset
        self.frames, self.fps = asset.frames, asset.fps
        self.want_color, self.want_depth = bool(color), bool(depth)
        self.queue_depth = queue_depth
        self.realtime, self.loop = bool(realtime), bool(loop)
        self._w = w = _Worker(asset, self.want_color, self.want_depth, self.loop, queue_depth, self.index(start),
                              kernels=layout == "kernels")
        self._q, self._cv = w.q, w.cv
        self._expect = w.pos  # index of the next frame the consumer will receive
        self._last: StreamFrame | None = None  # last good frame handed out
        self._clock = None  # (wall time, frames handed out since) for realtime pacing
        self._served = 0
        self._lock = threading.Lock()
        self.errors: list[Error] = []
        self._thread = threading.Thread(target=w.run, name="lfplay-stream", daemon=True)
        self._finalizer = weakref.finalize(self, w.shutdown)  # an unclosed reader still stops its thread
        self._thread.start()
        _LIVE[w] = self._thread

    # ------------------------------------------------------------------------- time
    def index(self, t: float) -> int:
        """Frame index shown at time t: floor(t * fps), looped (or clamped) to the sequence."""
        if isinstance(t, bool) or not isinstance(t, (int, float, np.integer, np.floating)) or not math.isfinite(t):
            raise Error(f"t: expected a finite number of seconds, got {t!r}")
        i = math.floor(float(t) * self.fps + 1e-9)
        return i % self.frames if self.loop else min(max(i, 0), self.frames - 1)

    # ------------------------------------------------------------------------- control
    def seek(self, t: float) -> None:
        """Restart decoding at frame floor(t * fps); frames queued from before are dropped."""
        i = self.index(t)
        with self._lock:
            self._seek_index(i)

    def _seek_index(self, i: int) -> None:
        self._w.restart(i)
        self._expect = i
        self._clock = None

    def close(self) -> None:
        """Stop the worker and free its decoders."""
        self._w.shutdown()
        if threading.current_thread() is not self._thread:
            self._thread.join(timeout=10)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False

    @property
    def queued(self) -> int:
        """Frames decoded ahead and waiting in the queue now (<= queue_depth)."""
        return self._q.qsize()

    # ------------------------------------------------------------------------- consumer
    def __iter__(self):
        return self

    def __next__(self) -> StreamFrame:
        with self._lock:
            item = self._get()
            if item is _END:
                raise StopIteration
            if self.realtime:
                self._pace()
            return item

    def _pace(self) -> None:
        now = time.perf_counter()
        if self._clock is None:
            self._clock = now
            self._served = 0
        due = self._clock + self._served / self.fps
        if due > now:
            time.sleep(due - now)
        self._served += 1

    def frame_at(self, t: float) -> StreamFrame:
        """The frame of time t, exactly index floor(t * fps) (looped/clamped), decoded with the
        streams asked for. Reads on through the queue when the frame is just ahead, else seeks."""
        return self.frame(self.index(t))

    def frame(self, i: int) -> StreamFrame:
        """Frame ``i`` (0 <= i < frames); see ``frame_at``."""
        if isinstance(i, bool) or not isinstance(i, (int, np.integer)) or not 0 <= i < self.frames:
            raise Error(f"frame: expected an index from 0 to {self.frames - 1}, got {i!r}")
        i = int(i)
        with self._lock:
            last = self._last
            if last is not None and last.index == i and not last.held:
                return last
            ahead = self._ahead(self._expect, i)
            if ahead > self.queue_depth:
                self._seek_index(i)
            while True:
                item = self._get(target=i)
                if item is _END:  # no loop and past the end: start again at i
                    self._seek_index(i)
                    continue
                if item.index == i or item.held:
                    return item

    def _ahead(self, expect: int, i: int) -> float:
        d = i - expect
        if d < 0:
            return d % self.frames if self.loop else math.inf
        return d

    def _get(self, target: int | None = None):
        """Next item of the current generation: a StreamFrame, a held frame, or _END."""
        while True:
            try:
                item = self._q.get(timeout=0.5)
            except queue.Empty:
                if not self._thread.is_alive():
                    raise Error(f"{self.asset.path}: the decoder thread stopped") from None
                continue
            if item is _END:
                return _END
            if item.gen != self._w.gen:
                continue
            self._expect = (item.index + 1) % self.frames if self.loop else item.index + 1
            if item.error is None:
                self._last = item.frame
                return item.frame
            if not isinstance(item.error, Error):
                raise item.error  # a bug in the decoder thread stays a bug (not bad input)
            if target is not None and item.index != target:
                continue  # a failed frame on the way to the target is not the target's failure
            self.errors.append(item.error)
            if not self.realtime:
                raise item.error
            if self._last is None:
                raise Error(f"{item.error} (and no earlier good frame to hold)")
            warnings.warn(f"{item.error}; holding frame {self._last.index}", RuntimeWarning, stacklevel=3)
            held = self._last
            return StreamFrame(held.index, held.t, held.color, held.depth, held=True)


class _Worker:
    """The decode thread's side: owns the decoders; shares only the queue and the seek state."""

    def __init__(self, asset, color: bool, depth: bool, loop: bool, queue_depth: int, pos: int, kernels: bool = False):
        self.asset, self.want_color, self.want_depth, self.loop = asset, color, depth, loop
        self.frames, self.fps = asset.frames, asset.fps
        self.q: queue.Queue = queue.Queue(maxsize=queue_depth)
        self.cv = threading.Condition()
        self.gen = 0
        self.pos = pos  # where decoding (re)starts after a seek
        self.stop = False
        self.kernels = kernels  # video frames as the kernels read them (StreamReader's layout)

    def restart(self, i: int) -> None:
        with self.cv:
            self.gen += 1
            self.pos = i
            self._drain()
            self.cv.notify_all()

    def shutdown(self) -> None:
        with self.cv:
            self.stop = True
            self.gen += 1
            self._drain()
            self.cv.notify_all()

    def _drain(self) -> None:
        try:
            while True:
                self.q.get_nowait()
        except queue.Empty:
            pass

    def run(self) -> None:
        readers = {}
        try:
            gen, i = None, 0
            while True:
                with self.cv:
                    if self.stop:
                        return
                    if gen != self.gen:
                        gen, i = self.gen, self.pos
                if i >= self.frames:
                    if not self.loop:
                        if self._put(_END, gen):
                            with self.cv:  # wait for a seek or close
                                while gen == self.gen and not self.stop:
                                    self.cv.wait(0.5)
                        continue
                    i = 0
                item = self._decode(readers, gen, i)
                self._put(item, gen)
                i += 1
        finally:
            for r in readers.values():
                r.close()

    def _put(self, item, gen: int) -> bool:
        """Queue an item unless a seek or close makes it stale; True if queued."""
        while True:
            with self.cv:
                if self.stop or gen != self.gen:
                    return False
            try:
                self.q.put(item, timeout=0.05)
                return True
            except queue.Full:
                continue

    def _decode(self, readers: dict, gen: int, i: int) -> _Item:
        try:
            colour = self._load(readers, "color", i) if self.want_color else None
            depth = self._load(readers, "depth", i) if self.want_depth else None
        except Error as e:
            return _Item(gen, i, None, e)
        except Exception as e:  # noqa: BLE001 - a bug: handed to the consumer, which re-raises it as it is
            return _Item(gen, i, None, e)
        return _Item(gen, i, StreamFrame(i, i / self.fps, colour, depth))

    def _load(self, readers: dict, kind: str, i: int):
        a = self.asset
        if a.groups is not None and (kind == "color" or a.depth_video is not None):
            return self._load_groups(readers, kind, i)
        video = a.color_video if kind == "color" else a.depth_video
        if video is None:  # PNG/EXR stream: one file per frame
            return a.load_color(i) if kind == "color" else a.load_depth(i)
        if kind not in readers:
            from lfplay.asset.video import VideoReader

            readers[kind] = VideoReader(a.video_source(kind), video, kind)  # the file pinned at open
        raw = readers[kind].read(i)
        if kind == "color":
            return a.color_atlas(raw) if self.kernels else a.color_from_atlas(raw)
        return a.depth_from_codes(raw, kernels=self.kernels)

    def _load_groups(self, readers: dict, kind: str, i: int):
        """Every camera group's tiles of frame ``i`` in camera order (a grouped asset decoded
        whole), in this reader's layout."""
        from lfplay.asset.reader import group_tiles
        from lfplay.asset.video import VideoReader

        a = self.asset
        w, h = a.tile
        out = None
        for g in a.groups:
            key = (kind, g.index)
            if key not in readers:
                readers[key] = VideoReader(a.video_source(kind, g.index), g.color if kind == "color" else g.depth,
                                           kind, threads=1)
            t = group_tiles(a, g.index, readers[key].read(i), kind, kernels=self.kernels)
            if out is None:
                out = np.empty((len(a.cameras),) + t.shape[1:], t.dtype)
            out[g.cameras] = t
        return combined(out, kind, self.kernels, str(a.path))


def combined(tiles: np.ndarray, kind: str, kernels: bool, what: str = "tiles"):
    """Gathered group tiles in the reader's layout: with ``kernels``, (C, H, W, 3) uint8
    colour as a one-column ``ColourAtlas`` and depth as ``KernelDepth``; else as they are."""
    if not kernels:
        return tiles
    if kind == "color":
        from lfplay.asset.images import ColourAtlas

        c, h, w = tiles.shape[:3]
        return ColourAtlas(tiles.reshape(c * h, w, 3), c, 1, h, w, what)
    from lfplay.asset.depth import KernelDepth

    return KernelDepth(tiles)


# ------------------------------------------------------------------------- camera groups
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
            _LIVE[self] = t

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
