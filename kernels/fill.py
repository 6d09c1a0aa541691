"""Extension of uncovered pixels (coverage 0: no capture camera saw the point), for every
kernel family: each such pixel takes the colour of a nearby covered pixel, the far side
first, since what no camera saw next to a surface is mostly a disocclusion of background.

Passes over the finished frame: ``nearest_covered`` finds, for every pixel, the nearest
source pixel (covered) to its left, right, above and below (a thread per row, a thread per
block of adjacent columns; only where there are pixels to fill); ``extend`` picks among
those four, per uncovered pixel, the one with the largest depth among the candidates no
further than ``REACH`` times the nearest one's distance plus ``SLACK`` pixels (ties: the
nearer, then left, right, up, down). A pixel whose row and column hold no covered pixel is
filled by a second round that takes the first round's pixels as sources (after it, every row
and column with a covered pixel is full, so two rounds fill the frame); there a source's
distance counts its own way back to its covered pixel (``gap``), so such a corner takes the
nearer covered pixel's colour rather than a long stretch that ran past it, as a clamped
texture lookup would.

Then ``smooth`` (twice: along rows, then along columns) replaces each filled pixel by the
mean of the filled pixels within ``min(RADIUS, floor(SPREAD * gap))`` of it, ``gap`` being
its distance back to its covered source
(neighbours whose own gap exceeds its by more than ``SLACK`` left out: not a long stretch
that ran past it). A copied border texel carries its own texture and noise into every pixel
of its stretch (streaks), while what lies past it is unknown: further from the covered
pixels the fill keeps the local mean of the border rather than single texels (streaks are
worse than a smooth guess). Only filled pixels are
averaged, so a disocclusion keeps its far-side colour; pixels nearer than 1 / SPREAD to
their source stay as copied. Coverage and depth of the filled pixels stay 0 ("filled, no
camera saw it"). ``extend`` and ``smooth`` run a thread per pixel to fill (a list of them),
not per pixel of their box (a frame has few pixels to fill). The NumPy twin is ``lfplay.reference.fill.extend``.
"""

import warp as wp

wp.set_module_options({"enable_backward": False})

REACH = 2.0
SLACK = 2.0
SPREAD = 0.5
RADIUS = 4
_REACH = wp.constant(REACH)
_SLACK = wp.constant(SLACK)
_SPREAD = wp.constant(SPREAD)
_RADIUS = wp.constant(RADIUS)


@wp.func
def scan_row(src: wp.array2d(dtype=float), near: wp.array3d(dtype=int), i: int, backwards: int, lo: int, hi: int):
    """Into near's slot for one direction along row i, at columns lo to hi - 1 (where the
    pixels to fill are): the column of the nearest source pixel before it in that direction
    (-1: none). The walk starts at the nearest source outside [lo, hi) on the near side, not at
    the row's end: the same entries at a fraction of the reads."""
    last = int(-1)
    if backwards == 0:
        p = lo - 1
        while p >= 0 and last < 0:
            if src[i, p] > 0.0:
                last = p
            p -= 1
        for j in range(lo, hi):
            near[i, j, 0] = last
            if src[i, j] > 0.0:
                last = j
    else:
        p = hi
        while p < src.shape[1] and last < 0:
            if src[i, p] > 0.0:
                last = p
            p += 1
        for m in range(hi - lo):
            j = hi - 1 - m
            near[i, j, 1] = last
            if src[i, j] > 0.0:
                last = j


@wp.kernel
def nearest_covered(
    src: wp.array2d(dtype=float),
    rows: wp.array(dtype=int),
    q0: int,
    lo: int,
    hi: int,
    # outputs
    near: wp.array3d(dtype=int),
):
    """Thread q: row i = rows[q0 + q], near[i, j, 0/1] = the column of the nearest source pixel
    (src > 0) left / right of (i, j) in its row (-1: none), written at columns lo to hi - 1.
    ``rows``: the rows that hold a non-source pixel; ``extend`` reads the entries of those
    alone, and they all lie in that box. (Columns: ``nearest_covered_columns``; rows and
    columns write apart: they may run at once.)"""
    i = rows[wp.tid() + q0]
    scan_row(src, near, i, 0, lo, hi)
    scan_row(src, near, i, 1, lo, hi)


# columns a thread of ``nearest_covered_columns`` walks side by side
COLUMN_BLOCK = 16
_block_i = wp.types.vector(length=COLUMN_BLOCK, dtype=wp.int32)


