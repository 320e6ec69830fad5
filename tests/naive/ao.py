"""Slow, obviously right ground truth for ambient occlusion (tests only).

The definition in docs/conventions.md, evaluated by brute force:

    AO(p) = (1 / 2 pi) * integral over azimuth of cos^2(max(0, horizon elevation))

seen from the surface point above each texel centre, where the surface is
the bilinear interpolation of z = depth_scale * (1 - d) over texel centres,
repeated toroidally.  For each of ``azimuths`` equally spaced directions the
ray from every texel is marched in texture space: at every grid-line crossing
(where the bilinear surface changes cell), at ``substeps`` evenly spaced
points inside each cell piece, and just after the start (the slope at t -> 0+).
Marching stops once no point of the surface could still rise above the best
horizon found (max z minus own z, over the distance, is below it) or after
``max_tiles`` tile widths.  Pure numpy, no shortcuts shared with mrtool.ao.
"""

import math

import numpy as np

from tests.naive import bilinear_wrapped


def horizon_tangents(z, phi, *, substeps=3, max_tiles=8.0):
    """tan(horizon elevation) of every texel for one azimuth phi (radians, from +s towards +t)."""
    h, w = z.shape
    dcol = w * math.cos(phi)  # texels per texture unit along columns
    drow = -h * math.sin(phi)  # rows grow downwards, t upwards
    # texture-space distances of grid-line crossings along the ray, up to max_tiles
    cross = [0.0]
    if abs(dcol) > 1e-12:
        n = np.arange(1, int(max_tiles * abs(dcol)) + 2)
        cross.extend((n / abs(dcol)).tolist())
    if abs(drow) > 1e-12:
        n = np.arange(1, int(max_tiles * abs(drow)) + 2)
        cross.extend((n / abs(drow)).tolist())
    cross = np.unique(np.array(cross))
    cross = cross[cross <= max_tiles + 1e-9]
    taus = [cross[:1] + 1e-6 * (cross[1] - cross[0]) if len(cross) > 1 else np.array([1e-6 / max(h, w)])]
    for a, b in zip(cross[:-1], cross[1:], strict=True):
        taus.append(a + (b - a) * np.arange(1, substeps + 1) / (substeps + 1))
        taus.append(np.array([b]))
    taus = np.concatenate(taus)

    rows0, cols0 = np.mgrid[0:h, 0:w]
    rows0 = rows0.ravel().astype(np.float64)
    cols0 = cols0.ravel().astype(np.float64)
    z0 = z.ravel().astype(np.float64)
    zmax = float(z.max())
    best = np.full(z0.shape, -np.inf)
    active = np.arange(z0.size)
    chunk = 32  # distances evaluated together (numpy speed); the stop test runs per chunk
    for start in range(0, taus.size, chunk):
        if active.size == 0:
            break
        tau = taus[start:start + chunk]
        zs = bilinear_wrapped(z, rows0[active, None] + tau * drow, cols0[active, None] + tau * dcol)
        slope = (zs - z0[active, None]) / tau
        best[active] = np.maximum(best[active], slope.max(axis=1))
        # nothing farther than tau can beat max(best, 0) once (zmax - z0) / tau <= it
        still = (zmax - z0[active]) / tau[-1] > np.maximum(best[active], 0.0)
        active = active[still]
    return best.reshape(h, w)


def naive_ao(depth, depth_scale, *, azimuths=256, substeps=3, max_tiles=8.0):
    """Ground-truth AO, (H, W) float64 in [0, 1]: mean over azimuth of cos^2(max(0, elevation))."""
    z = depth_scale * (1.0 - np.asarray(depth, dtype=np.float64))
    acc = np.zeros(z.shape)
    for a in range(azimuths):
        phi = 2.0 * math.pi * (a + 0.5) / azimuths
        t = np.maximum(horizon_tangents(z, phi, substeps=substeps, max_tiles=max_tiles), 0.0)
        acc += 1.0 / (1.0 + t * t)  # cos^2(atan t)
    return acc / azimuths


def naive_bent_normal(depth, depth_scale, *, azimuths=256, substeps=3, max_tiles=8.0):
    """Ground-truth bent normal, (H, W, 3) float64 unit vectors (x along +s, y along +t, z up).

    The normalised integral over the unblocked upper hemisphere of omega cos(theta) d omega. In
    azimuth phi with horizon elevation e_h = max(0, elevation), directions omega = (cos e cos phi,
    cos e sin phi, sin e) from e_h to pi/2, cos(theta) = sin e, d omega = cos e de dphi:
    the elevation integrals are cos^3(e_h) / 3 (horizontal, along (cos phi, sin phi)) and
    (1 - sin^3(e_h)) / 3 (up); the azimuth integral is a mean over ``azimuths`` equally spaced
    directions (midpoints), the horizons marched by :func:`horizon_tangents`.
    """
    z = depth_scale * (1.0 - np.asarray(depth, dtype=np.float64))
    acc = np.zeros(z.shape + (3,))
    for a in range(azimuths):
        phi = 2.0 * math.pi * (a + 0.5) / azimuths
        e = np.arctan(np.maximum(horizon_tangents(z, phi, substeps=substeps, max_tiles=max_tiles), 0.0))
        c3 = np.cos(e) ** 3
        acc[..., 0] += c3 * math.cos(phi)
        acc[..., 1] += c3 * math.sin(phi)
        acc[..., 2] += 1.0 - np.sin(e) ** 3
    return acc / np.linalg.norm(acc, axis=-1, keepdims=True)


def naive_horizon_elevations(depth, depth_scale, phis, *, substeps=3, max_tiles=8.0):
    """Ground-truth horizon elevation (radians, negative counted as 0), (H, W, len(phis)), at the
    azimuths ``phis`` (radians from +s towards +t)."""
    z = depth_scale * (1.0 - np.asarray(depth, dtype=np.float64))
    out = [np.arctan(np.maximum(horizon_tangents(z, phi, substeps=substeps, max_tiles=max_tiles), 0.0))
           for phi in phis]
    return np.stack(out, axis=-1)
