"""Record the device of every ``wp.launch``, for tests that a caller's device reaches the launches."""

from __future__ import annotations

import types

import warp as wp


class Mark(str):
    """The CPU's name, as an object of its own: a launch given the resolved device carries this
    very object; one given a literal "cpu" does not."""


def record_launches(monkeypatch, module, name: str = "resolve_device") -> types.SimpleNamespace:
    """Patch ``wp.launch`` to record each call's ``device=`` (then launch), and ``module.name``
    (the module's device resolver) to note what it is asked and answer MARK. Returns
    (mark, asked, seen)."""
    mark = Mark("cpu")
    asked, seen = [], []
    launch = wp.launch

    def recording_launch(*args, **kw):
        seen.append(kw.get("device"))
        return launch(*args, **kw)

    def resolve(device=None, what="device"):
        asked.append(device)
        return mark

    monkeypatch.setattr(wp, "launch", recording_launch)
    monkeypatch.setattr(module, name, resolve)
    return types.SimpleNamespace(mark=mark, asked=asked, seen=seen)
