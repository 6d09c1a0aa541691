// One pixel of lfplay's light-field render: the WebGL2 twin of the Warp kernels (kernels/*.py).
//
// The page prepends "#version 300 es", the kernels' constants (/constants.js:
// LFPLAY_GLSL_CONSTANTS, generated from the Python modules) and the variant's defines:
//   KIND_PLANE or KIND_SPHERE   the rig kind (kernels/planar.py, kernels/sphere.py)
//   DEPTH_MODE 0 | 1            focus surface (Family.focus_pixel) or depth search (make_depth_pixel)
//   OCCLUSION 0 | 1             the depth-mode blend variant (blend.make_blend(occlusion=True))
//   LIST_W                      width of the lookup-list texture
//
// Every function mirrors the @wp.func of the same name (snake_case there); the camera lookup
// reads the same lists the kernels read (the planar grid, the sphere's cube-map lists), and
// the searches the kernels make over growing windows (nearest_pair, the planar extra search)
// loop over all cameras here, which finds the same camera (ties: the lower index).
//
// Outputs (two float targets): o_rgbc = (r, g, b, coverage), o_depth.r = depth along the ray
// (0 where coverage is 0). Frame row i is gl_FragCoord.y (readPixels then gives the top row first).

precision highp float;
precision highp int;
precision highp sampler2D;
precision highp isampler2D;
precision highp sampler2DArray;

layout(location = 0) out vec4 o_rgbc;
layout(location = 1) out vec4 o_depth;

// cameras: 6 texels a row, one row per camera: pos, rot rows 0-2 (camera_from_world), k, x
uniform sampler2D u_cams;
uniform int u_ncams;
// lookup lists: cell_start then cell_items (from u_items), LIST_W ints a row
uniform isampler2D u_lists;
uniform int u_items;
uniform float u_near;  // RigCameras.near
// tiles
uniform sampler2DArray u_colour;
uniform sampler2DArray u_depth;
uniform ivec2 u_tile;  // w, h
// the view: origin relative to the rig origin, world_from_camera, k = (fx, fy, cx, cy)
uniform vec3 u_origin;
uniform mat3 u_view_rot;
uniform vec4 u_view_k;
uniform vec2 u_pix0;  // frame pixel of this viewport's lower-left fragment (column, row)
// focus and aperture
uniform float u_focus;
uniform float u_alpha;
uniform float u_s;
// depth search (kernels/search.py Search)
uniform float u_snear;
uniform float u_sfar;
uniform int u_steps;
uniform int u_bisect;
uniform int u_scams;
uniform float u_tol;
uniform float u_cubic;
#ifdef KIND_PLANE
uniform vec3 u_n;
uniform vec3 u_uaxis;
uniform vec3 u_vaxis;
uniform vec2 u_grid_origin;
uniform float u_cell;
uniform int u_gnx;
uniform int u_gny;
uniform int u_view_ok;
uniform vec3 u_view_x;
uniform vec3 u_view_y;
uniform vec4 u_view_ab;
uniform vec4 u_view_slope;
#else
uniform float u_radius;
uniform float u_facing;
uniform int u_grid;
uniform float u_reach;
uniform float u_reach_a;
uniform int u_aperture_cells;
uniform int u_k_cells;
uniform int u_x_cells;
#endif

// ------------------------------------------------------------------ data access
vec4 cam_texel(int c, int i) { return texelFetch(u_cams, ivec2(i, c), 0); }
vec3 cam_pos(int c) { return cam_texel(c, 0).xyz; }
vec3 cam_rot(int c, vec3 v) {
    return vec3(dot(cam_texel(c, 1).xyz, v), dot(cam_texel(c, 2).xyz, v), dot(cam_texel(c, 3).xyz, v));
}
vec4 cam_k(int c) { return cam_texel(c, 4); }
vec3 cam_x(int c) { return cam_texel(c, 5).xyz; }
int list_at(int i) { return texelFetch(u_lists, ivec2(i % LIST_W, i / LIST_W), 0).r; }
int cell_start(int i) { return list_at(i); }
int cell_item(int e) { return list_at(u_items + e); }

// ------------------------------------------------------------------------- rays.py
vec3 pixel_ray(float i, float j) {
    vec4 k = u_view_k;
    return normalize(u_view_rot * vec3((j + 0.5 - k.z) / k.x, -(i + 0.5 - k.w) / k.y, -1.0));
}

vec3 project(vec3 p, int c) {
    vec3 q = cam_rot(c, p - cam_pos(c));
    float z = -q.z;
    if (z <= 1.0e-20) return vec3(-1.0e9, -1.0e9, z);
    vec4 k = cam_k(c);
    return vec3(k.x * q.x / z + k.z, k.w - k.y * q.y / z, z);
}

bool in_image(vec3 uvz) {
    return uvz.z > 0.0 && uvz.x >= 0.0 && uvz.y >= 0.0 && uvz.x <= float(u_tile.x) && uvz.y <= float(u_tile.y);
}

