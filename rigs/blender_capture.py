"""Blender (Cycles) capture rig: the open counterpart of the seed's Maya light-field camera (seed 7.1, 7.2).

Run inside Blender, headless::

    blender -b SCENE.blend --python rigs/blender_capture.py -- --rig planar-3x3 --out DIR \\
        [--frames A:B] [--samples N] [--resolution N] [--references K] [--anchor NAME|world] \\
        [--color png|exr] [--threads N] [--views A:B] [--probes NXxNYxNZ|JSON] [--probe-size WxH]
        [--reference-file FILE] [--reference-samples N] [--noise-renders SAMPLES:SEED,...]

It builds the rig's cameras in the scene (planar or sphere, from the same rig JSON that
lfplay uses), renders colour and z-depth for every camera and frame with Cycles, renders
``K`` reference views at held-out poses, and writes ``DIR/capture.json``, which
``lfplay pack DIR --out ASSET`` turns into an asset. With ``--probes`` it also renders a
light probe per point and frame: an equirectangular panoramic Cycles camera (linear EXR,
row 0 up, the centre column looking along lfplay's -z), on a grid ``NXxNYxNZ`` over the
bounding box of the scene's meshes (shrunk by 2 %) or at a JSON list of [x, y, z] points in
lfplay world axes; ``lfplay pack`` projects them on spherical harmonics (``lfplay.capture.probes``).
Only bpy and the standard library are
used (this file ships as package data of ``lfplay.rigs`` and never imports lfplay); bpy is
imported inside the functions that need it, so the placement maths can be tested with
plain Python.

Placement: the rig JSON's position / orientation / centre / up are relative to an anchor,
in lfplay's axis convention (y up, camera looks down -z):

- default: the active scene camera. Its own axes are already lfplay's (x right, y up,
  looking down -z), so ``"position": [0, 0, 0]`` puts the rig centre on the camera,
  looking where it looks; ``[0, 0, 0.5]`` is half a unit behind it.
- ``--anchor NAME``: any object (an empty, say); its local z-up axes are converted as the
  world's are (lfplay (x, y, z) = Blender (x, z, -y)).
- ``--anchor world``: Blender's world, converted the same way.

Axes (the one convention, documented in ``capture.json["axes"]`` and applied by
``lfplay.geometry.axes`` when packing): Blender's world is z-up, lfplay's is y-up, both
right-handed; lfplay (x, y, z) = Blender (x, z, -y). Camera frames need no conversion:
both look down -z with y up. ``capture.json`` stores each camera's Blender-native
``matrix_world`` (read back from the object Blender rendered with); lfplay converts.

Files::

    DIR/capture.json                       the plan: rig, cameras, references, frames, settings
    DIR/frames/FFFFFF/cam_00_00.png        colour, 8-bit sRGB ("Standard" view transform)
    DIR/frames/FFFFFF/cam_00_00.exr        multilayer EXR: Depth.Z (z-depth; sky 1e10) + linear Combined
    DIR/references/NAME.png / NAME.exr     reference views (rendered at the first frame)
    DIR/probes/FFFFFF/probe_PPPP.exr       light probes (--probes): linear equirectangular RGB
    DIR/references/NAME__sS_seedK.png/.exr extra renders of a reference (--noise-renders), to
                                           measure the render noise floor

Each reference in ``capture.json`` has a ``kind``: where it sits against the rig's coverage
(``inside``, ``between``, ``front``, ``behind``, ``edge``, or ``turned``), given in
``--reference-file`` or derived from the built-in pose's name. ``--reference-file`` holds
``{"references": [{"name", "kind", "position": [x, y, z], "look_at": [x, y, z], "up": [x, y, z],
"focal_scale": 1.25, "noise_renders": "32:1"}]}`` in lfplay world axes (Blender's world
converted; the anchor is not applied), replacing the built-in poses; ``focal_scale``
multiplies the rig's focal length; ``noise_renders`` (optional) replaces --noise-renders for
that reference.

Resume: every file is written under a temporary name and renamed into place, and a view
whose files are all on disk is not rendered again, so an interrupted capture picks up where
it stopped. A folder that holds a different capture (other rig, samples, resolution) is
refused rather than mixed.

Views: ``--views A:B`` renders only views A to B-1 of the capture's list (frame-major
cameras, then the references each followed by its noise renders, then the light probes
frame-major), so several Blender processes can share one capture folder
(``lfplay capture-blender`` runs one per cluster task). Such a run writes ``capture.json``
only where it is missing or plans other views, removes only its own views' half-written
files, and leaves ``complete`` to whoever finished the last view (``--views 0:0`` renders
nothing: it writes the plan).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import re
import sys
import time
from pathlib import Path

FORMAT = "lfplay.blender-capture"
TMP_TAG = ".lfplay-tmp-"  # temporary files: NAME.lfplay-tmp-PID.EXT or .NAME.lfplay-tmp-PID; only these are cleaned
TMP_NAME = re.compile(r".+\.lfplay-tmp-\d+(\.[A-Za-z0-9]+)?")
VERSION = 1
# lfplay_point = LFPLAY_FROM_BLENDER @ blender_point (rows). Kept equal to
# lfplay.geometry.axes.LFPLAY_FROM_BLENDER (a test checks it).
LFPLAY_FROM_BLENDER = ((1.0, 0.0, 0.0), (0.0, 0.0, 1.0), (0.0, -1.0, 0.0))
AXES = {
    "world": "y_up",
    "source": "blender",
    "poses": "blender_matrix_world",
    "lfplay_from_blender": [list(r) for r in LFPLAY_FROM_BLENDER],
    "camera": "x right, y up, looking down -z (Blender and lfplay agree)",
    "note": "lfplay (x, y, z) = Blender (x, z, -y)",
}
SKY_DEPTH = 1.0e10  # Cycles' Depth pass for rays that hit nothing


class CaptureError(Exception):
    """Bad input: printed as one line, exit status 2."""


# ------------------------------------------------------------------------------ 3-vector maths
# Plain Python doubles, the same operations as lfplay.geometry.pose / lfplay.geometry.rig, so the cameras built
# here equal lfplay's own builders' to rounding.
def sub(a, b):
    return [a[0] - b[0], a[1] - b[1], a[2] - b[2]]


def add(a, b):
    return [a[0] + b[0], a[1] + b[1], a[2] + b[2]]


def scale(a, s):
    return [a[0] * s, a[1] * s, a[2] * s]


def dot(a, b):
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def cross(a, b):
    return [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]


def norm(a):
    return math.sqrt(dot(a, a))


def normalize(a):
    n = norm(a)
    return [a[0] / n, a[1] / n, a[2] / n]


def matvec(m, v):
    return [dot(m[0], v), dot(m[1], v), dot(m[2], v)]


def matmul(a, b):
    return [[sum(a[i][k] * b[k][j] for k in range(3)) for j in range(3)] for i in range(3)]


def transpose(m):
    return [[m[j][i] for j in range(3)] for i in range(3)]


def columns(x, y, z):
    """3x3 matrix (rows) whose columns are x, y, z."""
    return [[x[0], y[0], z[0]], [x[1], y[1], z[1]], [x[2], y[2], z[2]]]


def quat_to_matrix(q):
    n = math.sqrt(sum(c * c for c in q))
    w, x, y, z = (c / n for c in q)
    return [
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ]


def matrix_to_quat(m):
    """Unit quaternion (w, x, y, z) of a rotation (Shepperd's method, w >= 0), as lfplay.geometry.pose."""
    tr = m[0][0] + m[1][1] + m[2][2]
    if tr > 0:
        s = math.sqrt(tr + 1.0) * 2
        q = [0.25 * s, (m[2][1] - m[1][2]) / s, (m[0][2] - m[2][0]) / s, (m[1][0] - m[0][1]) / s]
    elif m[0][0] > m[1][1] and m[0][0] > m[2][2]:
        s = math.sqrt(1.0 + m[0][0] - m[1][1] - m[2][2]) * 2
        q = [(m[2][1] - m[1][2]) / s, 0.25 * s, (m[0][1] + m[1][0]) / s, (m[0][2] + m[2][0]) / s]
    elif m[1][1] > m[2][2]:
        s = math.sqrt(1.0 + m[1][1] - m[0][0] - m[2][2]) * 2
        q = [(m[0][2] - m[2][0]) / s, (m[0][1] + m[1][0]) / s, 0.25 * s, (m[1][2] + m[2][1]) / s]
    else:
        s = math.sqrt(1.0 + m[2][2] - m[0][0] - m[1][1]) * 2
        q = [(m[1][0] - m[0][1]) / s, (m[0][2] + m[2][0]) / s, (m[1][2] + m[2][1]) / s, 0.25 * s]
    n = math.sqrt(sum(c * c for c in q))
    q = [c / n for c in q]
    return [-c for c in q] if q[0] < 0 else q


def look_at(eye, target, up):
    """world_from_camera rotation (3x3) of a camera at eye looking at target (as lfplay.Pose.look_at)."""
    fwd = sub(target, eye)
    n = norm(fwd)
    if not n > 1e-12 * max(1.0, max(abs(c) for c in eye)):
        raise CaptureError("look_at: eye and target are the same point")
    z = scale(fwd, -1.0 / n)
    x = None
    for cand in (up, [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]):
        cn = norm(cand)
        if cn == 0:
            continue
        x = cross(scale(cand, 1.0 / cn), z)
        xn = norm(x)
        if xn > 1e-6:
            break
    x = scale(x, 1.0 / xn)
    y = cross(z, x)
    return columns(x, y, z)


class Frame:
    """A rigid frame in lfplay axes: ``world_from_local`` rotation (3x3 rows) and origin."""

    def __init__(self, rot, origin):
        self.rot = [list(map(float, r)) for r in rot]
        self.origin = [float(v) for v in origin]

    @classmethod
    def identity(cls):
        return cls([[1.0, 0, 0], [0, 1.0, 0], [0, 0, 1.0]], [0.0, 0.0, 0.0])

    def point(self, p):
        return add(matvec(self.rot, p), self.origin)

    def vector(self, v):
        return matvec(self.rot, v)

    def compose(self, other: "Frame") -> "Frame":
        return Frame(matmul(self.rot, other.rot), self.point(other.origin))


# ------------------------------------------------------------------------------ axes
def lfplay_from_blender_point(p):
    return matvec(LFPLAY_FROM_BLENDER, p)


def blender_matrix_from_pose(rot, pos):
    """4x4 Blender ``matrix_world`` (rows) of an lfplay world_from_camera pose."""
    b = transpose(LFPLAY_FROM_BLENDER)
    r = matmul(b, rot)
    t = matvec(b, pos)
    return [r[0] + [t[0]], r[1] + [t[1]], r[2] + [t[2]], [0.0, 0.0, 0.0, 1.0]]


def _orthonormal(m3):
    """Strip scale from a 3x3 (columns normalised, then re-orthogonalised)."""
    x = normalize([m3[0][0], m3[1][0], m3[2][0]])
    y = [m3[0][1], m3[1][1], m3[2][1]]
    y = normalize(sub(y, scale(x, dot(x, y))))
    z = cross(x, y)
    return columns(x, y, z)


def anchor_frame(matrix_world, is_camera: bool) -> Frame:
    """lfplay-axes frame of an anchor object from its Blender ``matrix_world`` (4x4 rows).

    A camera's own axes are already lfplay's (x right, y up, looking down -z); any other
    object's local z-up axes are converted as the world's are.
    """
    m = [[float(matrix_world[i][j]) for j in range(4)] for i in range(4)]
    r = _orthonormal([row[:3] for row in m[:3]])
    t = [m[0][3], m[1][3], m[2][3]]
    c = [list(r_) for r_ in LFPLAY_FROM_BLENDER]
    rot = matmul(c, r) if is_camera else matmul(matmul(c, r), transpose(c))
    return Frame(rot, matvec(c, t))


# ------------------------------------------------------------------------------ rig JSON
def _num(spec, key, default=None, positive=True):
    if key not in spec:
        if default is None:
            raise CaptureError(f"rig: missing field {key!r}")
        return float(default)
    v = spec[key]
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or (positive and v <= 0):
        raise CaptureError(f"rig: field {key!r} must be a {'positive ' if positive else ''}finite number, got {v!r}")
    return float(v)


def _int(spec, key):
    v = spec.get(key)
    if isinstance(v, bool) or not isinstance(v, int) or v <= 0:
        raise CaptureError(f"rig: field {key!r} must be a positive integer, got {v!r}")
    return v


def _vec(spec, key, n, default=None):
    if key not in spec:
        if default is None:
            raise CaptureError(f"rig: missing field {key!r}")
        return [float(x) for x in default]
    v = spec[key]
    if not isinstance(v, (list, tuple)) or len(v) != n or not all(
        isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x) for x in v
    ):
        raise CaptureError(f"rig: field {key!r} must be a list of {n} finite numbers, got {v!r}")
    return [float(x) for x in v]


