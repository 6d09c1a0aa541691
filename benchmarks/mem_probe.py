"""Play an asset through, every frame, and print peak RSS (subprocess of suite.memory)."""

import json
import sys
import time
from pathlib import Path


def rss(key: str) -> float:
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith(key):
            return int(line.split()[1]) / 1024.0
    return float("nan")


def main(path: str) -> None:
    import lfplay

    p = lfplay.open(path)
    pose = p.default_pose
    p.render(pose, 128, 128, 40.0, focus="depth", t=0.0)
    first = rss("VmHWM")
    t0 = time.perf_counter()
    for i in range(p.frames):
        p.render(pose, 128, 128, 40.0, focus="depth", t=i / p.fps)
    wall = time.perf_counter() - t0
    print(json.dumps({"peak_rss_mb": rss("VmHWM"), "after_first_frame_mb": first, "final_rss_mb": rss("VmRSS"),
                      "ms_per_frame": wall * 1e3 / p.frames}))


if __name__ == "__main__":
    main(sys.argv[1])
