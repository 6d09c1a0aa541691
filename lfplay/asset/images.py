"""Reading and writing the image files of an asset: 8-bit PNG and float32 EXR.

Every reader names the file in its error; every writer writes to a temporary name in the
same folder and renames it into place, so that no reader ever sees half a file.
"""

from __future__ import annotations

import os
import struct
import zlib
from pathlib import Path

import numpy as np

from lfplay import limits
from lfplay.errors import Error


def atomic_path(path: Path) -> Path:
    path = Path(path)
    return path.with_name(f".{path.name}.tmp{os.getpid()}")


def write_png(path, img: np.ndarray) -> None:
    """Write (H, W, 3) float in [0, 1] (or uint8) as an 8-bit PNG, atomically."""
    import imageio.v3 as iio

    path = Path(path)
    a = np.asarray(img)
    if a.dtype != np.uint8:
        a = to_uint8(a)
    tmp = atomic_path(path)
    # zlib level 1: about 5x faster than the default for large atlases, ~15 % larger
    iio.imwrite(tmp, a, extension=".png", compress_level=1)
    os.replace(tmp, path)


def to_uint8(img: np.ndarray) -> np.ndarray:
    """float colour in [0, 1] as 8-bit, rounded to nearest: clip(x, 0, 1) * 255 + 0.5, truncated
    (NaN as 0, infinities as the ends), computed in one float32 scratch array (the same bytes
    as clipping first: for x in [0, 1] the arithmetic is the same, and outside it clipping the
    scaled value to [0.5, 255.5] gives the ends)."""
    with np.errstate(over="ignore", invalid="ignore"):  # huge values scale to inf: clipped below
        t = np.asarray(img, np.float32) * 255.0
    t += 0.5
    np.nan_to_num(t, copy=False, nan=0.0, posinf=255.5, neginf=0.0)
    np.clip(t, 0.5, 255.5, out=t)
    return t.astype(np.uint8)


# errors image decoders raise for corrupt or foreign files (not bugs of lfplay)
_DECODE_ERRORS = (OSError, ValueError, SyntaxError, EOFError, IndexError, KeyError, struct.error, zlib.error,
                  RuntimeError)


def _decode_errors():
    try:
        from PIL import Image

        return _DECODE_ERRORS + (Image.DecompressionBombError,)
    except ImportError:
        return _DECODE_ERRORS


def _open_source(src, name):
    """(binary file object, name for messages, close it?) for a path or an open file."""
    if hasattr(src, "read"):
        return src, name or getattr(src, "name", "image"), False
    path = Path(src)
    try:
        return open(path, "rb"), name or str(path), True
    except FileNotFoundError:
        raise Error(f"{name or path}: file not found") from None
    except IsADirectoryError:
        raise Error(f"{name or path}: is a folder, expected an image file") from None
    except OSError as e:
        raise Error(f"{name or path}: cannot read ({e.strerror})") from None


def image_size(f, name: str) -> tuple[int, int]:
    """(width, height) from an image file's header, without decoding pixels (PNG, JPEG, ...)."""
    pos = f.tell()
    head = f.read(24)
    f.seek(pos)
    if head[:8] == b"\x89PNG\r\n\x1a\n" and head[12:16] == b"IHDR" and len(head) == 24:
        return struct.unpack(">II", head[16:24])
    try:
        from PIL import Image

        with Image.open(f) as im:
            size = im.size
    except _decode_errors() as e:
        raise Error(f"{name}: cannot decode image ({type(e).__name__}: {e})") from None
    finally:
        f.seek(pos)
    return int(size[0]), int(size[1])


def _check_size(size, expect, name: str) -> None:
    if expect is not None and tuple(size) != tuple(expect):
        raise Error(f"{name}: image is {size[0]}x{size[1]} px, expected {expect[0]}x{expect[1]}")
    limits.check_pixels(size[0], size[1], name)


