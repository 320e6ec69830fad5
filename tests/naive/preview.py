"""Slow, obviously right references for the preview renderer's kernels (pure numpy, small inputs).

The depth field is the bilinear interpolation of texel centres, repeated toroidally; texel (row, col)
is at s = (col + 0.5) / W, t = 1 - (row + 0.5) / H (docs/conventions.md).
"""

from __future__ import annotations

import numpy as np

from tests.naive import bilinear_wrapped


def bilinear_depth(depth: np.ndarray, s, t) -> np.ndarray:
    """The bilinear, wrapped depth at texture points (s, t) (any shape)."""
    h, w = depth.shape
    rows = (1.0 - np.asarray(t, float)) * h - 0.5
    cols = np.asarray(s, float) * w - 0.5
    return bilinear_wrapped(depth.astype(np.float64), rows, cols)


def stack_depth(layers, s, t) -> np.ndarray:
    """Eq. 2: weighted mean of the layers' bilinear depths; layers = [(depth, tile, weight)]."""
    tot = sum(w for _, _, w in layers)
    return sum(w * bilinear_depth(d, np.asarray(s) * tile, np.asarray(t) * tile) for d, tile, w in layers) / tot


def brute_force_hit(layers, s0, t0, sd, td, steps: int = 4000, bisections: int = 40) -> np.ndarray:
    """First depth d in [0, 1] where the ray s0 + sd d, t0 + td d is at or below the surface.

    Tiny uniform steps in d (the ray moves at most |sd| / steps texture units per step), then
    bisection of the first bracket. Misses only features narrower than one step.
    """
    s0, t0, sd, td = (np.asarray(x, float).ravel() for x in (s0, t0, sd, td))
    d = np.linspace(0.0, 1.0, steps + 1)
    hit = np.ones(s0.shape)
    lo = np.zeros(s0.shape)
    found = np.zeros(s0.shape, bool)
    chunk = 256
    for k in range(0, steps + 1, chunk):
        dd = d[k:k + chunk][None, :]
        surf = stack_depth(layers, s0[:, None] + sd[:, None] * dd, t0[:, None] + td[:, None] * dd)
        below = dd >= surf
        first = np.where(below.any(axis=1) & ~found, below.argmax(axis=1), -1)
        for i in np.nonzero(first >= 0)[0]:
            j = k + first[i]
            hit[i] = d[j]
            lo[i] = d[j - 1] if j > 0 else 0.0
        found |= first >= 0
        if found.all():
            break
    hi = hit.copy()
    for _ in range(bisections):
        mid = 0.5 * (lo + hi)
        below = mid >= stack_depth(layers, s0 + sd * mid, t0 + td * mid)
        hi = np.where(below, mid, hi)
        lo = np.where(below, lo, mid)
    return np.where(hit == 0.0, 0.0, hi)


def ray_plane_uv(eye, dirs, z):
    """Where rays eye + lambda dir meet the plane z = const, as plane texture coordinates
    (x + 0.5, y + 0.5), and whether they meet it inside the unit square."""
    lam = (z - eye[2]) / dirs[..., 2]
    p = eye + lam[..., None] * dirs
    s = p[..., 0] + 0.5
    t = p[..., 1] + 0.5
    inside = (lam > 0) & (np.abs(p[..., 0]) <= 0.5) & (np.abs(p[..., 1]) <= 0.5)
    return s, t, inside
