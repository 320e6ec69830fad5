"""Z-buffer rasteriser: which triangle each pixel centre sees.

The kernel only finds the nearest triangle per pixel; the relief kernel intersects the pixel's ray with
that triangle in 3-D (exact perspective-correct barycentrics, also one pixel to the right and below,
for texture derivatives), so nothing but a triangle index per pixel is stored.
"""

from __future__ import annotations

import numpy as np

from mrtool import threads
from mrtool.preview.camera import length

#: Near clipping distance as a fraction of the eye-to-target distance: triangles are clipped there
#: (nothing nearer than a thousandth of the viewing distance is drawn).
NEAR_FRACTION = 1e-3
#: Inclusive edge test tolerance (barycentric units): pixel centres exactly on a shared edge are
#: claimed by both triangles and the z-test picks one, so no crack appears between them.
EDGE_TOLERANCE = 1e-9


def camera_coords(positions: np.ndarray, cam) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Vertex coordinates in the camera frame: right, up, forward (view depth)."""
    r, u, f = cam.basis()
    rel = positions - cam.eye
    return rel @ r, rel @ u, rel @ f


def rasterise(positions: np.ndarray, triangles: np.ndarray, cam) -> np.ndarray:
    """Triangle index per pixel ((H, W) int32, -1 where no triangle): the kernel in
    ``mrtool/_native/raster.c`` (z-buffer of 1/z, inclusive edges, near-plane clipping)."""
    from mrtool._native import raster as K

    xc, yc, zc = camera_coords(np.asarray(positions, float), cam)
    tx, ty = cam.tan_half()
    near = NEAR_FRACTION * length(cam.target - cam.eye)
    tri_id = np.full((cam.height, cam.width), -1, np.int32)
    zbuf = np.zeros((cam.height, cam.width), np.float64)
    K.raster(np.ascontiguousarray(xc, np.float64), np.ascontiguousarray(yc, np.float64),
             np.ascontiguousarray(zc, np.float64), np.ascontiguousarray(triangles, np.int32),
             float(tx), float(ty), near, EDGE_TOLERANCE, tri_id, zbuf, threads.current())
    return tri_id