// -------------------------------------------------------------------- intersect.py
float ray_plane(vec3 o, vec3 d, vec3 p0, vec3 n) {
    float denom = dot(d, n);
    if (abs(denom) < GRAZING_EPS) return FAR_DEPTH;
    return dot(p0 - o, n) / denom;
}

vec3 ray_sphere(vec3 o, vec3 d, vec3 c, float r) {
    vec3 f = o - c;
    float b = dot(d, f);
    float lperp = length(f - d * b);
    float disc = (r - lperp) * (r + lperp);
    if (disc < 0.0) return vec3(FAR_DEPTH, FAR_DEPTH, 0.0);
    float fl = length(f);
    float cc = (fl - r) * (fl + r);
    float q = -(b + (b >= 0.0 ? 1.0 : -1.0) * sqrt(disc));
    if (q == 0.0) return vec3(0.0, 0.0, 1.0);
    float ta = cc / q;
    return vec3(min(ta, q), max(ta, q), 1.0);
}

vec2 clip_edge(float p, float q, vec2 t01) {
    vec2 o = t01;
    if (p == 0.0) {
        if (q < 0.0) o = vec2(1.0, 0.0);
    } else {
        float r = q / p;
        if (p < 0.0) o = vec2(max(o.x, r), o.y);
        else o = vec2(o.x, min(o.y, r));
    }
    return o;
}

// --------------------------------------------------------------------- sampling.py
vec3 texel(int c, int y, int x) { return texelFetch(u_colour, ivec3(x, y, c), 0).rgb; }
float depth_texel(int c, int y, int x) { return texelFetch(u_depth, ivec3(x, y, c), 0).r; }
// int(clamp(v)) in float first: an out-of-range float-to-int conversion is undefined in GLSL
int iclamp(float v, int hi) { return int(clamp(v, 0.0, float(hi))); }

vec3 fetch_bilinear(int c, float u, float v) {
    int w = u_tile.x, h = u_tile.y;
    float x = u - 0.5, y = v - 0.5;
    float x0f = floor(x), y0f = floor(y);
    float fx = x - x0f, fy = y - y0f;
    int x0 = iclamp(x0f, w - 1), y0 = iclamp(y0f, h - 1);
    int x1 = iclamp(x0f + 1.0, w - 1), y1 = iclamp(y0f + 1.0, h - 1);
    vec3 a = texel(c, y0, x0) * (1.0 - fx) + texel(c, y0, x1) * fx;
    vec3 b = texel(c, y1, x0) * (1.0 - fx) + texel(c, y1, x1) * fx;
    return a * (1.0 - fy) + b * fy;
}

float fetch_depth(int c, float u, float v) {
    return depth_texel(c, iclamp(floor(v), u_tile.y - 1), iclamp(floor(u), u_tile.x - 1));
}

float consistency(float dt, float z, float tol) {
    float band = OCCLUDER_SLACK * tol * z + 1.0e-6;
    float ex = z - dt - band;
    if (ex <= 0.0) return 1.0;
    float e = ex / band;
    return max(1.0 / (1.0 + e * e), OCCLUDER_FLOOR);
}

vec4 consistent_weights(int c, float u, float v, float z, float tol) {
    int w = u_tile.x, h = u_tile.y;
    float x0f = floor(u - 0.5), y0f = floor(v - 0.5);
    float fx = u - 0.5 - x0f, fy = v - 0.5 - y0f;
    int ya = iclamp(y0f, h - 1), yb = iclamp(y0f + 1.0, h - 1);
    int xa = iclamp(x0f, w - 1), xb = iclamp(x0f + 1.0, w - 1);
    return vec4((1.0 - fy) * (1.0 - fx) * consistency(depth_texel(c, ya, xa), z, tol),
                (1.0 - fy) * fx * consistency(depth_texel(c, ya, xb), z, tol),
                fy * (1.0 - fx) * consistency(depth_texel(c, yb, xa), z, tol),
                fy * fx * consistency(depth_texel(c, yb, xb), z, tol));
}

vec4 fetch_consistent(int c, float u, float v, float z, float tol) {
    vec4 wt = consistent_weights(c, u, v, z, tol);
    float x0 = floor(u - 0.5), y0 = floor(v - 0.5);
    int w = u_tile.x, h = u_tile.y;
    int ya = iclamp(y0, h - 1), yb = iclamp(y0 + 1.0, h - 1);
    int xa = iclamp(x0, w - 1), xb = iclamp(x0 + 1.0, w - 1);
    vec3 col = texel(c, ya, xa) * wt.x + texel(c, ya, xb) * wt.y + texel(c, yb, xa) * wt.z + texel(c, yb, xb) * wt.w;
    return vec4(col, wt.x + wt.y + wt.z + wt.w);
}

float consistent_weight(int c, float u, float v, float z, float tol) {
    vec4 wt = consistent_weights(c, u, v, z, tol);
    return ((wt.x + wt.y) + wt.z) + wt.w;
}

