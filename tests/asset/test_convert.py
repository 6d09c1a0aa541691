"""Decoded atlases straight into the float32 tiles the kernels read."""

from __future__ import annotations

import numpy as np
import pytest

from lfplay.asset.images import atlas_to_float_tiles, unpack_atlas
from lfplay.errors import Error


@pytest.mark.parametrize("count,columns,threads", [(12, 4, 2), (10, 4, 2), (7, 3, 1), (1, 1, 2)])
def test_same_values_as_unpack_then_divide(count, columns, threads):
    rng = np.random.default_rng(count)
    h, w = 5, 7
    rows = -(-count // columns)
    atlas = rng.integers(0, 256, (rows * h + 3, columns * w + 2, 3), dtype=np.uint8)  # padded, as decoded video is
    got = atlas_to_float_tiles(atlas, count, columns, h, w, threads=threads)
    want = np.divide(unpack_atlas(atlas, count, columns, h, w), np.float32(255.0), dtype=np.float32)
    assert got.dtype == np.float32 and got.flags.c_contiguous
    np.testing.assert_array_equal(got, want)


def test_too_small_atlas_names_it():
    with pytest.raises(Error, match="clip.mkv: size 10x10 is too small for 4 tiles of 8x8"):
        atlas_to_float_tiles(np.zeros((10, 10, 3), np.uint8), 4, 2, 8, 8, "clip.mkv")


def test_kernels_read_the_tiles_in_place_on_the_cpu():
    import synthetic

    from lfplay.geometry.rig import load_rig
    from lfplay.playback.planar import PlanarState

    rig = load_rig({"kind": "planar", "nx": 2, "ny": 2, "spacing": [0.1, 0.1], "resolution": [8, 8], "fov_y_deg": 40.0,
                    "position": [0, 0, 2], "look_at": [0, 0, 0]})
    colour, depth = synthetic.capture(rig)
    st = PlanarState(rig.surface, rig.cameras, colour, depth)
    np.testing.assert_array_equal(st.colour.f.numpy(), colour)
    assert st.colour.f.numpy().ctypes.data == colour.ctypes.data  # no copy
