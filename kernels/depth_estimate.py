"""Plane-sweep matching cost for depth estimation (``lfplay.depth.estimate``).

One launch fills a cost volume (D, H, W) for one reference camera: for each fronto-parallel
plane d of the reference (z-depth ``1 / inv_z[d]``; ``band_cost``: each pixel's own planes
``1 / inv_z[d, i, j]``, the refinement around a coarser estimate), each reference pixel's point on the
plane is projected into every neighbour, the neighbour's colour and gradient are sampled
bilinearly, and the per-neighbour cost is the truncated colour + gradient difference
(Hosni et al. 2011). The neighbours' costs are combined robustly: the mean of the ``keep``
smallest, so that the neighbours that see an occluder instead do not count.
"""

import warp as wp

MAX_NEIGHBOURS = 16
vec16 = wp.types.vector(length=MAX_NEIGHBOURS, dtype=wp.float32)

wp.set_module_options({"enable_backward": False})  # forward only: no adjoint code to compile


@wp.func
def sample3(img: wp.array3d(dtype=wp.vec3), n: int, u: float, v: float) -> wp.vec3:
    """Bilinear sample of image n at continuous pixel coordinates (pixel j's centre at j + 0.5), clamped."""
    h = img.shape[1]
    w = img.shape[2]
    x = wp.clamp(u - 0.5, 0.0, float(w - 1))
    y = wp.clamp(v - 0.5, 0.0, float(h - 1))
    x0 = wp.min(int(x), w - 2)
    y0 = wp.min(int(y), h - 2)
    x0 = wp.max(x0, 0)
    y0 = wp.max(y0, 0)
    fx = x - float(x0)
    fy = y - float(y0)
    x1 = wp.min(x0 + 1, w - 1)
    y1 = wp.min(y0 + 1, h - 1)
    a = img[n, y0, x0] * (1.0 - fx) + img[n, y0, x1] * fx
    b = img[n, y1, x0] * (1.0 - fx) + img[n, y1, x1] * fx
    return a * (1.0 - fy) + b * fy


@wp.func
def plane_cost(
    ref: wp.array3d(dtype=wp.vec3),
    ref_g: wp.array3d(dtype=wp.vec3),
    nb: wp.array3d(dtype=wp.vec3),
    nb_g: wp.array3d(dtype=wp.vec3),
    ref_k: wp.vec4,
    nb_k: wp.array(dtype=wp.vec4),
    nb_rot: wp.array(dtype=wp.mat33),
    nb_t: wp.array(dtype=wp.vec3),
    n_nb: int,
    keep: int,
    tau_c: float,
    tau_g: float,
    alpha: float,
    i: int,
    j: int,
    z: float,
) -> float:
    """Reference pixel (i, j)'s cost on the plane at z-depth ``z``: the mean of the ``keep``
    smallest truncated colour + gradient differences over the neighbours that see the point."""
    p = wp.vec3((float(j) + 0.5 - ref_k[2]) / ref_k[0] * z, -(float(i) + 0.5 - ref_k[3]) / ref_k[1] * z, -z)
    c0 = ref[0, i, j]
    g0 = ref_g[0, i, j]
    cs = vec16()
    nv = int(0)
    hn = float(nb.shape[1])
    wn = float(nb.shape[2])
    for n in range(n_nb):
        q = nb_rot[n] * p + nb_t[n]
        zq = -q[2]
        if zq > 1.0e-9:
            k = nb_k[n]
            u = k[0] * q[0] / zq + k[2]
            v = k[3] - k[1] * q[1] / zq
            if u >= 0.0 and v >= 0.0 and u <= wn and v <= hn:
                c1 = sample3(nb, n, u, v)
                g1 = sample3(nb_g, n, u, v)
                dc = (wp.abs(c1[0] - c0[0]) + wp.abs(c1[1] - c0[1]) + wp.abs(c1[2] - c0[2])) / 3.0
                dg = wp.abs(g1[0] - g0[0]) + wp.abs(g1[1] - g0[1])
                cs[nv] = (1.0 - alpha) * wp.min(dc, tau_c) + alpha * wp.min(dg, tau_g)
                nv += 1
    if nv == 0:
        return (1.0 - alpha) * tau_c + alpha * tau_g
    m = wp.min(keep, nv)
    total = float(0.0)
    for r in range(m):  # the m smallest, by repeated selection (n_nb <= 16)
        best = float(1.0e30)
        bi = int(0)
        for n in range(nv):
            if cs[n] < best:
                best = cs[n]
                bi = n
        total += best
        cs[bi] = 1.0e30
    return total / float(m)


