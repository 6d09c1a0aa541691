"""Blender (Cycles) capture on a Dask cluster: ``lfplay capture-blender SCENE.blend ...``
(the shared Dask parts are in :mod:`lfplay.capture.cluster`).

Each task runs ``blender -b SCENE.blend --python rigs/blender_capture.py -- ... --views A:B``
on a worker: one Blender process renders a contiguous range of the capture's views
(frame-major cameras, then references) into the one capture folder, which therefore sits on
storage that every worker and the client see at the same path (an NFS or cluster file
system; on a local cluster, any folder). ``lfplay pack DIR --out ASSET`` reads it as today.

The order of work: a first task (``--views 0:0``) writes ``capture.json`` and refuses a
folder that holds a different capture; the client then removes half-written files, skips
views already on disk, submits the missing ones in ranges of ``batch`` views, and at the
end checks every file and marks the plan complete. A Blender process dies with its worker
(``PR_SET_PDEATHSIG``), so a killed worker leaves at most its own half-written files, which
the retried task removes first. Without ``--workers`` or ``--scheduler`` one Blender
process renders everything here.
"""

from __future__ import annotations

import contextlib
import fcntl
import hashlib
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import uuid
from importlib import resources
from pathlib import Path

from lfplay.capture.cluster import (auto_batch, check_workers, default_threads_per_task, open_client,
                                    require_distributed, worker_count)
from lfplay.errors import Error

CAPTURE_FILE = "capture.json"
_TMP_NAME = re.compile(r".+\.lfplay-tmp-\d+(\.[A-Za-z0-9]+)?")  # as rigs/blender_capture.py names them
SCRIPT = "{lfplay.rigs/blender_capture.py}"  # in a task's command: the script where the task runs
_DONE = re.compile(r"\[lfplay\] (\d+) views.*?, (\d+) already on disk, rendering (\d+)")
# options that capture-blender sets itself
_OWN = ("--views", "--out", "--rig")


def script_path() -> Path:
    """rigs/blender_capture.py as installed (package data of lfplay.rigs)."""
    return Path(str(resources.files("lfplay.rigs").joinpath("blender_capture.py")))


def find_blender(exe: str | None = None) -> str:
    exe = exe or os.environ.get("LFPLAY_BLENDER") or "blender"
    found = shutil.which(exe)
    if found is None:
        raise Error(f"Blender not found ({exe!r}): install it (apt-get install blender), or pass --blender PATH "
                    "or set LFPLAY_BLENDER")
    return found


def _pdeathsig():
    """In the child before exec: die (SIGKILL) when the worker that started it dies."""
    try:
        import ctypes

        return ctypes.CDLL(None, use_errno=True).prctl
    except (OSError, AttributeError):
        return None


def run_views(cmd: list[str], a: int | None, b: int | None, timeout: float | None = None) -> dict:
    """Run one Blender capture process (views ``a:b``, or all of them when ``a`` is None).

    Returns {"views", "kept", "rendered"}; a bad-input exit (2) raises Error with the
    script's own message, any other failure RuntimeError with the end of Blender's output.
    """
    # the script and Blender as installed where this runs (a worker's paths may differ from the client's)
    full = [str(script_path()) if x == SCRIPT else x for x in cmd] + ([] if a is None else ["--views", f"{a}:{b}"])
    if os.sep not in full[0]:
        full[0] = find_blender(full[0])
    prctl = _pdeathsig() if sys.platform.startswith("linux") else None

    def pre():
        if prctl is not None:
            prctl(1, int(signal.SIGKILL))  # PR_SET_PDEATHSIG

    r = subprocess.run(full, capture_output=True, text=True, timeout=timeout, preexec_fn=pre if prctl else None)
    if r.returncode == 2:
        lines = [ln for ln in r.stderr.splitlines() if "error:" in ln] or r.stderr.splitlines()[-1:] or ["(no message)"]
        raise Error(lines[-1].replace("blender_capture: error: ", "blender capture: "))
    if r.returncode != 0:
        tail = (r.stdout[-1500:] + "\n" + r.stderr[-1500:]).strip()
        raise RuntimeError(f"Blender exited with status {r.returncode} on views {a}:{b}: {tail}")
    m = _DONE.search(r.stdout)
    if m is None:
        raise RuntimeError(f"Blender finished views {a}:{b} without the capture script's report: {r.stdout[-1500:]}")
    return {"views": int(m.group(1)), "kept": int(m.group(2)), "rendered": int(m.group(3))}


