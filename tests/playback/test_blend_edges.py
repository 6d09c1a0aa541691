"""The depth-mode blend at depth edges and on fine texture: a camera's texels that
show an occluder in front of the point weigh less (no foreground ghosting onto the background
beside it), and footprints free of occluders are sampled with Catmull-Rom (texture detail
kept). Against ground truth, against the plain bilinear blend it replaced (the NumPy
reference with its per-camera sample swapped back), and Warp against NumPy. Noise-aware
resampling: the capture's noise estimate (lfplay.playback.noise), the Player's ``resample``
option, and that "auto" picks the better filter against ground truth on a clean and on a noisy
capture of the same light field (a fixed filter loses in one of the two)."""

from __future__ import annotations

import numpy as np
import pytest

import lfplay
import lfplay.reference.common as ref_common
from lfplay.asset.writer import AssetWriter
from lfplay.errors import Error
from lfplay.kernels.sampling import Tiles, blend_sample
from lfplay.playback.state import upload_colour
import lfplay.reference.planar as reference
from lfplay.geometry.camera import Camera, Intrinsics
from lfplay.geometry.pose import Pose
from lfplay.geometry.rig import load_rig
from lfplay.playback import crossval, noise
from lfplay.playback.planar import PlanarState
from lfplay.playback.settings import RESAMPLE
from lfplay.playback.state import search_for_iterations, warp

wp = warp()

RIG = {"kind": "planar", "nx": 5, "ny": 5, "spacing": [0.08, 0.08], "resolution": [64, 64], "fov_y_deg": 40.0,
       "position": [0, 0, 2], "look_at": [0, 0, 0]}
K = Intrinsics.from_fov(64, 64, 34.0)
# on the rig plane between cameras, and behind it: every pixel blends several cameras
POSES = {"between": Pose.look_at((0.04, -0.04, 2.0), (0.04, -0.04, 0.0)),
         "behind": Pose.look_at((-0.03, 0.05, 2.4), (0.0, 0.0, 0.0))}
SEARCH = search_for_iterations(0.9, 2.1, 16)
ALPHA = 0.12  # 1.5 camera spacings, the Player's default


def _texture(p, f):
    """Fine texture (a period of a few capture pixels): where resampling shows."""
    return np.stack([0.5 + 0.35 * np.sin(f * p[..., 0]) * np.cos(0.7 * f * p[..., 1]),
                     0.5 + 0.3 * np.sin(0.8 * f * p[..., 1] + 1.0),
                     0.45 + 0.3 * np.cos(0.6 * f * (p[..., 0] + p[..., 1]))], -1)


def shoot(cam: Camera, ss: int = 1):
    """rgb, z-depth of the scene: a finely textured plane z = 0 and a bright card at z = 1
    (x in [-0.1, 0.25], y in [-0.12, 0.12]) with its own texture; colour ss x ss supersampled
    (1: at the pixel centre, as the depth: every texel's colour and depth agree), pixel-centre
    depth."""
    k = cam.intrinsics
    big = Camera(cam.pose, k.scaled(k.width * ss, k.height * ss))

    def cast(c):
        o, d = c.rays()
        t = -o[..., 2] / d[..., 2]
        t2 = (1.0 - o[..., 2]) / d[..., 2]
        p, p2 = o + d * t[..., None], o + d * t2[..., None]
        card = (p2[..., 0] > -0.1) & (p2[..., 0] < 0.25) & (np.abs(p2[..., 1]) < 0.12) & (t2 > 0)
        col = np.where(card[..., None], 0.25 + 0.7 * _texture(p2 * 1.3 + 0.4, 60.0), 0.6 * _texture(p, 60.0))
        z = np.where(card, t2, t) * (d @ c.pose.forward)
        return col, z

    col, _ = cast(big)
    col = col.reshape(k.height, ss, k.width, ss, 3).mean(axis=(1, 3))
    _, z = cast(cam)
    return col.astype(np.float32), z.astype(np.float32)


