/* The focus-plane run kernel's C twin (kernels/focus_fast.py: render_focus_fast) on float32
 * tiles, written as plain scalar C: rows over OpenMP threads, runs of `span` pixels; per run the
 * linear forms of its rays, the box of its rig crossings, the grid window walk, the listing
 * reach and the cameras' table rows; per pixel the listed blend (the squared test, the weight
 * ratio, the bilinear fetch), then the nearest listed camera that has the point in view (the
 * list extended to twice its reach the first time). The general kernel's cases (a run that
 * cannot list, a fallback the list cannot settle) are not in the twin: those pixels are left
 * black and counted (the return value), so a timing is read against the twin only where that
 * count is 0 or small. The compiler may fuse multiply-adds: results agree to rounding.
 *
 * rig (float[27]): n (3), u_axis (3), v_axis (3), grid_origin (2), cell, view_ok, view_x (3),
 *     view_y (3), view_ab (4), view_slope (4): the kernels' PlanarRig
 * gi (int[2]): gnx, gny; cell_start (gnx gny + 1), cell_items (C): the CSR cells
 * cams: C rows of pos (3), camera_from_world row-major (9), k (4), x (3) = 19 floats
 * view (float[16]): origin (3), world_from_camera row-major (9), k (4)
 * tiles: (C, h, w, 3) float32; out: (H, W, 3) float32
 */
#include <math.h>
#include <string.h>

#define FAST_LIST 48
#define GRAZING_EPS 1.0e-12f
#define FAR_DEPTH 1.0e30f
#define MIN_WEIGHT 0.05f
#define APERTURE2_SLACK 1.0e-4f
#define SPREAD_LO 0.03f  /* kernels/reliability.py SPREAD_LO */
#define SPREAD_HI 0.09f  /* kernels/reliability.py SPREAD_HI */

typedef struct { float x, y, z; } v3;
static inline v3 V(float x, float y, float z) { v3 r = {x, y, z}; return r; }
static inline v3 add(v3 a, v3 b) { return V(a.x + b.x, a.y + b.y, a.z + b.z); }
static inline v3 sub(v3 a, v3 b) { return V(a.x - b.x, a.y - b.y, a.z - b.z); }
static inline v3 mul(v3 a, float s) { return V(a.x * s, a.y * s, a.z * s); }
static inline float dot(v3 a, v3 b) { return a.x * b.x + a.y * b.y + a.z * b.z; }
static inline v3 mv(const float *m, v3 a) {
    return V(m[0] * a.x + m[1] * a.y + m[2] * a.z, m[3] * a.x + m[4] * a.y + m[5] * a.z, m[6] * a.x + m[7] * a.y + m[8] * a.z);
}
static inline v3 ld(const float *p) { return V(p[0], p[1], p[2]); }
static inline float minf(float a, float b) { return a < b ? a : b; }
static inline float maxf(float a, float b) { return a > b ? a : b; }
static inline int clampi(int x, int lo, int hi) { return x < lo ? lo : (x > hi ? hi : x); }

typedef struct {
    const float *rig; const int *gi; const int *cell_start; const int *cell_items; const float *cams;
    const float *tiles; int h, w;
} Rig;

static inline int cell_of(const Rig *R, float a, float g0, int gn) {
    float c = floorf((a - g0) / R->rig[11]);
    c = c < 0.0f ? 0.0f : (c > (float)(gn - 1) ? (float)(gn - 1) : c);
    return (int)c;
}

/* the window's cells: rows j0..j1 of columns i0..i1 */
static void window(const Rig *R, float mx, float my, float r, int *i0, int *i1, int *j0, int *j1) {
    const float *g = R->rig;
    *i0 = cell_of(R, mx - r, g[9], R->gi[0]);
    *i1 = cell_of(R, mx + r, g[9], R->gi[0]);
    *j0 = cell_of(R, my - r, g[10], R->gi[1]);
    *j1 = cell_of(R, my + r, g[10], R->gi[1]);
}

static inline int in_view(const Rig *R, v3 p) {
    const float *g = R->rig;
    if (g[12] == 0.0f) return 1;
    float z = -dot(p, ld(g));
    if (z <= 0.0f) return 0;
    float px = dot(p, ld(g + 13)), py = dot(p, ld(g + 16));
    const float *ab = g + 19, *sl = g + 23;
    float x0 = ab[0] - sl[0] * z, x1 = ab[1] + sl[1] * z, y0 = ab[2] - sl[2] * z, y1 = ab[3] + sl[3] * z;
    float ex = 1.0e-4f * (x1 - x0) + 1.0e-6f, ey = 1.0e-4f * (y1 - y0) + 1.0e-6f;
    return px >= x0 - ex && px <= x1 + ex && py >= y0 - ey && py <= y1 + ey;
}

