"""The knobs of depth estimation (``EstimateSettings``), shared by every stage of
``lfplay.depth``: the sweep reads the cost's truncations, the filter its radius, the
propagation its band and reach, and :mod:`lfplay.depth.estimate` the rest."""

from __future__ import annotations

from dataclasses import dataclass


MAX_NEIGHBOURS = 16  # the kernel's limit (lfplay.kernels.depth_estimate.MAX_NEIGHBOURS)


@dataclass
class EstimateSettings:
    """Knobs of the estimate (defaults used by ``--depth estimate``).

    Attributes:
        neighbours: cameras matched against each reference (up to 16).
        spread: 0, the nearest centres; > 0, spread over directions within ``spread`` times
            the nearest distance (``neighbours``).
        keep: neighbours' costs averaged per pixel and plane (the smallest); 0: half of them.
        planes: planes of the full sweep at the coarsest level (0: from the disparity span,
            half a pixel per plane at the farthest neighbour, 32..128).
        tau_c, tau_g, alpha: truncations of the colour and gradient terms, and their mix.
        radius: guided-filter radius in pixels at full resolution (0: 9 px at 512 px, scaled
            with the image); each level scales it with its size.
        eps: guided-filter regulariser.
        max_size: views whose shorter side is larger are estimated downscaled to about this
            size (box filter), and the depth upsampled (bilinear in inverse depth).
        coarse_size: the full sweep runs on views halved while their shorter side stays at
            least this (a pyramid of box-filtered halvings); each finer level then matches only
            ``band`` planes per pixel around the coarser estimate. 0: one full sweep at full
            resolution (no pyramid).
        band: planes per pixel of a band (odd, at least 3): a camera seeded by its estimated
            neighbours' depth, and each finer pyramid level. The seed is within a plane or two
            almost everywhere; a wider band only adds wrong minima to choose from.
        band_step: their spacing, in pixels of that level at the farthest neighbour.
        refine_neighbours: neighbours in the band (0: ``neighbours``): the nearest of the full
            sweep's. Around a seed the cost needs to tell apart only a few nearby planes, not
            the whole range, so the nearest few neighbours do (the band's cost is per
            neighbour).
        propagate: :func:`estimate_depth` seeds each camera with its estimated neighbours'
            depth and matches only the band (``lfplay.depth.propagate``); False: the full sweep for every
            camera.
        reach: a camera whose nearest estimated camera is farther than ``reach`` times its own
            nearest-neighbour distance gets the full sweep instead.
        lanes: cameras matched at once, each on a thread of its own (``propagate``): a
            camera's sources come from earlier waves of ``lanes`` cameras
            (``lfplay.depth.propagate.waves``), so the result depends on this setting, never on
            the machine's core count. 1 (the default): one camera after another, each seeded
            by its two nearest estimated cameras; in a wave a camera's partner, often its
            nearest, cannot be its source, and the farther sources cost accuracy at occlusions.
    """

    neighbours: int = 8
    spread: float = 2.9
    keep: int = 0
    planes: int = 0
    tau_c: float = 7.0 / 255.0
    tau_g: float = 2.0 / 255.0
    alpha: float = 0.9
    radius: int = 0
    eps: float = 1e-4
    max_size: int = 1024
    coarse_size: int = 0
    band: int = 5
    band_step: float = 0.5
    refine_neighbours: int = 4
    propagate: bool = True
    reach: float = 1.5
    lanes: int = 1
