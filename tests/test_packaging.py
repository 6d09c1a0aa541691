"""One import namespace: lfplay, with lfplay.kernels and lfplay.rigs mapped from the top-level folders."""

import subprocess
import sys


def test_kernels_and_rigs_live_under_lfplay(tmp_path):
    code = (
        "import lfplay.kernels, lfplay.rigs, sys\n"
        "import importlib.util as u\n"
        "assert u.find_spec('kernels') is None, 'top-level kernels importable'\n"
        "assert u.find_spec('rigs') is None, 'top-level rigs importable'\n"
        "print(sorted(lfplay.rigs.preset_names())[:1])\n"
    )
    r = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert "planar" in r.stdout


def test_import_kernels_at_top_level_fails(tmp_path):
    r = subprocess.run([sys.executable, "-c", "import kernels"], cwd=tmp_path, capture_output=True, text=True)
    assert r.returncode != 0 and "ModuleNotFoundError" in r.stderr
