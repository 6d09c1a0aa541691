"""lfplay after os.fork(): the child of a process that decoded (and so started lfplay's thread
pools) decodes and renders too, instead of waiting forever on the parent's threads, which a
fork does not copy (multiprocessing's fork start method, Dask, pre-fork servers)."""

from __future__ import annotations

import subprocess
import sys
import textwrap

import pytest

pytestmark = pytest.mark.skipif(not hasattr(__import__("os"), "fork"), reason="needs os.fork")


def test_pools_work_in_a_forked_child(tmp_path):
    script = textwrap.dedent(f"""
        import os, sys, warnings
        sys.path.insert(0, {str(__import__('pathlib').Path(__file__).resolve().parents[1])!r})
        sys.path.insert(0, {str(__import__('pathlib').Path(__file__).resolve().parents[1] / 'cli')!r})
        warnings.simplefilter("ignore")
        import numpy as np
        from lfplay.asset import images
        from test_safety import write_asset
        import lfplay
        a = write_asset({str(tmp_path / 'a.lf')!r})
        images._rows(lambda r: None, 4, 2)  # the conversion pool, started in the parent
        player = lfplay.open(a)
        pose = player.default_pose
        player.render(pose, 8, 8, 40.0, focus="plane")
        pid = os.fork()
        if pid == 0:
            out = []
            images._rows(out.append, 4, 2)
            f = player.render(pose, 8, 8, 40.0, focus="plane")
            os._exit(0 if sorted(out) == [0, 1, 2, 3] and f.rgb.shape == (8, 8, 3) else 3)
        import signal, time
        t0 = time.monotonic()
        while time.monotonic() - t0 < 30:
            done, status = os.waitpid(pid, os.WNOHANG)
            if done:
                print("CHILD", os.waitstatus_to_exitcode(status))
                break
            time.sleep(0.05)
        else:
            os.kill(pid, signal.SIGKILL)
            os.waitpid(pid, 0)
            print("CHILD HUNG")
    """)
    r = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr[-2000:]
    assert "CHILD 0" in r.stdout, (r.stdout, r.stderr[-2000:])
