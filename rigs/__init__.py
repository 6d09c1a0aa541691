"""Rig presets (JSON files beside this module) and capture scripts. Imported as ``lfplay.rigs``."""

from __future__ import annotations

import json
from importlib import resources


def preset_names() -> list[str]:
    """Names of the rig presets shipped in ``rigs/`` (file names without ``.json``)."""
    return sorted(p.name[:-5] for p in resources.files(__name__).iterdir() if p.name.endswith(".json"))


def preset(name: str) -> dict:
    """The rig preset ``name`` as a dict (the rig JSON format, see ``lfplay.geometry.rig``)."""
    from lfplay.errors import Error

    f = resources.files(__name__) / f"{name}.json"
    if not f.is_file():
        raise Error(f"rig preset {name!r}: not found; known presets: {', '.join(preset_names())}")
    return json.loads(f.read_text())
