"""The ``device`` choice: names, errors, and the same kernels on a GPU against the CPU.

The CUDA comparison runs where Warp finds a CUDA device and skips with the reason elsewhere.
"""

from __future__ import annotations

import numpy as np
import pytest
import synthetic

import lfplay
import lfplay.device as D
from lfplay.cli.app import main
from lfplay.errors import Error
from lfplay.geometry.camera import Camera, Intrinsics
from lfplay.geometry.pose import Pose
from lfplay.geometry.rig import load_rig
from lfplay.playback.planar import PlanarState
from lfplay.playback.state import search_for_iterations

RIG = {"kind": "planar", "nx": 5, "ny": 5, "spacing": [0.1, 0.1], "resolution": [48, 48], "fov_y_deg": 40.0,
       "position": [0, 0, 2], "look_at": [0, 0, 0]}
HAS_CUDA = D.cuda_count() > 0
needs_cuda = pytest.mark.skipif(not HAS_CUDA, reason="no CUDA device: Warp finds no GPU or CUDA driver on this "
                                "machine (the CUDA-vs-CPU comparison runs where one exists; see benchmarks/gpu_check.py)")


def test_names_resolve():
    assert D.resolve(None) == "cpu"
    assert D.resolve("cpu") == "cpu"
    assert D.resolve(" CPU ") == "cpu"
    assert D.resolve("auto") == ("cuda:0" if HAS_CUDA else "cpu")
    if HAS_CUDA:
        assert D.resolve("cuda") == "cuda:0"
        assert D.resolve("cuda:0") == "cuda:0"


@pytest.mark.parametrize("bad", ["gpu", "cuda:", "cuda:x", "cuda:-1", "cpu:0", "", 0, 3.5])
def test_unknown_names_are_errors_that_name_the_value(bad):
    with pytest.raises(Error, match="device: expected one of cpu, cuda, cuda:N, auto"):
        D.resolve(bad)


def test_cuda_without_a_gpu_or_past_the_last_one():
    n = D.cuda_count()
    with pytest.raises(Error, match=f"cuda:{n}"):
        D.resolve(f"cuda:{n}")
    if n == 0:
        with pytest.raises(Error, match="no CUDA device"):
            D.resolve("cuda")


@pytest.fixture(scope="module")
def small_asset(tmp_path_factory):
    """A 5x5 analytic light field (plane + card), written as a PNG asset (no path tracer)."""
    from lfplay.asset.writer import AssetWriter

    rig = load_rig(RIG)
    colour, depth = synthetic.capture(rig)
    out = tmp_path_factory.mktemp("dev") / "small.lf"
    with AssetWriter(out, rig.cameras, rig.surface, rig_spec=rig.spec, fps=24.0) as w:
        w.add_frame(colour, depth)
    return out


def test_open_checks_the_device_before_reading(tmp_path):
    with pytest.raises(Error, match="device: expected"):
        lfplay.open(tmp_path / "missing.lf", device="tpu")


def test_open_on_cpu_renders(small_asset):
    p = lfplay.open(small_asset, device="cpu")
    assert p.device == "cpu"
    f = p.render(Pose.look_at((0.05, 0.02, 2.3), (0, 0, 0)), 24, 24, 30.0)
    assert f.rgb.shape == (24, 24, 3) and np.isfinite(f.rgb).all() and f.coverage.mean() > 0.9
    p.close()


@pytest.mark.parametrize("cmd", [
    ["play", "{asset}", "--path", "{asset}/none.json", "--out", "{tmp}/o"],
    ["eval", "{asset}"],
    ["capture", "plane", "--out", "{tmp}/c.lf"],
    ["demo", "--out", "{tmp}/demo"],
    ["view", "{asset}", "--port", "0"],
])
@pytest.mark.parametrize("device", ["gpu", "cuda:x"] + ([] if HAS_CUDA else ["cuda"]))
def test_cli_device_errors_exit_2_before_any_work(cmd, device, small_asset, tmp_path, capsys):
    args = [c.format(asset=small_asset, tmp=tmp_path) for c in cmd] + ["--device", device]
    assert main(args) == 2
    err = capsys.readouterr().err
    assert "--device" in err and repr(device) in err and "Traceback" not in err
    assert not (tmp_path / "o").exists() and not (tmp_path / "c.lf").exists() and not (tmp_path / "demo").exists()


