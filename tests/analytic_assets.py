"""Small analytic assets (no path tracer), shared by the golden-image and WebGL viewer tests:
``synthetic``'s card scene through a 5x5 planar rig, and sphere rigs facing in and out on
``lfplay.reference.sphere``'s object and room scenes."""

from __future__ import annotations

from pathlib import Path


def planar_card(folder: Path) -> Path:
    """``synthetic``'s card scene through a 5x5 rig at 48 px: ``folder/planar.lf``."""
    import synthetic

    from lfplay.asset.writer import AssetWriter
    from lfplay.geometry.rig import load_rig

    rig = load_rig({"kind": "planar", "nx": 5, "ny": 5, "spacing": [0.1, 0.1], "resolution": [48, 48],
                    "fov_y_deg": 40.0, "position": [0.0, 0.0, 2.5], "look_at": [0.0, 0.0, 0.0]})
    colour, depth = synthetic.capture(rig)
    out = folder / "planar.lf"
    with AssetWriter(out, rig.cameras, rig.surface, rig_spec=rig.spec) as w:
        w.add_frame(colour, depth)
    return out


def sphere(folder: Path, facing: str, count: int, resolution: int) -> Path:
    """A fibonacci sphere rig of ``count`` cameras at ``resolution`` px: facing "in" (radius 2,
    50 degrees) on the object scene, or "out" (radius 0.3, 90 degrees) on the room scene;
    ``folder/sphere_FACING.lf``."""
    from lfplay.asset.writer import AssetWriter
    from lfplay.geometry.rig import load_rig
    from lfplay.reference import sphere as R

    spec = {"kind": "sphere", "facing": facing, "count": count, "center": [0.0, 0.0, 0.0],
            "resolution": [resolution, resolution], "layout": "fibonacci"}
    if facing == "in":
        spec.update(radius=2.0, fov_y_deg=50.0)
        scene = R.object_scene()
    else:
        spec.update(radius=0.3, fov_y_deg=90.0)
        scene = R.room_scene()
    rig = load_rig(spec)
    colour, depth = scene.capture(rig.cameras)
    out = folder / f"sphere_{facing}.lf"
    with AssetWriter(out, rig.cameras, rig.surface, rig_spec=rig.spec) as w:
        w.add_frame(colour, depth)
    return out