def read_images(paths, *, expect: tuple | None = None) -> list[np.ndarray]:
    """``read_image`` of each path, in order, decoded on as many threads as the machine has
    cores (the decoders release the GIL); the first path's error (in order) is raised."""
    from concurrent.futures import ThreadPoolExecutor

    paths = list(paths)
    if len(paths) <= 1:
        return [read_image(p, expect=expect) for p in paths]
    with ThreadPoolExecutor(max(1, min(os.cpu_count() or 1, len(paths))), thread_name_prefix="lfplay-read") as ex:
        jobs = [ex.submit(read_image, p, expect=expect) for p in paths]
        return [j.result() for j in jobs]


def read_image(path, channels: int = 3, *, name: str | None = None, expect: tuple | None = None) -> np.ndarray:
    """Read a PNG/JPEG as (H, W, channels) float32 in [0, 1]; names the file on failure.

    Args:
        path: a file path, or a binary file object.
        name: how to call the file in messages (default: its path).
        expect: (width, height) the image must have; checked from the header before decoding,
            as is the ``image_pixels`` limit (``lfplay.limits``).
    """
    import imageio.v3 as iio

    f, name, own = _open_source(path, name)
    try:
        _check_size(image_size(f, name), expect, name)
        try:
            a = iio.imread(f.read())
        except _decode_errors() as e:  # imageio and Pillow raise many types for corrupt files
            raise Error(f"{name}: cannot decode image ({type(e).__name__}: {e})") from None
    finally:
        if own:
            f.close()
    if a.ndim == 2:
        a = np.repeat(a[..., None], 3, axis=2)
    if a.ndim != 3 or a.shape[2] not in (3, 4):
        raise Error(f"{name}: expected an RGB image, got array of shape {a.shape}")
    a = a[..., :channels]
    if a.dtype == np.uint8:
        return a.astype(np.float32) / 255.0
    if a.dtype == np.uint16:
        return a.astype(np.float32) / 65535.0
    return np.clip(np.nan_to_num(a.astype(np.float32)), 0, 1)


def write_exr(path, channels: dict) -> None:
    """Write float32 channels {name: (H, W) or (H, W, 3) for "RGB"} as a ZIP-compressed EXR, atomically."""
    import OpenEXR

    path = Path(path)
    tmp = atomic_path(path)
    hdr = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
    data = {k: np.ascontiguousarray(v, dtype=np.float32) for k, v in channels.items()}
    with OpenEXR.File(hdr, data) as f:
        f.write(str(tmp))
    os.replace(tmp, path)


def exr_size(f, name: str) -> tuple[int, int]:
    """(width, height) of an EXR's data window, from its header only."""
    import OpenEXR

    pos = f.tell()
    try:
        hdr = OpenEXR.File(f, header_only=True).header()
        lo, hi = (np.asarray(v).tolist() for v in hdr["dataWindow"])
    except _decode_errors() as e:
        raise Error(f"{name}: cannot read EXR ({type(e).__name__}: {e})") from None
    finally:
        f.seek(pos)
    return int(hi[0] - lo[0] + 1), int(hi[1] - lo[1] + 1)


def read_exr(path, channel: str | None = None, *, name: str | None = None, expect: tuple | None = None) -> np.ndarray:
    """Read one channel of an EXR as float32. ``channel``: "Z", "RGB", ... or None for the only
    one (or "Z"/"R"/"Y"/"depth" for depth-like files). Names the file on failure.

    ``path`` is a file path or a binary file object; ``name`` names it in messages; ``expect``
    (width, height) and the ``image_pixels`` limit are checked from the header first."""
    import OpenEXR

    f, name, own = _open_source(path, name)
    try:
        _check_size(exr_size(f, name), expect, name)
        try:
            exr = OpenEXR.File(f)
            chans = exr.channels()
        except _decode_errors() as e:
            raise Error(f"{name}: cannot read EXR ({type(e).__name__}: {e})") from None
    finally:
        if own:
            f.close()
    names = list(chans)
    if channel is None:
        for cand in ("Z", "depth", "Y", "R", "V"):
            if cand in chans:
                channel = cand
                break
        else:
            channel = names[0] if len(names) == 1 else None
    if channel not in chans:
        # an "RGB" request can be served from separate R, G, B channels
        if channel == "RGB" and all(c in chans for c in "RGB"):
            return np.stack([np.asarray(chans[c].pixels, np.float32) for c in "RGB"], axis=-1)
        raise Error(f"{name}: no channel {channel!r} (channels: {', '.join(names)})")
    return np.array(chans[channel].pixels, dtype=np.float32)


