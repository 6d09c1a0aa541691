"""Golden images of playback: small renders that a change to any stage must not move.

Each case renders a 64x64 view of a small analytic light field through the public API
(``lfplay.open`` and ``Player.render`` on an asset written by ``AssetWriter``, so the 8-bit
atlas, the manifest and every default take part) and compares it with ``tests/golden/NAME.exr``
(channels "RGB" and "COV": colour and coverage; ``NAME.png`` beside it is the picture to look
at). The cases: a planar rig with the focus plane and with depth-based focusing, a sphere rig
facing in and one facing out (depth), a stereo pair, and the second frame of a temporal
sequence (depth seeded by the previous frame, as a ``Session`` renders it).

A render passes when its mean absolute colour difference is at most ``MEAN_TOL`` and at most
``MAX_FRACTION`` of its pixels differ by more than ``PIXEL_TOL`` in colour or in coverage:
loose enough for another CPU's rounding in the compiled kernels, tight enough that a shift of
every pixel by half an 8-bit step fails (``test_check_catches_a_small_shift``). A failing case
writes the render and a difference image next to the test's temporary folder.

Regenerate after a deliberate change to playback, then look at the PNGs::

    python tests/playback/test_golden_views.py --generate
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))  # tests/: analytic_assets.py, when run as a script
GOLDEN = HERE.parent / "golden"
SIZE = 64
MEAN_TOL = 5.0e-4
PIXEL_TOL = 1.0e-2
MAX_FRACTION = 0.005

CASES = ("planar_plane", "planar_depth", "sphere_in_depth", "sphere_out_depth", "stereo_left", "stereo_right",
         "temporal_depth")


def _offset(player, dx: float, dy: float, back: float):
    """A pose of the planar asset: its default pose moved in its own axes (metres)."""
    from lfplay.geometry.pose import Pose

    p = player.default_pose
    r = p.rotation
    return Pose(p.position + dx * r[:, 0] + dy * r[:, 1] + back * r[:, 2], p.orientation)


def render_all(folder: Path) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """{case: (rgb (64, 64, 3), coverage (64, 64))} rendered from assets written under ``folder``."""
    import analytic_assets

    import lfplay
    from lfplay.playback.temporal import TemporalDepth

    out = {}
    planar = lfplay.open(analytic_assets.planar_card(folder))
    pose = _offset(planar, 0.03, -0.02, 0.2)
    for focus in ("plane", "depth"):
        f = planar.render(pose, SIZE, SIZE, 40.0, focus=focus)
        out[f"planar_{focus}"] = (f.rgb, f.coverage)
    left, right = planar.render_stereo(_offset(planar, -0.01, 0.01, 0.1), ipd=0.063, width=SIZE, height=SIZE,
                                       fov_y_deg=40.0, focus="depth")
    out["stereo_left"], out["stereo_right"] = (left.rgb, left.coverage), (right.rgb, right.coverage)
    td = TemporalDepth()
    planar.render(_offset(planar, 0.0, 0.0, 0.2), SIZE, SIZE, 40.0, focus="depth", temporal=td)
    f = planar.render(_offset(planar, 0.02, 0.01, 0.18), SIZE, SIZE, 40.0, focus="depth", temporal=td)
    out["temporal_depth"] = (f.rgb, f.coverage)
    for facing, fov in (("in", 30.0), ("out", 60.0)):
        player = lfplay.open(analytic_assets.sphere(folder, facing, count=120, resolution=40))
        p = player.default_pose
        f = player.render(p, SIZE, SIZE, fov, focus="depth")
        out[f"sphere_{facing}_depth"] = (f.rgb, f.coverage)
    return out


def load(name: str) -> tuple[np.ndarray, np.ndarray]:
    from lfplay.asset.images import read_exr

    p = GOLDEN / f"{name}.exr"
    return read_exr(p, "RGB"), read_exr(p, "COV")


def check(rgb: np.ndarray, cov: np.ndarray, ref_rgb: np.ndarray, ref_cov: np.ndarray) -> dict:
    """Statistics of a render against its golden image; ``ok`` is False when it leaves the tolerance."""
    d = np.abs(np.asarray(rgb, np.float64) - ref_rgb)
    dc = np.abs(np.asarray(cov, np.float64) - ref_cov)
    bad = (d.max(-1) > PIXEL_TOL) | (dc > PIXEL_TOL)
    mean = float(d.mean())
    frac = float(bad.mean())
    return {"mean": mean, "fraction": frac, "diff": d.max(-1), "ok": mean <= MEAN_TOL and frac <= MAX_FRACTION}


@pytest.fixture(scope="module")
def renders(tmp_path_factory):
    return render_all(tmp_path_factory.mktemp("golden-assets"))


@pytest.mark.parametrize("name", CASES)
def test_render_matches_its_golden_image(name, renders, tmp_path):
    ref_rgb, ref_cov = load(name)
    rgb, cov = renders[name]
    assert rgb.shape == ref_rgb.shape == (SIZE, SIZE, 3) and cov.shape == ref_cov.shape == (SIZE, SIZE)
    assert np.isfinite(rgb).all()
    st = check(rgb, cov, ref_rgb, ref_cov)
    if not st["ok"]:  # leave the evidence where a person can look at it
        from lfplay.asset.images import write_png

        write_png(tmp_path / f"{name}_render.png", np.clip(rgb, 0, 1).astype(np.float32))
        write_png(tmp_path / f"{name}_diff.png", np.repeat(np.clip(st["diff"] * 10.0, 0, 1)[..., None], 3, -1)
                  .astype(np.float32))
    assert st["ok"], (f"{name}: mean |diff| {st['mean']:.2e} (at most {MEAN_TOL}), {st['fraction']:.2%} of pixels "
                      f"off by more than {PIXEL_TOL} (at most {MAX_FRACTION:.1%}); images in {tmp_path}; regenerate "
                      "with 'python tests/playback/test_golden_views.py --generate' if the change is meant")


def test_golden_images_are_pictures():
    """Every golden image shows something: a textured view, mostly covered, no NaN."""
    for name in CASES:
        rgb, cov = load(name)
        assert np.isfinite(rgb).all() and rgb.std() > 0.02, name
        assert (cov > 0).mean() > 0.9, name


def test_stereo_eyes_differ_by_parallax():
    (lrgb, _), (rrgb, _) = load("stereo_left"), load("stereo_right")
    assert np.abs(lrgb - rrgb).mean() > 1e-3


def test_check_catches_a_small_shift(renders):
    """Half an 8-bit step on every pixel leaves the tolerance; the render itself does not."""
    rgb, cov = renders["planar_depth"]
    ref_rgb, ref_cov = load("planar_depth")
    assert check(rgb, cov, ref_rgb, ref_cov)["ok"]
    assert not check(rgb + 0.5 / 255.0, cov, ref_rgb, ref_cov)["ok"]
    assert not check(rgb, np.where(np.arange(SIZE)[:, None] < 4, 0.5, cov), ref_rgb, ref_cov)["ok"]


def generate() -> None:
    import tempfile

    from lfplay.asset.images import write_exr, write_png

    GOLDEN.mkdir(exist_ok=True)
    with tempfile.TemporaryDirectory() as tmp:
        for name, (rgb, cov) in render_all(Path(tmp)).items():
            write_exr(GOLDEN / f"{name}.exr", {"RGB": rgb.astype(np.float32), "COV": cov.astype(np.float32)})
            write_png(GOLDEN / f"{name}.png", np.clip(rgb, 0, 1).astype(np.float32))
            print(f"{name}: mean {rgb.mean():.3f}, covered {(cov > 0).mean():.3f}")


if __name__ == "__main__":
    if "--generate" not in sys.argv[1:]:
        sys.exit(__doc__)
    generate()
