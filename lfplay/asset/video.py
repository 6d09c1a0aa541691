"""Video-packed atlases: encode and decode atlas sequences with PyAV (imported lazily).

One video file per stream: the colour atlases of every frame in one file (H.264, H.265,
AV1 or lossless FFV1), the depth atlases in another (16-bit FFV1 ``gray16le``). Both are
Matroska files; the manifest records codec, pixel format, CRF, frame rate, frame count,
time base and the padded video size, so a player decodes without guessing.

Colour: 8-bit sRGB (as the PNG atlases), converted to Y'CbCr with the BT.709 matrix at full
range (``yuv420p`` / ``yuv444p``); FFV1 stores RGB (``bgr0``) and is exact.

Depth (seed 9.1.3, future work): z-depth is quantised in inverse depth between ``near``
and ``far`` so that near surfaces keep their precision::

    code 0            no surface (sky; decodes to inf)
    code c in 1..N    1/z = 1/far + (c - 1) / (N - 1) * (1/near - 1/far),  N = 2**bits - 1

The largest relative depth error this introduces for near <= z <= far is
``depth_error_bound(near, far, bits)`` (half a code step at the far plane).

Frames are addressed by index: frame i is the i-th packet in presentation order, so
seeking is frame accurate whatever the container's time base.
"""

from __future__ import annotations

import bisect
import hashlib
import math
import os
import threading
import zlib
from fractions import Fraction
from pathlib import Path

import numpy as np

from lfplay import limits
from lfplay.errors import Error

CONTAINER = "matroska"
EXTENSION = ".mkv"
# codec name in the manifest -> (encoder, pixel formats it can write)
CODECS = {
    "h264": ("libx264", ("yuv420p", "yuv444p")),
    "h265": ("libx265", ("yuv420p", "yuv444p")),
    "av1": ("libsvtav1", ("yuv420p",)),
    "ffv1": ("ffv1", ("bgr0", "gray16le")),
}
DEFAULT_CRF = {"h264": 18, "h265": 20, "av1": 30}
COLOR_MATRIX = "bt709"
COLOR_RANGE = "full"
DEPTH_BITS = 16

_AV = None


def av():
    """Import PyAV once, on first use, with its log quietened (static assets never get here)."""
    global _AV
    if _AV is None:
        os.environ.setdefault("SVT_LOG", "1")  # SVT-AV1: errors only
        import av as _av

        _av.logging.set_level(_av.logging.FATAL)  # failures surface as lfplay.Error instead
        _AV = _av
    return _AV


# ------------------------------------------------------------------------ depth quantisation
def depth_error_bound(near: float, far: float, bits: int = DEPTH_BITS) -> float:
    """Largest relative error |z' - z| / z of inverse-depth quantisation for near <= z <= far."""
    n = 2**bits - 1
    step = (1.0 / near - 1.0 / far) / (n - 1)
    half = 0.5 * step * far  # half a code step, relative to 1/far (the smallest inverse depth)
    return half / (1.0 - half)


def quantise_depth(z: np.ndarray, near: float, far: float, bits: int = DEPTH_BITS) -> np.ndarray:
    """(H, W) z-depth (inf, NaN or <= 0: no surface) -> (H, W) uint16 inverse-depth codes."""
    if not (0 < near < far) or not (math.isfinite(near) and math.isfinite(far)):
        raise Error(f"depth quantisation: expected 0 < near < far, got near={near}, far={far}")
    n = 2**bits - 1
    z = np.asarray(z, np.float64)
    valid = np.isfinite(z) & (z > 0)
    inv = np.where(valid, 1.0 / np.where(valid, z, 1.0), 0.0)
    w = (inv - 1.0 / far) / (1.0 / near - 1.0 / far)
    c = 1.0 + np.rint(np.clip(w, 0.0, 1.0) * (n - 1))
    return np.where(valid, c, 0).astype(np.uint16)


def dequantise_depth(codes: np.ndarray, near: float, far: float, bits: int = DEPTH_BITS) -> np.ndarray:
    """Inverse of ``quantise_depth``: (H, W) uint16 -> (H, W) float32 z-depth (inf: no surface)."""
    return _depth_lut(float(near), float(far), int(bits))[np.asarray(codes, np.uint16)]


