"""The bodies of the ``lfplay`` commands: ``cmd_NAME(args) -> exit code``.

Each checks its options, then its outputs (``common.output``: the real path to write, never
on, around or inside an input), before any work; the library does the work."""

from __future__ import annotations

import json
import os
import shutil
import sys
import time
from pathlib import Path

from lfplay.cli.common import call, lazy, max_pixels, output, parse_device, parse_focus, parse_size, positive
from lfplay.errors import Error


def cmd_demo(a) -> int:
    run = lazy("lfplay.demo", "run")
    positive("--frames", a.frames)
    positive("--spp", a.spp)
    positive("--size", a.size)
    if a.scene is not None:
        from lfplay.capture import scenes

        scenes.get(a.scene)
    device = parse_device(a.device)
    res = call(run, a.out, scene=a.scene, frames=a.frames, spp=a.spp, size=a.size, composite=a.composite or None,
               device=device)
    print(f"demo written to {Path(res['video']).parent if isinstance(res, dict) and res.get('video') else a.out}")
    return 0


def _warm(device: str) -> dict:
    """Compile what is not yet in the kernel cache, saying so on stderr."""
    from lfplay.warmup import warmup

    return warmup(device, progress=lambda line: print(f"lfplay warmup: {line}", file=sys.stderr, flush=True))


def cmd_warmup(a) -> int:
    res = _warm(parse_device(a.device))
    done = f"compiled {len(res['compiled'])} in {res['seconds']:.1f} s" if res["compiled"] else "nothing to compile"
    print(f"kernels ready: {done}, {res['cached']} already cached ({res['cache']})")
    return 0


def cmd_capture(a) -> int:
    capture = lazy("lfplay.capture.rig_capture", "capture")
    from lfplay.geometry.rig import load_rig

    rig = a.rig
    if rig is None:
        from lfplay.capture import scenes

        rig = scenes.get(a.scene).suggested_rig
    else:
        load_rig(rig)  # fail early, with the rig's own message
    positive("--frames", a.frames)
    positive("--spp", a.spp)
    positive("--probe-spp", a.probe_spp)
    if a.probes is not None:  # fail early, naming the spec
        from lfplay.capture import probes, scenes

        probes.parse_spec(a.probes, scenes.get(a.scene))
    device = parse_device(a.device)
    t0 = time.perf_counter()
    cluster = {}
    if a.workers is not None or a.scheduler is not None:  # on Dask: lfplay.capture.cluster
        from lfplay.capture.cluster import check_workers, require_distributed

        check_workers(a.workers, a.scheduler)
        require_distributed()
        cluster = dict(workers=a.workers, scheduler=a.scheduler, batch=a.batch)
    sources = [v for v in (a.rig, a.probes) if v and Path(v).exists()]
    with output(a, sources=sources) as out:
        call(capture, a.scene, rig, out, spp=a.spp, frames=a.frames, codec=a.codec, crf=a.crf, probes=a.probes,
             probe_spp=a.probe_spp, device=device, **cluster)
    print(f"captured {a.scene} to {out} in {time.perf_counter() - t0:.1f} s")
    _tune_after_write(out, device, focus=False)  # the depth-mode aperture, so that playback searches none
    return 0


def cmd_capture_blender(a, script_args) -> int:
    run = lazy("lfplay.capture.blender_cluster", "capture_blender")
    from lfplay.asset.outputs import check_output, what_is_there
    from lfplay.capture.blender_cluster import CAPTURE_FILE

    sources = [a.blend] + ([a.rig] if Path(a.rig).exists() else [])
    out = check_output(a.out, sources=sources, force=True)  # never on, around or inside an input
    there = what_is_there(out)
    if there in ("file", "link", "video") or (there not in ("absent", "empty") and not (out / CAPTURE_FILE).is_file()):
        raise Error(f"--out {a.out}: exists and is not a capture-blender folder (no {CAPTURE_FILE}); capture-blender "
                    "writes into a new or empty folder, or resumes its own capture: choose a new path")
    t0 = time.perf_counter()
    res = run(a.blend, a.rig, out, script_args, workers=a.workers, scheduler=a.scheduler, batch=a.batch,
              blender=a.blender)
    print(f"captured {a.blend} to {out} in {time.perf_counter() - t0:.1f} s ({res['rendered']} views rendered, "
          f"{res['kept']} kept); pack it with: lfplay pack {out} --out ASSET")
    return 0


