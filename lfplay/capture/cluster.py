"""Capture on a Dask cluster: the Warp path tracer here, Blender in :mod:`lfplay.capture.blender_cluster`.

    lfplay capture SCENE --rig RIG --out ASSET --workers N          # a local cluster of N processes
    lfplay capture SCENE --rig RIG --out ASSET --scheduler tcp://HOST:8786
    lfplay capture-blender SCENE.blend --rig RIG --out DIR --workers N [script options]

The cluster engine is ``dask.distributed`` (the optional extra ``cluster``: ``pip install
'lfplay[cluster]'``), which runs the same code on a laptop's local cluster and on real ones
(SSH, Kubernetes, HPC schedulers through dask-jobqueue). The plan for a large capture is in
docs/cluster.md.

The path tracer: :func:`cluster_views` is the view source that
:func:`lfplay.capture.rig_capture.capture` reads instead of rendering in its own process. It

1. opens (or creates) the capture's staging folder ``.ASSET.staging-DIGEST`` beside the
   asset, named by a digest of everything that decides the pixels (scene, every view's
   camera, frame, samples and seed, and a fingerprint of the tracer's source), so two
   different captures never share one; a lock file keeps a second client out;
2. checks the views already there (a zip CRC per file, shapes, finite values): good ones
   are kept, half-written (``*.tmp-*``) and damaged ones removed;
3. submits the missing views as tasks (``batch`` views of one frame each, frame-major
   priority), one call of :func:`render_batch` on a worker each, single-threaded;
4. writes each result into the staging folder as it arrives (tmp file, then rename) and
   yields the views in capture order, so the writer sees exactly the sequence the
   in-process capture makes: the asset is the same bit for bit, whatever the worker count
   or the order tasks finish in;
5. after the writer has swapped the finished asset in, removes the staging folder.

A worker that dies mid-task loses its task to the scheduler, which runs it elsewhere (up to
``distributed.scheduler.allowed-failures`` times); a task that raises is retried twice. A
client that dies leaves the staging folder; the same command again renders only what is
missing.
"""

from __future__ import annotations

import contextlib
import fcntl
import hashlib
import json
import logging
import math
import os
import shutil
import socket
import sys
import time
import uuid
import zipfile
from pathlib import Path

import numpy as np

from lfplay.errors import Error

LOCAL_CONFIG = {"distributed.worker.profile.enabled": False, "distributed.admin.system-monitor.gil.enabled": False}
INSTALL_HINT = "pip install 'lfplay[cluster]' (or: pip install 'dask[distributed]')"


def require_distributed():
    """``distributed``, or an Error that says what to install."""
    try:
        import distributed
    except ImportError as e:
        raise Error(f"--workers/--scheduler need Dask's distributed scheduler, which is not installed ({e}); "
                    f"install it with: {INSTALL_HINT}") from None
    return distributed


def check_workers(workers, scheduler) -> None:
    """Validate ``workers`` (a positive integer) and ``scheduler`` (an address); not both."""
    if workers is not None and scheduler is not None:
        raise Error("--workers and --scheduler: give one or the other (--workers starts a local cluster, "
                    "--scheduler uses a running one)")
    if workers is not None and (isinstance(workers, bool) or not isinstance(workers, int) or not 1 <= workers <= 512):
        raise Error(f"--workers: expected an integer from 1 to 512, got {workers!r}")
    if scheduler is not None and (not isinstance(scheduler, str) or not scheduler.strip()):
        raise Error(f"--scheduler: expected an address such as tcp://host:8786, got {scheduler!r}")