def _done(p: Path) -> bool:
    return p.is_file() and p.stat().st_size > 0


def plan_views(out: Path) -> list[tuple[Path, ...]]:
    """The files of every view of the plan in ``out/capture.json``, in the script's view order
    (frame-major cameras, references each followed by its noise renders, light probes)."""
    plan = json.loads((out / CAPTURE_FILE).read_text())
    views = []
    for fi in range(len(plan["frames"])):
        for c in plan["cameras"]:
            e = c["frames"][fi]
            views.append(tuple(sorted({out / e["color"], out / e["depth"]})))
    for r in plan.get("references") or []:
        views.append(tuple(sorted({out / r["color"], out / r["depth"]})))
        for e in r.get("noise") or []:  # extra renders of the reference (the noise floor)
            views.append(tuple(sorted({out / e["color"], out / e["depth"]})))
    probes = plan.get("probes") or {}
    for per_frame in probes.get("files") or []:  # light probes, frame-major
        views.extend((out / f,) for f in per_frame)
    return views


def ranges(todo: list[int], size: int) -> list[tuple[int, int]]:
    """Missing view indices as half-open ranges of consecutive views, at most ``size`` long."""
    out = []
    for j in todo:
        if out and out[-1][1] == j and out[-1][1] - out[-1][0] < size:
            out[-1] = (out[-1][0], j + 1)
        else:
            out.append((j, j + 1))
    return out


@contextlib.contextmanager
def _folder_lock(out: Path):
    out.mkdir(parents=True, exist_ok=True)
    fd = os.open(out / ".lfplay-capture.lock", os.O_RDWR | os.O_CREAT, 0o644)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        os.close(fd)
        raise Error(f"{out}: another lfplay capture-blender is writing this folder; wait for it or stop it") from None
    try:
        yield
    finally:
        os.close(fd)


def _write_json(path: Path, obj) -> None:
    tmp = path.with_name(f".{path.name}.lfplay-tmp-{os.getpid()}")
    tmp.write_text(json.dumps(obj, indent=1))
    os.replace(tmp, path)


