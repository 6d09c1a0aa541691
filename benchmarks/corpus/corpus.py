"""Build lfplay's Blender test corpus: scene -> .blend -> Cycles capture -> lfplay asset.

    python -m benchmarks.corpus.corpus [--scenes all|held-out|NAME,...] [--cache DIR] [--list]

For each scene: ``scenes_bpy.py`` builds the .blend procedurally (no downloaded assets),
``rigs/blender_capture.py`` renders the rig (colour + Cycles z-depth, sky = 1e10) and the
labelled held-out reference views (``--reference-file``; kinds inside / between / front /
behind / edge) at higher samples, plus two noise renders of every reference (capture
samples and reference samples, seed 1) so each scene's noise floor is known, and ``lfplay
pack`` turns the capture into an asset. Everything lands in the cache (default
``~/.cache/lfplay-corpus`` or ``$LFPLAY_CORPUS_CACHE``), never in the repository, in a
folder whose name carries a hash of the scene script, rig, references and settings, so an
edited scene is rebuilt and an unchanged one is reused. Blender runs with ``--threads 1``
under ``nice -n 10`` (the machine is shared). A capture interrupted half way resumes.

The six tuning scenes and the held-out ones (``HELD_OUT``), reported apart: held-out scenes
are not to be looked at while a method is being tuned. ``HELD_OUT_2`` (rail_yard, tea_table;
``scenes2_bpy.py``, ``--scenes held-out-2``) and ``HELD_OUT_3`` (night_market, a night scene
unlike the daylit others; ``scenes3_bpy.py``, ``--scenes held-out-3``) and ``HELD_OUT_4``
(sodium_tunnel, small bright lights in a road tunnel, ``scenes4_bpy.py``, ``--scenes
held-out-4``) are groups evaluated apart from the first pair (harbour, atrium); ``NIGHT`` (the
last two, ``--scenes night``) are the night scenes, reported as their own rows. ``--scenes
held-out`` is every held-out scene, ``all`` every scene.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import math
import os
import shutil
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

from lfplay.rigs import blender_capture as bc

HERE = Path(__file__).resolve().parent
SCENE_SCRIPT = HERE / "scenes_bpy.py"
# the second held-out pair: its own file (it imports scenes_bpy's helpers), so scenes_bpy.py and
# with it the cache keys of the first eight scenes stay as they were
SCENE_SCRIPT_2 = HERE / "scenes2_bpy.py"
# the held-out-3 scene: night, lit by its own lamps, glass that refracts
SCENE_SCRIPT_3 = HERE / "scenes3_bpy.py"
# the held-out-4 scene: small bright lights in the dark again, to check what night_market taught
SCENE_SCRIPT_4 = HERE / "scenes4_bpy.py"
CAPTURE_SCRIPT = Path(bc.__file__).resolve()
KINDS = ("inside", "between", "front", "behind", "edge")


@dataclass
class CorpusScene:
    name: str
    rig: dict  # rig JSON in lfplay world axes (captured with --anchor world)
    about: str
    held_out: bool = False
    refs: list = field(default_factory=list)  # filled by reference_set()
    group: str = ""  # "held-out-2": the held-out pair built after the method was settled
    scripts: tuple = (SCENE_SCRIPT,)  # hashed into the cache key; Blender runs the last one


def _planar(position, look_at, spacing, fov=50.0, n=5):
    return {"kind": "planar", "nx": n, "ny": n, "spacing": [spacing, spacing], "resolution": [128, 128],
            "fov_y_deg": fov, "position": position, "look_at": look_at, "up": [0, 1, 0]}


def _sphere(facing, center, radius, band, count=60, fov=50.0):
    return {"kind": "sphere", "facing": facing, "count": count, "radius": radius, "center": center,
            "resolution": [128, 128], "fov_y_deg": fov, "layout": "fibonacci", "band": band, "up": [0, 1, 0]}


# lfplay axes: (x, y, z) = Blender (x, z, -y); the Blender scenes look along +y, so the rigs look along -z.
SCENES = {s.name: s for s in [
    CorpusScene("brick_lane", _planar([0, 1.4, 0], [0, 1.3, -10], 0.08),
                "lane: brick walls 0.6-45 m, lamp posts, wires, chrome ball, text; tower 70 m; sky"),
    CorpusScene("forest_clearing", _planar([0, 0.9, 0], [0, 0.7, -10], 0.06),
                "grass blades from 0.5 m, thin trunks, leaf clouds to 40 m, hills 90 m; cloudy sky"),
    CorpusScene("workbench", _planar([0, 0.35, 0.05], [0, 0.05, -1.0], 0.02),
                "close-up: 1.5 mm wires at 0.2 m, chrome tools, printed page, window bars, skyline 10-40 m"),
    CorpusScene("statue_court", _sphere("in", [0, 0.6, 0], 2.0, [5, 70], fov=45.0),
                "chrome torus on a brick pedestal, thin fence, text; floor past the rig; buildings 30-40 m; sky"),
    CorpusScene("toy_city", _sphere("in", [0, 0.15, 0], 1.6, [15, 75], fov=55.0),
                "model town: tiny shop signs, glossy cars, antennas, trees; facade 25 m; sky"),
    CorpusScene("plaza", _sphere("out", [0, 1.6, 0], 0.25, [-35, 60], fov=75.0),
                "open plaza around the viewer: bench 0.8 m, lamp posts, chrome fountain, banner; towers 40-70 m; sky"),
    CorpusScene("harbour", _planar([0, 1.2, 0], [0, 0.9, -10], 0.1), held_out=True,
                about="glossy water, hulls with names, masts and rigging, pier 0.7 m, hills 60-120 m; sky"),
    CorpusScene("atrium", _sphere("out", [0, 1.5, 0], 0.25, [-40, 65], fov=75.0), held_out=True,
                about="indoor atrium: skylight and window to the sky, book spines with text, glossy floor, railing 0.9 m"),
    # the held-out-2 pair
    CorpusScene("rail_yard", _planar([0, 1.6, 0], [0, 1.3, -10], 0.09), held_out=True, group="held-out-2",
                scripts=(SCENE_SCRIPT, SCENE_SCRIPT_2),
                about="canyon rail yard: rails and sleepers running off, catenary wires, chrome tank wagon, "
                      "signs 2.6 m, rock wall, mesas 80-150 m; sky"),
    CorpusScene("tea_table", _sphere("in", [0, 0.5, 0], 2.0, [8, 72], fov=45.0), held_out=True,
                group="held-out-2", scripts=(SCENE_SCRIPT, SCENE_SCRIPT_2),
                about="tea table on terracotta tiles running 150 m on: glossy teapot, chess, books, plant, "
                      "spoked wheel, string of lights; trees 18-30 m, wall 38 m; sky"),
    # the third, made after every playback change of eight sessions, unlike all ten above
    CorpusScene("night_market", _planar([0, 1.5, 0], [0, 1.2, -10], 0.08), held_out=True, group="held-out-3",
                scripts=(SCENE_SCRIPT, SCENE_SCRIPT_3),
                about="night street market lit by its own lamps: bulb strings and neon text far above 1.0, "
                      "glass bottles and lantern (refraction), wet glossy street, thin poles and cables, "
                      "lit windows 30-60 m; dark sky"),
    # the fourth: small bright lights again, in a layout unlike night_market's, not tuned on
    CorpusScene("sodium_tunnel", _planar([-1.0, 1.4, 0], [-0.6, 1.3, -10], 0.08), held_out=True,
                group="held-out-4", scripts=(SCENE_SCRIPT, SCENE_SCRIPT_4),
                about="road tunnel: rows of small sodium lamps far above 1.0, cars with tail-lights and glass, "
                      "wet glossy road, lane studs, cable tray, emissive exit sign; dusk sky and lit skyline "
                      "90-140 m through the mouth"),
]}
TUNING = [n for n, s in SCENES.items() if not s.held_out]
HELD_OUT = [n for n, s in SCENES.items() if s.held_out]
HELD_OUT_2 = [n for n, s in SCENES.items() if s.group == "held-out-2"]
HELD_OUT_3 = [n for n, s in SCENES.items() if s.group == "held-out-3"]
HELD_OUT_4 = [n for n, s in SCENES.items() if s.group == "held-out-4"]
# the night scenes: small lights far brighter than the capture's 8-bit range; reported as their own rows
NIGHT = HELD_OUT_3 + HELD_OUT_4


# ------------------------------------------------------------------------------ reference poses
def _lin(*terms):
    out = [0.0, 0.0, 0.0]
    for s, v in terms:
        out = bc.add(out, bc.scale(v, s))
    return out


def _ref(name, kind, pos, target, up=(0, 1, 0), focal_scale=1.25):
    return {"name": name, "kind": kind, "position": pos, "look_at": target, "up": list(up), "focal_scale": focal_scale}


def planar_references(rig: dict) -> list[dict]:
    """Ten labelled poses around a planar rig: 2 inside, 2 between, 2 front, 2 behind, 2 edge."""
    f = bc.rig_frame(rig)
    u, v, n = ([f.rot[i][j] for i in range(3)] for j in range(3))  # n points back, away from the scene
    o = f.origin
    s = rig["spacing"][0]
    half = 0.5 * (rig["nx"] - 1) * s
    d = bc.norm(bc.sub(rig["look_at"], rig["position"]))

    def at(a, b, z):
        return _lin((1, o), (a * s, u), (b * s, v), (z * s, n))

    def ahead(p, du=0.0, dv=0.0):  # a target straight ahead, turned by du, dv (radians)
        return _lin((1, p), (-d, n), (d * math.tan(du), u), (d * math.tan(dv), v))

    e = half / s
    refs = [
        _ref("inside_0", "inside", at(0.3, -0.6, 0), ahead(at(0.3, -0.6, 0))),
        _ref("inside_1", "inside", at(-1.3, 0.8, 0.5), ahead(at(-1.3, 0.8, 0.5), 0.03, -0.02)),
        _ref("between_0", "between", at(0.5, 0.5, 0), ahead(at(0.5, 0.5, 0))),
        _ref("between_1", "between", at(-1.5, -0.5, 0), ahead(at(-1.5, -0.5, 0))),
        _ref("front_0", "front", at(0.2, 0.1, -3), ahead(at(0.2, 0.1, -3))),
        _ref("front_1", "front", at(-0.4, 0.3, -6), ahead(at(-0.4, 0.3, -6)), focal_scale=1.0),
        _ref("behind_0", "behind", at(0.3, -0.2, 5), ahead(at(0.3, -0.2, 5))),
        _ref("behind_1", "behind", at(-0.6, 0.4, 12), ahead(at(-0.6, 0.4, 12)), focal_scale=1.0),
        _ref("edge_0", "edge", at(e + 0.3, 0.5, 0), ahead(at(e + 0.3, 0.5, 0), math.radians(15)), focal_scale=1.0),
        _ref("edge_1", "edge", at(-e, -e, 0), ahead(at(-e, -e, 0), -math.radians(10), -math.radians(10)), focal_scale=1.0),
    ]
    return refs


def _dir(frame, lat_deg, phi):
    la = math.radians(lat_deg)
    return bc.matvec(frame, [math.cos(la) * math.cos(phi), math.cos(la) * math.sin(phi), math.sin(la)])


def sphere_references(rig: dict) -> list[dict]:
    """Ten labelled poses around a sphere rig (facing in: looking at the centre; out: outwards)."""
    c, r = rig["center"], rig["radius"]
    up = bc.normalize(rig["up"])
    frame = bc.frame_from_up(up)
    lo, hi = rig["band"]
    mid = 0.5 * (lo + hi)
    cams = bc.sphere_cameras(rig)
    dirs = [bc.normalize(bc.sub(p, c)) for _, _, p in cams]
    # a triangle of neighbouring cameras near mid-band: its centroid direction is "between"
    k0 = min(range(len(dirs)), key=lambda i: abs(math.degrees(math.asin(max(-1, min(1, bc.dot(dirs[i], up))))) - mid))
    nb = sorted(range(len(dirs)), key=lambda j: -bc.dot(dirs[j], dirs[k0]))[1:3]
    tri = bc.normalize(_lin((1, dirs[k0]), (1, dirs[nb[0]]), (1, dirs[nb[1]])))
    pair = bc.normalize(_lin((1, dirs[k0]), (1, dirs[nb[0]])))
    # off-camera directions inside the band for "inside"
    ins = [bc.normalize(_lin((0.7, dirs[k0]), (0.3, dirs[nb[1]]))), _dir(frame, lo + 0.7 * (hi - lo), 2.2)]
    refs = []
    if rig["facing"] == "in":
        def look(name, kind, dvec, dist, fs=1.25, tilt=None):
            p = _lin((1, c), (dist * r, dvec))
            t = c if tilt is None else _lin((1, c), (tilt, up))
            refs.append(_ref(name, kind, p, t, up, fs))

        look("inside_0", "inside", ins[0], 1.0)
        look("inside_1", "inside", ins[1], 1.05)
        look("between_0", "between", tri, 1.0)
        look("between_1", "between", pair, 1.0)
        look("front_0", "front", _dir(frame, mid, 0.4), 0.8, fs=1.0)
        look("front_1", "front", _dir(frame, mid + 10, 3.5), 0.65, fs=0.9)
        look("behind_0", "behind", _dir(frame, mid - 5, 1.3), 1.4)
        look("behind_1", "behind", _dir(frame, mid + 5, 4.6), 2.0, fs=1.6)
        look("edge_0", "edge", _dir(frame, hi + 12, 0.9), 1.0, fs=1.0)
        look("edge_1", "edge", _dir(frame, max(lo - 4, -89), 5.5), 1.0, fs=1.0, tilt=0.6 * r)
    else:
        def look(name, kind, pos_dir, pos_frac, look_dir, fs=1.0):
            p = _lin((1, c), (pos_frac * r, pos_dir))
            refs.append(_ref(name, kind, p, _lin((1, p), (1, look_dir)), up, fs))

        look("inside_0", "inside", ins[1], 0.3, _dir(frame, mid, 2.0), 1.25)
        look("inside_1", "inside", ins[0], 0.6, _dir(frame, mid + 5, 4.0), 1.25)
        look("between_0", "between", tri, 1.0, tri)
        look("between_1", "between", pair, 1.0, _dir(frame, mid - 10, 1.0))
        look("front_0", "front", _dir(frame, mid, 3.0), 2.0, _dir(frame, mid, 3.0))
        look("front_1", "front", _dir(frame, mid - 5, 5.0), 4.0, _dir(frame, mid - 8, 5.2))
        look("behind_0", "behind", _dir(frame, 0, 0.7), 0.0, _dir(frame, mid, 0.7))
        look("behind_1", "behind", _dir(frame, mid, 2.7), -0.5, _dir(frame, mid - 5, 2.7))
        look("edge_0", "edge", _dir(frame, 0, 1.5), 0.2, _dir(frame, lo - 25, 1.5))
        look("edge_1", "edge", _dir(frame, 0, 4.2), 0.2, _dir(frame, hi + 20, 4.2))
    return refs


REF_VS_REF = ("between_0", "edge_0")  # views that also get a second reference-sample render


def reference_set(scene: CorpusScene, st: "Settings | None" = None) -> list[dict]:
    """The scene's labelled references; each gets a second render at capture samples (seed 1),
    and ``REF_VS_REF`` also one at reference samples (seed 1), for the noise floor."""
    st = st or Settings()
    refs = planar_references(scene.rig) if scene.rig["kind"] == "planar" else sphere_references(scene.rig)
    if not st.ref_vs_ref_all:
        for r in refs:
            r["noise_renders"] = f"{st.samples}:1" + (f",{st.reference_samples}:1" if r["name"] in REF_VS_REF else "")
    return refs


# ------------------------------------------------------------------------------ building
@dataclass
class Settings:
    samples: int = 32  # capture spp
    reference_samples: int = 128
    threads: int = 1
    nice: int = 10
    # both noise renders for every reference (the first three scenes were built so); else the
    # reference-sample pair for REF_VS_REF only (cheaper on the shared machine)
    ref_vs_ref_all: bool = False


def default_cache() -> Path:
    return Path(os.environ.get("LFPLAY_CORPUS_CACHE") or Path.home() / ".cache" / "lfplay-corpus")


def scene_key(scene: CorpusScene, st: Settings) -> str:
    h = hashlib.sha256()
    for p in scene.scripts:
        h.update(p.read_bytes())
    h.update(json.dumps([scene.name, scene.rig, reference_set(scene, Settings(st.samples, st.reference_samples,
                                                                              ref_vs_ref_all=True)),
                         st.samples, st.reference_samples], sort_keys=True).encode())
    return h.hexdigest()[:10]


def scene_dir(cache: Path, scene: CorpusScene, st: Settings) -> Path:
    return cache / f"{scene.name}_{st.samples}spp_{st.reference_samples}ref_{scene_key(scene, st)}"


def _run(cmd, log, cwd=None):
    t0 = time.perf_counter()
    p = subprocess.run(cmd, cwd=cwd, capture_output=True, text=True)
    if p.returncode != 0:
        tail = "\n".join((p.stdout + p.stderr).splitlines()[-25:])
        raise RuntimeError(f"command failed ({p.returncode}): {' '.join(map(str, cmd))}\n{tail}")
    return time.perf_counter() - t0, p.stdout


def build(name: str, cache: Path | None = None, st: Settings | None = None, log=print) -> Path:
    """Build (or reuse) one corpus scene; returns its folder (``asset/``, ``capture/``, ``build.json``)."""
    scene = SCENES[name]
    st = st or Settings()
    cache = Path(cache or default_cache())
    d = scene_dir(cache, scene, st)
    info_path = d / "build.json"
    if info_path.is_file() and (d / "asset" / "lightfield.json").is_file():
        return d
    d.mkdir(parents=True, exist_ok=True)
    blender = shutil.which("blender")
    if blender is None:
        raise RuntimeError("blender not found on PATH (apt-get install -y blender)")
    nice = ["nice", "-n", str(st.nice)] if st.nice and shutil.which("nice") else []
    info = {"scene": name, "about": scene.about, "held_out": scene.held_out, "rig": scene.rig,
            "samples": st.samples, "reference_samples": st.reference_samples, "threads": st.threads}
    blend = d / f"{name}.blend"
    if not blend.is_file():
        secs, _ = _run(nice + [blender, "-b", "--factory-startup", "--python", str(scene.scripts[-1]), "--",
                               "--scene", name, "--save", str(blend)], log)
        info["build_s"] = round(secs, 1)
    (d / "rig.json").write_text(json.dumps(scene.rig, indent=1))
    refs = reference_set(scene, st)
    (d / "references.json").write_text(json.dumps({"references": refs}, indent=1))
    log(f"[corpus] {name}: capturing ({len(bc.rig_cameras(bc.world_spec(scene.rig, bc.Frame.identity())))} cameras, "
        f"{len(refs)} references) -> {d}")
    secs, _ = _run(nice + [blender, "-b", str(blend), "--python", str(CAPTURE_SCRIPT), "--",
                           "--rig", str(d / "rig.json"), "--out", str(d / "capture"), "--anchor", "world",
                           "--samples", str(st.samples), "--reference-samples", str(st.reference_samples),
                           "--reference-file", str(d / "references.json"),
                           "--noise-renders", f"{st.samples}:1,{st.reference_samples}:1",
                           "--threads", str(st.threads)], log)
    info["capture_s"] = round(secs, 1)
    asset = d / "asset"
    if asset.exists():
        shutil.rmtree(asset)
    lfplay = Path(sys.executable).with_name("lfplay")
    cmd = [str(lfplay)] if lfplay.is_file() else [sys.executable, "-m", "lfplay.cli"]
    secs, _ = _run(nice + cmd + ["pack", str(d / "capture"), "--out", str(asset)], log)
    info["pack_s"] = round(secs, 1)
    info_path.write_text(json.dumps(info, indent=1))
    log(f"[corpus] {name}: done (capture {info['capture_s']} s)")
    return d


def reference_kinds(folder: Path) -> dict:
    """{reference name: {"kind", "noise": [{"samples", "seed", "color"}]}} from a built scene's capture.json."""
    plan = json.loads((Path(folder) / "capture" / "capture.json").read_text())
    return {r["name"]: {"kind": r.get("kind", "inside"), "samples": r.get("samples"), "color": r["color"],
                        "noise": r.get("noise", [])} for r in plan["references"]}


