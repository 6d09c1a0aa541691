"""Plain grids of sub-aperture images with no calibration at all: a folder of ``RR_CC.png``
(row, column), as Lytro decoders and many light-field tools write them, or of views numbered
in row-major order (``input_Cam000.png`` .. ``input_Cam080.png``, the HCI benchmark's and
EPINET's naming, without the benchmark's ``parameters.cfg``)."""

from __future__ import annotations

import re
from pathlib import Path

from lfplay import limits
from lfplay.asset.images import read_image
from lfplay.errors import Error
from lfplay.geometry.camera import Camera, Intrinsics
from lfplay.geometry.pose import Pose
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

# RR_CC.png (also .jpg/.jpeg/.tif), optionally after a prefix shared by every file (view_02_03.png)
_GRID_NAME = re.compile(r"(.*?)(\d+)_(\d+)\.(png|jpe?g|tiff?)$", re.IGNORECASE)

# NNN.png after a prefix shared by every file (input_Cam000.png): n x n views in row-major order
_INDEX_NAME = re.compile(r"(.*?)(\d+)\.(png|jpe?g|tiff?)$", re.IGNORECASE)

GRID_SPACING_M = 0.01  # assumed distance between neighbouring views (the files record none)
GRID_FOV_Y_DEG = 40.0  # assumed vertical field of view
# The views are taken as rectified to a plane (shifted sensors, as a plenoptic camera's
# sub-aperture views are at its main lens's focus): zero disparity lies where a point at
# infinity has a disparity of minus this fraction of the image width between neighbours, so
# that every focus plane of such a capture, nearer or farther than the zero-disparity one, is
# a plane in front of the rig.
GRID_INFINITY_DISPARITY = 1.0 / 16


def import_grid(src, out, holdout=(), *, spacing: float | None = None, fov_y_deg: float | None = None,
                depth: str = "auto", progress: bool = False) -> ImportReport:
    """Import a folder of sub-aperture images named ``RR_CC.png`` (row, column from 0 or 1).

    Nothing about the cameras is recorded in such a folder, so the importer assumes (and
    notes in the manifest under ``"import"``) parallel pinhole cameras on a regular grid:
    ``spacing`` metres apart (default 0.01), row 0 at the top, column 0 at the left, a
    vertical field of view of ``fov_y_deg`` (default 40 degrees). The folder has no depth:
    ``depth`` "none" gives focus-plane playback, "estimate" estimates per-camera depth from
    the views, "auto" estimates it where ``common.auto_depth`` finds that quick and the views
    overlapping. The views are taken as rectified, with zero disparity at the distance
    where a point at infinity has a disparity of ``GRID_INFINITY_DISPARITY`` of the image width
    (shifted sensors; disparity d = f b (1/z - 1/z0) in pixels per view step), so that views
    whose background has negative disparity, as a plenoptic camera's do, play through planes in
    front of the rig. The default focus distance is photo-consistent (as for every importer).
    """
    src = Path(src)
    if not src.is_dir():
        raise Error(f"{src}: not a folder (expected a folder of RR_CC.png sub-aperture images)")
    sp = GRID_SPACING_M if spacing is None else float(spacing)
    fov = GRID_FOV_Y_DEG if fov_y_deg is None else float(fov_y_deg)
    if not sp > 0:
        raise Error(f"--spacing: expected a positive distance in metres, got {spacing!r}")
    found = _scan(src, _GRID_NAME, lambda m: (int(m.group(2)), int(m.group(3))),
                  lambda rc: f"view row {rc[0]}, column {rc[1]}")
    how = "RR_CC"
    if not found:
        found = _indexed(src)
        how = "numbered"
    if not found:
        raise Error(f"{src}: no sub-aperture images (expected files named RR_CC.png, e.g. 00_00.png .. 08_08.png, "
                    "or n x n views numbered in row-major order, e.g. input_Cam000.png .. input_Cam080.png)")
    limits.check("cameras", len(found), f"{src}: image count")
    rows = sorted({r for r, _ in found})
    cols = sorted({c for _, c in found})
    missing = [(r, c) for r in rows for c in cols if (r, c) not in found]
    if missing:
        r, c = missing[0]
        raise Error(f"{src}: incomplete grid: {len(rows)} rows x {len(cols)} columns but {len(missing)} view(s) "
                    f"missing, first row {r}, column {c}")
    order = [(r, c) for r in rows for c in cols]
    images = []
    for rc in order:
        f = found[rc]
        img = read_image(f, expect=None if not images else (images[0].shape[1], images[0].shape[0]))
        images.append(img)
    h, w = images[0].shape[:2]
    k = Intrinsics.from_fov(w, h, fov)
    r0, c0 = (rows[0] + rows[-1]) / 2, (cols[0] + cols[-1]) / 2
    z0 = k.fx * sp / (GRID_INFINITY_DISPARITY * w)  # the zero-disparity distance
    cams = []
    for r, c in order:
        x, y = (c - c0) * sp, -(r - r0) * sp
        kc = Intrinsics(w, h, k.fx, k.fy, k.cx + k.fx * x / z0, k.cy - k.fy * y / z0)
        cams.append(Camera(Pose((x, y, 0.0)), kc, f"cam_{r:02d}_{c:02d}"))
    grid = {rc: i for i, rc in enumerate(order)}
    hold = parse_holdout(holdout, [c.name for c in cams], grid)
    keep = [i for i in range(len(cams)) if i not in hold]
    surface, name, resid, fit = fit_surface([cams[i] for i in keep], "plane")
    report = ImportReport("grid", str(src), surface=name, residual=resid, fit=fit)
    report.notes += [
        f"{len(rows)}x{len(cols)} views" + (" (numbered files taken in row-major order)" if how == "numbered" else "")
        + f"; assumed parallel cameras {sp:g} m apart (--spacing), row 0 at the top",
        f"assumed vertical field of view {fov:g} degrees (--fov); the folder records none",
        f"views taken as rectified to a plane {z0:.4g} m in front of the rig (shifted sensors: zero disparity "
        f"there, {GRID_INFINITY_DISPARITY * w:.3g} px at infinity)",
    ]
    depths = None
    mode = depth_mode(depth)
    if mode == "estimate":
        depths = estimate_for_import(cams, images, hold, report, progress=progress)
    elif mode == "auto":
        depths = auto_depth(cams, images, hold, report, progress=progress)
    else:
        report.notes.append("--depth none: focus-plane playback only")
    focus_depth(cams, images, depths, hold, report)
    focus = focus_on_surface(report, cams, surface)
    spec = {"kind": "imported", "format": "grid", "nx": len(cols), "ny": len(rows), "spacing": [sp, sp],
            "resolution": [w, h]}
    return _write(out, report, cams, surface, images, depths, hold, spec, focus=focus,
                  extra={"grid": {"zero_disparity_m": float(z0)}})