def _pair(spec, key, integer=False):
    v = spec.get(key)
    if v is None:
        raise CaptureError(f"rig: missing field {key!r}")
    if isinstance(v, (int, float)) and not isinstance(v, bool):
        v = [v, v]
    if not isinstance(v, (list, tuple)) or len(v) != 2 or not all(
        isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x) and x > 0 for x in v
    ):
        raise CaptureError(f"rig: field {key!r} must be a positive number or a pair of them, got {v!r}")
    if integer and any(int(x) != x for x in v):
        raise CaptureError(f"rig: field {key!r} must hold integers, got {v!r}")
    return [int(x) for x in v] if integer else [float(x) for x in v]


def intrinsics(spec):
    """lfplay intrinsics dict {width, height, fx, fy, cx, cy} (as lfplay.geometry.rig.intrinsics_from_spec)."""
    w, h = _pair(spec, "resolution", integer=True)
    if "focal_length_mm" in spec or "film_gate_mm" in spec:
        fl = _num(spec, "focal_length_mm")
        gw, gh = _pair(spec, "film_gate_mm")
        fx, fy = fl * w / gw, fl * h / gh
    else:
        fov = _num(spec, "fov_y_deg", default=40.0)
        if not fov < 179.0:
            raise CaptureError(f"rig: field 'fov_y_deg' must be below 179 degrees, got {fov}")
        fx = fy = 0.5 * h / math.tan(math.radians(fov) / 2)
    if abs(fx - fy) > 1e-9 * fx:
        raise CaptureError(f"rig: non-square pixels (fx {fx:.6g} != fy {fy:.6g}): make film_gate_mm's aspect match the resolution's")
    return {"width": w, "height": h, "fx": fx, "fy": fy, "cx": w / 2, "cy": h / 2}