@wp.kernel
def nearest_covered_columns(
    src: wp.array2d(dtype=float),
    c0: int,
    c1: int,
    lo: int,
    hi: int,
    # outputs
    near: wp.array3d(dtype=int),
):
    """``nearest_covered``'s column scans (near[i, j, 2/3]: the row of the nearest source pixel
    above / below, -1: none) for the columns c0 to c1 - 1, written at rows lo to hi - 1. Thread
    t walks COLUMN_BLOCK adjacent columns at once, row by row: the reads and writes of a row
    are contiguous (a thread per column strides through memory). The same entries."""
    t = wp.tid()
    j0 = c0 + t * COLUMN_BLOCK
    nj = wp.min(COLUMN_BLOCK, c1 - j0)
    h = src.shape[0]
    last = _block_i()
    for m in range(COLUMN_BLOCK):
        last[m] = -1
    for i in range(hi):  # downwards
        for m in range(nj):
            j = j0 + m
            if i >= lo:
                near[i, j, 2] = last[m]
            if src[i, j] > 0.0:
                last[m] = i
    for m in range(COLUMN_BLOCK):
        last[m] = -1
    for ii in range(h - lo):  # upwards
        i = h - 1 - ii
        for m in range(nj):
            j = j0 + m
            if i < hi:
                near[i, j, 3] = last[m]
            if src[i, j] > 0.0:
                last[m] = i


@wp.kernel
def extend(
    src: wp.array2d(dtype=float),
    depth: wp.array2d(dtype=float),
    near: wp.array3d(dtype=int),
    gap: wp.array2d(dtype=float),
    todo: wp.array(dtype=int),
    q0: int,
    # outputs
    rgb: wp.array2d(dtype=wp.vec3),
    src_next: wp.array2d(dtype=float),
    gap_next: wp.array2d(dtype=float),
):
    """rgb of each pixel to fill (a non-source pixel) from one of its four nearest sources
    (module docstring), a source's distance being its own plus its ``gap`` (0 for covered
    pixels); there src_next = 1 (the next round's sources) and gap_next its gap. Thread q is
    the pixel of flat index todo[q0 + q] (this round's pixels to fill); src_next and gap_next
    come in as copies of src and gap (a pixel reads only sources, which no thread writes)."""
    p = todo[wp.tid() + q0]
    w = src.shape[1]
    i = p / w
    j = p - i * w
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


@wp.kernel
def smooth(
    cov: wp.array2d(dtype=float),
    gap: wp.array2d(dtype=float),
    src: wp.array2d(dtype=wp.vec3),
    columns: int,
    filled: wp.array(dtype=int),
    q0: int,
    # outputs
    rgb: wp.array2d(dtype=wp.vec3),
):
    """rgb of each filled pixel (thread q: flat index filled[q0 + q]; its gap: ``gap``) = the mean
    of the filled pixels of src (cov <= 0) within min(RADIUS, floor(SPREAD * gap)) of it along
    its row (or, with ``columns``, its column) whose gap is at most its own plus SLACK (not a
    long stretch that ran past it), summed in order from the first to the last; src's value
    where that radius is 0. Other pixels are not written: the row pass writes the filled
    pixels of a scratch frame, which the column pass alone reads (its taps are filled pixels)."""
    p = filled[wp.tid() + q0]
    w = src.shape[1]
    i = p / w
    j = p - i * w
    g = gap[i, j]
    r = wp.min(_RADIUS, int(wp.floor(_SPREAD * g)))
    if r <= 0:
        rgb[i, j] = src[i, j]
        return
    n = wp.where(columns == 1, src.shape[0], w)
    p0 = wp.where(columns == 1, i, j)
    lim = g + _SLACK
    acc = wp.vec3(0.0)
    cnt = float(0.0)
    lo = wp.max(-r, -p0)
    hi = wp.min(r, n - 1 - p0)
    if columns == 1:
        for t in range(lo, hi + 1):
            a = p0 + t
            if not (cov[a, j] > 0.0) and gap[a, j] <= lim:
                acc += src[a, j]
                cnt += 1.0
    else:
        for t in range(lo, hi + 1):
            b = p0 + t
            if not (cov[i, b] > 0.0) and gap[i, b] <= lim:
                acc += src[i, b]
                cnt += 1.0
    rgb[i, j] = acc / cnt
