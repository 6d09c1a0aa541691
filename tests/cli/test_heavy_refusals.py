"""The refusals of Nothing lost round two at full size, each in a fresh process, with their
time and peak memory printed (``python -m pytest -m heavy -s tests/cli/test_heavy_refusals.py``):
the bombs of the issue must be refused (exit 2) well inside 5 s and 500 MB."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))
from test_safety import RIG, write_asset  # noqa: E402

pytestmark = pytest.mark.heavy

# peak memory: VmHWM of the process itself (ru_maxrss would start from the forking parent's)
RUN = ("import sys, time; from lfplay.cli.app import main; t = time.perf_counter(); rc = main(sys.argv[1:]); "
       "hwm = [ln.split()[1] for ln in open('/proc/self/status') if ln.startswith('VmHWM')][0]; "
       "print('FIG', rc, time.perf_counter() - t, hwm)")


def measured(*args):
    r = subprocess.run([sys.executable, "-c", RUN, *map(str, args)], capture_output=True, text=True, timeout=300)
    fig = [ln for ln in r.stdout.splitlines() if ln.startswith("FIG")][-1].split()
    rc, secs, kb = int(fig[1]), float(fig[2]), int(fig[3])
    print(f"{' '.join(map(str, args))[:90]:90s} exit {rc}  {secs:6.2f} s  {kb / 1024:7.1f} MB  {r.stderr.strip()[:120]}")
    return rc, secs, kb / 1024


@pytest.fixture(scope="module")
def box(tmp_path_factory):
    d = tmp_path_factory.mktemp("bombs")
    a = write_asset(d / "a.lf")
    m = json.loads((a / "lightfield.json").read_text())
    junk = shutil.copytree(a, d / "junk.lf")
    text = json.dumps(m)[:-1] + ', "junk": [' + ",".join(["0"] * 32_000_000) + "]}"
    (junk / "lightfield.json").write_text(text)
    cams = shutil.copytree(a, d / "cams.lf")
    m2 = dict(m, cameras=[dict(m["cameras"][0], name=f"c{i}") for i in range(100_000)])
    (cams / "lightfield.json").write_text(json.dumps(m2))
    for res in (16384, 100000):
        (d / f"rig{res}.json").write_text(json.dumps(dict(RIG, resolution=[res, res])))
    kf = [{"t": i * 1e-3, "position": [0, 0, 2.0], "look_at": [0, 0, 0]} for i in range(600_000)]
    (d / "kf.json").write_text(json.dumps({"keyframes": kf}))
    (d / "tf").mkdir()
    fr = [{"file_path": f"f{i}.png", "transform_matrix": np.eye(4).tolist()} for i in range(100_000)]
    (d / "tf" / "transforms.json").write_text(json.dumps({"camera_angle_x": 0.7, "frames": fr}))
    (d / "p.json").write_text(json.dumps({"keyframes": kf[:1]}))
    return d, a


def test_bombs_are_refused_in_bounded_time_and_memory(box):
    d, a = box
    cases = [
        ("info", d / "junk.lf"),
        ("info", d / "cams.lf"),
        ("capture", "plane", "--rig", d / "rig16384.json", "--out", d / "o"),
        ("capture", "plane", "--rig", d / "rig100000.json", "--out", d / "o"),
        ("play", a, "--path", d / "p.json", "--out", d / "o.mp4", "--size", "16384x16384"),
        ("play", a, "--path", d / "p.json", "--out", d / "o.mp4", "--size", "16384x16384", "--stereo"),
        ("eval", a, "--size", "16384x16384"),
        ("play", a, "--path", d / "kf.json", "--out", d / "o.mp4", "--size", "8x8"),
        ("import", "transforms", d / "tf", "--out", d / "o"),
    ]
    for args in cases:
        rc, secs, mb = measured(*args)
        assert rc == 2, args
        assert secs < 5 and mb < 500, (args, secs, mb)
