"""Camera groups: the split, the manifest's groups field, decode of groups against one stream,
seek against sequential playback, view-dependent decode, late groups, the cache bound."""

from __future__ import annotations

import json
import shutil
import time

import numpy as np
import pytest

from lfplay.asset.groups import LEVELS, Level, atlas_layout, split
from lfplay.asset.reader import read_asset
from lfplay.asset.group_stream import GroupStream
from lfplay.asset.writer import AssetWriter
from lfplay.errors import Error
from lfplay.geometry.pose import Pose
from lfplay.geometry.rig import load_rig
from lfplay.playback.player import Player

from tests import synthetic

W, H = 32, 24
SMALL = Level("test", 64, 64, 64 * 64)  # 2x2 tiles of 32x24 per stream


def rig(nx=6, ny=6):
    return load_rig({"kind": "planar", "nx": nx, "ny": ny, "spacing": 0.05, "resolution": [W, H], "fov_y_deg": 40,
                     "position": [0, 0, 3], "look_at": [0, 0, 0], "up": [0, 1, 0]})


def make(path, frames=4, level=SMALL, codec="ffv1", r=None, **kw):
    r = r or rig()
    c, d = synthetic.capture(r)
    with AssetWriter(path, r.cameras, r.surface, rig_spec=r.spec, fps=24, color_encoding="video", codec=codec,
                     depth_encoding="ffv1", gop=2, level=level, **kw) as w:
        for i in range(frames):  # a moving texture: every frame differs
            w.add_frame(np.clip(c * (0.7 + 0.05 * i), 0, 1), d * (1 + 0.01 * i))
    return read_asset(path)


@pytest.fixture(scope="module")
def assets(tmp_path_factory):
    root = tmp_path_factory.mktemp("groups")
    return make(root / "g"), make(root / "s", level="none"), root


def test_split_covers_every_camera_within_the_level():
    for nx, ny in ((6, 6), (5, 3), (7, 2)):
        r = rig(nx, ny)
        groups, how = split(r.cameras, r.surface, (W, H), SMALL)
        assert how == "grid"
        allc = np.sort(np.concatenate(groups))
        assert np.array_equal(allc, np.arange(nx * ny))
        for g in groups:
            cols, rows = atlas_layout(len(g))
            assert SMALL.fits(cols * W, rows * H)
            pos = np.array([r.cameras[i].pose.position for i in g])
            assert np.ptp(pos[:, 0]) <= 0.05 + 1e-9 and np.ptp(pos[:, 1]) <= 0.05 + 1e-9  # 2x2 neighbours
    r = rig(4, 4)  # fits the default level whole: one group, as before
    assert split(r.cameras, r.surface, (512, 512), LEVELS["h264-5.1"])[1] == "single"
    big = rig(16, 16)
    groups, how = split(big.cameras, big.surface, (512, 512), LEVELS["h264-5.1"])
    assert how == "grid" and all(LEVELS["h264-5.1"].fits(atlas_layout(len(g))[0] * 512, atlas_layout(len(g))[1] * 512)
                                 for g in groups)


def test_sphere_split_by_kmeans():
    r = load_rig({"kind": "sphere", "layout": "fibonacci", "count": 40, "radius": 1.0, "facing": "in",
                  "resolution": [W, H], "fov_y_deg": 60})
    groups, how = split(r.cameras, r.surface, (W, H), SMALL)
    assert how == "kmeans"
    assert np.array_equal(np.sort(np.concatenate(groups)), np.arange(40))
    assert max(len(g) for g in groups) <= 4


def test_full_decode_of_groups_equals_one_stream_bit_for_bit(assets):
    g, s, _ = assets
    assert len(g.groups) == 9 and s.groups is None
    for i in range(g.frames):
        assert np.array_equal(g.load_color(i), s.load_color(i))
        assert np.array_equal(g.load_depth(i), s.load_depth(i))
    pg, ps = Player(g), Player(s)
    try:
        for focus in ("plane", "depth"):
            a = pg.render(pg.default_pose, 40, 40, focus=focus, aperture_radius=0.5, t=2 / 24)
            b = ps.render(ps.default_pose, 40, 40, focus=focus, aperture_radius=0.5, t=2 / 24)
            assert a.groups == tuple(range(9)) and not a.missing_groups
            assert np.array_equal(a.rgb, b.rgb) and np.array_equal(a.depth, b.depth)
    finally:
        pg.close(), ps.close()


