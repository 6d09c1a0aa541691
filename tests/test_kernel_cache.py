"""The kernel cache: a fresh cache makes a stage say it compiles, once; a compiled module is
found there by the next process; lfplay.warmup sees every kernel module."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap


def _run(code: str, cache) -> subprocess.CompletedProcess:
    env = dict(os.environ, WARP_CACHE_PATH=str(cache))
    return subprocess.run([sys.executable, "-c", textwrap.dedent(code)], env=env, capture_output=True, text=True,
                          timeout=300)


def test_fresh_cache_notice_compile_then_cached(tmp_path):
    cache = tmp_path / "warp-cache"
    first = _run("""
        import warp as wp
        from lfplay import kernel_cache, warp_init
        warp_init.init()
        import lfplay.kernels.fill as fill
        print("pending", kernel_cache.pending(names=("fill",)))
        kernel_cache.notice("cpu", "fill stage", names=("fill",))
        kernel_cache.notice("cpu", "fill stage", names=("fill",))   # once per process and stage
        wp.load_module(fill, device="cpu")
        print("after", kernel_cache.pending(names=("fill",)))
        print("dir", kernel_cache.cache_dir())
    """, cache)
    assert first.returncode == 0, first.stderr
    assert "pending ['lfplay.kernels.fill']" in first.stdout and "after []" in first.stdout
    assert first.stderr.count("lfplay: compiling fill stage kernels (1 modules), first run only") == 1, first.stderr
    assert str(cache) in first.stdout and "warning" not in first.stderr.lower(), first.stderr
    second = _run("""
        from lfplay import kernel_cache, warp_init
        warp_init.init()
        import lfplay.kernels.fill
        print("pending", kernel_cache.pending(names=("fill",)))
        kernel_cache.notice("cpu", "fill stage", names=("fill",))
    """, cache)
    assert second.returncode == 0, second.stderr
    assert "pending []" in second.stdout and "compiling" not in second.stderr, second.stderr


def test_warmup_sees_every_kernel_module():
    from lfplay import warmup

    names = {m.name for m in warmup.modules()}
    for stage in ("planar", "sphere", "fill", "temporal", "raycast", "pathtrace", "probes", "depth_estimate"):
        assert any(stage in n for n in names), (stage, sorted(names))


def test_warmup_command_leaves_nothing_to_compile():
    """``lfplay warmup`` exits 0 and leaves every kernel module in the cache it names."""
    from lfplay import kernel_cache, warmup
    from lfplay.cli.app import main

    assert main(["warmup"]) == 0
    warmup.modules()
    assert kernel_cache.pending("cpu") == []
    assert main(["warmup", "--device", "tpu"]) == 2
