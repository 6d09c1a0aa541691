"""Shared fixtures: a seeded rng, small captured assets built once per session."""

from __future__ import annotations

import os
import sys
from pathlib import Path

import numpy as np
import pytest

# tests/ on the path (not the repo root): test helpers like ``synthetic`` import by name
sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parent / "capture"))  # golden.py

# ../shared/data beside the repo; LFPLAY_SHARED_DATA points elsewhere (a git worktree's checkout)
SHARED_DATA = Path(os.environ.get("LFPLAY_SHARED_DATA") or Path(__file__).resolve().parents[1].parent / "shared" / "data")


@pytest.fixture
def rng():
    return np.random.default_rng(1234)


def shared_data(sub: str) -> Path:
    """A folder of ../shared/data, or a skip that says why it is missing."""
    p = SHARED_DATA / sub
    if not p.exists():
        pytest.skip(f"{p} not found: the shared light-field data sits beside the repo in CI and development clones")
    return p


@pytest.fixture(scope="session")
def plane_asset(tmp_path_factory):
    """The fronto-parallel textured plane scene captured through a 5x5 rig (96 px, 32 spp)."""
    from lfplay.capture.rig_capture import capture

    rig = {"kind": "planar", "nx": 5, "ny": 5, "spacing": [0.1, 0.1], "resolution": [96, 96], "fov_y_deg": 40.0,
           "position": [0, 0, 2], "look_at": [0, 0, 0]}
    out = tmp_path_factory.mktemp("assets") / "plane.lf"
    return capture("plane", rig, out, spp=32, progress=False)


@pytest.fixture(scope="session")
def occlusion_asset(tmp_path_factory):
    """The occlusion scene captured through its suggested 5x5 rig at 96 px, 64 spp."""
    from lfplay.capture import scenes
    from lfplay.capture.rig_capture import capture

    rig = dict(scenes.get("occlusion").suggested_rig, resolution=[96, 96])
    out = tmp_path_factory.mktemp("assets") / "occlusion.lf"
    return capture("occlusion", rig, out, spp=64, progress=False)


def pytest_collection_modifyitems(config, items):
    """Tests that run Blender are marked ``blender`` and ``slow`` (the fast loop is ``-m "not slow"``)."""
    for item in items:
        if "blender" in getattr(item, "fixturenames", ()):
            item.add_marker(pytest.mark.blender)
            item.add_marker(pytest.mark.slow)
    # heavy stress runs (@pytest.mark.heavy) run only when -m names them (python -m pytest -m heavy):
    # never in the default run, nor in the fast loop -m "not slow"
    if "heavy" not in (config.option.markexpr or ""):
        heavy = [it for it in items if it.get_closest_marker("heavy") is not None]
        if heavy:
            config.hook.pytest_deselected(items=heavy)
            items[:] = [it for it in items if it.get_closest_marker("heavy") is None]
