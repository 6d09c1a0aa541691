"""Depth reuse across consecutive poses: the session fast path of depth-based focusing.

A :class:`TemporalDepth` keeps the depth of the last frame it rendered. For the next pose it
splats that depth into the new view (``kernels/temporal.py``) and launches the depth kernel
with the prior: a pixel whose prior brackets a surface of the nearest camera's depth
refines it with a short bisection; every other pixel (disocclusions, moved edges, a
surface that moved in a new frame of an animated asset) runs the full search. A quarter of
the pixels (even rows and columns) search first, checking their priors against the frame's
own depth maps, and the rest take their neighbours' mean depth where it is smooth and
agrees with their own prior (``coarse``; else they search too). A first frame (no last one)
on a planar rig is ``render_single``'s coarse to fine. Colour is never reused: every pose
is blended in full.

Its frames differ from the full single-frame render's; ``tests/playback/test_temporal.py``
bounds the difference and ``benchmarks/realtime.py`` reports it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from lfplay.geometry.camera import Intrinsics
from lfplay.geometry.pose import Pose
from lfplay.errors import Error
from lfplay.parallel import bands, run_tasks
from lfplay.playback.search_settings import SearchSettings
from lfplay.playback.state import warp

# relative half-width of the bracket around the reprojected depth, and its bisection steps:
# at 90 Hz a head moving 0.5 m/s moves 5.6 mm a frame, so depths change by well under 1 %
# except at edges, which the bracket check sends to the full search
BRACKET = 0.04
# (4 steps halve the 4 % bracket to 0.25 % of t; more steps cost time for little change)
REFINE_STEPS = 4
# pixels a thread of the planar run-form kernel renders (kernels/temporal.py _make_runs)
RUN_SPAN = 32
# a frame with no last one starts from the grid of every 4th row and column where its short
# side has at least this many pixels, else from every 2nd: the first grid keeps at least 128
# samples across (a seeded pixel's neighbours are then as near in angle as at 256 pixels from
# every 2nd; a sparser first grid lost detail between its samples, e.g. strings of small lights)
COARSER_SIDE = 512


@dataclass
class TemporalStats:
    """Of the last frame: ``full_fraction`` of pixels that ran the full search (1.0 on a first
    frame), ``coarse_fraction`` of pixels whose depth came from the coarse grid (no search)."""

    frames: int = 0
    full_fraction: float = 1.0
    coarse_fraction: float = 0.0


class TemporalDepth:
    """Renders depth-focused frames of consecutive poses, each search seeded by the last frame.

    One per eye (a stereo session keeps two). ``supports(state, search)`` says where it applies
    (planar and sphere assets with per-camera depth, not depth proxies); elsewhere callers
    render as usual. ``bracket``: the prior's relative half-width; ``steps``: its bisection
    steps; ``coarse``: the two-pass frame (module docstring) wherever a last frame seeds
    this one; ``first_coarse``: a frame with no last one coarse to fine (``render_single``'s)
    rather than every pixel's full search (a Session's full refinement pass wants the latter).
    """

    def __init__(self, bracket: float = BRACKET, steps: int = REFINE_STEPS, coarse: bool = True,
                 first_coarse: bool = True):
        self.bracket = float(bracket)
        self.steps = int(steps)
        self.coarse = bool(coarse)
        self.first_coarse = bool(first_coarse)
        self._prev = None  # (state, pose, k, the search's t along the ray (wp array), status)
        self.stats = TemporalStats()

    def reset(self) -> None:
        self._prev = None

    @property
    def has_history(self) -> bool:
        """Whether a last frame is kept to seed the next one."""
        return self._prev is not None

    @property
    def last_pose(self) -> Pose | None:
        """The pose of the last frame it rendered (None: none kept)."""
        return None if self._prev is None else self._prev[1]

    @staticmethod
    def supports(state, search: SearchSettings | None) -> bool:
        return (search is not None and state.surface.kind in ("plane", "sphere") and state.has_depth
                and not getattr(state, "proxies", None))

    def render(self, state, pose: Pose, k: Intrinsics, *, alpha: float, s: float, search: SearchSettings, threads=None):
        """(rgb, depth, coverage) of ``pose`` as ``state.render(..., focus="depth")`` would give them.

        Raises ``lfplay.Error`` where ``supports`` says no (no search settings, no per-camera
        depth, depth proxies, another rig kind): ``state.render`` renders those."""
        if not self.supports(state, search):
            why = ("no search settings" if search is None else "its depth proxies (the full render searches them)"
                   if getattr(state, "proxies", None) else "no per-camera depth" if not state.has_depth
                   else f"a {state.surface.kind!r} rig")
            raise Error(f"TemporalDepth.render: this asset's frames cannot be seeded ({why}); use state.render(..., "
                        "focus='depth')")
        wp = warp()
        from lfplay.kernels import temporal as kt

        dev = state.device
        h, w = k.height, k.width
        prior = wp.full((h, w), 1.0e30, dtype=float, device=dev)
        sky = wp.zeros((h, w), dtype=wp.int8, device=dev)
        prev = self._prev
        seeded = prev is not None and prev[0].device == dev and np.allclose(prev[0].origin, state.origin)
        if seeded:
            _, ppose, pk, pdepth, pstatus = prev
            pr = kt.Prior()
            pr.origin = wp.vec3(*(ppose.position - state.origin).astype(np.float32))
            pr.rot = wp.mat33(*ppose.rotation.astype(np.float32).reshape(-1))
            pr.k = wp.vec4(*pk.vector().astype(np.float32))
            view = state._view(pose, k, 0)
            # the splat's nearest-wins writes cross bands and Warp's CPU atomics are not atomic
            # across threads: on the CPU each thread splats its band of the last frame's rows
            # into its own prior, and the nearest of them is taken (deterministic)
            n = min(state._threads(threads), 4)
            outs = [(prior, sky)] + [(wp.full((h, w), 1.0e30, dtype=float, device=dev),
                                      wp.zeros((h, w), dtype=wp.int8, device=dev)) for _ in range(n - 1)]
            spans = bands(pk.height, n)

            def splat(q):
                r0, r1 = spans[q]
                wp.launch(kt.splat_depth, dim=(r1 - r0, pk.width), inputs=[pr, pdepth, pstatus, view, w, h, r0],
                          outputs=list(outs[q]), device=dev)

            run_tasks(splat, len(spans))
            rows = bands(h, len(spans))

            def merge(q):  # the new view's rows in bands, each taking the min over the splats
                r0, r1 = rows[q]
                for p2, s2 in outs[1:len(spans)]:
                    wp.launch(kt.merge_prior, dim=(r1 - r0, w), inputs=[p2, s2, r0], outputs=[prior, sky], device=dev)

            if len(spans) > 1:
                run_tasks(merge, len(rows))
        status = wp.empty((h, w), dtype=wp.int8, device=dev)
        search_t = wp.empty((h, w), dtype=float, device=dev)
        out = state._outputs(k)
        occ = bool(search.occlusion and state.has_depth)
        kind = state.surface.kind
        rig = state.rig if kind == "plane" else state.lookup(alpha)[1]
        # two passes wherever a last frame seeds this one (the grid's pixels, then the rest from
        # them): on a new asset frame too, whose grid pixels confirm their priors against its own
        # depth before the rest take their mean; with no last frame, on a planar rig, coarse to
        # fine (``render_single``'s): the coarser grid's full search, the coarse grid's other
        # pixels seeded by it, the rest seeded by the coarse grid
        first = (4, 5, 3) if min(h, w) >= COARSER_SIDE else (1, 3)
        phases = ((1, 2) if self.coarse and seeded else first if self.coarse and self.first_coarse and kind == "plane"
                  else (0,))
        run = kind == "plane" and state.run_form  # the state's choice (the CPU's): a thread per run
        # of pixels, the cameras listed once a run (the same frames)
        kern = kt.render_depth_prior_runs[occ] if run else kt.render_depth_prior[(kind, occ)]
        kw = dict(span=RUN_SPAN) if run else {}
        head = [rig, state.colour, state.depth, state._search(search), float(alpha), float(s), prior, sky, self.bracket,
                self.steps]
        for ph in phases[:-1]:
            state._launch(kern, pose, k, head + [ph, status, search_t], threads, out=out, finish=False, **kw)
        rgb, depth, cov = state._launch(kern, pose, k, head + [phases[-1], status, search_t], threads, out=out, **kw)
        self._prev = (state, pose, k, search_t, status)
        self.stats.frames += 1
        # per pixel of the last frame: 0 refined from the prior, 1 full search, 2 no surface
        # (confirmed by the nearest camera), 3 no surface (full search), 4 a surface and 6 no
        # surface from the coarse grid
        self.status = status.numpy()
        # statuses 1 and 3 (the full search) are the odd ones, 4 and 6 have bit 2 (a tenth of
        # np.isin's time here)
        n = max(1, self.status.size)
        self.stats.full_fraction = float(np.count_nonzero(self.status & 1)) / n
        self.stats.coarse_fraction = float(np.count_nonzero(self.status & 4)) / n
        return rgb, depth, cov



def render_single(state, pose: Pose, k: Intrinsics, *, alpha: float, s: float, search: SearchSettings,
                  threads=None, bracket: float = BRACKET, steps: int = REFINE_STEPS):
    """(rgb, depth, coverage) of one depth-focused frame with no last frame to seed it, coarse to
    fine: the pixels of rows and columns that are multiples of 4 (a sixteenth) run the full
    search; then the other pixels of even rows and columns (three sixteenths), then the rest,
    each seeded by the grid before it (a frame under COARSER_SIDE pixels on its short side
    starts from the even rows and columns, a quarter): a pixel whose two or four neighbours on that grid found
    a surface at depths that agree to ``bracket`` refines their mean in that narrow bracket (its
    nearest camera marching up to the bracket first, so that a thin surface in front of it is
    not lost), one whose neighbours all found none has that confirmed by its nearest cameras,
    and the rest (edges between the neighbours) run the full search (``kernels/temporal.py``,
    phases 4, 5, 3). The blend is the full one. Where ``TemporalDepth.supports`` says no,
    ``state.render(..., focus="depth")``."""
    if not (TemporalDepth.supports(state, search) and state.surface.kind == "plane"):
        return state.render(pose, k, focus="depth", alpha=alpha, s=s, search=search, threads=threads)
    return TemporalDepth(bracket, steps).render(state, pose, k, alpha=alpha, s=s, search=search, threads=threads)
