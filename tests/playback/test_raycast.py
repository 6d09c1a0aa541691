"""Geometry from the light field's depth: Player.raycast and collide_sphere
against the scene's true mesh, and against their NumPy twins."""

from __future__ import annotations

import numpy as np
import pytest

import lfplay
import objects_assets
import synthetic
from lfplay.capture import scenes
from lfplay.reference import geometry as ref
from lfplay.errors import Error

# every test here reads the shared occlusion capture (about 10 s to build once): CI runs them,
# the fast local loop (-m "not slow") leaves them out
pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def player(tmp_path_factory):
    p = lfplay.open(objects_assets.occlusion_probes(tmp_path_factory))
    yield p
    p.close()


def covered_rays(player, n, seed=0):
    return synthetic.covered_rays(player, n, np.random.default_rng(seed))


def mesh_raycast(scene, o, d):
    """(distance, inf on a miss; normal facing the ray) against the scene's true mesh."""
    import warp as wp

    scenes._ensure_loaded()
    mesh = scene.geometry(0).mesh

    @wp.kernel
    def cast(mesh: wp.uint64, o: wp.array(dtype=wp.vec3), d: wp.array(dtype=wp.vec3), t: wp.array(dtype=float),
             nn: wp.array(dtype=wp.vec3)):
        i = wp.tid()
        h = wp.mesh_query_ray(mesh, o[i], d[i], 1.0e7)
        t[i] = 1.0e30
        if h.result:
            t[i] = h.t
            nv = h.normal
            if wp.dot(nv, d[i]) > 0.0:
                nv = -nv
            nn[i] = nv

    n = len(o)
    t = wp.zeros(n, dtype=float)
    nn = wp.zeros(n, dtype=wp.vec3)
    wp.launch(cast, dim=n, inputs=[mesh.id, wp.array(o.astype(np.float32), dtype=wp.vec3),
                                   wp.array(d.astype(np.float32), dtype=wp.vec3)], outputs=[t, nn])
    tt = t.numpy().astype(np.float64)
    tt[tt >= 1e29] = np.inf
    return tt, nn.numpy().astype(np.float64)


def test_raycast_matches_the_mesh(player):
    o, d = covered_rays(player, 2000)
    t, n = player.raycast(o, d)
    T, N = mesh_raycast(scenes.get("occlusion"), o, d)
    hit, truth = np.isfinite(t), np.isfinite(T)
    agree = (hit == truth).mean()
    both = hit & truth
    rel = np.abs(t[both] - T[both]) / T[both]
    ang = np.degrees(np.arccos(np.clip((n[both] * N[both]).sum(1), -1, 1)))
    print(f"raycast vs mesh: hit/miss agreement {agree:.4f} ({truth.mean():.3f} of rays hit), relative distance error "
          f"median {np.median(rel):.4f} p95 {np.percentile(rel, 95):.4f}; normal error median {np.median(ang):.2f} deg "
          f"p95 {np.percentile(ang, 95):.2f} deg")
    assert agree >= 0.98
    assert np.median(rel) < 0.005 and np.percentile(rel, 95) < 0.03
    assert np.median(ang) < 2.0 and np.percentile(ang, 95) < 15.0
    assert np.all(np.isfinite(n)) and np.allclose(np.linalg.norm(n[hit], axis=1), 1.0, atol=1e-4)
    assert np.all(n[~hit] == 0)


def test_raycast_max_distance_and_hidden_origin(player):
    o, d = covered_rays(player, 200, seed=1)
    t, _ = player.raycast(o, d)
    hit = np.isfinite(t)
    t2, _ = player.raycast(o, d, max_distance=0.5 * t[hit].min())
    assert not np.isfinite(t2[hit]).any()  # nothing nearer than the nearest hit
    # a ray starting inside the big box, which every camera sees behind its front face: a miss
    t3, _ = player.raycast([[-0.15, 0.2, -1.4]], [[0.0, 0.0, 1.0]])
    assert np.isinf(t3[0])