def rig_frame(spec) -> Frame:
    """The rig's own pose in its parent frame (as lfplay.geometry.rig.rig_pose)."""
    pos = _vec(spec, "position", 3)
    if "orientation" in spec:
        q = _vec(spec, "orientation", 4)
        if not math.sqrt(sum(c * c for c in q)) > 1e-12:
            raise CaptureError("rig: field 'orientation' has zero length")
        return Frame(quat_to_matrix(q), pos)
    target = _vec(spec, "look_at", 3, default=sub(pos, [0.0, 0.0, 1.0]))
    up = _vec(spec, "up", 3, default=[0.0, 1.0, 0.0])
    return Frame(look_at(pos, target, up), pos)


def world_spec(spec: dict, anchor: Frame) -> dict:
    """The rig JSON with its placement expressed in lfplay world axes (anchor applied).

    lfplay's own builders (``lfplay.geometry.rig.load_rig``) build the same cameras from it.
    """
    kind = spec.get("kind")
    out = {k: v for k, v in spec.items() if k not in ("position", "orientation", "look_at", "up", "center")}
    if kind == "planar":
        f = anchor.compose(rig_frame(spec))
        out["position"] = f.origin
        out["orientation"] = matrix_to_quat(f.rot)
    elif kind == "sphere":
        out["center"] = anchor.point(_vec(spec, "center", 3, default=[0.0, 0.0, 0.0]))
        up = _vec(spec, "up", 3, default=[0.0, 1.0, 0.0])
        if not norm(up) > 1e-9:
            raise CaptureError("rig: field 'up' must not be the zero vector")
        out["up"] = anchor.vector(up)
    else:
        raise CaptureError(f"rig: field 'kind' must be 'planar' or 'sphere', got {kind!r}")
    return out


def planar_cameras(spec):
    """[(name, rot, pos)] of a planar rig in its parent frame (as lfplay.geometry.rig.planar_rig)."""
    nx, ny = _int(spec, "nx"), _int(spec, "ny")
    sx, sy = _pair(spec, "spacing")
    base = rig_frame(spec)
    cams = []
    for row in range(ny):
        for col in range(nx):
            off = [(col - (nx - 1) / 2) * sx, ((ny - 1) / 2 - row) * sy, 0.0]
            cams.append((f"cam_{row:02d}_{col:02d}", base.rot, base.point(off)))
    return cams


def _band(spec):
    if "band" in spec and spec.get("hemisphere"):
        raise CaptureError("rig: give either 'band' or 'hemisphere', not both")
    if spec.get("hemisphere") not in (None, False, True):
        raise CaptureError(f"rig: field 'hemisphere' must be true or false, got {spec['hemisphere']!r}")
    if spec.get("hemisphere"):
        return 0.0, 90.0
    if spec.get("band") is None:
        return -90.0, 90.0
    lo, hi = _vec(spec, "band", 2)
    if not (-90.0 <= lo < hi <= 90.0):
        raise CaptureError(f"rig: field 'band' must be [min_lat, max_lat] within [-90, 90], got {spec['band']!r}")
    return lo, hi


def fibonacci_directions(count, band):
    """Unit directions, pole axis +z, north to south (as lfplay.playback.sphere.fibonacci_directions)."""
    z1, z0 = math.sin(math.radians(band[1])), math.sin(math.radians(band[0]))
    out = []
    for i in range(count):
        z = z1 - (i + 0.5) / count * (z1 - z0)
        phi = i * math.pi * (3.0 - math.sqrt(5.0))
        rxy = math.sqrt(max(0.0, 1.0 - z * z))
        out.append([rxy * math.cos(phi), rxy * math.sin(phi), z])
    return out


def frame_from_up(up):
    """world_from_layout rotation: layout +z is ``up`` (as lfplay.playback.sphere._frame_from_up)."""
    z = normalize(up)
    ref = [0.0, 0.0, 1.0] if abs(z[2]) < 0.9 else [1.0, 0.0, 0.0]
    x = normalize(cross(z, ref))
    y = cross(z, x)
    return columns(x, y, z)


def sphere_cameras(spec):
    """[(name, rot, pos)] of a sphere rig in world axes (as lfplay.playback.sphere.sphere_rig)."""
    facing = spec.get("facing")
    if facing not in ("in", "out"):
        raise CaptureError(f"rig: field 'facing' must be 'in' or 'out', got {facing!r}")
    layout = spec.get("layout", "fibonacci")
    if layout != "fibonacci":
        raise CaptureError(f"rig: layout {layout!r} is not supported by the Blender script (use 'fibonacci')")
    count = _int(spec, "count")
    radius = _num(spec, "radius")
    center = _vec(spec, "center", 3, default=[0.0, 0.0, 0.0])
    up = normalize(_vec(spec, "up", 3, default=[0.0, 1.0, 0.0]))
    frame = frame_from_up(up)
    cams = []
    for i, u in enumerate(fibonacci_directions(count, _band(spec))):
        d = matvec(frame, u)
        pos = add(center, scale(d, radius))
        target = center if facing == "in" else add(pos, d)
        cams.append((f"cam_{i:04d}", look_at(pos, target, up), pos))
    return cams


def rig_cameras(wspec):
    """[(name, rot, pos)] in lfplay world axes from a world rig spec."""
    return planar_cameras(wspec) if wspec["kind"] == "planar" else sphere_cameras(wspec)


