"""``lfplay view``: fly through a light field in the browser.

    from lfplay.viewer import Viewer
    viewer = Viewer(lfplay.open("scene.lf"), port=8080, size=(512, 512))
    print(viewer.url)           # open it in a browser; each tab gets its own camera
    viewer.stop()

Built on viser (the optional extra ``pip install -e '.[viewer]'``). Importing this package
imports neither viser nor the renderer (the CLI registers ``view`` from it); only starting a
Viewer does.
"""

__all__ = ["PathRecorder", "Viewer", "check_port", "pose_from_viser", "viser_from_pose"]


def __getattr__(name):
    if name in ("Viewer", "check_port"):
        from lfplay.viewer import app

        return getattr(app, name)
    if name in ("PathRecorder", "pose_from_viser", "viser_from_pose"):
        from lfplay.viewer import convert

        return getattr(convert, name)
    raise AttributeError(f"module 'lfplay.viewer' has no attribute {name!r}")
