"""Smoke test of the benchmark suite's building blocks (no timings asserted)."""

import sys
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from benchmarks import common as C  # noqa: E402
from benchmarks import refocus as R  # noqa: E402


def test_pareto_front_toy():
    rows = [{"ms": 1.0, "psnr": 20.0}, {"ms": 2.0, "psnr": 25.0}, {"ms": 3.0, "psnr": 24.0},
            {"ms": 2.0, "psnr": 22.0}, {"ms": 5.0, "psnr": 30.0}, {"ms": None, "psnr": 40.0}, {"ms": 1.0, "psnr": 19.0}]
    front = C.pareto_front(rows)
    assert [(r["ms"], r["psnr"]) for r in front] == [(1.0, 20.0), (2.0, 25.0), (5.0, 30.0)]
    assert C.pareto_front([]) == []


def test_psnr_ssim_helpers():
    rng = np.random.default_rng(0)
    a = rng.random((32, 32, 3)).astype(np.float32)
    assert C.psnr(a, a) == 100.0
    assert C.ssim(a, a) == pytest.approx(1.0, abs=1e-9)
    b = np.clip(a + 0.1, 0, 1)
    mse = np.mean((a.astype(np.float64) - b) ** 2)
    assert C.psnr(a, b) == pytest.approx(10 * np.log10(1 / mse), rel=1e-9)
    assert C.ssim(a, b) < 1.0


def test_shift_and_sum_matches_brute_force():
    rng = np.random.default_rng(1)
    views = rng.random((3, 3, 9, 11, 3))
    d = 0.37
    got = R.shift_and_sum(views, d)
    want = np.zeros((9, 11, 3))
    for r in range(3):
        for c in range(3):
            for y in range(9):
                for x in range(11):
                    sx = min(max(x - d * (c - 1), 0), 10)
                    sy = min(max(y - d * (r - 1), 0), 8)
                    x0, y0 = int(np.floor(sx)), int(np.floor(sy))
                    x1, y1 = min(x0 + 1, 10), min(y0 + 1, 8)
                    fx, fy = sx - x0, sy - y0
                    v = views[r, c]
                    want[y, x] += ((v[y0, x0] * (1 - fx) + v[y0, x1] * fx) * (1 - fy)
                                   + (v[y1, x0] * (1 - fx) + v[y1, x1] * fx) * fy)
    np.testing.assert_allclose(got, want / 9, atol=1e-12)
    # zero disparity: the plain mean of the views
    np.testing.assert_allclose(R.shift_and_sum(views, 0.0), views.mean(axis=(0, 1)), atol=1e-12)


def test_gather_floor_reads_the_render_texels():
    from benchmarks.floor import Floor, reference_texels, run_texture_control
    from benchmarks.suite import synthetic_state
    from lfplay.geometry.camera import Intrinsics
    from lfplay.geometry.pose import Pose

    st, rig = synthetic_state(4, 3, spacing=0.05, tile=16)
    srf = rig.surface
    pose = Pose(srf.origin + 0.2 * srf.normal + 0.013 * srf.u_axis, Pose.look_at((0, 0, 3), (0, 0, 0)).orientation)
    k = Intrinsics.from_fov(12, 10, 25.0)
    alpha = 1.3 * st.spacing
    fl = Floor(st, pose, k, focus=3.0, alpha=alpha, s=1.0, maxk=2)  # grows maxk as needed
    count, tex = fl.texel_indices
    want = reference_texels(st, pose, k, focus=3.0, alpha=alpha)
    same = 0
    for p, ref in enumerate(want):
        i, j = divmod(p, k.width)
        got = set(tex[i, j, : 4 * count[i, j]].tolist())
        same += got == ref
    assert count.max() >= 2 and fl.maxk > count.max()
    assert same >= 0.97 * len(want)  # float32 vs float64 at aperture and image borders
    # the floor reads those texels: its output is their sum
    colour = st.colour_tiles().reshape(-1, 3)
    out = fl.run().numpy()
    for i in range(k.height):
        for j in range(k.width):
            np.testing.assert_allclose(out[i, j], colour[tex[i, j, : 4 * count[i, j]]].sum(axis=0), rtol=1e-5, atol=1e-5)
    ctrl = run_texture_control(st, pose, k, focus=3.0, cam=0).numpy()
    assert ctrl.shape == (10, 12, 3) and np.isfinite(ctrl).all()