@wp.kernel
def sweep_cost(
    ref: wp.array3d(dtype=wp.vec3),  # (1, H, W): r, g, b of the reference
    ref_g: wp.array3d(dtype=wp.vec3),  # (1, H, W): gx, gy, 0 of the reference's grey image
    nb: wp.array3d(dtype=wp.vec3),  # (K, Hn, Wn) neighbours' colour
    nb_g: wp.array3d(dtype=wp.vec3),  # (K, Hn, Wn) neighbours' gradients
    ref_k: wp.vec4,  # fx, fy, cx, cy of the reference
    nb_k: wp.array(dtype=wp.vec4),
    nb_rot: wp.array(dtype=wp.mat33),  # neighbour-from-reference rotation
    nb_t: wp.array(dtype=wp.vec3),  # neighbour-from-reference translation
    inv_z: wp.array(dtype=float),  # (D,) plane inverse depths
    n_nb: int,
    keep: int,
    tau_c: float,
    tau_g: float,
    alpha: float,
    row0: int,
    cost: wp.array3d(dtype=float),  # (D, H, W)
):
    """The full sweep: every pixel on the same D planes."""
    d, ii, j = wp.tid()
    i = ii + row0
    cost[d, i, j] = plane_cost(ref, ref_g, nb, nb_g, ref_k, nb_k, nb_rot, nb_t, n_nb, keep, tau_c, tau_g, alpha,
                               i, j, 1.0 / inv_z[d])


@wp.kernel
def band_cost(
    ref: wp.array3d(dtype=wp.vec3),
    ref_g: wp.array3d(dtype=wp.vec3),
    nb: wp.array3d(dtype=wp.vec3),
    nb_g: wp.array3d(dtype=wp.vec3),
    ref_k: wp.vec4,
    nb_k: wp.array(dtype=wp.vec4),
    nb_rot: wp.array(dtype=wp.mat33),
    nb_t: wp.array(dtype=wp.vec3),
    inv_z: wp.array3d(dtype=float),  # (P, H, W): each pixel's own plane inverse depths
    n_nb: int,
    keep: int,
    tau_c: float,
    tau_g: float,
    alpha: float,
    row0: int,
    cost: wp.array3d(dtype=float),  # (P, H, W)
):
    """The refinement: P planes per pixel, each pixel's own (a band around a coarser estimate)."""
    d, ii, j = wp.tid()
    i = ii + row0
    cost[d, i, j] = plane_cost(ref, ref_g, nb, nb_g, ref_k, nb_k, nb_rot, nb_t, n_nb, keep, tau_c, tau_g, alpha,
                               i, j, 1.0 / inv_z[d, i, j])


# ---------------------------------------------------------------- guided filter (He et al.)
# The guided filter in four passes, two running means each (clipped windows, one thread per
# row or column); the per-pixel steps (p g; a and b; a g + b) where a pass reads or writes.
@wp.func
def window_count(k: int, r: int, n: int) -> float:
    """Texels in the window [k - r, k + r] clipped to [0, n - 1]."""
    return float(wp.min(k + r, n - 1) - wp.max(k - r, 0) + 1)