def reference_views(wspec, cams, count: int):
    """``count`` held-out poses [(name, rot, pos)], between, behind and in front of the cameras.

    Planar: the poses of ``lfplay.capture.rig_capture.reference_poses`` (between cameras on the rig plane,
    off-centre on it, behind, in front, turned), with the look-at distance as the target
    distance; more than five add on-plane points. Sphere in: outside the sphere looking at
    the centre; sphere out: inside it, looking outwards. Deterministic.
    """
    out = []
    if count <= 0:
        return out
    if wspec["kind"] == "planar":
        base = rig_frame(wspec)
        u, v, n = ([base.rot[i][j] for i in range(3)] for j in range(3))
        sx, sy = _pair(wspec, "spacing")
        nx, ny = _int(wspec, "nx"), _int(wspec, "ny")
        sp = min(sx if nx > 1 else math.inf, sy if ny > 1 else math.inf)
        sp = max(sx, sy) if not math.isfinite(sp) else sp
        ext = 0.5 * max((nx - 1) * sx, (ny - 1) * sy, sp)
        d = float(wspec.get("_target_distance") or 10.0 * sp)

        def at(a, b, z):
            return add(add(add(base.origin, scale(u, a)), scale(v, b)), scale(n, z))

        target = sub(base.origin, scale(n, d))
        poses = [
            ("between", base.rot, at(0.5 * sp, 0.5 * sp, 0.0)),
            ("between_off", base.rot, at(-0.45 * ext, 0.3 * sp, 0.0)),
            ("behind", base.rot, at(0.3 * sp, -0.2 * sp, 0.15 * d)),
            ("front", base.rot, at(-0.25 * sp, 0.35 * sp, -0.1 * d)),
        ]
        p = at(0.4 * ext, 0.25 * ext, 0.05 * d)
        poses.append(("turned", look_at(p, target, v), p))
        g = 0.5 * (math.sqrt(5.0) - 1)
        i = 0
        while len(poses) < count:
            i += 1
            a, b = ((i * g) % 1.0 - 0.5) * 1.6 * ext, ((i * g * g) % 1.0 - 0.5) * 1.6 * ext
            poses.append((f"between_{i}", base.rot, at(a, b, 0.0)))
        return poses[:count]
    c = _vec(wspec, "center", 3, default=[0.0, 0.0, 0.0])
    r = _num(wspec, "radius")
    up = normalize(_vec(wspec, "up", 3, default=[0.0, 1.0, 0.0]))
    frame = frame_from_up(up)
    lo, hi = _band(wspec)
    # directions between the cameras': a Fibonacci spiral with an offset phase, inside the band
    # and away from its edges
    lo_r, hi_r = lo + 0.25 * (hi - lo), hi - 0.25 * (hi - lo)
    for i in range(count):
        t = (i + 0.5) / count
        lat = math.radians(hi_r - t * (hi_r - lo_r))
        phi = 1.0 + i * math.pi * (3.0 - math.sqrt(5.0))
        local = [math.cos(lat) * math.cos(phi), math.cos(lat) * math.sin(phi), math.sin(lat)]
        dvec = matvec(frame, local)
        if wspec["facing"] == "in":
            pos = add(c, scale(dvec, r * (1.15, 1.4, 1.8)[i % 3]))
            out.append((f"outside_{i}", look_at(pos, c, up), pos))
        else:
            pos = add(c, scale(dvec, r * (0.0, 0.3, 0.5)[i % 3]))
            look = matvec(frame, [math.cos(phi + 2.0), math.sin(phi + 2.0), 0.3 * math.sin(lat)])
            out.append((f"inside_{i}", look_at(pos, add(pos, look), up), pos))
    return out


REFERENCE_KINDS = ("inside", "between", "front", "behind", "edge", "turned")


def default_reference_kind(name: str, kind: str) -> str:
    """The ``kind`` label of a built-in reference pose (see ``reference_views``)."""
    if kind == "planar":
        for prefix, k in (("between", "between"), ("behind", "behind"), ("front", "front"), ("turned", "turned")):
            if name.startswith(prefix):
                return k
        return "inside"
    return "behind" if name.startswith("outside") else "inside"


def load_reference_file(path: str) -> list[dict]:
    """Reference poses from ``--reference-file``: [{name, kind, rot, pos, focal_scale}] in lfplay world axes."""
    p = Path(path)
    try:
        doc = json.loads(p.read_text())
    except FileNotFoundError:
        raise CaptureError(f"--reference-file {p}: not found") from None
    except (OSError, UnicodeDecodeError) as e:
        raise CaptureError(f"--reference-file {p}: cannot read ({e})") from None
    except json.JSONDecodeError as e:
        raise CaptureError(f"--reference-file {p}: invalid JSON ({e.msg} at line {e.lineno})") from None
    refs = doc.get("references") if isinstance(doc, dict) else None
    if not isinstance(refs, list) or not refs:
        raise CaptureError(f"--reference-file {p}: expected {{\"references\": [...]}} with at least one entry")
    out, names = [], set()
    for i, r in enumerate(refs):
        where = f"--reference-file {p}: references[{i}]"
        if not isinstance(r, dict):
            raise CaptureError(f"{where}: expected an object")
        name, kind = r.get("name"), r.get("kind")
        if not isinstance(name, str) or not name or any(c in name for c in "/\\ ") or name in names:
            raise CaptureError(f"{where}.name: expected a unique file-safe name, got {name!r}")
        if kind not in REFERENCE_KINDS:
            raise CaptureError(f"{where}.kind: expected one of {', '.join(REFERENCE_KINDS)}, got {kind!r}")
        names.add(name)
        try:
            pos = _vec(r, "position", 3)
            target = _vec(r, "look_at", 3)
            up = _vec(r, "up", 3, default=[0.0, 1.0, 0.0])
            fs = _num(r, "focal_scale", default=1.25)
        except CaptureError as e:
            raise CaptureError(f"{where}: {str(e).replace('rig: ', '')}") from None
        noise = r.get("noise_renders")
        if noise is not None and not isinstance(noise, str):
            raise CaptureError(f"{where}.noise_renders: expected a string SAMPLES:SEED[,...], got {noise!r}")
        out.append({"name": name, "kind": kind, "rot": look_at(pos, target, up), "pos": pos, "focal_scale": fs,
                    "noise": None if noise is None else parse_noise_renders(noise)})
    return out


def parse_noise_renders(text):
    """``"32:1,128:1"`` -> [(32, 1), (128, 1)]: extra (samples, seed) renders of every reference."""
    if not text:
        return []
    out = []
    for part in text.split(","):
        try:
            a, b = part.split(":")
            n, k = int(a), int(b)
        except ValueError:
            raise CaptureError(f"--noise-renders: expected SAMPLES:SEED[,SAMPLES:SEED...], got {text!r}") from None
        if n < 1 or k < 0:
            raise CaptureError(f"--noise-renders: samples must be >= 1 and seeds >= 0, got {part!r}")
        out.append((n, k))
    return out


