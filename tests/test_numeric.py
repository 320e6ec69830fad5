"""mrtool.numeric: numpy-only transforms, box means and percentiles against scipy and numpy."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.fft as sfft
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import ndimage

from mrtool import numeric

SHAPES = [(1, 1), (1, 4), (2, 3), (7, 5), (8, 8), (33, 64), (64, 33), (129, 100)]


@pytest.mark.parametrize("shape", SHAPES)
def test_dct_matches_scipy_and_inverts(shape):
    x = np.random.default_rng(sum(shape)).standard_normal(shape).astype(np.float32)
    y = numeric.dctn(x)
    ref = sfft.dctn(x, type=2, norm="ortho")
    assert y.dtype == np.float32 and y.shape == shape
    np.testing.assert_allclose(y, ref, rtol=0, atol=2e-6 * max(1.0, float(np.abs(ref).max())))
    np.testing.assert_allclose(numeric.idctn(ref), sfft.idctn(ref, type=2, norm="ortho"), rtol=0, atol=2e-6)
    np.testing.assert_allclose(numeric.idctn(y), x, rtol=0, atol=2e-6)


def test_dct_hand_worked():
    """The orthonormal DCT-II of [1, 0] is [1, 1] / sqrt 2; a constant has only the DC term."""
    np.testing.assert_allclose(numeric.dctn(np.array([[1.0, 0.0]])), [[2 ** -0.5, 2 ** -0.5]], atol=1e-12)
    y = numeric.dctn(np.full((4, 6), 3.0))
    assert y[0, 0] == pytest.approx(3.0 * np.sqrt(24)) and np.abs(y.ravel()[1:]).max() < 1e-12


@pytest.mark.parametrize("shape", SHAPES)
def test_rfft_round_trip_matches_scipy(shape):
    x = np.random.default_rng(1).standard_normal(shape).astype(np.float32)
    f = numeric.rfft2(x)
    assert f.dtype == np.complex64
    np.testing.assert_allclose(f, sfft.rfft2(x), atol=2e-5 * max(1.0, float(np.abs(x).sum()) ** 0.5))
    back = numeric.irfft2(f, shape)
    assert back.dtype == np.float32
    np.testing.assert_allclose(back, x, atol=2e-6)


@pytest.mark.parametrize("shape", [(1, 5), (6, 1), (9, 13), (40, 31)])
@pytest.mark.parametrize("size", [1, 3, 9, 27, 81])
@pytest.mark.parametrize("wrap", [True, False])
def test_box_mean_matches_ndimage(shape, size, wrap):
    """Also windows longer than the axis (wrapped or mirrored more than once)."""
    x = np.random.default_rng(size).random(shape).astype(np.float32)
    for axis in (0, 1):
        got = numeric.uniform_filter1d(x, size, axis, wrap=wrap)
        ref = ndimage.uniform_filter1d(x, size, axis=axis, mode="grid-wrap" if wrap else "reflect")
        assert got.dtype == np.float32
        np.testing.assert_allclose(got, ref, rtol=0, atol=1e-6)


def test_box_mean_hand_worked():
    x = np.array([[0.0, 3.0, 6.0]])
    np.testing.assert_allclose(numeric.uniform_filter1d(x, 3, 1, wrap=True), [[3.0, 3.0, 3.0]])
    # mirrored: 0 | 0 3 6 | 6 -> means of (0 0 3), (0 3 6), (3 6 6)
    np.testing.assert_allclose(numeric.uniform_filter1d(x, 3, 1, wrap=False), [[1.0, 3.0, 5.0]])


@settings(max_examples=200, deadline=None)
@given(values=st.lists(st.floats(-1e6, 1e6, width=32), min_size=1, max_size=300),
       qs=st.lists(st.floats(0, 100), min_size=1, max_size=4))
def test_percentile_is_numpys(values, qs):
    """Bit for bit numpy's default (linear) percentile, ties and repeated values included."""
    x = np.asarray(values, np.float32)
    np.testing.assert_array_equal(numeric.percentile(x, qs), np.percentile(x, qs))
    np.testing.assert_array_equal(numeric.percentile(x, (0.5, 99.5)), np.percentile(x, (0.5, 99.5)))


@settings(max_examples=200, deadline=None)
@given(values=st.lists(st.floats(-1e6, 1e6, width=32), min_size=1, max_size=300))
def test_median_is_numpys(values):
    x = np.asarray(values, np.float32)
    assert numeric.median(x) == np.median(x)
    assert numeric.median(x.astype(np.float64)) == np.median(x.astype(np.float64))
