"""Golden images of the path tracer, in the style of Mitsuba's render tests.

For each built-in scene, ``golden/SCENE.exr`` stores, at 64x64, the mean of K independent
renders of one view (channel "RGB") and the per-pixel variance of a single render at
``SPP`` samples (channels "VAR.R", "VAR.G", "VAR.B"). A test renders the view once more with a seed
none of the K used and checks that it lies in the statistical band: per-pixel z-scores
against the stored mean and variance, with a bound on how many may be large and on the mean
bias. A shading change that moves the image by a few percent leaves the band; noise does not.

Regenerate (after a deliberate change to the tracer or a scene), then look at the PNGs::

    python tests/capture/golden.py --generate
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

GOLDEN = Path(__file__).resolve().parent / "golden"
SIZE = 64
SPP = 16
K = 12  # renders averaged into the reference (seeds 0 .. K-1)
TEST_SEED = 1000
# the noise floor of an 8-bit-like quantity: keeps pixels that never vary (sky, flat light) from z = x / 0
VAR_FLOOR = (0.5 / 255.0) ** 2
Z_LARGE = 4.0
MAX_LARGE_FRACTION = 0.01  # of pixels with |z| > Z_LARGE (about 6e-5 for Gaussian noise)
MAX_MEAN_Z = 0.2  # |mean z| over the image: a bias of a fifth of the noise level fails


def cases():
    """(scene name, frame) for every built-in scene (the animated one mid-sequence)."""
    from lfplay.capture import scenes

    out = []
    for name in scenes.names():
        sc = scenes.get(name)
        out.append((name, sc.frames // 2))
    return out


def camera(name: str):
    """The view of a scene's golden image: its suggested rig's middle camera at 64x64."""
    from lfplay.capture import scenes
    from lfplay.geometry.camera import Camera
    from lfplay.geometry.rig import load_rig

    rig = load_rig(scenes.get(name).suggested_rig)
    cam = rig.cameras[len(rig.cameras) // 2]
    return Camera(cam.pose, cam.intrinsics.scaled(SIZE, SIZE), cam.name)


def render(name: str, frame: int, seed: int) -> np.ndarray:
    from lfplay.capture import scenes

    rgb, _ = scenes.render(name, camera(name), spp=SPP, frame=frame, seed=seed)
    return rgb.astype(np.float64)


def load(name: str) -> tuple[np.ndarray, np.ndarray]:
    from lfplay.asset.images import read_exr

    p = GOLDEN / f"{name}.exr"
    mean = read_exr(p, "RGB").astype(np.float64)
    var = read_exr(p, "VAR").astype(np.float64)
    return mean, var


def check(img: np.ndarray, mean: np.ndarray, var: np.ndarray) -> dict:
    """Statistics of ``img`` against the band; ``ok`` is False when it leaves it."""
    # img and the K-render mean are independent: Var(img - mean) = var (1 + 1 / K)
    z = (img - mean) / np.sqrt(np.maximum(var, VAR_FLOOR) * (1.0 + 1.0 / K))
    large = float(np.mean(np.abs(z) > Z_LARGE))
    mz = float(np.mean(z))
    return {"large_fraction": large, "mean_z": mz, "max_abs_z": float(np.abs(z).max()),
            "ok": large <= MAX_LARGE_FRACTION and abs(mz) <= MAX_MEAN_Z, "z": z}


def generate() -> None:
    from lfplay.asset.images import write_exr, write_png

    GOLDEN.mkdir(exist_ok=True)
    for name, frame in cases():
        imgs = np.stack([render(name, frame, s) for s in range(K)])
        mean, var = imgs.mean(0), imgs.var(0, ddof=1)
        write_exr(GOLDEN / f"{name}.exr", {"RGB": mean.astype(np.float32), "VAR": var.astype(np.float32)})
        write_png(GOLDEN / f"{name}.png", np.clip(mean, 0, 1).astype(np.float32))
        st = check(render(name, frame, TEST_SEED), mean, var)
        print(f"{name}: frame {frame}, mean {mean.mean():.3f}, noise sd {np.sqrt(var).mean():.4f}, "
              f"test render: {st['large_fraction']:.4f} large, mean z {st['mean_z']:+.3f}")


if __name__ == "__main__":
    if "--generate" not in sys.argv[1:]:
        sys.exit(__doc__)
    generate()