def load_rig_json(ref: str) -> dict:
    """A rig JSON file, or a preset name looked up beside this script (``rigs/NAME.json``)."""
    p = Path(ref)
    here = Path(__file__).resolve().parent
    if not p.is_file() and p.suffix != ".json":
        p = here / f"{ref}.json"
        if not p.is_file():
            names = sorted(q.stem for q in here.glob("*.json"))
            raise CaptureError(f"--rig {ref}: no such file or preset; presets: {', '.join(names)}")
    try:
        spec = json.loads(p.read_text())
    except FileNotFoundError:
        raise CaptureError(f"rig file {p}: not found") from None
    except (OSError, UnicodeDecodeError) as e:
        raise CaptureError(f"rig file {p}: cannot read ({e})") from None
    except json.JSONDecodeError as e:
        raise CaptureError(f"rig file {p}: invalid JSON ({e.msg} at line {e.lineno})") from None
    if not isinstance(spec, dict):
        raise CaptureError(f"rig file {p}: expected a JSON object")
    return spec


# ------------------------------------------------------------------------------ arguments
def parse_args(argv):
    ap = argparse.ArgumentParser(
        prog="blender -b SCENE.blend --python blender_capture.py --",
        description="Capture a light field of the open Blender scene with Cycles (lfplay).",
    )
    ap.add_argument("--rig", required=True, help="rig JSON file or preset name (planar-3x3, ...)")
    ap.add_argument("--out", required=True, help="capture folder (resumed if it holds the same capture)")
    ap.add_argument("--frames", default=None, help="A:B, Blender frame numbers, inclusive (default: the current frame)")
    ap.add_argument("--samples", type=int, default=64, help="Cycles samples per pixel (default 64)")
    ap.add_argument("--resolution", type=int, default=None, help="square per-camera size, overriding the rig's")
    ap.add_argument("--references", type=int, default=3, help="reference views at held-out poses (default 3)")
    ap.add_argument("--anchor", default=None, help="object the rig is placed relative to (default: the active camera; 'world': none)")
    ap.add_argument("--color", choices=("png", "exr"), default="png", help="colour files: 8-bit sRGB PNG (default) or linear EXR only")
    ap.add_argument("--threads", type=int, default=0, help="render threads (0: all cores)")
    ap.add_argument("--seed", type=int, default=0, help="Cycles seed (fixed: renders are repeatable)")
    ap.add_argument("--views", default=None, help="A:B, render only views A..B-1 (frame-major cameras, references, probes)")
    ap.add_argument("--reference-file", default=None, help="JSON of labelled reference poses replacing the built-in ones")
    ap.add_argument("--reference-samples", type=int, default=None, help="Cycles samples of the references (default: --samples)")
    ap.add_argument("--noise-renders", default=None,
                    help="extra renders of every reference, SAMPLES:SEED[,...], to measure the noise floor")
    ap.add_argument("--probes", default=None, help="light probes: NXxNYxNZ (grid over the scene's meshes) or a JSON "
                    "list of [x, y, z] points in lfplay world axes (inline or a file)")
    ap.add_argument("--probe-size", default="32x16", help="equirectangular probe image size WxH (default 32x16)")

    def error(msg):
        raise CaptureError(msg)

    ap.error = error  # one line and exit 2 via main(), not argparse's usage dump inside Blender
    a = ap.parse_args(argv)
    if a.samples < 1:
        raise CaptureError(f"--samples: expected a positive integer, got {a.samples}")
    if a.resolution is not None and not 1 <= a.resolution <= 16384:
        raise CaptureError(f"--resolution: expected 1 to 16384 pixels, got {a.resolution}")
    if a.references < 0:
        raise CaptureError(f"--references: expected 0 or more, got {a.references}")
    if a.reference_samples is not None and a.reference_samples < 1:
        raise CaptureError(f"--reference-samples: expected a positive integer, got {a.reference_samples}")
    a.noise = parse_noise_renders(a.noise_renders)
    a.probe_spec = parse_probes(a.probes) if a.probes is not None else None
    try:
        pw, ph = (int(v) for v in a.probe_size.lower().split("x"))
    except ValueError:
        raise CaptureError(f"--probe-size: expected WxH, got {a.probe_size!r}") from None
    if not (1 <= pw <= 4096 and 1 <= ph <= 2048):
        raise CaptureError(f"--probe-size: expected 1-4096 x 1-2048 pixels, got {a.probe_size!r}")
    a.probe_wh = (pw, ph)
    if a.views is not None:
        a.views = parse_views(a.views)
    return a


def parse_probes(text):
    """("grid", (nx, ny, nz)) or ("points", [[x, y, z], ...]) from --probes (as lfplay.capture.probes does)."""
    parts = text.lower().split("x")
    if len(parts) == 3 and all(p.strip().isdigit() for p in parts):
        shape = tuple(int(p) for p in parts)
        if not all(1 <= n <= 64 for n in shape) or shape[0] * shape[1] * shape[2] > 4096:
            raise CaptureError(f"--probes: grid {text!r}: each size must be 1-64 and at most 4096 probes in all")
        return ("grid", shape)
    src = text
    if not text.strip().startswith("["):
        try:
            src = Path(text).read_text(encoding="utf-8")
        except (OSError, UnicodeDecodeError) as e:
            raise CaptureError(f"--probes: {text!r} is neither NXxNYxNZ, a JSON list of points, nor a readable file ({e})") from None
    try:
        pts = json.loads(src)
    except json.JSONDecodeError as e:
        raise CaptureError(f"--probes: invalid JSON ({e.msg} at line {e.lineno} column {e.colno})") from None
    if not isinstance(pts, list) or not pts:
        raise CaptureError("--probes: expected a non-empty list of [x, y, z] points")
    for i, p in enumerate(pts):
        if not (isinstance(p, list) and len(p) == 3 and all(isinstance(v, (int, float)) and not isinstance(v, bool)
                                                            and math.isfinite(v) for v in p)):
            raise CaptureError(f"--probes[{i}]: expected [x, y, z] (3 finite numbers), got {p!r}")
    return ("points", [[float(v) for v in p] for p in pts])


def probe_positions(spec, bounds):
    """Probe points in lfplay world axes: a grid over bounds (lo, hi), x fastest, or the points."""
    kind, val = spec
    if kind == "points":
        return val
    lo, hi = bounds
    axes = []
    for a in range(3):
        n = val[a]
        axes.append([0.5 * (lo[a] + hi[a])] if n == 1 else [lo[a] + (hi[a] - lo[a]) * i / (n - 1) for i in range(n)])
    return [[x, y, z] for z in axes[2] for y in axes[1] for x in axes[0]]


