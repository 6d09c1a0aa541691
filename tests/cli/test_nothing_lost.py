"""Nothing lost, round two: every writing command judges the path the system will write
(symbolic links and ``..`` resolved), never writes on, around or inside its own input, and
replaces only what lfplay wrote (``--force``: a regular file outside every asset); inputs
that ask for unbounded work are refused before they allocate, naming the field."""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))

from test_safety import (RIG, asset, cli, good, grid_folder, manifest, path_json, refused,  # noqa: E402, F401
                         set_manifest, snapshot, user_folder, write_asset)  # asset, good: the same fixtures


# ------------------------------------------------------------- symbolic links and ..
def test_a_symlink_and_dotdot_do_not_defeat_the_guard(capsys, tmp_path, monkeypatch, good):
    monkeypatch.chdir(tmp_path)
    src = grid_folder(tmp_path / "views")
    (tmp_path / "real" / "inner").mkdir(parents=True)
    os.symlink("real/inner", "slink")  # slink/.. is real/, not tmp_path
    victim = user_folder(tmp_path / "real" / "victim")
    (tmp_path / "real" / "v.mp4").write_bytes(b"my video")
    refused(capsys, "not an lfplay asset", "import", "grid", src, "--out", "slink/../victim")
    refused(capsys, "did not write", "play", good, "--path", path_json(tmp_path), "--out", "slink/../v.mp4",
            "--size", "8x8")
    refused(capsys, "not an lfplay asset", "play", good, "--path", path_json(tmp_path), "--out", "slink/../victim",
            "--size", "8x8")
    assert snapshot(tmp_path / "real" / "victim") == victim and (tmp_path / "real" / "v.mp4").read_bytes() == b"my video"
    # a new name through the link is written where the system puts it, beside the link's target
    rc, out, err = cli(capsys, "import", "grid", src, "--out", "slink/../new.lf")
    assert rc == 0, err
    assert (tmp_path / "real" / "new.lf" / "lightfield.json").is_file() and not (tmp_path / "new.lf").exists()


def test_eval_json_and_save_follow_the_out_rule(capsys, tmp_path, asset):
    other = write_asset(tmp_path / "other.lf")
    before = snapshot(asset), snapshot(other)
    for force in ([], ["--force"]):  # the asset's own files: never, with or without --force
        refused(capsys, "source", "eval", asset, "--json", asset / "lightfield.json", *force)
        refused(capsys, "source", "eval", asset, "--save", asset / "frames", *force)
    refused(capsys, "did not write", "eval", asset, "--json", other / "lightfield.json")
    refused(capsys, "inside the lfplay asset", "eval", asset, "--json", other / "lightfield.json", "--force")
    assert (snapshot(asset), snapshot(other)) == before
    mine = tmp_path / "mine.json"
    mine.write_text("my numbers")
    refused(capsys, "did not write", "eval", asset, "--focus", "plane", "--json", mine)
    assert mine.read_text() == "my numbers"
    keep = user_folder(tmp_path / "pics")
    refused(capsys, "not an lfplay asset", "eval", asset, "--focus", "plane", "--save", tmp_path / "pics")
    assert snapshot(tmp_path / "pics") == keep
    # new paths, then lfplay's own again without --force, then a user's file with --force
    for _ in range(2):
        rc, out, err = cli(capsys, "eval", asset, "--focus", "plane", "--json", tmp_path / "e.json",
                           "--save", tmp_path / "imgs")
        assert rc == 0, err
    assert json.loads((tmp_path / "e.json").read_text())["rows"]
    assert (tmp_path / "imgs" / "between__plane.png").is_file()
    assert cli(capsys, "eval", asset, "--focus", "plane", "--json", mine, "--force")[0] == 0
    assert json.loads(mine.read_text())["format"] == "lfplay.eval"
    assert not [p for p in tmp_path.iterdir() if ".writing-" in p.name or ".tmp" in p.name]


def test_force_never_writes_inside_the_input(capsys, tmp_path, asset):
    before = snapshot(asset)
    refused(capsys, "inside the source", "play", asset, "--path", path_json(tmp_path), "--out", asset / "frames",
            "--size", "8x8", "--force")
    assert snapshot(asset) == before
    src = grid_folder(tmp_path / "src")
    (src / "images").mkdir()
    (src / "images" / "x.txt").write_text("input")
    before = snapshot(src)
    for out in (src / "images", src / "new.lf"):
        refused(capsys, "inside the source", "import", "grid", src, "--out", out, "--force")
    assert snapshot(src) == before


