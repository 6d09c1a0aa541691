/* The texture control's C twin (benchmarks/floor.py: texture_control): the focus plane
 * textured with one camera's float32 tile, one bilinear fetch per pixel, written as plain
 * scalar C (rows over OpenMP threads, columns in the inner loop). The same rays, plane
 * crossing, projection and clamped bilinear footprint as the Warp kernel; the compiler
 * may fuse multiply-adds, so results agree to rounding, not to the bit.
 *
 * view: origin (3), world_from_camera row-major (9), k = fx, fy, cx, cy (4)
 * plane: normal n (3) and the focus distance: the plane through -n focus
 * cam: position (3), camera_from_world row-major (9), k (4)
 * tile: (h, w, 3) float32, the camera's; out: (H, W, 3) float32
 */
#include <math.h>

#define GRAZING_EPS 1.0e-12f
#define FAR_DEPTH 1.0e30f

static inline int clampi(int x, int lo, int hi) { return x < lo ? lo : (x > hi ? hi : x); }

void texture_control(const float *view, const float *n, float focus, const float *cam, const float *tile,
                     int h, int w, int H, int W, float *out, int threads)
{
    const float ox = view[0], oy = view[1], oz = view[2];
    const float *r = view + 3, *k = view + 12;
    const float *cp = cam, *cr = cam + 3, *ck = cam + 12;
    /* (p0 - o).n with p0 = -n focus */
    const float p0x = -n[0] * focus, p0y = -n[1] * focus, p0z = -n[2] * focus;
    const float num = (p0x - ox) * n[0] + (p0y - oy) * n[1] + (p0z - oz) * n[2];
#pragma omp parallel for schedule(static) num_threads(threads)
    for (int i = 0; i < H; ++i) {
        const float vy = -((float)i + 0.5f - k[3]) / k[1];
        float *row = out + (long)i * W * 3;
        for (int j = 0; j < W; ++j) {
            const float vx = ((float)j + 0.5f - k[2]) / k[0];
            float dx = r[0] * vx + r[1] * vy - r[2];
            float dy = r[3] * vx + r[4] * vy - r[5];
            float dz = r[6] * vx + r[7] * vy - r[8];
            const float l = sqrtf(dx * dx + dy * dy + dz * dz);
            dx /= l; dy /= l; dz /= l;
            const float den = dx * n[0] + dy * n[1] + dz * n[2];
            const float t = fabsf(den) < GRAZING_EPS ? FAR_DEPTH : num / den;
            const float px = ox + dx * t - cp[0], py = oy + dy * t - cp[1], pz = oz + dz * t - cp[2];
            const float qx = cr[0] * px + cr[1] * py + cr[2] * pz;
            const float qy = cr[3] * px + cr[4] * py + cr[5] * pz;
            const float z = -(cr[6] * px + cr[7] * py + cr[8] * pz);
            float u = -1.0e9f, v = -1.0e9f;
            if (z > 1.0e-20f) {
                u = ck[0] * qx / z + ck[2];
                v = ck[3] - ck[1] * qy / z;
            }
            const float x = u - 0.5f, y = v - 0.5f;
            const float x0f = floorf(x), y0f = floorf(y);
            const float fx = x - x0f, fy = y - y0f;
            const int x0 = clampi((int)x0f, 0, w - 1), x1 = clampi((int)x0f + 1, 0, w - 1);
            const int y0 = clampi((int)y0f, 0, h - 1), y1 = clampi((int)y0f + 1, 0, h - 1);
            const float *a0 = tile + ((long)y0 * w + x0) * 3, *a1 = tile + ((long)y0 * w + x1) * 3;
            const float *b0 = tile + ((long)y1 * w + x0) * 3, *b1 = tile + ((long)y1 * w + x1) * 3;
            for (int q = 0; q < 3; ++q) {
                const float a = a0[q] * (1.0f - fx) + a1[q] * fx;
                const float b = b0[q] * (1.0f - fx) + b1[q] * fx;
                row[j * 3 + q] = a * (1.0f - fy) + b * fy;
            }
        }
    }
}
