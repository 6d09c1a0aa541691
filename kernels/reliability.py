"""The focus-plane blend's reliability rule (sampling/weights -> blend): where the aperture's
cameras disagree, the output moves from their weighted mean towards the nearest cameras' own
sample. One rule for every plane-mode blend: the general blend (``blend.make_blend``, every rig
kind through ``family.Family``), the planar run form (``focus_fast``) and the refocus fast
path (``refocus``); its NumPy twin is ``lfplay.reference.reliability``.

The aperture blend (Cordingley 2017, section 7.4) averages the cameras near the view's rig
crossing at one focus point. Where the scene lies on the focus plane they all see the same
colour there and the average only removes noise. Where it does not (a wide baseline, a scene
far from the plane, scattered photos), each camera sees a different surface point and the
average is a ghost of several images, further from the truth than the nearest camera's image
alone, which differs from the view least. The cameras' disagreement at the pixel says which
case holds: the weighted spread of their samples (per-channel RMS about the weighted mean,
``spread``). Below ``SPREAD_LO`` the blend is kept exactly as it is; above ``SPREAD_HI`` the
output is the nearest cameras' sample; between, a smoothstep in the spread, so that no seam
appears where the rule starts.

The spread is absolute, not relative to the local contrast: a one-pixel blend has no
neighbouring pixels to measure contrast with, and texture every camera sees alike gives a small
spread wherever the focus plane holds it. ``SPREAD_LO`` lies above the spread of path-tracer
noise at a few samples per pixel and of bilinear sampling phases on fine texture, so clean
captures keep their frames.

"The nearest cameras' sample" is itself a weighted mean, with the weights ``r^NEAR_POWER`` of
the aperture weight's ratio r = (alpha - |x - c|) / (alpha - dmin) (1 for the nearest camera):
practically the nearest camera's sample, but cameras at the same distance share it equally and
the share moves smoothly as the view crosses from one camera's region to the next's, so that
the result depends neither on the order cameras are visited in nor on ties.

How far the output moves is the spread's smoothstep times a gain from the geometry alone: a
camera's error at a pixel off the focus plane grows with its distance d from the view's rig
crossing (the parallax grows with the baseline), so the mean's error goes with the blend's
weighted mean distance D = sum(w d) / sum(w) and the near sample's with its own,
D_near = sum(v d) / sum(v). The gain is 1 - (D_near / D)^2, clamped to [0, 1]: 1 for a view at a
camera, 0 where the cameras around the view are as near as each other (their mean is then the
near sample too). The spread says whether the cameras' errors matter at all; the gain, how much
nearer the near cameras are than the blend's.
"""

import warp as wp

# per-channel RMS spread of the aperture's samples (colour in [0, 1]) at which the output
# starts to move towards the nearest cameras' sample ...
SPREAD_LO = 0.03
# ... and at which it has moved by the whole geometric gain
SPREAD_HI = 0.09
# the near weight is r^NEAR_POWER (r: the aperture weight's ratio, 1 for the nearest camera)
NEAR_POWER = 32

_LO = wp.constant(SPREAD_LO)
_HI = wp.constant(SPREAD_HI)
_LO2 = wp.constant(3.0 * SPREAD_LO * SPREAD_LO)


@wp.func
def near_weight(r: float) -> float:
    """r^NEAR_POWER for the aperture ratio r (clamped to [0, 1]; five squarings)."""
    r2 = wp.clamp(r, 0.0, 1.0)
    r2 = r2 * r2
    r4 = r2 * r2
    r8 = r4 * r4
    r16 = r8 * r8
    return r16 * r16


@wp.func
def spread_exceeds(mean: wp.vec3, sq: float) -> bool:
    """Whether the spread of a blend's samples (``reliable``'s mean and sq) is above SPREAD_LO:
    only there does ``reliable`` need the near cameras' sums (a caller may gather them then)."""
    return sq - wp.dot(mean, mean) > _LO2


@wp.func
def reliable(mean: wp.vec3, sq: float, near_acc: wp.vec3, near_sum: float, err_mean: float,
             err_near: float) -> wp.vec3:
    """The blend's output from its weighted mean colour ``mean``, the weighted mean of its
    samples' squared norms ``sq`` (sum of w |c|^2 over sum of w), the near cameras' sums (sum
    of v c, sum of v for the near weights v = ``near_weight``) and the squares of the mean
    distances D^2 (``err_mean``) and D_near^2 (``err_near``) of the module's text: ``mean`` itself (the very same value) where the spread is at most SPREAD_LO or
    there is no near sample; else mean + t g (near - mean), t the smoothstep of the spread from
    SPREAD_LO to SPREAD_HI, g = 1 - err_near / err_mean clamped to [0, 1]."""
    if not spread_exceeds(mean, sq) or near_sum <= 0.0 or err_mean <= 0.0:
        return mean
    var3 = sq - wp.dot(mean, mean)  # the variance summed over the channels
    x = wp.clamp((wp.sqrt(var3 / 3.0) - _LO) / (_HI - _LO), 0.0, 1.0)
    t = x * x * (3.0 - 2.0 * x) * wp.clamp(1.0 - err_near / err_mean, 0.0, 1.0)
    return mean + (near_acc / near_sum - mean) * t


# the sums a blend gathers for the rule besides its own (weighted colour, weight): 0 the sum of
# w |c|^2; 1-3 the near cameras' sum of v c, 4 the sum of v (v = ``near_weight``); 5 the sum of
# w d and 6 of v d (d: the camera's aperture distance)
Spread = wp.types.vector(length=7, dtype=wp.float32)


@wp.func
def spread_add(sp: Spread, c: wp.vec3, wt: float, r: float, d: float) -> Spread:
    """``sp`` with the sample c of a camera of aperture weight wt, aperture ratio r and aperture
    distance d added."""
    out = sp
    v = near_weight(r)
    out[0] = out[0] + wp.dot(c, c) * wt
    out[1] = out[1] + c[0] * v
    out[2] = out[2] + c[1] * v
    out[3] = out[3] + c[2] * v
    out[4] = out[4] + v
    out[5] = out[5] + wt * d
    out[6] = out[6] + v * d
    return out


@wp.func
def spread_out(mean: wp.vec3, wsum: float, sp: Spread) -> wp.vec3:
    """``reliable`` from a blend's mean colour, its weight sum and its ``Spread`` sums."""
    dm = sp[5] / wsum
    dn = sp[6] / wp.max(sp[4], 1.0e-30)
    return reliable(mean, sp[0] / wsum, wp.vec3(sp[1], sp[2], sp[3]), sp[4], dm * dm, dn * dn)