def test_raycast_matches_numpy_reference(player):
    o, d = covered_rays(player, 150, seed=2)
    st = player.state(0)
    t, n = player.raycast(o, d, max_distance=30.0)
    rt, rn = ref.raycast(ref.state_cameras(st), o - st.origin, d, 30.0)
    rt[rt >= 1e29] = np.inf
    same = np.isfinite(t) == np.isfinite(rt)
    assert same.mean() >= 0.97  # float32 vs float64 may flip a marginal step
    both = np.isfinite(t) & np.isfinite(rt)
    assert np.median(np.abs(t[both] - rt[both]) / rt[both]) < 1e-4
    assert np.median((n[both] * rn[both]).sum(1)) > 0.9999


def test_collide_sphere_on_the_ground(player):
    # spheres over ground the rig sees (between the red sphere and the yellow box), at known heights
    h = np.linspace(0.025, 0.305, 15)
    c = np.stack([np.full_like(h, 0.1), -0.5 + h, np.full_like(h, 0.9)], 1)
    r = 0.1
    ct = player.collide_sphere(c, r)
    want = np.maximum(r - h, 0.0)
    assert np.allclose(ct.depth, want, atol=0.002)
    assert np.array_equal(ct.hit, want > 0)
    assert np.allclose(ct.normal[ct.hit], [0, 1, 0], atol=0.02)
    assert np.allclose(ct.point[ct.hit, 1], -0.5, atol=0.002)
    # far from every surface: no contact, nothing NaN
    far = player.collide_sphere([[0.0, 3.0, 0.0]], 0.1)
    assert not far.hit[0] and far.depth[0] == 0 and np.all(np.isfinite(far.point))


def test_collide_sphere_matches_numpy_reference(player):
    rng = np.random.default_rng(3)
    c = rng.uniform([-1.0, -0.5, -1.5], [1.0, 0.3, 1.5], (40, 3))
    r = rng.uniform(0.05, 0.3, 40)
    st = player.state(0)
    ct = player.collide_sphere(c, r)
    rd, rn, rp = ref.collide_sphere(ref.state_cameras(st), c - st.origin, r)
    rdepth = np.where(rd < 1e29, np.maximum(r - rd, 0), 0)
    assert np.mean(np.abs(ct.depth - rdepth) < 1e-3) >= 0.95
    hit = ct.hit & (rdepth > 0)
    assert np.median((ct.normal[hit] * rn[hit]).sum(1)) > 0.999


def test_bad_queries(player):
    with pytest.raises(Error, match="origins"):
        player.raycast(np.zeros((3, 2)), np.ones((3, 3)))
    with pytest.raises(Error, match="directions"):
        player.raycast(np.zeros((3, 3)), np.zeros((3, 3)))
    with pytest.raises(Error, match="directions"):
        player.raycast(np.zeros((3, 3)), np.ones((2, 3)))
    with pytest.raises(Error, match="radii"):
        player.collide_sphere(np.zeros((2, 3)), [-1.0, 1.0])
    with pytest.raises(Error, match="centres"):
        player.collide_sphere([[np.nan, 0, 0]], 0.1)
    t, n = player.raycast(np.zeros((0, 3)), np.ones((0, 3)))
    assert t.shape == (0,) and n.shape == (0, 3)


def test_raycast_on_an_inward_sphere_rig(tmp_path):
    # the same search over a sphere rig's cameras: rays from outside the rig towards the statue
    from lfplay.capture.rig_capture import capture

    sc = scenes.get("object")
    rig = dict(sc.suggested_rig, count=40, resolution=[48, 48])
    pl = lfplay.open(capture("object", rig, tmp_path / "obj.lf", spp=1, references=False, progress=False))
    rng = np.random.default_rng(4)
    v = rng.normal(size=(400, 3))
    v /= np.linalg.norm(v, axis=1, keepdims=True)
    o = v * 2.6
    target = rng.uniform(-0.25, 0.25, (400, 3)) + np.array([0.0, 0.0, 0.0])
    d = target - o
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    t, _ = pl.raycast(o, d)
    T, _ = mesh_raycast(sc, o, d)
    agree = (np.isfinite(t) == np.isfinite(T)).mean()
    both = np.isfinite(t) & np.isfinite(T)
    rel = np.abs(t[both] - T[both]) / T[both]
    print(f"sphere rig raycast: agreement {agree:.3f}, relative error median {np.median(rel):.4f} p95 {np.percentile(rel, 95):.4f}")
    assert agree >= 0.95 and np.median(rel) < 0.01
