"""Frankot-Chellappa integration on the torus (mrtool.integrate).

References: the central-difference derivative written out with np.roll (the contract of
maps.normals_from_depth, checked against the real function in test_normals.py) and, for the
least-squares property, a dense least-squares solve with explicit difference matrices.
"""

import math
import warnings

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mrtool.integrate import FLAT_DEPTH_SCALE, integrate_normals, integrate_slopes
from mrtool.maps import slopes_from_normals


def cd_slopes(z):
    """Wrapped central differences of z, texture-space units (W texels per unit along s, H along
    t, t upwards = towards row 0): the derivative maps.normals_from_depth uses."""
    h, w = z.shape
    p = (np.roll(z, -1, 1) - np.roll(z, 1, 1)) * (w / 2.0)
    q = (np.roll(z, 1, 0) - np.roll(z, -1, 0)) * (h / 2.0)
    return p, q


def ref_normals(depth, depth_scale):
    p, q = cd_slopes(depth_scale * (1.0 - depth.astype(np.float64)))
    n = np.stack([-p, -q, np.ones_like(p)], -1)
    return n / np.linalg.norm(n, axis=-1, keepdims=True)


def angles(a, b):
    return np.arccos(np.clip((a.astype(np.float64) * b).sum(-1), -1, 1))


def sine_depth(h, w, a=3, b=2, phase=0.3):
    s = (np.arange(w) + 0.5) / w
    t = 1.0 - (np.arange(h) + 0.5) / h
    return (0.5 + 0.5 * np.sin(2 * np.pi * a * s + phase)[None, :] * np.cos(2 * np.pi * b * t)[:, None]).astype(np.float32)


@pytest.mark.parametrize("shape", [(256, 256), (64, 128), (96, 40), (33, 17), (7, 5), (2, 3)])
@pytest.mark.parametrize("depth_scale", [0.02, 0.2])
def test_round_trip_normals_depth_normals(shape, depth_scale):
    h, w = shape
    rng = np.random.default_rng(h * 1000 + w)
    d0 = 0.6 * sine_depth(h, w) + 0.4 * rng.random(shape, dtype=np.float32)
    n0 = ref_normals(d0, depth_scale)
    depth, ds = integrate_normals(n0)
    assert depth.dtype == np.float32 and depth.shape == shape
    assert depth.min() == 0.0 and depth.max() == 1.0
    n1 = ref_normals(depth, ds)
    assert angles(n0, n1).max() <= 1e-3


def test_round_trip_recovers_the_depth_up_to_what_differences_cannot_see():
    # Odd sizes have no Nyquist frequency: the depth itself comes back, with its scale.
    d0 = sine_depth(63, 45, a=2, b=3)
    d0 = (d0 - d0.min()) / (d0.max() - d0.min())
    depth, ds = integrate_normals(ref_normals(d0, 0.1))
    assert ds == pytest.approx(0.1, rel=1e-4)
    assert np.abs(depth - d0).max() < 1e-4


def test_integrate_slopes_is_least_squares_dense_reference():
    # Dense reference: z minimising |Dx z - p|^2 + |Dy z - q|^2 with explicit circulant
    # difference matrices, solved by numpy's lstsq (minimum norm, so mean 0 like ours).
    h, w = 6, 5
    rng = np.random.default_rng(1)
    p = rng.normal(size=(h, w))
    q = rng.normal(size=(h, w))  # not integrable: a random field
    n = h * w
    idx = np.arange(n).reshape(h, w)
    dx = np.zeros((n, n))
    dy = np.zeros((n, n))
    for r in range(h):
        for c in range(w):
            i = idx[r, c]
            dx[i, idx[r, (c + 1) % w]] += w / 2
            dx[i, idx[r, (c - 1) % w]] -= w / 2
            dy[i, idx[(r - 1) % h, c]] += h / 2
            dy[i, idx[(r + 1) % h, c]] -= h / 2
    a = np.vstack([dx, dy])
    zref, *_ = np.linalg.lstsq(a, np.concatenate([p.ravel(), q.ravel()]), rcond=None)
    z = integrate_slopes(p, q)
    # Same residual (the optimum), and the same surface up to the null space of the operator.
    res = np.linalg.norm(a @ z.ravel() - np.concatenate([p.ravel(), q.ravel()]))
    res_ref = np.linalg.norm(a @ zref - np.concatenate([p.ravel(), q.ravel()]))
    assert res == pytest.approx(res_ref, rel=1e-9)
    assert np.allclose(z.ravel() - z.mean(), zref - zref.mean(), atol=1e-9)


def test_curl_part_is_ignored():
    # A rotational field (dpsi/dt, -dpsi/ds) is orthogonal to every gradient: no surface has it.
    h, w = 48, 40
    rng = np.random.default_rng(2)
    z = rng.normal(size=(h, w))
    psi = rng.normal(size=(h, w))
    pz, qz = cd_slopes(z)
    pp, qp = cd_slopes(psi)
    z1 = integrate_slopes(pz + qp, qz - pp)
    z0 = integrate_slopes(pz, qz)
    assert np.allclose(z1, z0, atol=1e-9)
    assert np.abs(integrate_slopes(qp, -pp)).max() < 1e-9


def test_flat_and_constant_tilt_give_flat_depth():
    flat = np.zeros((16, 12, 3), np.float32)
    flat[..., 2] = 1.0
    depth, ds = integrate_normals(flat)
    assert np.all(depth == 0.0) and ds == FLAT_DEPTH_SCALE
    # A constant tilt does not tile: the least-squares tiling surface is flat.
    tilt = np.zeros((16, 12, 3), np.float32)
    tilt[..., 0], tilt[..., 2] = math.sin(0.1), math.cos(0.1)
    depth, ds = integrate_normals(tilt)
    assert np.all(depth == 0.0) and ds == FLAT_DEPTH_SCALE


def test_one_texel_and_horizontal_normals_stay_finite():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        d, ds = integrate_normals(np.array([[[0.0, 0.0, 1.0]]], np.float32))
        assert d.shape == (1, 1) and d[0, 0] == 0.0 and ds > 0
        n = np.zeros((8, 8, 3), np.float32)
        n[..., 2] = 1.0
        n[2:4, 2:4] = (1.0, 0.0, 0.0)  # horizontal: slope clamped, never inf
        n[5, 5] = (0.0, 0.0, 0.0)  # degenerate: read as flat
        p, q = slopes_from_normals(n)
        assert np.all(np.isfinite(p)) and np.all(np.isfinite(q))
        d, ds = integrate_normals(n)
        assert np.all(np.isfinite(d)) and 0 <= d.min() and d.max() <= 1 and math.isfinite(ds)


@settings(max_examples=25, deadline=None)
@given(
    h=st.integers(1, 24),
    w=st.integers(1, 24),
    seed=st.integers(0, 2**31 - 1),
    dr=st.integers(-30, 30),
    dc=st.integers(-30, 30),
)
def test_shift_in_shift_out_and_range(h, w, seed, dr, dc):
    rng = np.random.default_rng(seed)
    n = ref_normals(rng.random((h, w), dtype=np.float32), 0.1)
    d, ds = integrate_normals(n)
    assert np.all(np.isfinite(d)) and d.min() >= 0 and d.max() <= 1 and ds > 0
    d2, ds2 = integrate_normals(np.roll(n, (dr, dc), (0, 1)))
    assert ds2 == pytest.approx(ds, rel=1e-6)
    assert np.abs(d2 - np.roll(d, (dr, dc), (0, 1))).max() < 1e-5