@wp.func
def first_sums(x: wp.array3d(dtype=float), y: wp.array3d(dtype=float), d: int, k: int, r: int,
               rows: int) -> tuple[float, float]:
    """The sums of x and y over the first window [0, r] of row k (``rows`` 1) or of column k
    (``rows`` 0), clipped to it: where ``slide_rows`` / ``slide_cols`` start."""
    n = wp.where(rows != 0, x.shape[2], x.shape[1])
    sx = float(0.0)
    sy = float(0.0)
    for q in range(wp.min(r, n - 1) + 1):
        i = wp.where(rows != 0, k, q)
        j = wp.where(rows != 0, q, k)
        sx += x[d, i, j]
        sy += y[d, i, j]
    return sx, sy


@wp.func
def slide_rows(x: wp.array3d(dtype=float), y: wp.array3d(dtype=float), d: int, i: int, j: int, r: int, sx: float,
               sy: float) -> tuple[float, float]:
    """The running sums sx, sy of row i of x and y over [j - r, j + r] (clipped to the row)
    moved on to j + 1: the texel entering added, the one leaving taken off."""
    w = x.shape[2]
    jn = j + r + 1
    jo = j - r
    xn = float(0.0)
    yn = float(0.0)
    if jn < w:
        xn = x[d, i, jn]
        yn = y[d, i, jn]
    xo = float(0.0)
    yo = float(0.0)
    if jo >= 0:
        xo = x[d, i, jo]
        yo = y[d, i, jo]
    sx = wp.where(jn < w, sx + xn, sx)
    sy = wp.where(jn < w, sy + yn, sy)
    sx = wp.where(jo >= 0, sx - xo, sx)
    sy = wp.where(jo >= 0, sy - yo, sy)
    return sx, sy


@wp.func
def slide_cols(x: wp.array3d(dtype=float), y: wp.array3d(dtype=float), d: int, i: int, j: int, r: int, sx: float,
               sy: float) -> tuple[float, float]:
    """``slide_rows`` down column j: the sums over [i - r, i + r] moved on to i + 1."""
    h = x.shape[1]
    inb = i + r + 1 < h
    outb = i - r >= 0
    xn = float(0.0)
    yn = float(0.0)
    if inb:
        xn = x[d, i + r + 1, j]
        yn = y[d, i + r + 1, j]
    xo = float(0.0)
    yo = float(0.0)
    if outb:
        xo = x[d, i - r, j]
        yo = y[d, i - r, j]
    sx = wp.where(inb, sx + xn, sx)
    sy = wp.where(inb, sy + yn, sy)
    sx = wp.where(outb, sx - xo, sx)
    sy = wp.where(outb, sy - yo, sy)
    return sx, sy


@wp.kernel
def box_rows_pg(p: wp.array3d(dtype=float), g: wp.array2d(dtype=float), r: int, mp: wp.array3d(dtype=float),
                mpg: wp.array3d(dtype=float)):
    """Row means over [j - r, j + r] of p and of p * g (the guide), one thread per row."""
    d, i = wp.tid()
    w = p.shape[2]
    acc = float(0.0)
    acg = float(0.0)
    for j in range(wp.min(r, w - 1) + 1):
        x = p[d, i, j]
        xg = x * g[i, j]
        acc += x
        acg += xg
    for j in range(w):
        cnt = window_count(j, r, w)
        mp[d, i, j] = acc / cnt
        mpg[d, i, j] = acg / cnt
        jn = j + r + 1
        jo = j - r
        xn = float(0.0)
        xgn = float(0.0)
        if jn < w:
            xn = p[d, i, jn]
            xgn = xn * g[i, jn]
        xo = float(0.0)
        xgo = float(0.0)
        if jo >= 0:
            xo = p[d, i, jo]
            xgo = xo * g[i, jo]
        acc = wp.where(jn < w, acc + xn, acc)
        acg = wp.where(jn < w, acg + xgn, acg)
        acc = wp.where(jo >= 0, acc - xo, acc)
        acg = wp.where(jo >= 0, acg - xgo, acg)