def parse_views(text):
    """``A:B`` -> (A, B), 0 <= A <= B (a half-open range of view indices)."""
    parts = str(text).split(":")
    try:
        if len(parts) != 2:
            raise ValueError
        a, b = int(parts[0]), int(parts[1])
    except ValueError:
        raise CaptureError(f"--views: expected A:B (view indices, B excluded), got {text!r}") from None
    if not 0 <= a <= b:
        raise CaptureError(f"--views: expected 0 <= A <= B, got {text!r}")
    return a, b


def parse_frames(text, scene):
    if text is None:
        return [scene.frame_current]
    if text == "all":
        return list(range(scene.frame_start, scene.frame_end + 1))
    parts = text.split(":")
    try:
        if len(parts) == 1:
            a = b = int(parts[0])
        elif len(parts) == 2:
            a, b = int(parts[0]), int(parts[1])
        else:
            raise ValueError
    except ValueError:
        raise CaptureError(f"--frames: expected A:B (inclusive Blender frame numbers) or 'all', got {text!r}") from None
    if b < a:
        raise CaptureError(f"--frames: end {b} is before start {a}")
    return list(range(a, b + 1))


# ------------------------------------------------------------------------------ Blender side
def setup_render(scene, args, width, height):
    scene.render.engine = "CYCLES"
    c = scene.cycles
    c.device = "CPU"
    c.samples = args.samples
    c.use_adaptive_sampling = False  # every pixel gets exactly N samples
    c.use_denoising = False  # Debian's build has no OpenImageDenoise; noise is honest anyway
    if hasattr(c, "use_preview_denoising"):
        c.use_preview_denoising = False
    c.seed = args.seed
    c.use_animated_seed = False
    if hasattr(c, "tile_size"):
        c.use_auto_tile = True
        c.tile_size = 64
    scene.render.use_persistent_data = True  # keep the BVH between the rig's cameras
    scene.render.resolution_x = width
    scene.render.resolution_y = height
    scene.render.resolution_percentage = 100
    scene.render.pixel_aspect_x = 1.0
    scene.render.pixel_aspect_y = 1.0
    scene.render.use_border = False
    scene.render.film_transparent = False
    scene.render.dither_intensity = 0.0  # no random dither in the 8-bit PNGs
    if args.threads > 0:
        scene.render.threads_mode = "FIXED"
        scene.render.threads = args.threads
    vs = scene.view_settings
    vs.view_transform = "Standard"  # plain sRGB, no Filmic tone curve
    vs.look = "None"
    vs.exposure = 0.0
    vs.gamma = 1.0
    scene.display_settings.display_device = "sRGB"
    for vl in scene.view_layers:
        vl.use_pass_z = True
    scene.use_nodes = False  # the compositor would alter the saved Render Result


def mesh_bounds(scene):
    """(lo, hi) in lfplay world axes of every mesh object's world bounding box, shrunk by 2 %."""
    from mathutils import Vector

    lo, hi = [math.inf] * 3, [-math.inf] * 3
    for obj in scene.objects:
        if obj.type != "MESH":
            continue
        mw = obj.matrix_world
        for corner in obj.bound_box:
            wc = mw @ Vector(corner)
            p = lfplay_from_blender_point((wc[0], wc[1], wc[2]))
            lo = [min(a, b) for a, b in zip(lo, p)]
            hi = [max(a, b) for a, b in zip(hi, p)]
    if not math.isfinite(lo[0]):
        raise CaptureError("--probes: a grid needs mesh objects in the scene for its bounds (or give points)")
    c = [(a + b) / 2 for a, b in zip(lo, hi)]
    h = [0.49 * (b - a) for a, b in zip(lo, hi)]
    return [ci - hi_ for ci, hi_ in zip(c, h)], [ci + hi_ for ci, hi_ in zip(c, h)]


def probe_camera(bpy, collection, name, p, clip):
    """An equirectangular panoramic camera at lfplay point p: rotated (90, 0, 0) degrees, so its
    image has row 0 up (lfplay +y = Blender +z), the centre looking along lfplay -z (Blender +y)
    and lfplay +x (Blender +x) three quarters across."""
    data = bpy.data.cameras.new(f"lfplay_{name}")
    data.type = "PANO"
    if hasattr(data, "panorama_type"):  # Blender 3.5+
        data.panorama_type = "EQUIRECTANGULAR"
    else:
        data.cycles.panorama_type = "EQUIRECTANGULAR"
    data.clip_start, data.clip_end = clip
    obj = bpy.data.objects.new(f"lfplay_{name}", data)
    collection.objects.link(obj)
    obj.location = (p[0], -p[2], p[1])  # Blender (x, y, z) = lfplay (x, -z, y)
    obj.rotation_euler = (math.pi / 2, 0.0, 0.0)
    return obj


def render_probe(bpy, scene, obj, path: Path, size) -> None:
    """Render one probe panorama at size (W, H) as a linear float RGB EXR, atomically."""
    r = scene.render
    keep = (r.resolution_x, r.resolution_y)
    r.resolution_x, r.resolution_y = size
    try:
        scene.camera = obj
        bpy.ops.render.render(write_still=False)
        img = bpy.data.images["Render Result"]
        s = r.image_settings
        s.file_format = "OPEN_EXR"
        s.color_mode = "RGB"
        s.color_depth = "32"
        s.exr_codec = "ZIP"
        tmp = path.with_name(path.stem + f"{TMP_TAG}{os.getpid()}" + path.suffix)
        img.save_render(str(tmp), scene=scene)
        os.replace(tmp, path)
    finally:
        r.resolution_x, r.resolution_y = keep


def blender_camera(bpy, collection, name, rot, pos, k, clip):
    """A Blender camera object with lfplay intrinsics k and pose (rot, pos) in lfplay axes."""
    from mathutils import Matrix

    data = bpy.data.cameras.new(f"lfplay_{name}")
    data.type = "PERSP"
    data.sensor_fit = "VERTICAL"  # fy = lens / sensor_height * H, square pixels
    data.sensor_height = 24.0
    data.sensor_width = 24.0 * k["width"] / k["height"]
    data.lens = k["fy"] * data.sensor_height / k["height"]
    data.shift_x = data.shift_y = 0.0
    data.clip_start, data.clip_end = clip
    data.dof.use_dof = False
    obj = bpy.data.objects.new(f"lfplay_{name}", data)
    collection.objects.link(obj)
    obj.matrix_world = Matrix(blender_matrix_from_pose(rot, pos))
    return obj


