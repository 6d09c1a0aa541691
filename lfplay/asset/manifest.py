"""The manifest's fields, checked as they are read: cameras, the parameterisation surface,
the optional fields, video stream entries and frame file lists (``lfplay.asset.reader``
builds the ``Asset`` from them). Every check names the field (``where``) and what was
expected; paths from the manifest stay inside the asset folder, with no symbolic link on the
way.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

import lfplay.validate as V
from lfplay.asset.files import AssetDir
from lfplay.errors import Error
from lfplay.geometry.camera import Camera, Intrinsics
from lfplay.geometry.pose import Pose
from lfplay.geometry.rig import PlaneSurface, SphereSurface


def camera_from_json(d: dict, where: str) -> Camera:
    pos = V.vector_field(d, "position", 3, where)
    q = V.vector_field(d, "orientation", 4, where)
    if not np.linalg.norm(q) > 1e-9:
        raise Error(f"{where}.orientation: quaternion has zero length")
    try:
        k = Intrinsics(
            V.int_field(d, "width", where, lo=1), V.int_field(d, "height", where, lo=1),
            V.number_field(d, "fx", where), V.number_field(d, "fy", where),
            V.number_field(d, "cx", where), V.number_field(d, "cy", where),
        )
    except Error as e:
        raise Error(f"{where}: {e}") from None
    name = d.get("name", "")
    return Camera(Pose(pos, q), k, name if isinstance(name, str) else "")

def safe_path(root: Path, rel, where: str) -> Path:
    """A path inside the asset folder for a name from a file: relative, no ``..``, no symbolic
    link on the way (the file itself need not exist). Readers open files through
    ``Asset.files`` (``lfplay.asset.files.AssetDir``), which also pins one version."""
    rel = V.relative_path(rel, where)
    p = Path(root)
    for part in rel.split("/"):
        p = p / part
        if p.is_symlink():
            raise Error(f"{where}: {rel!r} passes a symbolic link ({part!r}); lfplay does not follow links "
                        "inside an asset")
    return p

def check_optional(m: dict, where: str, frames: int) -> None:
    """The optional top-level fields, checked when the asset is read (not when first used):
    ``focus_distance`` a positive finite number, ``focus`` (the chosen focus plane,
    ``lfplay.validate.focus_field``), ``focus_range`` (the distances it is searched over,
    ``lfplay.validate.distance_range``), ``depth_aperture`` (the chosen depth-mode aperture,
    ``lfplay.validate.depth_aperture_field``), ``noise_sigma`` (the colour's estimated noise,
    ``lfplay.validate.noise_sigma_field``), ``probes`` (``lfplay.validate.probes_field``)."""
    if m.get("focus_distance") is not None:
        V.number_field(m, "focus_distance", where, positive=True)
    if m.get("focus") is not None:
        V.focus_field(m["focus"], f"{where}.focus", m.get("focus_distance"))
    if m.get("focus_range") is not None:
        V.distance_range(m["focus_range"], f"{where}.focus_range")
    if m.get("depth_aperture") is not None:
        V.depth_aperture_field(m["depth_aperture"], f"{where}.depth_aperture")
    if m.get("noise_sigma") is not None:
        V.noise_sigma_field(m["noise_sigma"], f"{where}.noise_sigma")
    if m.get("probes") is not None:
        V.probes_field(m["probes"], f"{where}.probes", frames)

def optional_list(m: dict, key: str, where: str) -> list:
    """An optional list field (absent or null: empty)."""
    v = m.get(key)
    if v is None:
        return []
    if not isinstance(v, list):
        raise Error(f"{where}.{key}: expected a list, got {type(v).__name__}")
    return v

def surface_from_json(d: dict, where="parameterisation"):
    kind = V.typed(d, "kind", str, where)
    if kind == "plane":
        n = V.vector_field(d, "normal", 3, where)
        u = V.vector_field(d, "u_axis", 3, where)
        v = V.vector_field(d, "v_axis", 3, where)
        for name, a in (("normal", n), ("u_axis", u), ("v_axis", v)):
            if not np.linalg.norm(a) > 1e-9:
                raise Error(f"{where}.{name}: zero-length vector")
        return PlaneSurface(V.vector_field(d, "origin", 3, where), n / np.linalg.norm(n), u / np.linalg.norm(u), v / np.linalg.norm(v))
    if kind == "sphere":
        r = V.number_field(d, "radius", where)
        if r <= 0:
            raise Error(f"{where}.radius: expected a positive radius, got {r}")
        facing = V.typed(d, "facing", str, where)
        if facing not in ("in", "out"):
            raise Error(f"{where}.facing: expected 'in' or 'out', got {facing!r}")
        return SphereSurface(V.vector_field(d, "center", 3, where), r, facing)
    raise Error(f"{where}.kind: expected 'plane' or 'sphere', got {kind!r}")

def atlas_size(tw: int, th: int, columns: int, rows: int) -> tuple[int, int]:
    return tw * columns, th * rows

def video_stream(adir: AssetDir, d: dict, count: int, fps: float, atlas: tuple[int, int], kind: str,
                  where: str) -> dict:
    """Validate a video stream entry (colour or depth); returns a copy with "_path" added."""
    from lfplay.asset.video import CODECS, CONTAINER

    info = dict(d)
    path = existing_file(adir, V.typed(d, "file", str, where), f"{where}.file")
    codec = V.typed(d, "codec", str, where)
    if codec not in CODECS:
        raise Error(f"{where}.codec: expected one of {tuple(CODECS)}, got {codec!r}")
    pix = V.typed(d, "pix_fmt", str, where)
    allowed = ("gray16le",) if kind == "depth" else tuple(f for f in CODECS[codec][1] if f != "gray16le")
    if pix not in allowed:
        raise Error(f"{where}.pix_fmt: expected one of {allowed} for {kind} {codec}, got {pix!r}")
    if kind == "depth" and codec != "ffv1":
        raise Error(f"{where}.codec: depth must be lossless 'ffv1', got {codec!r}")
    cont = d.get("container", CONTAINER)
    if cont != CONTAINER:
        raise Error(f"{where}.container: expected {CONTAINER!r}, got {cont!r}")
    n = V.int_field(d, "frame_count", where, lo=1)
    if n != count:
        raise Error(f"{where}.frame_count: {n} does not match frames.count {count}")
    vfps = V.number_field(d, "fps", where)
    if not abs(vfps - fps) <= 1e-6 * fps:
        raise Error(f"{where}.fps: {vfps} does not match frames.fps {fps}")
    tb = V.typed(d, "time_base", list, where)
    if len(tb) != 2 or not all(isinstance(x, int) and not isinstance(x, bool) and x > 0 for x in tb):
        raise Error(f"{where}.time_base: expected [numerator, denominator] of positive integers, got {tb!r}")
    w, h = V.int_field(d, "width", where, lo=1), V.int_field(d, "height", where, lo=1)
    if w < atlas[0] or h < atlas[1]:
        raise Error(f"{where}: video size {w}x{h} is smaller than the {atlas[0]}x{atlas[1]} atlas")
    if w > atlas[0] + 1 or h > atlas[1] + 1:  # padded to even sizes only
        raise Error(f"{where}: video size {w}x{h} does not match the {atlas[0]}x{atlas[1]} atlas")
    if "crf" in d:
        crf = V.int_field(d, "crf", where)
        if not 0 <= crf <= 63:
            raise Error(f"{where}.crf: expected 0 to 63, got {crf}")
    if "gop" in d:
        V.int_field(d, "gop", where, lo=1)
    crc = d.get("crc32")
    if crc is not None and (not isinstance(crc, list) or len(crc) != n
                            or not all(isinstance(x, int) and not isinstance(x, bool) and 0 <= x < 2**32 for x in crc)):
        raise Error(f"{where}.crc32: expected {n} CRC-32 values (one per frame), got {str(crc)[:60]}")
    if kind == "depth":
        q = V.typed(d, "quantisation", dict, where)
        qk = V.typed(q, "kind", str, f"{where}.quantisation")
        if qk != "inverse":
            raise Error(f"{where}.quantisation.kind: expected 'inverse', got {qk!r}")
        near = V.number_field(q, "near", f"{where}.quantisation")
        far = V.number_field(q, "far", f"{where}.quantisation")
        if not 0 < near < far:
            raise Error(f"{where}.quantisation: expected 0 < near < far, got near={near}, far={far}")
        bits = V.int_field(q, "bits", f"{where}.quantisation")
        if bits != 16:
            raise Error(f"{where}.quantisation.bits: expected 16, got {bits}")
        if "max_rel_error" in q:
            V.number_field(q, "max_rel_error", f"{where}.quantisation", lo=0.0)
        info["quantisation"] = {**q, "near": near, "far": far, "bits": bits}
    info["frame_count"], info["width"], info["height"] = n, w, h
    info["_path"] = path
    return info

def existing_file(d: AssetDir, rel, where: str) -> Path:
    """The path of file ``rel`` of the asset: contained, no links, a non-empty regular file."""
    if not isinstance(rel, str) or not rel:
        raise Error(f"{where}: expected a relative file path, got {rel!r}")
    if d.size(rel, where) == 0:
        raise Error(f"{where}: file {rel!r} is empty")
    return d.path(rel, where)

def frame_files(d: AssetDir, stream: dict, count: int, where: str) -> list[Path]:
    files = V.typed(stream, "files", list, where)
    if len(files) != count:
        raise Error(f"{where}.files: expected {count} files (one per frame), got {len(files)}")
    return [existing_file(d, f, f"{where}.files[{i}]") for i, f in enumerate(files)]
