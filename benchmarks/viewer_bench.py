"""The viewer section: ``lfplay view --render server`` end to end in headless Chromium, and
``lfplay play`` at video rate.

Viewer: a ``lfplay view`` process (warm kernel cache) serves the occlusion scene's 9x9 rig
at 512x512; a 512x512 Chromium page (software WebGL) opens it, drags the camera without
pause for ``DRAG_S`` seconds with ``page.mouse``, lets go and waits. Every figure comes from
the server's ``--stats`` file (one line per image sent) and the page's own clock:

- ``viewer_first_image_s``: page opened -> the first image sent;
- ``viewer_preview_fps``: previews sent while the mouse moved, per second;
- ``viewer_latency_ms_median``: median pose received -> image sent of those previews;
- ``viewer_refine_after_stop_s``: mouse let go -> the full-size final frame sent
  (``viewer_refine_first_after_stop_s``: the first full-size image of any pass).

Play: ``lfplay play`` of an animated video asset (the demo's: 24 frames through a 3x3 rig
at 96 px, H.264) along the demo's camera path at 512x512, to MP4, timed end to end
(``play_fps_512``: frames / wall seconds of the command, decode and MP4 write included);
``play_psnr_default_vs_full_db``: PSNR of the default's frames against ``--full-search``'s on
the same frames (PNG output, no codec in between); ``play_db_vs_full``: the default's dB cost
against the full search where a truth scores both (``play_db_cost``: the benchmark scene's
path-traced references, reached along a play-rate path), the largest over the references.

    python -m benchmarks.viewer_bench [--quick] [--cache DIR]
"""

from __future__ import annotations

import json
import math
import os
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

CHROMIUM = "/usr/bin/chromium"
ARGS = ["--no-sandbox", "--use-gl=swiftshader", "--enable-unsafe-swiftshader"]
SIZE = 512
DRAG_S = 6.0
AFTER_S = 4.0


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _warm_cache() -> dict:
    """Every kernel module in Warp's cache first (``lfplay.warmup``): the figures are a warm
    cache's, as a user's second run sees them."""
    from lfplay.warmup import warmup

    return warmup("cpu")


def _lines(path: Path) -> list[dict]:
    if not path.exists():
        return []
    return [json.loads(x) for x in path.read_text().splitlines() if x.strip()]