@pytest.fixture(scope="module")
def lf():
    rig = load_rig(RIG)
    cols, deps = zip(*[shoot(c) for c in rig.cameras])
    colour, depth = np.stack(cols), np.stack(deps)
    return rig, colour, depth, PlanarState(rig.surface, rig.cameras, colour, depth)


def _bilinear_sample(img, dep, u, v, z, tol, cubic=1.0):
    """A per-camera sample without the depth-edge weighting: plain bilinear, weight 1."""
    return ref_common.bilinear(img, u, v), np.ones(len(u))


def _masks(z):
    """Background pixels within 2 px of the card's silhouette (where a foreground texel falls in
    the cameras' footprints), and pixels 3 px or more from any depth edge (texture only)."""
    card = z < 1.5
    grow = card.copy()
    far = card.copy()
    for _ in range(2):
        grow = grow | np.roll(grow, 1, 0) | np.roll(grow, -1, 0) | np.roll(grow, 1, 1) | np.roll(grow, -1, 1)
    band = grow & ~card
    edge = card != np.roll(card, 1, 0)
    edge |= card != np.roll(card, 1, 1)
    for _ in range(3):
        edge = edge | np.roll(edge, 1, 0) | np.roll(edge, -1, 0) | np.roll(edge, 1, 1) | np.roll(edge, -1, 1)
    inner = ~edge
    inner[:3], inner[-3:], inner[:, :3], inner[:, -3:] = False, False, False, False
    return band, inner


def _mse(a, b, m):
    return float(((np.asarray(a, np.float64) - b) ** 2).mean(axis=-1)[m].mean())


@pytest.mark.parametrize("name", sorted(POSES))
def test_blend_keeps_the_texture_sharp_and_matches_numpy(lf, name, monkeypatch):
    rig, colour, depth, st = lf
    pose = POSES[name]
    gt, gz = shoot(Camera(pose, K))
    band, inner = _masks(gz)
    assert band.sum() > 50 and inner.mean() > 0.5
    warp_rgb, warp_t, cov = st.render(pose, K, focus="depth", alpha=ALPHA, s=4.0, search=SEARCH)
    new = reference.render(rig.surface, rig.cameras, colour, depth, pose, K, focus="depth", alpha=ALPHA, s=4.0,
                           search=SEARCH)
    monkeypatch.setattr(ref_common, "blend_sample", _bilinear_sample)
    old = reference.render(rig.surface, rig.cameras, colour, depth, pose, K, focus="depth", alpha=ALPHA, s=4.0,
                           search=SEARCH)
    assert (cov == 1.0).mean() > 0.99
    # Warp and NumPy agree (float32 against float64; a few search near-ties at the edges)
    d = np.abs(warp_rgb - new[0]).max(axis=-1)
    assert (d > 2e-4).mean() <= 0.005, (d > 2e-4).mean()
    # away from edges: Catmull-Rom keeps the fine texture that bilinear blurs
    i_new, i_old = _mse(new[0], gt, inner), _mse(old[0], gt, inner)
    assert i_new < 0.3 * i_old, (i_new, i_old)
    # beside the card, where the depth was found: no worse for the occluder in the footprints
    _, dr = Camera(pose, K).rays()
    right = band & (np.abs(new[1] - gz / (dr @ pose.forward)) < 0.05 * gz)
    assert right.sum() > 0.5 * band.sum()
    e_new, e_old = _mse(new[0], gt, right), _mse(old[0], gt, right)
    assert e_new < 0.7 * e_old, (e_new, e_old)


@wp.kernel
def _sample(img: Tiles, dep: wp.array3d(dtype=float), uvz: wp.array(dtype=wp.vec3), tol: float,
            out: wp.array(dtype=wp.vec4)):
    i = wp.tid()
    out[i] = blend_sample(img, dep, 0, uvz[i], tol, 1.0)