def depth_lut(near: float, far: float, bits: int = DEPTH_BITS, kernels: bool = False) -> np.ndarray:
    """The 65536 float32 depths of the codes, lfplay.asset.depth's "nothing there" rule
    applied: +inf (``clean_depth``'s convention), or with ``kernels`` 1e30 (the kernels'
    FAR_DEPTH, ``lfplay.playback.state.sanitize_depth``'s). A lookup in it is
    ``clean_depth(dequantise_depth(...))`` (or its ``sanitize_depth``) in one pass."""
    key = (float(near), float(far), int(bits), bool(kernels))
    lut = _LUTS.get(key)
    if lut is None:
        from lfplay.asset.depth import no_surface

        lut = _depth_lut(float(near), float(far), int(bits)).copy()
        lut[no_surface(lut)] = np.float32(1.0e30) if kernels else np.inf
        if kernels:
            np.minimum(lut, np.float32(1.0e30), out=lut)
        _LUTS[key] = lut
    return lut


_LUTS: dict = {}


def _depth_lut(near: float, far: float, bits: int) -> np.ndarray:
    key = (near, far, bits)
    lut = _LUTS.get(key)
    if lut is None:
        n = 2**bits - 1
        c = np.arange(2**16, dtype=np.float64)
        inv = 1.0 / far + (c - 1.0) / (n - 1) * (1.0 / near - 1.0 / far)
        with np.errstate(divide="ignore"):
            lut = np.where(c >= 1, 1.0 / np.maximum(inv, 1e-300), np.inf).astype(np.float32)
        lut[0] = np.inf
        _LUTS[key] = lut
    return lut


# ------------------------------------------------------------------------------- helpers
def psnr(a: np.ndarray, b: np.ndarray, peak: float = 1.0) -> float:
    """PSNR in dB of two same-shape arrays (inf where they are identical)."""
    mse = float(np.mean((np.asarray(a, np.float64) - np.asarray(b, np.float64)) ** 2))
    return math.inf if mse == 0 else 10.0 * math.log10(peak * peak / mse)


def check_codec(codec: str, pix_fmt: str | None, crf, kind: str = "color") -> tuple[str, int | None]:
    """Validate codec/pixel format/CRF for a colour or depth stream; returns (pix_fmt, crf)."""
    if codec not in CODECS:
        raise Error(f"codec: expected one of {tuple(CODECS)}, got {codec!r}")
    if kind == "depth":
        if codec != "ffv1":
            raise Error(f"depth codec: expected 'ffv1' (lossless 16-bit), got {codec!r}")
        return "gray16le", None
    if codec == "ffv1":
        if pix_fmt not in (None, "bgr0", "rgb"):
            raise Error(f"pix_fmt: FFV1 colour is stored losslessly as RGB ('bgr0'), got {pix_fmt!r}")
        return "bgr0", None
    formats = CODECS[codec][1]
    pix_fmt = pix_fmt or "yuv420p"
    if pix_fmt not in formats:
        raise Error(f"pix_fmt: codec {codec!r} writes {formats}, got {pix_fmt!r}")
    crf = DEFAULT_CRF[codec] if crf is None else crf
    hi = 63 if codec == "av1" else 51
    if isinstance(crf, bool) or not isinstance(crf, (int, np.integer)) or not 0 <= crf <= hi:
        raise Error(f"crf: expected an integer from 0 to {hi} for {codec}, got {crf!r}")
    return pix_fmt, int(crf)


def _rate(fps: float) -> Fraction:
    return Fraction(fps).limit_denominator(100000)


def padded_size(width: int, height: int, pix_fmt: str) -> tuple[int, int]:
    """Video size for an atlas: even for subsampled chroma (and for every codec, harmless)."""
    return width + (width % 2), height + (height % 2)


# ------------------------------------------------------------------------------- encoding
def _scheduling():
    """The calling thread's scheduling policy and parameters (None where the OS has none)."""
    try:
        return os.sched_getscheduler(0), os.sched_getparam(0)
    except (AttributeError, OSError):
        return None