def capture_blender(blend, rig, out, script_args=(), *, workers: int | None = None, scheduler: str | None = None,
                    batch: int | None = None, blender: str | None = None, progress: bool = True, log=None) -> dict:
    """Capture ``blend`` through ``rig`` into the capture folder ``out`` with Blender.

    Args:
        blend: the .blend file.
        rig: a rig JSON file or preset name (as the script's ``--rig``).
        out: the capture folder (``lfplay pack`` reads it).
        script_args: further options of rigs/blender_capture.py (``--frames``, ``--samples``,
            ``--resolution``, ``--references``, ``--anchor``, ``--color``, ``--seed``,
            ``--threads``).
        workers / scheduler: a local Dask cluster of N workers, or a running one; neither:
            one Blender process here.
        batch: views per task (default: about four tasks per worker, at most 32 views).
        blender: the Blender executable (default: $LFPLAY_BLENDER or ``blender``).

    Returns:
        {"views", "kept", "rendered", "tasks"}.
    """
    log = log or (lambda msg: print(msg, file=sys.stderr, flush=True))
    check_workers(workers, scheduler)
    if batch is not None and (isinstance(batch, bool) or not isinstance(batch, int) or batch < 1):
        raise Error(f"--batch: expected a positive integer (views per task), got {batch!r}")
    script_args = [str(x) for x in script_args]
    for opt in _OWN:
        if any(x == opt or x.startswith(opt + "=") for x in script_args):
            raise Error(f"capture-blender: {opt} is set by capture-blender itself; leave it out of the script options")
    blend = Path(blend).resolve()
    if not blend.is_file():
        raise Error(f"{blend}: .blend file not found")
    out = Path(out).resolve()
    rig_arg = str(Path(rig).resolve()) if Path(rig).is_file() else str(rig)
    exe = find_blender(blender) if scheduler is None else (blender or os.environ.get("LFPLAY_BLENDER") or "blender")
    cmd = [exe, "-b", str(blend), "--python-exit-code", "1", "--python", SCRIPT, "--",
           "--rig", rig_arg, "--out", str(out), *script_args]
    if workers is None and scheduler is None:
        res = run_views(cmd, None, None)
        log(f"[lfplay] capture-blender: {res['views']} views, {res['kept']} already on disk, rendered {res['rendered']}")
        return {**res, "tasks": 1}
    distributed = require_distributed()
    if workers is not None and not any(x == "--threads" or x.startswith("--threads=") for x in script_args):
        cmd += ["--threads", str(default_threads_per_task(workers))]  # the machine's cores shared out
    with _folder_lock(out), open_client(workers, scheduler) as client:
        # the plan first, on a worker: capture.json, and a different capture refused
        client.submit(run_views, cmd, 0, 0, pure=False).result()
        views = plan_views(out)
        for stale in out.rglob("*.lfplay-tmp-*"):  # half-written files of killed runs (no task runs now)
            if _TMP_NAME.fullmatch(stale.name) and stale.is_file() and not stale.is_symlink():
                stale.unlink(missing_ok=True)  # lfplay's own temporary names only
        todo = [j for j, files in enumerate(views) if not all(_done(p) for p in files)]
        kept = len(views) - len(todo)
        size = batch or auto_batch(len(todo), worker_count(client))
        parts = ranges(todo, size)
        log(f"[lfplay] capture-blender: {len(views)} views, {kept} already on disk, rendering {len(todo)} "
            f"in {len(parts)} tasks of up to {size} views")
        cj = out / CAPTURE_FILE
        plan = json.loads(cj.read_text())
        if todo and plan.get("complete"):
            plan["complete"] = False
            _write_json(cj, plan)
        tag = f"{hashlib.sha256(' '.join(cmd).encode()).hexdigest()[:12]}-{uuid.uuid4().hex[:8]}"  # this run's own
        futures = {client.submit(run_views, cmd, a, b, key=f"lfplay-blender-{tag}-{a}-{b}", retries=1,
                                 priority=len(parts) - i, pure=False): (a, b) for i, (a, b) in enumerate(parts)}
        bar = _progress(len(views), progress)
        bar.update(kept)
        rendered = 0
        try:
            for fut, res in distributed.as_completed(list(futures), with_results=True, raise_errors=True,
                                                     loop=client.loop):  # this client's loop, see cluster.py
                rendered += res["rendered"]
                a, b = futures[fut]
                bar.update(b - a)
        except distributed.KilledWorker as e:
            raise Error(f"capture-blender: a task kept killing its workers and was given up ({e})") from None
        finally:
            bar.close()
            for f in futures:
                f.cancel()
        missing = [str(p.relative_to(out)) for files in views for p in files if not _done(p)]
        if missing:
            raise Error(f"{out}: {len(missing)} files still missing after every task finished "
                        f"({', '.join(missing[:3])}); rerun the same command")
        plan = json.loads(cj.read_text())
        plan.update(complete=True, rendered=rendered)
        _write_json(cj, plan)
    return {"views": len(views), "kept": kept, "rendered": rendered, "tasks": len(parts)}


def _progress(total: int, enabled: bool):
    class _No:
        def update(self, n=1):
            pass

        def close(self):
            pass

    if not enabled:
        return _No()
    from tqdm import tqdm

    return tqdm(total=total, desc="capture-blender", unit="view", leave=False, dynamic_ncols=True, file=sys.stderr)
