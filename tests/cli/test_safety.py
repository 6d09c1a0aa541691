"""Nothing lost, nothing outside, nothing unbounded.

In every case the CLI exits 2 with a one-line message naming the file, field,
value or limit, the user's files are intact, nothing is written outside the target, and
each resource bomb is refused before it allocates (peak memory of a fresh process, measured
with ``resource.getrusage``, stays under 500 MB). An injected bug still exits 1.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import textwrap
import threading
import zlib
from pathlib import Path

import numpy as np
import pytest
import synthetic

import lfplay
from lfplay import Error
from lfplay.asset.images import write_exr, write_png
from lfplay.asset.outputs import MARK
from lfplay.asset.reader import read_asset
from lfplay.asset.writer import AssetWriter
from lfplay.cli.app import main
from lfplay.geometry.rig import load_rig

RIG = {"kind": "planar", "nx": 2, "ny": 2, "spacing": [0.1, 0.1], "resolution": [8, 8], "fov_y_deg": 40.0,
       "position": [0, 0, 2], "look_at": [0, 0, 0]}
ROOT = Path(__file__).resolve().parents[2]
MB = 1024 * 1024


def write_asset(out, frames=1, enc="png", mark=0, depth=True, **kw):
    """A 2x2, 8 px asset; ``mark`` is stored in the manifest and painted into every colour tile."""
    rig = load_rig(RIG)
    with AssetWriter(out, rig.cameras, rig.surface, rig_spec=rig.spec, fps=10.0, color_encoding=enc,
                     scene={"mark": mark}, **kw) as wr:
        for _ in range(frames):
            col, dep = synthetic.capture(rig)
            col[:] = mark / 255.0
            dep[:] = 1.0 + mark
            wr.add_frame(col, dep if depth else None)
        wr.add_reference("between", rig.cameras[0], np.full((8, 8, 3), 0.5, np.float32))
    return Path(out)


@pytest.fixture(scope="module")
def good(tmp_path_factory):
    return write_asset(tmp_path_factory.mktemp("good") / "a.lf")


@pytest.fixture
def asset(good, tmp_path):
    p = tmp_path / "a.lf"
    shutil.copytree(good, p)
    return p


def cli(capsys, *args):
    """(exit code, stdout, stderr) of ``lfplay ARGS`` run in this process."""
    rc = main([str(a) for a in args])
    out, err = capsys.readouterr()
    return rc, out, err


def refused(capsys, needle, *args):
    rc, out, err = cli(capsys, *args)
    assert rc == 2, (rc, out, err)
    assert err.startswith("lfplay: error: ") and err.count("\n") == 1 and "Traceback" not in err, err
    assert needle.lower() in err.lower(), err
    return err


def snapshot(folder: Path) -> dict:
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


def user_folder(p: Path) -> dict:
    p.mkdir(parents=True, exist_ok=True)
    (p / "notes.txt").write_text("my notes")
    (p / "sub").mkdir(exist_ok=True)
    (p / "sub" / "data.csv").write_text("1,2,3")
    return snapshot(p)


def grid_folder(p: Path, n=3, size=8, name="{r:02d}_{c:02d}.png") -> Path:
    p.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(0)
    for r in range(n):
        for c in range(n):
            write_png(p / name.format(r=r, c=c), rng.random((size, size, 3)))
    return p


def manifest(p):
    return json.loads((p / "lightfield.json").read_text())


def set_manifest(p, m):
    (p / "lightfield.json").write_text(json.dumps(m))


def path_json(tmp_path, t1=1.0):
    p = tmp_path / "path.json"
    kfs = [{"t": 0.0, "position": [0, 0, 2.0], "look_at": [0, 0, 0]},
           {"t": t1, "position": [0.05, 0, 2.0], "look_at": [0, 0, 0]}]
    p.write_text(json.dumps({"keyframes": kfs if t1 > 0 else kfs[:1]}))
    return p


# ------------------------------------------------------------------- outputs lose nothing
def test_out_onto_a_user_folder_is_refused_unless_force(capsys, tmp_path):
    src = grid_folder(tmp_path / "views")
    before = user_folder(tmp_path / "project")
    refused(capsys, "not an lfplay asset", "import", "grid", src, "--out", tmp_path / "project")
    assert snapshot(tmp_path / "project") == before
    (tmp_path / "rig.json").write_text(json.dumps(RIG))
    refused(capsys, "--force", "capture", "plane", "--rig", tmp_path / "rig.json", "--out", tmp_path / "project")
    refused(capsys, "not an lfplay asset", "pack", src, "--rig", tmp_path / "rig.json", "--out", tmp_path / "project")
    assert snapshot(tmp_path / "project") == before
    rc, out, err = cli(capsys, "import", "grid", src, "--out", tmp_path / "project", "--force")
    assert rc == 0, err
    assert read_asset(tmp_path / "project").rig_spec["format"] == "grid"
    # an lfplay asset is replaced without --force, and an empty folder too
    rc, out, err = cli(capsys, "import", "grid", src, "--out", tmp_path / "project", "--spacing", "0.02")
    assert rc == 0, err
    (tmp_path / "empty").mkdir()
    assert cli(capsys, "import", "grid", src, "--out", tmp_path / "empty")[0] == 0


def test_out_never_the_source_or_a_folder_holding_it_even_with_force(capsys, tmp_path):
    src = grid_folder(tmp_path / "proj" / "views")
    before = snapshot(tmp_path / "proj")
    for out in (src, tmp_path / "proj", tmp_path):
        for force in ([], ["--force"]):
            refused(capsys, "source", "import", "grid", src, "--out", out, *force)
            refused(capsys, "source", "import", "hci", src, "--out", out, *force)
    assert snapshot(tmp_path / "proj") == before
    # an asset is the source of `play`: its frames folder may not replace it
    a = write_asset(tmp_path / "a.lf")
    before = snapshot(a)
    refused(capsys, "source", "play", a, "--path", path_json(tmp_path), "--out", a, "--size", "8x8", "--force")
    assert snapshot(a) == before


def test_out_onto_a_regular_file_and_onto_the_cwd_or_root(capsys, tmp_path, monkeypatch):
    src = grid_folder(tmp_path / "views")
    f = tmp_path / "keep.txt"
    f.write_text("precious")
    refused(capsys, "a file lfplay did not write", "import", "grid", src, "--out", f)
    (tmp_path / "rig.json").write_text(json.dumps(RIG))
    refused(capsys, "a file lfplay did not write", "pack", src, "--rig", tmp_path / "rig.json", "--out", f)
    assert f.read_text() == "precious"
    work = tmp_path / "work"
    work.mkdir()
    monkeypatch.chdir(work)
    for out in (".", "/", str(tmp_path)):
        refused(capsys, "refusing to replace", "import", "grid", src, "--out", out, "--force")
    assert f.read_text() == "precious" and src.is_dir() and work.is_dir()


def test_play_frames_folder_is_marked_and_a_user_folder_is_not_emptied(capsys, tmp_path, good):
    path = path_json(tmp_path, 0.1)
    before = user_folder(tmp_path / "frames")
    refused(capsys, "not an lfplay asset", "play", good, "--path", path, "--out", tmp_path / "frames", "--size", "8x8")
    assert snapshot(tmp_path / "frames") == before
    rc, out, err = cli(capsys, "play", good, "--path", path, "--out", tmp_path / "new", "--size", "8x8", "--fps", "10")
    assert rc == 0, err
    assert (tmp_path / "new" / MARK).is_file() and len(list((tmp_path / "new").glob("frame_*.png"))) == 2
    rc, out, err = cli(capsys, "play", good, "--path", path, "--out", tmp_path / "new", "--size", "8x8")
    assert rc == 0, err  # lfplay's own frames folder is replaced
    # a video lfplay wrote may be replaced; a file it did not write may not
    assert cli(capsys, "play", good, "--path", path, "--out", tmp_path / "o.mp4", "--size", "8x8")[0] == 0
    assert cli(capsys, "play", good, "--path", path, "--out", tmp_path / "o.mp4", "--size", "8x8")[0] == 0
    (tmp_path / "mine.mp4").write_bytes(b"not lfplay's")
    refused(capsys, "did not write", "play", good, "--path", path, "--out", tmp_path / "mine.mp4", "--size", "8x8")
    assert (tmp_path / "mine.mp4").read_bytes() == b"not lfplay's"


def test_a_broken_new_asset_never_replaces_the_old_one(tmp_path):
    a = write_asset(tmp_path / "a.lf", mark=7)
    before = snapshot(a)
    rig = load_rig(RIG)
    with pytest.raises(Error, match="new asset is not valid.*previous asset.*kept"):
        with AssetWriter(a, rig.cameras, rig.surface, fps=10.0) as wr:
            col, dep = synthetic.capture(rig)
            wr.add_frame(col, np.full_like(dep, np.nan))  # all depth invalid: no depth range, the reader refuses it
    assert snapshot(a) == before
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # no temporary folder left


def test_library_writer_refuses_a_user_folder_unless_permitted(tmp_path):
    from lfplay.asset.outputs import permit

    before = user_folder(tmp_path / "mine")
    rig = load_rig(RIG)
    with pytest.raises(Error, match="not an lfplay asset"):
        with AssetWriter(tmp_path / "mine", rig.cameras, rig.surface):
            pass
    assert snapshot(tmp_path / "mine") == before
    with permit(tmp_path / "mine"):
        write_asset(tmp_path / "mine")
    assert read_asset(tmp_path / "mine").frames == 1


# ------------------------------------------------------------------------ contained paths
@pytest.mark.parametrize("name", ["../../escaped", "/tmp/abs_escaped", "a/b", "..", "x\x00y"])
def test_reference_names_cannot_write_outside_eval_save(capsys, asset, tmp_path, name):
    m = manifest(asset)
    m["references"][0]["name"] = name
    set_manifest(asset, m)
    save = tmp_path / "save"
    refused(capsys, "references[0].name", "eval", asset, "--save", save)
    refused(capsys, "references[0].name", "info", asset)
    assert not save.exists() and not (tmp_path.parent / "escaped").exists() and not Path("/tmp/abs_escaped").exists()


@pytest.mark.parametrize("where,value,needle", [
    ("color", "../../../etc/passwd", "escapes"), ("color", "/etc/passwd", "escapes"),
    ("color", "frames/a\x00b.png", "control character"), ("ref", "../a.lf/references/between.png", "escapes"),
])
def test_info_refuses_file_paths_that_escape(capsys, asset, where, value, needle):
    m = manifest(asset)
    if where == "color":
        m["color"]["files"][0] = value
    else:
        m["references"][0]["color"] = value
    set_manifest(asset, m)
    refused(capsys, needle, "info", asset)


def test_symlinks_out_of_the_asset_and_link_loops_are_not_followed(capsys, asset, tmp_path):
    outside = tmp_path / "outside.png"
    shutil.copy(asset / "frames" / "color_000000.png", outside)
    f = asset / "frames" / "color_000000.png"
    f.unlink()
    f.symlink_to(outside)
    refused(capsys, "symbolic link", "info", asset)
    f.unlink()
    (asset / "frames" / "loop").symlink_to(asset / "frames" / "loop")
    m = manifest(asset)
    m["color"]["files"][0] = "frames/loop"
    set_manifest(asset, m)
    refused(capsys, "symbolic link", "info", asset)
    # a linked folder on the way is refused too
    shutil.move(asset / "references", tmp_path / "refs")
    (asset / "references").symlink_to(tmp_path / "refs")
    m["color"]["files"][0] = "frames/color_000000.png"
    shutil.copy(outside, f)
    set_manifest(asset, m)
    refused(capsys, "symbolic link", "info", asset)


# ----------------------------------------------------------------------- consistent reads
def race(tmp_path, rounds: int) -> tuple[int, int]:
    """A writer swapping two versions of one asset while a reader opens and decodes it:
    (consistent reads, reads that failed cleanly). Asserts the reader never saw a mix."""
    out = tmp_path / "race.lf"
    write_asset(out, mark=1)
    stop = threading.Event()
    errors = []

    def writer():
        k = 1
        try:
            while not stop.is_set():
                k = 3 - k
                write_asset(out, mark=k)
        except BaseException as e:  # surfaced by the assert below
            errors.append(e)

    t = threading.Thread(target=writer)
    t.start()
    ok = failed = 0
    try:
        for _ in range(rounds):
            try:
                a = read_asset(out)
                mark = a.scene["mark"]
                col = a.load_color(0)
                dep = a.load_depth(0)
                ref = a.references[0].load()
            except Error as e:
                assert "replaced or deleted while it was open" in str(e) or "not found" in str(e), e
                failed += 1
                continue
            assert np.all(np.round(col * 255) == mark), "colour from another version than the manifest"
            assert np.all(dep == 1.0 + mark), "depth from another version than the manifest"
            assert ref.shape == (8, 8, 3)
            ok += 1
    finally:
        stop.set()
        t.join()
    assert not errors, errors
    return ok, failed


def test_reader_never_sees_a_mix_of_two_versions(tmp_path):
    ok, failed = race(tmp_path, 60)
    assert ok > 0


def test_an_open_asset_keeps_its_version_until_closed_then_it_is_swept(tmp_path):
    p = write_asset(tmp_path / "a.lf", frames=2, mark=3)
    a = read_asset(p)
    write_asset(p, frames=2, mark=9)  # replaced while `a` is open: the old version is set aside, not deleted
    assert np.all(np.round(a.load_color(1) * 255) == 3) and np.all(a.load_depth(1) == 4.0)
    assert np.all(np.round(read_asset(p).load_color(1) * 255) == 9)
    assert len(list(tmp_path.glob(".a.lf.old-*"))) == 1
    a.files.close()
    del a
    write_asset(p, frames=2, mark=5)  # the next write sweeps versions no reader holds
    assert not list(tmp_path.glob(".a.lf.old-*")) and sorted(q.name for q in tmp_path.iterdir()) == ["a.lf"]


def test_an_open_video_asset_keeps_reading_its_version_after_a_swap(tmp_path):
    a_path = write_asset(tmp_path / "v.lf", frames=2, enc="video", codec="ffv1", mark=3)
    a = read_asset(a_path)
    write_asset(a_path, frames=2, enc="video", codec="ffv1", mark=9)  # swapped, the old one deleted
    assert np.all(np.round(a.load_color(1) * 255) == 3)
    from lfplay.asset.stream import StreamReader

    with StreamReader(a) as r:  # the background decoder reads the pinned (old) file too
        assert np.all(np.round(r.frame(1).color * 255) == 3)
    assert np.all(np.round(read_asset(a_path).load_color(1) * 255) == 9)


# ---------------------------------------------------------------------- bounded by design
# the peak of this process only: Linux keeps ru_maxrss across exec (a child forked from a big
# pytest process reports the parent's size), while VmHWM belongs to the new address space
BOMB = textwrap.dedent("""
    import resource, sys
    from lfplay.cli.app import main
    rc = main(sys.argv[1:])
    try:
        hwm = [ln for ln in open("/proc/self/status") if ln.startswith("VmHWM:")][0].split()[1]
        print("PEAK_MB", int(hwm) / 1024)
    except (OSError, IndexError):
        print("PEAK_MB", resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024)
    sys.exit(rc)
