"""Z-buffer rasteriser: which triangle each pixel centre sees.

The kernel only finds the nearest triangle per pixel; the relief kernel recomputes perspective-correct
barycentrics at the pixel centre (and one pixel to the right and below, for texture derivatives) from
the projected vertices, so nothing but a triangle index per pixel is stored.
"""

from __future__ import annotations

import numpy as np

#: Near clipping distance as a fraction of the eye-to-target distance. Triangles with a vertex closer
#: than this (or behind the eye) are skipped rather than clipped: the preview frames meshes from
#: outside, where this never happens.
NEAR_FRACTION = 1e-3
#: Inclusive edge test tolerance (barycentric units): pixel centres exactly on a shared edge are
#: claimed by both triangles and the z-test picks one, so no crack appears between them.
EDGE_TOLERANCE = 1e-9


def project(positions: np.ndarray, cam) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Screen coordinates (x right, y down, pixel units; pixel centres at +0.5) and view depth."""
    r, u, f = cam.basis()
    tx, ty = cam.tan_half()
    rel = positions - cam.eye
    xc = rel @ r
    yc = rel @ u
    zc = rel @ f
    safe = np.where(np.abs(zc) > 1e-300, zc, 1e-300)
    sx = (xc / safe / tx + 1.0) * 0.5 * cam.width
    sy = (1.0 - yc / safe / ty) * 0.5 * cam.height
    return sx, sy, zc


def rasterise(positions: np.ndarray, triangles: np.ndarray, cam) -> tuple:
    """Triangle index per pixel ((H, W) int32, -1 where no triangle) and the projected vertices."""
    from mrtool.preview._raster_kernel import raster_kernel

    sx, sy, zc = project(np.asarray(positions, float), cam)
    near = NEAR_FRACTION * float(np.linalg.norm(cam.target - cam.eye))
    tri_id = np.full((cam.height, cam.width), -1, np.int32)
    zbuf = np.zeros((cam.height, cam.width), np.float64)
    raster_kernel(sx, sy, zc, np.ascontiguousarray(triangles, np.int32), near, EDGE_TOLERANCE,
                  tri_id, zbuf)
    return tri_id, sx, sy, zc
