"""The lfplay command line, run as a subprocess on tiny assets made here."""

import json
import subprocess
import sys

import numpy as np
import pytest

from lfplay.asset.images import write_exr, write_png
from lfplay.asset.reader import read_asset
from lfplay.asset.writer import AssetWriter
from lfplay.geometry.camera import Camera
from lfplay.geometry.pose import Pose
from lfplay.geometry.rig import load_rig

COMMANDS = ["demo", "capture", "pack", "scenes", "import", "info", "play", "eval"]


def run(*args, timeout=300):
    r = subprocess.run([sys.executable, "-m", "lfplay.cli", *map(str, args)], capture_output=True, text=True,
                       timeout=timeout)
    return r.returncode, r.stdout, r.stderr


def assert_usage_error(rc, out, err, match=""):
    assert rc == 2, (rc, out, err)
    lines = [ln for ln in err.strip().splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("lfplay: error: "), err
    assert "Traceback" not in err + out
    assert match in lines[0], lines[0]


# ----------------------------------------------------------------- a tiny analytic asset
def texture(x, y):
    r = 0.5 + 0.25 * np.sin(17.0 * x + 1.1) + 0.2 * np.sin(13.0 * y + 5.0 * x)
    g = 0.5 + 0.3 * np.sin(11.0 * y - 7.0 * x + 0.5)
    b = 0.5 + 0.2 * np.cos(9.0 * x + 15.0 * y)
    return np.clip(np.stack([r, g, b], -1), 0, 1)


def plane_view(cam, z_plane):
    o, d = cam.rays()
    t = (z_plane - o[..., 2]) / d[..., 2]
    p = o + d * t[..., None]
    _, z = cam.project(p)
    return texture(p[..., 0], p[..., 1]).astype(np.float32), z.astype(np.float32)


RIG = {"kind": "planar", "nx": 3, "ny": 3, "spacing": [0.05, 0.05], "resolution": [24, 24], "fov_y_deg": 40.0,
       "position": [0, 0, 0], "look_at": [0, 0, -1]}


@pytest.fixture(scope="module")
def asset(tmp_path_factory):
    """3x3 cameras of a textured plane 1 m away, 2 frames, depth, one reference view."""
    out = tmp_path_factory.mktemp("cli") / "tiny"
    rig = load_rig(RIG)
    with AssetWriter(out, rig.cameras, rig.surface, rig_spec=rig.spec, fps=24) as w:
        for f in range(2):
            views = [plane_view(c, -1.0 - 0.1 * f) for c in rig.cameras]
            w.add_frame(np.stack([v[0] for v in views]), np.stack([v[1] for v in views]))
        ref = Camera(Pose((0.025, 0.0, 0.0)), rig.cameras[0].intrinsics, "between")
        w.add_reference("between", ref, *plane_view(ref, -1.0))
    return out


@pytest.fixture(scope="module")
def path_json(tmp_path_factory):
    p = tmp_path_factory.mktemp("paths") / "path.json"
    p.write_text(json.dumps({"keyframes": [
        {"t": 0.0, "position": [0, 0, 0.2], "look_at": [0, 0, -1]},
        {"t": 0.1, "position": [0.03, 0.01, 0.1], "look_at": [0, 0, -1], "up": [0, 1, 0]},
        {"t": 0.2, "position": [0.0, 0.02, 0.1], "orientation": [1, 0, 0, 0]}]}))
    return p


# ------------------------------------------------------------------------------ help
def test_help_lists_every_command_and_each_has_help_with_defaults():
    rc, out, err = run("--help")
    assert rc == 0 and all(c in out for c in COMMANDS)
    for c in COMMANDS:
        rc, out, err = run(c, "--help")
        assert rc == 0 and out.startswith(f"usage: lfplay {c}"), (c, err)
        if c not in ("scenes", "info"):
            assert "default" in out.lower(), c
    rc, out, _ = run("play", "--help")
    out = " ".join(out.split())
    assert "(default: 512x512)" in out and "(default: 0.063)" in out


def test_no_command_and_unknown_command():
    rc, out, err = run()  # as argparse does for a missing argument: the usage on stderr, stdout empty
    assert rc == 2 and out == "" and err.startswith("usage: lfplay") and "COMMAND" in err
    assert err.strip().splitlines()[-1] == "lfplay: error: a command is required (see 'lfplay --help')"
    assert_usage_error(*run("fly"), "invalid choice")


# ---------------------------------------------------------------------------- commands
def test_info(asset, tmp_path):
    rc, out, err = run("info", asset)
    assert rc == 0, err
    for s in ("rig: planar", "cameras: 9", "tile: 24x24", "frames: 2 at 24 fps", "colour: png", "depth: z-depth, exr",
              "depth range:", "references: 1 (between)", "focus modes: plane, depth",
              "depth-mode aperture: none stored"):
        assert s in out, s
    # once tuned, info shows the stored choice
    import shutil

    from lfplay.playback.player import tune_focus

    tuned = tmp_path / "tuned.lf"
    shutil.copytree(asset, tuned)
    ap = tune_focus(tuned, focus=False)["depth_aperture"]
    rc, out, err = run("info", tuned)
    assert rc == 0 and f"depth-mode aperture: {ap['radius']:g} camera spacings, exponent {ap['exponent']:g}" in out


def test_scenes():
    rc, out, err = run("scenes")
    assert rc == 0, err
    assert "occlusion" in out and "planar" in out and "frames" in out


def test_play_video_png_stereo_and_trace(asset, path_json, tmp_path):
    from lfplay.playback.output import read_video

    rc, out, err = run("play", asset, "--path", path_json, "--out", tmp_path / "o.mp4", "--size", "32x24", "--fps", "20")
    assert rc == 0, err
    assert "ms per frame" in out
    frames = read_video(tmp_path / "o.mp4")
    assert len(frames) == 5 and frames[0].shape == (24, 32, 3)  # 0.2 s at 20 fps, both ends
    assert frames[0].mean() > 30  # not black
    rc, out, err = run("play", asset, "--path", path_json, "--out", tmp_path / "pngs", "--size", "16x16", "--stereo",
                       "--ipd", "0.05", "--focus", "plane")
    assert rc == 0, err
    pngs = sorted((tmp_path / "pngs").glob("frame_*.png"))
    import imageio.v3 as iio

    assert len(pngs) == 5 and iio.imread(pngs[0]).shape == (16, 32, 3)
    trace = tmp_path / "trace.csv"
    trace.write_text("t,x,y,z,qw,qx,qy,qz\n0,0,0,0.1,1,0,0,0\n0.05,0.01,0,0.1,1,0,0,0\n0.1,0.02,0,0.1,1,0,0,0\n")
    rc, out, err = run("play", asset, "--path", trace, "--out", tmp_path / "t", "--size", "16x16", "--focus", "1.2",
                       "--resample", "bilinear")
    assert rc == 0, err
    assert len(list((tmp_path / "t").glob("*.png"))) == 3


def test_play_temporal_matches_the_full_render(asset, path_json, tmp_path):
    """The default, --temporal (each eye's depth search seeded by its last frame), against
    --full-search: every frame close to it, the first (no last frame: coarse to fine) too (a
    textured plane: no depth edges to differ at); stereo frames too; and it changes nothing
    in focus-plane mode."""
    import imageio.v3 as iio

    def frames(folder):
        return [iio.imread(p).astype(np.float64) for p in sorted(folder.glob("frame_*.png"))]

    for extra in ([], ["--stereo"]):
        outs = {}
        for mode in ("full", "temporal"):
            folder = tmp_path / f"{mode}{len(extra)}"
            rc, out, err = run("play", asset, "--path", path_json, "--out", folder, "--size", "40x32", "--fps", "20",
                               *extra, *(["--temporal"] if mode == "temporal" else ["--full-search"]))
            assert rc == 0, err
            outs[mode] = frames(folder)
        full, fast = outs["full"], outs["temporal"]
        assert len(full) == len(fast) == 5 and fast[0].shape == (32, 80 if extra else 40, 3)
        for a, b in zip(full, fast):
            mse = np.mean((a - b) ** 2) / 255.0 ** 2
            assert 10 * np.log10(1.0 / max(mse, 1e-12)) > 40.0
    # (the frames of a plane can come out the same to the byte: that each eye's frames after the
    # first were seeded is checked in the process)
    from lfplay.cli.app import main
    from lfplay.playback.temporal import TemporalDepth

    seeded = []
    orig = TemporalDepth.render

    def counted(self, *a, **kw):
        seeded.append((id(self), self._prev is not None))
        return orig(self, *a, **kw)

    TemporalDepth.render = counted
    try:
        assert main(["play", str(asset), "--path", str(path_json), "--out", str(tmp_path / "inproc"), "--size", "20x16",
                     "--fps", "20", "--stereo", "--temporal"]) == 0
    finally:
        TemporalDepth.render = orig
    assert len(seeded) == 10 and len({e for e, _ in seeded}) == 2  # one per eye and frame, two eyes
    assert sum(p for _, p in seeded) == 8  # all but each eye's first frame had a last one
    rc, out, err = run("play", asset, "--path", path_json, "--out", tmp_path / "pt", "--size", "20x16", "--fps", "20",
                       "--focus", "plane", "--temporal")
    assert rc == 0, err
    rc, out, err = run("play", asset, "--path", path_json, "--out", tmp_path / "pf", "--size", "20x16", "--fps", "20",
                       "--focus", "plane")
    assert all(np.array_equal(a, b) for a, b in zip(frames(tmp_path / "pt"), frames(tmp_path / "pf")))


def test_eval(asset, tmp_path):
    rc, out, err = run("eval", asset, "--json", tmp_path / "r.json", "--save", tmp_path / "imgs")
    assert rc == 0, err
    assert "between" in out and "PSNR" in out
    res = json.loads((tmp_path / "r.json").read_text())
    assert res["rows"] and all(r["psnr"] > 35 for r in res["rows"])
    rc, out, err = run("eval", asset, "--focus", "plane")
    assert rc == 0 and "depth" not in out.split("\n", 2)[-1].replace("depth range", "")


def test_play_of_an_asset_without_depth_defaults_to_the_focus_plane(tmp_path, path_json):
    """No --focus on an asset without depth: the focus plane, said once on stderr (with how to
    give it depth); an explicit --focus depth is refused, naming the asset."""
    rig = load_rig(RIG)
    with AssetWriter(tmp_path / "nd.lf", rig.cameras, rig.surface, rig_spec=rig.spec) as w:
        w.add_frame(np.stack([plane_view(c, -1.0)[0] for c in rig.cameras]), None)
    rc, out, err = run("play", tmp_path / "nd.lf", "--path", path_json, "--out", tmp_path / "o", "--size", "24x24",
                       "--fps", "20")
    assert rc == 0, err
    assert err.count("has no depth: playing with the focus plane") == 1 and "--depth estimate" in err
    assert len(list((tmp_path / "o").glob("frame_*.png"))) == 5
    assert_usage_error(*run("play", tmp_path / "nd.lf", "--path", path_json, "--out", tmp_path / "o2", "--focus",
                            "depth"), "has no depth")


def test_import_transforms(tmp_path):
    rig = load_rig(RIG)
    (tmp_path / "src").mkdir()
    k = rig.cameras[0].intrinsics
    frames = []
    for i, cam in enumerate(rig.cameras):
        rgb, z = plane_view(cam, -1.0)
        write_png(tmp_path / "src" / f"f{i}.png", rgb)
        write_exr(tmp_path / "src" / f"d{i}.exr", {"Z": z})
        frames.append({"file_path": f"f{i}", "depth_file_path": f"d{i}.exr", "transform_matrix": cam.pose.matrix().tolist()})
    (tmp_path / "src" / "transforms.json").write_text(json.dumps(
        {"fl_x": k.fx, "fl_y": k.fy, "cx": k.cx, "cy": k.cy, "w": k.width, "h": k.height, "frames": frames}))
    rc, out, err = run("import", "transforms", tmp_path / "src" / "transforms.json", "--out", tmp_path / "a",
                       "--holdout", "4", "--holdout", "f0")
    assert rc == 0, err
    assert "plane fit: rms residual" in out and "surface: plane" in out and "2 held out" in out
    a = read_asset(tmp_path / "a")
    assert len(a.cameras) == 7 and len(a.references) == 2 and a.manifest["import"]["residual"] < 1e-9
    assert_usage_error(*run("import", "transforms", tmp_path / "nope.json", "--out", tmp_path / "b"), "not found")
    assert_usage_error(*run("import", "transforms", tmp_path / "src", "--out", tmp_path / "b", "--holdout", "zz"), "zz")
    assert_usage_error(*run("import", "nerf", tmp_path / "src", "--out", tmp_path / "b"), "invalid choice")
    assert not (tmp_path / "b").exists()


def test_pack(tmp_path):
    rig = load_rig(RIG)
    (tmp_path / "imgs").mkdir()
    for cam in rig.cameras:
        rgb, z = plane_view(cam, -1.0)
        write_png(tmp_path / "imgs" / f"{cam.name}.png", rgb)
        write_exr(tmp_path / "imgs" / f"{cam.name}_depth.exr", {"Z": z})
    (tmp_path / "rig.json").write_text(json.dumps(RIG))
    rc, out, err = run("pack", tmp_path / "imgs", "--rig", tmp_path / "rig.json", "--out", tmp_path / "a")
    assert rc == 0, err
    a = read_asset(tmp_path / "a")
    assert len(a.cameras) == 9 and a.depth_files is not None
    np.testing.assert_allclose(a.load_depth(0)[4], plane_view(rig.cameras[4], -1.0)[1], rtol=1e-6)
    assert_usage_error(*run("pack", tmp_path / "none", "--rig", tmp_path / "rig.json", "--out", tmp_path / "b"))


@pytest.mark.slow
def test_capture(tmp_path):
    rig = dict(RIG, nx=2, ny=1, resolution=[16, 16], position=[0, 0, 3], look_at=[0, 0, 0])
    (tmp_path / "rig.json").write_text(json.dumps(rig))
    rc, out, err = run("capture", "plane", "--rig", tmp_path / "rig.json", "--out", tmp_path / "a", "--spp", "1",
                       "--frames", "1", timeout=600)
    assert rc == 0, err
    a = read_asset(tmp_path / "a")
    assert len(a.cameras) == 2 and a.frames == 1 and a.tile == (16, 16)
    assert_usage_error(*run("capture", "nowhere", "--rig", tmp_path / "rig.json", "--out", tmp_path / "b"), "nowhere")
    assert_usage_error(*run("capture", "plane", "--rig", tmp_path / "no_rig.json", "--out", tmp_path / "b"), "no_rig.json")
    assert_usage_error(*run("capture", "plane", "--out", tmp_path / "b", "--spp", "0"), "--spp")


@pytest.mark.slow
@pytest.mark.slow
def test_demo(tmp_path):
    rc, out, err = run("demo", "--out", tmp_path / "demo", "--spp", "1", "--frames", "2", "--size", "32", timeout=900)
    assert rc == 0, err
    assert (tmp_path / "demo" / "demo.mp4").stat().st_size > 0 and "PSNR" in out


def test_internal_error_exits_1(monkeypatch, capsys):
    import lfplay.cli.app as cli

    def boom(a):
        raise RuntimeError("bug")

    p = cli.build_parser()
    for action in p._subparsers._group_actions[0].choices.values():
        if action.prog.endswith("scenes"):
            action.set_defaults(func=boom)
    monkeypatch.setattr(cli, "build_parser", lambda: p)
    capsys.readouterr()
    assert cli.main(["scenes"]) == 1
    err = capsys.readouterr().err
    assert "internal error: RuntimeError: bug" in err and "Traceback" not in err


# ------------------------------------------------------------------------- bad input
def test_bad_input_exits_2_with_one_line(asset, path_json, tmp_path):
    out = tmp_path / "o.mp4"
    assert_usage_error(*run("info", tmp_path / "missing"), "not found")
    assert_usage_error(*run("play", tmp_path / "missing", "--path", path_json, "--out", out), "not found")
    bad = tmp_path / "bad_asset"
    bad.mkdir()
    (bad / "lightfield.json").write_text("{\"format\": \"lfplay.lightfield\", \"version\": 1, ")
    assert_usage_error(*run("info", bad), "invalid JSON")
    (bad / "lightfield.json").write_text(json.dumps({"format": "lfplay.lightfield", "version": 1, "tile": {"width": -1}}))
    assert_usage_error(*run("play", bad, "--path", path_json, "--out", out), "tile")
    for size in ("12", "0x10", "axb", "10x99999"):
        assert_usage_error(*run("play", asset, "--path", path_json, "--out", out, "--size", size), "--size")
    for focus in ("sideways", "-1", "nan"):
        assert_usage_error(*run("play", asset, "--path", path_json, "--out", out, "--focus", focus), "--focus")
    assert_usage_error(*run("play", asset, "--path", path_json, "--out", out, "--resample", "cubic"), "--resample")
    assert_usage_error(*run("eval", asset, "--focus", "blur"), "--focus")
    p = tmp_path / "p.json"
    p.write_text("{\"keyframes\": [{\"t\": 0}]}")
    assert_usage_error(*run("play", asset, "--path", p, "--out", out), "keyframes[0]")
    p.write_text("not json")
    assert_usage_error(*run("play", asset, "--path", p, "--out", out), "invalid JSON")
    assert_usage_error(*run("play", asset, "--path", tmp_path / "nope.json", "--out", out), "nope.json")
    assert_usage_error(*run("play", asset, "--out", out), "--path")
    assert_usage_error(*run("play", asset, "--path", path_json, "--out", out, "--fps", "-3"), "--fps")
    assert_usage_error(*run("play", asset, "--path", path_json, "--out", out, "--stereo", "--ipd", "0"), "ipd")
    assert_usage_error(*run("play", asset, "--path", path_json, "--out", out, "--iterations", "x"), "--iterations")
    assert not out.exists()
    # depth focus asked for on an asset without depth (the default falls back to the plane:
    # test_play_of_an_asset_without_depth_defaults_to_the_focus_plane)
    nodepth = tmp_path / "nodepth"
    rig = load_rig(RIG)
    with AssetWriter(nodepth, rig.cameras, rig.surface, rig_spec=rig.spec) as w:
        w.add_frame(np.stack([plane_view(c, -1.0)[0] for c in rig.cameras]), None)
    assert_usage_error(*run("play", nodepth, "--path", path_json, "--out", out, "--focus", "depth"), "no depth")
    assert not out.exists()
