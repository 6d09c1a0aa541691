"""lfplay.demo_objects: the device a caller names reaches its launches."""

from __future__ import annotations

import numpy as np
import warp as wp

import lfplay.device
from lfplay.capture import scenes
from lfplay.demo_objects import mesh_penetration


class Mark(str):
    """The CPU's name, as an object of its own (a literal "cpu" is another object)."""


def test_mesh_penetration_launches_on_the_resolved_device(monkeypatch):
    mark = Mark("cpu")
    asked, seen = [], []
    launch = wp.launch

    def recording_launch(*args, **kw):
        seen.append(kw.get("device"))
        return launch(*args, **kw)

    def resolve(device=None, what="device"):
        asked.append(device)
        return mark

    monkeypatch.setattr(wp, "launch", recording_launch)
    monkeypatch.setattr(lfplay.device, "resolve", resolve)
    sink = mesh_penetration(scenes.get("occlusion"), np.array([[0.0, 0.5, 0.0], [0.0, -10.0, 0.0]]), 0.1,
                            device="wanted")
    assert asked == ["wanted"]
    assert len(seen) == 1 and seen[0] is mark
    assert sink.shape == (2,) and np.all(np.isfinite(sink))


def test_mesh_penetration_default_device_is_the_cpu():
    a = mesh_penetration(scenes.get("occlusion"), np.array([[0.0, 0.5, 0.0]]), 0.1)
    b = mesh_penetration(scenes.get("occlusion"), np.array([[0.0, 0.5, 0.0]]), 0.1, device="cpu")
    assert np.array_equal(a, b)
