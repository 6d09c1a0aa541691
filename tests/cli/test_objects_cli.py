"""CLI for real-time objects: capture --probes, demo --composite."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

import lfplay


def run(*args, timeout=300):
    return subprocess.run([sys.executable, "-m", "lfplay.cli", *map(str, args)], capture_output=True, text=True,
                          timeout=timeout)


TINY = {"kind": "planar", "nx": 2, "ny": 2, "spacing": [0.1, 0.1], "resolution": [16, 16], "fov_y_deg": 40.0,
        "position": [0, 0, 2], "look_at": [0, 0, 0]}


@pytest.mark.slow  # a capture in a subprocess
def test_capture_with_probes(tmp_path):
    (tmp_path / "rig.json").write_text(json.dumps(TINY))
    (tmp_path / "pts.json").write_text(json.dumps([[0, 0, 0.5], [0.5, 0, 0.5], [0, 0.5, 0.5], [0, 0, 1.2]]))
    r = run("capture", "plane", "--rig", tmp_path / "rig.json", "--out", tmp_path / "a.lf", "--spp", 1,
            "--probes", tmp_path / "pts.json", "--probe-spp", 2)
    assert r.returncode == 0, r.stderr
    pl = lfplay.open(tmp_path / "a.lf")
    assert pl.probes.shape == (4, 3) and pl.asset.manifest["probes"]["layout"] == "points"
    e = pl.irradiance([[0.1, 0.1, 0.7]], [[0, 0, 1]])
    assert e.shape == (1, 3) and np.all(e > 0)
    r = run("info", tmp_path / "a.lf")
    assert r.returncode == 0 and "light probes: 4 (points, 1 frame(s), lfplay path tracer)" in r.stdout


@pytest.mark.parametrize("spec, msg", [("0x2x2", "grid '0x2x2'"), ("[[0, 0]]", r"probes[0]"),
                                       ("missing.json", "neither")])
def test_capture_bad_probes_exit_2(tmp_path, spec, msg):
    r = run("capture", "plane", "--out", tmp_path / "a.lf", "--spp", 1, "--probes", spec)
    assert r.returncode == 2 and msg in r.stderr and "Traceback" not in r.stderr
    assert not (tmp_path / "a.lf").exists()


def test_demo_help_lists_composite():
    r = run("demo", "--help")
    assert r.returncode == 0 and "--composite" in r.stdout
