"""Light probes: recorded by the path tracer, stored in the asset, interpolated
by the player; checked against the path tracer's own irradiance."""

from __future__ import annotations

import json

import numpy as np
import pytest

import lfplay
import objects_assets
from lfplay.capture import probes as cprobes
from lfplay.capture import scenes
from lfplay import probe_format
from lfplay.playback import probes
from lfplay.errors import Error


@pytest.fixture(scope="module")
def player(tmp_path_factory):
    p = lfplay.open(objects_assets.occlusion_probes(tmp_path_factory))
    yield p
    p.close()


def _unit(v):
    return v / np.linalg.norm(v, axis=1, keepdims=True)


def free_points(scene, n, lo, hi, seed):
    """n random points in [lo, hi] that are not inside a closed object."""
    rng = np.random.default_rng(seed)
    q = lo + rng.random((3 * n, 3)) * (hi - lo)
    valid = cprobes.record(scene, probe_format.ProbeLayout("points", q), spp=1, size=(8, 4))["valid"]
    return q[valid][:n]


@pytest.mark.slow  # the shared occlusion capture, or hundreds of probes
def test_manifest_field(player):
    m = player.asset.manifest["probes"]
    assert m["format"] == "lfplay.probes" and m["layout"] == "grid" and m["grid"]["shape"] == [4, 3, 4]
    assert player.probes.shape == (48, 3)
    sh = np.load(player.asset.path / m["sh"]["file"])
    assert sh.shape == (1, 48, 9, 3) and np.all(np.isfinite(sh))
    assert sh[0, :, 0].min() > 0  # every probe sees light
    field = probes.field_of(player.asset)
    img = field.image(0)
    assert img.shape == (48, 16, 32, 3) and np.all(img >= 0)
    assert img[:, 0].mean() > 0.1  # looking up: the sky


@pytest.mark.slow  # the shared occlusion capture, or hundreds of probes
def test_irradiance_at_the_probes_within_monte_carlo_noise(player):
    sc = scenes.get("occlusion")
    rng = np.random.default_rng(5)
    p = player.probes
    n = _unit(rng.normal(size=p.shape))
    e_mc, se = cprobes.path_traced_irradiance(sc, p, n, spp=512)
    e = player.irradiance(p, n)
    z = np.abs(e - e_mc) / np.maximum(se, 1e-9)
    rel = np.abs(e - e_mc) / np.maximum(e_mc, 1e-3)
    print(f"at the probes: |error| / MC standard error median {np.median(z):.2f} p95 {np.percentile(z, 95):.2f}; "
          f"relative error median {np.median(rel):.4f} p95 {np.percentile(rel, 95):.4f}")
    # the probes' own 16 spp x 512 directions and the order-2 truncation of the smooth part
    # both sit inside the reference's noise: errors look like |N(0, 1)| draws
    assert np.median(z) < 1.0 and np.percentile(z, 95) < 3.0


@pytest.mark.slow  # the shared occlusion capture, or hundreds of probes
def test_irradiance_inside_the_hull(player):
    sc = scenes.get("occlusion")
    lo, hi = player.probes.min(0), player.probes.max(0)
    q = free_points(sc, 300, lo, hi, seed=6)
    n = _unit(np.random.default_rng(7).normal(size=q.shape))
    e_mc, _ = cprobes.path_traced_irradiance(sc, q, n, spp=256)
    e = player.irradiance(q, n)
    rel = np.abs(e - e_mc) / np.maximum(e_mc, 1e-3)
    med, p95 = np.median(rel, axis=0), np.percentile(rel, 95, axis=0)
    print(f"inside the hull ({len(q)} points): relative error per channel median {np.round(med, 4)} p95 {np.round(p95, 4)}")
    # the tail is the sun's shadow edges and the objects' own bounce light between probes 1 m apart
    assert np.all(med < 0.04) and np.all(p95 < 0.35)
    # the interpolation matters: the nearest probe alone is worse
    i = np.argmin(((q[:, None] - player.probes[None]) ** 2).sum(-1), axis=1)
    e_nn = player.irradiance(player.probes[i], n)
    rel_nn = np.abs(e_nn - e_mc) / np.maximum(e_mc, 1e-3)
    assert np.median(rel_nn) > np.median(rel)