def cmd_pack(a) -> int:
    pack = lazy("lfplay.capture.pack", "pack_folder")
    if not Path(a.images).exists():
        raise Error(f"{a.images}: image folder not found")
    with output(a, sources=[a.images, a.rig if a.rig and Path(a.rig).exists() else None]) as out:
        call(pack, a.images, a.rig, out, codec=a.codec, crf=a.crf, pix_fmt=a.pix_fmt,
             color_encoding=a.color_encoding, depth_encoding=a.depth_encoding, fps=a.fps,
             progress=True, depth=a.depth, level=a.level, group_side=a.group_side)
    print(f"packed {a.images} to {out}")
    _tune_after_write(out)
    st = json.loads((out / "lightfield.json").read_text(encoding="utf-8")).get("depth_stats")
    if isinstance(st, dict):
        print(f"  depth texels: {st.get('sky')} of {st.get('texels')} sky, {st.get('invalid')} invalid: nothing there")
    return 0


def cmd_scenes(a) -> int:
    from lfplay.capture import scenes

    rows = []
    for n in scenes.names():
        s = scenes.get(n)
        kind = s.suggested_rig.get("kind", "?")
        if kind == "sphere":
            kind = f"sphere-{s.suggested_rig.get('facing', '?')}"
        rows.append((n, str(s.frames), f"{s.fps:g}", kind, s.description))
    head = ("scene", "frames", "fps", "rig", "description")
    wid = [max(len(r[i]) for r in rows + [head]) for i in range(4)]
    print("  ".join(h.ljust(w) for h, w in zip(head[:4], wid)) + "  " + head[4])
    for r in rows:
        print("  ".join(c.ljust(w) for c, w in zip(r[:4], wid)) + "  " + r[4])
    return 0


def cmd_import(a) -> int:
    from lfplay.importers import import_light_field

    holdout = a.holdout
    if holdout is None and a.format == "hci":
        holdout = ["4,4"]
    if a.skip_missing and a.format != "transforms":
        raise Error(f"--skip-missing: only for the transforms format, not {a.format}")
    if a.spacing is not None and a.format != "grid":
        raise Error(f"--spacing: only for the grid format, not {a.format}")
    opts = dict(surface=a.surface, fov_y_deg=positive("--fov", a.fov), spacing=positive("--spacing", a.spacing),
                skip_missing=a.skip_missing or None, depth=a.depth, progress=True)
    src = Path(a.src)
    folder = src.parent if src.is_file() else src  # a transforms.json's images lie in its folder
    with output(a, sources=[a.src, folder]) as out:
        rep = import_light_field(a.format, a.src, out, holdout or [], **{k: v for k, v in opts.items() if v is not None})
    print(rep.summary())
    _tune_after_write(out)
    print(f"wrote {out}")
    return 0


def _aperture_line(ap) -> str:
    return (f"{ap['radius']:g} camera spacings, exponent {ap['exponent']:g} ({ap['method']} on "
            f"{len(ap['cameras'])} held-out cameras)")


def _tune_after_write(out, device: str = "cpu", focus: bool = True) -> None:
    """The default focus plane of a new asset (``focus``) and, where it has depth, its
    depth-mode aperture, chosen by cross-validation and stored in it
    (``lfplay.playback.player.tune_focus``); a line says each choice."""
    from lfplay.playback.player import tune_focus

    t0 = time.perf_counter()
    try:
        recs = call(tune_focus, out, device=device, focus=focus)
    except Error as e:  # the asset stands as written, with the importer's default focus
        print(f"  default focus: the importer's ({e})" if focus else f"  depth aperture: chosen at playback ({e})")
        return
    rec, ap = recs["focus"], recs["depth_aperture"]
    dt = f"{time.perf_counter() - t0:.1f} s"
    if rec is not None:
        print(f"  default focus: {rec['distance']:.4g} ({rec['method']} on {len(rec['cameras'])} held-out cameras, "
              f"{rec['psnr_db']:.2f} dB, {len(rec['candidates'])} planes over {rec['range_from']}, {dt})")
    if ap is not None:
        print(f"  depth aperture: {_aperture_line(ap)}" + ("" if rec is not None else f", {dt}"))


