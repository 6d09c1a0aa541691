"""De-ringing of the depth-mode Catmull-Rom sample (kernels/sampling.py): no dark ring round
a sub-pixel light far brighter than 1.0, no bright halo round a dark dot, the Warp fetch as its
NumPy twin, and the plain Catmull-Rom sample to the bit where the clamp does not trigger."""

from __future__ import annotations

import numpy as np
import pytest

import lfplay.reference.common as ref_common
import lfplay.reference.planar as reference
from lfplay.geometry.camera import Camera, Intrinsics
from lfplay.geometry.pose import Pose
from lfplay.geometry.rig import load_rig
from lfplay.kernels.sampling import CLIPPED, fetch_bicubic_dering
from lfplay.kernels.sampling import Tiles, fetch_bicubic
from lfplay.playback.planar import PlanarState
from lfplay.playback.state import search_for_iterations, upload_colour, warp

wp = warp()

RIG = {"kind": "planar", "nx": 5, "ny": 5, "spacing": [0.08, 0.08], "resolution": [48, 48], "fov_y_deg": 40.0,
       "position": [0, 0, 2], "look_at": [0, 0, 0]}
K = Intrinsics.from_fov(48, 48, 30.0)  # a little zoomed in: the view upsamples the captures
POSE = Pose.look_at((0.04, -0.03, 2.0), (0.04, -0.03, 0.0))  # between cameras: several blend
SEARCH = search_for_iterations(1.5, 2.5, 16)
BG = 0.05  # the dark plane's colour (plus a faint texture)
# light centres on the plane z = 0 (scene units); each a disc of radius LIGHT_R, far under a texel
LIGHTS = np.array([[-0.15, 0.1], [0.05, -0.02], [0.2, 0.18], [-0.05, -0.2]])
LIGHT_R = 0.006


def _plane(cam: Camera, level: float, base: float):
    """rgb, z-depth of the plane z = 0: colour ``base`` plus a faint texture, and the discs of
    LIGHTS at colour ``level``, 4x4 supersampled (a light covers part of a texel)."""
    k, ss = cam.intrinsics, 4
    big = Camera(cam.pose, k.scaled(k.width * ss, k.height * ss))
    o, d = big.rays()
    t = -o[..., 2] / d[..., 2]
    p = o + d * t[..., None]
    col = base + 0.01 * np.sin(40.0 * p[..., :1]) * np.ones(3)
    lit = np.zeros(p.shape[:-1], bool)
    for c in LIGHTS:
        lit |= np.hypot(p[..., 0] - c[0], p[..., 1] - c[1]) < LIGHT_R
    col = np.where(lit[..., None], level, col)
    col = col.reshape(k.height, ss, k.width, ss, 3).mean(axis=(1, 3))
    o, d = cam.rays()
    z = (-o[..., 2] / d[..., 2]) * (d @ cam.pose.forward)
    return col.astype(np.float32), z.astype(np.float32)


def _render(level, base):
    rig = load_rig(RIG)
    cols, deps = zip(*[_plane(c, level, base) for c in rig.cameras])
    colour, depth = np.stack(cols), np.stack(deps)
    st = PlanarState(rig.surface, rig.cameras, colour, depth)
    rgb, _, cov = st.render(POSE, K, focus="depth", alpha=0.12, s=4.0, search=SEARCH)
    return rig, colour, depth, rgb, cov


def _near_lights(k: Intrinsics, px: float):
    """Pixels of the view within px pixels of a light's centre."""
    cam = Camera(POSE, k)
    o, d = cam.rays()
    t = -o[..., 2] / d[..., 2]
    p = o + d * t[..., None]
    f = k.fx / 2.0  # pixels per scene unit on the plane (the view is 2 units away)
    dist = np.min([np.hypot(p[..., 0] - c[0], p[..., 1] - c[1]) for c in LIGHTS], axis=0) * f
    return dist < px


