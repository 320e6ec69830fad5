"""Signed mean curvature of the relief surface, as a grey mask (issue 17).

Public API::

    curvature(depth, depth_scale, *, radius=DEFAULT_RADIUS) -> (H, W) float32 in [0, 1]
    mean_curvature(depth, depth_scale) -> (H, W) float64, 1 / tile widths

Conventions (docs/conventions.md): the surface is z(s, t) = depth_scale (1 - d(s, t)) in tile
widths, periodic.  Its mean curvature, signed so that convex is positive (ridges, bumps, edges:
where texturing tools put edge wear) and concave negative (pits, grooves: cavity dirt):

    kappa = -((1 + z_t^2) z_ss - 2 z_s z_t z_st + (1 + z_s^2) z_tt) / (2 (1 + z_s^2 + z_t^2)^(3/2))

(a sphere cap of radius R seen from above has kappa = 1 / R).  Derivatives are wrapped central
differences, the same ones as the normals (docs/conventions.md, Normals): z_s = (z[c+1] - z[c-1])
W / 2, z_ss = (z[c+1] - 2 z + z[c-1]) W^2, t towards row - 1, z_st from the four diagonal
neighbours.  The mask is 0.5 + kappa R / 2, clipped to [0, 1], with R = ``radius`` texels of
the map's width (radius / W tile widths): 0.5 is flat (exactly), 1 a convex radius of R or
tighter, 0 a concave one.  Error on smooth relief: second order in the texel size ((k/W)^2 / 6
relative for a sine of k radians per tile; 0.4 % at 24 texels per period).
"""

from __future__ import annotations

import numpy as np

from .errors import check_number

#: Radius of curvature (texels) that the mask saturates at (0 or 1).  1 texel: on the fixtures'
#: height maps at depth scale 0.05 (256 x 256) the mask spans 0.07 to 0.96, stone edges bright
#: and mortar dark; 4 texels saturated most of the wall (looked at in docs/ao.md's sheet).
DEFAULT_RADIUS = 1.0


def _check(depth, depth_scale):
    from .ao import check_depth
    from .maps import check_depth_scale

    return np.asarray(check_depth(depth), dtype=np.float64), check_depth_scale(depth_scale)


#: Rows computed at a time: the dozen float64 temporaries of a block stay in cache. A 4096 x 4096
#: map took 3.8 s as whole arrays (np.roll copies and all), 0.31 s in blocks of 16 rows; the same
#: arithmetic in the same order, so the same bytes (tested).
BLOCK_ROWS = 16


def mean_curvature(depth, depth_scale) -> np.ndarray:
    """kappa (1 / tile widths, convex > 0) of z = depth_scale (1 - depth), (H, W) float64;
    exactly 0 on flat maps."""
    d, s = _check(depth, depth_scale)
    h, w = d.shape
    zp = np.pad(s * (1.0 - d), 1, mode="wrap")  # z with a wrapped border: neighbours are views
    out = np.empty((h, w))
    for r0 in range(0, h, BLOCK_ROWS):
        r1 = min(h, r0 + BLOCK_ROWS)
        # rows r0..r1 of z and their neighbours (t grows towards row - 1: "up" is the row above)
        z = zp[r0 + 1:r1 + 1, 1:w + 1]
        right, left = zp[r0 + 1:r1 + 1, 2:w + 2], zp[r0 + 1:r1 + 1, 0:w]
        up, down = zp[r0:r1, 1:w + 1], zp[r0 + 2:r1 + 2, 1:w + 1]
        up_r, up_l = zp[r0:r1, 2:w + 2], zp[r0:r1, 0:w]
        dn_r, dn_l = zp[r0 + 2:r1 + 2, 2:w + 2], zp[r0 + 2:r1 + 2, 0:w]
        zs = (right - left) * (w / 2.0)
        zt = (up - down) * (h / 2.0)
        zss = (right - 2.0 * z + left) * (w * w)
        ztt = (up - 2.0 * z + down) * (h * h)
        zst = (up_r - up_l - dn_r + dn_l) * (w * h / 4.0)
        g = 1.0 + zs * zs + zt * zt
        num = (1.0 + zt * zt) * zss - 2.0 * zs * zt * zst + (1.0 + zs * zs) * ztt
        out[r0:r1] = -num / (2.0 * g * np.sqrt(g))
    return out


def curvature(depth, depth_scale, *, radius=DEFAULT_RADIUS) -> np.ndarray:
    """The curvature mask, (H, W) float32 in [0, 1]: 0.5 + kappa R / 2 clipped, R = radius / W
    (radius > 0 in texels); 0.5 exactly where the relief is flat."""
    r = check_number(radius, "curvature radius", low=0.0, low_open=True, hint="texels")
    k = mean_curvature(depth, depth_scale)
    big_r = r / k.shape[1]
    return np.clip(0.5 + 0.5 * big_r * k, 0.0, 1.0).astype(np.float32)