def pack_atlas(tiles: np.ndarray, columns: int) -> np.ndarray:
    """(C, H, W, ...) tiles -> one (rows*H, columns*W, ...) atlas, row-major, zero padding."""
    c, h, w = tiles.shape[:3]
    rows = -(-c // columns)
    out = np.zeros((rows * h, columns * w) + tiles.shape[3:], tiles.dtype)
    for i in range(c):
        r, q = divmod(i, columns)
        out[r * h : (r + 1) * h, q * w : (q + 1) * w] = tiles[i]
    return out


def check_atlas_size(shape, count: int, columns: int, h: int, w: int, what: str = "atlas") -> None:
    """Raise ``Error`` unless an atlas of ``shape`` (H', W', ...) holds ``count`` tiles of w x h
    in ``columns`` columns (larger is fine: a video frame is padded)."""
    rows = -(-count // columns)
    if shape[0] < rows * h or shape[1] < columns * w:
        raise Error(f"{what}: size {shape[1]}x{shape[0]} is too small for {count} tiles of {w}x{h} in {columns} columns")


_CONVERT_POOL = None  # the conversion pool of this process (made on first use)
_CONVERT_PID = None


def atlas_to_float_tiles(atlas: np.ndarray, count: int, columns: int, h: int, w: int, what: str = "atlas",
                         threads: int = 2) -> np.ndarray:
    """(H', W', 3) uint8 atlas -> (count, h, w, 3) float32 tiles in [0, 1], the layout the kernels
    read: one pass per row of tiles straight from the atlas (no uint8 tile copy), rows of tiles
    split over ``threads`` threads (NumPy releases the GIL). Same values as ``unpack_atlas`` / 255."""
    check_atlas_size(atlas.shape, count, columns, h, w, what)
    rows = -(-count // columns)
    out = np.empty((count, h, w) + atlas.shape[2:], np.float32)
    scale = np.float32(255.0)

    def row(r):
        n = min(columns, count - r * columns)
        v = atlas[r * h:(r + 1) * h, : n * w].reshape((h, n, w) + atlas.shape[2:]).swapaxes(0, 1)
        np.divide(v, scale, out=out[r * columns:r * columns + n], dtype=np.float32)

    _rows(row, rows, threads)
    return out


def atlas_lookup_tiles(atlas: np.ndarray, lut: np.ndarray, count: int, columns: int, h: int, w: int, what: str = "atlas",
                       threads: int = 2) -> np.ndarray:
    """(H', W') integer-coded atlas -> (count, h, w) tiles of ``lut[code]``: one pass per row of
    tiles straight from the atlas (no tile copy), rows split over ``threads`` threads. The
    same values as ``lut[unpack_atlas(...)]``."""
    check_atlas_size(atlas.shape, count, columns, h, w, what)
    rows = -(-count // columns)
    out = np.empty((count, h, w), lut.dtype)

    def row(r):
        n = min(columns, count - r * columns)
        v = atlas[r * h:(r + 1) * h, : n * w].reshape(h, n, w).swapaxes(0, 1)
        np.take(lut, v, out=out[r * columns:r * columns + n])

    _rows(row, rows, threads)
    return out


def _rows(row, rows: int, threads: int) -> None:
    """``row(r)`` for every row of tiles, on the conversion pool where there are several."""
    global _CONVERT_POOL, _CONVERT_PID
    if threads <= 1 or rows == 1:
        for r in range(rows):
            row(r)
        return
    if _CONVERT_POOL is None or _CONVERT_PID != os.getpid():  # a forked child starts its own
        from concurrent.futures import ThreadPoolExecutor

        _CONVERT_POOL = ThreadPoolExecutor(max_workers=threads, thread_name_prefix="lfplay-convert")
        _CONVERT_PID = os.getpid()
    list(_CONVERT_POOL.map(row, range(rows)))


def _forget_pool() -> None:
    """In a forked child: the parent's pool threads were not copied, so its pool is dropped."""
    global _CONVERT_POOL, _CONVERT_PID
    _CONVERT_POOL, _CONVERT_PID = None, None


if hasattr(os, "register_at_fork"):
    os.register_at_fork(after_in_child=_forget_pool)


class ColourAtlas:
    """One frame's colour as an 8-bit atlas, (H', W', 3) uint8 as a video frame decodes to
    it, with ``count`` tiles of ``w`` x ``h`` in ``columns`` columns (row-major, as
    ``pack_atlas`` lays them out). The playback kernels read it in place, so a video frame
    needs no float32 conversion (``lfplay.kernels.common.Tiles``); ``tiles()`` gives the
    float32 tiles ``unpack_atlas`` / 255 would, for host code.

    Attributes:
        atlas: the uint8 atlas (C-contiguous); count, columns, h, w: its tile layout;
        shape: (count, h, w, 3), the shape of ``tiles()``; what: the name errors use.
    """

    def __init__(self, atlas: np.ndarray, count: int, columns: int, h: int, w: int, what: str = "atlas"):
        a = np.asarray(atlas)
        if a.dtype != np.uint8 or a.ndim != 3 or a.shape[2] != 3:
            raise Error(f"{what}: expected an 8-bit RGB atlas (H, W, 3) uint8, got {a.dtype} {a.shape}")
        if count < 1 or columns < 1 or h < 1 or w < 1:
            raise Error(f"{what}: expected a positive tile layout, got {count} tiles of {w}x{h} in {columns} columns")
        check_atlas_size(a.shape, count, columns, h, w, what)
        self.atlas = np.ascontiguousarray(a)
        self.count, self.columns, self.h, self.w = int(count), int(columns), int(h), int(w)
        self.what = what

    @property
    def shape(self) -> tuple:
        return (self.count, self.h, self.w, 3)

    def tiles(self) -> np.ndarray:
        """(count, h, w, 3) float32 tiles in [0, 1]."""
        return atlas_to_float_tiles(self.atlas, self.count, self.columns, self.h, self.w, self.what)

    def __getitem__(self, idx) -> np.ndarray:
        """Tiles by index, as float32 (``tiles()[idx]``; one tile is converted alone)."""
        if isinstance(idx, (int, np.integer)):
            if not -self.count <= idx < self.count:
                raise IndexError(f"{self.what}: tile {idx} out of range for {self.count} tiles")
            r, q = divmod(int(idx) % self.count, self.columns)
            return self.atlas[r * self.h:(r + 1) * self.h, q * self.w:(q + 1) * self.w] / np.float32(255.0)
        return self.tiles()[idx]

    def __len__(self) -> int:
        return self.count

    def __array__(self, dtype=None, copy=None):
        t = self.tiles()
        return t if dtype is None else t.astype(dtype, copy=False)


def unpack_atlas(atlas: np.ndarray, count: int, columns: int, h: int, w: int, what: str = "atlas") -> np.ndarray:
    """Inverse of ``pack_atlas``; checks the atlas is large enough for ``count`` tiles."""
    check_atlas_size(atlas.shape, count, columns, h, w, what)
    rows = -(-count // columns)
    a = atlas[: rows * h, : columns * w]
    a = a.reshape((rows, h, columns, w) + atlas.shape[2:])
    a = np.moveaxis(a, 2, 1).reshape((rows * columns, h, w) + atlas.shape[2:])
    return np.ascontiguousarray(a[:count])