def intrinsics_from_blender(data, width, height):
    """lfplay intrinsics of a Blender perspective camera rendered at width x height (square pixels)."""
    fit = data.sensor_fit
    if fit == "AUTO":
        fit = "HORIZONTAL" if width >= height else "VERTICAL"
    if fit == "HORIZONTAL":
        f = data.lens / data.sensor_width * width
    else:
        sensor = data.sensor_height if data.sensor_fit != "AUTO" else data.sensor_width
        f = data.lens / sensor * height
    m = max(width, height)
    return {"width": width, "height": height, "fx": f, "fy": f,
            "cx": width / 2 - data.shift_x * m, "cy": height / 2 + data.shift_y * m}


def matrix_rows(m):
    return [[float(m[i][j]) for j in range(4)] for i in range(4)]


def render_view(bpy, scene, obj, color_path: Path, depth_path: Path, color: str) -> None:
    """Render one view; write the multilayer EXR (depth, linear colour) and the sRGB PNG atomically."""
    scene.camera = obj
    bpy.ops.render.render(write_still=False)
    img = bpy.data.images["Render Result"]
    s = scene.render.image_settings
    tag = f"{TMP_TAG}{os.getpid()}"
    s.file_format = "OPEN_EXR_MULTILAYER"
    s.color_depth = "32"
    s.exr_codec = "ZIP"
    tmp = depth_path.with_name(depth_path.stem + tag + depth_path.suffix)
    img.save_render(str(tmp), scene=scene)
    if color == "png":
        s.file_format = "PNG"
        s.color_mode = "RGB"
        s.color_depth = "8"
        s.compression = 15
        tmp_c = color_path.with_name(color_path.stem + tag + color_path.suffix)
        img.save_render(str(tmp_c), scene=scene)
        os.replace(tmp_c, color_path)
    os.replace(tmp, depth_path)  # last: a view is done when its EXR is there


def _write_json(path: Path, obj) -> None:
    tmp = path.with_name(f".{path.name}{TMP_TAG}{os.getpid()}")
    tmp.write_text(json.dumps(obj, indent=1))
    os.replace(tmp, path)


def _done(paths) -> bool:
    return all(p.is_file() and p.stat().st_size > 0 for p in paths)


def _plan_differs(cj: Path, plan: dict) -> bool:
    """True where capture.json is missing or plans other views than ``plan`` (its progress
    fields aside)."""
    try:
        old = json.loads(cj.read_text())
    except (OSError, ValueError):
        return True
    if not isinstance(old, dict):
        return True
    skip = ("complete", "rendered", "render_seconds", "blender")
    new = json.loads(json.dumps(plan))
    return {k: v for k, v in old.items() if k not in skip} != {k: v for k, v in new.items() if k not in skip}


def _signature(plan: dict) -> dict:
    """What must match for a folder to be resumed."""
    keys = ("rig", "samples", "seed", "color", "blend_file", "tile", "probes", "reference_samples", "reference_set",
            "noise_renders")
    return {k: plan.get(k) for k in keys} | {
        "cameras": [(c["name"], [[round(x, 6) for x in r] for r in c["matrix_world"]]) for c in plan.get("cameras", [])]
    }


