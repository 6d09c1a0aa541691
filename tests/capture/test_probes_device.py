"""The device a caller names reaches every launch of the probe capture (lfplay.capture.probes)."""

from __future__ import annotations

import types

import numpy as np
import pytest
from launch_recorder import record_launches

from lfplay import probe_format
from lfplay.capture import probes as cprobes
from lfplay.capture import scenes


@pytest.fixture
def launches(monkeypatch):
    """The device of every wp.launch, with ``resolve_device`` answering MARK for what it was asked."""
    return record_launches(monkeypatch, cprobes)


def _only_mark(rec):
    assert rec.seen, "no launch"
    assert all(d is rec.mark for d in rec.seen), rec.seen


def test_record_launches_on_the_resolved_device(launches):
    lay = probe_format.ProbeLayout("points", np.array([[0.0, 0.5, 0.0], [0.3, 0.4, 0.2]]))
    cprobes.record(scenes.get("occlusion"), lay, spp=1, size=(4, 2), light_samples=4, device="wanted")
    assert launches.asked == ["wanted"]
    assert len(launches.seen) == 1 + 2  # the lights, then one launch per image row
    _only_mark(launches)


def test_capture_probes_passes_the_device_to_record(launches, tmp_path):
    writer = types.SimpleNamespace(tmp=tmp_path, extra={})
    cprobes.capture_probes(writer, scenes.get("occlusion"), [[0.0, 0.5, 0.0]], 2, spp=1, size=(4, 2),
                           device="wanted")
    assert launches.asked == ["wanted", "wanted"]  # one record per frame
    _only_mark(launches)
    assert writer.extra["probes"]["frames"] == 2


def test_path_traced_irradiance_launches_on_the_resolved_device(launches):
    p = np.array([[0.0, 0.5, 0.0], [0.2, 0.6, 0.1], [0.1, 0.7, -0.1]])
    n = np.array([[0.0, 1.0, 0.0]] * 3)
    e, se = cprobes.path_traced_irradiance(scenes.get("occlusion"), p, n, spp=2, threads=2, device="wanted")
    assert e.shape == (3, 3) and se.shape == (3, 3)
    assert launches.asked == ["wanted"]
    _only_mark(launches)
