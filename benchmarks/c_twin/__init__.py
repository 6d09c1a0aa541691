"""C twins of benchmark kernels: the same work written as plain C (gcc/clang -O3 -march=native,
OpenMP over rows), built at run time with the system's ``cc`` into a temporary folder and
loaded with ctypes, so that a Warp kernel's time can be read against compiled C on the same
machine, data and shapes (a ratio from interleaved rounds in one process).

``load(name)`` builds ``NAME.c`` once per process and returns the library, or a string that
says why it could not (no ``cc``, no OpenMP, a compile error): callers skip with that reason.
"""

from __future__ import annotations

import ctypes
import shutil
import subprocess
import tempfile
from pathlib import Path

HERE = Path(__file__).resolve().parent
FLAGS = ["-O3", "-march=native", "-fopenmp", "-shared", "-fPIC"]
_LIBS: dict[str, ctypes.CDLL | str] = {}
_TMP: list[tempfile.TemporaryDirectory] = []  # kept for the process: the loaded libraries live there


def load(name: str) -> ctypes.CDLL | str:
    """The built library of ``benchmarks/c_twin/NAME.c``, or the reason it is not available."""
    if name in _LIBS:
        return _LIBS[name]
    cc = shutil.which("cc")
    if cc is None:
        _LIBS[name] = "no C compiler: `cc` is not on PATH"
        return _LIBS[name]
    tmp = tempfile.TemporaryDirectory(prefix="lfplay-c-twin-")
    _TMP.append(tmp)
    so = Path(tmp.name) / f"{name}.so"
    cmd = [cc, *FLAGS, str(HERE / f"{name}.c"), "-o", str(so), "-lm"]
    try:
        r = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    except (OSError, subprocess.TimeoutExpired) as e:
        _LIBS[name] = f"`{' '.join(cmd)}` did not run: {e}"
        return _LIBS[name]
    if r.returncode != 0:
        _LIBS[name] = f"`{' '.join(cmd)}` failed: {r.stderr.strip()[-400:]}"
        return _LIBS[name]
    _LIBS[name] = ctypes.CDLL(str(so))
    return _LIBS[name]


def pointer(a) -> ctypes.c_void_p:
    """A NumPy array's data pointer for a ctypes call (the array must be C-contiguous)."""
    assert a.flags["C_CONTIGUOUS"], "C twins take C-contiguous arrays"
    return ctypes.c_void_p(a.ctypes.data)