def test_corner_view_decodes_only_nearby_groups(assets):
    g, _, _ = assets
    p = Player(g)
    try:
        cam0 = g.cameras[0]
        f = p.render(cam0.pose, 32, 32, focus="plane", aperture_radius=0.04, t=0.0)
        owner = [q.index for q in g.groups if 0 in q.cameras][0]
        assert owner in f.groups and len(f.groups) <= 4, f.groups
        pts = np.array([c.pose.position for c in g.cameras])
        for q in f.groups:  # every group drawn from is next to camera 0's
            d = np.linalg.norm(pts[g.groups[q].cameras] - pts[0], axis=1).min()
            assert d <= 0.05 * 1.5
        assert p._grouped.stream.decoded_groups <= set(f.groups)  # nothing else decoded (a still head)
    finally:
        p.close()


def test_seek_equals_sequential(assets):
    g, _, _ = assets
    poses = [Pose.look_at([0.02 * np.sin(i), 0.01 * i - 0.02, 3.0], [0, 0, 0], [0, 1, 0]) for i in range(g.frames)]
    seq = Player(g)
    ref = [seq.render(poses[i], 32, 32, focus="depth", t=i / 24).rgb for i in range(g.frames)]
    seq.close()
    rnd = Player(g)
    try:
        for i in np.random.default_rng(1).integers(0, g.frames, 8):
            f = rnd.render(poses[i], 32, 32, focus="depth", t=i / 24)
            assert f.frame == i and np.array_equal(f.rgb, ref[i])
    finally:
        rnd.close()


def test_tile_buffers_are_reused_only_once_their_state_is_gone(assets, monkeypatch):
    """The per-frame states' tile buffers come back from the pool, but never one that a live
    state still reads: a state held across later frames keeps its tiles, and the frames equal
    those of a player that allocates every buffer anew."""
    import lfplay.playback.groups as PG

    g, _, _ = assets
    poses = [Pose.look_at([0.03 * np.sin(i), 0.01 * i - 0.02, 3.0], [0, 0, 0], [0, 1, 0]) for i in range(g.frames)]
    p = Player(g)
    try:
        frames = [p.render(q, 32, 32, focus="depth", t=i / 24).rgb for i, q in enumerate(poses)]
        gf = p._grouped
        held = next(iter(gf._states.values())).state  # a state that stays alive from here on
        before = held._colour_atlas.atlas.copy()
        for i, q in enumerate(poses * 2):
            p.render(q, 32, 32, focus="depth", t=(i % g.frames) / 24)
        assert np.array_equal(held._colour_atlas.atlas, before)
        assert 0 < len(gf._pool) <= PG.POOL_BUFFERS
        owners = [e["owner"]() for e in gf._pool if e["owner"] is not None]
        assert any(o is held for o in owners)
        bases = {id(e["colour"]) for e in gf._pool}
        assert len(bases) == len(gf._pool)
    finally:
        p.close()
    monkeypatch.setattr(PG, "POOL_BUFFERS", 0)  # every buffer new
    fresh = Player(g)
    try:
        for i, q in enumerate(poses):
            assert np.array_equal(fresh.render(q, 32, 32, focus="depth", t=i / 24).rgb, frames[i])
        assert fresh._grouped._pool == []
    finally:
        fresh.close()