def test_machine_info_names_the_machine():
    m = C.machine_info()
    assert m["cpu"] and m["nproc"] >= 1


@pytest.mark.parametrize("twin", ["texture_control", "focus_plane"])
def test_c_twins_render_the_warp_kernels_frames(twin):
    """The C twins (benchmarks/c_twin) do the Warp kernels' work: the same pixels to rounding
    (skipped where the machine has no C compiler)."""
    from benchmarks.c_twin import load
    from benchmarks.c_twin.twins import focus_plane_twin, texture_control_twin
    from benchmarks.floor import run_texture_control
    from benchmarks.suite import synthetic_state
    from lfplay.geometry.camera import Intrinsics
    from lfplay.geometry.pose import Pose
    from lfplay.playback.planar import FOCUS_SPAN

    lib = load(twin)
    if isinstance(lib, str):
        pytest.skip(lib)
    st, rig = synthetic_state(5, 4, spacing=0.05, tile=16)
    srf = rig.surface
    pose = Pose(srf.origin + 0.2 * srf.normal + 0.013 * srf.u_axis, Pose.look_at((0, 0, 3), (0, 0, 0)).orientation)
    k = Intrinsics.from_fov(FOCUS_SPAN + 13, 21, 25.0)
    if twin == "texture_control":
        call, out = texture_control_twin(st, pose, k, focus=3.0, cam=7, threads=2)
        call()
        want = run_texture_control(st, pose, k, focus=3.0, cam=7).numpy()
        np.testing.assert_allclose(out, want, atol=1e-5)
        return
    alpha = 1.3 * st.spacing
    call, out = focus_plane_twin(st, pose, k, focus=3.0, alpha=alpha, s=4.0, span=FOCUS_SPAN, threads=2)
    missed = call()
    st.extend = False
    rgb, _, cov = st.render(pose, k, focus=3.0, alpha=alpha, s=4.0)
    assert missed == 0 and (cov > 0).mean() > 0.3
    np.testing.assert_allclose(out, rgb, atol=1e-4)


def test_startup_commands_parse_with_the_cli(tmp_path):
    """The start-up benchmark's command lines are ones the CLI accepts (a renamed flag would
    fail the benchmark only when it runs), and its children cache bytecode in the bench cache."""
    from benchmarks import startup
    from lfplay.cli.parser import build_parser

    cmds = startup.commands(tmp_path / "anim", tmp_path / "static", tmp_path / "work")
    assert {"numpy", "warp", "help", "play_help", "info", "play", "play_full", "eval"} <= set(cmds)
    parser = build_parser()
    for name in ("info", "info_static", "play", "play_full", "eval"):
        argv = cmds[name]
        assert argv[1:3] == ["-m", "lfplay.cli"], name
        args = parser.parse_args(argv[3:])
        assert callable(args.func), name
    assert "--full-search" in cmds["play_full"] and "--full-search" not in cmds["play"]
    assert (tmp_path / "work" / "one_pose.json").is_file()
    (tmp_path / "wc" / "1.20.1" / "wp_lfplay.kernels.fill_0123abc").mkdir(parents=True)
    (tmp_path / "wc" / "1.20.1" / "wp_lfplay.kernels.fill_0123abc" / "x.o").write_bytes(b"")
    assert startup._entries(tmp_path / "wc") == {"1.20.1/wp_lfplay.kernels.fill_0123abc"}
    assert startup._entries(tmp_path / "wc" / "1.20.1") == {"wp_lfplay.kernels.fill_0123abc"}
    env = startup._env(tmp_path / "wc", tmp_path / "cache")
    assert "PYTHONDONTWRITEBYTECODE" not in env and env["WARP_CACHE_PATH"] == str(tmp_path / "wc")
    assert env["PYTHONPYCACHEPREFIX"].startswith(str(tmp_path / "cache"))
