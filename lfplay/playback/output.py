"""Write rendered frames to a video file (PyAV, H.264) or to a folder of PNGs, atomically.

    with open_output("out.mp4", fps=24) as out:     # or "frames_dir/"
        out.write(frame.rgb)                          # (H, W, 3) float in [0, 1] or uint8

Nothing appears at the target until the ``with`` block ends without an error: a video is
written to a temporary file beside it and renamed; a PNG folder is built beside it and
renamed into place (replacing an earlier one).

``QueuedWriter`` moves a writer's work (the 8-bit conversion, the encode, the file writes) to
its own thread, behind a bounded queue, so that a render loop goes on with the next frame
while this one is written:

    with open_output("out.mp4", fps=24) as out, QueuedWriter(out) as q:
        q.write(frame.rgb)
"""

from __future__ import annotations

import math
import os
import queue
import shutil
import threading
from pathlib import Path

import numpy as np

from lfplay.asset.images import to_uint8, write_png
from lfplay.errors import Error

VIDEO_SUFFIXES = {".mp4": "mp4", ".mkv": "matroska", ".mov": "mov", ".webm": "webm"}


def is_video_path(path) -> bool:
    return Path(path).suffix.lower() in VIDEO_SUFFIXES


def _as_uint8(rgb) -> np.ndarray:
    a = np.asarray(rgb)
    if a.ndim != 3 or a.shape[2] != 3:
        raise Error(f"video frame: expected (H, W, 3), got shape {a.shape}")
    return a if a.dtype == np.uint8 else to_uint8(a)


class VideoWriter:
    """H.264 (yuv420p) in MP4/MKV/MOV, VP9 in WebM; odd sizes are padded by one pixel."""

    def __init__(self, path, fps: float, crf: int = 18):
        if not (isinstance(fps, (int, float)) and math.isfinite(fps) and fps > 0):
            raise Error(f"fps: expected a positive frame rate, got {fps!r}")
        self.path = Path(path)
        self.fps = fps
        self.crf = crf
        self.tmp = self.path.with_name(f".{self.path.stem}.writing-{os.getpid()}{self.path.suffix}")
        self.container = None
        self.stream = None
        self.size = None
        self.count = 0

    def __enter__(self):
        import av

        self.path.parent.mkdir(parents=True, exist_ok=True)
        from lfplay.asset.outputs import VIDEO_TAG, guard_replace

        guard_replace(self.path)
        fmt = VIDEO_SUFFIXES[self.path.suffix.lower()]
        self.container = av.open(str(self.tmp), "w", format=fmt)
        self.container.metadata["comment"] = VIDEO_TAG  # marks it as lfplay's: a later --out may replace it
        return self

    def write(self, rgb) -> None:
        from fractions import Fraction

        import av

        a = _as_uint8(rgb)
        h, w = a.shape[:2]
        if self.stream is None:
            self.size = (w, h)
            codec = "libvpx-vp9" if self.path.suffix.lower() == ".webm" else "libx264"
            rate = Fraction(self.fps).limit_denominator(1001)
            self.stream = self.container.add_stream(codec, rate=rate)
            self.stream.width = w + (w % 2)
            self.stream.height = h + (h % 2)
            self.stream.pix_fmt = "yuv420p"
            if codec == "libx264":
                self.stream.options = {"crf": str(self.crf), "preset": "veryfast"}
        elif (w, h) != self.size:
            raise Error(f"video frame {self.count}: size {w}x{h} differs from the first frame's {self.size[0]}x{self.size[1]}")
        if w % 2 or h % 2:
            a = np.pad(a, ((0, h % 2), (0, w % 2), (0, 0)), mode="edge")
        frame = av.VideoFrame.from_ndarray(np.ascontiguousarray(a), format="rgb24")
        for packet in self.stream.encode(frame):
            self.container.mux(packet)
        self.count += 1

    def __exit__(self, exc_type, exc, tb):
        try:
            if self.stream is not None:
                for packet in self.stream.encode():
                    self.container.mux(packet)
            self.container.close()
        except Exception:
            if exc_type is None:
                self.tmp.unlink(missing_ok=True)
                raise
        if exc_type is not None or self.count == 0:
            self.tmp.unlink(missing_ok=True)
            if exc_type is None:
                raise Error(f"{self.path}: no frames were written")
            return False
        from lfplay.asset.outputs import guard_replace, real_target

        try:
            guard_replace(self.path)  # at the swap too: the real target, lfplay's own (or permitted)
        except BaseException:
            self.tmp.unlink(missing_ok=True)
            raise
        os.replace(self.tmp, real_target(self.path))
        return False


