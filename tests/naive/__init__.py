"""Slow, obviously right references for mrtool's kernels (tests and, from a checkout, benchmarks).

- ``ao``: ambient occlusion by its definition (brute-force horizons over the toroidal surface);
- ``farm``: per-azimuth AO polygon shares, to check the farm's split and merge;
- ``preview``: relief-ray hits by tiny steps and bisection, ray-plane coordinates;
- ``raster``: the triangle each pixel centre sees, by a per-triangle, per-pixel ray loop.

Pure numpy, small inputs, no shortcut shared with the code they check. The one surface they share
is :func:`bilinear_wrapped`: the bilinear interpolation of texel centres, repeated toroidally
(texel (row, col) sits at s = (col + 0.5) / W, t = 1 - (row + 0.5) / H; docs/conventions.md).
Importable by Dask workers (no pytest here).
"""

from __future__ import annotations

import numpy as np


def bilinear_wrapped(z, rows, cols):
    """The bilinear surface through texel centres, toroidal: z at fractional (row, col)."""
    h, w = z.shape
    r0 = np.floor(rows)
    c0 = np.floor(cols)
    fr = rows - r0
    fc = cols - c0
    r0 = r0.astype(np.int64) % h
    c0 = c0.astype(np.int64) % w
    r1 = (r0 + 1) % h
    c1 = (c0 + 1) % w
    return ((1 - fr) * ((1 - fc) * z[r0, c0] + fc * z[r0, c1])
            + fr * ((1 - fc) * z[r1, c0] + fc * z[r1, c1]))
