"""Video frames as the kernels read them (no float32 tile conversion per frame): 8-bit
colour atlases read in place give every kernel's frame the float32 tiles of the same colour
give, on planar and sphere rigs; decoded depth codes become the kernels' depth tiles in one
lookup; a video asset's Player reads its frames that way."""

from __future__ import annotations

import numpy as np
import pytest
import synthetic

import lfplay
import lfplay.reference.sphere as R
from lfplay.asset.depth import KernelDepth, clean_depth
from lfplay.asset.images import ColourAtlas, pack_atlas, unpack_atlas
from lfplay.asset.reader import read_asset
from lfplay.asset.stream import StreamReader
from lfplay.asset.writer import AssetWriter
from lfplay.errors import Error
from lfplay.geometry.camera import Intrinsics
from lfplay.geometry.pose import Pose
from lfplay.geometry.rig import load_rig
from lfplay.playback.planar import PlanarState
from lfplay.playback.sphere import SphereState
from lfplay.asset.video import dequantise_depth
from lfplay.playback.state import sanitize_depth, search_for_iterations
from lfplay.playback.temporal import TemporalDepth

# 7 x 4 cameras laid out 5 to a row: the last row of the atlas is part empty, so a wrong
# tile offset reads another camera's (or no) texels
PLANAR = {"kind": "planar", "nx": 7, "ny": 4, "spacing": [0.1, 0.1], "resolution": [40, 32], "fov_y_deg": 40.0,
          "position": [0, 0, 2], "look_at": [0, 0, 0]}
SPHERE = {"kind": "sphere", "facing": "in", "count": 120, "radius": 2.0, "center": [0.0, 0.0, 0.0],
          "resolution": [40, 40], "fov_y_deg": 50.0, "layout": "fibonacci"}
K = Intrinsics.from_fov(48, 40, 32.0)
# uint8 * (1 / 255) in the kernels against uint8 / 255 on the host: a float32 rounding apart
ATOL = 2e-6


def eight_bit(colour: np.ndarray, columns: int, pad=(3, 5)):
    """Colour quantised to 8 bits: (float32 tiles k / 255, the same as a padded ColourAtlas)."""
    q = np.round(np.clip(colour, 0, 1) * 255).astype(np.uint8)
    atlas = pack_atlas(q, columns)
    atlas = np.pad(atlas, ((0, pad[0]), (0, pad[1]), (0, 0)), constant_values=77)  # a video's padding
    return q / np.float32(255.0), ColourAtlas(atlas, len(q), columns, q.shape[1], q.shape[2], "test atlas")


def same(a, b):
    for x, y, name in zip(a, b, ("rgb", "depth", "coverage")):
        assert np.isfinite(x).all(), name
        assert np.abs(np.asarray(x, np.float64) - y).max() <= ATOL * max(1.0, float(np.abs(y).max())), name


@pytest.fixture(scope="module")
def planar():
    rig = load_rig(PLANAR)
    colour, depth = synthetic.capture(rig)
    tiles, atlas = eight_bit(colour, 5)
    return (rig, PlanarState(rig.surface, rig.cameras, tiles, depth),
            PlanarState(rig.surface, rig.cameras, atlas, depth), search_for_iterations(0.9, 2.1, 16))


POSES = [Pose.look_at((0.13, 0.07, 2.6), (0, 0, 0)), Pose.look_at((-0.05, 0.05, 2.0), (0, 0.1, 0)),
         Pose.look_at((0.3, -0.11, 1.7), (0.1, 0, 0))]


@pytest.mark.parametrize("pose", POSES, ids=["behind", "between", "front"])
@pytest.mark.parametrize("run_form", [True, False], ids=["run-form", "per-pixel"])
def test_planar_kernels_read_an_8_bit_atlas_as_its_float_tiles(planar, pose, run_form):
    rig, f32, u8, sp = planar
    assert u8.colour.is8 == 1 and f32.colour.is8 == 0
    kw = dict(alpha=1.5 * f32.spacing, s=4.0)
    try:
        f32.run_form = u8.run_form = run_form
        same(u8.render(pose, K, focus=2.0, **kw), f32.render(pose, K, focus=2.0, **kw))
        same(u8.render(pose, K, focus="depth", search=sp, **kw), f32.render(pose, K, focus="depth", search=sp, **kw))
    finally:
        f32.run_form = u8.run_form = True


def test_refocus_and_session_read_an_8_bit_atlas(planar):
    rig, f32, u8, sp = planar
    cam = rig.cameras[9]
    pose = Pose(cam.pose.position + 0.3 * f32.spacing * rig.surface.u_axis, cam.pose.orientation)
    args = dict(focus=1.8, alpha=1.5 * f32.spacing, s=4.0)
    assert u8._refocus_shifts(pose, cam.intrinsics, 1.8, args["alpha"], 4.0) is not None  # the fast path
    same(u8.render(pose, cam.intrinsics, **args), f32.render(pose, cam.intrinsics, **args))
    a, b = TemporalDepth(), TemporalDepth()
    for i in range(4):
        p = Pose.look_at((0.1 + 0.01 * i, 0.05, 2.4), (0.02 * i, 0, 0))
        fa = a.render(u8, p, K, alpha=args["alpha"], s=4.0, search=sp)
        fb = b.render(f32, p, K, alpha=args["alpha"], s=4.0, search=sp)
        same(fa, fb)
    assert a.stats.full_fraction == b.stats.full_fraction < 0.5  # the prior was used, the same way