def test_demo_and_capture_blender_write_only_into_their_own_folders(capsys, tmp_path):
    before = user_folder(tmp_path / "mine")
    refused(capsys, "not a folder lfplay demo made", "demo", "--out", tmp_path / "mine")
    blend = tmp_path / "s.blend"
    blend.write_bytes(b"blend")
    refused(capsys, "not a capture-blender folder", "capture-blender", blend, "--rig", "planar-3x3",
            "--out", tmp_path / "mine")
    assert snapshot(tmp_path / "mine") == before
    from lfplay.capture.blender_cluster import _TMP_NAME

    assert _TMP_NAME.fullmatch("cam_00_00.lfplay-tmp-4242.exr") and _TMP_NAME.fullmatch(".capture.json.lfplay-tmp-7")
    for user in ("report.tmp-final.docx", "notes.tmp-1", "a.lfplay-tmp-x.png", "lfplay-tmp-12"):
        assert not _TMP_NAME.fullmatch(user), user


def _dead_pid() -> int:
    pid = 4_000_000
    while True:
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            return pid
        except PermissionError:
            pass
        pid -= 1


def test_leftovers_of_killed_writers_are_named_by_info_and_removed_by_the_next_write(capsys, tmp_path, asset):
    dead = tmp_path / f".a.lf.writing-{_dead_pid()}"
    (dead / "frames").mkdir(parents=True)
    live = tmp_path / f".a.lf.writing-{os.getppid()}"  # a writer still running: kept
    live.mkdir()
    mine = tmp_path / ".a.lf.writing-notapid"  # not lfplay's shape: never touched
    mine.mkdir()
    rc, out, err = cli(capsys, "info", asset)
    assert rc == 0 and "leftovers: 1" in out and dead.name in out, out
    src = grid_folder(tmp_path / "views")
    assert cli(capsys, "import", "grid", src, "--out", asset)[0] == 0
    assert not dead.exists() and mine.is_dir() and live.is_dir()
    assert "leftovers:" not in cli(capsys, "info", asset)[1]


def test_tilde_is_expanded_where_a_shell_would_not_have(capsys, tmp_path, monkeypatch):
    home = tmp_path / "home"
    before = user_folder(home)
    monkeypatch.setenv("HOME", str(home))
    work = tmp_path / "work"
    work.mkdir()
    monkeypatch.chdir(work)
    src = grid_folder(tmp_path / "views")
    refused(capsys, "not an lfplay asset", "import", "grid", src, "--out", "~")
    refused(capsys, "not an lfplay asset", "import", "grid", src, "--out=~")
    assert not (work / "~").exists() and snapshot(home) == before
    assert cli(capsys, "import", "grid", src, "--out", "~/x.lf")[0] == 0
    assert (home / "x.lf" / "lightfield.json").is_file() and not (work / "~").exists()


# ------------------------------------------------------------------------ input bombs
def test_a_huge_rig_resolution_is_refused_naming_the_field(capsys, tmp_path):
    for res in ([16384, 16384], [100000, 100000]):
        (tmp_path / "rig.json").write_text(json.dumps(dict(RIG, resolution=res)))
        refused(capsys, "resolution", "capture", "plane", "--rig", tmp_path / "rig.json", "--out", tmp_path / "o")
    (tmp_path / "rig.json").write_text(json.dumps(dict(RIG, nx=40, ny=40, resolution=[4096, 4096])))
    refused(capsys, "1600 cameras of 4096x4096 px in one atlas", "capture", "plane", "--rig", tmp_path / "rig.json",
            "--out", tmp_path / "o")
    assert not (tmp_path / "o").exists()