@pytest.mark.slow  # the shared occlusion capture, or hundreds of probes
def test_denser_probes_interpolate_better(tmp_path):
    sc = scenes.get("occlusion")
    lo, hi = cprobes.scene_volume(sc)
    q = free_points(sc, 200, lo, hi, seed=8)
    n = _unit(np.random.default_rng(9).normal(size=q.shape))
    e_mc, _ = cprobes.path_traced_irradiance(sc, q, n, spp=256)
    p95 = {}
    for spec in ("3x2x3", "8x4x8"):
        lay = cprobes.parse_spec(spec, sc)
        rec = cprobes.record(sc, lay, spp=8)
        e = _field(lay, rec, sc, tmp_path / spec).irradiance(q, n, 0)
        p95[spec] = np.percentile(np.abs(e - e_mc) / np.maximum(e_mc, 1e-3), 95)
    print(f"relative irradiance error p95 by grid: {p95}")
    assert p95["8x4x8"] < 0.7 * p95["3x2x3"]


def _field(lay, rec, sc, tmp):
    s = np.asarray(sc.lighting.sun_direction, float)
    sun = (s / np.linalg.norm(s), np.asarray(sc.lighting.sun_irradiance, float))
    return probes.ProbeField(tmp, json.loads(json.dumps(cprobes.write(tmp, lay, [rec], sun=sun))))


@pytest.mark.slow  # the shared occlusion capture, or hundreds of probes
def test_radiance_sh_and_outside_the_hull(player):
    p = player.probes
    sh = player.radiance_sh(p[:5])
    assert sh.shape == (5, 9, 3)
    field = probes.field_of(player.asset)
    assert np.allclose(sh, field._sh[0][:5], atol=1e-6)  # at a probe: that probe
    # outside the grid: the nearest face (clamped to the box)
    lo, hi = p.min(0), p.max(0)
    out = np.array([[hi[0] + 3.0, 0.3, 0.0], [0.0, lo[1] - 1.0, 0.2]])
    clamped = np.clip(out, lo, hi)
    assert np.allclose(player.radiance_sh(out), player.radiance_sh(clamped))
    e = player.irradiance(out, [[0, 1, 0], [1, 0, 0]])
    assert e.shape == (2, 3) and np.all(np.isfinite(e)) and np.all(e >= 0)


def test_sh_irradiance_of_known_radiance():
    rng = np.random.default_rng(0)
    n = _unit(rng.normal(size=(50, 3)))
    # constant radiance L: irradiance pi L on every plane
    sh = np.zeros((50, 9, 3))
    sh[:, 0] = 0.7 / 0.282095
    assert np.allclose(probe_format.sh_irradiance(sh, n), np.pi * 0.7, rtol=1e-5)
    # radiance L(w) = max(0, w.y) (projected numerically): irradiance of an upward plane ~ 2 pi / 3
    w = _unit(rng.normal(size=(200000, 3)))
    f = np.maximum(w[:, 1], 0)
    c = (probe_format.sh_basis(w) * f[:, None]).mean(0) * 4 * np.pi
    e = probe_format.sh_irradiance(np.repeat(c[None, :, None], 3, axis=2)[:1], np.array([[0.0, 1.0, 0.0]]))
    assert e[0, 0] == pytest.approx(2 * np.pi / 3, rel=0.03)


def test_tetrahedralisation_reproduces_linear_functions():
    rng = np.random.default_rng(1)
    pts = rng.random((40, 3))
    tet = probes.Tetrahedralisation(pts)
    f = pts @ np.array([1.0, -2.0, 0.5]) + 3
    q = 0.3 + 0.4 * rng.random((500, 3))  # well inside the hull of 40 random points, mostly
    i, w = tet.weights(q)
    assert np.all(w >= 0) and np.allclose(w.sum(1), 1)
    inside = np.abs((w * f[i]).sum(1) - (q @ np.array([1.0, -2.0, 0.5]) + 3)) < 1e-9
    assert inside.mean() > 0.9
    # the tetrahedra fill the hull exactly once: volumes sum to the hull's (a cube's corners + centre)
    cube = np.array([[x, y, z] for x in (0, 1) for y in (0, 1) for z in (0, 1)] + [[0.5, 0.5, 0.5]], float)
    t2 = probes.Tetrahedralisation(cube)
    a = cube[t2.tets[:, 0]]
    vol = np.abs(np.linalg.det(np.stack([cube[t2.tets[:, k]] - a for k in (1, 2, 3)], 2))).sum() / 6
    assert vol == pytest.approx(1.0, abs=1e-9)
    # outside: weights on the nearest hull face; a point straight above the top face maps to it
    i, w = t2.weights(np.array([[0.25, 0.5, 3.0]]))
    pos = (w[:, :, None] * cube[i]).sum(1)
    assert np.allclose(pos, [[0.25, 0.5, 1.0]], atol=1e-6)


