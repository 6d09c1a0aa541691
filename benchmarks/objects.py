"""Benchmark: real-time-object queries against a light field, per 10,000 queries.

    python benchmarks/objects.py [--quick] --out DIR [--cache CACHE]

or as the ``objects`` section of ``benchmarks/run.py``. On the occlusion scene through its
suggested 5x5 rig (128 px tiles) with a 4x3x4 probe grid (and the same probes as a point
list, tetrahedralised), it times ``Player.raycast`` (rays from poses the rig covers),
``Player.collide_sphere``, ``Player.irradiance`` and ``Player.radiance_sh``: medians of
repeated runs after a warm-up, each scaled to 10,000 queries, with the default threads and
with one; and the NumPy twin of raycast on a few hundred rays for the speed-up of Warp.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

if __package__ in (None, ""):  # run as a script: make ``benchmarks`` importable
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
    __package__ = "benchmarks"

from benchmarks import common as C  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
import synthetic  # noqa: E402  (tests/synthetic.py: the test factories)

PROBES = "4x3x4"


def probe_asset(cache: Path, log=print) -> Path:
    """The occlusion scene with probes, from the cache or captured now (4 spp: geometry and
    probes do not depend on the cameras' colour noise)."""
    from lfplay.capture import scenes
    from lfplay.capture.rig_capture import capture

    rig = scenes.get("occlusion").suggested_rig
    out = cache / f"occlusion_probes_{C.cache_key(rig=rig, probes=PROBES, spp=4, v=1)}"
    if not out.is_dir():
        t0 = time.perf_counter()
        capture("occlusion", rig, out, spp=4, references=False, progress=False, probes=PROBES)
        log(f"  captured {out.name} in {time.perf_counter() - t0:.1f} s")
    return out


def queries(player, n: int, seed: int = 0):
    """Rays from poses the rig covers, sphere centres over the scene, points and normals in the probe hull."""
    rng = np.random.default_rng(seed)
    o, d = synthetic.covered_rays(player, n, rng)  # the raycast tests' own factory
    lo, hi = player.probes.min(0), player.probes.max(0)
    pts = lo + rng.random((n, 3)) * (hi - lo)
    nrm = rng.normal(size=(n, 3))
    nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
    centres = rng.uniform([-1.0, -0.5, -1.5], [1.0, 0.5, 1.5], (n, 3))
    return o, d, pts, nrm, centres


def objects(ctx) -> dict:
    import lfplay
    from lfplay import probe_format
    from lfplay.playback import probes
    from lfplay.reference import geometry as ref

    asset = probe_asset(ctx.cache, ctx.log)
    pl = lfplay.open(asset)
    n = 2000 if ctx.quick else 10000
    o, d, pts, nrm, centres = queries(pl, n)
    radii = np.full(n, 0.1)
    per = 1e4 / n
    pts_field = probes.field_of(pl.asset)
    tet = probes.Tetrahedralisation(pl.probes)  # the same probes as a point list

    def tet_irr():
        i, w = tet.weights(pts)
        sh = np.einsum("nk,nkcd->ncd", w, pts_field._sh[0][i])
        return probe_format.sh_irradiance(sh, nrm)

    pl.irradiance(pts[:10], nrm[:10])  # loads the probes
    fns = {
        "raycast": lambda: pl.raycast(o, d),
        "raycast_1_thread": lambda: pl.raycast(o, d, threads=1),
        "collide_sphere": lambda: pl.collide_sphere(centres, radii),
        "collide_sphere_1_thread": lambda: pl.collide_sphere(centres, radii, threads=1),
        "irradiance_grid": lambda: pl.irradiance(pts, nrm),
        "radiance_sh_grid": lambda: pl.radiance_sh(pts),
        "irradiance_tetrahedra": tet_irr,
    }
    for f in fns.values():  # warm-up: kernels compile and load outside the timing
        f()
    out = {"asset": asset.name, "queries_timed": n, "probes": len(pl.probes), "cameras": len(pl.asset.cameras),
           "ms_per_10k": {}}
    for name, f in fns.items():
        t = C.timeit(f, repeats=ctx.repeats)
        out["ms_per_10k"][name] = t["ms"] * per
        ctx.log(f"  {name}: {t['ms'] * per:.1f} ms per 10,000 queries")
    m = 200 if ctx.quick else 500
    st = pl.state(0)
    cams = ref.state_cameras(st)
    far = 30.0
    t_np = C.timeit(lambda: ref.raycast(cams, o[:m] - st.origin, d[:m], far), repeats=3, warmup=0)["ms"] * 1e4 / m
    t_wp = C.timeit(lambda: pl.raycast(o[:m], d[:m], max_distance=far), repeats=ctx.repeats)["ms"] * 1e4 / m
    out["raycast_numpy_reference_ms_per_10k"] = t_np
    out["raycast_speedup_vs_numpy_reference"] = C.ratio(t_np, t_wp)
    out["thread_speedup_raycast"] = C.ratio(out["ms_per_10k"]["raycast_1_thread"], out["ms_per_10k"]["raycast"])
    pl.close()
    return out


def main(argv=None) -> int:
    from benchmarks.suite import Ctx

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--out", required=True)
    ap.add_argument("--cache", default=str(Path.home() / ".cache" / "lfplay-bench"))
    a = ap.parse_args(argv)
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    cache = Path(a.cache)
    cache.mkdir(parents=True, exist_ok=True)
    import lfplay.playback.state

    lfplay.playback.state.warp()
    res = {"machine": C.machine_info(), "objects": objects(Ctx(out=out, cache=cache, quick=a.quick))}
    (out / "objects.json").write_text(json.dumps(res, indent=1, default=float))
    print(json.dumps(res["objects"], indent=1, default=float))
    return 0


if __name__ == "__main__":
    sys.exit(main())