def select(text: str) -> list[str]:
    if text == "all":
        return TUNING + HELD_OUT
    if text == "tuning":
        return list(TUNING)
    if text == "held-out":
        return list(HELD_OUT)
    if text == "held-out-2":
        return list(HELD_OUT_2)
    if text == "held-out-3":
        return list(HELD_OUT_3)
    if text == "held-out-4":
        return list(HELD_OUT_4)
    if text == "night":
        return list(NIGHT)
    names = [t for t in text.split(",") if t]
    bad = [n for n in names if n not in SCENES]
    if bad:
        raise SystemExit(f"--scenes: unknown scene(s) {', '.join(bad)}; known: {', '.join(SCENES)}")
    return names


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m benchmarks.corpus.corpus", description=__doc__.split("\n\n")[0])
    ap.add_argument("--scenes", default="all",
                    help="all, tuning, held-out (every held-out scene), held-out-2 (the second pair), held-out-3 "
                         "(night_market), held-out-4 (sodium_tunnel), night (both night scenes) or NAME,NAME "
                         "(default all)")
    ap.add_argument("--cache", type=Path, default=None, help="cache folder (default ~/.cache/lfplay-corpus)")
    ap.add_argument("--samples", type=int, default=32)
    ap.add_argument("--reference-samples", type=int, default=128)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--list", action="store_true", help="list the scenes and exit")
    a = ap.parse_args(argv)
    if a.list:
        for n, s in SCENES.items():
            print(f"{n:<16} {s.rig['kind']:<7} {s.rig.get('facing', ''):<4} "
                  f"{(s.group or 'held-out') if s.held_out else 'tuning':<10} {s.about}")
        return 0
    st = Settings(a.samples, a.reference_samples, a.threads)
    for n in select(a.scenes):
        print(build(n, a.cache, st), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