vec4 cr_weights(float f) {
    float f2 = f * f, f3 = f2 * f;
    return vec4(0.5 * (-f3 + 2.0 * f2 - f), 0.5 * (3.0 * f3 - 5.0 * f2 + 2.0), 0.5 * (-3.0 * f3 + 4.0 * f2 + f),
                0.5 * (f3 - f2));
}

float steepen(float x, float lo, float hi) {
    float d = hi - lo;
    float t = (x - lo) / d;
    return lo + d * (t * t * (3.0 - 2.0 * t));
}

// fetch_bicubic's sums, then clamped per channel to the 4x4 texels' [lo, hi] and, where they
// hold a clipped texel (>= CLIPPED) and a contrast above CLIP_CONTRAST, steepened in that range
vec3 fetch_bicubic_dering(int c, float u, float v) {
    float x0f = floor(u - 0.5), y0f = floor(v - 0.5);
    vec4 wx = cr_weights(u - 0.5 - x0f);
    vec4 wy = cr_weights(v - 0.5 - y0f);
    int w = u_tile.x, h = u_tile.y;
    vec3 col = vec3(0.0);
    vec3 lo = vec3(3.0e38);
    vec3 hi = vec3(-3.0e38);
    for (int b = 0; b < 4; b++) {
        int yy = iclamp(y0f - 1.0 + float(b), h - 1);
        vec3 row = vec3(0.0);
        for (int a = 0; a < 4; a++) {
            vec3 t = texel(c, yy, iclamp(x0f - 1.0 + float(a), w - 1));
            row += t * wx[a];
            lo = min(lo, t);
            hi = max(hi, t);
        }
        col += row * wy[b];
    }
    col = min(max(col, lo), hi);
    vec3 d = hi - lo;
    if (max(max(hi.r, hi.g), hi.b) >= CLIPPED && max(max(d.r, d.g), d.b) > CLIP_CONTRAST) {
        vec3 o = col;
        for (int k = 0; k < 3; k++)
            if (d[k] > 0.0) o[k] = steepen(col[k], lo[k], hi[k]);
        col = o;
    }
    return col;
}

vec4 blend_sample(int c, vec3 uvz, float tol, float cubic) {
    if (cubic >= 1.0) {
        if (consistent_weight(c, uvz.x, uvz.y, uvz.z, tol) >= CUBIC_MIN)
            return vec4(fetch_bicubic_dering(c, uvz.x, uvz.y), 1.0);
        return fetch_consistent(c, uvz.x, uvz.y, uvz.z, tol);
    }
    vec4 cw = fetch_consistent(c, uvz.x, uvz.y, uvz.z, tol);
    if (cw.w >= CUBIC_MIN && cubic > 0.0) {
        vec3 col = fetch_bicubic_dering(c, uvz.x, uvz.y);
        if (cubic < 1.0) {
            vec3 lin = cw.rgb / cw.w;
            col = lin + (col - lin) * cubic;
        }
        return vec4(col, 1.0);
    }
    return cw;
}

bool visible(int c, vec3 uvz, float tol) { return fetch_depth(c, uvz.x, uvz.y) >= uvz.z * (1.0 - tol); }

// ----------------------------------------------------------------------- lookup.py
ivec2 run_of(ivec4 win, int r) {
    int c0 = win.x + r * win.z;
    return ivec2(cell_start(c0), cell_start(c0 + win.y));
}

float cam_distance(int c, vec3 x) { return length(cam_x(c) - x); }
float cam_distance2(int c, vec3 x) { vec3 e = cam_x(c) - x; return dot(e, e); }

vec3 look(int c, vec3 p, float tol, int mode) {
    vec3 uvz = project(p, c);
    if (mode == 0) return uvz;
    if (!in_image(uvz)) return vec3(uvz.xy, -1.0);
    if (mode == 2 && !visible(c, uvz, tol)) return vec3(uvz.xy, -1.0);
    return uvz;
}

// ---------------------------------------------------------------- the rig surfaces
#ifdef KIND_PLANE
int cell_of(float a, float gx0, int gn) { return int(clamp(floor((a - gx0) / u_cell), 0.0, float(gn - 1))); }

ivec4 window_of(vec3 x, float r) {
    int i0 = cell_of(x.x - r, u_grid_origin.x, u_gnx);
    int i1 = cell_of(x.x + r, u_grid_origin.x, u_gnx);
    int j0 = cell_of(x.y - r, u_grid_origin.y, u_gny);
    int j1 = cell_of(x.y + r, u_grid_origin.y, u_gny);
    return ivec4(j0 * u_gnx + i0, i1 - i0 + 1, u_gnx, j1 - j0 + 1);
}

ivec4 k_window(vec3 x) { return window_of(x, u_near); }

