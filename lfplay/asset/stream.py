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


def track(worker, thread: threading.Thread) -> None:
    """Stop ``worker`` (its ``shutdown()``) and join ``thread`` at interpreter exit, as every
    decoder of this module is (``lfplay.asset.group_stream`` registers its workers here)."""
    _LIVE[worker] = thread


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

        a = self.asset
        out = None
        for g in a.groups:
            key = (kind, g.index)
            if key not in readers:
                readers[key] = a.open_group_video(g.index, kind)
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