def _scan(src: Path, pattern, key, what) -> dict:
    """{key(match): file} of the files in ``src`` whose names match ``pattern`` (its group 1 a
    prefix every one of them must share); ``what(key)`` names a view in the error where two
    files give the same key."""
    found = {}
    prefixes = set()
    for f in sorted(src.iterdir()):
        m = pattern.fullmatch(f.name)
        if m and f.is_file():
            k = key(m)
            if k in found:
                raise Error(f"{src}: {found[k].name} and {f.name} are both {what(k)}")
            found[k] = f
            prefixes.add(m.group(1))
    if len(prefixes) > 1:
        raise Error(f"{src}: the images have different name prefixes ({', '.join(sorted(map(repr, prefixes))[:4])}); "
                    "expected one grid of views")
    return found


def _indexed(src: Path) -> dict:
    """{(row, column): file} of a folder of views numbered in row-major order (``_scan``), the
    indices contiguous from 0 or 1, a square number of them (n x n: the file names give no row
    length otherwise); {} where the folder holds no numbered images. ``lfplay.Error`` where
    numbered images are there but do not form such a grid."""
    num = _scan(src, _INDEX_NAME, lambda m: int(m.group(2)), lambda k: f"view {k}")
    if not num:
        return {}
    first = min(num)
    n = int(round(len(num) ** 0.5))
    if first not in (0, 1) or sorted(num) != list(range(first, first + len(num))):
        raise Error(f"{src}: the numbered views are not contiguous from 0 or 1 (found {len(num)} from {first} to "
                    f"{max(num)})")
    if n * n != len(num) or n < 2:
        raise Error(f"{src}: {len(num)} numbered views do not form a square grid (n x n in row-major order); "
                    "name them RR_CC.png to give rows and columns")
    return {divmod(k - first, n): f for k, f in num.items()}
