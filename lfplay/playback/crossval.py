"""The depth-mode aperture, chosen by cross-validation on the capture's own cameras.

A wider virtual aperture with a flatter weight averages more cameras: less capture noise
(path-traced captures carry a lot), more bias (view-dependent shading, small registration
errors blur fine texture). Which wins is a property of the data, not of the method: noisy
path-traced captures favour a wide, flat aperture, clean renders (the HCI benchmark) the
narrow default of Cordingley 2017, section 7.4 (1.5 spacings, exponent 4). One global noise
threshold cannot tell these apart (fine texture reads as noise).

So the player asks the data: it holds out a few capture cameras, renders each one's own view
from its neighbours with every candidate aperture, and keeps the candidate with the lowest
error against the held-out image. The held-out image's own noise is independent of its
neighbours', so it adds the same constant to every candidate's expected error and the
comparison is unbiased. Pixels with no surface (sky) or outside the aperture's coverage are
left out. A wider candidate must win by ``MARGIN`` to be taken (the narrower is the safer
guess on a close call). The choice is stored in the manifest (``depth_aperture``) at import,
pack and capture time and by ``lfplay tune``; an asset without one has it made once per
player, on the first frame that depth playback loads. It applies only where the caller
leaves ``aperture_radius`` / ``aperture_exponent`` at their default (``None``); focus-plane
modes keep the seed's 1.5 / 4, where the aperture is a depth-of-field choice, not a filter.
"""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np

from lfplay.asset.depth import no_surface
from lfplay.geometry.camera import Intrinsics

METHOD = "cross-validation"  # the manifest record's ``method``
# (radius in camera spacings, exponent); the first is the seed's default and the fallback
CANDIDATES = ((1.5, 4.0), (2.0, 3.0), (2.5, 2.0), (3.0, 2.0))
HELD_OUT = 4  # cameras held out
NEIGHBOURHOOD = 3.5  # spacings: the cameras a held-out view is rebuilt from (> the widest candidate)
MARGIN = 0.05  # a wider candidate's mean squared error must be at least 5 % lower than the best so far
MIN_PIXELS = 256  # fewer scored pixels in all: keep the first candidate
WINDOW = 128  # pixels: each held-out view is scored on its centred window of at most this size


def neighbour_state(asset, pos: np.ndarray, j: int, spacing: float, colour, depth, device: str, build):
    """The kernel state of the cameras within ``NEIGHBOURHOOD`` spacings of camera ``j``
    (``pos``: every camera's centre), ``j`` left out, built by ``build(asset-like, colour,
    depth, device)`` (``lfplay.playback.states.STATES`` entry); None where fewer than two are near."""
    cams = asset.cameras
    near = np.linalg.norm(pos - pos[j], axis=1) < NEIGHBOURHOOD * spacing
    near[j] = False
    idx = np.flatnonzero(near)
    if len(idx) < 2:
        return None
    sub = SimpleNamespace(surface=asset.surface, cameras=[cams[i] for i in idx], proxies=(),
                          load_proxy_depth=lambda: None)
    return build(sub, colour[idx], None if depth is None else depth[idx], device)


def held_out(positions: np.ndarray, n: int = HELD_OUT) -> list[int]:
    """Indices of ``n`` cameras to hold out: the one nearest the rig's centroid, then each next
    the farthest from those already picked among the inner half (nearest the centroid), so
    that every pick has neighbours on all sides where the rig allows."""
    p = np.asarray(positions, np.float64)
    c = len(p)
    if c < 3:
        return []
    d = np.linalg.norm(p - p.mean(axis=0), axis=1)
    inner = np.argsort(d, kind="stable")[: max(1, (c + 1) // 2)]
    picks = [int(inner[0])]
    while len(picks) < min(n, len(inner)):
        gap = np.min(np.linalg.norm(p[inner][:, None] - p[picks][None], axis=-1), axis=1)
        picks.append(int(inner[int(np.argmax(gap))]))
    return picks


def window(k: Intrinsics, size: int = WINDOW) -> tuple[Intrinsics, tuple[int, int]]:
    """The centred ``size`` x ``size`` window of a camera's image (all of it when smaller), as
    intrinsics that render exactly those pixels, and its top-left (row, column)."""
    w, h = min(size, k.width), min(size, k.height)
    x0, y0 = (k.width - w) // 2, (k.height - h) // 2
    return Intrinsics(w, h, k.fx, k.fy, k.cx - x0, k.cy - y0), (y0, x0)


def choose(asset, colour: np.ndarray, depth: np.ndarray, spacing: float, search, device: str, build) -> dict:
    """The cross-validated depth-mode aperture of one frame. ``build(asset_like, colour, depth,
    device)`` makes a kernel state (``lfplay.playback.states.STATES`` entry), ``search`` is the
    SearchSettings depth playback uses. Returns {"radius", "exponent" (the choice), "scores"
    (mean squared error per candidate), "cameras" (held out), "pixels" (scored)}."""
    cams = asset.cameras
    pos = np.array([c.pose.position for c in cams], np.float64)
    picks = held_out(pos)
    sse = np.zeros(len(CANDIDATES))
    npx = 0
    for j in picks:
        st = neighbour_state(asset, pos, j, spacing, colour, depth, device, build)
        if st is None:
            continue
        cam = cams[j]
        k, (y0, x0) = window(cam.intrinsics)
        truth = np.asarray(colour[j, y0:y0 + k.height, x0:x0 + k.width], np.float64)
        surface = ~no_surface(np.asarray(depth[j, y0:y0 + k.height, x0:x0 + k.width]))
        outs = [st.render(cam.pose, k, focus="depth", alpha=r * spacing, s=s, search=search)
                for r, s in CANDIDATES]
        # score the pixels every candidate covers from inside its aperture (the same set for all)
        m = surface.copy()
        for _, _, cov in outs:
            m &= np.asarray(cov) >= 1.0
        if not m.any():
            continue
        for i, (rgb, _, _) in enumerate(outs):
            sse[i] += float(((np.asarray(rgb, np.float64)[m] - truth[m]) ** 2).sum())
        npx += int(m.sum())
    best = 0
    if npx >= MIN_PIXELS:
        for i in range(1, len(CANDIDATES)):
            if sse[i] < (1.0 - MARGIN) * sse[best]:
                best = i
    mse = (sse / max(npx, 1) / 3.0).tolist()
    return {"radius": CANDIDATES[best][0], "exponent": CANDIDATES[best][1], "scores": [round(x, 8) for x in mse],
            "cameras": picks, "pixels": npx}
