"""De-ringing of the Catmull-Rom fetch (sampling -> blend) for small lights far brighter than
the capture's range.

Catmull-Rom's negative lobes (about -7 % of a step, one texel either side of it) turn a small
light of huge contrast, a bulb or a lit window of a few texels against the night, into a dark
ring round it (a bright one round a dark detail), and the blend repeats the ring at every light.
And such a light is clipped: its radiance, far above 1.0, saturates every texel it covers by a
fraction of it, so its edge in any image is a jump from the clipped plateau to the dark within
a pixel, while an interpolated sample spreads that jump over the footprint (a halo outside
the light, a dim rim inside it).

``fetch_bicubic_dering`` is ``sampling.fetch_bicubic`` with two steps after it, per channel:

- the result clamped to the range [lo, hi] of the 4x4 texels it weighs (a standard de-ringing
  clamp): no ring darker than the darkest texel it read, no halo past the brightest. The 4x4
  range rather than the 2x2 one: the nearest four would also flatten Catmull-Rom's legitimate
  sharpening between a texture's peaks, which is what it is kept for;
- where the footprint holds a clipped texel (a channel at CLIPPED or more) and a contrast of
  more than CLIP_CONTRAST (a light's edge, not a bright texture), the sample's place t in
  [lo, hi] is steepened to t^2 (3 - 2 t) (smoothstep: 0, 1/2 and 1 kept, the ramp between
  them twice as steep at its middle), so the clipped plateau's edge stays a jump.

Where no texel is clipped and Catmull-Rom stays inside the range (most of a texture: it leaves
the range beside a step, and by a hair at a texture's peaks), the sample is ``fetch_bicubic``'s to the bit
(the same sums in the same order). The NumPy twin is ``lfplay.reference.common.bicubic_dering``.
"""

import warp as wp

from .sampling import Tiles, cr_weights, texel

# a texel channel at this value or more (of 1.0, the stored colour's top) is taken as clipped
CLIPPED = 0.99
# the range (of 1.0) past which a footprint with a clipped texel is a light's edge
CLIP_CONTRAST = 0.5
_CLIPPED = wp.constant(CLIPPED)
_CLIP_CONTRAST = wp.constant(CLIP_CONTRAST)


@wp.func
def steepen(x: float, lo: float, hi: float) -> float:
    """x in [lo, hi] (hi > lo) moved to lo + (hi - lo) s(t), t = (x - lo) / (hi - lo), s the
    smoothstep t^2 (3 - 2 t)."""
    d = hi - lo
    t = (x - lo) / d
    return lo + d * (t * t * (3.0 - 2.0 * t))


@wp.func
def fetch_bicubic_dering(img: Tiles, c: int, u: float, v: float) -> wp.vec3:
    """Catmull-Rom colour at pixel coordinates (u, v) of tile c, clamped at the borders (as
    ``fetch_bicubic``), then clamped per channel to the min and max of the 4x4 texels weighed,
    and steepened where they hold a clipped light's edge (module docstring)."""
    x0f = wp.floor(u - 0.5)
    y0f = wp.floor(v - 0.5)
    wx = cr_weights(u - 0.5 - x0f)
    wy = cr_weights(v - 0.5 - y0f)
    col = wp.vec3(0.0)
    lo = wp.vec3(3.0e38)
    hi = wp.vec3(-3.0e38)
    for b in range(4):
        yy = wp.clamp(int(y0f) - 1 + b, 0, img.h - 1)
        row = wp.vec3(0.0)
        for a in range(4):
            t = texel(img, c, yy, wp.clamp(int(x0f) - 1 + a, 0, img.w - 1))
            row += t * wx[a]
            lo = wp.min(lo, t)
            hi = wp.max(hi, t)
        col += row * wy[b]
    col = wp.min(wp.max(col, lo), hi)
    d = hi - lo
    if wp.max(wp.max(hi[0], hi[1]), hi[2]) >= _CLIPPED and wp.max(wp.max(d[0], d[1]), d[2]) > _CLIP_CONTRAST:
        out = col
        for k in range(3):
            if d[k] > 0.0:
                out[k] = steepen(col[k], lo[k], hi[k])
        col = out
    return col