def test_grid_weights_trilinear():
    lay = probe_format.grid_layout((3, 2, 4), (0, 0, 0), (2, 1, 3))
    f = lay.positions @ np.array([0.5, 2.0, -1.0])
    q = np.random.default_rng(2).random((100, 3)) * [2, 1, 3]
    i, w = probes.grid_weights(q, lay.shape, lay.lo, lay.hi)
    assert np.allclose((w * f[i]).sum(1), q @ np.array([0.5, 2.0, -1.0]))
    valid = np.ones(len(lay.positions), bool)
    valid[0] = False  # an invalid corner drops out, the rest renormalised
    i, w = probes.grid_weights(q, lay.shape, lay.lo, lay.hi, valid, lay.positions)
    assert np.allclose(w.sum(1), 1) and not np.any((i == 0) & (w > 0))


def test_points_layout_from_json(tmp_path):
    sc = scenes.get("plane")
    pts = [[-0.5, -0.5, 0.3], [0.5, -0.5, 0.3], [0.0, 0.5, 0.3], [0.0, 0.0, 1.2], [0.1, 0.1, 0.6]]
    f = tmp_path / "probes.json"
    f.write_text(json.dumps(pts))
    lay = cprobes.parse_spec(str(f), sc)
    assert lay.kind == "points" and lay.positions.shape == (5, 3)
    rec = cprobes.record(sc, lay, spp=2, size=(8, 4))
    d = cprobes.write(tmp_path / "asset", lay, [rec])
    field = probes.ProbeField(tmp_path / "asset", json.loads(json.dumps(d)))
    sh = field.radiance_sh(np.array(pts[:2]), 0)
    assert np.allclose(sh, rec["sh"][:2], atol=1e-5)


def test_bad_specs():
    sc = scenes.get("occlusion")
    with pytest.raises(Error, match="probes: grid '0x2x2'"):
        cprobes.parse_spec("0x2x2", sc)
    with pytest.raises(Error, match=r"probes\[1\]"):
        cprobes.parse_spec('[[0, 0, 0], [1, "a", 0]]', sc)
    with pytest.raises(Error, match="one plane"):
        cprobes.parse_spec("[[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0]]", sc)
    with pytest.raises(Error, match="invalid JSON"):
        cprobes.parse_spec("[[0, 0, 0]", sc)
    with pytest.raises(Error, match="neither"):
        cprobes.parse_spec("nonsense", sc)


def test_animated_asset_has_probes_per_frame(tmp_path):
    from lfplay.capture.rig_capture import capture

    rig = dict(scenes.get("animated").suggested_rig, nx=2, ny=2, resolution=[24, 24])
    out = capture("animated", rig, tmp_path / "anim.lf", spp=1, frames=3, references=False, progress=False,
                  probes="2x2x2", probe_spp=2)
    pl = lfplay.open(out)
    m = pl.asset.manifest["probes"]
    assert m["frames"] == 3 and m["sh"]["shape"] == [3, 8, 9, 3] and len(m["equirect"]["files"]) == 3
    q = np.array([[0.2, 0.0, -0.6]])
    a = pl.radiance_sh(q, t=0.0)
    b = pl.radiance_sh(q, t=2 / pl.fps)
    assert not np.allclose(a, b)  # the sphere changes colour: so does its light


def test_asset_without_probes(tmp_path):
    from lfplay.capture.rig_capture import capture

    rig = dict(scenes.get("plane").suggested_rig, nx=2, ny=2, resolution=[16, 16])
    pl = lfplay.open(capture("plane", rig, tmp_path / "p.lf", spp=1, references=False, progress=False))
    assert pl.probes.shape == (0, 3)
    with pytest.raises(Error, match="no light probes"):
        pl.irradiance([[0, 0, 1]], [[0, 0, 1]])
