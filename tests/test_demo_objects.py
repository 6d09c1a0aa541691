"""lfplay.demo_objects: the device a caller names reaches its launches."""

from __future__ import annotations

import numpy as np
from launch_recorder import record_launches

import lfplay.device
from lfplay.capture import scenes
from lfplay.demo_objects import mesh_penetration


def test_mesh_penetration_launches_on_the_resolved_device(monkeypatch):
    rec = record_launches(monkeypatch, lfplay.device, "resolve")
    sink = mesh_penetration(scenes.get("occlusion"), np.array([[0.0, 0.5, 0.0], [0.0, -10.0, 0.0]]), 0.1,
                            device="wanted")
    assert rec.asked == ["wanted"]
    assert len(rec.seen) == 1 and rec.seen[0] is rec.mark
    assert sink.shape == (2,) and np.all(np.isfinite(sink))


def test_mesh_penetration_default_device_is_the_cpu():
    a = mesh_penetration(scenes.get("occlusion"), np.array([[0.0, 0.5, 0.0]]), 0.1)
    b = mesh_penetration(scenes.get("occlusion"), np.array([[0.0, 0.5, 0.0]]), 0.1, device="cpu")
    assert np.array_equal(a, b)