@wp.kernel
def box_cols_ab(tp: wp.array3d(dtype=float), tpg: wp.array3d(dtype=float), mg: wp.array2d(dtype=float),
                vg: wp.array2d(dtype=float), eps: float, r: int, a: wp.array3d(dtype=float),
                b: wp.array3d(dtype=float)):
    """Column means of the row means ``tp`` / ``tpg`` (mean p, mean p g), then the guided
    filter's a = cov / (var + eps) and b = mean p - a mean g per pixel; one thread per column."""
    d, j = wp.tid()
    h = tp.shape[1]
    acc, acg = first_sums(tp, tpg, d, j, r, 0)
    for i in range(h):
        cnt = window_count(i, r, h)
        m = acc / cnt
        mpg = acg / cnt
        cov = mpg - mg[i, j] * m
        aa = cov / (vg[i, j] + eps)
        a[d, i, j] = aa
        b[d, i, j] = m - aa * mg[i, j]
        acc, acg = slide_cols(tp, tpg, d, i, j, r, acc, acg)


@wp.kernel
def box_rows_2(a: wp.array3d(dtype=float), b: wp.array3d(dtype=float), r: int, ma: wp.array3d(dtype=float),
               mb: wp.array3d(dtype=float)):
    """Row means over [j - r, j + r] of a and b, one thread per row."""
    d, i = wp.tid()
    w = a.shape[2]
    acc, acb = first_sums(a, b, d, i, r, 1)
    for j in range(w):
        cnt = window_count(j, r, w)
        ma[d, i, j] = acc / cnt
        mb[d, i, j] = acb / cnt
        acc, acb = slide_rows(a, b, d, i, j, r, acc, acb)


@wp.kernel
def box_cols_out(ta: wp.array3d(dtype=float), tb: wp.array3d(dtype=float), g: wp.array2d(dtype=float), r: int,
                 out: wp.array3d(dtype=float)):
    """Column means of the row means ``ta`` / ``tb``, then the filtered output mean a * g + mean b."""
    d, j = wp.tid()
    h = ta.shape[1]
    acc, acb = first_sums(ta, tb, d, j, r, 0)
    for i in range(h):
        cnt = window_count(i, r, h)
        out[d, i, j] = (acc / cnt) * g[i, j] + acb / cnt
        acc, acb = slide_cols(ta, tb, d, i, j, r, acc, acb)


# ------------------------------------------------------------- depth carried to another camera
@wp.kernel
def splat_inverse_depth(
    inv: wp.array2d(dtype=float),  # (H, W) the source camera's inverse depth
    src_k: wp.vec4,  # fx, fy, cx, cy of the source
    dst_k: wp.vec4,
    rot: wp.mat33,  # destination-from-source rotation
    t: wp.vec3,  # destination-from-source translation
    out: wp.array2d(dtype=float),  # (Hd, Wd) zeros in: the largest inverse depth landing in each pixel out
):
    """Forward-project each source pixel's point into the destination; the nearest point per
    destination pixel wins (an atomic max of inverse depth: a z-buffer)."""
    i, j = wp.tid()
    z = 1.0 / inv[i, j]
    p = wp.vec3((float(j) + 0.5 - src_k[2]) / src_k[0] * z, -(float(i) + 0.5 - src_k[3]) / src_k[1] * z, -z)
    q = rot * p + t
    zq = -q[2]
    if zq > 1.0e-9:
        u = wp.floor(dst_k[0] * q[0] / zq + dst_k[2])
        v = wp.floor(dst_k[3] - dst_k[1] * q[1] / zq)
        if u >= 0.0 and v >= 0.0 and u < float(out.shape[1]) and v < float(out.shape[0]):
            wp.atomic_max(out, int(v), int(u), 1.0 / zq)


