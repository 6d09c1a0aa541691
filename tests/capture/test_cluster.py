"""Capture on a Dask cluster (lfplay.capture.cluster): bit-identical assets, lost workers, a killed
client resumed, and Blender on the cluster.

A local cluster of two single-threaded worker processes is shared by the module (started
here, used through ``--scheduler``); the killed-client test starts its own with
``--workers 2`` in a subprocess. The tests skip where ``dask[distributed]`` is missing unless
``LFPLAY_REQUIRE_CLUSTER=1`` (CI sets it); the Blender test follows tests/test_blender.py
(``LFPLAY_REQUIRE_BLENDER=1``).
"""

from __future__ import annotations

import json
import logging
import os
import re
import shutil
import signal
import subprocess
import sys
import textwrap
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from lfplay import Error
from lfplay.capture.rig_capture import capture

RIG = {"kind": "planar", "nx": 3, "ny": 3, "spacing": [0.1, 0.1], "resolution": [24, 24], "fov_y_deg": 40.0,
       "position": [0, 0, 3], "look_at": [0, 0, 0]}
SCENE, FRAMES, SPP = "animated", 3, 48  # 27 camera views + 5 references
VIEWS = 9 * FRAMES + 5


def _distributed():
    try:
        import distributed
    except ImportError:
        if os.environ.get("LFPLAY_REQUIRE_CLUSTER") == "1":
            pytest.fail("LFPLAY_REQUIRE_CLUSTER=1 but dask[distributed] is not installed (pip install -e '.[cluster]')")
        pytest.skip("dask[distributed] is not installed (pip install -e '.[cluster]'; CI sets LFPLAY_REQUIRE_CLUSTER=1)")
    return distributed


@pytest.fixture(scope="module")
def dask_cluster():
    distributed = _distributed()
    env = {"LFPLAY_THREADS": "1", "OMP_NUM_THREADS": "1"}
    import dask

    from lfplay.capture.cluster import LOCAL_CONFIG

    # the tests read the scheduler's transition log: long enough for the whole module
    with dask.config.set({**LOCAL_CONFIG, "distributed.admin.low-level-log-length": 100_000}):
        cluster = distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=":0",
                                           silence_logs=logging.CRITICAL, env=env)
    client = distributed.Client(cluster)
    client.run(_warm)  # Warp's start-up in each worker, once
    yield cluster, client
    client.close()
    cluster.close()


def _warm():
    import lfplay.capture.cluster as cc

    cc.renderer_fingerprint()
    from lfplay.capture import scenes

    scenes._ensure_loaded()


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """The same capture in one process (the band threads of lfplay.parallel)."""
    out = tmp_path_factory.mktemp("ref") / "ref.lf"
    return capture(SCENE, RIG, out, spp=SPP, frames=FRAMES, progress=False)


def _files(root: Path) -> dict:
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


def assert_same_asset(a: Path, b: Path):
    fa, fb = _files(a), _files(b)
    assert sorted(fa) == sorted(fb)
    assert any(k.startswith("frames/depth_") for k in fa) and any(k.startswith("frames/color_") for k in fa)
    for k in fa:
        assert fa[k] == fb[k], f"{k} differs"


def _leftovers(out: Path) -> list[str]:
    return sorted(p.name for p in out.parent.glob(f".{out.name}.*"))