def viewer(asset: Path, work: Path, log=print) -> dict:
    """The headless-browser drag against a ``lfplay view`` process (see the module docstring)."""
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        return {"status": "skipped: playwright is not installed"}
    if not Path(CHROMIUM).exists():
        return {"status": f"skipped: {CHROMIUM} is missing"}
    work.mkdir(parents=True, exist_ok=True)
    _warm_cache()
    stats = work / "viewer-stats.jsonl"
    stats.unlink(missing_ok=True)
    port = _free_port()
    cmd = [sys.executable, "-m", "lfplay.cli", "view", str(asset), "--render", "server", "--port", str(port),
           "--size", f"{SIZE}x{SIZE}", "--stats", str(stats)]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, cwd=work)
    out: dict = {}
    try:
        t_start = time.time()
        line = ""
        while not line.startswith("lfplay view:"):  # the command prints its URL once it serves
            line = proc.stdout.readline()
            if not line and proc.poll() is not None:
                return {"status": f"lfplay view exited {proc.returncode}"}
        url = line.split(" at ", 1)[1].split(" ")[0]
        out["serve_s"] = round(time.time() - t_start, 2)
        with sync_playwright() as pw:
            b = pw.chromium.launch(executable_path=CHROMIUM, args=ARGS)
            page = b.new_page(viewport={"width": SIZE, "height": SIZE})
            t_open = time.time()
            page.goto(url)
            end = time.time() + 120
            while not _lines(stats) and time.time() < end:
                time.sleep(0.02)
            first = _lines(stats)
            if not first:
                return {"status": "no image within 120 s"}
            out["viewer_first_image_s"] = round(first[0]["t_sent"] - t_open, 3)
            out["page_first_pose_s"] = round(first[0]["t_pose"] - t_open, 3)  # the page's own load and connect
            # the first full-size frame, then the drag
            end = time.time() + 60
            while time.time() < end and not any(r["final"] for r in _lines(stats)):
                time.sleep(0.05)
            time.sleep(1.0)
            cx, cy, r = SIZE * 0.22, SIZE * 0.62, SIZE * 0.1  # left of the control panel, below the notice
            page.mouse.move(cx + r, cy)
            page.mouse.down()
            t_down = time.time()
            i = 0
            while time.time() - t_down < DRAG_S:
                a = 2 * math.pi * (time.time() - t_down) / 3.0  # a circle every 3 s: the camera orbits on
                # one call, several pointer events on the way (each call is a round trip to the page)
                page.mouse.move(cx + r * math.cos(a), cy + 0.5 * r * math.sin(a), steps=4)
                i += 1
            t_up = time.time()
            page.mouse.up()
            time.sleep(AFTER_S)
            b.close()
        rows = _lines(stats)
        drag = [x for x in rows if x["kind"] == "preview" and t_down + 0.3 <= x["t_sent"] <= t_up]
        span = t_up - (t_down + 0.3)
        lat = [1e3 * (x["t_sent"] - x["t_pose"]) for x in drag]
        after = [x for x in rows if x["kind"] == "refine" and x["t_sent"] > t_up
                 and x["width"] == SIZE and x["height"] == SIZE]
        out.update({
            "viewer_preview_fps": round(len(drag) / span, 2),
            "viewer_latency_ms_median": round(float(np.median(lat)), 1) if lat else None,
            "viewer_latency_ms_p90": round(float(np.percentile(lat, 90)), 1) if lat else None,
            "preview_sizes": sorted({f"{x['width']}x{x['height']}" for x in drag})[:3] + ["..."],
            "preview_pixels_median": int(np.median([x["width"] * x["height"] for x in drag])) if drag else None,
            "preview_render_ms_median": round(float(np.median([x["render_ms"] for x in drag])), 1) if drag else None,
            "mouse_moves": i,
            # distinct poses answered during the drag: as many as images means the page's
            # camera messages, not the server, set the rate
            "poses_answered": len({x["t_pose"] for x in drag}),
            "viewer_refine_first_after_stop_s": round(after[0]["t_sent"] - t_up, 3) if after else None,
            "viewer_refine_after_stop_s": next((round(x["t_sent"] - t_up, 3) for x in after if x["final"]), None),
            "images": len(rows),
        })
        return out
    finally:
        proc.terminate()
        try:
            proc.wait(timeout=20)
        except subprocess.TimeoutExpired:
            proc.kill()