# ------------------------------------------------------------------ picking: winner, median


@wp.kernel
def winner_band(
    cost: wp.array3d(dtype=float),  # (P, H, W) filtered cost
    inv_z: wp.array3d(dtype=float),  # (P, H, W) each pixel's planes, ascending
    out: wp.array2d(dtype=float),  # (H, W) inverse depth
):
    """Per pixel the plane of least cost (the first on a tie), moved by a parabola through its
    two neighbours' costs (at most half a plane) where those planes are evenly spaced about it
    (within a band; not across the gap between an edge pixel's two bands)."""
    i, j = wp.tid()
    n = cost.shape[0]
    d = int(0)
    best = cost[0, i, j]
    for k in range(1, n):
        if cost[k, i, j] < best:
            best = cost[k, i, j]
            d = k
    z0 = inv_z[d, i, j]
    if n < 3 or d == 0 or d == n - 1:
        out[i, j] = z0
        return
    cm = cost[d - 1, i, j]
    cp = cost[d + 1, i, j]
    den = cm - 2.0 * best + cp
    off = float(0.0)
    if den > 1.0e-12:
        off = wp.clamp(0.5 * (cm - cp) / den, -0.5, 0.5)
    sm = z0 - inv_z[d - 1, i, j]
    sp = inv_z[d + 1, i, j] - z0
    if sp > 0.0 and wp.abs(sp - sm) <= 1.0e-3 * sp:
        out[i, j] = z0 + off * sp
    else:
        out[i, j] = z0


@wp.func
def _order(a: float, b: float) -> tuple[float, float]:
    """(min, max) of a and b: one pair of the median's network."""
    return wp.min(a, b), wp.max(a, b)


@wp.kernel
def median3x3(src: wp.array2d(dtype=float), lo: float, hi: float, out: wp.array2d(dtype=float)):
    """The median of each pixel's 3x3 neighbourhood (edge pixels repeated at the borders),
    clipped to [lo, hi]."""
    i, j = wp.tid()
    h = src.shape[0]
    w = src.shape[1]
    im = wp.max(i - 1, 0)
    ip = wp.min(i + 1, h - 1)
    jm = wp.max(j - 1, 0)
    jp = wp.min(j + 1, w - 1)
    v0 = src[im, jm]
    v1 = src[im, j]
    v2 = src[im, jp]
    v3 = src[i, jm]
    v4 = src[i, j]
    v5 = src[i, jp]
    v6 = src[ip, jm]
    v7 = src[ip, j]
    v8 = src[ip, jp]
    # the median of nine by a fixed network of min / max pairs (Paeth): no data-dependent
    # branches or indexing; each pair (a, b) becomes (min, max)
    v1, v2 = _order(v1, v2)
    v4, v5 = _order(v4, v5)
    v7, v8 = _order(v7, v8)
    v0, v1 = _order(v0, v1)
    v3, v4 = _order(v3, v4)
    v6, v7 = _order(v6, v7)
    v1, v2 = _order(v1, v2)
    v4, v5 = _order(v4, v5)
    v7, v8 = _order(v7, v8)
    v3 = wp.max(v0, v3)  # (v0, v3): only the larger is needed below
    v5 = wp.min(v5, v8)  # (v5, v8): only the smaller
    v4, v7 = _order(v4, v7)
    v6 = wp.max(v3, v6)  # (v3, v6): the larger
    v4 = wp.max(v1, v4)  # (v1, v4): the larger
    v2 = wp.min(v2, v5)  # (v2, v5): the smaller
    v4 = wp.min(v4, v7)  # (v4, v7): the smaller
    v4, v2 = _order(v4, v2)
    v4 = wp.max(v6, v4)  # (v6, v4): the larger
    v4 = wp.min(v4, v2)  # (v4, v2): the smaller, the median
    out[i, j] = wp.clamp(v4, lo, hi)