vec4 surface(vec3 o, vec3 d) {
    float t = ray_plane(o, d, vec3(0.0), u_n);
    if (t >= FAR_DEPTH) return vec4(0.0, 0.0, 0.0, FAR_DEPTH);
    vec3 x = o + d * t;
    return vec4(dot(x, u_uaxis), dot(x, u_vaxis), 0.0, t);
}

vec2 bracket(vec3 o, vec3 d, float t_x) {
    float zo = -dot(o, u_n);
    float dz = -dot(d, u_n);
    float t1 = (u_snear - zo) / dz;
    float t2 = (u_sfar - zo) / dz;
    float t_hi = max(t1, t2);
    return vec2(max(min(t1, t2), t_hi * 1.0e-6), t_hi);
}

float focus_t(vec3 o, vec3 d, float focus) { return ray_plane(o, d, -u_n * focus, u_n); }

vec3 foot(vec3 p) { return vec3(dot(p, u_uaxis), dot(p, u_vaxis), 0.0); }
vec3 foot_view(vec3 o, vec3 p) { return foot(p); }

bool in_view(vec3 p) {
    if (u_view_ok == 0) return true;
    float z = -dot(p, u_n);
    if (z <= 0.0) return false;
    float px = dot(p, u_view_x), py = dot(p, u_view_y);
    vec4 ab = u_view_ab, sl = u_view_slope;
    float x0 = ab.x - sl.x * z, x1 = ab.y + sl.y * z;
    float y0 = ab.z - sl.z * z, y1 = ab.w + sl.w * z;
    float ex = 1.0e-4 * (x1 - x0) + 1.0e-6;
    float ey = 1.0e-4 * (y1 - y0) + 1.0e-6;
    return px >= x0 - ex && px <= x1 + ex && py >= y0 - ey && py <= y1 + ey;
}

bool segment_view(vec3 o, vec3 d, float t_lo, float t_hi) {
    if (u_view_ok == 0) return true;
    float z0 = -dot(o, u_n), z1 = -dot(d, u_n);
    float x0 = dot(o, u_view_x), x1 = dot(d, u_view_x);
    float y0 = dot(o, u_view_y), y1 = dot(d, u_view_y);
    vec4 ab = u_view_ab, sl = u_view_slope;
    float exa = SEGMENT_SLACK_REL * (ab.y - ab.x) + SEGMENT_SLACK_ABS;
    float exb = SEGMENT_SLACK_REL * (sl.x + sl.y);
    float eya = SEGMENT_SLACK_REL * (ab.w - ab.z) + SEGMENT_SLACK_ABS;
    float eyb = SEGMENT_SLACK_REL * (sl.z + sl.w);
    vec2 r = vec2(t_lo, t_hi);
    r = clip_edge(-z1, z0 + SEGMENT_SLACK_ABS, r);
    r = clip_edge(-(x1 + (sl.x + exb) * z1), x0 - ab.x + (sl.x + exb) * z0 + exa, r);
    r = clip_edge(-(-x1 + (sl.y + exb) * z1), ab.y - x0 + (sl.y + exb) * z0 + exa, r);
    r = clip_edge(-(y1 + (sl.z + eyb) * z1), y0 - ab.z + (sl.z + eyb) * z0 + eya, r);
    r = clip_edge(-(-y1 + (sl.w + eyb) * z1), ab.w - y0 + (sl.w + eyb) * z0 + eya, r);
    return r.x <= r.y + 1.0e-4 * (abs(r.x) + abs(r.y)) + 1.0e-20;
}
#else
int face_cell(float a, int g) {
    float fa = atan(a) * QUARTER_PI_INV;
    return clamp(int(floor(clamp((fa + 1.0) * 0.5 * float(g), -1.0, float(g)))), 0, g - 1);
}

int sphere_cell(vec3 u, int g) {
    float ax = abs(u.x), ay = abs(u.y), az = abs(u.z);
    int face = 0;
    float a = 0.0, b = 0.0;
    if (ax >= ay && ax >= az) {
        face = u.x > 0.0 ? 0 : 1;
        a = u.y / ax;
        b = u.z / ax;
    } else if (ay >= az) {
        face = u.y > 0.0 ? 2 : 3;
        a = u.z / ay;
        b = u.x / ay;
    } else {
        face = u.z > 0.0 ? 4 : 5;
        a = u.x / az;
        b = u.y / az;
    }
    return (face * g + face_cell(b, g)) * g + face_cell(a, g);
}

ivec4 window_of(vec3 x, float r) {
    if (r <= u_reach_a) return ivec4(u_aperture_cells + sphere_cell(x, u_grid), 1, 0, 1);
    if (r <= u_reach) return ivec4(sphere_cell(x, u_grid), 1, 0, 1);
    return ivec4(6 * u_grid * u_grid, 1, 0, 1);
}

ivec4 k_window(vec3 x) { return ivec4(u_k_cells + sphere_cell(x, u_grid), 1, 0, 1); }
ivec4 extra_window(vec3 x) { return ivec4(u_x_cells + sphere_cell(x, u_grid), 1, 0, 1); }

