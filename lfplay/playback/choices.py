"""A capture's one-off choices, made from its own data once and kept: the default focus plane
(read from the manifest, ``lfplay.playback.focus``), the colour's noise (``lfplay.playback.noise``,
which sets depth mode's Catmull-Rom weight: the manifest's stored ``noise_sigma``, else
estimated on the first depth frame) and depth mode's aperture (the manifest's stored
``depth_aperture``, else cross-validated on the first depth frame, ``lfplay.playback.crossval``).

``CaptureChoices`` is the Player's part that makes them; it reads the Player's ``asset``,
``device``, ``_lock``, ``_state``, ``_groups`` and keeps ``_noise_sigma`` and ``_depth_aperture``.
"""

from __future__ import annotations

from types import SimpleNamespace

from lfplay.errors import Error
from lfplay.playback import crossval
from lfplay.playback import focus as focus_search
from lfplay.playback.noise import cubic_weight, estimate_sigma
from lfplay.playback.settings import DEFAULT_APERTURE, DEFAULT_EXPONENT, DEFAULT_ITERATIONS
from lfplay.playback.state import search_for_iterations
from lfplay.playback.states import STATES


def stored_aperture(asset) -> dict | None:
    """The manifest's ``depth_aperture`` record (checked when the asset was read) of an asset
    with per-camera depth, else None."""
    rec = asset.manifest.get("depth_aperture")
    return dict(rec) if isinstance(rec, dict) and asset.has_depth else None


def stored_sigma(asset) -> float | None:
    """The manifest's ``noise_sigma`` (checked when the asset was read), else None."""
    v = asset.manifest.get("noise_sigma")
    return float(v) if isinstance(v, (int, float)) and not isinstance(v, bool) else None


def _estimate_noise(st) -> float:
    """``estimate_sigma`` of a kernel state's colour (its depth marking what is a surface)."""
    return float(estimate_sigma(st.colour_tiles(), st.depth.numpy() if st.has_depth else None))