static inline float box_gap2(const float *x, float lox, float loy, float hix, float hiy) {
    float ex = x[0] - minf(maxf(x[0], lox), hix), ey = x[1] - minf(maxf(x[1], loy), hiy);
    return ex * ex + ey * ey;
}

static inline float ratio_weight(float r, float s) {
    r = minf(maxf(r, 0.0f), 1.0f);
    if (s == 0.0f) return 1.0f;
    if (r <= 0.0f) return 0.0f;
    float wt;
    if (s == 4.0f) { float r2 = r * r; wt = r2 * r2; }
    else if (s == 2.0f) wt = r * r;
    else if (s == 1.0f) wt = r;
    else wt = expf(s * logf(r));
    return wt < MIN_WEIGHT ? 0.0f : wt;
}

static inline void texel_add(const float *t, int w, int y, int x, float wt, float *acc) {
    const float *q = t + ((long)y * w + x) * 3;
    acc[0] += q[0] * wt; acc[1] += q[1] * wt; acc[2] += q[2] * wt;
}

static void fetch_bilinear(const Rig *R, int c, float u, float v, float *out) {
    const float *t = R->tiles + (long)c * R->h * R->w * 3;
    float x = u - 0.5f, y = v - 0.5f, x0f = floorf(x), y0f = floorf(y), fx = x - x0f, fy = y - y0f;
    int x0 = clampi((int)x0f, 0, R->w - 1), y0 = clampi((int)y0f, 0, R->h - 1);
    int x1 = clampi((int)x0f + 1, 0, R->w - 1), y1 = clampi((int)y0f + 1, 0, R->h - 1);
    out[0] = out[1] = out[2] = 0.0f;
    texel_add(t, R->w, y0, x0, (1.0f - fx) * (1.0f - fy), out);
    texel_add(t, R->w, y0, x1, fx * (1.0f - fy), out);
    texel_add(t, R->w, y1, x0, (1.0f - fx) * fy, out);
    texel_add(t, R->w, y1, x1, fx * fy, out);
}

/* kernels/reliability.py: the focus-plane blend's reliability rule */
static inline float near_weight(float r) {
    float r2 = r < 0.0f ? 0.0f : (r > 1.0f ? 1.0f : r);
    r2 = r2 * r2; float r4 = r2 * r2, r8 = r4 * r4, r16 = r8 * r8;
    return r16 * r16;
}

/* spr: sum w|c|^2, sum v c (3), sum v, sum w d, sum v d */
static inline void spread_add(float *spr, const float *c, float wt, float r, float d) {
    float v = near_weight(r);
    spr[0] += (c[0] * c[0] + c[1] * c[1] + c[2] * c[2]) * wt;
    spr[1] += c[0] * v; spr[2] += c[1] * v; spr[3] += c[2] * v; spr[4] += v;
    spr[5] += wt * d; spr[6] += v * d;
}

static inline void spread_out(float *m, float wsum, const float *spr) {
    float sq = spr[0] / wsum, var3 = sq - (m[0] * m[0] + m[1] * m[1] + m[2] * m[2]);
    float dm = spr[5] / wsum, dn = spr[6] / maxf(spr[4], 1.0e-30f), em = dm * dm, en = dn * dn;
    if (!(var3 > 3.0f * SPREAD_LO * SPREAD_LO) || spr[4] <= 0.0f || em <= 0.0f) return;
    float x = (sqrtf(var3 / 3.0f) - SPREAD_LO) / (SPREAD_HI - SPREAD_LO);
    x = x < 0.0f ? 0.0f : (x > 1.0f ? 1.0f : x);
    float g = 1.0f - en / em;
    g = g < 0.0f ? 0.0f : (g > 1.0f ? 1.0f : g);
    float t = x * x * (3.0f - 2.0f * x) * g;
    for (int q = 0; q < 3; ++q) m[q] = m[q] + (spr[1 + q] / spr[4] - m[q]) * t;
}

