"""Camera groups: a large rig's animated asset as many small colour and depth videos.

A rig whose whole atlas a common decoder level cannot take (an H.264 level 5.1 decoder:
4096x2304 px, 36864 macroblocks) is split into groups of neighbouring cameras, each group
its own colour video and depth video with the same frame timing and keyframe interval.
A player then decodes only the groups a view's rays can reach (``needed``), so the decode
cost follows the view, not the rig.

The split (``split``):

- planar grids: square blocks of the camera grid;
- sphere layouts (and planar layouts that are not a grid): k-means on the cameras'
  surface points (directions for a sphere), every group at most a block's cameras.

Block size: the level bounds it from above; below that, a group holds about
``GROUP_PIXELS`` (one 1024x1024 stream). A view's rays meet the rig surface within a few
aperture radii of one footprint, a few cameras across; larger groups would decode cameras
the view does not reach, smaller ones add streams (and their per-packet work) for nothing.
A rig whose whole atlas fits the level keeps the single stream of the plain video layout.

Manifest (``lightfield.json``)::

    "color": {"space": "srgb", "encoding": "video", "layout": "groups"},
    "depth": {"kind": "z", "units": "m", "encoding": "ffv1-gray16", "layout": "groups"},
    "groups": {"level": {"name", "max_width", "max_height", "max_pixels"}, "split": "grid" | "kmeans",
               "items": [{"name": "g000", "cameras": [0, 1, 16, 17], "atlas": {"columns": 2, "rows": 2},
                          "color": {video stream entry}, "depth": {video stream entry}}, ...]}

Each item's streams are the plain layout's stream entries (``lfplay.asset.video``) for an
atlas of that group's cameras, in the order listed. Every camera is in exactly one group.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

import lfplay.validate as V
from lfplay.errors import Error
from lfplay.geometry.surfaces import typical_spacing


@dataclass(frozen=True)
class Level:
    """A decoder's limits on one stream: width, height and pixels of a frame."""

    name: str
    max_width: int
    max_height: int
    max_pixels: int

    def fits(self, width: int, height: int) -> bool:
        return width <= self.max_width and height <= self.max_height and width * height <= self.max_pixels

    def to_json(self) -> dict:
        return {"name": self.name, "max_width": self.max_width, "max_height": self.max_height,
                "max_pixels": self.max_pixels}


# H.264 Annex A frame-size limits (macroblocks x 256 px) with the frame sizes hardware decoders
# of that level take in practice
LEVELS = {
    "h264-4.1": Level("h264-4.1", 2048, 2048, 8192 * 256),
    "h264-5.1": Level("h264-5.1", 4096, 2304, 36864 * 256),
    "h264-6.2": Level("h264-6.2", 8192, 4320, 139264 * 256),
    "none": Level("none", 1 << 30, 1 << 30, 1 << 62),
}
DEFAULT_LEVEL = "h264-5.1"
GROUP_PIXELS = 1 << 20


def level_of(level) -> Level:
    """A ``Level``: itself, its name in ``LEVELS`` (None: ``DEFAULT_LEVEL``), or a positive
    number of pixels per stream (an int, or a string of digits as a command line gives it):
    a level of that many pixels a frame and no bound on either side."""
    if isinstance(level, Level):
        return level
    if level is None:
        return LEVELS[DEFAULT_LEVEL]
    if isinstance(level, str) and level.strip().isdigit():
        level = int(level.strip())
    if isinstance(level, (int, np.integer)) and not isinstance(level, bool):
        if level < 1:
            raise Error(f"level: expected a positive number of pixels per stream, got {level}")
        return Level(f"pixels-{int(level)}", int(level), int(level), int(level))
    if level not in LEVELS:
        raise Error(f"level: expected one of {list(LEVELS)} or a number of pixels per stream, got {level!r}")
    return LEVELS[level]