def test_occluder_texels_do_not_bleed_into_the_sample(rng):
    """One tile: a background at depth 4 and an occluder at depth 1 over its left half. Points
    on the background just right of the occluder's edge (the nearest texel background, the
    footprint straddling the edge): the sample is the background's colour, where plain
    bilinear mixes in up to half the occluder's; points clear of the edge: Catmull-Rom, weight
    1. Warp and the NumPy twin agree."""
    h, w = 16, 16
    img = rng.uniform(0.0, 0.3, (h, w, 3))
    dep = np.full((h, w), 4.0)
    img[:, :8] = rng.uniform(0.8, 1.0, (h, 8, 3))  # the bright occluder
    dep[:, :8] = 1.0
    n = 400
    u = rng.uniform(8.0, 8.5, n)  # nearest texel: column 8 (background); footprint: columns 7 and 8
    v = rng.uniform(2.0, 14.0, n)
    z = np.full(n, 4.0)
    tol = 0.03
    col, wt = ref_common.blend_sample(img, dep, u, v, z, tol)
    rgb = col / wt[:, None]
    bg_only = ref_common.bilinear(np.where(dep[..., None] > 2, img, np.roll(img, -1, axis=1)), u, v)
    plain = ref_common.bilinear(img, u, v)
    assert np.abs(rgb - bg_only).max() < 0.03  # the occluder's texels weigh about 2 % here
    assert np.abs(plain - bg_only).max() > 0.2  # (what plain bilinear would have given)
    # the camera itself weighs less, by the occluded part of its footprint (up to half here)
    assert ((wt > 0.5) & (wt < 1.0 - 1e-3)).all()
    # clear of the edge: Catmull-Rom, weight 1
    uc = rng.uniform(10.5, 13.5, n)
    cc, wc = ref_common.blend_sample(img, dep, uc, v, z, tol)
    assert (wc == 1.0).all() and np.allclose(cc, ref_common.bicubic_dering(img, uc, v))
    # Warp against NumPy, both cases
    uu, vv, zz = np.concatenate([u, uc]), np.concatenate([v, v]), np.concatenate([z, z])
    out = wp.zeros(2 * n, dtype=wp.vec4, device="cpu")
    wp.launch(_sample, dim=2 * n, inputs=[upload_colour(img[None], "cpu"),
                                         wp.array(dep[None].astype(np.float32), dtype=float, device="cpu"),
                                         wp.array(np.stack([uu, vv, zz], 1).astype(np.float32), dtype=wp.vec3,
                                                  device="cpu"), tol], outputs=[out], device="cpu")
    got = out.numpy()
    want_c, want_w = ref_common.blend_sample(img, dep, uu, vv, zz, tol)
    assert np.allclose(got[:, 3], want_w, atol=1e-5)
    assert np.allclose(got[:, :3], want_c, atol=1e-5)