def test_a_frames_tiles_are_held_once_and_a_second_view_copies_them(assets):
    """Once a frame's state holds its groups' tiles the stream keeps no copy of them; a second
    view of that frame (the other eye) takes the groups the first holds from its state, not
    from the decoders, and draws what a fresh player draws; states of earlier frames go."""
    g, _, _ = assets
    left = Pose.look_at([-0.04, 0.0, 2.95], [-0.04, 0.0, 0.0], [0, 1, 0])
    right = Pose.look_at([0.03, 0.0, 2.95], [0.03, 0.0, 0.0], [0, 1, 0])
    p = Player(g, prefetch_s=0.0)
    try:
        for i in range(3):
            a = p.render(left, 32, 32, focus="depth", aperture_radius=0.06, t=i / 24)
            s = p._grouped.stream
            with s.cv:
                assert not [k for k in s.cache if k[1] == i]  # in the state only
            decodes = s.decoded
            b = p.render(right, 32, 32, focus="depth", aperture_radius=0.06, t=i / 24)
            shared = set(a.groups) & set(b.groups)
            assert shared and set(b.groups) - set(a.groups)
            assert s.decoded - decodes == len(set(b.groups) - set(a.groups))  # the shared ones copied
            assert {k[0] for k in p._grouped._states} == {i}
    finally:
        p.close()
    fresh = Player(g)
    try:
        c = fresh.render(right, 32, 32, focus="depth", aperture_radius=0.06, t=2 / 24)
        assert c.groups == b.groups and np.array_equal(c.rgb, b.rgb) and np.array_equal(c.depth, b.depth)
    finally:
        fresh.close()


def test_stereo_of_a_grouped_asset_equals_each_eye_alone(assets):
    g, _, _ = assets
    eyes = (Pose.look_at([-0.03, 0.01, 2.95], [-0.03, 0.0, 0.0], [0, 1, 0]),
            Pose.look_at([0.03, 0.01, 2.95], [0.03, 0.0, 0.0], [0, 1, 0]))
    p, q = Player(g), Player(g)
    try:
        for i in range(3):
            pair = p.render_eyes(eyes, t=i / 24, width=24, height=24, focus="depth", threads=2)
            for e, f in zip(eyes, pair):
                alone = q.render(e, 24, 24, focus="depth", t=i / 24)
                assert f.groups == alone.groups and np.array_equal(f.rgb, alone.rgb)
    finally:
        p.close(), q.close()


def test_loop_fade_of_a_grouped_asset_equals_one_stream(tmp_path):
    """In a looping asset's fade the player renders the frame and frame 0 in turn: both states
    stay (a fade's two frames), and the frames are the single-stream asset's."""
    g = make(tmp_path / "g", frames=4, loop_blend=2)
    s = make(tmp_path / "s", frames=4, level="none", loop_blend=2)
    pose = Pose.look_at([0.01, 0.0, 2.95], [0.01, 0.0, 0.0], [0, 1, 0])
    pg, ps = Player(g), Player(s)
    try:
        for t in (0.0, 2.2 / 24, 2.7 / 24, 3.2 / 24, 3.7 / 24, 4.1 / 24):
            a = pg.render(pose, 24, 24, focus="depth", aperture_radius=0.06, t=t)
            b = ps.render(pose, 24, 24, focus="depth", aperture_radius=0.06, t=t)
            assert np.array_equal(a.rgb, b.rgb)
            if 0.0 < pg.loop_weight(t) < 1.0:  # this frame's state and frame 0's
                assert {k[0] for k in pg._grouped._states} == {pg.frame_index(t), 0}
    finally:
        pg.close(), ps.close()