def test_output_size_is_capped_and_the_flag_raises_it(capsys, tmp_path, good):
    p = path_json(tmp_path, 0.1)
    for extra in ([], ["--stereo"]):
        refused(capsys, "--max-pixels", "play", good, "--path", p, "--out", tmp_path / "o.mp4", "--size",
                "16384x16384", *extra)
    refused(capsys, "--size", "eval", good, "--size", "16384x16384")
    refused(capsys, "limit of 10 output pixels", "play", good, "--path", p, "--out", tmp_path / "o.mp4", "--size",
            "8x8", "--max-pixels", "10")
    rc, out, err = cli(capsys, "play", good, "--path", p, "--out", tmp_path / "o.mp4", "--size", "8x8",
                       "--max-pixels", "64")
    assert rc == 0, err


def test_json_values_are_counted_before_parsing(capsys, tmp_path, asset, monkeypatch):
    m = manifest(asset)
    m["junk"] = [0] * 5000
    set_manifest(asset, m)
    monkeypatch.setenv("LFPLAY_MAX_JSON_VALUES", "2000")
    err = refused(capsys, "LFPLAY_MAX_JSON_VALUES", "info", asset)
    assert "in junk" in err and "lightfield.json" in err
    monkeypatch.setenv("LFPLAY_MAX_JSON_VALUES", "100000")
    assert cli(capsys, "info", asset)[0] == 0


def test_keyframes_transforms_frames_and_cameras_are_capped(capsys, tmp_path, good, monkeypatch):
    kfs = [{"t": i * 0.1, "position": [0, 0, 2.0], "look_at": [0, 0, 0]} for i in range(20)]
    (tmp_path / "p.json").write_text(json.dumps({"keyframes": kfs}))
    monkeypatch.setenv("LFPLAY_MAX_KEYFRAMES", "10")
    refused(capsys, "keyframes: keyframe count", "play", good, "--path", tmp_path / "p.json", "--out",
            tmp_path / "o.mp4", "--size", "8x8")
    src = tmp_path / "t"
    src.mkdir()
    frames = [{"file_path": f"f{i}.png", "transform_matrix": np.eye(4).tolist()} for i in range(5)]
    (src / "transforms.json").write_text(json.dumps({"camera_angle_x": 0.7, "frames": frames}))
    monkeypatch.setenv("LFPLAY_MAX_CAMERAS", "3")
    refused(capsys, "frames", "import", "transforms", src, "--out", tmp_path / "o")
    refused(capsys, "cameras: camera count", "info", good)


def test_a_video_index_reads_no_more_packets_than_the_manifest_has_frames(tmp_path, monkeypatch):
    from lfplay.asset.reader import read_asset

    a = write_asset(tmp_path / "v.lf", frames=6, enc="video")
    asset = read_asset(a)
    info = dict(asset.color_video, frame_count=2)
    info.pop("crc32", None)
    import av

    seen = []
    real = av.container.InputContainer.demux

    def demux(self, *a, **k):
        for p in real(self, *a, **k):
            seen.append(p)
            yield p

    monkeypatch.setattr(av.container.InputContainer, "demux", demux)
    from lfplay.asset.video import VideoReader

    r = VideoReader(asset.color_files[0], info)
    assert r.readable == 2 and len(seen) <= 2 + 16
    seen.clear()
    monkeypatch.setenv("LFPLAY_MAX_VIDEO_PACKETS", "3")
    r = VideoReader(asset.color_files[0], dict(info, frame_count=6))
    assert len(seen) <= 4 and r.readable <= 3
    asset.files.close()


# ----------------------------------------------------------------- values refused
@pytest.mark.parametrize("field,value,needle", [
    ("focus_distance", float("nan"), "focus_distance: expected a finite number"),
    ("focus_distance", -1.0, "focus_distance: expected a positive"),
    ("focus_distance", "far", "focus_distance: expected a number"),
    ("probes", "x", "probes: expected a JSON object"),
    ("probes", {"format": "lfplay.probes", "layout": "cloud"}, "probes.layout"),
    ("probes", {"format": "lfplay.probes", "layout": "points", "positions": [[0, 0, "a"]], "frames": 1},
     "probes.positions[0]"),
    ("probes", {"format": "lfplay.probes", "layout": "points", "positions": [[0, 0, 0]], "frames": 0},
     "probes.frames"),
])
def test_manifest_values_are_refused_naming_the_field(capsys, asset, field, value, needle):
    m = manifest(asset)
    m[field] = value
    text = json.dumps(m).replace("NaN", "NaN")
    (asset / "lightfield.json").write_text(text)
    refused(capsys, needle, "info", asset)
