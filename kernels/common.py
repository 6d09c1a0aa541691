"""Constants every stage of the kernels' pipeline shares (ray setup -> intersection -> camera
lookup -> depth search -> sampling/weights -> blend -> fill).

All geometry arrives relative to the rig origin (the host subtracts it in float64), so
float32 keeps its precision for rigs far from the world origin.

Coverage (the third output of every render kernel), one rule for every rig kind:

- 1: cameras inside the aperture saw the point (their weighted mean);
- ``FALLBACK_COVERAGE`` (0.5): no camera inside the aperture saw it; the nearest camera on
  the rig that sees it (in its image and, with depth, not occluded) gave the colour; with
  depth, where no camera sees it (the point's depth is off), the aperture's cameras that
  have it in view, else the nearest such camera;
- 0: no camera saw the point; the host's extension pass (``lfplay.kernels.fill``) fills the
  pixel from the nearest covered pixels (rgb, smoothed away from them), depth is 0.
"""

import warp as wp

# A depth at or beyond this is "nothing there" (sky, missing data); the host maps
# 0, negative, NaN and Inf depths to it when it loads an atlas.
FAR_DEPTH = wp.constant(1.0e30)
# |l.n| below this is a ray parallel to the plane: no intersection (the dot-product form of
# Cordingley 2017, section 7.4).
GRAZING_EPS = wp.constant(1.0e-12)
# Coverage of a pixel whose colour comes from one fallback camera (module docstring).
FALLBACK_COVERAGE = 0.5
FALLBACK_COV = wp.constant(FALLBACK_COVERAGE)