def test_a_repeated_depth_packet_is_not_decoded_again(tmp_path, monkeypatch):
    """Depth that stays the same from frame to frame (still geometry, moving colour) writes the
    same FFV1 packet: the stream takes the previous frame's depth tiles instead of decoding it,
    and every tile equals the asset's own decode of that frame."""
    from lfplay.asset.video import VideoReader

    r = rig()
    c, d = synthetic.capture(r)
    with AssetWriter(tmp_path / "g", r.cameras, r.surface, rig_spec=r.spec, fps=24, color_encoding="video",
                     codec="ffv1", depth_encoding="ffv1", gop=2, level=SMALL) as w:
        for i in range(5):
            w.add_frame(np.clip(c * (0.7 + 0.05 * i), 0, 1), d * (1.0 if i < 4 else 1.02))  # frame 4 moves
    g = read_asset(tmp_path / "g")
    ref = [(g.load_group(0, f, "color", kernels=True), g.load_group(0, f, "depth", kernels=True))
           for f in range(g.frames)]
    decoded = []
    real = VideoReader._decode_to

    def count(self, i):
        if self.kind == "depth":
            decoded.append(i)
        return real(self, i)

    monkeypatch.setattr(VideoReader, "_decode_to", count)
    s = GroupStream(g, depth=True, workers=1)
    try:
        for f in range(g.frames):
            s.want({(0, f): 0}, f)
            got, _ = s.get(f, [0], None)
            assert np.array_equal(got[0].color, ref[f][0]) and np.array_equal(got[0].depth, ref[f][1])
    finally:
        s.close()
    assert decoded == [0, 4]  # frames 1-3 repeat frame 0's packet
    assert not s._last_depth or set(s._last_depth) == {0}


def test_tiles_of_a_shown_frame_are_not_evicted_while_awaited(assets):
    """A cache over its size drops the tiles of frames already shown first; a get of such a
    frame (the one-off choices' reference state after playback has moved on) still returns
    them instead of waiting forever for tiles evicted as they arrive."""
    g, _, _ = assets
    s = GroupStream(g, depth=True, cache_mb=0.01, workers=2)  # every tile is over the size
    try:
        s.want({(q, 3): 0 for q in range(4)}, 3)
        s.get(3, range(4), None)
        got, bad = s.get(0, range(9), 30.0)  # frame 0: behind the current frame 3
        assert set(got) == set(range(9)) and not bad
    finally:
        s.close()


def test_released_tiles_stay_decoded_until_asked_for_again(assets):
    g, _, _ = assets
    s = GroupStream(g, depth=True, workers=1)
    try:
        s.want({(0, 0): 0, (1, 0): 0}, 0)
        got, _ = s.get(0, [0, 1], None)
        s.release(0, [0])
        assert (0, 0) not in s.cache and s.bytes == got[1].nbytes
        s.want({(0, 0): 0, (1, 0): 0}, 0)  # the same frame again: nothing to decode
        time.sleep(0.1)
        assert s.decoded == 2 and 0 in s._readers  # its decoders kept, as for the frame on screen
        again, _ = s.get(0, [0], None)  # asked for: decoded again, the same tiles
        assert s.decoded == 3 and np.array_equal(again[0].color, got[0].color)
    finally:
        s.close()


def test_late_group_falls_back_to_nearest_decoded_cameras(assets, monkeypatch):
    g, _, _ = assets
    p = Player(g, realtime=True, group_wait=0.05)
    owner = [q.index for q in g.groups if 0 in q.cameras][0]
    slow = GroupStream._decode

    def late(self, grp, frame):
        if grp == owner:
            time.sleep(1.0)
        return slow(self, grp, frame)

    monkeypatch.setattr(GroupStream, "_decode", late)
    try:
        f = p.render(g.cameras[0].pose, 32, 32, focus="plane", aperture_radius=0.06, t=0.0)
        assert owner in f.missing_groups and owner not in f.groups and f.groups
        assert np.all(f.coverage > 0) and f.rgb.max() > 0.05  # drawn from neighbours, not black
        assert p._grouped.missing_frames == 1
    finally:
        p.close()


def test_cache_stays_within_its_size(assets):
    g, _, _ = assets
    per = 4 * W * H * 7  # one group's colour + depth bytes
    s = GroupStream(g, depth=True, cache_mb=2.5 * per / 2**20, workers=2)
    try:
        for f in range(g.frames):
            reqs = {(q, f): 0 for q in range(2)}
            reqs.update({(q, (f + 1) % g.frames): 1 for q in range(9)})
            s.want(reqs, f)
            got, bad = s.get(f, [0, 1], None)
            assert set(got) == {0, 1} and not bad
            time.sleep(0.05)
            assert s.bytes <= s.limit
        assert s.peak_bytes <= s.limit
    finally:
        s.close()


