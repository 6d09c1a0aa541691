"""``QueuedWriter``: frames written on a thread of their own lose nothing and keep their order."""

from __future__ import annotations

import time

import numpy as np
import pytest

from lfplay.errors import Error
from lfplay.playback.output import QueuedWriter, VideoWriter, read_video


def _frame(i, n, h=32, w=48):
    """A frame whose brightness tells its index (H.264 keeps a flat grey within a few levels)."""
    return np.full((h, w, 3), 20 + round(200 * i / max(1, n - 1)), np.uint8)


def test_every_frame_reaches_the_mp4_in_order(tmp_path):
    n = 40
    out = tmp_path / "order.mp4"
    with VideoWriter(out, fps=24) as v, QueuedWriter(v, depth=2) as q:
        for i in range(n):
            q.write(_frame(i, n))
            if i % 7 == 0:
                time.sleep(0.01)  # the writer catches up, then falls behind again
    got = read_video(out)
    assert len(got) == n
    levels = [float(f.mean()) for f in got]
    want = [float(_frame(i, n).mean()) for i in range(n)]
    assert np.allclose(levels, want, atol=3.0), (levels, want)


def test_a_slow_writer_holds_the_caller_back_not_the_frames():
    class Slow:
        count = 0

        def __init__(self):
            self.seen = []

        def write(self, rgb):
            time.sleep(0.005)
            self.seen.append(int(rgb[0, 0, 0]))
            self.count += 1

    w = Slow()
    with QueuedWriter(w, depth=3) as q:
        for i in range(30):
            q.write(np.full((2, 2, 3), i, np.uint8))
            assert q._q.qsize() <= 3  # bounded: the caller waits rather than queueing without end
    assert w.seen == list(range(30)) and q.count == 30


def test_a_failing_write_is_raised_on_the_callers_thread(tmp_path):
    out = tmp_path / "sizes.mp4"
    with pytest.raises(Error, match="differs from the first frame"):
        with VideoWriter(out, fps=24) as v, QueuedWriter(v) as q:
            q.write(np.zeros((16, 16, 3), np.uint8))
            q.write(np.zeros((8, 8, 3), np.uint8))  # a different size: the writer's thread fails
            for _ in range(20):
                time.sleep(0.01)
                q.write(np.zeros((16, 16, 3), np.uint8))
    assert not out.exists()  # nothing appears at the target