def atlas_layout(n: int) -> tuple[int, int]:
    """(columns, rows) of a group atlas of ``n`` tiles (as the whole rig's: a near-square)."""
    c = max(1, math.ceil(math.sqrt(n)))
    return c, -(-n // c)


def block_side(tile: tuple[int, int], level: Level) -> int:
    """Cameras along a block's side: the largest square of tiles within ``level`` and about
    ``GROUP_PIXELS``, at least 1 (a camera is never split, even one beyond the level)."""
    tw, th = tile
    s_level = min(level.max_width // tw, level.max_height // th, math.isqrt(level.max_pixels // max(1, tw * th)))
    s_target = max(1, math.isqrt(GROUP_PIXELS // max(1, tw * th)))
    return max(1, min(s_level, s_target))


# -------------------------------------------------------------------------------- split
def surface_points(surface, cameras) -> np.ndarray:
    """(C, 3) the cameras' points on the rig surface (world): the foot on the plane, or the
    direction from the sphere centre scaled to its radius."""
    pos = np.array([c.pose.position for c in cameras], np.float64)
    if surface.kind == "plane":
        rel = pos - surface.origin
        return pos - np.outer(rel @ surface.normal, surface.normal)
    rel = pos - surface.center
    n = np.linalg.norm(rel, axis=1, keepdims=True)
    return surface.center + rel / np.maximum(n, 1e-300) * surface.radius


def _grid(surface, cameras):
    """(i, j) integer grid cells of a planar rig's cameras, or None when they are not a grid."""
    if surface.kind != "plane" or len(cameras) < 2:
        return None
    rel = np.array([c.pose.position for c in cameras], np.float64) - surface.origin
    uv = np.stack([rel @ surface.u_axis, rel @ surface.v_axis], axis=1)
    s = typical_spacing(np.concatenate([uv, np.zeros((len(uv), 1))], axis=1))
    ij = np.rint((uv - uv.min(axis=0)) / s)
    if np.abs((uv - uv.min(axis=0)) / s - ij).max() > 0.2:
        return None
    ij = ij.astype(np.int64)
    if len({(a, b) for a, b in ij}) != len(ij):
        return None
    return ij


def _kmeans(points: np.ndarray, cap: int) -> list[np.ndarray]:
    """Groups of at most ``cap`` points by k-means (deterministic: farthest-point seeds from
    point 0, a fixed number of Lloyd steps); k grows until no group is over ``cap``."""
    n = len(points)
    k = max(1, -(-n // cap))
    while True:
        seeds = [0]
        d = np.linalg.norm(points - points[0], axis=1)
        for _ in range(1, k):
            seeds.append(int(np.argmax(d)))
            d = np.minimum(d, np.linalg.norm(points - points[seeds[-1]], axis=1))
        centres = points[seeds].copy()
        for _ in range(25):
            lab = np.argmin(np.linalg.norm(points[:, None] - centres[None], axis=2), axis=1)
            for q in range(k):
                if np.any(lab == q):
                    centres[q] = points[lab == q].mean(axis=0)
        groups = [np.flatnonzero(lab == q) for q in range(k)]
        groups = [g for g in groups if len(g)]
        if max(len(g) for g in groups) <= cap or k >= n:
            return sorted(groups, key=lambda g: int(g[0]))
        k += 1


def split(cameras, surface, tile: tuple[int, int], level=None, side: int | None = None) -> tuple[list[np.ndarray], str]:
    """Camera groups of a rig: (list of camera index arrays, ascending; the split method).

    One group of every camera ("single") when the whole rig's atlas fits ``level``
    (``level_of``); else "grid" blocks of ``side`` x ``side`` cameras (default
    ``block_side``) of a planar grid, or "kmeans" groups of at most side * side cameras."""
    lv = level_of(level)
    n = len(cameras)
    tw, th = tile
    cols, rows = atlas_layout(n)
    if side is None and lv.fits(cols * tw, rows * th):
        return [np.arange(n)], "single"
    side = block_side(tile, lv) if side is None else int(side)
    if side < 1:
        raise Error(f"group side: expected a positive number of cameras, got {side}")
    ij = _grid(surface, cameras)
    if ij is not None:
        block = ij // side
        keys = sorted({(int(b), int(a)) for a, b in block})  # row of blocks, then column
        lab = {key: q for q, key in enumerate(keys)}
        which = np.array([lab[(int(b), int(a))] for a, b in block])
        groups = [np.flatnonzero(which == q) for q in range(len(keys))]
        return groups, "grid"
    pts = surface_points(surface, cameras)
    if surface.kind == "sphere":
        pts = (pts - surface.center) / surface.radius
    return _kmeans(pts, side * side), "kmeans"


# ------------------------------------------------------------------------------ manifest
@dataclass
class Group:
    """One camera group of an asset: its cameras (indices into ``Asset.cameras``, ascending),
    atlas layout, and its streams' manifest entries and files."""

    index: int
    name: str
    cameras: np.ndarray
    columns: int
    rows: int
    color: dict
    depth: dict | None
    color_file: Path
    depth_file: Path | None


def parse_groups(adir, m: dict, where: str, cameras, tile, count: int, fps: float, depth_video: bool,
                 video_stream) -> list[Group]:
    """Validate ``m["groups"]`` (every field, each error naming it) and return the groups.
    ``video_stream(adir, entry, count, fps, atlas_size, kind, where)`` is the reader's check
    of one stream entry; ``depth_video``: the asset's depth is a grouped FFV1 video."""
    w = f"{where}.groups"
    g = m["groups"]
    if not isinstance(g, dict):
        raise Error(f"{w}: expected an object, got {type(g).__name__}")
    lv = V.typed(g, "level", dict, w)
    for key in ("max_width", "max_height", "max_pixels"):
        V.int_field(lv, key, f"{w}.level", lo=1)
    V.typed(lv, "name", str, f"{w}.level")
    V.typed(g, "split", str, w)
    items = V.typed(g, "items", list, w)
    if not items:
        raise Error(f"{w}.items: expected at least one group")
    if len(items) > len(cameras):
        raise Error(f"{w}.items: {len(items)} groups for {len(cameras)} cameras")
    owner = np.full(len(cameras), -1)
    names, out = set(), []
    tw, th = tile
    first = None
    for q, it in enumerate(items):
        wi = f"{w}.items[{q}]"
        if not isinstance(it, dict):
            raise Error(f"{wi}: expected an object, got {type(it).__name__}")
        name = V.file_name(V.typed(it, "name", str, wi), f"{wi}.name")
        if name in names:
            raise Error(f"{wi}.name: {name!r} names two groups")
        names.add(name)
        cams = V.typed(it, "cameras", list, wi)
        if not cams:
            raise Error(f"{wi}.cameras: expected at least one camera")
        for c in cams:
            if isinstance(c, bool) or not isinstance(c, int) or not 0 <= c < len(cameras):
                raise Error(f"{wi}.cameras: expected camera indices from 0 to {len(cameras) - 1}, got {c!r}")
            if owner[c] >= 0:
                raise Error(f"{wi}.cameras: camera {c} is already in group {owner[c]}")
            owner[c] = q
        if cams != sorted(cams):
            raise Error(f"{wi}.cameras: expected ascending camera indices")
        at = V.typed(it, "atlas", dict, wi)
        cols = V.int_field(at, "columns", f"{wi}.atlas", lo=1)
        rows = V.int_field(at, "rows", f"{wi}.atlas", lo=1)
        if cols * rows < len(cams) or cols * rows >= len(cams) + cols:
            raise Error(f"{wi}.atlas: {cols}x{rows} tiles do not match the group's {len(cams)} cameras")
        size = (cols * tw, rows * th)
        col = video_stream(adir, V.typed(it, "color", dict, wi), count, fps, size, "color", f"{wi}.color")
        dep = None
        if depth_video:
            dep = video_stream(adir, V.typed(it, "depth", dict, wi), count, fps, size, "depth", f"{wi}.depth")
        elif it.get("depth") is not None:
            raise Error(f"{wi}.depth: the asset's depth is not a grouped video (depth.layout is not 'groups')")
        shared = _shared(col, dep)
        if first is None:
            first = shared
        elif shared != first:
            diff = next(k for k in first if first[k] != shared.get(k))
            raise Error(f"{wi}: {diff} {shared.get(diff)!r} differs from group 0's {first[diff]!r} "
                        "(every group has the same codec, timing and depth quantisation)")
        out.append(Group(q, name, np.asarray(cams, np.int64), cols, rows, col, dep, col.pop("_path"),
                         dep.pop("_path") if dep is not None else None))
    if (owner < 0).any():
        raise Error(f"{w}.items: camera {int(np.flatnonzero(owner < 0)[0])} is in no group")
    return out


def _shared(col: dict, dep: dict | None) -> dict:
    """What every group's streams must agree on."""
    s = {"color codec": col.get("codec"), "color pix_fmt": col.get("pix_fmt"), "color gop": col.get("gop"),
         "color crf": col.get("crf"), "color rate": col.get("rate")}
    if dep is not None:
        q = dep["quantisation"]
        s.update({"depth quantisation": (q["near"], q["far"], q["bits"]), "depth rate": dep.get("rate")})
    return s


def manifest_entry(level: Level, method: str, items: list[dict]) -> dict:
    return {"level": level.to_json(), "split": method, "items": items}


# --------------------------------------------------------------------- what a view needs
class Geometry:
    """Where an asset's cameras and groups sit on its rig surface, for ``needed``.

    Attributes:
        points: (C, 3) the cameras' surface points (``surface_points``); spacing: the rig's
            camera spacing (as the playback states measure it); group_of: (C,) each camera's
            group; centres: (G, 3) each group's mean surface point.
    """

    def __init__(self, asset):
        self.surface = asset.surface
        self.points = surface_points(asset.surface, asset.cameras)
        s = asset.surface
        if s.kind == "plane":
            rel = np.array([c.pose.position for c in asset.cameras], np.float64) - s.origin
            uv = np.stack([rel @ s.u_axis, rel @ s.v_axis], axis=1)
            self.spacing = typical_spacing(np.concatenate([uv, np.zeros((len(uv), 1))], axis=1))
        else:
            self.spacing = typical_spacing(self.points - s.center)
        self.group_of = np.zeros(len(asset.cameras), np.int64)
        for g in asset.groups:
            self.group_of[g.cameras] = g.index
        self.centres = np.array([self.points[g.cameras].mean(axis=0) for g in asset.groups])
        # the points about their mean, and their squared norms (``_distances``)
        self._mid = self.points.mean(axis=0)
        self._rel = self.points - self._mid
        self._rel2 = np.einsum("ci,ci->c", self._rel, self._rel)
        self.groups = len(asset.groups)
        cams = asset.cameras
        self._pos = np.array([c.pose.position for c in cams], np.float64)
        self._rot = np.array([c.pose.rotation for c in cams], np.float64)  # world_from_camera
        self._k = np.array([[c.intrinsics.fx, c.intrinsics.fy, c.intrinsics.cx, c.intrinsics.cy,
                             c.intrinsics.width, c.intrinsics.height] for c in cams], np.float64)
        self._pos_cam = np.einsum("ci,cij->cj", self._pos, self._rot)  # the centres in camera axes
        self._one_rot = bool(np.abs(self._rot - self._rot[:1]).max() < 1e-12)
        self._parallel = self._one_rot and bool(np.abs(self._k - self._k[:1]).max() == 0.0) and bool(
            np.ptp(self._pos_cam[:, 2]) <= 1e-12 * max(1.0, float(np.abs(self._pos_cam).max())))

    def _distances(self, x: np.ndarray) -> np.ndarray:
        """(P, C) distances from each point of ``x`` (P, 3) to each camera's surface point, from
        one matrix product (|a - b|^2 = |a|^2 + |b|^2 - 2 a.b, about the points' mean, where the
        cancellation costs far less than the selection's margins): no (P, C, 3) array."""
        r = x - self._mid
        d2 = np.einsum("pi,pi->p", r, r)[:, None] + self._rel2[None, :] - 2.0 * (r @ self._rel.T)
        return np.sqrt(np.maximum(d2, 0.0))

    @staticmethod
    def _pixels(k, n: int):
        """An n x n grid of pixel positions from the first pixel's centre to the last one's (the
        rays the kernels trace lie within it)."""
        return np.meshgrid(np.linspace(0.5, k.width - 0.5, n), np.linspace(0.5, k.height - 0.5, n))

    def crossings(self, pose, k, n: int = 17) -> np.ndarray:
        """(n*n, 3) where an n x n grid of the view's rays (the corner pixels' included) crosses
        the rig surface, as the kernels' ``surface`` functions place it (kernels/planar.py,
        kernels/sphere.py): the plane crossing (either side of the eye; the surface origin for a
        ray along the plane), the sphere's entry (inward rig) or exit (outward) point, or the
        line's closest approach to the centre where it misses."""
        px, py = self._pixels(k, n)
        d_cam = np.stack([(px - k.cx) / k.fx, -(py - k.cy) / k.fy, -np.ones_like(px)], -1).reshape(-1, 3)
        d = d_cam @ pose.rotation.T
        return self._cross(np.asarray(pose.position, np.float64), d / np.linalg.norm(d, axis=1, keepdims=True))

    def _cross(self, o: np.ndarray, d: np.ndarray) -> np.ndarray:
        s = self.surface
        if s.kind == "plane":
            den = d @ s.normal
            ok = np.abs(den) > 1e-9
            t = np.where(ok, -((o - s.origin) @ s.normal) / np.where(ok, den, 1.0), 0.0)
            x = o + d * t[:, None]
            return np.where(ok[:, None], x, s.origin)
        rel = o - s.center
        b = d @ rel
        c = rel @ rel - s.radius ** 2
        disc = b * b - c
        hit = disc >= 0
        r = np.sqrt(np.maximum(disc, 0.0))
        t = np.where(s.facing == "in", -b - r, -b + r)
        t = np.where(hit, t, -b)
        x = rel + d * t[:, None]
        x = x / np.maximum(np.linalg.norm(x, axis=1, keepdims=True), 1e-300) * s.radius
        return s.center + x

    def focus_points(self, pose, k, depths, n: int = 17) -> np.ndarray:
        """(n*n, D, 3) the points of the same rays as ``crossings`` at plane depths ``depths``
        behind a planar rig's plane (the kernels' ``focus_t``: the ray's crossing of the plane
        ``depth`` behind the rig, either side of the eye)."""
        s = self.surface
        px, py = self._pixels(k, n)
        d = np.stack([(px - k.cx) / k.fx, -(py - k.cy) / k.fy, -np.ones_like(px)], -1).reshape(-1, 3) @ pose.rotation.T
        d = d / np.linalg.norm(d, axis=1, keepdims=True)
        o = np.asarray(pose.position, np.float64)
        den = d @ s.normal
        ok = np.abs(den) > 1e-9
        out = np.empty((len(d), len(depths), 3))
        for j, z in enumerate(depths):
            t = np.where(ok, -((o - (s.origin - s.normal * float(z))) @ s.normal) / np.where(ok, den, 1.0), 0.0)
            out[:, j] = o + d * t[:, None]
        return out

    def in_image(self, p: np.ndarray) -> np.ndarray:
        """(P, C) whether each point of ``p`` (P, 3) lies in each camera's image (the kernels'
        ``in_image``: in front, within the image edges)."""
        if self._parallel:  # one orientation, one lens, centres at one depth: a box of centres
            fx, fy, cx, cy, w, h = self._k[0]
            pc = p @ self._rot[0]
            z = self._pos_cam[0, 2] - pc[:, 2]
            zz = np.where(z > 1e-20, z, np.nan)[:, None]
            a, b = self._pos_cam[None, :, 0], self._pos_cam[None, :, 1]
            x, y = pc[:, 0:1], pc[:, 1:2]
            # u = fx (x - a) / z + cx in [0, w], v = cy - fy (y - b) / z in [0, h]
            return ((a >= x - (w - cx) * zz / fx) & (a <= x + cx * zz / fx)
                    & (b >= y - cy * zz / fy) & (b <= y + (h - cy) * zz / fy))
        if self._one_rot:  # one orientation: a single rotation of the points
            q = (p @ self._rot[0])[:, None, :] - self._pos_cam[None]
        else:
            q = np.matmul(p[None], self._rot).transpose(1, 0, 2) - self._pos_cam[None]
        z = -q[..., 2]
        fx, fy, cx, cy, w, h = self._k.T
        with np.errstate(divide="ignore", invalid="ignore"):
            inv = np.where(z > 1e-20, 1.0 / z, np.nan)
            u = fx * q[..., 0] * inv + cx
            ok = (u >= 0) & (u <= w)
            v = cy - fy * q[..., 1] * inv
            ok &= (v >= 0) & (v <= h)
        return ok

    def _sees(self, p: np.ndarray, cams: np.ndarray) -> np.ndarray:
        """(P,) whether point ``p[i]`` lies in camera ``cams[i]``'s image (``in_image``'s test)."""
        q = np.einsum("pi,pij->pj", p, self._rot[cams]) - self._pos_cam[cams]
        z = -q[:, 2]
        fx, fy, cx, cy, w, h = self._k[cams].T
        with np.errstate(divide="ignore", invalid="ignore"):
            inv = np.where(z > 1e-20, 1.0 / z, np.nan)
            u = fx * q[:, 0] * inv + cx
            v = cy - fy * q[:, 1] * inv
        return (u >= 0) & (u <= w) & (v >= 0) & (v <= h)

    def _search_cameras(self, pose, p: np.ndarray, pad: np.ndarray, margin: float, take: np.ndarray) -> None:
        """Mark in ``take`` the depth search's extra cameras of rays (``needed``): ``p``
        (rays, D, 3) their bracket's samples, near to far; ``pad`` (rays,)."""
        o = np.asarray(pose.position, np.float64)
        t_lo = np.linalg.norm(p[:, 0] - o, axis=1)
        t_hi = np.linalg.norm(p[:, -1] - o, axis=1)
        ok = (t_lo > 0) & (t_hi > 0)
        tm = np.where(ok, 2.0 / (1.0 / np.maximum(t_lo, 1e-300) + 1.0 / np.maximum(t_hi, 1e-300)), 0.0)
        frac = np.where(ok, tm / np.maximum(t_hi, 1e-300), 0.5)
        pm = o + (p[:, -1] - o) * frac[:, None]
        s = self.surface
        xm = pm - np.outer((pm - s.origin) @ s.normal, s.normal)  # the foot on the rig plane
        dm = self._distances(xm)  # (rays, C)
        nm = np.argmin(dm, axis=1)
        nd = len(p[0])
        own = self._sees(p.reshape(-1, 3), np.repeat(nm, nd)).reshape(len(p), nd).any(axis=1)
        first = dm[np.arange(len(p)), nm]
        take |= (own[:, None] & (dm <= (first + margin + pad)[:, None])).any(axis=0)
        r = np.flatnonzero(~own)  # rays whose camera nearest the foot sees none of the bracket
        if len(r):
            seen = self.in_image(p[r].reshape(-1, 3)).reshape(len(r), nd, -1).any(axis=1)
            d = np.where(seen, dm[r], np.inf)
            first = d.min(axis=1, keepdims=True)
            take |= (seen & (d <= first + margin + pad[r, None])).any(axis=0)

    def needed(self, pose, k, radius: float, n: int = 17, depths=None, margin: float = 0.0,
               search: bool = False) -> list[int]:
        """Groups whose cameras a view's rays can reach. Sorted group indices of:

        - the cameras within ``radius`` (world units on the surface: the aperture plus the
          fallback reach) of where a ray crosses the surface, padded by half the gap between
          neighbouring sampled rays, and the camera nearest each crossing;
        - with ``depths`` (planar rigs: plane depths behind the rig where the rays' focus
          points can lie: the focus plane, or samples of the depth search's bracket), the
          blend's fallback: for each ray and depth, the camera nearest the crossing that has
          the focus point in its image (where no aperture camera has, the kernels draw from
          it, however far), and the cameras with it in their image up to ``margin`` farther
          (the next ones, should the nearest be occluded), padded as above;
        - with ``search`` (``depths`` samples of the depth search's bracket, near to far), for
          the rays whose bracket leaves the view of the camera nearest their crossing (where
          the depth search looks further, kernels/search.py ``focus_depth``), the search's
          extra cameras: those nearest the foot on the rig plane of the bracket's middle that
          have part of the bracket in their image, the nearest and those up to ``margin``
          farther; and the same for the rays that cross the surface more than a spacing off
          the rig (their search has few cameras and looks further behind a depth edge).
          (Inside the rig the search also looks further behind a depth edge its nearest
          cameras see: that depends on the depth, not the view, and is not selected for; such
          a pixel's search reads the decoded cameras nearest there.)"""
        x = self.crossings(pose, k, n)
        grid = x.reshape(n, n, 3)
        gap = np.zeros((n, n))
        gx = np.linalg.norm(np.diff(grid, axis=1), axis=2)
        gy = np.linalg.norm(np.diff(grid, axis=0), axis=2)
        gap[:, :-1] = np.maximum(gap[:, :-1], gx)
        gap[:, 1:] = np.maximum(gap[:, 1:], gx)
        gap[:-1, :] = np.maximum(gap[:-1, :], gy)
        gap[1:, :] = np.maximum(gap[1:, :], gy)
        pad = 0.5 * gap.reshape(-1)
        reach = radius + pad
        take = np.zeros(len(self.points), bool)
        dist = self._distances(x)  # (rays, C)
        take |= (dist <= reach[:, None]).any(axis=0)
        near = np.argmin(dist, axis=1)
        take[near] = True
        if depths is not None and len(depths) and self.surface.kind == "plane":
            p = self.focus_points(pose, k, depths, n)  # (rays, D, 3)
            rays = np.repeat(np.arange(len(x)), len(depths))
            # where the camera nearest the crossing has the point in its image, it is the blend's
            # fallback (or the aperture's cameras are there): those points are covered already
            own = self._sees(p.reshape(-1, 3), near[rays]).reshape(len(x), len(depths))
            r_f, d_f = np.nonzero(~own)
            if len(r_f):
                seen = self.in_image(p[r_f, d_f])  # (F, C)
                d = np.where(seen, dist[r_f], np.inf)
                first = d.min(axis=1, keepdims=True)
                take |= (seen & (d <= first + margin + pad[r_f, None])).any(axis=0)
            if search and len(depths) > 1:
                # rays that leave the nearest camera's view in the bracket, and rays crossing off
                # the rig, where the search has few cameras and looks further at a depth edge
                off = dist[np.arange(len(x)), near] > self.spacing
                r = np.flatnonzero(~(own[:, 0] & own[:, -1]) | off)
                if len(r):
                    self._search_cameras(pose, p[r], pad[r], margin, take)
        return sorted({int(q) for q in self.group_of[take]})

    def view_point(self, pose) -> np.ndarray:
        """The surface point the view's centre ray crosses (what eviction measures from)."""
        d = pose.forward
        return self._cross(np.asarray(pose.position, np.float64), d[None] / np.linalg.norm(d))[0]
