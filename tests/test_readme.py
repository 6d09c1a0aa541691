"""README.md's examples run as written.

Every ```python, ```bash and ```sh block of the README runs, in the order it appears, in one
temporary folder that holds what the README's set-up command (``lfplay demo``) leaves
behind: ``lfplay-demo/occlusion.lf`` (static, with light probes and reference views) and
``lfplay-demo/animated.lf`` (H.264 video), captured here at a tiny size so the whole file
runs in seconds. A block that must not run here (installs, Blender, long captures, a
server) follows an HTML comment ``<!-- readme-test: skip (why) -->``; every skip names its
reason.
"""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

README = Path(__file__).resolve().parents[1] / "README.md"
RUN_LANGS = {"python", "bash", "sh"}
SKIP = re.compile(r"<!--\s*readme-test:\s*skip\s*\((?P<why>[^)]*)\)\s*-->")
MARK = re.compile(r"<!--\s*readme-test:")
FENCE = re.compile(r"^```(?P<lang>[A-Za-z0-9_+-]*)\s*$")
TIMEOUT_S = 60
# the demo's assets at a tiny size: 3x3 cameras of 48 px, a few samples per pixel
TINY_RIG = {"kind": "planar", "nx": 3, "ny": 3, "spacing": [0.1, 0.1], "resolution": [48, 48], "fov_y_deg": 40.0,
            "position": [0, 0, 3], "look_at": [0, 0, 0], "up": [0, 1, 0]}


def blocks(text: str) -> list[dict]:
    """The fenced code blocks of ``text``: lang, code, line (1-based, of the opening fence),
    skip (the reason given by a ``readme-test: skip`` comment on the line before, or None)
    and marker (that line, when it is any ``readme-test:`` comment)."""
    lines = text.splitlines()
    out, i = [], 0
    while i < len(lines):
        m = FENCE.match(lines[i])
        if not m:
            i += 1
            continue
        start = i
        i += 1
        body = []
        while i < len(lines) and lines[i].rstrip() != "```":
            body.append(lines[i])
            i += 1
        prev = next((lines[j] for j in range(start - 1, -1, -1) if lines[j].strip()), "")
        skip = SKIP.search(prev)
        out.append({"lang": m["lang"].lower(), "code": "\n".join(body) + "\n", "line": start + 1,
                    "skip": None if skip is None else skip["why"].strip(),
                    "marker": prev.strip() if MARK.search(prev) else None})
        i += 1
    return out


BLOCKS = blocks(README.read_text(encoding="utf-8"))
RUNNABLE = [b for b in BLOCKS if b["lang"] in RUN_LANGS and b["skip"] is None]


def test_every_skip_names_its_reason():
    text = README.read_text(encoding="utf-8")
    markers = MARK.findall(text)
    attached = [b for b in BLOCKS if b["marker"] is not None]
    assert len(attached) == len(markers), "a readme-test comment that is not right before a code block"
    for b in attached:
        assert b["skip"], f"README.md line {b['line']}: {b['marker']!r} is not 'skip (reason)' with a reason"
        assert b["lang"] in RUN_LANGS, f"README.md line {b['line']}: a skip on a {b['lang'] or 'plain'} block, which never runs"


def test_readme_has_examples_that_run():
    langs = {b["lang"] for b in RUNNABLE}
    assert "python" in langs and "bash" in langs


@pytest.fixture(scope="module")
def demo_folder(tmp_path_factory):
    """A working folder as ``lfplay demo`` leaves it, with the demo's assets at a tiny size."""
    from lfplay.capture.rig_capture import capture

    work = tmp_path_factory.mktemp("readme")
    demo = work / "lfplay-demo"
    demo.mkdir()
    capture("occlusion", TINY_RIG, demo / "occlusion.lf", spp=4, probes="2x2x2", probe_spp=2, progress=False)
    capture("animated", dict(TINY_RIG, spacing=[0.15, 0.15]), demo / "animated.lf", spp=2, frames=4,
            references=False, progress=False, codec="h264", crf=18, pix_fmt="yuv444p")
    return work


@pytest.mark.parametrize("block", RUNNABLE, ids=[f"{b['lang']}-line{b['line']}" for b in RUNNABLE])
def test_block_runs(block, demo_folder):
    suffix = ".py" if block["lang"] == "python" else ".sh"
    script = demo_folder / f"readme_line{block['line']}{suffix}"
    script.write_text(block["code"], encoding="utf-8")
    if block["lang"] == "python":
        cmd = [sys.executable, str(script)]
    else:
        cmd = ["bash", "-e", "-o", "pipefail", str(script)]
    env = dict(os.environ)
    # `lfplay` and `python` as this interpreter's environment has them
    env["PATH"] = os.pathsep.join([str(Path(sys.executable).parent), env.get("PATH", "")])
    env.setdefault("LFPLAY_THREADS", "2")
    r = subprocess.run(cmd, cwd=demo_folder, env=env, capture_output=True, text=True, timeout=TIMEOUT_S)
    assert r.returncode == 0, (f"README.md line {block['line']} ({block['lang']}) exited {r.returncode}\n"
                               f"--- stdout\n{r.stdout[-3000:]}\n--- stderr\n{r.stderr[-3000:]}")


def test_benchmark_results_table_regenerates(tmp_path):
    """``benchmarks/report.py SUMMARY --update-readme`` rewrites only what lies between the
    markers of benchmarks/README.md, the same way twice, and names the machine."""
    sys.path.insert(0, str(README.parent))
    from benchmarks import report

    readme = tmp_path / "README.md"
    readme.write_text((README.parent / "benchmarks" / "README.md").read_text(encoding="utf-8"), encoding="utf-8")
    summary = {"quick": True, "total_seconds": 1.0, "section_seconds": {"speed": 1.0},
               "machine": {"cpu": "Test CPU", "nproc": 2, "mem_gb": 1.0, "versions": {}},
               "speedup_vs_numpy_reference": 21.0, "goals": {"speedup_vs_numpy_reference": {"goal": ">= 20", "value": 21.0,
                                                                                           "met": True}}}
    path = tmp_path / "summary.json"
    path.write_text(json.dumps(summary), encoding="utf-8")
    assert report.main([str(path), "--update-readme", "--readme", str(readme)]) == 0
    once = readme.read_text(encoding="utf-8")
    assert report.main([str(path), "--update-readme", "--readme", str(readme)]) == 0
    assert readme.read_text(encoding="utf-8") == once
    inside = once.split(report.TABLE_BEGIN)[1].split(report.TABLE_END)[0]
    assert "Test CPU" in inside and "| `speedup_vs_numpy_reference` | 21.00x | >= 20 | yes |" in inside
    assert "not run" in inside  # keys the run did not measure
    before = (README.parent / "benchmarks" / "README.md").read_text(encoding="utf-8")
    assert once.split(report.TABLE_BEGIN)[0] == before.split(report.TABLE_BEGIN)[0]
    assert once.split(report.TABLE_END)[1] == before.split(report.TABLE_END)[1]
