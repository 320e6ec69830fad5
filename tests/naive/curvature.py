"""The analytic reference for curvature: a sine surface whose mean curvature is known in closed form.

Used by tests/test_ao_extras.py and by ``mrtool bench ao`` (through ``mrtool.bench.test_reference``)."""

from __future__ import annotations

import math

import numpy as np


def sine_surface(n, amp, fs, ft, scale):
    """(depth, kappa): the n x n depth map d = 0.5 + amp sin(2 pi fs s) cos(2 pi ft t) at texel centres
    (s right, t up), and the signed mean curvature of z = scale (1 - d) there, from its derivatives
    in closed form (positive on convex bumps, as mrtool.curvature)."""
    s = (np.arange(n) + 0.5) / n
    t = 1.0 - (np.arange(n) + 0.5) / n
    S, T = np.meshgrid(s, t)
    a, b = 2 * math.pi * fs, 2 * math.pi * ft
    d = 0.5 + amp * np.sin(a * S) * np.cos(b * T)
    zs = -scale * amp * a * np.cos(a * S) * np.cos(b * T)
    zt = scale * amp * b * np.sin(a * S) * np.sin(b * T)
    zss = scale * amp * a * a * np.sin(a * S) * np.cos(b * T)
    ztt = scale * amp * b * b * np.sin(a * S) * np.cos(b * T)
    zst = scale * amp * a * b * np.cos(a * S) * np.sin(b * T)
    g = 1 + zs ** 2 + zt ** 2
    kappa = -((1 + zt ** 2) * zss - 2 * zs * zt * zst + (1 + zs ** 2) * ztt) / (2 * g ** 1.5)
    return d, kappa


def stencil_curvature(depth, scale):
    """mrtool.curvature.mean_curvature's stencil done the plain way: whole arrays, neighbours by
    np.roll, the same operations in the same order (so the same bytes as the blocked kernel)."""
    d = np.asarray(depth, np.float64)
    h, w = d.shape
    z = scale * (1.0 - d)
    right, left = np.roll(z, -1, axis=1), np.roll(z, 1, axis=1)
    up, down = np.roll(z, 1, axis=0), np.roll(z, -1, axis=0)  # t grows towards row - 1
    zs = (right - left) * (w / 2.0)
    zt = (up - down) * (h / 2.0)
    zss = (right - 2.0 * z + left) * (w * w)
    ztt = (up - 2.0 * z + down) * (h * h)
    up_r, up_l = np.roll(right, 1, axis=0), np.roll(left, 1, axis=0)
    dn_r, dn_l = np.roll(right, -1, axis=0), np.roll(left, -1, axis=0)
    zst = (up_r - up_l - dn_r + dn_l) * (w * h / 4.0)
    g = 1.0 + zs * zs + zt * zt
    num = (1.0 + zt * zt) * zss - 2.0 * zs * zt * zst + (1.0 + zs * zs) * ztt
    return -num / (2.0 * g * np.sqrt(g))
