"""lfplay: light-field playback of path-traced scenes from any head pose.

    import lfplay
    player = lfplay.open("path/to/asset")
    pose = lfplay.Pose.look_at(eye=(0.1, 0.0, 1.5), target=(0, 0, 0), up=(0, 1, 0))
    frame = player.render(pose, width=512, height=512, fov_y_deg=40.0, focus="depth", t=0.0)
    frame.rgb, frame.depth, frame.coverage
"""

from lfplay.errors import Error
from lfplay.geometry.camera import Camera, Intrinsics
from lfplay.geometry.pose import Pose, StereoRig
from lfplay.playback.player import FOCUS_MODES, Frame, Player, open

__all__ = ["Camera", "Error", "FOCUS_MODES", "Frame", "Intrinsics", "Player", "Pose", "StereoRig", "open"]
__version__ = "0.1.0"
from lfplay.geometry.paths import CameraPath, load_path  # noqa: E402  (issue 3: camera paths and head traces)
from lfplay.playback.session import Session, SessionStats  # noqa: E402  (issue 3: application-loop session)

__all__ += ["CameraPath", "Session", "SessionStats", "load_path"]
from lfplay.playback.compositing import composite  # noqa: E402  (issue 16: real-time objects in a light field)

__all__ += ["composite"]
