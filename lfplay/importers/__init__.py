"""Import light fields made elsewhere into lfplay assets (``lfplay import FORMAT SRC``).

Formats, one module each (a new format is a module and one entry in ``IMPORTERS``):

- ``transforms``: a NeRF-style ``transforms.json`` (nerfstudio / instant-ngp conventions).
- ``hci``: a scene folder of the HCI 4D Light Field Benchmark (9x9 shifted-sensor cameras).
- ``stanford``: a folder of the Stanford (New) Light Field Archive (``out_RR_CC_Y_X.png|jpg``).
- ``grid``: a plain folder of ``RR_CC.png`` sub-aperture images (no calibration: assumed spacing, fov).

Every importer takes ``depth`` ("auto": the data's own depth; where it has none, the estimate
when it is predicted quick here and the views overlap, ``common.auto_depth``, else none;
"none": colour only; "estimate": per-camera depth estimated from the views) and applies the
one "no surface" rule of ``lfplay.asset.depth`` to whatever depth it reads.

Each importer returns an :class:`ImportReport` (cameras, surface fit, residual, notes), also
stored in the manifest under ``"import"``. ``holdout`` keeps chosen cameras out of the light
field and stores them as reference views, so ``lfplay eval`` can score playback against
real images.
"""

from __future__ import annotations

from lfplay.asset.depth import depth_mode
from lfplay.errors import Error
from lfplay.importers.common import (
    SURFACES,
    ImportReport,
    fit_surface,
    parse_holdout,
    read_pfm,
)
from lfplay.importers.grid import import_grid
from lfplay.importers.hci import import_hci, read_hci_config
from lfplay.importers.stanford import import_stanford
from lfplay.importers.transforms import import_transforms

__all__ = ["FORMATS", "IMPORTERS", "ImportReport", "SURFACES", "fit_surface", "import_grid", "import_hci", "import_light_field",
           "import_stanford", "import_transforms", "parse_holdout", "read_hci_config", "read_pfm"]


def _transforms(src, out, holdout, **kw):
    return import_transforms(src, out, holdout or (), surface=kw.get("surface") or "auto",
                             skip_missing=bool(kw.get("skip_missing")), depth=kw.get("depth") or "auto",
                             progress=bool(kw.get("progress")))


def _hci(src, out, holdout, **kw):
    return import_hci(src, out, ("4,4",) if holdout is None else holdout, depth=kw.get("depth") or "auto",
                      progress=bool(kw.get("progress")))


def _stanford(src, out, holdout, **kw):
    return import_stanford(src, out, holdout or (), fov_y_deg=kw.get("fov_y_deg"), depth=kw.get("depth") or "auto",
                           progress=bool(kw.get("progress")))


def _grid(src, out, holdout, **kw):
    return import_grid(src, out, holdout or (), spacing=kw.get("spacing"), fov_y_deg=kw.get("fov_y_deg"),
                       depth=kw.get("depth") or "auto", progress=bool(kw.get("progress")))


# format name -> importer(src, out, holdout, **options)
IMPORTERS = {"transforms": _transforms, "hci": _hci, "stanford": _stanford, "grid": _grid}
FORMATS = tuple(IMPORTERS)
PLANAR_ONLY = ("hci", "stanford", "grid")


def import_light_field(fmt: str, src, out, holdout=(), **kw) -> ImportReport:
    """Dispatch to the importer of ``fmt`` (one of FORMATS)."""
    if fmt not in IMPORTERS:
        raise Error(f"import format: expected one of {', '.join(FORMATS)}, got {fmt!r}")
    depth_mode(kw.get("depth"))
    if fmt in PLANAR_ONLY and kw.get("surface") not in (None, "auto", "plane"):
        raise Error(f"--surface {kw['surface']}: the {fmt} format is always planar")
    return IMPORTERS[fmt](src, out, holdout, **kw)
