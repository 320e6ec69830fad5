"""Slow, obviously right per-azimuth AO polygon sums, to check the farm's split and merge (tests).

For azimuths phi_j = 2 pi j / D, the horizon of every texel is found by brute-force marching
(tests/naive/ao.py: the bilinear, toroidal surface), r_j = cos(horizon elevation) (0 below the
horizon plane), and the polygon with vertices r_j at angles phi_j has area
1/2 sum_j sin(2 pi / D) r_j r_{j+1}. Each triangle is rounded to a fixed-point integer so that
shares over any split of the azimuths add exactly, as mrtool.ao's do; the reference uses its own,
finer unit (one area unit = 2**-40, in int64) where mrtool.ao uses 2**-28 in int32
(FIXED_SCALE in mrtool/_native/ao.c), so the two agree to rounding, not bit for bit. A share is an
`mrtool.ao.AOPartial`, so the farm's own adding code is what gets checked. Importable by the Dask
workers (no pytest here).
"""

import math

import numpy as np

from tests.naive.ao import horizon_tangents

FIXED = float(2**40)


def radius(depth, depth_scale, directions, j):
    z = depth_scale * (1.0 - np.asarray(depth, np.float64))
    tan = np.maximum(horizon_tangents(z, 2.0 * math.pi * j / directions), 0.0)
    return 1.0 / np.sqrt(1.0 + tan * tan)   # cos(atan(tan))


def naive_partial(depth, depth_scale, directions, indices):
    """The share of the azimuths `indices`: sum of round(FIXED sin(2 pi/D) r_j r_{j+1})."""
    from mrtool.ao import AOPartial

    h, w = np.shape(depth)
    wt = math.sin(2.0 * math.pi / directions)
    sums = np.zeros((h, w), np.int64)
    for j in indices:
        ra = radius(depth, depth_scale, directions, j)
        rb = radius(depth, depth_scale, directions, (j + 1) % directions)
        sums += np.floor(FIXED * wt * ra * rb + 0.5).astype(np.int64)
    return AOPartial(sums, directions, tuple(sorted(indices)), float(depth_scale))


def naive_finish(total):
    """AO from a share covering every azimuth, normalised so that a flat map gives exactly 1."""
    assert sorted(total.indices) == list(range(total.directions))
    one = math.floor(FIXED * math.sin(2.0 * math.pi / total.directions) + 0.5) * total.directions
    return (total.sums / one).astype(np.float32)