# ------------------------------------------------------------------------------ path tracer
@pytest.mark.slow
def test_cluster_capture_equals_in_process_bit_for_bit(dask_cluster, reference, tmp_path):
    cluster, _ = dask_cluster
    for batch in (1, 4, 1):  # finish order and task size differ; the asset does not (and a rerun
        # on the same scheduler renders afresh)
        out = tmp_path / f"b{batch}-{len(list(tmp_path.iterdir()))}.lf"
        capture(SCENE, RIG, out, spp=SPP, frames=FRAMES, progress=False, scheduler=cluster.scheduler_address,
                batch=batch)
        assert_same_asset(reference, out)
        assert _leftovers(out) == []  # staging removed once the asset was swapped in
    # a video asset (FFV1 colour, 16-bit FFV1 depth; Matroska written bitexact): the same bytes too
    one = capture(SCENE, RIG, tmp_path / "v1.lf", spp=SPP, frames=2, references=False, codec="ffv1", progress=False)
    two = capture(SCENE, RIG, tmp_path / "v2.lf", spp=SPP, frames=2, references=False, codec="ffv1", progress=False,
                  scheduler=cluster.scheduler_address, batch=2)
    fa, fb = _files(one), _files(two)
    assert sorted(fa) == sorted(fb) and "frames/color.mkv" in fa and "frames/depth.mkv" in fa
    assert all(fa[k] == fb[k] for k in fa), [k for k in fa if fa[k] != fb[k]]
    from lfplay.capture.cluster import batches

    class J:
        def __init__(self, f):
            self.frame = f

    jobs = [J(0)] * 5 + [J(1)] * 3
    assert batches(jobs, [0, 1, 2, 4, 5, 6, 7], 2) == [[0, 1], [2], [4], [5, 6], [7]]


@pytest.mark.slow
def test_killed_worker_is_retried(dask_cluster, reference, tmp_path):
    cluster, client = dask_cluster
    out = tmp_path / "kw.lf"
    err = []

    def run():
        try:
            capture(SCENE, RIG, out, spp=SPP, frames=FRAMES, progress=False, scheduler=cluster.scheduler_address)
        except BaseException as e:  # noqa: BLE001 - reported below
            err.append(e)

    n_log = len(cluster.scheduler.transition_log)
    t = threading.Thread(target=run)
    t.start()
    deadline = time.monotonic() + 60
    while len(list(tmp_path.glob(".kw.lf.staging-*/views/*.npz"))) < 4 and time.monotonic() < deadline:
        time.sleep(0.005)
    pid = next(iter(client.run(os.getpid).values()))
    os.kill(pid, signal.SIGKILL)  # mid-capture: its task (and any queued on it) is lost
    t.join(120)
    assert not t.is_alive() and not err, err
    assert_same_asset(reference, out)
    log = list(cluster.scheduler.transition_log)[n_log:]
    lost = {e[0] for e in log if e[1] == "processing" and e[2] == "released" and "worker" in str(e[4])}
    assert lost, "no task was running on the killed worker"
    done = {e[0] for e in log if e[1] == "processing" and e[2] == "memory"}
    assert lost <= done  # each lost task was run again, elsewhere, to the end
    client.wait_for_workers(2, timeout=60)  # the nanny restarted it


@pytest.mark.slow
def test_killed_client_rerun_renders_only_missing(dask_cluster, reference, tmp_path, capsys):
    cluster, _ = dask_cluster
    (tmp_path / "rig.json").write_text(json.dumps(RIG))
    out = tmp_path / "kc.lf"
    cmd = ["capture", SCENE, "--rig", str(tmp_path / "rig.json"), "--out", str(out), "--spp", str(SPP),
           "--frames", str(FRAMES)]
    p = subprocess.Popen([sys.executable, "-m", "lfplay.cli", *cmd, "--workers", "2"], cwd=tmp_path,
                         stdout=subprocess.PIPE, stderr=subprocess.STDOUT, start_new_session=True)
    try:
        deadline = time.monotonic() + 90
        while len(list(tmp_path.glob(".kc.lf.staging-*/views/*.npz"))) < 6 and time.monotonic() < deadline:
            assert p.poll() is None, p.stdout.read().decode()[-2000:]
            time.sleep(0.005)
        os.killpg(p.pid, signal.SIGKILL)  # the client and its local cluster, mid-capture
        p.wait(30)
    finally:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGKILL)
        p.stdout.close()
    _gone(p.pid)
    assert not out.exists()
    (staging,) = tmp_path.glob(".kc.lf.staging-*")
    views = sorted((staging / "views").glob("*.npz"))
    assert 6 <= len(views) < VIEWS
    # a half-written view and a damaged one: removed and rendered again
    (staging / "views" / "000999.npz.tmp-12345").write_bytes(b"half")
    damaged = views[1]
    damaged.write_bytes(damaged.read_bytes()[:-100])
    kept = [v for v in views if v != damaged]
    # the same command (on the shared cluster, to save a start-up)
    from lfplay.cli.app import main

    capsys.readouterr()
    n_log = len(cluster.scheduler.transition_log)
    assert main([*cmd, "--scheduler", cluster.scheduler_address]) == 0
    errtext = capsys.readouterr().err
    m = re.search(r"(\d+) views, (\d+) already in .*, rendering (\d+)", errtext)
    assert m, errtext
    assert (int(m[1]), int(m[2]), int(m[3])) == (VIEWS, len(kept), VIEWS - len(kept))
    # what the cluster rendered: one task per missing view, none of the kept ones
    ran = {e[0] for e in list(cluster.scheduler.transition_log)[n_log:] if e[2] == "memory"}
    starts = {int(k.split("-")[-2]) for k in ran}  # lfplay-view-DIGEST-RUN-FIRST-LAST
    assert len(ran) == VIEWS - len(kept) and not starts & {int(v.stem) for v in kept}
    # lfplay capture also stores the depth-mode aperture (tune_focus(..., focus=False)): so does
    # a copy of the in-process capture, then the two are the same bytes
    import shutil

    from lfplay.playback.player import tune_focus

    tuned = tmp_path / "ref-tuned.lf"
    shutil.copytree(reference, tuned)
    tune_focus(tuned, focus=False)
    assert_same_asset(tuned, out)
    assert _leftovers(out) == []  # staging and the dead client's temporary asset folder are gone