vec4 surface(vec3 o, vec3 d) {
    vec3 h = ray_sphere(o, d, vec3(0.0), u_radius);
    float t = u_facing > 0.0 ? h.x : h.y;
    if (h.z == 0.0) t = -dot(o, d);
    vec3 x = normalize(o + d * t) * u_radius;
    return vec4(x, t);
}

vec2 bracket(vec3 o, vec3 d, float t_x) {
    vec3 u = normalize(o + d * t_x);
    float cosg = max(abs(dot(d, u)), 0.05);
    float t_hi = t_x + u_sfar / cosg;
    return vec2(max(t_x + u_snear, t_hi * 1.0e-6), t_hi);
}

float focus_t(vec3 o, vec3 d, float focus) {
    vec3 hf = ray_sphere(o, d, vec3(0.0), focus);
    float t_f = -dot(o, d);
    if (hf.z > 0.0) t_f = u_facing > 0.0 ? hf.x : hf.y;
    return t_f;
}

vec3 foot(vec3 p) { return normalize(p) * u_radius; }

vec3 foot_view(vec3 o, vec3 p) {
    vec3 u = foot(p);
    if (u_facing > 0.0 && length(o) > OUTSIDE * u_radius) return -u;
    return u;
}

bool in_view(vec3 p) { return true; }
bool segment_view(vec3 o, vec3 d, float t_lo, float t_hi) { return true; }
#endif

// ----------------------------------------------------------------------- lookup.py
// nearest_pair: the camera nearest to x (ties: the lower index) that sees p (look mode), and
// in mode 2 the nearest that has p in its image; the kernels' growing windows find the same
ivec2 nearest_pair(vec3 x, vec3 p, int mode, float tol) {
    int best = -1, best1 = -1;
    float best_d = 3.0e38, best1_d = 3.0e38;
    for (int c = 0; c < u_ncams; c++) {
        float dd = cam_distance(c, x);
        if (dd < best_d || dd < best1_d) {
            bool seen = mode == 0;
            bool seen1 = seen;
            if (mode != 0) {
                vec3 uvz = look(c, p, tol, 1);
                seen1 = uvz.z > 0.0;
                seen = seen1;
                if (mode == 2 && seen1) seen = visible(c, uvz, tol);
            }
            if (seen && dd < best_d) { best = c; best_d = dd; }
            if (seen1 && dd < best1_d) { best1 = c; best1_d = dd; }
        }
    }
    return ivec2(best, best1);
}

// the camera after (after_d, after_c) in (distance to x, index) order, or -1
int nearest_after(vec3 x, float after_d, int after_c) {
    int best = -1;
    float best_d = 3.0e38;
    for (int c = 0; c < u_ncams; c++) {
        float dd = cam_distance(c, x);
        bool after = dd > after_d || (dd == after_d && c > after_c);
        if (after && dd < best_d) { best = c; best_d = dd; }
    }
    return best;
}

void insert_nearest(inout ivec4 kc, inout vec4 kd, int c, float dd, int kmax) {
    int pos = kmax;
    for (int q = 0; q < kmax; q++)
        if (pos == kmax && (dd < kd[q] || (dd == kd[q] && c < kc[q]))) pos = q;
    if (pos < kmax) {
        for (int q = kmax - 1; q > pos; q--) { kd[q] = kd[q - 1]; kc[q] = kc[q - 1]; }
        kd[pos] = dd;
        kc[pos] = c;
    }
}

ivec4 k_nearest(vec3 x, int kmax) {
    ivec4 kc = ivec4(-1);
    vec4 kd = vec4(3.0e38);
    ivec4 win = k_window(x);
    for (int r = 0; r < win.w; r++) {
        ivec2 run = run_of(win, r);
        for (int e = run.x; e < run.y; e++) {
            int c = cell_item(e);
            insert_nearest(kc, kd, c, cam_distance(c, x), kmax);
        }
    }
    if (kc.x < 0) kc.x = nearest_pair(x, x, 0, 0.0).x;
    return kc;
}

// ------------------------------------------------------------------------ blend.py
float ratio_weight(float r, float s) {
    r = clamp(r, 0.0, 1.0);
    if (s == 0.0) return 1.0;
    if (r <= 0.0) return 0.0;
    float wt;
    if (s == 4.0) { float r2 = r * r; wt = r2 * r2; }
    else if (s == 2.0) wt = r * r;
    else if (s == 1.0) wt = r;
    else wt = exp(s * log(r));
    return wt < MIN_WEIGHT_FRACTION ? 0.0 : wt;
}

float aperture_weight(float dist, float dmin, float alpha, float s) {
    return ratio_weight((alpha - dist) / max(alpha - dmin, 1.0e-30), s);
}

