"""Reading and writing the image files of an asset: 8-bit PNG and float32 EXR.

Every reader names the file in its error; every writer writes to a temporary name in the
same folder and renames it into place, so that no reader ever sees half a file.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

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
    a = np.nan_to_num(np.asarray(img, np.float32), nan=0.0, posinf=1.0, neginf=0.0)
    return (np.clip(a, 0.0, 1.0) * 255.0 + 0.5).astype(np.uint8)


def read_image(path, channels: int = 3) -> np.ndarray:
    """Read a PNG/JPEG as (H, W, channels) float32 in [0, 1]; names the file on failure."""
    import imageio.v3 as iio

    path = Path(path)
    if not path.is_file():
        raise Error(f"{path}: file not found")
    try:
        a = iio.imread(path)
    except Exception as e:  # imageio raises many types for corrupt files
        raise Error(f"{path}: cannot decode image ({type(e).__name__}: {e})") from None
    if a.ndim == 2:
        a = np.repeat(a[..., None], 3, axis=2)
    if a.ndim != 3 or a.shape[2] not in (3, 4):
        raise Error(f"{path}: expected an RGB image, got array of shape {a.shape}")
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


def read_exr(path, channel: str | None = None) -> np.ndarray:
    """Read one channel of an EXR as float32. ``channel``: "Z", "RGB", ... or None for the only
    one (or "Z"/"R"/"Y"/"depth" for depth-like files). Names the file on failure."""
    import OpenEXR

    path = Path(path)
    if not path.is_file():
        raise Error(f"{path}: file not found")
    try:
        with OpenEXR.File(str(path)) as f:
            chans = f.channels()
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
                raise Error(f"{path}: no channel {channel!r} (channels: {', '.join(names)})")
            return np.array(chans[channel].pixels, dtype=np.float32)
    except Error:
        raise
    except Exception as e:
        raise Error(f"{path}: cannot read EXR ({type(e).__name__}: {e})") from None


def pack_atlas(tiles: np.ndarray, columns: int) -> np.ndarray:
    """(C, H, W, ...) tiles -> one (rows*H, columns*W, ...) atlas, row-major, zero padding."""
    c, h, w = tiles.shape[:3]
    rows = -(-c // columns)
    out = np.zeros((rows * h, columns * w) + tiles.shape[3:], tiles.dtype)
    for i in range(c):
        r, q = divmod(i, columns)
        out[r * h : (r + 1) * h, q * w : (q + 1) * w] = tiles[i]
    return out


def unpack_atlas(atlas: np.ndarray, count: int, columns: int, h: int, w: int, what: str = "atlas") -> np.ndarray:
    """Inverse of ``pack_atlas``; checks the atlas is large enough for ``count`` tiles."""
    rows = -(-count // columns)
    if atlas.shape[0] < rows * h or atlas.shape[1] < columns * w:
        raise Error(f"{what}: size {atlas.shape[1]}x{atlas.shape[0]} is too small for {count} tiles of {w}x{h} in {columns} columns")
    a = atlas[: rows * h, : columns * w]
    a = a.reshape((rows, h, columns, w) + atlas.shape[2:])
    a = np.moveaxis(a, 2, 1).reshape((rows * columns, h, w) + atlas.shape[2:])
    return np.ascontiguousarray(a[:count])
