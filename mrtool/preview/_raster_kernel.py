"""Numba kernel behind :func:`mrtool.preview.raster.rasterise` (never called directly)."""

import math

import numpy as np

from mrtool import jit as _jit
from mrtool.threads import import_numba

nb = import_numba()
_jit.watch()   # a compilation is announced on a terminal and timed apart (issue 13)


@nb.njit(cache=True, nogil=True)
def _raster_tri(x0, y0, iz0, x1, y1, iz1, x2, y2, iz2, f, tol, tri_id, zbuf):
    """Draw one screen-space triangle: pixel centres inside it (inclusive edges) whose interpolated
    1/z is nearer than the z-buffer's get triangle index f."""
    h, w = tri_id.shape
    area = (x1 - x0) * (y2 - y0) - (x2 - x0) * (y1 - y0)
    if area == 0.0 or not math.isfinite(area):
        return
    inv_area = 1.0 / area
    jmin = max(0, int(math.ceil(min(x0, x1, x2) - 0.5)))
    jmax = min(w - 1, int(math.floor(max(x0, x1, x2) - 0.5)))
    imin = max(0, int(math.ceil(min(y0, y1, y2) - 0.5)))
    imax = min(h - 1, int(math.floor(max(y0, y1, y2) - 0.5)))
    for i in range(imin, imax + 1):
        py = i + 0.5
        for j in range(jmin, jmax + 1):
            px = j + 0.5
            w0 = ((x1 - px) * (y2 - py) - (x2 - px) * (y1 - py)) * inv_area
            w1 = ((x2 - px) * (y0 - py) - (x0 - px) * (y2 - py)) * inv_area
            w2 = 1.0 - w0 - w1
            if w0 < -tol or w1 < -tol or w2 < -tol:
                continue
            iz = w0 * iz0 + w1 * iz1 + w2 * iz2
            if iz > zbuf[i, j]:
                zbuf[i, j] = iz
                tri_id[i, j] = f


@nb.njit(cache=True, nogil=True)
def raster_kernel(xc, yc, zc, tris, tanx, tany, near, tol, tri_id, zbuf):
    """Nearest triangle per pixel centre; zbuf holds 1/z (0 = empty, larger is nearer).

    xc, yc, zc: camera-space vertex coordinates (right, up, forward). Triangles are drawn from both
    sides (the relief kernel flips the frame of a back face), with an inclusive edge test so shared
    edges leave no crack. A triangle crossing the near plane z = near is clipped against it (the
    part in front is drawn, fanned into at most two triangles), so close-ups keep their foreground.
    """
    h, w = tri_id.shape
    px = np.empty(4)
    py = np.empty(4)
    pz = np.empty(4)
    sx = np.empty(4)
    sy = np.empty(4)
    iz = np.empty(4)
    for f in range(tris.shape[0]):
        n_in = 0
        for k in range(3):
            if zc[tris[f, k]] >= near:
                n_in += 1
        if n_in == 0:
            continue
        # clip the polygon against z >= near (Sutherland-Hodgman, one plane): at most 4 vertices
        m = 0
        for k in range(3):
            a = tris[f, k]
            b = tris[f, (k + 1) % 3]
            ina = zc[a] >= near
            inb = zc[b] >= near
            if ina:
                px[m] = xc[a]
                py[m] = yc[a]
                pz[m] = zc[a]
                m += 1
            if ina != inb:
                t = (near - zc[a]) / (zc[b] - zc[a])
                px[m] = xc[a] + t * (xc[b] - xc[a])
                py[m] = yc[a] + t * (yc[b] - yc[a])
                pz[m] = near
                m += 1
        for k in range(m):
            iz[k] = 1.0 / pz[k]
            sx[k] = (px[k] * iz[k] / tanx + 1.0) * 0.5 * w
            sy[k] = (1.0 - py[k] * iz[k] / tany) * 0.5 * h
        for k in range(1, m - 1):
            _raster_tri(sx[0], sy[0], iz[0], sx[k], sy[k], iz[k], sx[k + 1], sy[k + 1], iz[k + 1],
                        f, tol, tri_id, zbuf)