# ------------------------------------------------------------------------ CUDA against CPU
@needs_cuda
@pytest.mark.parametrize("eight", [False, True], ids=["float-tiles", "8-bit-atlas"])
@pytest.mark.parametrize("mode", ["plane", "depth", "refocus"])
def test_planar_kernels_cuda_match_cpu(mode, eight):
    rig = load_rig(RIG)
    colour, depth = synthetic.capture(rig)
    if eight:  # a video frame's atlas as decoded, copied to the GPU as it is
        from lfplay.asset.images import ColourAtlas, pack_atlas

        q = np.round(np.clip(colour, 0, 1) * 255).astype(np.uint8)
        colour = ColourAtlas(pack_atlas(q, 4), len(q), 4, q.shape[1], q.shape[2])
    cpu = PlanarState(rig.surface, rig.cameras, colour, depth, device="cpu")
    gpu = PlanarState(rig.surface, rig.cameras, colour, depth, device="cuda:0")
    k = Intrinsics.from_fov(64, 64, 30.0)
    pose = Pose.look_at((0.07, -0.03, 2.4), (0, 0, 0))
    kw = dict(focus=2.0, alpha=1.5 * cpu.spacing, s=4.0)
    if mode == "depth":
        kw = dict(focus="depth", alpha=1.5 * cpu.spacing, s=4.0, search=search_for_iterations(0.9, 2.1, 16))
    if mode == "refocus":  # on the rig plane with the cameras' orientation and intrinsics
        cam = rig.cameras[12]
        pose, k = Pose(cam.pose.position + 0.03 * rig.surface.u_axis, cam.pose.orientation), cam.intrinsics
        assert cpu._refocus_shifts(pose, k, 2.0, kw["alpha"], 4.0) is not None
    a = cpu.render(pose, k, **kw)
    b = gpu.render(pose, k, **kw)
    # the same float32 arithmetic; fused multiply-adds on the GPU move the last bits, and a
    # near-tie in the depth search may flip at a few edge pixels
    diff = np.abs(a[0] - b[0]).max(-1)
    assert (diff > 1e-3).mean() <= 0.005, f"{mode}: {(diff > 1e-3).mean():.4f} of pixels differ by > 1e-3"
    np.testing.assert_allclose(a[2], b[2], atol=1e-4)


@needs_cuda
def test_player_and_path_tracer_cuda_match_cpu(small_asset):
    from lfplay.capture import scenes

    pc, pg = lfplay.open(small_asset, device="cpu"), lfplay.open(small_asset, device="cuda")
    pose = Pose.look_at((0.05, 0.02, 2.3), (0, 0, 0))
    a, b = pc.render(pose, 48, 48, 30.0), pg.render(pose, 48, 48, 30.0)
    assert (np.abs(a.rgb - b.rgb).max(-1) > 1e-3).mean() <= 0.005
    cam = Camera(Pose.look_at((0.1, 0.1, 2.0), (0, 0, 0)), Intrinsics.from_fov(32, 32, 40.0))
    ca, da = scenes.render("occlusion", cam, spp=4, device="cpu")
    cg, dg = scenes.render("occlusion", cam, spp=4, device="cuda")
    # the same seeds give the same paths: equal up to float rounding (a few paths may diverge)
    assert np.median(np.abs(ca - cg)) < 1e-3
    np.testing.assert_allclose(np.where(np.isfinite(da), da, 0), np.where(np.isfinite(dg), dg, 0), rtol=1e-3, atol=1e-4)