""")


def bomb(*args, env=None):
    """Run ``lfplay ARGS`` in a fresh process: (exit code, stderr, peak resident MB)."""
    p = subprocess.run([sys.executable, "-c", BOMB, *map(str, args)], capture_output=True, text=True, timeout=300,
                       cwd=ROOT, env={**os.environ, **(env or {})})
    peak = float(p.stdout.split("PEAK_MB")[-1]) if "PEAK_MB" in p.stdout else float("inf")
    return p.returncode, p.stderr, peak


def huge_png(path: Path, w: int, h: int) -> None:
    """A valid all-black w x h RGB PNG, streamed (never held in memory)."""
    def chunk(kind, data):
        return len(data).to_bytes(4, "big") + kind + data + zlib.crc32(kind + data).to_bytes(4, "big")

    z = zlib.compressobj(1)
    row = b"\x00" * (1 + 3 * w)
    with open(path, "wb") as f:
        f.write(b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", w.to_bytes(4, "big") + h.to_bytes(4, "big") + b"\x08\x02\x00\x00\x00"))
        buf = []
        for _ in range(h):
            buf.append(z.compress(row))
        buf.append(z.flush())
        f.write(chunk(b"IDAT", b"".join(buf)))
        f.write(chunk(b"IEND", b""))


def test_bomb_atlas_larger_than_the_manifest_is_refused_before_decoding(tmp_path):
    a = write_asset(tmp_path / "a.lf")
    huge_png(a / "frames" / "color_000000.png", 13000, 13000)
    rc, err, peak = bomb("play", a, "--path", path_json(tmp_path, 0.0), "--out", tmp_path / "o.mp4", "--size", "8x8")
    assert rc == 2 and "13000x13000" in err and "expected 16x16" in err, err
    assert peak < 500, peak


def test_exr_and_video_headers_are_checked_against_the_manifest(capsys, tmp_path):
    a = write_asset(tmp_path / "a.lf")
    write_exr(a / "frames" / "depth_000000.exr", {"Z": np.ones((64, 64), np.float32)})
    with pytest.raises(Error, match=r"depth_000000.exr: image is 64x64 px, expected 16x16"):
        read_asset(a).load_depth(0)
    v = write_asset(tmp_path / "v.lf", frames=2, enc="video", codec="ffv1")
    rig = load_rig(dict(RIG, resolution=[16, 16]))
    with AssetWriter(tmp_path / "big.lf", rig.cameras, rig.surface, fps=10.0, color_encoding="video", codec="ffv1") as w:
        for _ in range(2):
            w.add_frame(*synthetic.capture(rig))
    shutil.copy(tmp_path / "big.lf" / "frames" / "color.mkv", v / "frames" / "color.mkv")
    with pytest.raises(Error, match=r"color.mkv: video is 32x32 px, the manifest says 16x16"):
        read_asset(v).load_color(0)


@pytest.mark.parametrize("case", ["rig", "fps", "duration", "csv", "json", "hci_cams", "hci_disp"])
def test_bombs_are_refused_before_they_allocate(tmp_path, case, good):
    out = tmp_path / "o.mp4"
    if case == "rig":
        (tmp_path / "rig.json").write_text(json.dumps(dict(RIG, nx=100000, ny=100000)))
        args, needle = ("capture", "plane", "--rig", tmp_path / "rig.json", "--out", tmp_path / "b.lf"), "LFPLAY_MAX_CAMERAS"
    elif case == "fps":
        args, needle = ("play", good, "--path", path_json(tmp_path), "--out", out, "--fps", "1e12"), "LFPLAY_MAX_FRAMES"
    elif case == "duration":
        args, needle = ("play", good, "--path", path_json(tmp_path, 1e12), "--out", out), "LFPLAY_MAX_FRAMES"
    elif case == "csv":
        p = tmp_path / "trace.csv"
        with open(p, "wb") as f:
            f.truncate(300 * MB)
        args, needle = ("play", good, "--path", p, "--out", out), "LFPLAY_MAX_FILE_BYTES"
    elif case == "json":
        p = tmp_path / "deep.json"
        p.write_text("[" * 100000 + "]" * 100000)
        args, needle = ("play", good, "--path", p, "--out", out), "LFPLAY_MAX_JSON_DEPTH"
    else:
        hci = tmp_path / "hci"
        hci.mkdir()
        cams = 100000 if case == "hci_cams" else 9
        disp = "1000000" if case == "hci_disp" else "3"
        (hci / "parameters.cfg").write_text(HCI_CFG.format(n=cams, lo=f"-{disp}", hi=disp))
        args = ("import", "hci", hci, "--out", tmp_path / "h.lf")
        needle = "LFPLAY_MAX_CAMERAS" if case == "hci_cams" else "frustum_disp_min/max"
    rc, err, peak = bomb(*args)
    assert rc == 2 and needle in err and err.count("\n") == 1, err
    assert peak < 500, peak


def test_limits_are_raised_by_their_environment_variable(tmp_path, good, monkeypatch, capsys):
    (tmp_path / "rig.json").write_text(json.dumps(dict(RIG, nx=30, ny=30)))
    monkeypatch.setenv("LFPLAY_MAX_CAMERAS", "100")
    refused(capsys, "exceeds the limit of 100 cameras (set LFPLAY_MAX_CAMERAS to raise it)",
            "capture", "plane", "--rig", tmp_path / "rig.json", "--out", tmp_path / "b.lf")
    monkeypatch.setenv("LFPLAY_MAX_CAMERAS", "lots")
    refused(capsys, "LFPLAY_MAX_CAMERAS: expected a positive integer", "capture", "plane", "--rig",
            tmp_path / "rig.json", "--out", tmp_path / "b.lf")
    monkeypatch.setenv("LFPLAY_MAX_CAMERAS", "1000")
    assert load_rig(dict(RIG, nx=30, ny=30)).cameras


HCI_CFG = """[intrinsics]
image_resolution_x_px = 16
image_resolution_y_px = 16
focal_length_mm = 100
sensor_size_mm = 35
[extrinsics]
num_cams_x = {n}
num_cams_y = {n}
baseline_mm = 90
focus_distance_m = 3.5
[meta]
frustum_disp_min = {lo}
frustum_disp_max = {hi}
"""


# ------------------------------------------------------------------ bad input is exit 2
@pytest.mark.parametrize("field,value,needle", [
    ("references", 5, "references: expected a list"), ("depth_proxies", 5, "depth_proxies: expected a list"),
    ("references", [7], "references[0]: expected a JSON object"), ("cameras", "x", "cameras: expected list"),
])
def test_manifest_fields_of_the_wrong_type(capsys, asset, field, value, needle):
    m = manifest(asset)
    m[field] = value
    set_manifest(asset, m)
    refused(capsys, needle, "info", asset)


def test_max_rel_error_as_a_string(capsys, tmp_path):
    a = write_asset(tmp_path / "v.lf", enc="video", codec="ffv1", depth_encoding="ffv1")
    m = manifest(a)
    m["depth"]["quantisation"]["max_rel_error"] = "tiny"
    set_manifest(a, m)
    refused(capsys, "max_rel_error: expected a number", "info", a)


def test_api_arguments_of_the_wrong_kind_are_errors(good):
    player = lfplay.open(good)
    pose = player.default_pose
    from lfplay.geometry.camera import Intrinsics

    for kw, needle in (({"threads": "x"}, "threads"),
                       ({"intrinsics": Intrinsics(100000, 100000, 1e5, 1e5, 5e4, 5e4)}, "intrinsics.width")):
        with pytest.raises(Error, match=needle):
            player.render(pose, width=8, height=8, **kw)
    with pytest.raises(Error, match="ipd"):
        player.render_stereo(pose, ipd="0.06", width=8, height=8)
    q = lfplay.Pose((0, 0, 2), (1e308, 1e308, 0, 0)).orientation
    assert np.allclose(q, [2**-0.5, 2**-0.5, 0, 0])
    anim = lfplay.open(write_asset(good.parent / "anim.lf", frames=3))
    with pytest.raises(Error, match="beyond any frame index"):
        anim.frame_index(1e308)
    with pytest.raises(Error, match="beyond any frame index"):
        anim.render(pose, width=8, height=8, t=1e308)


def test_transforms_camera_angle_zero_and_non_numeric_hci_config(capsys, tmp_path):
    src = tmp_path / "t"
    src.mkdir()
    write_png(src / "f0.png", np.zeros((8, 8, 3)))
    (src / "transforms.json").write_text(json.dumps({"camera_angle_x": 0, "frames": [
        {"file_path": "f0.png", "transform_matrix": np.eye(4).tolist()}]}))
    refused(capsys, "camera_angle_x: expected a field of view", "import", "transforms", src, "--out", tmp_path / "o")
    hci = tmp_path / "hci"
    hci.mkdir()
    (hci / "parameters.cfg").write_text(HCI_CFG.format(n=9, lo="-3", hi="lots"))
    refused(capsys, "frustum_disp_max: expected a number, got 'lots'", "import", "hci", hci, "--out", tmp_path / "o")
    (hci / "parameters.cfg").write_text(HCI_CFG.format(n="nine", lo="-3", hi="3"))
    refused(capsys, "num_cams_x: expected a number", "import", "hci", hci, "--out", tmp_path / "o")


def test_an_injected_internal_bug_still_exits_1(capsys, good, monkeypatch):
    import lfplay.asset.reader as reader

    def buggy(*a, **k):
        return 1 / 0

    monkeypatch.setattr(reader, "_parse", buggy)
    rc, out, err = cli(capsys, "info", good)
    assert rc == 1 and "internal error: ZeroDivisionError" in err, err


def test_a_bug_in_the_decoder_thread_stays_a_bug(tmp_path, monkeypatch):
    from lfplay.asset.reader import Asset
    from lfplay.asset.stream import StreamReader

    a = read_asset(write_asset(tmp_path / "v.lf", frames=2, enc="video", codec="ffv1"))
    monkeypatch.setattr(Asset, "color_from_atlas", lambda self, atlas: 1 / 0)
    with StreamReader(a) as r, pytest.raises(ZeroDivisionError):
        next(r)


# ------------------------------------------------------------------------ clean shutdown
def test_background_decoders_stop_at_interpreter_exit(tmp_path):
    a = write_asset(tmp_path / "v.lf", frames=24, enc="video", codec="ffv1")
    script = textwrap.dedent(f"""
        import atexit, threading
        def check():  # registered first, so it runs after lfplay's own exit handler
            alive = [t.name for t in threading.enumerate() if t.name == "lfplay-stream" and t.is_alive()]
            print("ALIVE", alive, flush=True)
        atexit.register(check)
        import lfplay
        p = lfplay.open({str(a)!r})
        p.render(p.default_pose, width=8, height=8, focus="plane")
        # no p.close(): the decoder thread is still decoding ahead
    """)
    for _ in range(2):
        r = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=300, cwd=ROOT)
        assert r.returncode == 0, r.stderr
        assert "ALIVE []" in r.stdout, r.stdout


# --------------------------------------------------------------------------- the CLI fixes
def test_eval_focus_distance_size_and_coverage_flag(capsys, tmp_path):
    a = write_asset(tmp_path / "a.lf", mark=100)
    rc, out, err = cli(capsys, "eval", a, "--focus", "0.5", "--size", "4x4", "--json", tmp_path / "e.json",
                       "--save", tmp_path / "save")
    assert rc == 0, err
    res = json.loads((tmp_path / "e.json").read_text())
    assert [r["mode"] for r in res["rows"]] == ["0.5m"] and (tmp_path / "save" / "between__0.5m.png").is_file()
    # a reference looking away from everything the rig saw: coverage 0 is flagged, not scored
    m = manifest(a)
    m["references"][0]["orientation"] = [0.0, 0.0, 1.0, 0.0]  # turned around
    set_manifest(a, m)
    rc, out, err = cli(capsys, "eval", a, "--focus", "plane", "--json", tmp_path / "e2.json")
    assert rc == 0, err
    row = json.loads((tmp_path / "e2.json").read_text())["rows"][0]
    assert row["flag"] == "no coverage" and row["psnr"] is None and "! no coverage" in out and "left out" in out


def test_import_transforms_skip_missing_says_how_many(capsys, tmp_path):
    src = tmp_path / "t"
    src.mkdir()
    rig = load_rig(dict(RIG, nx=3, ny=2))
    k = rig.cameras[0].intrinsics
    frames = []
    for i, cam in enumerate(rig.cameras):
        if i < 4:
            write_png(src / f"f{i}.png", synthetic.shoot(cam)[0])
        frames.append({"file_path": f"f{i}.png", "transform_matrix": cam.pose.matrix().tolist()})
    (src / "transforms.json").write_text(json.dumps({"fl_x": k.fx, "fl_y": k.fy, "cx": k.cx, "cy": k.cy,
                                                     "w": k.width, "h": k.height, "frames": frames}))
    refused(capsys, "--skip-missing", "import", "transforms", src, "--out", tmp_path / "o")
    rc, out, err = cli(capsys, "import", "transforms", src, "--out", tmp_path / "o", "--skip-missing")
    assert rc == 0, err
    assert "skipped 2 of 6 frames whose image is missing" in out and len(read_asset(tmp_path / "o").cameras) == 4


def test_stanford_trailing_underscore_names(capsys, tmp_path):
    src = tmp_path / "st"
    src.mkdir()
    for r in range(2):
        for c in range(2):
            write_png(src / f"out_{r:02d}_{c:02d}_{-399.77 + r:.2f}_{671.23 - c:.2f}_.png", np.full((8, 8, 3), 0.5))
    rc, out, err = cli(capsys, "import", "stanford", src, "--out", tmp_path / "o")
    assert rc == 0, err
    assert len(read_asset(tmp_path / "o").cameras) == 4


def test_import_grid_of_sub_aperture_images(capsys, tmp_path):
    src = grid_folder(tmp_path / "lytro", n=3)
    rc, out, err = cli(capsys, "import", "grid", src, "--out", tmp_path / "g.lf", "--spacing", "0.005", "--fov", "30",
                       "--holdout", "1,1")
    assert rc == 0, err
    a = read_asset(tmp_path / "g.lf")
    assert len(a.cameras) == 8 and a.references[0].name == "cam_01_01"
    xs = sorted({round(c.pose.position[0], 6) for c in a.cameras})
    assert xs == [-0.005, 0.0, 0.005] and abs(a.cameras[0].intrinsics.fov_y_deg - 30) < 1e-6
    (src / "02_02.png").unlink()
    refused(capsys, "incomplete grid", "import", "grid", src, "--out", tmp_path / "g2.lf")
    refused(capsys, "--spacing", "import", "grid", src, "--out", tmp_path / "g2.lf", "--spacing", "-1")


def test_import_grid_of_views_numbered_in_row_major_order(capsys, tmp_path):
    """EPINET's format (HCI's file names, no parameters.cfg): n x n numbered views, row-major;
    the hci importer points there; numbered views that form no square grid are refused."""
    src = tmp_path / "epinet"
    src.mkdir()
    rng = np.random.default_rng(1)
    views = [rng.random((8, 8, 3)) for _ in range(9)]
    for k, v in enumerate(views):
        write_png(src / f"input_Cam{k:03d}.png", v)
    refused(capsys, "lfplay import grid", "import", "hci", src, "--out", tmp_path / "h.lf")
    rc, out, err = cli(capsys, "import", "grid", src, "--out", tmp_path / "g.lf", "--holdout", "1,2", "--depth", "none")
    assert rc == 0, err
    assert "row-major" in out
    a = read_asset(tmp_path / "g.lf")
    assert a.references[0].name == "cam_01_02" and len(a.cameras) == 8
    # view k is row k // 3, column k % 3: column to the right is +x, row down is -y
    cam = {c.name: c for c in a.cameras}
    assert cam["cam_00_02"].pose.position[0] > cam["cam_00_00"].pose.position[0]
    assert cam["cam_02_00"].pose.position[1] < cam["cam_00_00"].pose.position[1]
    got = a.load_color(0)[[c.name for c in a.cameras].index("cam_02_01")]
    assert np.abs(got - views[7]).max() < 1 / 255 + 1e-6
    (src / "input_Cam008.png").unlink()
    refused(capsys, "square grid", "import", "grid", src, "--out", tmp_path / "g2.lf")
    write_png(src / "input_Cam009.png", views[0])
    refused(capsys, "contiguous", "import", "grid", src, "--out", tmp_path / "g2.lf")


def test_hci_says_it_needs_every_view_and_holdout_numbers_are_explicit(capsys, tmp_path):
    hci = tmp_path / "hci"
    hci.mkdir()
    (hci / "parameters.cfg").write_text(HCI_CFG.format(n=9, lo="-3", hi="3"))
    for i in range(40):
        write_png(hci / f"input_Cam{i:03d}.png", np.zeros((16, 16, 3)))
    refused(capsys, "needs all 81 views", "import", "hci", hci, "--out", tmp_path / "o")
    from lfplay.importers.common import parse_holdout

    names = [f"{i + 1:04d}" for i in range(40)]
    with pytest.raises(Error, match="ambiguous.*#25"):
        parse_holdout(["25"], names)
    assert parse_holdout(["#25"], names) == [25] and parse_holdout(["0025"], names) == [24]


def test_no_warp_driver_warning_unless_a_gpu_is_asked_for(tmp_path, good):
    from lfplay.warp_init import cuda_driver_present

    if cuda_driver_present():
        pytest.skip("this machine has a CUDA driver: Warp has nothing to warn about")
    args = [sys.executable, "-m", "lfplay.cli", "play", str(good), "--path", str(path_json(tmp_path, 0.0)),
            "--out", str(tmp_path / "o.mp4"), "--size", "8x8"]
    r = subprocess.run(args, capture_output=True, text=True, timeout=300, cwd=ROOT)
    assert r.returncode == 0 and "CUDA driver" not in r.stderr, r.stderr
    r = subprocess.run(args, capture_output=True, text=True, timeout=300, cwd=ROOT,
                       env={**os.environ, "LFPLAY_DEVICE": "cuda"})
    assert "CUDA driver" in r.stderr