def _keep_scheduling(state) -> None:
    """Put the calling thread's scheduling back to ``state``. FFmpeg's SVT-AV1 encoder, when it
    may (running as root), switches the thread that starts it to SCHED_FIFO at the highest
    priority: every thread and process started from that thread afterwards would run in real
    time (a busy child, a browser say, then starves the machine; seen in this repo's tests)."""
    if state is None:
        return
    try:
        if os.sched_getscheduler(0) != state[0]:
            os.sched_setscheduler(0, state[0], state[1])
    except OSError:
        pass


class VideoWriter:
    """Encode one stream of atlases into a Matroska file, frame by frame.

    Args:
        path: output file (.mkv).
        width, height: atlas size in pixels (padded to even for the codec).
        fps: frame rate.
        codec: "h264", "h265", "av1" or "ffv1".
        pix_fmt: "yuv420p"/"yuv444p" (lossy codecs), "bgr0" (FFV1 colour), "gray16le" (depth).
        crf: quality of the lossy codecs (lower is better).
        gop: keyframe interval in frames (random access cost is at most gop - 1 extra decodes).
        preset: encoder speed preset (x264/x265 names, or an SVT-AV1 number as a string).
        b_frames: let H.264 / H.265 reorder frames (B-frames). Off for a grouped asset's
            streams: a player keeps one decoder open per group it plays, and a decoder of a
            stream without B-frames holds fewer pictures (no reordering queue).
    """

    def __init__(self, path, width: int, height: int, fps: float, codec: str = "h264", pix_fmt: str | None = None,
                 crf: int | None = None, gop: int = 12, preset: str | None = None, kind: str = "color",
                 b_frames: bool = True):
        pix_fmt, crf = check_codec(codec, pix_fmt, crf, kind)
        a = av()
        self._sched = _scheduling()  # what the encoder may change (_keep_scheduling)
        self.path = Path(path)
        self.kind = kind
        self.codec, self.pix_fmt, self.crf = codec, pix_fmt, crf
        self.width, self.height = int(width), int(height)
        self.vw, self.vh = padded_size(self.width, self.height, pix_fmt)
        self.gop = max(1, int(gop))
        self.rate = _rate(fps)
        self.count = 0
        try:
            # one Matroska cluster per GOP: a cut file loses at most the GOP it was cut in
            ms = max(1, int(1000 * (1 if codec == "ffv1" else self.gop) / float(self.rate)) - 1)
            # bitexact: no random segment UID, so the same frames make the same file, byte for byte
            self.container = a.open(str(self.path), "w", format=CONTAINER,
                                    options={"cluster_time_limit": str(ms), "fflags": "+bitexact"})
            s = self.container.add_stream(CODECS[codec][0], rate=self.rate)
        except (a.FFmpegError, OSError, ValueError) as e:  # encoder missing, unwritable path
            raise Error(f"{self.path}: cannot open encoder {CODECS[codec][0]} ({type(e).__name__}: {e})") from None
        s.width, s.height, s.pix_fmt = self.vw, self.vh, pix_fmt
        cc = s.codec_context
        cc.gop_size = self.gop
        opts = {}
        if codec == "h264":
            opts = {"crf": str(crf), "preset": preset or "medium"}
            if not b_frames:
                opts["x264-params"] = "bframes=0"
        elif codec == "h265":
            opts = {"crf": str(crf), "preset": preset or "fast",
                    "x265-params": f"log-level=error:open-gop=0:keyint={self.gop}:min-keyint={self.gop}"
                                   + ("" if b_frames else ":bframes=0")}
        elif codec == "av1":
            opts = {"crf": str(crf), "preset": preset or "8", "svtav1-params": f"keyint={self.gop}"}
        elif codec == "ffv1":
            opts = {"level": "3", "slicecrc": "1", "slices": "4"}
            cc.gop_size = 1
        if pix_fmt.startswith("yuv"):
            cc.color_range = 2  # full (JPEG) range
            cc.colorspace = 1  # BT.709
        cc.options = opts
        self.stream = s
        self.time_base = None

    def write(self, atlas: np.ndarray) -> None:
        """Add one atlas: (H, W, 3) float in [0, 1] or uint8 for colour; (H, W) uint16 codes for depth."""
        a = av()
        img = np.asarray(atlas)
        if self.kind == "depth":
            if img.shape != (self.height, self.width) or img.dtype != np.uint16:
                raise Error(f"{self.path}: depth frame {self.count}: expected ({self.height}, {self.width}) uint16, got {img.shape} {img.dtype}")
            buf = np.zeros((self.vh, self.vw), np.uint16)
            buf[: self.height, : self.width] = img
            frame = a.VideoFrame.from_ndarray(buf, format="gray16le")
        else:
            if img.shape != (self.height, self.width, 3):
                raise Error(f"{self.path}: frame {self.count}: expected an atlas of shape ({self.height}, {self.width}, 3), got {img.shape}")
            if img.dtype != np.uint8:
                from lfplay.asset.images import to_uint8

                img = to_uint8(img)
            buf = np.zeros((self.vh, self.vw, 3), np.uint8)
            buf[: self.height, : self.width] = img
            frame = a.VideoFrame.from_ndarray(buf, format="rgb24")
            if self.pix_fmt.startswith("yuv"):
                frame = frame.reformat(format=self.pix_fmt, dst_colorspace="itu709", dst_color_range="JPEG")
            else:
                frame = frame.reformat(format=self.pix_fmt)
        frame.pts = self.count
        frame.time_base = 1 / self.rate
        self._mux(self.stream.encode(frame))
        self.count += 1

    def _mux(self, packets) -> None:
        _keep_scheduling(self._sched)
        for p in packets:
            self.container.mux(p)
        if self.time_base is None and self.count >= 0:
            self.time_base = self.stream.time_base

    def close(self) -> dict:
        """Flush the encoder and close the file; returns the stream's manifest entry."""
        self._mux(self.stream.encode(None))
        tb = self.stream.time_base or self.time_base
        self.container.close()
        if self.count == 0:
            raise Error(f"{self.path}: no frames were written")
        info = {
            "codec": self.codec, "pix_fmt": self.pix_fmt, "container": CONTAINER,
            "fps": float(self.rate), "rate": [self.rate.numerator, self.rate.denominator],
            "frame_count": self.count, "time_base": [tb.numerator, tb.denominator],
            "width": self.vw, "height": self.vh, "gop": 1 if self.codec == "ffv1" else self.gop,
        }
        if self.crf is not None:
            info["crf"] = self.crf
        if self.pix_fmt.startswith("yuv"):
            info["color_matrix"], info["color_range"] = COLOR_MATRIX, COLOR_RANGE
        info["crc32"] = packet_checksums(self.path, info)
        return info

    def abort(self) -> None:
        try:
            self.container.close()
        except Exception:
            pass