// ------------------------------------------------------------------ reliability.py
#if NEAR_POWER != 32
#error "near_weight squares r five times: r^32"
#endif
float near_weight(float r) {
    float r2 = clamp(r, 0.0, 1.0);
    r2 = r2 * r2;
    float r4 = r2 * r2;
    float r8 = r4 * r4;
    float r16 = r8 * r8;
    return r16 * r16;
}

bool spread_exceeds(vec3 mean, float sq) { return sq - dot(mean, mean) > SPREAD_LO2; }

vec3 reliable(vec3 mean, float sq, vec3 near_acc, float near_sum, float err_mean, float err_near) {
    if (!spread_exceeds(mean, sq) || near_sum <= 0.0 || err_mean <= 0.0) return mean;
    float var3 = sq - dot(mean, mean);
    float x = clamp((sqrt(var3 / 3.0) - SPREAD_LO) / (SPREAD_HI - SPREAD_LO), 0.0, 1.0);
    float t = x * x * (3.0 - 2.0 * x) * clamp(1.0 - err_near / err_mean, 0.0, 1.0);
    return mean + (near_acc / near_sum - mean) * t;
}

// the Spread sums in two vectors: s0 = (sum w |c|^2, sum v c), s1 = (sum v, sum w d, sum v d)
void spread_add(inout vec4 s0, inout vec3 s1, vec3 c, float wt, float r, float d) {
    float v = near_weight(r);
    s0.x = s0.x + dot(c, c) * wt;
    s0.y = s0.y + c.r * v;
    s0.z = s0.z + c.g * v;
    s0.w = s0.w + c.b * v;
    s1.x = s1.x + v;
    s1.y = s1.y + wt * d;
    s1.z = s1.z + v * d;
}

vec3 spread_out(vec3 mean, float wsum, vec4 s0, vec3 s1) {
    float dm = s1.y / wsum;
    float dn = s1.z / max(s1.x, 1.0e-30);
    return reliable(mean, s0.x / wsum, s0.yzw, s1.x, dm * dm, dn * dn);
}

// ------------------------------------------------------------------------ blend.py
// (r, g, b, state): state > 0 c sees p (rgb times it), 0 in its image behind its own depth, -1 not in its image
vec4 sample_cam(int c, vec3 p, float tol, int occlusion, float cubic) {
    vec3 uvz = look(c, p, tol, 1);
    if (uvz.z <= 0.0) return vec4(0.0, 0.0, 0.0, -1.0);
    if (occlusion != 0) {
        if (visible(c, uvz, tol)) return blend_sample(c, uvz, tol, cubic);
        return vec4(fetch_bilinear(c, uvz.x, uvz.y), 0.0);
    }
    return vec4(fetch_bilinear(c, uvz.x, uvz.y), 1.0);
}

// reliability != 0: the focus-plane variant (make_blend(reliability=True)): the aperture's
// colour through ``reliable``
vec4 blend(vec3 x, vec3 p, float alpha, float s, float tol, float cubic, int occlusion, int reliability) {
    if (!in_view(p)) return vec4(0.0);
    ivec4 win = window_of(x, alpha);
    float alpha2 = alpha * alpha * (1.0 + APERTURE2_SLACK);
    float dmin = alpha;
    for (int r = 0; r < win.w; r++) {
        ivec2 run = run_of(win, r);
        for (int e = run.x; e < run.y; e++) {
            int c = cell_item(e);
            if (cam_distance2(c, x) < alpha2) {
                float dd = cam_distance(c, x);
                if (dd < alpha) dmin = min(dmin, dd);
            }
        }
    }
    vec4 seen = vec4(0.0);    // the cameras that see p: weighted colour, weight
    vec4 behind = vec4(0.0);  // those that have it in their image behind their own depth
    vec4 sp0 = vec4(0.0);     // (reliability) the rule's sums over the cameras that see p
    vec3 sp1 = vec3(0.0);
    float inv_den = 1.0 / max(alpha - dmin, 1.0e-30);
    for (int r = 0; r < win.w; r++) {
        ivec2 run = run_of(win, r);
        for (int e = run.x; e < run.y; e++) {
            int c = cell_item(e);
            if (cam_distance2(c, x) < alpha2) {
                float dd = cam_distance(c, x);
                if (dd < alpha) {
                    float wt = aperture_weight(dd, dmin, alpha, s);
                    if (wt > 0.0) {
                        vec4 sm = sample_cam(c, p, tol, occlusion, cubic);
                        if (sm.w > 0.0) {
                            seen += vec4(sm.rgb * wt, sm.w * wt);
                            if (reliability != 0) spread_add(sp0, sp1, sm.rgb, wt, (alpha - dd) * inv_den, dd);
                        } else if (sm.w == 0.0) behind += vec4(sm.rgb * wt, wt);
                    }
                }
            }
        }
    }
    if (seen.w > 0.0) {
        vec3 rgb = seen.rgb / seen.w;
        if (reliability != 0) rgb = spread_out(rgb, seen.w, sp0, sp1);
        return vec4(rgb, 1.0);
    }
    ivec2 pair = nearest_pair(x, p, occlusion != 0 ? 2 : 1, tol);
    int c = pair.x;
    if (occlusion != 0 && c < 0) {
        if (behind.w > 0.0) return vec4(behind.rgb / behind.w, FALLBACK_COVERAGE);
        c = pair.y;
    }
    if (c >= 0) {
        vec3 uvz = project(p, c);
        return vec4(fetch_bilinear(c, uvz.x, uvz.y), FALLBACK_COVERAGE);
    }
    return vec4(0.0);
}

