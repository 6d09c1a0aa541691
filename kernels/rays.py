"""Ray setup, the pipeline's first stage (ray setup -> intersection -> camera lookup -> depth
search -> sampling/weights -> blend -> fill): the viewer of a band of rows (``View``), the
frame row of a band's thread, pixel rays, and the pinhole projection of a world point into a
camera (which every later stage uses to look a point up in a capture camera).

Pixel coordinates: x right, y down, texel centres at +0.5; k = (fx, fy, cx, cy); a camera
looks along its -z axis.
"""

import warp as wp


@wp.func
def sensor_ray(x: float, y: float, rot: wp.mat33, k: wp.vec4) -> wp.vec3:
    """Unit world direction through pixel coordinates (x right, y down; texel centres at
    +0.5) of a camera with world_from_camera rotation ``rot`` and k = (fx, fy, cx, cy)."""
    return wp.normalize(rot * wp.vec3((x - k[2]) / k[0], -(y - k[3]) / k[1], -1.0))


@wp.func
def pixel_ray(i: int, j: int, rot: wp.mat33, k: wp.vec4) -> wp.vec3:
    """Unit world direction through the centre of pixel (row i, column j); k = (fx, fy, cx, cy)."""
    return sensor_ray(float(j) + 0.5, float(i) + 0.5, rot, k)


@wp.func
def project(p: wp.vec3, cam_pos: wp.vec3, cam_from_world: wp.mat33, k: wp.vec4) -> wp.vec3:
    """World point -> (u, v, z): pixel coordinates and z-depth (> 0 in front) in a camera."""
    q = cam_from_world * (p - cam_pos)
    z = -q[2]
    if z <= 1.0e-20:
        return wp.vec3(-1.0e9, -1.0e9, z)
    return wp.vec3(k[0] * q[0] / z + k[2], k[3] - k[1] * q[1] / z, z)


@wp.func
def in_image(uvz: wp.vec3, w: int, h: int) -> bool:
    """True when a projection lies inside the image (texel centres +- half a pixel)."""
    return uvz[2] > 0.0 and uvz[0] >= 0.0 and uvz[1] >= 0.0 and uvz[0] <= float(w) and uvz[1] <= float(h)

@wp.func
def pixel_dir(i: int, j: float, rot: wp.mat33, k: wp.vec4) -> wp.vec3:
    """The unnormalised world direction through pixel (row i, column j) (``pixel_ray``'s before
    its normalisation)."""
    return rot * wp.vec3((j + 0.5 - k[2]) / k[0], -(float(i) + 0.5 - k[3]) / k[1], -1.0)


@wp.struct
class View:
    """The viewer for one band of rows: blocks of row_block consecutive rows, row_step apart,
    from row0 (``band_row``)."""

    origin: wp.vec3  # viewer position, relative to the rig origin
    rot: wp.mat33  # world_from_camera
    k: wp.vec4  # fx, fy, cx, cy
    row0: int  # first row of this band
    row_step: int  # rows from one block's start to the next's
    row_block: int  # rows in a block


@wp.func
def block_row(row0: int, row_step: int, row_block: int, bi: int) -> int:
    """The frame row of the bi-th row of a band of blocks of row_block rows, row_step apart,
    from row0 (``lfplay.parallel.run_rows``' bands)."""
    return row0 + (bi / row_block) * row_step + bi % row_block


@wp.func
def band_row(view: View, bi: int) -> int:
    """The frame row of the band's bi-th row (``block_row``)."""
    return block_row(view.row0, view.row_step, view.row_block, bi)


@wp.func
def run_span(jb: int, span: int, width: int) -> wp.vec2i:
    """[j0, j1): the jb-th run of ``span`` pixels of a row ``width`` pixels wide (empty past it)."""
    j0 = jb * span
    return wp.vec2i(j0, wp.min(j0 + span, width))