def test_sphere_kernels_read_an_8_bit_atlas_as_its_float_tiles():
    rig = load_rig(SPHERE)
    colour, depth = R.object_scene().capture(rig.cameras)
    tiles, atlas = eight_bit(colour, 11)
    f32 = SphereState(rig.surface, rig.cameras, tiles, depth)
    u8 = SphereState(rig.surface, rig.cameras, atlas, depth)
    fin = depth[np.isfinite(depth)]
    sp = search_for_iterations(float(fin.min()), float(fin.max()), 16)
    pose = Pose.look_at((0.3, 0.4, 2.6), (0, 0, 0))
    kw = dict(alpha=1.5 * f32.spacing, s=4.0)
    same(u8.render(pose, K, focus=0.5, **kw), f32.render(pose, K, focus=0.5, **kw))
    same(u8.render(pose, K, focus="depth", search=sp, **kw), f32.render(pose, K, focus="depth", search=sp, **kw))
    np.testing.assert_array_equal(u8.colour_tiles(), tiles)


def test_colour_atlas_checks_its_layout():
    a = np.zeros((64, 80, 3), np.uint8)
    with pytest.raises(Error, match="f.mkv: size 80x64 is too small for 11 tiles of 20x32 in 4 columns"):
        ColourAtlas(a, 11, 4, 32, 20, "f.mkv")
    with pytest.raises(Error, match="f.mkv: expected an 8-bit RGB atlas"):
        ColourAtlas(a.astype(np.float32), 8, 4, 32, 20, "f.mkv")
    ca = ColourAtlas(a, 8, 4, 32, 20, "f.mkv")
    assert ca.shape == (8, 32, 20, 3) and ca.tiles().shape == (8, 32, 20, 3) and ca[7].shape == (32, 20, 3)
    with pytest.raises(IndexError, match="tile 8 out of range"):
        ca[8]
    rig = load_rig(dict(PLANAR, nx=3, ny=3))
    with pytest.raises(Error, match=r"colour atlas: expected shape \(9, H, W, 3\), got \(8, 32, 20, 3\)"):
        PlanarState(rig.surface, rig.cameras, ca, None)


def test_a_video_assets_player_reads_its_decoded_frames_in_place(tmp_path):
    rig = load_rig(dict(PLANAR, nx=3, ny=3, resolution=[31, 23]))  # odd-sized: the H.264 atlas is padded
    colour, depth = synthetic.capture(rig)
    depth = depth.copy()
    depth[:, :4] = np.inf  # sky: the "nothing there" codes
    with AssetWriter(tmp_path / "v", rig.cameras, rig.surface, rig_spec=rig.spec, fps=24, color_encoding="video",
                     codec="h264", crf=12, pix_fmt="yuv420p", depth_encoding="ffv1", depth_range=(0.5, 10.0)) as wr:
        for _ in range(2):
            wr.add_frame(colour, depth)
    a = read_asset(tmp_path / "v")
    with StreamReader(a, depth=True, layout="kernels") as rk, StreamReader(a, depth=True) as rf:
        fk, ff = rk.frame(1), rf.frame(1)
    assert isinstance(fk.color, ColourAtlas) and fk.color.atlas.shape[:2] == (70, 94)  # padded: read around it
    np.testing.assert_array_equal(fk.color.tiles(), ff.color)
    # depth: one lookup per texel gives what unpacking, dequantising and cleaning gave
    assert isinstance(fk.depth, KernelDepth)
    np.testing.assert_array_equal(fk.depth.clean(), ff.depth)
    np.testing.assert_array_equal(fk.depth.tiles, sanitize_depth(ff.depth))
    codes = a.video_reader("depth").read(1)
    q = a.depth_video["quantisation"]
    old = clean_depth(dequantise_depth(unpack_atlas(codes, 9, a.columns, 23, 31), q["near"], q["far"], q["bits"]))
    np.testing.assert_array_equal(ff.depth, old)
    assert np.isinf(ff.depth[:, :4]).all() and np.isfinite(ff.depth[:, 4:]).all()
    st_k = PlanarState(rig.surface, rig.cameras, fk.color, fk.depth)  # on the CPU: no copy of either
    assert st_k.depth.ptr == fk.depth.tiles.ctypes.data and st_k.colour.b.ptr == fk.color.atlas.ctypes.data

    p = lfplay.open(tmp_path / "v")
    pose = Pose.look_at((0.05, 0.02, 2.5), (0, 0, 0))
    k = Intrinsics.from_fov(40, 32, 32.0)
    got = p.render(pose, intrinsics=k, focus="depth", t=1 / 24)  # its default aperture: cross-validated on the atlas
    assert np.isfinite(got.rgb).all() and got.frame == 1
    st = p.state(1, need_depth=True)
    assert st.colour.is8 == 1  # the frame as decoded, no float32 tiles
    np.testing.assert_array_equal(st.colour_tiles(), ff.color)
    np.testing.assert_array_equal(st.depth.numpy(), sanitize_depth(ff.depth))
    sp = search_for_iterations(*a.depth_range, 32)
    want = PlanarState(rig.surface, rig.cameras, ff.color, ff.depth)
    kw = dict(focus="depth", alpha=1.5 * st.spacing, s=4.0, search=sp)
    same(st.render(pose, k, **kw), want.render(pose, k, **kw))
    p.close()
    with pytest.raises(Error, match="layout: expected 'tiles' or 'kernels', got 'rgb'"):
        StreamReader(a, layout="rgb")


def test_kernel_depth_reads_as_clean_depth():
    t = np.array([[[1.0, 1.0e30], [2.5, 1.0e30]]], np.float32)
    kd = KernelDepth(t)
    assert kd.shape == (1, 2, 2) and len(kd) == 1
    np.testing.assert_array_equal(np.asarray(kd), [[[1.0, np.inf], [2.5, np.inf]]])
    with pytest.raises(Error, match="kernel depth: expected"):
        KernelDepth(t.astype(np.float64))