def bad_manifest(root, src, edit):
    dst = root / f"bad{np.random.randint(1 << 30)}"
    shutil.copytree(src.path, dst)
    m = json.loads((dst / "lightfield.json").read_text())
    edit(m)
    (dst / "lightfield.json").write_text(json.dumps(m))
    return dst


@pytest.mark.parametrize("edit,field", [
    (lambda m: m["groups"].__setitem__("items", []), "groups.items"),
    (lambda m: m["groups"]["items"][1].__setitem__("cameras", m["groups"]["items"][0]["cameras"]),
     "groups.items[1].cameras"),
    (lambda m: m["groups"]["items"][0]["cameras"].pop(), "groups.items"),
    (lambda m: m["groups"]["items"][2].__setitem__("cameras", [99]), "groups.items[2].cameras"),
    (lambda m: m["groups"]["items"][0]["atlas"].__setitem__("columns", 9), "groups.items[0].atlas"),
    (lambda m: m["groups"]["items"][3]["color"].__setitem__("codec", "h264"), "groups.items[3]"),
    (lambda m: m["groups"]["items"][4]["depth"].__setitem__("file", "frames/nope.mkv"), "groups.items[4].depth.file"),
    (lambda m: m["groups"]["items"][1]["depth"]["quantisation"].__setitem__("far", 99.0), "groups.items[1]"),
    (lambda m: m["groups"].__setitem__("level", "big"), "groups.level"),
    (lambda m: m.__setitem__("groups", [1]), "groups"),
    (lambda m: m["color"].pop("layout"), "groups"),
])
def test_bad_groups_field_is_refused_naming_it(assets, edit, field):
    g, _, root = assets
    path = bad_manifest(root, g, edit)
    with pytest.raises(Error, match=f"lightfield.json.{field}".replace(".", r"\.").replace("[", r"\[").replace("]", r"\]")):
        read_asset(path)


def test_single_stream_assets_still_open(assets):
    _, s, _ = assets
    m = s.manifest
    assert "groups" not in m and m["color"]["file"] == "frames/color.mkv"
    p = Player(s)
    try:
        f = p.render(p.default_pose, 24, 24, t=0.0)
        assert f.groups == () and f.missing_groups == ()
    finally:
        p.close()


def test_lossy_groups_as_close_to_the_source_as_one_stream(tmp_path, assets):
    """H.264 blocks never straddle a group's edge as they straddle tiles of one atlas, so lossy
    group streams are not bit-identical to one stream: each is as close to the source."""
    from lfplay.asset.video import psnr

    exact = assets[1]  # FFV1: the source's 8-bit frames
    g = make(tmp_path / "g", frames=2, codec="h264")
    s = make(tmp_path / "s", frames=2, codec="h264", level="none")
    src = exact.load_color(1)
    pg, ps = psnr(g.load_color(1), src), psnr(s.load_color(1), src)
    assert pg > 20.0 and ps > 20.0 and abs(pg - ps) < 1.0, (pg, ps)


def _image_folder(root, r):
    from lfplay.asset.images import write_exr, write_png

    c, d = synthetic.capture(r)
    root.mkdir()
    for cam, rgb, z in zip(r.cameras, c, d):
        write_png(root / f"{cam.name}.png", rgb)
        write_exr(root / f"{cam.name}_depth.exr", {"Z": z})
    return root