/* fetch_inside: the footprint without clamping where it is inside, weighted by wt into acc */
static inline void fetch_inside_add(const Rig *R, int c, float u, float v, float wt, float *acc) {
    float x = u - 0.5f, y = v - 0.5f;
    if (x >= 0.0f && y >= 0.0f && x < (float)(R->w - 1) && y < (float)(R->h - 1)) {
        const float *t = R->tiles + (long)c * R->h * R->w * 3;
        int x0 = (int)x, y0 = (int)y;
        float fx = x - (float)x0, fy = y - (float)y0;
        const float *a0 = t + ((long)y0 * R->w + x0) * 3, *b0 = a0 + (long)R->w * 3;
        for (int q = 0; q < 3; ++q) {
            float a = a0[q] + (a0[q + 3] - a0[q]) * fx;
            float b = b0[q] + (b0[q + 3] - b0[q]) * fx;
            acc[q] += (a + (b - a) * fy) * wt;
        }
        return;
    }
    float cl[3];
    fetch_bilinear(R, c, u, v, cl);
    acc[0] += cl[0] * wt; acc[1] += cl[1] * wt; acc[2] += cl[2] * wt;
}

/* a camera's table row: plane coordinates, then U, V, Z at the run's first pixel and per column */
static void fast_row(const Rig *R, int c, v3 o, v3 da, v3 db, float nda, float ndb, float ff, float sgn, float *row) {
    const float *cm = R->cams + (long)c * 19;
    v3 rel = sub(o, ld(cm));
    const float *rot = cm + 3, *k = cm + 12;
    v3 a[2] = {add(mul(rel, nda), mul(da, ff)), add(mul(rel, ndb), mul(db, ff))};
    row[0] = cm[16]; row[1] = cm[17];
    for (int s = 0; s < 2; ++s) {
        v3 q = mv(rot, a[s]);
        float z = -q.z;
        row[2 + 3 * s] = (k[0] * q.x + k[2] * z) * sgn;
        row[3 + 3 * s] = (k[3] * z - k[1] * q.y) * sgn;
        row[4 + 3 * s] = z * sgn;
    }
}

/* append the window's cameras whose squared box distance is in (inner2, outer2]; -1 past FAST_LIST */
static int append(const Rig *R, int n, int *cam, float mx, float my, float r, float lox, float loy, float hix, float hiy,
                  float inner2, float outer2) {
    int i0, i1, j0, j1;
    window(R, mx, my, r, &i0, &i1, &j0, &j1);
    int gnx = R->gi[0];
    for (int gj = j0; gj <= j1; ++gj) {
        int e0 = R->cell_start[gj * gnx + i0], e1 = R->cell_start[gj * gnx + i1 + 1];
        for (int e = e0; e < e1; ++e) {
            int c = R->cell_items[e];
            float e2 = box_gap2(R->cams + (long)c * 19 + 16, lox, loy, hix, hiy);
            if (e2 > inner2 && e2 <= outer2 && n >= 0) {
                if (n < FAST_LIST) cam[n++] = c;
                else n = -1;
            }
        }
    }
    return n;
}

static float listing_reach(const Rig *R, float mx, float my, float r, float lox, float loy, float hix, float hiy,
                           float alpha, float s, float slack) {
    int i0, i1, j0, j1;
    window(R, mx, my, r, &i0, &i1, &j0, &j1);
    int gnx = R->gi[0];
    float dbound = 3.0e38f;
    for (int gj = j0; gj <= j1; ++gj) {
        int e0 = R->cell_start[gj * gnx + i0], e1 = R->cell_start[gj * gnx + i1 + 1];
        for (int e = e0; e < e1; ++e) {
            const float *x = R->cams + (long)R->cell_items[e] * 19 + 16;
            float fx = maxf(fabsf(x[0] - lox), fabsf(x[0] - hix)), fy = maxf(fabsf(x[1] - loy), fabsf(x[1] - hiy));
            dbound = minf(dbound, sqrtf(fx * fx + fy * fy));
        }
    }
    float reach = alpha;
    if (dbound < alpha && s > 0.0f) {
        float r_min = expf(logf(MIN_WEIGHT) / s) * (1.0f - 1.0e-4f);
        reach = minf(alpha, alpha - r_min * (alpha - dbound));
    }
    return reach * (1.0f + 1.0e-3f) + slack;
}

static inline void put(float *out, int W, int i, int j, float r, float g, float b) {
    float *p = out + ((long)i * W + j) * 3;
    p[0] = r; p[1] = g; p[2] = b;
}

