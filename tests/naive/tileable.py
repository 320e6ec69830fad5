"""The periodic component of Moisan's periodic-plus-smooth decomposition, by its definition: a dense
linear solve (tests only; maps of a few dozen texels).

p is the image whose wrapped 5-point Laplacian equals the free one of u (the Laplacian over the
neighbours inside the image only), with u's mean. Both Laplacians are built texel by texel as
dense matrices, and the system, with one more row pinning the mean, is solved by least squares. No
Fourier transform, no border image: nothing shared with mrtool.maps.periodic_component.
"""

from __future__ import annotations

import numpy as np


def _laplacians(h, w):
    """Dense matrices of the wrapped and the free (inside neighbours only) 5-point Laplacians."""
    n = h * w
    wrapped = np.zeros((n, n))
    free = np.zeros((n, n))
    for r in range(h):
        for c in range(w):
            i = r * w + c
            for dr, dc in ((-1, 0), (1, 0), (0, -1), (0, 1)):
                rr, cc = r + dr, c + dc
                j = (rr % h) * w + cc % w
                wrapped[i, j] += 1.0
                wrapped[i, i] -= 1.0
                if 0 <= rr < h and 0 <= cc < w:
                    free[i, j] += 1.0
                    free[i, i] -= 1.0
    return wrapped, free


def periodic_reference(u):
    """Moisan's definition, solved directly: the p with wrapped Laplacian(p) = free Laplacian(u) and
    mean(p) = mean(u) (the wrapped Laplacian's null space is the constants, pinned by the mean row)."""
    h, w = u.shape
    wrapped, free = _laplacians(h, w)
    a = np.vstack([wrapped, np.ones((1, h * w)) / (h * w)])
    b = np.concatenate([free @ u.ravel(), [u.mean()]])
    p, *_ = np.linalg.lstsq(a, b, rcond=None)
    return p.reshape(h, w)


def tileable_reference(u):
    """What mrtool.maps.periodic_component returns, from its definition: Moisan's periodic component
    of u less that of the plane R whose jumps across the borders are u's mean jumps, plus R's mean
    (R(row, col) = J_t row / (H - 1) + J_s col / (W - 1); P is linear, so this is P(u - R) + mean(R)).
    A ramp is its own R and comes out flat."""
    h, w = u.shape
    jt = (u[-1, :] - u[0, :]).mean() if h > 1 else 0.0
    js = (u[:, -1] - u[:, 0]).mean() if w > 1 else 0.0
    plane = (jt * np.arange(h)[:, None] / max(h - 1, 1) + js * np.arange(w)[None, :] / max(w - 1, 1)) * np.ones((h, w))
    return periodic_reference(u - plane) + plane.mean()