def test_pack_splits_by_level_and_group_side(tmp_path):
    """``pack_folder`` and ``lfplay pack`` take a level (a name or pixels per stream) and a
    group side, as the writer does; the groups decode to the one stream's tiles."""
    import subprocess
    import sys

    from lfplay.capture.pack import pack_folder

    r = rig(4, 4)
    imgs = _image_folder(tmp_path / "imgs", r)
    opts = dict(codec="ffv1", depth_encoding="ffv1")
    by_pixels = read_asset(pack_folder(imgs, r.spec, tmp_path / "px", level=64 * 64, **opts))
    by_side = read_asset(pack_folder(imgs, r.spec, tmp_path / "side", group_side=2, **opts))
    whole = read_asset(pack_folder(imgs, r.spec, tmp_path / "one", level="none", **opts))
    assert whole.groups is None
    for a in (by_pixels, by_side):
        blocks = sorted(sorted(int(c) for c in g.cameras) for g in a.groups)
        assert blocks == [[0, 1, 4, 5], [2, 3, 6, 7], [8, 9, 12, 13], [10, 11, 14, 15]]
        assert np.array_equal(a.load_color(0), whole.load_color(0))
        assert np.array_equal(a.load_depth(0), whole.load_depth(0))
    assert by_pixels.manifest["groups"]["level"]["max_pixels"] == 64 * 64
    with pytest.raises(Error, match="codec"):
        pack_folder(imgs, r.spec, tmp_path / "png", group_side=2)
    with pytest.raises(Error, match="level"):
        pack_folder(imgs, r.spec, tmp_path / "bad", level="h264-9", **opts)
    (tmp_path / "rig.json").write_text(json.dumps(r.spec))
    cli = [sys.executable, "-m", "lfplay.cli", "pack", str(imgs), "--rig", str(tmp_path / "rig.json"),
           "--codec", "ffv1", "--depth-encoding", "ffv1"]
    p = subprocess.run(cli + ["--out", str(tmp_path / "cli"), "--level", "4096"], capture_output=True, text=True,
                       timeout=300)
    assert p.returncode == 0, p.stderr
    assert len(read_asset(tmp_path / "cli").groups) == 4
    p = subprocess.run(cli + ["--out", str(tmp_path / "cli2"), "--level", "0"], capture_output=True, text=True,
                       timeout=300)
    assert p.returncode == 2 and "level" in p.stderr and "Traceback" not in p.stderr, p.stderr


def _look(eye, yaw_deg):
    a = np.radians(yaw_deg)
    return Pose.look_at(eye, np.asarray(eye) + [np.sin(a), 0.0, -np.cos(a)], [0, 1, 0])


@pytest.fixture(scope="module")
def wide(tmp_path_factory):
    return make(tmp_path_factory.mktemp("wide") / "w", frames=1, r=rig(10, 10))  # 25 groups


@pytest.mark.parametrize("view,focus,radius", [
    ("edge", "depth", 0.075), ("past_edge", "plane", 0.075), ("edge_turned_in", "plane", 0.075),
    ("turned", "depth", 0.03)])
def test_selected_groups_render_as_every_group(wide, monkeypatch, view, focus, radius):
    """A view at the rig's edge, past it, or turned past the capture: the groups selected hold
    every camera the kernels read (the aperture's, the blend's fallback, the depth search's),
    so the render equals the render with every group decoded."""
    from lfplay.playback.groups import GroupedFrames

    g = wide
    pts = np.array([c.pose.position for c in g.cameras])
    right = pts[:, 0].max()
    pose = {"edge": _look([right + 0.01, 0.0, 2.95], 0), "past_edge": _look([right + 0.06, 0.03, 2.9], 0),
            "edge_turned_in": _look([right + 0.05, 0.0, 2.95], -40), "turned": _look([0.0, 0.0, 2.95], 30)}[view]
    kw = dict(focus=focus, aperture_radius=radius, aperture_exponent=4.0, resample="bilinear", t=0.0)

    def render():
        p = Player(g)
        try:
            return p.render(pose, 48, 48, **kw)
        finally:
            p.close()

    chosen = render()
    assert len(chosen.groups) < len(g.groups)  # the view reaches part of the rig
    monkeypatch.setattr(GroupedFrames, "needed", lambda self, *a, **k: list(range(len(g.groups))))
    every = render()
    assert np.array_equal(chosen.rgb, every.rgb) and np.array_equal(chosen.coverage, every.coverage)


