"""The CLI's lazy loader and its call into the library: a missing optional extra names the
extra and its pip command; any other ImportError is the bug it is (exit 1, not an "install"
hint); an option a function does not take is an error, never dropped; ``--help`` imports
neither Warp nor PyAV."""

from __future__ import annotations

import functools
import subprocess
import sys
import textwrap

import pytest

import lfplay.cli.app as app
from lfplay.cli.common import call


def test_missing_extra_names_the_extra_and_the_pip_command(monkeypatch, capsys, tmp_path):
    import lfplay.capture.cluster as cluster

    def needs_dask(*a, **k):
        import distributed  # noqa: F401  (None in sys.modules: not installed)

    monkeypatch.setitem(sys.modules, "distributed", None)
    monkeypatch.setattr(cluster, "require_distributed", needs_dask)
    assert app.main(["capture", "plane", "--out", str(tmp_path / "o"), "--workers", "2"]) == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "'distributed'" in err and "pip install 'lfplay[cluster]'" in err, err
    assert not (tmp_path / "o").exists()


def test_a_broken_lfplay_module_is_an_internal_error_not_an_install_hint(monkeypatch, capsys, tmp_path):
    monkeypatch.setitem(sys.modules, "lfplay.eval.evaluate", None)  # lfplay's own module fails to import
    assert app.main(["eval", str(tmp_path)]) == 1
    err = capsys.readouterr().err
    assert err.startswith("lfplay: error: internal error: ModuleNotFoundError") and "lfplay.eval.evaluate" in err
    assert "pip install" not in err and err.count("\n") == 1
    # an ImportError inside a module (a wrong name), not a missing package: the same
    monkeypatch.delitem(sys.modules, "lfplay.eval.evaluate")
    bad = tmp_path / "pkg"
    bad.mkdir()
    (bad / "lfplay_broken_mod.py").write_text("from lfplay.errors import NoSuchName\n")
    monkeypatch.syspath_prepend(str(bad))
    from lfplay.cli import common

    with pytest.raises(ImportError, match="NoSuchName"):
        common.lazy("lfplay_broken_mod", "x")
    assert common.extra_missing(ImportError("cannot import name 'NoSuchName'")) is None


def test_call_refuses_an_option_the_function_does_not_take():
    def f(a, *, x=1, y=2):
        return a, x, y

    assert call(f, 0, x=5, y=None) == (0, 5, 2)  # None: not given, the function's default
    with pytest.raises(TypeError, match="takes no option 'z'"):
        call(f, 0, x=5, z=3)

    def g(a, **kw):
        return kw

    assert call(g, 0, z=3) == {"z": 3}


def test_commands_pass_only_options_their_functions_take(monkeypatch, capsys, tmp_path):
    """Every option the demo and capture commands hand over is one the library function takes
    (``call`` checks the real signature, seen through ``functools.wraps``)."""
    import lfplay.capture.rig_capture as rc
    import lfplay.demo as demo

    seen = {}

    def spy(name, fn, result):
        @functools.wraps(fn)
        def wrapper(*a, **k):
            seen[name] = k
            return result(*a)
        return wrapper

    monkeypatch.setattr(demo, "run", spy("demo", demo.run, lambda out, *r: {"video": str(out) + "/demo.mp4"}))
    monkeypatch.setattr(rc, "capture", spy("capture", rc.capture, lambda *a: a[2]))
    assert app.main(["demo", "--out", str(tmp_path / "d"), "--frames", "2", "--spp", "1", "--size", "8"]) == 0
    assert app.main(["capture", "plane", "--out", str(tmp_path / "c"), "--spp", "1", "--frames", "1"]) == 0, \
        capsys.readouterr().err
    assert seen["demo"]["frames"] == 2 and seen["demo"]["device"] == "cpu"
    assert seen["capture"]["spp"] == 1 and seen["capture"]["frames"] == 1


def test_help_imports_neither_warp_nor_av():
    script = textwrap.dedent("""
        import sys, lfplay.cli
        for argv in (["--help"], ["play", "--help"], ["capture", "--help"], ["view", "--help"], ["eval", "--help"]):
            try:
                lfplay.cli.main(argv)
            except SystemExit:
                pass
        print("LOADED", sorted(m for m in ("warp", "av") if m in sys.modules))
    """)
    r = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert "LOADED []" in r.stdout and "usage: lfplay" in r.stdout, r.stdout[-400:]
