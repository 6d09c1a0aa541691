"""The kernel state of one asset frame, by parameterisation: a frame's colour and depth uploaded
for the kernels of its surface kind (``PlanarState``, ``SphereState``)."""

from __future__ import annotations

import numpy as np

from lfplay.device import DEFAULT_DEVICE
from lfplay.errors import Error
from lfplay.playback.planar import PlanarState
from lfplay.playback.sphere import SphereState

# asset surface kind -> builder(asset, colour, depth) of its kernel state; a new
# parameterisation is one entry here (and its state class)
STATES = {
    "plane": lambda a, colour, depth, device: PlanarState(a.surface, a.cameras, colour, depth, a.proxies,
                                                             a.load_proxy_depth(), device=device),
    "sphere": lambda a, colour, depth, device: SphereState(a.surface, a.cameras, colour, depth, device=device),
}


def make_state(asset, colour: np.ndarray, depth, device: str = DEFAULT_DEVICE):
    """Upload one frame of ``asset`` to ``device`` for the kernels of its parameterisation (see ``STATES``)."""
    kind = asset.surface.kind
    if kind not in STATES:
        raise Error(f"{asset.path}: parameterisation {kind!r} is not supported")
    return STATES[kind](asset, colour, depth, device)