def test_estimate_recovers_white_noise_and_ignores_sky(rng):
    # a smooth ramp plus white noise of known deviation: the estimate finds the noise, not the ramp
    h, w = 96, 96
    yy, xx = np.mgrid[0:h, 0:w] / 96.0
    ramp = (0.2 + 0.3 * xx + 0.2 * yy + 0.1 * xx * yy)[..., None].repeat(3, -1)
    assert noise.estimate_sigma(ramp[None]) < 1e-3
    for sigma in (0.01, 0.05):
        # equal noise in r, g, b: the luminance's deviation is sigma x |LUMA|
        n = rng.normal(0.0, sigma, (4, h, w, 1)).repeat(3, -1)
        est = noise.estimate_sigma(ramp[None] + n)
        assert abs(est - sigma) < 0.1 * sigma, (est, sigma)
    # texels without a surface do not count: a noisy sky (2/3 of the tile) over a clean ground
    # reads as clean
    img = ramp.copy()
    img[: 2 * h // 3] += rng.normal(0.0, 0.2, (2 * h // 3, w, 1))
    dep = np.ones((h, w), np.float32)
    dep[: 2 * h // 3] = 1e10  # Cycles' world background
    assert noise.estimate_sigma(img[None], dep[None]) < 1e-3
    assert noise.estimate_sigma(img[None]) > 0.05


def test_cubic_weight_ramp():
    assert noise.cubic_weight(0.0) == 1.0 and noise.cubic_weight(noise.SIGMA_CUBIC) == 1.0
    assert noise.cubic_weight(noise.SIGMA_LINEAR) == 0.0 and noise.cubic_weight(1.0) == 0.0
    mid = 0.5 * (noise.SIGMA_CUBIC + noise.SIGMA_LINEAR)
    assert noise.cubic_weight(mid) == pytest.approx(0.5)


@wp.kernel
def _sample_w(img: Tiles, dep: wp.array3d(dtype=float), uvz: wp.array(dtype=wp.vec3), tol: float,
            cubic: float, out: wp.array(dtype=wp.vec4)):
    i = wp.tid()
    out[i] = blend_sample(img, dep, 0, uvz[i], tol, cubic)


@pytest.mark.parametrize("cubic", [0.0, 0.3, 1.0])
def test_blend_sample_weight_matches_numpy(rng, cubic):
    """Clean footprints: bilinear + cubic x (de-ringed Catmull-Rom - bilinear), Warp as its NumPy twin."""
    h, w = 16, 16
    img = rng.uniform(0.0, 1.0, (h, w, 3))
    dep = np.full((h, w), 4.0)
    n = 300
    u, v, z = rng.uniform(2.0, 14.0, n), rng.uniform(2.0, 14.0, n), np.full(n, 4.0)
    col, wt = ref_common.blend_sample(img, dep, u, v, z, 0.03, cubic)
    lin, cr = ref_common.bilinear(img, u, v), ref_common.bicubic_dering(img, u, v)
    assert np.allclose(col / wt[:, None], lin + cubic * (cr - lin), atol=1e-9)
    out = wp.zeros(n, dtype=wp.vec4, device="cpu")
    wp.launch(_sample_w, dim=n, inputs=[upload_colour(img[None], "cpu"),
                                     wp.array(dep[None].astype(np.float32), dtype=float, device="cpu"),
                                     wp.array(np.stack([u, v, z], 1).astype(np.float32), dtype=wp.vec3, device="cpu"),
                                     0.03, float(cubic)], outputs=[out], device="cpu")
    got = out.numpy()
    assert np.allclose(got[:, :3] / got[:, 3:], col / wt[:, None], atol=1e-5)


@pytest.fixture(scope="module")
def captures(tmp_path_factory):
    """The finely textured plane + card of test_blend_edges through a 5x5 rig, as PNG assets:
    exact, and with white noise of deviation 0.08 added to the colour (a noisy capture)."""
    rig = load_rig(RIG)
    cols, deps = zip(*[shoot(c) for c in rig.cameras])
    colour, depth = np.stack(cols), np.stack(deps)
    rng = np.random.default_rng(7)
    out = {}
    for name, add in (("clean", 0.0), ("noisy", 0.08)):
        c = np.clip(colour + rng.normal(0.0, add, colour.shape), 0.0, 1.0).astype(np.float32)
        path = tmp_path_factory.mktemp("resample") / f"{name}.lf"
        with AssetWriter(path, rig.cameras, rig.surface, rig_spec=rig.spec, fps=24.0) as w:
            w.add_frame(c, depth)
        out[name] = path
    return out


def _error(player, resample):
    e = []
    for pose in POSES.values():
        gt, _ = shoot(Camera(pose, K))
        f = player.render(pose, intrinsics=K, focus="depth", aperture_radius=ALPHA, resample=resample)
        e.append(((f.rgb - gt) ** 2).mean())
    return float(np.mean(e))


def test_auto_picks_the_better_filter_clean_and_noisy(captures):
    """Clean capture: Catmull-Rom beats bilinear against ground truth and "auto" takes it; noisy
    capture: the other way round. A fixed filter would be the worse one in one of the two."""
    clean, noisy = lfplay.open(captures["clean"]), lfplay.open(captures["noisy"])
    assert clean.noise_sigma < noise.SIGMA_CUBIC < noise.SIGMA_LINEAR < noisy.noise_sigma
    res = {}
    for name, p in (("clean", clean), ("noisy", noisy)):
        res[name] = {r: _error(p, r) for r in RESAMPLE}
    assert res["clean"]["bicubic"] < 0.9 * res["clean"]["bilinear"], res
    assert res["noisy"]["bilinear"] < 0.93 * res["noisy"]["bicubic"], res
    assert res["clean"]["auto"] == res["clean"]["bicubic"], res
    assert res["noisy"]["auto"] == res["noisy"]["bilinear"], res


def test_resample_checked_before_anything_is_loaded(captures):
    p = lfplay.open(captures["clean"])
    with pytest.raises(Error, match=r"resample: expected one of \['auto', 'bilinear', 'bicubic'\], got 'cubic'"):
        p.render(p.default_pose, width=16, height=16, resample="cubic")
    assert not p.has_state(0)


# ------------------------------------------------------------------ the depth-mode aperture
def _error_default(player, **kw):
    e = []
    for pose in POSES.values():
        gt, _ = shoot(Camera(pose, K))
        e.append(((player.render(pose, intrinsics=K, focus="depth", **kw).rgb - gt) ** 2).mean())
    return float(np.mean(e))


def test_depth_aperture_is_chosen_by_the_data(captures):
    """Cross-validation on the capture's own cameras: the exact capture keeps the seed's 1.5 / 4
    (averaging more cameras only blurs it), the noisy one takes a wider, flatter aperture,
    and that choice is closer to the ground truth than 1.5 / 4 would be."""
    clean, noisy = lfplay.open(captures["clean"]), lfplay.open(captures["noisy"])
    c, n = clean.depth_aperture, noisy.depth_aperture
    assert (c["radius"], c["exponent"]) == crossval.CANDIDATES[0] == (1.5, 4.0), c
    assert n["radius"] > 1.5 and n["pixels"] >= crossval.MIN_PIXELS, n
    # the scores that led there: the widest candidates predict held-out noisy cameras better
    assert min(n["scores"][1:]) < (1 - crossval.MARGIN) * n["scores"][0], n
    seed = dict(aperture_radius=ALPHA, aperture_exponent=4.0)
    assert _error_default(clean) == _error_default(clean, **seed)
    assert _error_default(noisy) < 0.8 * _error_default(noisy, **seed)


def test_an_explicit_aperture_skips_the_choice(captures):
    p = lfplay.open(captures["noisy"])
    p.render(p.default_pose, width=16, height=16, focus="depth", aperture_radius=ALPHA)
    p.render(p.default_pose, width=16, height=16, focus="plane")
    assert p._depth_aperture is None  # neither rendered with a chosen aperture: nothing was cross-validated
    a = p.render(p.default_pose, width=16, height=16, focus="depth", aperture_radius=ALPHA).rgb
    b = p.render(p.default_pose, width=16, height=16, focus="depth", aperture_radius=ALPHA, aperture_exponent=4.0).rgb
    assert np.array_equal(a, b)  # a radius alone keeps the exponent at 4


def test_held_out_cameras_start_at_the_centre_and_spread():
    g = np.array([[x, y, 0.0] for y in range(5) for x in range(5)], float)
    picks = crossval.held_out(g)
    assert picks[0] == 12 and len(set(picks)) == len(picks) == crossval.HELD_OUT
    d = np.linalg.norm(g[picks] - g.mean(0), axis=1)
    assert d.max() <= np.sort(np.linalg.norm(g - g.mean(0), axis=1))[12]  # all from the inner half
    assert crossval.held_out(g[:2]) == []


def test_window_renders_the_same_pixels():
    k = Intrinsics.from_fov(200, 150, 40.0)
    w, (y0, x0) = crossval.window(k, 64)
    assert (w.width, w.height, y0, x0) == (64, 64, 43, 68)
    cam_full, cam_win = Camera(POSES["between"], k), Camera(POSES["between"], w)
    assert np.allclose(cam_full.rays()[1][y0:y0 + 64, x0:x0 + 64], cam_win.rays()[1], atol=1e-6)
