"""Triangle meshes for the built-in scenes of :mod:`lfplay.capture.scenes`: materials (a
diffuse base, a procedural texture, an optional Phong lobe, emission) and :class:`MeshBuilder`,
which accumulates quads, boxes, ellipsoids and cylinders with per-vertex normals and 3D
texture coordinates. NumPy only; the scene uploads the result to Warp.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

# Texture kinds understood by kernels/pathtrace.py.
CONSTANT, CHECKER, STRIPES, NOISE, RICH, TILES = range(6)


@dataclass(frozen=True)
class Material:
    """Diffuse base with an optional Phong lobe.

    Attributes:
        albedo: linear RGB base colour (the texture's first colour).
        albedo2: the texture's second colour.
        texture: one of CONSTANT, CHECKER, STRIPES, NOISE, RICH, TILES.
        scale: texture frequency in cycles per metre of texture coordinate.
        ks: weight of the glossy lobe in [0, 1) (0 = pure diffuse).
        exponent: Phong exponent of the glossy lobe (higher = sharper).
        emission: linear radiance seen by camera rays (area lights are sampled separately).
    """

    albedo: tuple = (0.5, 0.5, 0.5)
    albedo2: tuple = (0.5, 0.5, 0.5)
    texture: int = CONSTANT
    scale: float = 1.0
    ks: float = 0.0
    exponent: float = 30.0
    emission: tuple = (0.0, 0.0, 0.0)


def _rot_y(deg: float) -> np.ndarray:
    a = math.radians(deg)
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]], dtype=np.float64)


class MeshBuilder:
    """Accumulates triangles with per-vertex normals and 3D texture coordinates."""

    def __init__(self):
        self.points: list[np.ndarray] = []
        self.normals: list[np.ndarray] = []
        self.tex: list[np.ndarray] = []
        self.faces: list[np.ndarray] = []
        self.face_mat: list[np.ndarray] = []
        self.materials: list[Material] = []
        self._nverts = 0
        self._mat_index: dict[Material, int] = {}

    def material(self, m: Material) -> int:
        if m not in self._mat_index:
            self._mat_index[m] = len(self.materials)
            self.materials.append(m)
        return self._mat_index[m]

    def add(self, points, faces, normals, tex, mat: Material):
        points = np.asarray(points, np.float64)
        faces = np.asarray(faces, np.int64)
        self.points.append(points)
        self.normals.append(np.asarray(normals, np.float64))
        self.tex.append(np.asarray(tex, np.float64))
        self.faces.append(faces + self._nverts)
        self.face_mat.append(np.full(len(faces), self.material(mat), np.int32))
        self._nverts += len(points)

    # --- primitives -------------------------------------------------------------------
    def quad(self, center, u, v, mat: Material, tex_origin=None):
        """Rectangle center +- u +- v, facing cross(u, v); texture coordinate = world point
        (minus ``tex_origin`` if given)."""
        c, u, v = (np.asarray(a, np.float64) for a in (center, u, v))
        p = np.array([c - u - v, c + u - v, c + u + v, c - u + v])
        n = np.cross(u, v)
        n = n / np.linalg.norm(n)
        t = p - (np.zeros(3) if tex_origin is None else np.asarray(tex_origin, np.float64))
        self.add(p, [[0, 1, 2], [0, 2, 3]], np.tile(n, (4, 1)), t, mat)

    def box(self, center, size, mat: Material, yaw_deg: float = 0.0, tex_offset=(0.013, 0.017, 0.019)):
        """Axis-aligned box (then rotated about y), flat-shaded; texture in the box's own frame."""
        c = np.asarray(center, np.float64)
        h = 0.5 * np.asarray(size, np.float64)
        r = _rot_y(yaw_deg)
        off = np.asarray(tex_offset, np.float64)
        for axis in range(3):
            for sgn in (-1.0, 1.0):
                n = np.zeros(3)
                n[axis] = sgn
                a1, a2 = [(axis + 1) % 3, (axis + 2) % 3]
                u = np.zeros(3)
                v = np.zeros(3)
                u[a1] = h[a1]
                v[a2] = h[a2]
                if np.dot(np.cross(u, v), n) < 0:
                    u, v = v, u
                fc = n * h[axis]
                pl = np.array([fc - u - v, fc + u - v, fc + u + v, fc - u + v])
                pw = pl @ r.T + c
                self.add(pw, [[0, 1, 2], [0, 2, 3]], np.tile(r @ n, (4, 1)), pl + off, mat)

    def ellipsoid(self, center, radius, mat: Material, subdiv: int = 3, scale=(1.0, 1.0, 1.0), tex_offset=(0.0, 0.0, 0.0)):
        """Icosphere of ``radius`` scaled by ``scale`` per axis, smooth-shaded."""
        p, f = _icosphere(subdiv)
        s = np.asarray(scale, np.float64)
        local = p * radius * s
        n = p / s
        n /= np.linalg.norm(n, axis=1, keepdims=True)
        self.add(local + np.asarray(center, np.float64), f, n, p * radius + np.asarray(tex_offset), mat)

    def cylinder(self, base, radius, height, mat: Material, segments: int = 48, caps: bool = True):
        """Vertical cylinder from ``base`` (centre of the bottom) up by ``height``."""
        b = np.asarray(base, np.float64)
        a = np.linspace(0, 2 * np.pi, segments + 1)[:-1]
        ring = np.stack([np.cos(a), np.zeros_like(a), -np.sin(a)], axis=1)
        bot = ring * radius + b
        top = bot + np.array([0, height, 0])
        pts = np.concatenate([bot, top])
        faces = []
        for k in range(segments):
            k2 = (k + 1) % segments
            faces += [[k, k2, segments + k2], [k, segments + k2, segments + k]]
        tex = np.concatenate([ring * radius, ring * radius + np.array([0, height, 0])]) + np.array([0, 0.011, 0])
        self.add(pts, faces, np.concatenate([ring, ring]), tex, mat)
        if caps:
            for y, sgn in ((0.0, -1.0), (height, 1.0)):
                cpts = np.concatenate([[b + np.array([0, y, 0])], ring * radius + b + np.array([0, y, 0])])
                cf = []
                for k in range(segments):
                    k2 = (k + 1) % segments
                    cf.append([0, 1 + k, 1 + k2] if sgn > 0 else [0, 1 + k2, 1 + k])
                ct = cpts - b + np.array([0.007, 0.003, 0.005])
                self.add(cpts, cf, np.tile([0, sgn, 0], (segments + 1, 1)), ct, mat)

    def build(self):
        pts = np.concatenate(self.points).astype(np.float32)
        nrm = np.concatenate(self.normals).astype(np.float32)
        tex = np.concatenate(self.tex).astype(np.float32)
        faces = np.concatenate(self.faces).astype(np.int32)
        fm = np.concatenate(self.face_mat).astype(np.int32)
        return pts, nrm, tex, faces, fm, list(self.materials)


_ICO_CACHE: dict[int, tuple[np.ndarray, np.ndarray]] = {}


def _icosphere(subdiv: int):
    if subdiv in _ICO_CACHE:
        return _ICO_CACHE[subdiv]
    t = (1 + 5 ** 0.5) / 2
    v = [[-1, t, 0], [1, t, 0], [-1, -t, 0], [1, -t, 0], [0, -1, t], [0, 1, t], [0, -1, -t], [0, 1, -t],
         [t, 0, -1], [t, 0, 1], [-t, 0, -1], [-t, 0, 1]]
    f = [[0, 11, 5], [0, 5, 1], [0, 1, 7], [0, 7, 10], [0, 10, 11], [1, 5, 9], [5, 11, 4], [11, 10, 2],
         [10, 7, 6], [7, 1, 8], [3, 9, 4], [3, 4, 2], [3, 2, 6], [3, 6, 8], [3, 8, 9], [4, 9, 5],
         [2, 4, 11], [6, 2, 10], [8, 6, 7], [9, 8, 1]]
    verts = [np.array(p, np.float64) / np.linalg.norm(p) for p in v]
    for _ in range(subdiv):
        mid: dict[tuple[int, int], int] = {}
        nf = []

        def m(a, b):
            key = (min(a, b), max(a, b))
            if key not in mid:
                p = verts[a] + verts[b]
                verts.append(p / np.linalg.norm(p))
                mid[key] = len(verts) - 1
            return mid[key]

        for a, b, c in f:
            ab, bc, ca = m(a, b), m(b, c), m(c, a)
            nf += [[a, ab, ca], [b, bc, ab], [c, ca, bc], [ab, bc, ca]]
        f = nf
    out = (np.array(verts), np.array(f, np.int64))
    _ICO_CACHE[subdiv] = out
    return out
