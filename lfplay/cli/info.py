"""``lfplay info``: what an asset holds, in lines of text."""

from __future__ import annotations


def describe_asset(path) -> str:
    """The text of ``lfplay info``."""
    from lfplay.asset.reader import read_asset

    asset = read_asset(path)
    m = asset.manifest
    cams = asset.cameras
    w, h = asset.tile
    lines = [f"asset: {asset.path}"]
    lines.append(f"rig: {asset.rig_kind} ({asset.rig_spec.get('kind', 'n/a')}"
                 + (f", {asset.rig_spec['format']}" if "format" in asset.rig_spec else "") + ")")
    lines.append(f"cameras: {len(cams)}")
    fovs = sorted({round(c.intrinsics.fov_y_deg, 3) for c in cams})
    lines.append(f"tile: {w}x{h} px (vertical fov {fovs[0]:g}" + (f"..{fovs[-1]:g}" if len(fovs) > 1 else "") + " deg)")
    rows = -(-len(cams) // asset.columns)
    lines.append(f"atlas: {asset.columns}x{rows} tiles ({asset.columns * w}x{rows * h} px)")
    dur = asset.frames / asset.fps
    lines.append(f"frames: {asset.frames} at {asset.fps:g} fps ({dur:.3g} s)" if asset.frames > 1
                 else f"frames: 1 (static), {asset.fps:g} fps")
    col = m.get("color", {})
    vid = (f" ({col.get('codec')} {col.get('pix_fmt')}, crf {col.get('crf')}, {col.get('file')})"
           if asset.color_encoding == "video" and asset.groups is None else "")
    lines.append(f"colour: {asset.color_encoding}{vid}, {asset.color_space}")
    if asset.groups is not None:  # camera groups, each its own streams (lfplay.asset.groups)
        gm = m.get("groups", {})
        lv = gm.get("level", {})
        g0 = asset.groups[0]
        lines.append(f"camera groups: {len(asset.groups)} ({gm.get('split')} split within {lv.get('name')}; "
                     f"colour {g0.color.get('codec')} {g0.color.get('pix_fmt')}"
                     + (f", depth {g0.depth.get('codec')} {g0.depth.get('pix_fmt')}" if g0.depth else "") + ")")
        for g in asset.groups[:16]:
            lines.append(f"  {g.name}: {len(g.cameras)} cameras, {g.color['width']}x{g.color['height']} px, "
                         f"{g.color_file.stat().st_size / 1e6:.3g} MB colour"
                         + (f", {g.depth_file.stat().st_size / 1e6:.3g} MB depth" if g.depth_file else ""))
        if len(asset.groups) > 16:
            lines.append(f"  ... {len(asset.groups) - 16} more")
    d = m.get("depth")
    q = (d or {}).get("quantisation")
    qs = (f", {q.get('bits')}-bit {q.get('kind')} depth, max relative error {q.get('max_rel_error', 0):.2g}"
          if isinstance(q, dict) else "")
    lines.append(f"depth: {d.get('kind', 'z')}-depth, {d.get('encoding')}{qs}, {d.get('units', 'm')}" if d else "depth: none")
    if asset.proxies:
        lines.append(f"depth proxies: {len(asset.proxies)} ({', '.join(p.name or '?' for p in asset.proxies)})")
    dr = asset.depth_range
    lines.append(f"depth range: {dr[0]:.4g} .. {dr[1]:.4g}" if dr else "depth range: n/a")
    s = asset.surface
    if s.kind == "plane":
        lines.append(f"surface: plane, origin {[round(v, 4) for v in s.origin.tolist()]}, "
                     f"normal {[round(v, 4) for v in s.normal.tolist()]}")
    else:
        lines.append(f"surface: sphere facing {s.facing}, centre {[round(v, 4) for v in s.center.tolist()]}, "
                     f"radius {s.radius:.4g}")
    from lfplay.playback.focus import default_focus  # the manifest only: no decode, no search

    fd, src = default_focus(asset)
    lines.append(f"focus distance: {fd:.4g} (from {src})")
    refs = asset.references
    lines.append(f"references: {len(refs)}" + (f" ({', '.join(r.name for r in refs[:8])}"
                                               + (", ..." if len(refs) > 8 else "") + ")" if refs else ""))
    lines.append(f"focus modes: {', '.join(asset.focus_modes)}, or a distance")
    if asset.has_depth:
        ap = m.get("depth_aperture")
        lines.append(f"depth-mode aperture: {ap['radius']:g} camera spacings, exponent {ap['exponent']:g} "
                     f"({ap['method']} on {len(ap.get('cameras', []))} held-out cameras)" if isinstance(ap, dict)
                     else "depth-mode aperture: none stored (chosen on the first depth render; lfplay tune stores it)")
        sg = m.get("noise_sigma")
        lines.append(f"colour noise: sigma {sg:.4g} of full scale (stored)" if isinstance(sg, (int, float))
                     else "colour noise: none stored (estimated on the first depth render; lfplay tune stores it)")
    pr = m.get("probes")
    if isinstance(pr, dict):  # light probes
        grid = pr.get("grid").get("shape") if isinstance(pr.get("grid"), dict) else None
        grid = grid if isinstance(grid, list) else None
        pos = pr.get("positions")
        lines.append(f"light probes: {len(pos) if isinstance(pos, list) else '?'} ("
                     + ("grid " + "x".join(map(str, grid)) if grid else str(pr.get("layout")))
                     + f", {pr.get('frames')} frame(s), {pr.get('source')})")
    imp = m.get("import")
    if isinstance(imp, dict):
        res = imp.get("residual", 0)
        res = f"{res:.3g}" if isinstance(res, (int, float)) and not isinstance(res, bool) else repr(res)
        lines.append(f"imported from: {imp.get('format')} {imp.get('source')} (surface {imp.get('surface')}, "
                     f"residual {res})")
    return "\n".join(lines)


def leftovers_note(path) -> str | None:
    """A line about the temporary folders that killed writers of ``path`` left beside it, or None."""
    from lfplay.asset.temps import leftovers
    from lfplay.asset.outputs import real_target

    target = real_target(path)
    left = leftovers(target)
    if not left:
        return None
    return (f"leftovers: {len(left)} unfinished write(s) of killed processes beside it ("
            + ", ".join(p.name for p in left[:4]) + (", ..." if len(left) > 4 else "")
            + f"); the next write to {target.name} removes them")


def cmd_info(a) -> int:
    print(describe_asset(a.asset))
    note = leftovers_note(a.asset)
    if note:
        print(note)
    return 0
