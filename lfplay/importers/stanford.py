"""Stanford (New) Light Field Archive folders (``out_RR_CC_Y_X.png|jpg``, gantry positions
in the file names)."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from lfplay.asset.images import read_images
from lfplay import limits
from lfplay.errors import Error
from lfplay.geometry.camera import Camera, Intrinsics
from lfplay.geometry.pose import Pose
from lfplay.geometry.rig import typical_spacing
from lfplay.asset.depth import depth_mode
from lfplay.importers.common import (
    ImportReport,
    _write,
    auto_depth,
    estimate_for_import,
    fit_surface,
    focus_depth,
    focus_on_surface,
    parse_holdout,
)

# out_RR_CC_Y_X.png, and the variant with a trailing underscore (out_00_00_-399.77_671.23_.png)
_NUM = r"(-?\d+(?:\.\d*)?|-?\.\d+)"
_STANFORD_NAME = re.compile(rf"out_(\d+)_(\d+)_{_NUM}_{_NUM}_?\.(png|jpe?g)$", re.IGNORECASE)

# Assumptions for the Stanford archive, which records neither focal length nor units:
STANFORD_UNIT_M = 0.001  # gantry coordinates taken as millimetres
STANFORD_FOV_Y_DEG = 40.0  # a plausible field of view for the gantry's camera (override with fov_y_deg)
STANFORD_PLANE_M = 0.5  # distance of the plane the archive's images were rectified to (zero disparity)


def import_stanford(src, out, holdout=(), *, fov_y_deg: float | None = None, unit_m: float = STANFORD_UNIT_M,
                    plane_m: float = STANFORD_PLANE_M, depth: str = "auto", progress: bool = False) -> ImportReport:
    """Import a Stanford (New) Light Field Archive folder of ``out_RR_CC_Y_X.png|jpg``.

    The archive gives each camera's gantry position (Y, X) in its file name but no focal
    length, units or depth, and its images are rectified so that one plane has zero
    disparity. The importer assumes (and records in the manifest under ``"import"``):

    - gantry units are millimetres (``unit_m``); the camera x axis runs with the column
      index and y against the row index (images ordered left to right, top to bottom as
      seen from the camera), so the gantry's X axis runs right to left;
    - a vertical field of view of ``fov_y_deg`` (default 40 degrees);
    - the rectification plane lies ``plane_m`` in front of the rig: cameras are parallel with
      shifted sensors (as in the HCI benchmark), so disparity 0 lies there.

    The archive has no depth: ``depth`` "none" gives focus-plane playback, "estimate"
    estimates per-camera depth from the views (``lfplay.depth.estimate``), "auto" estimates it
    where ``common.auto_depth`` finds that quick and the views overlapping.
    The default focus distance is photo-consistent (the median of the central kept camera's
    per-pixel most photo-consistent depths), not the rectification plane.
    """
    mode = depth_mode(depth)
    src = Path(src)
    if not src.is_dir():
        raise Error(f"{src}: not a folder")
    entries = []
    for f in sorted(src.iterdir()):
        m = _STANFORD_NAME.fullmatch(f.name)
        if m:
            entries.append((int(m.group(1)), int(m.group(2)), float(m.group(3)), float(m.group(4)), f))
    if not entries:
        raise Error(f"{src}: no Stanford archive images (expected files named out_RR_CC_Y_X.png or .jpg)")
    rows = sorted({e[0] for e in entries})
    cols = sorted({e[1] for e in entries})
    grid_seen = {(e[0], e[1]) for e in entries}
    if len(grid_seen) != len(entries):
        raise Error(f"{src}: two images share a grid position")
    missing = [(r, c) for r in rows for c in cols if (r, c) not in grid_seen]
    if missing:
        raise Error(f"{src}: incomplete grid, no image for row {missing[0][0]}, column {missing[0][1]}")
    entries.sort(key=lambda e: (e[0], e[1]))
    limits.check("cameras", len(entries), f"{src}: image count")
    images = read_images([e[4] for e in entries])
    for e, img in zip(entries, images):
        if img.shape != images[0].shape:
            raise Error(f"{e[4]}: size {img.shape[1]}x{img.shape[0]} differs from {entries[0][4].name}'s "
                        f"{images[0].shape[1]}x{images[0].shape[0]}; all images must share one size")
    h, w = images[0].shape[:2]
    fov = STANFORD_FOV_Y_DEG if fov_y_deg is None else fov_y_deg
    k0 = Intrinsics.from_fov(w, h, fov)
    ys = np.array([e[2] for e in entries]) * unit_m
    xs = np.array([e[3] for e in entries]) * unit_m
    px = -(xs - xs.mean())
    py = ys - ys.mean()
    cams = []
    for (r, c, *_), x, y in zip(entries, px, py):
        k = Intrinsics(w, h, k0.fx, k0.fy, k0.cx + k0.fx * x / plane_m, k0.cy - k0.fy * y / plane_m)
        cams.append(Camera(Pose((x, y, 0.0)), k, f"cam_{r:02d}_{c:02d}"))
    grid = {(e[0], e[1]): i for i, e in enumerate(entries)}
    hold = parse_holdout(holdout, [c.name for c in cams], grid)
    keep = [i for i in range(len(cams)) if i not in hold]
    surface, name, resid, fit = fit_surface([cams[i] for i in keep], "plane")
    report = ImportReport("stanford", str(src), surface=name, residual=resid, fit=fit,
                          surface_reason="plane: the archive's cameras are a planar gantry grid")
    report.notes += [
        f"gantry units taken as {unit_m:g} m; camera x runs with the column index (gantry X reversed)",
        f"assumed vertical field of view {fov:g} degrees (focal {k0.fy:.4g} px); the archive records none",
        f"images rectified to a plane taken {plane_m:g} m in front of the rig (shifted sensors)",
    ]
    depths = None
    if mode == "estimate":
        depths = estimate_for_import(cams, images, hold, report, progress=progress)
    elif mode == "auto":
        depths = auto_depth(cams, images, hold, report, progress=progress)
    else:
        report.notes.append("--depth none: focus-plane playback only")
    focus_depth(cams, images, depths, hold, report)
    focus = focus_on_surface(report, cams, surface)
    spec = {"kind": "imported", "format": "stanford", "nx": len(cols), "ny": len(rows),
            "spacing": [float(typical_spacing(np.stack([px, py, 0 * px], 1)))] * 2, "resolution": [w, h]}
    extra = {"stanford": {"rectification_plane_m": float(plane_m)}}
    return _write(out, report, cams, surface, images, depths, hold, spec, extra=extra, focus=focus)


# -------------------------------------------------------------------------- transforms
