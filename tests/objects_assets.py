"""Assets for the real-time-object tests, built once per test session."""

from __future__ import annotations

_CACHE: dict = {}

PROBES = "4x3x4"


def occlusion_probes(tmp_path_factory):
    """The occlusion scene through its suggested 5x5 rig (128 px tiles, as the demo's), 4 spp
    (colour barely matters here: depth is exact at any spp), with a 4x3x4 probe grid."""
    if "occlusion" not in _CACHE:
        from lfplay.capture import scenes
        from lfplay.capture.rig_capture import capture

        out = tmp_path_factory.mktemp("objects") / "occlusion-probes.lf"
        _CACHE["occlusion"] = capture("occlusion", scenes.get("occlusion").suggested_rig, out, spp=4, references=False,
                                      progress=False, probes=PROBES)
    return _CACHE["occlusion"]
