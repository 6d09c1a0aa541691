"""lfplay: light-field playback of path-traced scenes from any head pose.

    import lfplay
    player = lfplay.open("path/to/asset")
    pose = lfplay.Pose.look_at(eye=(0.1, 0.0, 1.5), target=(0, 0, 0), up=(0, 1, 0))
    frame = player.render(pose, width=512, height=512, fov_y_deg=40.0, focus="depth", t=0.0)
    frame.rgb, frame.depth, frame.coverage

The names below are imported on first use (``import lfplay`` loads neither Warp nor PyAV, so
``lfplay --help`` stays quick); ``from lfplay import X`` works as usual.
"""

import importlib

from lfplay.errors import Error

__version__ = "0.1.0"

# public name -> the module that defines it
_LAZY = {
    "Camera": "lfplay.geometry.camera", "Intrinsics": "lfplay.geometry.camera",
    "Pose": "lfplay.geometry.pose", "StereoRig": "lfplay.geometry.pose",
    "FOCUS_MODES": "lfplay.playback.settings", "Frame": "lfplay.playback.player", "Player": "lfplay.playback.player",
    "open": "lfplay.playback.player",
    "CameraPath": "lfplay.geometry.paths", "load_path": "lfplay.geometry.paths",
    "RenderSettings": "lfplay.playback.settings",
    "Session": "lfplay.playback.session", "SessionStats": "lfplay.playback.session",
    "composite": "lfplay.playback.compositing",
}

__all__ = ["Error", *_LAZY]


def __getattr__(name):
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module 'lfplay' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__():
    return sorted(set(globals()) | set(_LAZY))