class _Unheard:
    """``distributed.as_completed`` that never hands over the first future to finish (it stays
    "not empty"): the lost completion seen under heavy load."""

    victim = None
    gave_up = False  # held for GIVE_UP_S and then handed over: the client never recovered it
    GIVE_UP_S = 15.0

    def __init__(self, futures, **kw):
        import distributed

        self.inner = distributed.client.as_completed(futures, **kw)
        self.held = None
        self.since = None

    def _hide(self):
        while self.held is None and type(self).victim is None and self.inner.has_ready():
            f, res = next(self.inner)
            if isinstance(res, BaseException):
                self._next = (f, res)
                return
            type(self).victim = f.key
            self.held, self.since = f, time.monotonic()
        if self.held is not None and time.monotonic() - self.since > self.GIVE_UP_S:
            type(self).gave_up = True
            self._next = (self.held, self.held.result())
            self.held = None

    _next = None

    def has_ready(self):
        self._hide()
        return self._next is not None or self.inner.has_ready()

    def is_empty(self):
        return self.held is None and self._next is None and self.inner.is_empty()

    def update(self, futures):
        self.inner.update(futures)

    def __next__(self):
        if self._next is not None:
            out, self._next = self._next, None
            return out
        return next(self.inner)


@pytest.mark.slow
@pytest.mark.parametrize("pending", [False, True], ids=["finished", "held-by-scheduler"])
def test_a_completion_never_heard_is_recovered(dask_cluster, reference, tmp_path, monkeypatch, pending):
    """A task whose completion never reaches the client: after ``STALL_S`` without news it is
    read directly (finished) or submitted again under a new key (the scheduler holds its result
    but the client's future says pending); the asset is the same bit for bit."""
    import distributed

    import lfplay.capture.cluster as cc

    cluster, _ = dask_cluster
    _Unheard.victim, _Unheard.gave_up = None, False
    monkeypatch.setattr(cc, "STALL_S", 0.5)
    monkeypatch.setattr(distributed, "as_completed", _Unheard)
    if pending:  # the client's copy also says not done, as seen while the scheduler held the result
        done = distributed.Future.done
        monkeypatch.setattr(distributed.Future, "done", lambda f: False if f.key == _Unheard.victim else done(f))
    out = tmp_path / "u.lf"
    capture(SCENE, RIG, out, spp=SPP, frames=FRAMES, progress=False, scheduler=cluster.scheduler_address)
    assert _Unheard.victim is not None  # a completion was in fact withheld
    assert not _Unheard.gave_up, f"the client waited {_Unheard.GIVE_UP_S} s for a result it never heard of"
    assert_same_asset(reference, out)
    # the scheduler's (bounded) transition log; keys are unique to a run, the victim's included
    again = {e[0] for e in cluster.scheduler.transition_log if e[2] == "memory" and str(e[0]).startswith(
        f"{_Unheard.victim}-again")}
    # finished: nothing rendered twice; held: exactly the withheld task again, under a new key
    assert again == ({f"{_Unheard.victim}-again1"} if pending else set())
    assert _leftovers(out) == []


