"""Z-buffer rasteriser: which triangle each pixel centre sees.

The kernel only finds the nearest triangle per pixel; the relief kernel intersects the pixel's ray with
that triangle in 3-D (exact perspective-correct barycentrics, also one pixel to the right and below,
for texture derivatives), so nothing but a triangle index per pixel is stored.
"""

from __future__ import annotations

import numpy as np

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


def warm() -> None:
    """Load (or compile) the raster kernel with the signature :func:`rasterise` uses, on an empty
    image (the renderer times this as its own stage)."""
    from mrtool.preview._raster_kernel import raster_kernel

    raster_kernel(np.zeros(1), np.zeros(1), np.ones(1), np.zeros((0, 3), np.int32), 1.0, 1.0, 0.0,
                  0.0, np.full((1, 1), -1, np.int32), np.zeros((1, 1)))


def rasterise(positions: np.ndarray, triangles: np.ndarray, cam) -> np.ndarray:
    """Triangle index per pixel ((H, W) int32, -1 where no triangle)."""
    from mrtool.preview._raster_kernel import raster_kernel

    xc, yc, zc = camera_coords(np.asarray(positions, float), cam)
    tx, ty = cam.tan_half()
    near = NEAR_FRACTION * float(np.linalg.norm(cam.target - cam.eye))
    tri_id = np.full((cam.height, cam.width), -1, np.int32)
    zbuf = np.zeros((cam.height, cam.width), np.float64)
    raster_kernel(np.ascontiguousarray(xc), np.ascontiguousarray(yc), np.ascontiguousarray(zc),
                  np.ascontiguousarray(triangles, np.int32), float(tx), float(ty), near,
                  EDGE_TOLERANCE, tri_id, zbuf)
    return tri_id