def test_no_dark_ring_round_a_sub_pixel_light(monkeypatch):
    """Lights of radiance 50 on a plane of 0.05: every pixel round them stays at the background
    or above (plain Catmull-Rom's lobes would take the ring a few times the background below
    0), and the lights stay lit. Warp as the NumPy twin."""
    rig, colour, depth, rgb, cov = _render(50.0, BG)
    assert (cov == 1.0).all()
    ring = _near_lights(K, 5.0) & ~_near_lights(K, 0.5)
    assert rgb[ring].min() >= BG - 0.015, rgb[ring].min()
    assert rgb[_near_lights(K, 0.5)].max() == 1.0
    # what the fix is for: the same blend with plain Catmull-Rom rings (NumPy twin, undone)
    ref = reference.render(rig.surface, rig.cameras, colour, depth, POSE, K, focus="depth", alpha=0.12, s=4.0,
                           search=SEARCH)[0]
    assert np.abs(np.clip(ref, 0, 1) - rgb).max() < 1e-3
    monkeypatch.setattr(ref_common, "bicubic_dering", ref_common.bicubic)
    ringing = reference.render(rig.surface, rig.cameras, colour, depth, POSE, K, focus="depth", alpha=0.12, s=4.0,
                               search=SEARCH)[0]
    assert ringing[ring].min() < 0.2 * BG  # (the output's clip at 0 hides how far below)


def test_no_bright_halo_round_a_dark_dot():
    """Dark dots (0.0) on a bright plane (0.8, no texel clipped: the clamp alone): no pixel
    brighter than the plane's brightest texel."""
    rig, colour, depth, rgb, cov = _render(0.0, 0.8)
    assert rgb.max() <= 0.81 + 1e-4, rgb.max()
    assert rgb[_near_lights(K, 0.5)].min() < 0.75  # the dots are still there


@wp.kernel
def _fetch(img: Tiles, uv: wp.array(dtype=wp.vec2), out: wp.array(dtype=wp.vec3), plain: wp.array(dtype=wp.vec3)):
    i = wp.tid()
    out[i] = fetch_bicubic_dering(img, 0, uv[i][0], uv[i][1])
    plain[i] = fetch_bicubic(img, 0, uv[i][0], uv[i][1])


def _launch(img, u, v):
    n = len(u)
    out = wp.zeros(n, dtype=wp.vec3, device="cpu")
    plain = wp.zeros(n, dtype=wp.vec3, device="cpu")
    wp.launch(_fetch, dim=n, inputs=[upload_colour(img[None].astype(np.float32), "cpu"),
                                     wp.array(np.stack([u, v], 1).astype(np.float32), dtype=wp.vec2, device="cpu")],
                                     outputs=[out, plain], device="cpu")
    return out.numpy(), plain.numpy()


@pytest.mark.parametrize("case", ["lights", "smooth"])
def test_dering_fetch_matches_numpy(case):
    """Warp's ``fetch_bicubic_dering`` against ``bicubic_dering``: a dark tile with clipped
    lights and hard edges (the clamp and the steepening trigger), and a smooth texture (the clamp
    only at its peaks, by a hair; elsewhere the plain Catmull-Rom sample, to the bit in Warp). Border
    texels clamped alike."""
    rng = np.random.default_rng(5)
    h, w = 20, 20
    if case == "lights":
        img = rng.uniform(0.0, 0.1, (h, w, 3))
        idx = rng.integers(0, h * w, 40)
        img.reshape(-1, 3)[idx] = 1.0
        img[5:9, 12:16] = (1.0, 0.8, 0.3)
    else:
        yy, xx = np.mgrid[0:h, 0:w]
        img = 0.5 + 0.2 * np.stack([np.sin(0.3 * xx), np.cos(0.25 * yy), np.sin(0.2 * (xx + yy))], -1)
    n = 2000
    u, v = rng.uniform(-1.0, w + 1.0, n), rng.uniform(-1.0, h + 1.0, n)
    got, plain = _launch(img, u, v)
    img32 = img.astype(np.float32).astype(np.float64)
    want = ref_common.bicubic_dering(img32, u, v)
    assert np.abs(got - want).max() < 1e-5
    lo, hi = img32.min(), img32.max()
    assert want.min() >= lo - 1e-12 and want.max() <= hi + 1e-12
    # where plain Catmull-Rom stays inside its 4x4 texels' range and none is clipped, the
    # de-ringed sample is the plain one, to the bit in Warp
    cr = ref_common.bicubic(img32, u, v)
    inside = np.all((want == cr), axis=1)
    if case == "smooth":
        assert img32.max() < CLIPPED and inside.mean() > 0.5
        assert np.abs(want - cr).max() < 0.01  # at a smooth peak the clamp takes off a hair
    else:
        assert np.abs(want - cr).max() > 0.02  # it does trigger here
    # (a float32 Catmull-Rom within rounding of its range, e.g. of a flat border, is clamped by
    # that rounding)
    assert (got[inside] == plain[inside]).all(axis=1).mean() > 0.95
    assert np.abs(got[inside] - plain[inside]).max() < 1e-6