# ------------------------------------------------------------------------------- decoding
def packet_checksums(path, info: dict) -> list[int]:
    """CRC-32 of each frame's packet as stored in the file, in frame order. Decoders conceal
    damage (a cut or flipped byte gives a plausible but wrong image); the manifest's checksums
    let a reader refuse such frames instead of showing them."""
    r = VideoReader(path, {**info, "crc32": None}, "color")
    if r.readable != int(info["frame_count"]):
        raise Error(f"{path}: wrote {info['frame_count']} frames but {r.readable} read back")
    return r.crc


class DecodeError(Error):
    """A frame of a video file could not be decoded (truncated or corrupt file).

    Attributes:
        path: the file; frame: the frame index that failed.
    """

    def __init__(self, path, frame: int, why: str):
        super().__init__(f"{path}: frame {frame} failed to decode ({why})")
        self.path, self.frame = Path(path), int(frame)


class VideoReader:
    """Random-access, frame-accurate decoder of one video stream (not thread-safe: one owner).

    Frame i is the i-th packet in presentation order (an index is built by demuxing the
    file once, which reads no pixels). ``read(i)`` decodes forward from the decoder's
    position when that is on the way, else seeks to the keyframe at or before i.

    Args:
        path: the .mkv file.
        info: the stream's manifest entry (codec, pix_fmt, frame_count, width, height...).
        kind: "color" -> read() gives (H, W, 3) uint8; "depth" -> (H, W) uint16 codes.
        threads: decoder threads (0: FFmpeg's choice).
    """

    def __init__(self, path, info: dict, kind: str = "color", threads: int = 2):
        # a path, or an asset's pinned file (lfplay.asset.files.PinnedFile: read through its descriptor)
        self.source = path if hasattr(path, "open") and not isinstance(path, Path) else Path(path)
        self.path = Path(str(path))
        self.info = info
        self.kind = kind
        self.expected = int(info["frame_count"])
        self.width, self.height = int(info["width"]), int(info["height"])
        self.threads = threads
        self.yuv = str(info.get("pix_fmt", "")).startswith("yuv")
        self._container = None
        self._gen = None
        self._next = None  # index of the next frame the decoder will hand out
        self._lock = threading.Lock()
        self._index()

    # ---------------------------------------------------------------------- index
    def _open(self):
        a = av()
        src = self.source if isinstance(self.source, Path) else self.source.open()
        try:
            c = a.open(str(src) if isinstance(src, Path) else src, "r")
        except (a.FFmpegError, OSError, ValueError) as e:
            raise DecodeError(self.path, 0, f"cannot open: {type(e).__name__}: {e}") from None
        if not c.streams.video:
            c.close()
            raise DecodeError(self.path, 0, "no video stream")
        s = c.streams.video[0]
        # the header's size, checked before any frame is decoded (and so allocated)
        hw, hh = int(s.codec_context.width or 0), int(s.codec_context.height or 0)
        if (hw, hh) != (0, 0) and (hw, hh) != (self.width, self.height):
            c.close()
            raise Error(f"{self.path}: video is {hw}x{hh} px, the manifest says {self.width}x{self.height}")
        s.codec_context.thread_count = self.threads
        s.codec_context.thread_type = "AUTO"
        # our own files decode cleanly: any bitstream error is a damaged file, not something to conceal
        s.codec_context.options = {"err_detect": "crccheck+bitstream+buffer+explode"}
        return c, s

    def _index(self) -> None:
        a = av()
        c, s = self._open()
        tb = s.time_base
        rate = Fraction(*self.info["rate"]) if "rate" in self.info else _rate(float(self.info["fps"]))
        self._per_frame = tb * rate  # frame index = pts * time_base * rate, rounded
        found, bad = {}, set()
        # packets beyond the manifest's frames are never read: the index is bounded by frame_count
        # (plus the reordering of a few B-frames), whatever the file holds
        most = min(self.expected + max(16, self.expected // 8), limits.limit("video_packets"))
        try:
            for count, p in enumerate(c.demux(s)):
                if count >= most:
                    break
                if p.pts is None or p.size == 0:
                    continue
                i = self._frame_of(p.pts)
                if not 0 <= i < self.expected:
                    continue  # a frame the manifest does not have
                data = memoryview(p)
                found[i] = (p.pts, bool(p.is_keyframe), zlib.crc32(data),
                            (len(data), hashlib.blake2b(data, digest_size=8).digest()))
                if p.is_corrupt:
                    bad.add(i)
        except a.FFmpegError:
            pass  # a truncated file: keep the packets read so far
        finally:
            c.close()
        # demuxing runs in decode order, so a cut file keeps a prefix in display order that decodes
        n = 0
        while n < self.expected and n in found:
            n += 1
        self.readable = n
        self.pts = [found[i][0] for i in range(n)]
        self.keys = [i for i in range(n) if found[i][1]] or [0]
        self.crc = [found[i][2] for i in range(n)]
        # each frame's packet (size, 64-bit digest): in a stream of keyframes only (FFV1), two
        # frames with the same packet decode to the same picture (``same_picture``)
        self.digest = [found[i][3] for i in range(n)]
        self.intra = len(self.keys) == n > 0
        want = self.info.get("crc32")
        if isinstance(want, list) and len(want) == self.expected:
            bad.update(i for i in range(n) if self.crc[i] != want[i])
        # a damaged packet spoils every frame of its GOP (B-frames before it in display order too)
        self.bad = set()
        for i in sorted(b for b in bad if b < n):
            j = bisect.bisect_right(self.keys, i)  # keys are sorted: the GOP of i in O(log n)
            k = self.keys[j - 1] if j > 0 else 0
            nxt = self.keys[j] if j < len(self.keys) else n
            if k not in self.bad:
                self.bad.update(range(k, nxt))

    def _frame_of(self, pts: int) -> int:
        return math.floor(pts * self._per_frame + Fraction(1, 2))

    def same_picture(self, i: int, j: int) -> bool:
        """Whether frames ``i`` and ``j`` decode to the same picture, known without decoding:
        a stream of keyframes only whose two packets are byte for byte the same (size and a
        64-bit digest), neither damaged. (A camera that sees only still things writes the same
        depth packet frame after frame.)"""
        n = self.readable
        return (self.intra and 0 <= i < n and 0 <= j < n and i not in self.bad and j not in self.bad
                and self.digest[i] == self.digest[j])

    # ---------------------------------------------------------------------- decode
    def read(self, i: int) -> np.ndarray:
        """Frame ``i``: (H, W, 3) uint8 colour or (H, W) uint16 depth codes, at the video size."""
        with self._lock:
            return self._read(int(i))

    def _read(self, i: int) -> np.ndarray:
        if not 0 <= i < self.expected:
            raise Error(f"{self.path}: frame {i} out of range (the stream has {self.expected} frames)")
        if i >= self.readable:
            raise DecodeError(self.path, i, f"the file holds only {self.readable} of {self.expected} frames: truncated?")
        if i in self.bad:
            raise DecodeError(self.path, i, "corrupt data in this frame or one it is predicted from")
        k = max([q for q in self.keys if q <= i], default=0)
        if self._gen is None or self._next is None or not (k <= self._next <= i):
            self._seek(k)
        try:
            return self._decode_to(i)
        except DecodeError:
            self._reset()
            raise
        except Error:
            raise
        except (av().FFmpegError, OSError, ValueError, EOFError, RuntimeError) as e:  # PyAV/FFmpeg errors
            self._reset()
            raise DecodeError(self.path, i, f"{type(e).__name__}: {e}") from None

    def _reset(self) -> None:
        self._gen, self._next = None, None
        if self._container is not None:
            try:
                self._container.close()
            except Exception:
                pass
            self._container = None

    def _seek(self, k: int) -> None:
        if self._container is None:
            self._container, self._stream = self._open()
        elif k == 0:
            self._reset()  # from the start: reopen (works without a seek index, e.g. cut files)
            self._container, self._stream = self._open()
        if k > 0:
            try:
                self._container.seek(self.pts[k], stream=self._stream, backward=True, any_frame=False)
            except (av().FFmpegError, OSError, ValueError):
                self._reset()
                self._container, self._stream = self._open()
        self._gen = self._container.decode(self._stream)
        self._next = k

    def _decode_to(self, i: int) -> np.ndarray:
        while True:
            try:
                f = next(self._gen)
            except StopIteration:
                raise DecodeError(self.path, i, "the decoder ended before this frame: truncated or corrupt file") from None
            p = f.pts if f.pts is not None else f.best_effort_timestamp
            if p is None:
                raise DecodeError(self.path, i, "decoded frame has no timestamp")
            idx = self._frame_of(p)
            if idx > i:
                # the seek landed past the target (no usable seek index): decode from the start
                if self._next is not None and self._next > 0:
                    self._seek(0)
                    continue
                raise DecodeError(self.path, i, f"the decoder skipped to frame {idx}")
            self._next = idx + 1
            if f.is_corrupt:
                # frames predicted from a corrupt one are garbage too, up to the next keyframe
                nxt = min([q for q in self.keys if q > idx], default=self.readable)
                self.bad.update(range(idx, nxt))
            if idx < i:
                continue
            if i in self.bad:
                raise DecodeError(self.path, i, "decoded frame is corrupt" if idx == i else
                                  "it is predicted from a corrupt frame")
            if f.width != self.width or f.height != self.height:
                raise DecodeError(self.path, i, f"decoded size {f.width}x{f.height}, expected {self.width}x{self.height}")
            return self._convert(f)

    def _convert(self, f) -> np.ndarray:
        if self.kind == "depth":
            a = f.to_ndarray(format="gray16le")
            return a.astype(np.uint16, copy=False)
        if self.yuv:
            f = f.reformat(format="rgb24", src_colorspace="itu709", src_color_range="JPEG")
            return f.to_ndarray()
        return f.to_ndarray(format="rgb24")

    def close(self) -> None:
        with self._lock:
            self._reset()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False