def _gone(pgid: int, timeout: float = 20.0) -> None:
    """Every process of the killed client's group has exited."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        try:
            os.killpg(pgid, 0)
        except ProcessLookupError:
            return
        time.sleep(0.05)
    pytest.fail(f"processes of group {pgid} outlived their killed client")


def test_staging_folders_never_mix(tmp_path):
    """Different captures get different staging folders; a changed plan or a second client is refused."""
    from lfplay.capture.cluster import Staging, signature
    from lfplay.capture.rig_capture import ViewJob
    from lfplay.geometry.rig import load_rig

    cams = load_rig(RIG).cameras
    a = signature(SCENE, [ViewJob(0, c, 8, 0) for c in cams])
    b = signature(SCENE, [ViewJob(0, c, 16, 0) for c in cams])
    shapes = [(24, 24)] * len(cams)
    out = tmp_path / "x.lf"
    sa, sb = Staging(out, a, shapes), Staging(out, b, shapes)
    assert sa.dir != sb.dir and sa.dir.parent == sb.dir.parent == tmp_path
    with sa:
        with pytest.raises(Error, match="another capture of .* is running"):
            with Staging(out, a, shapes):
                pass
        rgb = np.full((24, 24, 3), 0.5, np.float32)
        sa.save(0, rgb, np.full((24, 24), np.inf, np.float32))
        sa.save(1, rgb, np.ones((24, 24), np.float32))
        sa.save(2, rgb * 3, np.ones((24, 24), np.float32))  # out of range: not a good view
        (sa.views / "000003.npz").write_bytes(b"PK\x03\x04garbage")
        assert sa.scan() == {0, 1}
        assert np.array_equal(sa.load(0)[0], rgb) and np.isinf(sa.load(0)[1]).all()
    (sa.dir / "plan.json").write_text(json.dumps(b))
    with pytest.raises(Error, match="holds a different capture"):
        with Staging(out, a, shapes):
            pass


def test_cluster_cli_errors(tmp_path, monkeypatch, capsys):
    from lfplay.cli.app import main

    out = tmp_path / "never.lf"
    for args, msg in ((["--workers", "0"], "--workers: expected an integer"),
                      (["--workers", "2", "--scheduler", "tcp://x:1"], "one or the other")):
        assert main(["capture", "plane", "--out", str(out), *args]) == 2
        err = capsys.readouterr().err
        assert msg in err and "Traceback" not in err
    monkeypatch.setitem(sys.modules, "distributed", None)  # as if the extra were not installed
    assert main(["capture", "plane", "--out", str(out), "--workers", "2"]) == 2
    err = capsys.readouterr().err
    assert "pip install 'lfplay[cluster]'" in err and err.count("\n") == 1
    assert not out.exists() and list(tmp_path.iterdir()) == []


def test_unreachable_scheduler_is_bad_input(tmp_path):
    _distributed()
    from lfplay.capture.cluster import open_client

    with pytest.raises(Error, match="--scheduler tcp://127.0.0.1:9: cannot connect"):
        with open_client(scheduler="tcp://127.0.0.1:9", timeout=1):
            pass


# ------------------------------------------------------------------------------ Blender
TINY_BLEND = textwrap.dedent('''
    import bpy, math, sys
    out = sys.argv[sys.argv.index("--") + 1]
    bpy.ops.wm.read_factory_settings(use_empty=True)
    sc = bpy.context.scene
    bpy.ops.mesh.primitive_plane_add(size=6)
    bpy.ops.mesh.primitive_cube_add(size=0.8, location=(0, 0, 0.4))
    cube = bpy.context.active_object
    cube.keyframe_insert("location", frame=1)
    cube.location = (0.5, 0, 0.4)
    cube.keyframe_insert("location", frame=2)
    bpy.ops.object.light_add(type="SUN", rotation=(math.radians(40), 0, math.radians(30)))
    w = bpy.data.worlds.new("w")
    sc.world = w
    w.use_nodes = True
    w.node_tree.nodes["Background"].inputs["Color"].default_value = (0.3, 0.35, 0.45, 1)
    bpy.ops.object.camera_add(location=(0, -3.5, 1.6), rotation=(math.radians(70), 0, 0))
    sc.camera = bpy.context.active_object
    bpy.ops.wm.save_as_mainfile(filepath=out)
''')


@pytest.fixture(scope="module")
def blender():
    exe = os.environ.get("LFPLAY_BLENDER") or shutil.which("blender")
    if exe is None:
        if os.environ.get("LFPLAY_REQUIRE_BLENDER") == "1":
            pytest.fail("LFPLAY_REQUIRE_BLENDER=1 but Blender is not installed (apt-get install blender)")
        pytest.skip("Blender is not installed (apt-get install blender; CI sets LFPLAY_REQUIRE_BLENDER=1 to fail instead)")
    return exe


@pytest.mark.blender
def test_capture_blender_on_cluster(blender, dask_cluster, tmp_path, capsys):
    from lfplay.asset.reader import read_asset
    from lfplay.cli.app import main
    from lfplay.capture.blender_cluster import script_path
    from lfplay.capture.pack import pack_folder

    cluster, _ = dask_cluster
    py = tmp_path / "tiny.py"
    py.write_text(TINY_BLEND)
    blend = tmp_path / "tiny.blend"
    r = subprocess.run([blender, "-b", "--factory-startup", "--python-exit-code", "1", "--python", str(py), "--",
                        str(blend)], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0 and blend.is_file(), r.stdout[-2000:] + r.stderr[-2000:]
    rig = {"kind": "planar", "nx": 2, "ny": 2, "spacing": [0.1, 0.1], "resolution": [16, 16], "fov_y_deg": 40.0,
           "position": [0, 0, 0]}
    (tmp_path / "rig.json").write_text(json.dumps(rig))
    opts = ["--samples", "4", "--references", "1", "--frames", "1:2"]  # 2 frames x 4 cameras + 1 reference
    cap = tmp_path / "cap"
    args = ["capture-blender", str(blend), "--rig", str(tmp_path / "rig.json"), "--out", str(cap),
            "--scheduler", cluster.scheduler_address, "--batch", "5", *opts]
    capsys.readouterr()
    assert main(args) == 0
    io = capsys.readouterr()
    assert "9 views, 0 already on disk, rendering 9 in 2 tasks" in io.err, io.err
    plan = json.loads((cap / "capture.json").read_text())
    assert plan["complete"] is True and plan["rendered"] == 9
    a = read_asset(pack_folder(cap, out=tmp_path / "asset"))
    assert len(a.cameras) == 4 and a.frames == 2 and len(a.references) == 1
    # the same capture in one Blender process: the same images
    one = tmp_path / "one"
    r = subprocess.run([blender, "-b", str(blend), "--python-exit-code", "1", "--python", str(script_path()), "--",
                        "--rig", str(tmp_path / "rig.json"), "--out", str(one), *opts], capture_output=True, text=True,
                       timeout=300)
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]
    b = read_asset(pack_folder(one, out=tmp_path / "asset_one"))
    for f in range(2):
        assert np.array_equal(a.load_color(f), b.load_color(f))
        assert np.array_equal(a.load_depth(f), b.load_depth(f))
    # one view lost (and a half-written file): the rerun renders that view only
    gone = cap / plan["cameras"][3]["frames"][1]["depth"]
    gone.unlink()
    (gone.parent / f"{gone.stem}.lfplay-tmp-999.exr").write_bytes(b"half")  # the script's temporary name
    assert main(args) == 0
    io = capsys.readouterr()
    assert "9 views, 8 already on disk, rendering 1 in 1 tasks" in io.err and "1 views rendered" in io.out
    assert gone.is_file() and not list(cap.rglob("*.lfplay-tmp-*"))
    # another capture into the same folder is refused, one line, exit 2
    assert main([*args[:-len(opts)], "--samples", "8", "--references", "1", "--frames", "1:2"]) == 2
    assert "holds a different capture (samples differ)" in capsys.readouterr().err