class CaptureChoices:
    """The Player's one-off choices of its capture (module docstring)."""

    @property
    def focus_distance(self) -> float:
        """Default focus-plane distance from the rig surface (world units), read, never searched
        for: the plane chosen by cross-validation at import, pack or ``lfplay tune`` (the
        manifest's ``focus``, ``lfplay.playback.focus``), else the manifest's ``focus_distance``
        (an older asset: the importer's own choice), else the harmonic mean of near and far."""
        return self._focus_default()[0]

    @property
    def focus_source(self) -> str:
        """Where ``focus_distance`` comes from, in words (``lfplay info`` prints it)."""
        return self._focus_default()[1]

    def _focus_default(self) -> tuple[float, str]:
        return focus_search.default_focus(self.asset)

    def choose_focus(self, progress=None) -> dict:
        """The default focus plane of frame 0 chosen by cross-validation on the capture's own
        cameras (``lfplay.playback.focus.choose``, the focus-plane default aperture): the
        manifest's ``focus`` record. ``progress(distance, psnr_db)`` is called per candidate.
        Does not change this player's ``focus_distance`` (``tune_focus`` stores the choice)."""
        # frame 0's colour (the state depth playback loads, where it is the whole rig: tune_focus
        # chooses the depth aperture from it too, and loads the frame once)
        whole = self.asset.has_depth and self.asset.groups is None
        st = self._first_state() if whole else self._state(0, need_depth=False)[0]
        colour = st.colour_tiles()
        return focus_search.choose(self.asset, colour, st.spacing, self.device, STATES[self.asset.surface.kind],
                                   DEFAULT_APERTURE * st.spacing, DEFAULT_EXPONENT, progress)

    @property
    def noise_sigma(self) -> float:
        """Estimated noise deviation of the asset's colour (``lfplay.playback.noise``): the
        manifest's ``noise_sigma`` where ``tune_focus`` stored one (no estimate), else from the
        first frame that playback loaded with depth (frame 0 when none was yet)."""
        if self._noise_sigma is None:
            self._sigma_of(self._first_state())
        return self._noise_sigma

    @property
    def depth_aperture(self) -> dict:
        """The depth-mode default aperture of this capture, chosen by cross-validation on its own
        cameras (``lfplay.playback.crossval.choose``: {"radius" (camera spacings), "exponent",
        "scores", "cameras", "pixels"}): the manifest's ``depth_aperture`` where ``tune_focus``
        stored one (no search), else chosen from the first frame depth playback loaded (frame 0
        when none was yet); {"radius": 1.5, "exponent": 4.0} for an asset without depth."""
        if self._depth_aperture is None:
            if not self.asset.has_depth:
                return {"radius": DEFAULT_APERTURE, "exponent": DEFAULT_EXPONENT}
            self._once("_depth_aperture", self.choose_depth_aperture)
        return dict(self._depth_aperture)

    def choose_depth_aperture(self) -> dict:
        """The depth-mode aperture of the first frame depth playback loaded (frame 0 when none
        was yet), chosen now by cross-validation with the default search (``crossval.choose``)
        whatever is stored: the manifest's ``depth_aperture`` record, camera names for
        ``cameras``. Does not change this player's ``depth_aperture`` (``tune_focus`` stores it)."""
        if not self.asset.has_depth:
            raise Error(f"{self.asset.path}: no per-camera depth: the depth-mode aperture is the default "
                        f"{DEFAULT_APERTURE} spacings, exponent {DEFAULT_EXPONENT:g}")
        near, far = self.asset.depth_range
        sp = search_for_iterations(near, far, DEFAULT_ITERATIONS, "march")
        st = self._first_state()
        self._set_resample(sp, st, "auto")
        return self._choose_aperture(st, sp)

    def _first_state(self):
        """The state the capture's one-off choices (noise, depth aperture) are made from: frame
        0 with depth, or for a grouped asset its fixed reference groups (``GroupedFrames``)."""
        if self.asset.groups is not None:
            return self._groups().reference_state(True)
        return self._state(0, need_depth=True)[0]

    def _once(self, attr: str, compute):
        """``self.<attr>``, computed by ``compute()`` on the first call (the first result kept
        when two threads race)."""
        if getattr(self, attr) is None:
            value = compute()
            with self._lock:
                if getattr(self, attr) is None:
                    setattr(self, attr, value)
        return getattr(self, attr)

    def _aperture_of(self, st, sp) -> dict:
        """``depth_aperture``: the stored one, else chosen once, from the kernel state ``st`` (or
        ``st()``, see ``_aperture``) on the first call."""
        # a grouped asset's reference state (made by ``st()``) has per-camera depth iff depth files
        has = self.asset.depth_files is not None if callable(st) else st.has_depth
        if not has:  # depth from proxies only: no per-camera images to hold out against
            return {"radius": DEFAULT_APERTURE, "exponent": DEFAULT_EXPONENT}
        return self._once("_depth_aperture", lambda: self._choose_aperture(st() if callable(st) else st, sp))

    def _choose_aperture(self, st, sp) -> dict:
        """``crossval.choose`` on the kernel state ``st`` (its cameras: a grouped asset's
        reference groups) with search settings ``sp``: the manifest's ``depth_aperture`` record
        (held-out cameras by name)."""
        rig = self.asset if self.asset.groups is None else SimpleNamespace(surface=self.asset.surface, cameras=st.cameras)
        spacing = st.spacing if self.asset.groups is None else self._groups().spacing
        rec = crossval.choose(rig, st.colour_tiles(), st.depth.numpy(), spacing, sp, self.device,
                              STATES[self.asset.surface.kind])
        return dict(rec, method=crossval.METHOD, cameras=[rig.cameras[i].name for i in rec["cameras"]])

    def _sigma_of(self, st) -> float:
        """``noise_sigma``, estimated once, from the kernel state ``st`` (or ``st()``) on the
        first call."""
        return self._once("_noise_sigma", lambda: _estimate_noise(st() if callable(st) else st))

    def estimate_noise(self) -> float:
        """The colour's noise estimated afresh from the state the capture's choices are made from,
        whatever the manifest stores (what ``tune_focus`` stores). Does not change ``noise_sigma``."""
        return _estimate_noise(self._first_state())

    def _aperture(self, sp, resample: str, alpha, s, st, spacing: float) -> tuple[float, float]:
        """(alpha, s) of a render: those given, else the defaults (in depth mode, ``sp`` not None,
        ``depth_aperture``'s pair, chosen together); in depth mode also sets ``sp.cubic``. ``st``:
        the state the capture's one-off choices are made from, or a function that makes it (a
        grouped asset's reference state: made only where a choice is not stored, since it holds
        a view's tiles); ``spacing``: the rig's."""
        if sp is not None:
            self._set_resample(sp, st, resample)
            if alpha is None and s is None:
                auto = self._aperture_of(st, sp)
                alpha, s = auto["radius"] * spacing, auto["exponent"]
        alpha = DEFAULT_APERTURE * spacing if alpha is None else alpha
        return alpha, DEFAULT_EXPONENT if s is None else s

    def _set_resample(self, sp, st, resample: str) -> None:
        """The depth-mode blend's Catmull-Rom weight ``sp.cubic`` for ``resample`` (RESAMPLE)."""
        sp.cubic = {"bilinear": 0.0, "bicubic": 1.0}.get(resample)
        if sp.cubic is None:
            sp.cubic = cubic_weight(self._sigma_of(st))
