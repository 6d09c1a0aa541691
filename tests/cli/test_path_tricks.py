"""Path tricks thrown at every writing command: symbolic links (to folders, files, the source,
dangling), ``..``, ``~``, trailing slashes, the source's own subfolders, relative and absolute
spellings of one folder, names with spaces and unicode. For each, the command exits 0 (it
wrote a new output, or replaced lfplay's own) or 2 (one line naming the path), and every file
and link that was there before is byte-identical afterwards."""

from __future__ import annotations

import os
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))

from test_safety import cli, grid_folder, path_json, user_folder, write_asset  # noqa: E402


def state(root: Path) -> dict:
    """Every file (its bytes) and link (its target) under ``root``, links not followed."""
    out = {}
    for d, dirs, files in os.walk(root):
        for n in dirs + files:
            p = Path(d) / n
            if p.is_symlink():
                out[str(p)] = ("link", os.readlink(p))
            elif p.is_file():
                out[str(p)] = ("file", p.read_bytes())
    return out


TRICKS = ["slink", "slink/", "slink/../victim", "flink", "srclink", "srclink/x.lf", "dangling", "~", "~/",
          "victim/", "./victim", "{abs}/victim", "../{name}/victim", "sub/../victim", "victim/./", "{src}",
          "{src}/", "{src}/sub", "{src}/..", ".", "..", "keep.txt", "new dir/ünï cødé.lf", "home-link/../victim",
          "{abs}/new.lf", "new.lf/", "home-link/../notes.txt", "home-link/../sub",
          "home-link/../sub/"]


@pytest.fixture
def sandbox(tmp_path, monkeypatch):
    root = tmp_path / "box"
    work = root / "work"
    src = grid_folder(work / "views")
    (src / "sub").mkdir()
    (src / "sub" / "input.txt").write_text("input")
    user_folder(work / "victim")
    (work / "sub").mkdir()
    (work / "keep.txt").write_text("precious")
    home = root / "home"
    user_folder(home)
    os.symlink(work / "victim", work / "slink")
    os.symlink(work / "keep.txt", work / "flink")
    os.symlink(src, work / "srclink")
    os.symlink(work / "nowhere", work / "dangling")
    os.symlink(home / "sub", work / "home-link")
    a = write_asset(root / "a.lf")
    monkeypatch.setenv("HOME", str(home))
    monkeypatch.chdir(work)
    return root, work, src, a


def spell(trick: str, work: Path, src: Path) -> str:
    return trick.format(abs=work, name=work.name, src=src)


def commands(i: int, src: Path, a: Path, path: Path, out: str):
    """``import`` for every trick, and one of the other writing commands in turn."""
    yield ["import", "grid", src, "--out", out]
    video = out.rstrip("/") + ".mp4" if out.rstrip("/") not in ("", ".", "..", "~") else out
    yield [["play", a, "--path", path, "--out", out, "--size", "8x8"],
           ["play", a, "--path", path, "--out", video, "--size", "8x8"],
           ["eval", a, "--focus", "plane", "--json", out],
           ["eval", a, "--focus", "plane", "--save", out],
           ["demo", "--out", out, "--device", "nowhere"]][i % 5]  # demo: its folder judged, then a bad device


@pytest.mark.parametrize("force", [False, True])
def test_path_tricks_lose_nothing(capsys, sandbox, force):
    root, work, src, a = sandbox
    path = path_json(root, 0.1)
    for i, trick in enumerate(TRICKS):
        out = spell(trick, work, src)
        for args in commands(i + force, src, a, path, out):
            if force and args[0] in ("import", "play", "eval"):
                args = args + ["--force"]
            before = state(root)
            target = _target(args[args.index("--out") + 1] if "--out" in args else args[-2 if force else -1])
            rc, stdout, err = cli(capsys, *args)
            assert rc in (0, 2), (trick, args, rc, err)
            if rc == 2:
                assert err.startswith("lfplay: error: ") and err.count("\n") == 1 and "Traceback" not in err, err
            after = state(root)
            lost = {k: v for k, v in before.items() if after.get(k) != v and not _lfplay_own(k, v, before)
                    and not (force and rc == 0 and _under(k, target))}  # --force: the named output only
            assert not lost, (trick, args, sorted(lost)[:5])


def _target(out) -> Path:
    """Where the system puts ``out``: its folder part resolved, its last name kept."""
    s = os.path.expanduser(str(out)).rstrip("/") or "/"
    head, name = os.path.split(os.path.abspath(s) if name_is_dots(s) else s)
    return Path(os.path.realpath(head or ".")) / name


def name_is_dots(s: str) -> bool:
    return os.path.basename(s) in ("", ".", "..")


def _under(path: str, target: Path) -> bool:
    p = Path(path)
    return p == target or target in p.parents


def _lfplay_own(path: str, entry, before: dict) -> bool:
    """A file inside an output lfplay wrote in an earlier round (replacing it is allowed)."""
    p = Path(path)
    for q in [p, *p.parents]:
        if (q / ".lfplay-output").as_posix() in before or (q / "lightfield.json").as_posix() in before and \
                b"lfplay.lightfield" in before[(q / "lightfield.json").as_posix()][1] and q.name != "a.lf":
            return True
    if p.suffix in (".mp4", ".json") and entry[0] == "file" and (entry[1][:24] == b'{"format": "lfplay.eval"'
                                                                 or b"lfplay" in entry[1][:4096]):
        return True
    return False