def capture(args) -> dict:
    import bpy

    scene = bpy.context.scene
    spec = load_rig_json(args.rig)
    if args.resolution is not None:
        spec = dict(spec, resolution=[args.resolution, args.resolution])
    k = intrinsics(spec)

    # anchor: the active camera, a named object, or the world
    name = args.anchor
    if name is None and scene.camera is None:
        name = "world"
    if name == "world":
        anchor, anchor_info = Frame.identity(), {"name": "world", "type": "WORLD"}
    else:
        obj = scene.camera if name is None else bpy.data.objects.get(name)
        if obj is None:
            objs = ", ".join(sorted(o.name for o in bpy.data.objects)[:20])
            raise CaptureError(f"--anchor {name}: no such object in the scene (objects: {objs}; or 'world')")
        mw = matrix_rows(obj.matrix_world)
        anchor = anchor_frame(mw, obj.type == "CAMERA")
        anchor_info = {"name": obj.name, "type": obj.type, "matrix_world": mw}
    wspec = world_spec(spec, anchor)
    if spec.get("kind") == "planar" and "look_at" in spec:
        wspec["_target_distance"] = norm(sub(_vec(spec, "look_at", 3), _vec(spec, "position", 3)))
    cams = rig_cameras(wspec)
    if args.reference_file:
        refs = load_reference_file(args.reference_file)
    else:
        refs = [{"name": n, "kind": default_reference_kind(n, wspec["kind"]), "rot": r, "pos": p, "focal_scale": 1.25}
                for n, r, p in reference_views(wspec, cams, args.references)]
    frames = parse_frames(args.frames, scene)
    clip = (0.01, 1000.0)
    if scene.camera is not None and scene.camera.type == "CAMERA":
        clip = (scene.camera.data.clip_start, scene.camera.data.clip_end)

    setup_render(scene, args, k["width"], k["height"])
    coll = bpy.data.collections.new("lfplay_rig")
    scene.collection.children.link(coll)
    # references look a little narrower than the cameras (focal_scale 1.25 unless the
    # reference file says otherwise) so they stay inside the captured rays
    objs = [(n, blender_camera(bpy, coll, n, r, p, k, clip)) for n, r, p in cams]
    robjs = [(r["name"], blender_camera(bpy, coll, "ref_" + r["name"], r["rot"], r["pos"],
                                        dict(k, fx=k["fx"] * r["focal_scale"], fy=k["fy"] * r["focal_scale"]), clip))
             for r in refs]
    ref_samples = args.reference_samples or args.samples

    def _noise(r):
        return args.noise if r.get("noise") is None else r["noise"]
    probe_pts = []
    if args.probe_spec is not None:
        probe_pts = probe_positions(args.probe_spec, mesh_bounds(scene) if args.probe_spec[0] == "grid" else None)
    pobjs = [probe_camera(bpy, coll, f"probe_{i:04d}", p, clip) for i, p in enumerate(probe_pts)]
    bpy.context.view_layer.update()

    out = Path(args.out)
    cext = "png" if args.color == "png" else "exr"

    def files(folder, n):
        c, d = f"{folder}/{n}.{cext}", f"{folder}/{n}.exr"
        return {"color": c, "depth": d} if args.color == "png" else {"color": d, "depth": d}

    blend = bpy.data.filepath
    plan = {
        "format": FORMAT,
        "version": VERSION,
        "axes": AXES,
        "rig": {k_: v for k_, v in wspec.items() if not k_.startswith("_")},
        "rig_relative": spec,
        "anchor": anchor_info,
        "blender": bpy.app.version_string,
        "renderer": "cycles",
        "blend_file": Path(blend).name if blend else "",
        "scene": scene.name,
        "samples": args.samples,
        "seed": args.seed,
        "color": {"format": args.color, "space": "srgb" if args.color == "png" else "linear",
                  "view_transform": "Standard"},
        "depth": {"kind": "z", "channel": "Depth.Z", "sky": SKY_DEPTH, "units": "scene units (m)"},
        "clip": list(clip),
        "tile": [k["width"], k["height"]],
        "fps": scene.render.fps / scene.render.fps_base,
        "frames": frames,
        "cameras": [{"name": n, "matrix_world": matrix_rows(o.matrix_world),
                     "intrinsics": intrinsics_from_blender(o.data, k["width"], k["height"]),
                     "frames": [files(f"frames/{f:06d}", n) for f in frames]} for n, o in objs],
        "references": [{"name": n, "kind": r["kind"], "frame": frames[0], "matrix_world": matrix_rows(o.matrix_world),
                        "intrinsics": intrinsics_from_blender(o.data, k["width"], k["height"]),
                        "samples": ref_samples, **files("references", n),
                        **({"noise": [{"samples": ns, "seed": nk, **files("references", f"{n}__s{ns}_seed{nk}")}
                                      for ns, nk in _noise(r)]} if _noise(r) else {})}
                       for (n, o), r in zip(robjs, refs)],
        "complete": False,
    }
    if args.reference_samples is not None:
        plan["reference_samples"] = args.reference_samples
    if args.reference_file:
        plan["reference_set"] = [(r["name"], r["kind"], [round(x, 6) for x in r["pos"]],
                                  [[round(x, 6) for x in row] for row in r["rot"]], r["focal_scale"])
                                 + ((r["noise"],) if r.get("noise") is not None else ()) for r in refs]
    if args.noise:
        plan["noise_renders"] = [list(x) for x in args.noise]
    if probe_pts:
        kind, val = args.probe_spec
        plan["probes"] = {"layout": kind, "positions": probe_pts, "width": args.probe_wh[0], "height": args.probe_wh[1],
                          "mapping": "equirectangular, row 0 up (+y), centre column along -z, lfplay world axes",
                          "space": "linear",
                          "files": [[f"probes/{f:06d}/probe_{i:04d}.exr" for i in range(len(probe_pts))] for f in frames]}
        if kind == "grid":
            lo, hi = probe_pts[0], probe_pts[-1]
            plan["probes"]["grid"] = {"shape": list(val), "min": lo, "max": hi}
    out.mkdir(parents=True, exist_ok=True)
    cj = out / "capture.json"
    if cj.is_file():
        try:
            old = json.loads(cj.read_text())
        except (OSError, ValueError):
            old = None
        if not isinstance(old, dict) or old.get("format") != FORMAT:
            raise CaptureError(f"{cj}: exists and is not a Blender capture plan; choose another --out")
        a, b = _signature(old), _signature(plan)
        diff = [key for key in a if a[key] != b[key]]
        if diff:
            raise CaptureError(f"{out}: holds a different capture ({', '.join(diff)} differ); use a new --out or delete it")
    jobs = []
    for f in frames:
        for (n, o), c in zip(objs, plan["cameras"]):
            fl = c["frames"][frames.index(f)]
            jobs.append((f, n, o, out / fl["color"], out / fl["depth"], args.samples, args.seed))
    for (n, o), r in zip(robjs, plan["references"]):
        jobs.append((frames[0], "ref " + n, o, out / r["color"], out / r["depth"], ref_samples, args.seed))
        for e in r.get("noise", []):
            jobs.append((frames[0], f"ref {n} ({e['samples']} spp, seed {e['seed']})", o, out / e["color"],
                         out / e["depth"], e["samples"], e["seed"]))
    for fi, f in enumerate(frames):
        for i, o in enumerate(pobjs):
            pf = out / plan["probes"]["files"][fi][i]
            jobs.append((f, f"probe {i}", o, pf, pf, args.samples, args.seed))
    if args.views is None:
        for stale in out.rglob(f"*{TMP_TAG}*"):  # half-written files of an interrupted run: lfplay's names only
            if TMP_NAME.fullmatch(stale.name) and stale.is_file() and not stale.is_symlink():
                stale.unlink(missing_ok=True)
        _write_json(cj, plan)
        mine = jobs
    else:  # one of several processes sharing the folder: touch only its own views
        a_, b_ = args.views
        if b_ > len(jobs):
            raise CaptureError(f"--views {a_}:{b_}: this capture has {len(jobs)} views")
        mine = jobs[a_:b_]
        for j in mine:
            for p in {j[3], j[4]}:
                for stale in p.parent.glob(f"{p.stem}{TMP_TAG}*{p.suffix}"):
                    if TMP_NAME.fullmatch(stale.name) and not stale.is_symlink():
                        stale.unlink(missing_ok=True)
        if _plan_differs(cj, plan):
            _write_json(cj, plan)
    todo = [j for j in mine if not _done({j[3], j[4]})]
    where = "" if args.views is None else f" (views {args.views[0]}:{args.views[1]} of {len(jobs)})"
    print(f"[lfplay] {len(mine)} views{where}, {len(mine) - len(todo)} already on disk, rendering {len(todo)}",
          flush=True)
    t0 = time.perf_counter()
    current = None
    for i, (f, n, o, cp, dp, spp, seed) in enumerate(todo):
        if f != current:
            scene.frame_set(f)
            current = f
        scene.cycles.samples, scene.cycles.seed = spp, seed
        cp.parent.mkdir(parents=True, exist_ok=True)
        t1 = time.perf_counter()
        if n.startswith("probe "):
            render_probe(bpy, scene, o, cp, args.probe_wh)
        else:
            render_view(bpy, scene, o, cp, dp, args.color)
        print(f"[lfplay] {i + 1}/{len(todo)} frame {f} {n}: {time.perf_counter() - t1:.2f} s", flush=True)
    if args.views is not None:
        print(f"[lfplay] done: {len(todo)} views in {time.perf_counter() - t0:.1f} s -> {out}", flush=True)
        return plan
    plan["complete"] = True
    plan["rendered"] = len(todo)
    plan["render_seconds"] = round(time.perf_counter() - t0, 3)
    _write_json(cj, plan)
    print(f"[lfplay] done: {len(todo)} views in {plan['render_seconds']:.1f} s -> {out} "
          f"(pack: lfplay pack {out} --out ASSET)", flush=True)
    return plan


def main(argv=None) -> int:
    if argv is None:
        argv = sys.argv[sys.argv.index("--") + 1:] if "--" in sys.argv else []
    try:
        capture(parse_args(argv))
    except CaptureError as e:
        print(f"blender_capture: error: {e}", file=sys.stderr, flush=True)
        return 2
    return 0


if __name__ == "__main__":
    code = main()
    if code:
        sys.exit(code)