def server_only(asset: Path, seconds: float = 4.0, hz: float = 50.0) -> dict:
    """The viewer's Session as ``lfplay view`` runs it, fed poses at ``hz`` (a browser's camera
    messages, 20 ms apart) with no browser: what the server sustains when the page is not the
    limit. Previews a second and median pose -> finished latency (before the encode)."""
    import lfplay
    from lfplay.geometry.pose import Pose
    from lfplay.playback.session import Session
    from lfplay.viewer import app

    p = lfplay.open(asset)
    pose = p.default_pose
    fov = p.asset.cameras[len(p.asset.cameras) // 2].intrinsics.fov_y_deg
    got = []
    s = Session(p, SIZE, SIZE, fov, focus="depth", preview_scale=app.PREVIEW_MAX_SCALE, preview_fps=app.PREVIEW_FPS,
                refine_after=app.REFINE_AFTER, on_frame=lambda f, st: got.append((time.perf_counter(), st.latency_ms,
                                                                                  f.rgb.shape)))
    try:
        s.wait(s.submit(pose))
        t0 = time.perf_counter()
        i = 0
        while time.perf_counter() - t0 < seconds:
            a = 2 * math.pi * i / (hz * 3.0)
            q = Pose(pose.position + 0.05 * np.array([math.cos(a), 0.5 * math.sin(a), 0.0]), pose.orientation)
            s.submit(q, preview=True)
            i += 1
            time.sleep(max(0.0, t0 + i / hz - time.perf_counter()))
        t1 = time.perf_counter()
    finally:
        s.close()
        p.close()
    drag = [g for g in got if t0 + 0.3 <= g[0] <= t1]
    return {"previews_per_s": round(len(drag) / (t1 - t0 - 0.3), 2),
            "latency_ms_median": round(float(np.median([g[1] for g in drag])), 1) if drag else None,
            "pixels_median": int(np.median([g[2][0] * g[2][1] for g in drag])) if drag else None, "poses_per_s": hz}


def play(asset: Path, work: Path, frames: int = 48, log=print) -> dict:
    """``lfplay play`` at 512x512: end-to-end fps (MP4), and the default against --full-search (PNG)."""
    import lfplay
    from lfplay.demo import demo_path

    work.mkdir(parents=True, exist_ok=True)
    _warm_cache()
    p = lfplay.open(asset)
    poses = demo_path(p, frames)
    keys = [{"t": i / p.fps, "position": [float(v) for v in q.position], "orientation": [float(v) for v in q.orientation]}
            for i, q in enumerate(poses)]
    p.close()
    path = work / "play-path.json"
    path.write_text(json.dumps({"keyframes": keys}))
    base = [sys.executable, "-m", "lfplay.cli", "play", str(asset), "--path", str(path), "--size", f"{SIZE}x{SIZE}",
            "--fov", "34", "--force"]
    env = dict(os.environ, TQDM_DISABLE="1")

    def run(extra, out):
        t0 = time.perf_counter()
        r = subprocess.run(base + ["--out", str(out)] + extra, capture_output=True, text=True, env=env)
        if r.returncode != 0:
            raise RuntimeError(f"lfplay play failed: {r.stderr.strip()[-400:]}")
        return time.perf_counter() - t0, r.stdout.strip()

    run([], work / "warm.mp4")  # kernels loaded, asset in the page cache
    secs, fast_line = run([], work / "play.mp4")
    full_secs, full_line = run(["--full-search"], work / "play-full.mp4")
    from lfplay.playback.output import read_video

    n = len(read_video(work / "play.mp4"))
    # quality: PNG frames, no codec between the two
    run([], work / "png-default")
    run(["--full-search"], work / "png-full")
    import imageio.v3 as iio

    ps = []
    for f in sorted((work / "png-default").glob("frame_*.png")):
        a = iio.imread(f).astype(np.float64)
        b = iio.imread(work / "png-full" / f.name).astype(np.float64)
        mse = np.mean((a - b) ** 2)
        ps.append(99.0 if mse == 0 else 10 * math.log10(255.0 ** 2 / mse))
    return {"play_fps_512": round(n / secs, 2), "play_fps_512_full_search": round(n / full_secs, 2),
            "play_frames": n, "play_seconds": round(secs, 2), "play_line": fast_line, "play_full_line": full_line,
            "play_psnr_default_vs_full_db": {"min": round(min(ps), 2), "median": round(float(np.median(ps)), 2)}}


def play_db_cost(asset: Path, hz: float = 24.0, speed: float = 0.25, steps: int = 12) -> dict:
    """The play default's cost against the full search where there is a truth to score them
    by: on an asset with path-traced reference views, a play-rate camera path (poses 1/hz apart,
    the head moving at ``speed`` m/s and turning) that arrives at each reference pose, rendered
    as ``lfplay play`` renders it (``Player.render`` with a ``TemporalDepth``), its last frame
    scored against the reference beside the full search's frame: cost_db = PSNR(full) -
    PSNR(default)."""
    import lfplay
    from lfplay.playback.temporal import TemporalDepth

    from . import common as C
    from .realtime import head_path

    p = lfplay.open(asset)
    rows = []
    for ref in p.asset.references:
        gt = ref.load()
        k = ref.camera.intrinsics
        tm = TemporalDepth()
        for q in head_path(ref.camera.pose, steps, hz=hz, speed=speed, end=True):
            fast = p.render(q, intrinsics=k, focus="depth", temporal=tm).rgb
        full = p.render(ref.camera.pose, intrinsics=k, focus="depth").rgb
        rows.append({"view": ref.name, "psnr_full": round(C.psnr(full, gt), 3), "psnr_default": round(C.psnr(fast, gt), 3),
                     "cost_db": round(C.psnr(full, gt) - C.psnr(fast, gt), 3)})
    p.close()
    return {"rows": rows, "max_cost_db": max((r["cost_db"] for r in rows), default=None)}


def animated_asset(cache: Path, log=print) -> Path:
    """The demo's animated asset (24 frames, 3x3 rig, 96 px, H.264), captured once into the cache."""
    from lfplay.capture import scenes
    from lfplay.capture.rig_capture import capture

    from . import common as C

    out = cache / "demo_animated_3x3_96px_24f"
    if not out.is_dir():
        rig = dict(scenes.get("animated").suggested_rig, nx=3, ny=3, spacing=[0.15, 0.15], resolution=[96, 96])
        t0 = time.perf_counter()
        capture("animated", rig, out, spp=21, frames=24, references=False, progress=False, codec="h264", crf=18,
                pix_fmt="yuv444p")
        log(f"  captured {out.name} in {time.perf_counter() - t0:.0f} s")
    C.store_choices(out)  # as lfplay capture does: playback cross-validates nothing
    return out


def section(ctx) -> dict:
    from . import realtime as RT

    out: dict = {}
    static, _ = RT.rig_asset(ctx)
    work = ctx.out / "viewer-work"
    out["viewer"] = viewer(static, work, ctx.log)
    out["server_only"] = server_only(static)
    anim = animated_asset(ctx.cache, ctx.log)
    out["play"] = play(anim, work / "play", frames=48 if ctx.quick else 96, log=ctx.log)
    for part in ("viewer", "play"):
        for k, v in out[part].items():
            if k.startswith(("viewer_", "play_fps")):
                out[k] = v
    # the default's frames against the full search's on the play path (no truth there), and its
    # dB cost against the truth on the benchmark scene's references
    out["play_psnr_default_vs_full_db"] = out["play"].get("play_psnr_default_vs_full_db")
    out["play_db_cost"] = play_db_cost(static)
    out["play_db_vs_full"] = out["play_db_cost"]["max_cost_db"]
    return out


if __name__ == "__main__":
    import argparse

    ap = argparse.ArgumentParser()
    ap.add_argument("--cache", default=str(Path.home() / ".cache" / "lfplay-bench"))
    ap.add_argument("--out", default="/tmp/lfplay-viewer-bench")
    ap.add_argument("--only", choices=("viewer", "play"))
    a = ap.parse_args()
    cache, work = Path(a.cache), Path(a.out)
    res = {}
    if a.only in (None, "viewer"):
        class Ctx:
            pass
        c = Ctx()
        c.cache, c.quick, c.log = cache, True, print
        from benchmarks import realtime as RT

        res["viewer"] = viewer(RT.rig_asset(c)[0], work, print)
        res["server_only"] = server_only(RT.rig_asset(c)[0])
    if a.only in (None, "play"):
        res["play"] = play(animated_asset(cache), work / "play")
        class Ctx2:
            pass
        c2 = Ctx2()
        c2.cache, c2.quick, c2.log = cache, True, print
        from benchmarks import realtime as RT2

        res["play_db_cost"] = play_db_cost(RT2.rig_asset(c2)[0])
    print(json.dumps(res, indent=1))