def cmd_tune(a) -> int:
    from lfplay.asset.reader import read_asset
    from lfplay.playback.player import tune_focus

    device = parse_device(a.device)
    read_asset(a.asset).files.close()  # a bad asset is refused before any work
    rows = []

    def show(distance, db):
        rows.append((distance, db))
        print(f"  plane {distance:10.5g}  {db:7.3f} dB", flush=True)

    print(f"focus candidates of {a.asset} (distance from the rig surface, PSNR of held-out cameras rebuilt "
          "from their neighbours):")
    recs = call(tune_focus, a.asset, device=device, progress=show)
    rec, ap = recs["focus"], recs["depth_aperture"]
    print(f"chose {rec['distance']:.5g} ({rec['psnr_db']:.3f} dB, {len(rows)} planes over {rec['range_from']}; "
          f"held out {', '.join(rec['cameras'])}); stored in {a.asset}")
    if ap is not None:
        print(f"depth-mode aperture: {_aperture_line(ap)}; stored in {a.asset}")
    return 0


def cmd_play(a) -> int:
    import numpy as np

    from lfplay import limits
    from lfplay.geometry.paths import load_path
    from lfplay.geometry.pose import StereoRig
    from lfplay.playback.output import open_output
    from lfplay.playback.settings import DEFAULT_ITERATIONS
    from lfplay.playback.player import open as open_player

    w, h = parse_size(a.size, max_pixels(a))
    focus = parse_focus(a.focus) if a.focus is not None else None
    positive("--fps", a.fps)
    positive("--fov", a.fov)
    positive("--aperture", a.aperture)
    if a.stereo:
        StereoRig(a.ipd)
    device = parse_device(a.device)
    player = open_player(a.asset, device=device)
    path = load_path(a.path, up=player.up)  # keyframes without "up" use the asset's
    if focus is None:  # the default: depth where there is some, else the focus plane, said once
        focus = "depth" if player.asset.has_depth else "plane"
        if focus == "plane":
            print(f"lfplay: {a.asset} has no depth: playing with the focus plane (an import with --depth estimate "
                  "gives photos per-camera depth, for depth-based playback)", file=sys.stderr)
    if focus == "depth" and not player.asset.has_depth:
        raise Error(f"--focus depth: asset {a.asset} has no depth; use --focus plane or a distance")
    fps = a.fps or player.fps
    fov = a.fov or player.asset.cameras[len(player.asset.cameras) // 2].intrinsics.fov_y_deg
    kw = dict(width=w, height=h, fov_y_deg=fov, focus=focus, aperture_radius=a.aperture,
              aperture_exponent=a.exponent, iterations=DEFAULT_ITERATIONS if a.iterations is None else a.iterations,
              resample=a.resample)
    limits.check("frames", path.duration * fps + 1, f"--path {a.path} at {fps:g} fps: frames to render "
                 f"({path.duration:g} s x {fps:g} fps)")
    times = path.sample_times(fps)
    from tqdm import tqdm

    from lfplay.playback.output import QueuedWriter

    # by default each eye's depth search is seeded by its last frame (a Session's fast path);
    # --full-search searches every pixel of every frame
    tms = None
    if getattr(a, "full_search", False):
        kw["coarse"] = False  # no frame seeded, by its last frame or by a grid of its own pixels
    elif focus == "depth":
        from lfplay.playback.temporal import TemporalDepth

        tms = [TemporalDepth(), TemporalDepth()]
    ms = []
    t_all = time.perf_counter()
    rel = [float(t - path.start) for t in times]
    with output(a, sources=[a.asset, a.path]) as dest, open_output(dest, fps=fps) as sink, \
            QueuedWriter(sink) as out, _Prefetch(player, need_depth=(focus == "depth")) as pre:
        for n, t in enumerate(tqdm(times, desc="play", unit="frame", file=sys.stderr, disable=None)):
            pose = path.pose_at(t)
            pre.ready(rel[n])  # this frame's decode (started while the last one rendered)
            if n + 1 < len(rel):
                pre.start(rel[n + 1])  # the next one's, while this one renders
            if a.stereo:
                left, right = player.render_eyes(StereoRig(a.ipd).eyes(pose), rel[n], temporal=tms or (None, None),
                                                 **kw)
                rgb = np.concatenate([left.rgb, right.rgb], axis=1)
                ms.append(left.ms + right.ms)
            else:
                f = player.render(pose, t=rel[n], temporal=tms[0] if tms else None, **kw)
                rgb = f.rgb
                ms.append(f.ms)
            out.write(rgb)  # encoded and written on the writer's thread
    total = time.perf_counter() - t_all
    ms_arr = np.array(ms)
    eyes = " (both eyes)" if a.stereo else ""
    print(f"{len(ms)} frames {w * (2 if a.stereo else 1)}x{h} to {dest} in {total:.2f} s ({len(ms) / total:.1f} fps "
          f"with decode and write); render {ms_arr.mean():.1f} ms per frame{eyes} (median {np.median(ms_arr):.1f}, "
          f"max {ms_arr.max():.1f}){'' if tms else ', full search' if focus == 'depth' else ''}")
    return 0


class _Prefetch:
    """``lfplay play``'s decode ahead: on one thread of its own, the asset frames the next
    output frame needs (its frame, and frame 0 where the loop fades into it) are decoded and
    uploaded while this one renders. ``ready(t)`` waits for t's before it renders: every
    decode runs on that one thread, so a frame is never decoded twice nor a video stream read
    by two threads at once; a decode failure is raised there, as the render would.
    Assets of camera groups decode per view (``lfplay.playback.groups``): nothing is fetched."""

    def __init__(self, player, need_depth: bool):
        from concurrent.futures import ThreadPoolExecutor

        self.player = player
        self.need_depth = need_depth
        self.on = getattr(player.asset, "groups", None) is None and player.frames > 1
        self._pool = ThreadPoolExecutor(1, thread_name_prefix="lfplay-prefetch") if self.on else None
        self._jobs: dict = {}

    def _frames(self, t):
        p = self.player
        i = p.frame_index(t)
        return [i] + ([0] if p.loop_weight(t) > 0 and i != 0 else [])

    def start(self, t) -> None:
        if not self.on:
            return
        for i in self._frames(t):
            if i not in self._jobs and not self.player.has_state(i, self.need_depth):
                self._jobs[i] = self._pool.submit(self.player.state, i, self.need_depth)

    def ready(self, t) -> None:
        if not self.on:
            return
        self.start(t)  # every decode goes through the one thread (a video stream is read by one at a time)
        for i in self._frames(t):
            job = self._jobs.pop(i, None)
            if job is not None:
                job.result()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
        return False


def cmd_eval(a) -> int:
    import contextlib

    evaluate = lazy("lfplay.eval.evaluate", "evaluate")
    fmt = lazy("lfplay.eval.evaluate", "format_table")
    from lfplay.asset.folders import commit_folder
    from lfplay.asset.temps import temp_name
    from lfplay.asset.outputs import JSON_TAG, MARK, check_output, guard_replace, permit, what_is_there
    from lfplay.asset.reader import read_asset

    focus = parse_focus(a.focus, allow_all=True)
    device = parse_device(a.device)
    size = parse_size(a.size, max_pixels(a)) if a.size is not None else None
    read_asset(a.asset)  # validate first: a bad asset is bad input
    force = bool(a.force)
    js = save = None
    if a.json:
        js = check_output(a.json, sources=[a.asset], force=force, option="--json")
        if what_is_there(js) in ("empty", "asset", "folder") or (js.is_dir() and not js.is_symlink()):
            raise Error(f"--json {a.json}: is a folder, expected a file name")
    if a.save:
        save = check_output(a.save, sources=[a.asset], force=force, option="--save")
        if save.exists() and not save.is_dir():
            raise Error(f"--save {a.save}: exists and is not a folder, expected a folder for the images")
        if js is not None and (js == save or save in js.parents):
            raise Error(f"--json {a.json}: lies inside --save {a.save}, which is replaced as a whole; "
                        "choose a path outside it")
    tmp_save = None
    if save is not None:
        tmp_save = temp_name(save)
        shutil.rmtree(tmp_save, ignore_errors=True)
        tmp_save.mkdir(parents=True)
        (tmp_save / MARK).write_text("images written by lfplay eval --save; lfplay may replace this folder\n")
    try:
        res = call(evaluate, a.asset, focus=focus, save=tmp_save, size=size, device=device)
        if tmp_save is not None:
            with permit(save) if force else contextlib.nullcontext():
                commit_folder(tmp_save, save)
            tmp_save = None
    finally:
        if tmp_save is not None:
            shutil.rmtree(tmp_save, ignore_errors=True)
    print(fmt(res))
    if js is not None:
        body = json.dumps(res, indent=1, default=_json_default)
        text = JSON_TAG.decode() + (", " + body[1:] if body.strip() != "{}" else "}")
        js.parent.mkdir(parents=True, exist_ok=True)
        tmp = temp_name(js)
        tmp.write_text(text, encoding="utf-8")
        try:
            with permit(js) if force else contextlib.nullcontext():
                guard_replace(js)  # at the swap, as every replace: the real target, lfplay's own or --force
                os.replace(tmp, js)
        finally:
            tmp.unlink(missing_ok=True)
        print(f"wrote {js}")
    return 0


def _json_default(o):
    import numpy as np

    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, Path):
        return str(o)
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")