long focus_plane(const float *rig, const int *gi, const int *cell_start, const int *cell_items, const float *cams,
                 const float *tiles, int h, int w, const float *view, float focus, float alpha, float s, int span, int H,
                 int W, float *out, int threads)
{
    Rig R = {rig, gi, cell_start, cell_items, cams, tiles, h, w};
    const v3 n = ld(rig), ua = ld(rig + 3), va = ld(rig + 6);
    const v3 o = ld(view);
    const float *vr = view + 3, *k = view + 12;
    const float fw = (float)w, fh = (float)h;
    const float r_min = s > 0.0f ? expf(logf(MIN_WEIGHT) / s) * (1.0f - 1.0e-4f) : 0.0f;
    const float alpha2 = alpha * alpha * (1.0f + APERTURE2_SLACK);
    const int runs = (W + span - 1) / span;
    long missed = 0;
#pragma omp parallel for schedule(static) num_threads(threads) reduction(+ : missed)
    for (int i = 0; i < H; ++i) {
        int cam[FAST_LIST];
        float tab[FAST_LIST][8];
        for (int jb = 0; jb < runs; ++jb) {
            int j0 = jb * span, j1 = j0 + span < W ? j0 + span : W;
            v3 da = mv(vr, V(((float)j0 + 0.5f - k[2]) / k[0], -((float)i + 0.5f - k[3]) / k[1], -1.0f));
            v3 db = mv(vr, V(1.0f / k[0], 0.0f, 0.0f));
            float on = dot(o, n), nda = dot(da, n), ndb = dot(db, n);
            float ou = dot(o, ua), ov = dot(o, va);
            float xa0 = ou * nda - on * dot(da, ua), xa1 = ov * nda - on * dot(da, va);
            float xb0 = ou * ndb - on * dot(db, ua), xb1 = ov * ndb - on * dot(db, va);
            float ff = -focus - on, last = (float)(j1 - 1 - j0), sgn = nda > 0.0f ? 1.0f : -1.0f;
            float dn0 = nda, dn1 = nda + last * ndb;
            int n_blend = -1, n_all = -1;
            float reach = 0.0f, lox = 0, loy = 0, hix = 0, hiy = 0, mx = 0, my = 0, half = 0;
            if (dn0 * dn1 > 0.0f && fabsf(dn0) >= GRAZING_EPS && fabsf(dn1) >= GRAZING_EPS) {
                float a0x = xa0 / dn0, a0y = xa1 / dn0, a1x = (xa0 + xb0 * last) / dn1, a1y = (xa1 + xb1 * last) / dn1;
                lox = minf(a0x, a1x); loy = minf(a0y, a1y); hix = maxf(a0x, a1x); hiy = maxf(a0y, a1y);
                half = maxf(hix - lox, hiy - loy) * 0.5f;
                mx = 0.5f * (lox + hix); my = 0.5f * (loy + hiy);
                float slack = 1.0e-5f * (fabsf(mx) + fabsf(my) + half);
                float ext = alpha * (1.0f + 1.0e-3f) + slack;
                if (half < 1.0e15f && ext < 1.0e15f) {
                    ext = listing_reach(&R, mx, my, half + ext, lox, loy, hix, hiy, alpha, s, slack);
                    n_all = append(&R, 0, cam, mx, my, half + alpha * (1.0f + 1.0e-3f) + slack, lox, loy, hix, hiy, -1.0f,
                                   ext * ext);
                    n_blend = n_all;
                    reach = ext;
                }
            }
            if (n_blend < 0) {  /* the general kernel's run: not in the twin */
                for (int j = j0; j < j1; ++j) put(out, W, i, j, 0.0f, 0.0f, 0.0f);
                missed += j1 - j0;
                continue;
            }
            for (int q = 0; q < n_blend; ++q) fast_row(&R, cam[q], o, da, db, nda, ndb, ff, sgn, tab[q]);
            int all_in = 0;
            {
                v3 pa = add(o, mul(da, ff / dn0)), pb = add(o, mul(add(da, mul(db, last)), ff / dn1));
                if (ff / dn0 > 0.0f && in_view(&R, pa) && in_view(&R, pb)) all_in = 1;
            }
            int fb_built = 0;
            for (int j = j0; j < j1; ++j) {
                float fj = (float)(j - j0);
                float dn = nda + ndb * fj;
                v3 d = add(da, mul(db, fj));
                float dl = sqrtf(dot(d, d));
                if (fabsf(dn) < GRAZING_EPS * dl) { put(out, W, i, j, 0.0f, 0.0f, 0.0f); ++missed; continue; }
                float inv = 1.0f / dn, t_f = ff * inv;
                if (t_f <= 0.0f || t_f * dl >= FAR_DEPTH || (all_in == 0 && !in_view(&R, add(o, mul(d, t_f))))) {
                    put(out, W, i, j, 0.0f, 0.0f, 0.0f);
                    continue;
                }
                float xu = (xa0 + xb0 * fj) * inv, xv = (xa1 + xb1 * fj) * inv;
                float dmin2 = alpha2;
                for (int q = 0; q < n_blend; ++q) {
                    float ex = xu - tab[q][0], ey = xv - tab[q][1];
                    dmin2 = minf(dmin2, ex * ex + ey * ey);
                }
                float col[3] = {0.0f, 0.0f, 0.0f}, wsum = 0.0f, spr[7] = {0.0f, 0.0f, 0.0f, 0.0f, 0.0f, 0.0f, 0.0f};
                if (dmin2 < alpha2) {
                    float dmin = sqrtf(dmin2);
                    if (dmin < alpha) {
                        float dthr = alpha - r_min * (alpha - dmin);
                        float dthr2 = dthr * dthr * (1.0f + APERTURE2_SLACK);
                        float inv_den = 1.0f / maxf(alpha - dmin, 1.0e-30f);
                        for (int q = 0; q < n_blend; ++q) {
                            float ex = xu - tab[q][0], ey = xv - tab[q][1], dd2 = ex * ex + ey * ey;
                            if (dd2 <= dthr2 && dd2 < alpha2) {
                                float dd = sqrtf(dd2);
                                if (dd < alpha) {
                                    float wt = ratio_weight((alpha - dd) * inv_den, s);
                                    float z = tab[q][4] + tab[q][7] * fj;
                                    if (wt > 0.0f && z > 1.0e-20f * fabsf(dn)) {
                                        float iz = 1.0f / z;
                                        float u = (tab[q][2] + tab[q][5] * fj) * iz, v = (tab[q][3] + tab[q][6] * fj) * iz;
                                        if (u >= 0.0f && v >= 0.0f && u <= fw && v <= fh) {
                                            float smp[3] = {0.0f, 0.0f, 0.0f};
                                            fetch_inside_add(&R, cam[q], u, v, 1.0f, smp);
                                            col[0] += smp[0] * wt; col[1] += smp[1] * wt; col[2] += smp[2] * wt;
                                            wsum += wt;
                                            spread_add(spr, smp, wt, (alpha - dd) * inv_den, dd);
                                        }
                                    }
                                }
                            }
                        }
                    }
                }
                if (wsum > 0.0f) {
                    float iw = 1.0f / wsum, m[3] = {col[0] * iw, col[1] * iw, col[2] * iw};
                    spread_out(m, wsum, spr);
                    put(out, W, i, j, m[0], m[1], m[2]);
                    continue;
                }
                if (!fb_built) {
                    fb_built = 1;
                    float ext_fb = 2.0f * reach;
                    int m = append(&R, n_blend, cam, mx, my, half + ext_fb, lox, loy, hix, hiy, reach * reach, ext_fb * ext_fb);
                    if (m >= 0) {
                        for (int q = n_blend; q < m; ++q) fast_row(&R, cam[q], o, da, db, nda, ndb, ff, sgn, tab[q]);
                        n_all = m;
                        reach = ext_fb;
                    }
                }
                int best = -1;
                float best2 = 3.0e38f, next2 = 3.0e38f, bu = 0.0f, bv = 0.0f;
                for (int q = 0; q < n_all; ++q) {
                    float z = tab[q][4] + tab[q][7] * fj;
                    if (z > 1.0e-20f * fabsf(dn)) {
                        float iz = 1.0f / z;
                        float u = (tab[q][2] + tab[q][5] * fj) * iz, v = (tab[q][3] + tab[q][6] * fj) * iz;
                        if (u >= 0.0f && v >= 0.0f && u <= fw && v <= fh) {
                            float ex = xu - tab[q][0], ey = xv - tab[q][1], dd2 = ex * ex + ey * ey;
                            if (dd2 < best2) { next2 = best2; best2 = dd2; best = q; bu = u; bv = v; }
                            else if (dd2 < next2) next2 = dd2;
                        }
                    }
                }
                if (best >= 0 && best2 < reach * reach * (1.0f - 1.0e-4f) && next2 > best2 * (1.0f + 1.0e-4f) + 1.0e-30f) {
                    float cl[3];
                    fetch_bilinear(&R, cam[best], bu, bv, cl);
                    put(out, W, i, j, cl[0], cl[1], cl[2]);
                    continue;
                }
                put(out, W, i, j, 0.0f, 0.0f, 0.0f);  /* the general kernel's fallback: not in the twin */
                ++missed;
            }
        }
    }
    return missed;
}
