"""The triangle each pixel centre sees, by brute force: every pixel's centre ray against every
triangle (tests only; a tiny mesh and image).

The ray through pixel (i, j) is eye + z (f + x tan_x r + y tan_y u), x = 2 (j + 0.5) / W - 1,
y = 1 - 2 (i + 0.5) / H, with (r, u, f) the camera's right, up and forward axes, so its parameter z
is the view depth. A triangle is hit where the ray meets its plane with all three barycentric
weights >= 0 (solved as a 3 x 3 linear system) and z >= the near plane; the pixel sees the hit
of least z. No screen-space edge functions, no clipping, no z-buffer: nothing shared with
mrtool.preview.raster.
"""

from __future__ import annotations

import numpy as np


def raster_reference(positions, triangles, cam, near, *, margin=1e-6):
    """(tri_id (H, W) int32, -1 = nothing; unsure (H, W) bool).

    ``unsure`` marks pixels whose answer rounding could change: the winning hit lies within
    ``margin`` (barycentric units) of its triangle's edge or (relative) of the near plane, or a
    second triangle's hit is within ``margin`` (relative) of its depth, or a triangle missed by
    less than ``margin`` would have won.
    """
    p = np.asarray(positions, float)
    tris = np.asarray(triangles, np.int64)
    r, u, f = cam.basis()
    tx, ty = cam.tan_half()
    h, w = cam.height, cam.width
    tri_id = np.full((h, w), -1, np.int32)
    unsure = np.zeros((h, w), bool)
    for i in range(h):
        for j in range(w):
            d = f + (2.0 * (j + 0.5) / w - 1.0) * tx * r + (1.0 - 2.0 * (i + 0.5) / h) * ty * u
            hits = []   # (z, triangle, smallest barycentric weight)
            for k, (a, b, c) in enumerate(tris):
                m = np.column_stack([d, p[a] - p[b], p[a] - p[c]])
                if abs(np.linalg.det(m)) < 1e-14:
                    continue   # the ray runs along the triangle's plane
                z, beta, gamma = np.linalg.solve(m, p[a] - cam.eye)
                weight = min(1.0 - beta - gamma, beta, gamma)
                if weight >= -margin and z >= near * (1 - margin):
                    hits.append((z, k, weight))
            inside = [hit for hit in hits if hit[2] >= 0.0 and hit[0] >= near]
            if not inside:
                unsure[i, j] = bool(hits)
                continue
            z, k, weight = min(inside)
            tri_id[i, j] = k
            rivals = [hit for hit in hits if hit[1] != k and hit[0] <= z * (1 + margin)]
            unsure[i, j] = weight < margin or z < near * (1 + margin) or bool(rivals)
    return tri_id, unsure