@contextlib.contextmanager
def open_client(workers: int | None = None, scheduler: str | None = None, *, timeout: float = 30.0):
    """A ``distributed.Client``: on a new local cluster of ``workers`` single-threaded worker
    processes, or connected to the scheduler at ``scheduler``. Closed (and the local
    cluster shut down) on exit."""
    check_workers(workers, scheduler)
    distributed = require_distributed()
    if scheduler is not None:
        try:
            client = distributed.Client(scheduler, timeout=timeout, set_as_default=False)
        except (OSError, TimeoutError, ValueError) as e:
            raise Error(f"--scheduler {scheduler}: cannot connect ({type(e).__name__}: {e})") from None
        try:
            yield client
        finally:
            client.close()
        return
    # one thread per worker, and Warp/NumPy in each keep to it (the band pool of lfplay.parallel too)
    env = {"LFPLAY_THREADS": "1", "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
    import dask

    # the workers' statistical profiler samples every thread many times a second, a cost per
    # path-traced view that buys nothing: nothing here reads its profiles
    # dashboard_address ":0": the scheduler's HTTP server on a free port (None still takes 8787,
    # with a warning where another cluster has it)
    with dask.config.set(LOCAL_CONFIG):
        cluster = distributed.LocalCluster(n_workers=int(workers), threads_per_worker=1, processes=True,
                                           dashboard_address=":0", silence_logs=logging.CRITICAL, env=env)
    try:
        client = distributed.Client(cluster, set_as_default=False)
        try:
            yield client
        finally:
            client.close()
    finally:
        cluster.close()


def worker_count(client) -> int:
    """Threads the cluster offers now (at least 1)."""
    try:
        return max(1, sum(client.nthreads().values()))
    except Exception:  # noqa: BLE001 - only a hint for the batch size
        return 1


def default_threads_per_task(workers: int | None) -> int:
    """CPU threads one task may use on a local cluster of ``workers`` processes."""
    return max(1, (os.cpu_count() or 1) // max(1, workers or 1))


def auto_batch(n: int, workers: int, per_worker: int = 4, cap: int = 32) -> int:
    """Views per task: about ``per_worker`` tasks per worker, at most ``cap`` views each."""
    return max(1, min(cap, math.ceil(n / max(1, workers * per_worker))))


# ------------------------------------------------------------------------------ the path tracer
PLAN = "plan.json"
FORMAT = "lfplay.capture-staging"
VERSION = 1
RETRIES = 2  # a task that raises runs up to three times (a lost worker is counted separately)
STALL_S = 10.0  # no result for this long: ask the scheduler whether one went unheard


# ------------------------------------------------------------------------------ fingerprint
_FINGERPRINT = None


def renderer_fingerprint() -> str:
    """SHA-256 (16 hex digits) of the tracer's source (the scenes module and the kernel) and
    Warp's version: views rendered by different code never mix in one staging folder, and a
    worker running other code is refused rather than trusted."""
    global _FINGERPRINT
    if _FINGERPRINT is None:
        import warp

        from lfplay.capture import scenes
        from lfplay.kernels import pathtrace

        h = hashlib.sha256()
        for mod in (scenes, pathtrace):
            h.update(Path(mod.__file__).read_bytes())
        h.update(str(getattr(warp, "__version__", "")).encode())
        _FINGERPRINT = h.hexdigest()[:16]
    return _FINGERPRINT


def scene_name(scene) -> str:
    """The built-in scene's name (workers rebuild the scene from it)."""
    from lfplay.capture import scenes

    if isinstance(scene, str):
        scenes.get(scene)
        return scene
    name = getattr(scene, "name", None)
    if isinstance(name, str) and name in scenes.names() and scenes.get(name) is scene:
        return name
    raise Error(f"scene: the cluster capture renders built-in scenes by name ({', '.join(scenes.names())}); "
                f"got {type(scene).__name__} {name!r}")


def signature(scene: str, jobs) -> dict:
    """Everything that decides the pixels of every view."""
    return {
        "format": FORMAT,
        "version": VERSION,
        "scene": scene,
        "renderer": renderer_fingerprint(),
        "views": [{"frame": j.frame, "spp": j.spp, "seed": j.seed, "camera": j.camera.to_json()} for j in jobs],
    }


def digest(sig: dict) -> str:
    return hashlib.sha256(json.dumps(sig, sort_keys=True).encode()).hexdigest()[:16]


def staging_dir(out, sig: dict) -> Path:
    out = Path(out)
    return out.with_name(f".{out.name}.staging-{digest(sig)}")


# ------------------------------------------------------------------------------ staging folder
class Staging:
    """The views of one capture on disk, beside its asset: ``views/JJJJJJ.npz`` (rgb, depth).

    Use as a context manager: it takes the folder's lock (``flock``; released when the
    process dies, however it dies).
    """

    def __init__(self, out, sig: dict, shapes: list[tuple[int, int]]):
        self.out = Path(out)
        self.sig = sig
        self.dir = staging_dir(out, sig)
        self.views = self.dir / "views"
        self.shapes = shapes
        self._lock = None

    def __enter__(self):
        self.views.mkdir(parents=True, exist_ok=True)
        fd = os.open(self.dir / "lock", os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            holder = os.pread(fd, 200, 0).decode(errors="replace").strip() or "another process"
            os.close(fd)
            raise Error(f"{self.dir}: another capture of {self.out} is running ({holder}); "
                        "wait for it to finish or stop it") from None
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"pid {os.getpid()} on {socket.gethostname()}\n".encode(), 0)
        self._lock = fd
        plan = self.dir / PLAN
        if plan.is_file():
            try:
                old = json.loads(plan.read_text())
            except (OSError, ValueError):
                old = None
            if old != self.sig:  # a digest collision or a hand-edited folder: never mix
                self.close()
                raise Error(f"{self.dir}: holds a different capture (its {PLAN} differs); delete the folder")
        else:
            _write_atomic(plan, json.dumps(self.sig, sort_keys=True).encode())
        return self

    def __exit__(self, *exc):
        self.close()
        return False

    def close(self):
        if self._lock is not None:
            os.close(self._lock)
            self._lock = None

    def path(self, j: int) -> Path:
        return self.views / f"{j:06d}.npz"

    def scan(self) -> set[int]:
        """Indices of the good views on disk; half-written and damaged files are removed."""
        for stale in self.views.glob("*.tmp-*"):
            stale.unlink(missing_ok=True)
        done = set()
        for p in self.views.glob("*.npz"):
            try:
                j = int(p.stem)
            except ValueError:
                p.unlink(missing_ok=True)
                continue
            if 0 <= j < len(self.shapes) and self._load(p, j, check=True) is not None:
                done.add(j)
            else:
                p.unlink(missing_ok=True)
        return done

    def _load(self, p: Path, j: int, check: bool):
        try:
            with np.load(p, allow_pickle=False) as z:
                rgb, depth = z["rgb"], z["depth"]
        except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile):
            if check:
                return None
            raise Error(f"{p}: damaged staged view; rerun the capture to render it again") from None
        h, w = self.shapes[j]
        ok = (rgb.dtype == np.float32 and depth.dtype == np.float32 and rgb.shape == (h, w, 3)
              and depth.shape == (h, w) and np.isfinite(rgb).all() and not np.isnan(depth).any()
              and (rgb >= 0).all() and (rgb <= 1).all())
        if not ok:
            if check:
                return None
            raise Error(f"{p}: staged view has the wrong shape or values; rerun the capture")
        return rgb, depth

    def load(self, j: int):
        return self._load(self.path(j), j, check=False)

    def save(self, j: int, rgb: np.ndarray, depth: np.ndarray) -> None:
        p = self.path(j)
        tmp = p.with_name(f"{p.name}.tmp-{os.getpid()}")
        with open(tmp, "wb") as fh:
            np.savez(fh, rgb=rgb, depth=depth)
        os.replace(tmp, p)

    def remove(self) -> None:
        shutil.rmtree(self.dir, ignore_errors=True)


def _write_atomic(path: Path, data: bytes) -> None:
    tmp = path.with_name(f"{path.name}.tmp-{os.getpid()}")
    tmp.write_bytes(data)
    os.replace(tmp, path)


def _remove_dead_writers(out: Path) -> None:
    """Temporary asset folders (``.NAME.writing-PID``) left on this host by killed captures."""
    for p in out.parent.glob(f".{out.name}.writing-*"):
        try:
            pid = int(p.name.rsplit("-", 1)[1])
        except ValueError:
            continue
        if pid == os.getpid():
            continue
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            shutil.rmtree(p, ignore_errors=True)
        except PermissionError:
            pass


# ------------------------------------------------------------------------------ the task
def render_batch(scene: str, items: list, fingerprint: str) -> list:
    """Worker side: path-trace ``items`` [(index, frame, camera, spp, seed)] of the built-in
    ``scene``, single-threaded. Returns [(index, rgb, depth)]."""
    from lfplay.capture import scenes

    mine = renderer_fingerprint()
    if mine != fingerprint:
        raise Error(f"worker {socket.gethostname()} pid {os.getpid()} runs a different lfplay tracer "
                    f"(fingerprint {mine}, the client's {fingerprint}); install the same lfplay on every worker")
    sc = scenes.get(scene)
    out = []
    for j, frame, camera, spp, seed in items:
        rgb, depth = scenes.render(sc, camera, spp=spp, frame=frame, seed=seed, threads=1)
        out.append((j, rgb, depth))
    return out


def batches(jobs, todo: list[int], batch: int) -> list[list[int]]:
    """Missing view indices in tasks of at most ``batch`` consecutive views of one frame."""
    groups, cur = [], []
    for j in todo:
        if cur and (len(cur) >= batch or jobs[j].frame != jobs[cur[-1]].frame or j != cur[-1] + 1):
            groups.append(cur)
            cur = []
        cur.append(j)
    if cur:
        groups.append(cur)
    return groups


# ------------------------------------------------------------------------------ the client side
@contextlib.contextmanager
def cluster_views(scene, jobs, out, *, workers: int | None = None, scheduler: str | None = None, batch: int = 1,
                  bar=None, log=None, keep_in_memory: int | None = None):
    """A context manager giving an iterator of (rgb, depth) for ``jobs`` in order, rendered
    on a Dask cluster (see the module's docstring). The staging folder is removed when the
    block ends without an error (after the asset writer inside it has committed)."""
    check_workers(workers, scheduler)
    if isinstance(batch, bool) or not isinstance(batch, int) or not 1 <= batch <= 4096:
        raise Error(f"--batch: expected an integer from 1 to 4096 (views per task), got {batch!r}")
    require_distributed()
    if out is None:
        raise Error("capture: an output folder is required")
    name = scene_name(scene)
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    sig = signature(name, jobs)
    shapes = [(j.camera.intrinsics.height, j.camera.intrinsics.width) for j in jobs]
    # views that arrive ahead of the writer stay in memory up to about two frames' worth
    per_frame = max(1, sum(1 for j in jobs if j.frame == jobs[0].frame))
    ahead = 2 * per_frame if keep_in_memory is None else keep_in_memory
    if log and hasattr(bar, "write"):  # above a tqdm bar, not through it
        log = lambda msg: bar.write(msg, file=sys.stderr)  # noqa: E731
    with Staging(out, sig, shapes) as st:
        _remove_dead_writers(out)
        done = st.scan()
        todo = [j for j in range(len(jobs)) if j not in done]
        if log:
            where = f"--scheduler {scheduler}" if scheduler else f"{workers} local workers"
            log(f"[lfplay] capture {name}: {len(jobs)} views, {len(done)} already in {st.dir}, "
                f"rendering {len(todo)} on {where}")
        if bar is not None and done:
            bar.update(len(done))
        client_cm = open_client(workers, scheduler) if todo else contextlib.nullcontext()
        with client_cm as client:
            views = _stream(client, st, name, jobs, todo, done, batch, bar, ahead)
            try:
                yield views
            finally:
                views.close()  # cancels what is still queued, before the client closes
        st.remove()


def _stream(client, st: Staging, name: str, jobs, todo, done: set, batch: int, bar, ahead: int):
    distributed = require_distributed()
    futures = {}  # future -> the view indices it renders
    fp = renderer_fingerprint() if todo else None
    # keys unique to this run: a scheduler that still holds an earlier run's results (a
    # client that closed late) must not hand them to this one in place of new tasks
    tag = f"{digest(st.sig)}-{uuid.uuid4().hex[:8]}"

    def submit(groups, again=0):
        out = []
        for g, idx in enumerate(groups):
            items = [(j, jobs[j].frame, jobs[j].camera, jobs[j].spp, jobs[j].seed) for j in idx]
            key = f"lfplay-view-{tag}-{idx[0]:06d}-{idx[-1]:06d}" + (f"-again{again}" if again else "")
            f = client.submit(render_batch, name, items, fp, key=key, retries=RETRIES,
                              priority=len(groups) - g, pure=False)
            futures[f] = idx
            out.append(f)
        return out

    first = submit(batches(jobs, todo, batch)) if todo else []
    # on this client's own event loop (as_completed otherwise tracks futures on the default
    # client's loop, which need not be this one)
    results = distributed.as_completed(first, with_results=True, raise_errors=True, loop=client.loop) if first else None
    buffer = {}
    have = set(done)
    again = 0

    delivered = set()  # futures as_completed has handed over

    def next_result():
        """The next finished task's result. Where no result comes for ``STALL_S`` although
        views are missing (a completion this client never heard of, seen under heavy load):
        a task that has finished is read directly; one whose result the scheduler holds while
        this client still waits for it is submitted again under a new key (the tracer is
        deterministic, so whichever copy arrives first is the same view)."""
        nonlocal again
        quiet = time.monotonic()
        while not results.has_ready():
            if results.is_empty():
                raise StopIteration
            time.sleep(0.02)
            if time.monotonic() - quiet > STALL_S:
                quiet = time.monotonic()
                missing = [f for f in futures if f not in delivered and not f.cancelled()
                           and not set(futures[f]) <= have]
                for f in missing:
                    if f.done():
                        delivered.add(f)
                        return f, f.result()
                held = client.who_has(missing) if missing else {}
                lost = [f for f in missing if held.get(f.key)]
                if lost:
                    again += 1
                    results.update(submit([futures[f] for f in lost], again))
                    for f in lost:
                        delivered.add(f)  # replaced by the copy
                        f.cancel()
        f, res = next(results)
        delivered.add(f)
        return f, res

    try:
        for j in range(len(jobs)):
            while j not in have:
                try:
                    _fut, res = next_result()
                except StopIteration:
                    raise Error(f"capture: the cluster returned no result for view {j}") from None
                except distributed.KilledWorker as e:
                    raise Error(f"capture: a task kept killing its workers and was given up ({e}); "
                                "see the workers' logs (memory limit?)") from None
                if isinstance(res, BaseException):  # a cancelled duplicate
                    continue
                for k, rgb, depth in res:
                    if k in have:
                        continue
                    st.save(k, rgb, depth)
                    have.add(k)
                    if k - j < ahead:
                        buffer[k] = (rgb, depth)
                    if bar is not None:
                        bar.update(1)
            yield buffer.pop(j) if j in buffer else st.load(j)
    finally:
        for f in futures:
            f.cancel()
