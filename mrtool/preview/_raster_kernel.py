"""Numba kernel behind :func:`mrtool.preview.raster.rasterise` (never called directly)."""

import math

import numba as nb


@nb.njit(cache=True, nogil=True)
def raster_kernel(sx, sy, zc, tris, near, tol, tri_id, zbuf):
    """Nearest triangle per pixel centre; zbuf holds 1/z (0 = empty, larger is nearer).

    Triangles are drawn from both sides (the relief kernel flips the frame of a back face), with an
    inclusive edge test so shared edges leave no crack.
    """
    h, w = tri_id.shape
    for f in range(tris.shape[0]):
        a = tris[f, 0]
        b = tris[f, 1]
        c = tris[f, 2]
        if zc[a] < near or zc[b] < near or zc[c] < near:
            continue
        x0 = sx[a]
        y0 = sy[a]
        x1 = sx[b]
        y1 = sy[b]
        x2 = sx[c]
        y2 = sy[c]
        area = (x1 - x0) * (y2 - y0) - (x2 - x0) * (y1 - y0)
        if area == 0.0 or not math.isfinite(area):
            continue
        inv_area = 1.0 / area
        jmin = max(0, int(math.ceil(min(x0, x1, x2) - 0.5)))
        jmax = min(w - 1, int(math.floor(max(x0, x1, x2) - 0.5)))
        imin = max(0, int(math.ceil(min(y0, y1, y2) - 0.5)))
        imax = min(h - 1, int(math.floor(max(y0, y1, y2) - 0.5)))
        iz0 = 1.0 / zc[a]
        iz1 = 1.0 / zc[b]
        iz2 = 1.0 / zc[c]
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