#if DEPTH_MODE
// ----------------------------------------------------------------------- search.py
// the ray point at t in camera c's frame is q0 + t q1
float camera_depth(vec3 p, float z_min, vec4 k, int c) {
    float z = -p.z;
    if (z <= z_min) return FAR_DEPTH;
    float u = k.x * p.x / z + k.z;
    float v = k.w - k.y * p.y / z;
    if (u < 0.0 || v < 0.0 || u > float(u_tile.x) || v > float(u_tile.y)) return FAR_DEPTH;
    return fetch_depth(c, u, v);
}

vec2 depth_sign(vec3 q0, vec3 q1, float t, vec4 k, int c) {
    vec3 q = q0 + q1 * t;
    float dc = camera_depth(q, 1.0e-20, k, c);
    return vec2(dc + q.z, dc);
}

float march_sign(vec3 a, vec3 b, float m, float sm, vec4 k, int c) {
    vec3 p = a + b * m;
    return camera_depth(p, 1.0e-20 * sm, k, c) * sm + p.z;
}

vec3 bisect_crossing(vec3 q0, vec3 q1, vec4 kc, int c, float lo, float hi, int steps) {
    float a = lo, b = hi, moved = 0.0;
    for (int it = 0; it < steps; it++) {
        float mid = 0.5 * (a + b);
        if (depth_sign(q0, q1, mid, kc, c).x > 0.0) a = mid;
        else { b = mid; moved = 1.0; }
    }
    return vec3(a, b, moved);
}

bool depth_jump(vec3 q0, vec3 q1, vec4 kc, int c, float lo, float hi, float tol) {
    vec2 a = depth_sign(q0, q1, lo, kc, c);
    vec2 b = depth_sign(q0, q1, hi, kc, c);
    return a.y - b.y > tol * max(b.y, 1.0e-6) + 1.0e-6;
}

vec3 search_camera(vec3 o, vec3 d, float t_lo, float t_hi, float t_stop, int c) {
    vec3 q0 = cam_rot(c, o - cam_pos(c));
    vec3 q1 = cam_rot(c, d);
    vec4 kc = cam_k(c);
    float lo = t_lo, hi = t_hi, found = 0.0;
    if (u_steps > 0) {
        vec2 s0 = depth_sign(q0, q1, t_lo, kc, c);
        if (s0.x <= 0.0) return vec3(t_lo, 1.0, 0.0);
        float ia = 1.0 / t_lo;
        float ib = (1.0 / t_hi - ia) / float(u_steps);
        vec3 a = q0 * ia + q1;
        vec3 b = q0 * ib;
        float s_stop = 1.0 / t_stop;
        float s_prev = ia;
        for (int m = 1; m <= u_steps; m++) {
            if (s_prev <= s_stop) break;
            float sm = ia + ib * float(m);
            if (march_sign(a, b, float(m), sm, kc, c) <= 0.0) {
                lo = m == 1 ? t_lo : 1.0 / s_prev;
                hi = m == u_steps ? t_hi : 1.0 / sm;
                found = 1.0;
                break;
            }
            s_prev = sm;
        }
        if (found == 0.0) return vec3(t_hi, 0.0, 0.0);
        if (hi > t_stop && depth_sign(q0, q1, t_stop, kc, c).x > 0.0) return vec3(t_hi, 0.0, 0.0);
    }
    vec3 bs = bisect_crossing(q0, q1, kc, c, lo, hi, u_bisect);
    lo = bs.x;
    hi = bs.y;
    found = max(found, bs.z);
    float t = 0.5 * (lo + hi);
    float edge = 0.0;
    if (u_steps > 0 && depth_jump(q0, q1, kc, c, lo, hi, u_tol)) edge = 1.0;
    return vec3(t, found, edge);
}