class PngFolderWriter:
    """``frame_000000.png``, ``frame_000001.png``, ... in a folder, committed atomically."""

    def __init__(self, path):
        self.path = Path(path)
        self.tmp = self.path.with_name(f".{self.path.name}.writing-{os.getpid()}")
        self.count = 0

    def __enter__(self):
        from lfplay.asset.outputs import MARK, guard_replace

        if self.path.exists() and not self.path.is_dir():
            raise Error(f"{self.path}: exists and is not a folder (give a folder, or a .mp4 file name)")
        guard_replace(self.path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        if self.tmp.exists():
            shutil.rmtree(self.tmp)
        self.tmp.mkdir(parents=True)
        (self.tmp / MARK).write_text("frames written by lfplay play; lfplay may replace this folder\n")
        return self

    def write(self, rgb) -> None:
        write_png(self.tmp / f"frame_{self.count:06d}.png", _as_uint8(rgb))
        self.count += 1

    def __exit__(self, exc_type, exc, tb):
        if exc_type is not None:
            shutil.rmtree(self.tmp, ignore_errors=True)
            return False
        from lfplay.asset.folders import commit_folder

        commit_folder(self.tmp, self.path)
        return False


class QueuedWriter:
    """Writes frames to ``writer`` (an entered ``VideoWriter`` or ``PngFolderWriter``) on one
    thread of its own, in the order given: ``write`` only queues the frame (and blocks while
    ``depth`` frames wait, so memory stays bounded when the writer is the slower stage).

    One queue and one thread: frames can neither be lost nor reordered. A failure on the
    writer's thread is raised by the next ``write`` or at the end of the ``with`` block; the
    block's end waits until every queued frame is written (so the enclosing writer, closed
    next, holds them all). A frame is not copied: the caller must not change an array after
    queueing it (each render returns new arrays)."""

    _END = object()

    def __init__(self, writer, depth: int = 4):
        self.writer = writer
        self._q: queue.Queue = queue.Queue(maxsize=max(1, int(depth)))
        self._error: BaseException | None = None
        self._failed = False  # once a write failed, the rest are dropped
        self._thread = threading.Thread(target=self._run, name="lfplay-writer", daemon=True)
        self.queued = 0

    def __enter__(self):
        self._thread.start()
        return self

    def _run(self) -> None:
        while True:
            item = self._q.get()
            if item is self._END:
                return
            if self._failed:
                continue  # drain: the failure is reported once, by the caller's thread
            try:
                self.writer.write(item)
            except BaseException as e:  # re-raised on the caller's thread
                self._error, self._failed = e, True

    def _raise(self) -> None:
        if self._error is not None:
            e, self._error = self._error, None
            raise e

    def write(self, rgb) -> None:
        self._raise()
        self._q.put(rgb)
        self.queued += 1

    @property
    def count(self) -> int:
        """Frames the writer has written so far."""
        return self.writer.count

    def __exit__(self, exc_type, exc, tb):
        self._q.put(self._END)
        self._thread.join()
        if exc_type is None:
            self._raise()
        return False


def open_output(path, fps: float = 24.0):
    """A writer for ``path``: a video for .mp4/.mkv/.mov/.webm, else a folder of PNGs."""
    return VideoWriter(path, fps) if is_video_path(path) else PngFolderWriter(path)


def read_video(path) -> list[np.ndarray]:
    """Decode a video to a list of (H, W, 3) uint8 frames (for tests and tools)."""
    import av

    try:
        with av.open(str(path)) as c:
            return [f.to_ndarray(format="rgb24") for f in c.decode(video=0)]
    except (av.FFmpegError, OSError) as e:
        raise Error(f"{path}: cannot decode video ({e})") from None
