"""The frozen seed baseline (benchmarks/seed_baseline.py) on the analytic plane-and-card scene."""

from __future__ import annotations

import ast
from pathlib import Path

import numpy as np
import pytest

import synthetic
from benchmarks import seed_baseline as SB
from lfplay.geometry.camera import Camera
from lfplay.eval.metrics import psnr
from lfplay.geometry.pose import Pose
from lfplay.geometry.rig import planar_rig

SPEC = {"kind": "planar", "nx": 5, "ny": 5, "spacing": [0.1, 0.1], "resolution": [64, 64], "fov_y_deg": 40.0,
        "position": [0, 0, 2.5], "look_at": [0, 0, 0]}


@pytest.fixture(scope="module")
def lf():
    rig = planar_rig(SPEC)
    colour, depth = synthetic.capture(rig)
    s = rig.surface
    srig = SB.SeedRig.from_arrays([c.pose.position for c in rig.cameras], [c.pose.rotation for c in rig.cameras],
                                  [c.intrinsics.vector() for c in rig.cameras], colour, depth,
                                  {"kind": "plane", "origin": s.origin, "normal": s.normal, "u_axis": s.u_axis,
                                   "v_axis": s.v_axis})
    return rig, srig, colour, depth


def _render(srig, cam: Camera, **kw):
    k = cam.intrinsics
    return SB.render(srig, cam.pose.position, cam.pose.rotation, k.vector(), k.width, k.height, **kw)


def test_module_is_standalone():
    """Frozen means it does not move with lfplay: it imports NumPy and the standard library only."""
    src = Path(SB.__file__).read_text()
    mods = set()
    for node in ast.walk(ast.parse(src)):
        if isinstance(node, ast.Import):
            mods |= {a.name.split(".")[0] for a in node.names}
        elif isinstance(node, ast.ImportFrom):
            mods.add((node.module or "").split(".")[0])
    assert mods <= {"__future__", "dataclasses", "numpy"}, mods


def test_reproduces_a_camera_from_its_own_pose(lf):
    rig, srig, colour, _ = lf
    c = 12  # the centre camera
    cam = rig.cameras[c]
    for focus in ("depth", 1.0):
        rgb, masks = _render(srig, cam, focus=focus, alpha=0.5 * rig.spacing)
        assert not masks["fallback"].any()
        np.testing.assert_allclose(rgb, colour[c], atol=2e-3)
    # the seed's default aperture blends the neighbours in, a little
    rgb, _ = _render(srig, cam)
    assert psnr(rgb, colour[c]) > 35.0


def test_depth_search_finds_the_surfaces(lf):
    """From between the cameras, the bisection lands on the plane and the card: the render
    beats both the nearest camera and a single focus plane."""
    rig, srig, _, _ = lf
    pose = Pose(rig.surface.origin + np.array([0.05, 0.05, 0.0]), rig.cameras[0].pose.orientation)
    cam = Camera(pose, rig.cameras[0].intrinsics)
    gt, _ = synthetic.shoot(cam)
    rgb, _ = _render(srig, cam, focus="depth")
    near, _ = SB.nearest_camera(srig, pose.position, pose.rotation, cam.intrinsics.vector(), 64, 64)
    plane, _ = _render(srig, cam, focus=2.5)
    p_seed, p_near, p_plane = psnr(rgb, gt), psnr(near, gt), psnr(plane, gt)
    assert p_seed > p_near + 3.0, (p_seed, p_near)
    assert p_seed > p_plane + 1.0, (p_seed, p_plane)
    assert p_seed > 28.0


def test_edge_view_falls_back_not_black(lf):
    """Past the rig's edge the seed's fallback takes the nearest camera (stretching its border
    where no camera saw the point): nothing is left black."""
    rig, srig, _, _ = lf
    pos = rig.surface.origin + np.array([0.35, 0.0, 0.0])
    cam = Camera(Pose.look_at(pos, pos + np.array([0.6, 0.0, -2.5])), rig.cameras[0].intrinsics)
    rgb, masks = _render(srig, cam)
    assert masks["fallback"].mean() > 0.05
    assert masks["clamped"].any()
    assert np.isfinite(rgb).all() and (rgb.sum(axis=-1) > 0.05).all()


def test_sphere_rig_own_pose():
    """Sphere facing in, around the card: a camera's own view comes back (small aperture)."""
    from lfplay.geometry.sphere_rig import sphere_rig

    rig = sphere_rig({"kind": "sphere", "facing": "in", "count": 40, "radius": 2.0, "center": [0, 0, 0.5],
                      "resolution": [48, 48], "fov_y_deg": 45.0, "band": [20, 80], "up": [0, 0, 1]})
    colour, depth = synthetic.capture(rig)
    s = rig.surface
    srig = SB.SeedRig.from_arrays([c.pose.position for c in rig.cameras], [c.pose.rotation for c in rig.cameras],
                                  [c.intrinsics.vector() for c in rig.cameras], colour, depth,
                                  {"kind": "sphere", "center": s.center, "radius": s.radius, "facing": s.facing})
    c = 7
    rgb, _ = _render(srig, rig.cameras[c], alpha=0.3 * srig.spacing)
    np.testing.assert_allclose(rgb, colour[c], atol=2e-3)


def test_sky_depth_means_far():
    d = SB.SeedRig.from_arrays(np.zeros((1, 3)), np.eye(3)[None], [[10, 10, 5, 5]], np.zeros((1, 10, 10, 3)),
                               np.array([[[1e10, 0.0, -1.0, np.nan, 2.0] * 2] * 10]), {"kind": "plane", "origin": [0, 0, 0],
                               "normal": [0, 0, 1], "u_axis": [1, 0, 0], "v_axis": [0, 1, 0]})
    assert np.isinf(d.depth[0, 0, :4]).all() and d.depth[0, 0, 4] == 2.0
