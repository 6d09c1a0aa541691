"""Extension of uncovered pixels (coverage 0: no capture camera saw the point), for every
kernel family: each such pixel takes the colour of a nearby covered pixel, the far side
first, since what no camera saw next to a surface is mostly a disocclusion of background.

Passes over the finished frame: ``nearest_covered`` finds, for every pixel, the nearest
source pixel (covered) to its left, right, above and below (a thread per row, then a thread
per column); ``extend`` picks among those four, per uncovered pixel, the one with the
largest depth among the candidates no further than ``REACH`` times the nearest one's
distance plus ``SLACK`` pixels (ties: the nearer, then left, right, up, down). A pixel
whose row and column hold no covered pixel is filled by a second round that takes the
first round's pixels as sources (after it, every row and column with a covered pixel is
full, so two rounds fill the frame); there a source's distance counts its own way back to
its covered pixel (``gap``), so such a corner takes the nearer covered pixel's colour
rather than a long stretch that ran past it, as a clamped texture lookup would. Coverage and depth of the filled pixels stay 0. The
NumPy twin is ``lfplay.reference.fill.extend``.
"""

import warp as wp

wp.set_module_options({"enable_backward": False})

REACH = 2.0
SLACK = 2.0
_REACH = wp.constant(REACH)
_SLACK = wp.constant(SLACK)


@wp.func
def scan(src: wp.array2d(dtype=float), near: wp.array3d(dtype=int), q: int, columns: int, backwards: int):
    """Walk row q (or column q) forwards or backwards, writing into near's slot for that
    direction the position of the last source pixel passed (-1: none yet)."""
    n = wp.where(columns == 1, src.shape[0], src.shape[1])
    slot = 2 * columns + backwards
    last = int(-1)
    for m in range(n):
        p = wp.where(backwards == 1, n - 1 - m, m)
        i = wp.where(columns == 1, p, q)
        j = wp.where(columns == 1, q, p)
        near[i, j, slot] = last
        if src[i, j] > 0.0:
            last = p


@wp.kernel
def nearest_covered(
    src: wp.array2d(dtype=float),
    columns: int,
    # outputs
    near: wp.array3d(dtype=int),
):
    """Thread q: row q, near[i, j, 0/1] = column of the nearest source pixel (src > 0) left /
    right of (i, j) in its row (-1: none); with ``columns``, column q, near[i, j, 2/3] = the
    row of the nearest above / below."""
    q = wp.tid()
    scan(src, near, q, columns, 0)
    scan(src, near, q, columns, 1)


@wp.kernel
def extend(
    src: wp.array2d(dtype=float),
    depth: wp.array2d(dtype=float),
    near: wp.array3d(dtype=int),
    gap: wp.array2d(dtype=float),
    # outputs
    rgb: wp.array2d(dtype=wp.vec3),
    src_next: wp.array2d(dtype=float),
    gap_next: wp.array2d(dtype=float),
):
    """rgb of each non-source pixel from one of its four nearest sources (module docstring),
    a source's distance being its own plus its ``gap`` (0 for covered pixels); src_next = 1
    where the pixel is a source or was filled (the next round's sources), gap_next its gap."""
    i, j = wp.tid()
    src_next[i, j] = wp.where(src[i, j] > 0.0, 1.0, 0.0)
    gap_next[i, j] = gap[i, j]
    if src[i, j] > 0.0:
        return
    dist = wp.vec4(0.0)
    si = wp.vec4i(0)
    sj = wp.vec4i(0)
    dmin = float(3.0e38)
    for q in range(4):
        n = near[i, j, q]
        dist[q] = 3.0e38
        if n >= 0:
            if q < 2:
                si[q] = i
                sj[q] = n
                dist[q] = float(wp.abs(n - j))
            else:
                si[q] = n
                sj[q] = j
                dist[q] = float(wp.abs(n - i))
            dist[q] += gap[si[q], sj[q]]
            dmin = wp.min(dmin, dist[q])
    if dmin >= 3.0e38:
        return
    best = int(-1)
    best_z = float(-1.0)
    lim = _REACH * dmin + _SLACK
    for q in range(4):
        if dist[q] <= lim:
            z = depth[si[q], sj[q]]
            if best < 0 or z > best_z or (z == best_z and dist[q] < dist[best]):
                best = q
                best_z = z
    rgb[i, j] = rgb[si[best], sj[best]]
    src_next[i, j] = 1.0
    gap_next[i, j] = dist[best]