float sees_segment(vec3 o, vec3 d, float t_lo, float t_hi, int c) {
    vec3 q0 = cam_rot(c, o - cam_pos(c));
    vec3 q1 = cam_rot(c, d);
    vec3 a = q0 + q1 * t_lo;
    vec3 b = q0 + q1 * t_hi;
    float za = -a.z, zb = -b.z;
    float eps = 1.0e-6 * (abs(za) + abs(zb)) + 1.0e-20;
    if (za <= eps && zb <= eps) return -1.0;
    vec4 k = cam_k(c);
    if (za < eps) a = a + (b - a) * ((eps - za) / (zb - za));
    else if (zb < eps) b = b + (a - b) * ((eps - zb) / (za - zb));
    za = max(-a.z, eps);
    zb = max(-b.z, eps);
    float ua = k.x * a.x / za + k.z, va = k.w - k.y * a.y / za;
    float ub = k.x * b.x / zb + k.z, vb = k.w - k.y * b.y / zb;
    float m = SEGMENT_MARGIN;
    float du = ub - ua, dv = vb - va;
    vec2 t01 = vec2(0.0, 1.0);
    t01 = clip_edge(-du, ua + m, t01);
    t01 = clip_edge(du, float(u_tile.x) + m - ua, t01);
    t01 = clip_edge(-dv, va + m, t01);
    t01 = clip_edge(dv, float(u_tile.y) + m - va, t01);
    if (t01.x > t01.y) return -1.0;
    return t01.y - t01.x;
}

bool leaves_view(vec3 o, vec3 d, float t_lo, float t_hi, int c) {
    return !(in_image(project(o + d * t_lo, c)) && in_image(project(o + d * t_hi, c)));
}

float focus_depth(vec3 o, vec3 d, vec3 x, float t_lo, float t_hi) {
    float best = t_hi;
    if (!segment_view(o, d, t_lo, t_hi)) return best;
    int kmax = clamp(u_scams, 1, 4);
    ivec4 kc = k_nearest(x, kmax);
    int edged = 0;
    for (int q = 0; q < kmax; q++) {
        int c = kc[q];
        if (c >= 0) {
            vec3 rq = search_camera(o, d, t_lo, t_hi, best, c);
            if (rq.y > 0.0 && rq.z == 0.0 && rq.x < best) best = rq.x;
            if (rq.z != 0.0) edged = 1;
        }
    }
    if (best >= t_hi && (edged == 1 || leaves_view(o, d, t_lo, t_hi, kc.x))) {
        vec3 pm = o + d * (2.0 / (1.0 / t_lo + 1.0 / t_hi));
        vec3 xm = foot(pm);
        vec3 x_foot = xm;
        int sides = 1;
#ifdef KIND_SPHERE
        vec3 xv = foot_view(o, pm);
        if (length(xv - xm) > 0.0) sides = 2;
        xm = xv;
#endif
        int clear = 0;
        for (int side = 0; side < sides; side++) {
            if (side == 1) xm = x_foot;
#ifdef KIND_SPHERE
            ivec2 lst = run_of(extra_window(xm), 0);
#endif
            int c = -1;
            float c_d = -1.0;
            for (int q = 0; q < EXTRA_SEARCH; q++) {
                if (best < t_hi || clear >= EXTRA_CLEAR) break;
#ifdef KIND_SPHERE
                c = q < lst.y - lst.x ? cell_item(lst.x + q) : -1;
#else
                c = nearest_after(xm, c_d, c);
                if (c >= 0) c_d = cam_distance(c, xm);
#endif
                if (c < 0) break;
                float share = sees_segment(o, d, t_lo, t_hi, c);
                if (share >= 0.0) {
                    vec3 rq = search_camera(o, d, t_lo, t_hi, best, c);
                    if (rq.y > 0.0 && rq.z == 0.0 && rq.x < best && rq.x > t_lo) best = rq.x;
                    if (rq.y == 0.0 && share >= CLEAR_SHARE) clear += 1;
                }
            }
        }
    }
    return best;
}
#endif

// ------------------------------------------------------------------------ family.py
void main() {
    float j = u_pix0.x + floor(gl_FragCoord.x);
    float i = u_pix0.y + floor(gl_FragCoord.y);
    vec3 o = u_origin;
    vec3 d = pixel_ray(i, j);
    vec4 r = vec4(0.0);
    float t = 0.0;
    vec4 sx = surface(o, d);
    vec3 x = sx.xyz;
#if DEPTH_MODE
    if (sx.w < FAR_DEPTH) {
        vec2 br = bracket(o, d, sx.w);
        if (br.y > br.x && br.y > 0.0) {
            t = focus_depth(o, d, x, br.x, br.y);
            r = blend(x, o + d * t, u_alpha, u_s, u_tol, u_cubic, OCCLUSION, 0);
        }
    }
#else
    float t_f = focus_t(o, d, u_focus);
    if (!(sx.w >= FAR_DEPTH || t_f <= 0.0 || t_f >= FAR_DEPTH)) {
        t = t_f;
        r = blend(x, o + d * t_f, u_alpha, u_s, 0.0, 0.0, 0, 1);
    }
#endif
    vec3 rgb = r.rgb;
    rgb = vec3(isnan(rgb.r) ? 0.0 : rgb.r, isnan(rgb.g) ? 0.0 : rgb.g, isnan(rgb.b) ? 0.0 : rgb.b);
    o_rgbc = vec4(clamp(rgb, 0.0, 1.0), r.w);
    o_depth = vec4(r.w > 0.0 ? t : 0.0, 0.0, 0.0, 1.0);
}