@pytest.mark.parametrize("speed,turn", [(1.0, 0.0), (1.0, 90.0), (0.0, 90.0), (2.0, 0.0)])
def test_prefetch_asks_for_every_predicted_frames_groups(wide, speed, turn):
    """The prefetch works the groups out at a few of the predicted poses only
    (``PREFETCH_SAMPLES``), yet every predicted frame asks for at least the groups its own
    pose's selection gives: a head moving at ``speed`` m/s and turning at ``turn`` deg/s across
    a 25-group rig."""
    from lfplay.geometry.camera import Intrinsics
    from lfplay.playback import groups as G

    p = Player(wide)
    try:
        gf = p._groups()
        k = Intrinsics.from_fov(48, 48, 40.0)
        alpha, zs = 1.5 * gf.spacing, gf.depths(True)
        t0, pose0 = 0.0, _look([-0.1, 0.0, 2.95], -20)
        t1 = 1.0 / wide.fps
        a = np.radians(turn * t1)
        pose1 = _look([-0.1 + speed * t1, 0.0, 2.95], -20 + np.degrees(a))
        gf._last = (t0, pose0)
        need = gf.needed(pose1, k, alpha, zs)
        got = list(gf._predicted_needs(pose1, t1, k, alpha, zs, need))
        gf._last = (t0, pose0)
        preds = list(gf._predicted(pose1, t1))
        assert [j for j, _ in got] == [j for j, _ in preds] and len(preds) > G.PREFETCH_SAMPLES
        for (j, groups), (_, q) in zip(got, preds):
            own = set(gf.needed(q, k, alpha, zs, rays=G.PREFETCH_RAYS))
            assert own <= set(groups), (j, sorted(own - set(groups)))
    finally:
        p.close()


def test_playback_holds_tiles_and_decoders_within_the_cache(assets):
    """What a grouped player holds: the stream's tiles plus its open decoders within the
    cache (beyond it only what the current frame's wanted groups need), at most MAX_STATES
    kernel states."""
    from lfplay.playback.groups import MAX_STATES

    g, _, _ = assets
    s0 = GroupStream(g, depth=True, workers=1)
    per = s0.group_bytes[0] + sum(v for (q, _), v in s0._video_bytes.items() if q == 0)  # tiles + decoders
    s0.close()
    p = Player(g, group_cache_mb=4 * per / 2**20)
    pts = np.array([c.pose.position for c in g.cameras])
    try:
        for i in range(3 * g.frames):
            x = pts[:, 0].min() + (pts[:, 0].max() - pts[:, 0].min()) * i / (3 * g.frames - 1)
            f = p.render(Pose.look_at([x, 0.0, 2.95], [x, 0.0, 0.0], [0, 1, 0]), 24, 24, focus="depth",
                         aperture_radius=0.04, t=i / 24)
            s = p._grouped.stream
            time.sleep(0.05)  # the workers' prefetch lands
            with s.cv:
                view = per * len({q for (q, fr), pr in s.requested.items() if fr == s.current and pr == 0})
                assert s.bytes + s.decoder_bytes <= s.limit + view
                assert s.decoder_bytes == sum(s._video_bytes[(q, k)] for q, rs in s._readers.items() for k in rs)
            assert len(p._grouped._states) <= MAX_STATES
    finally:
        p.close()


def test_decoders_of_groups_nobody_wants_close(assets):
    g, _, _ = assets
    s = GroupStream(g, depth=True, workers=1)
    try:
        s.want({(0, 0): 0}, 0)
        s.get(0, [0], None)
        assert set(s._readers) == {0}
        for i in range(s.idle_wants + 1):
            f = 1 + i % (g.frames - 1)  # never frame 0 again, where group 0 was wanted
            s.want({(1, f): 0}, f)
            s.get(f, [1], None)
        with s.cv:
            assert set(s._readers) == {1}
            assert s.decoder_bytes == s._video_bytes[(1, "color")] + s._video_bytes[(1, "depth")]
    finally:
        s.close()
