"""The depth search's settings as the kernels take them: a plain data class, so that the
NumPy reference (``lfplay.reference``) can take the same value without importing the code it
checks. ``lfplay.playback.state.search_for_iterations`` makes one from an iteration budget.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass
class SearchSettings:
    """Depth-search knobs (Cordingley 2017, section 7.6.1, and its extension).

    Attributes:
        near, far: plane-depth bracket of the scene (world units, 0 < near < far).
        steps: coarse disparity-march steps before bisection (0: the seed's pure bisection).
        bisect: bisection steps.
        cams: nearest cameras the search consults, 1 to 4 (1: the seed's nearest camera).
        tol: relative depth tolerance for edge and occlusion tests.
        occlusion: leave out cameras whose own depth shows an occluder.
        cubic: in the depth-mode blend, the weight of the Catmull-Rom sample over the bilinear
            one where a camera's footprint is clean (1: Catmull-Rom, 0: bilinear; the Player
            sets it from the capture's noise, ``lfplay.playback.noise``).
    """

    near: float
    far: float
    steps: int = 8
    bisect: int = 8
    cams: int = 4
    tol: float = 0.03
    occlusion: bool = True
    cubic: float = 1.0
