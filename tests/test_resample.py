"""mrtool.resample against a slow per-texel reference, hand-worked cases and invariants."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mrtool.errors import UsageError
from mrtool.resample import resample_tiled


def ref_kernel(x, minify_scale):
    """Keys (a = -1/2) when magnifying, Lanczos-3 stretched when minifying, written out plainly."""
    if minify_scale <= 1.0:
        ax = abs(x)
        if ax < 1:
            return 1.5 * ax**3 - 2.5 * ax**2 + 1
        if ax < 2:
            return -0.5 * ax**3 + 2.5 * ax**2 - 4 * ax + 2
        return 0.0
    x = x / minify_scale
    if x == 0:
        return 1.0
    if abs(x) >= 3:
        return 0.0
    px = math.pi * x
    return 3 * math.sin(px) * math.sin(px / 3) / (px * px)


def ref_resample(img, out_h, out_w, tile):
    """One output texel at a time: its (s, t), the layer point (tile s, tile t), wrapped taps."""
    h, w = img.shape[:2]
    ax, ay = tile * w / out_w, tile * h / out_h
    out = np.zeros((out_h, out_w) + img.shape[2:])
    for r in range(out_h):
        t = 1 - (r + 0.5) / out_h
        y = (1 - tile * t) * h - 0.5  # layer row coordinate of tile * t (row centres at integers)
        ry = 2 * max(1, ay) if ay <= 1 else 3 * ay
        for c in range(out_w):
            s = (c + 0.5) / out_w
            x = tile * s * w - 0.5
            rx = 2 * max(1, ax) if ax <= 1 else 3 * ax
            acc, wsum = 0.0, 0.0
            for m in range(math.floor(y - ry), math.ceil(y + ry) + 1):
                wy = ref_kernel(m - y, ay)
                if wy == 0:
                    continue
                for k in range(math.floor(x - rx), math.ceil(x + rx) + 1):
                    wx = ref_kernel(k - x, ax)
                    if wx == 0:
                        continue
                    acc = acc + wx * wy * img[m % h, k % w]
                    wsum += wx * wy
            out[r, c] = acc / wsum
    return out


@pytest.mark.parametrize(
    "h, w, out_h, out_w, tile",
    [
        (5, 7, 11, 13, 1.0),  # magnify, non-square, odd sizes
        (6, 6, 6, 6, 1.5),  # fractional tile, same size
        (9, 8, 5, 4, 1.0),  # minify
        (4, 6, 12, 10, 3.0),  # whole tile, both directions differ
        (8, 8, 7, 9, 2.5),  # minify, fractional
        (3, 3, 16, 16, 0.5),  # tile < 1: magnify half a tile
    ],
)
def test_matches_slow_reference(h, w, out_h, out_w, tile):
    rng = np.random.default_rng(h * 100 + w)
    img = rng.random((h, w, 2)).astype(np.float32)
    got = resample_tiled(img, (out_h, out_w), tile)
    want = ref_resample(img.astype(np.float64), out_h, out_w, tile)
    assert got.shape == (out_h, out_w, 2)
    np.testing.assert_allclose(got, want, atol=2e-5)


def test_same_size_tile_one_is_identity():
    img = np.random.default_rng(1).random((17, 23)).astype(np.float32)
    np.testing.assert_array_equal(resample_tiled(img, (17, 23), 1.0), img)


def test_whole_tile_into_matching_size_repeats_texels():
    img = np.random.default_rng(2).random((4, 5, 3)).astype(np.float32)
    np.testing.assert_array_equal(resample_tiled(img, (12, 15), 3.0), np.tile(img, (3, 3, 1)))


def test_fractional_tile_is_anchored_at_bottom_left():
    # 4x4 layer tiled 1.5 times into 6x6: one output texel per layer texel. Columns start at the
    # layer's left edge (s = 0); rows end on the layer's bottom row (t = 0 is the bottom).
    img = np.arange(16, dtype=np.float32).reshape(4, 4)
    got = resample_tiled(img, (6, 6), 1.5)
    want = img[[2, 3, 0, 1, 2, 3]][:, [0, 1, 2, 3, 0, 1]]
    np.testing.assert_array_equal(got, want)


def test_magnified_sine_is_smooth_and_accurate():
    # A sine sampled at 32 texels, magnified 8x: Keys is third-order, so the error against the
    # continuous function at the output texel centres is tiny, and nowhere a bilinear crease.
    n, big = 32, 256
    s = (np.arange(n) + 0.5) / n
    img = np.sin(2 * np.pi * 2 * s)[None, :].repeat(3, axis=0).astype(np.float32)
    got = resample_tiled(img, (3, big), 1.0)
    exact = np.sin(2 * np.pi * 2 * (np.arange(big) + 0.5) / big)
    assert np.max(np.abs(got[1] - exact)) < 2e-3
    # Linear interpolation leaves a kink at every layer texel, where its second differences jump;
    # Keys' cubic is C1, so its kinks are several times smaller.
    x = (np.arange(big) + 0.5) / big * n - 0.5
    linear = np.interp(x, np.arange(-1, n + 1), np.concatenate([img[1, -1:], img[1], img[1, :1]]))
    exact_d2 = np.diff(exact, 2)
    kink_cubic = np.max(np.abs(np.diff(got[1], 2) - exact_d2))
    kink_linear = np.max(np.abs(np.diff(linear, 2) - exact_d2))
    assert kink_cubic < kink_linear / 4


def test_tiled_14_5_into_1024_does_not_alias():
    # 64 periods per layer tile, tiled 14.5 times: 928 periods across 1024 texels, above the
    # output's Nyquist (512). Point sampling would show a full-amplitude 96-period moire.
    n = 512
    s = (np.arange(n) + 0.5) / n
    hi = (0.5 + 0.5 * np.sin(2 * np.pi * 64 * s))[None, :].repeat(4, axis=0).astype(np.float32)
    out = resample_tiled(hi, (4, 1024), 14.5)
    point = hi[0, (np.floor(14.5 * (np.arange(1024) + 0.5) / 1024 * n) % n).astype(int)]
    assert point.std() > 0.3
    assert out.std() < 0.01
    np.testing.assert_allclose(out.mean(), 0.5, atol=0.01)
    # ...while content below the output's Nyquist comes through: 2 periods -> 29 across 1024.
    lo = (0.5 + 0.5 * np.sin(2 * np.pi * 2 * s))[None, :].repeat(4, axis=0).astype(np.float32)
    out = resample_tiled(lo, (4, 1024), 14.5)
    exact = 0.5 + 0.5 * np.sin(2 * np.pi * 2 * 14.5 * (np.arange(1024) + 0.5) / 1024)
    assert np.max(np.abs(out[0] - exact)) < 1e-3


def test_bad_arguments():
    img = np.zeros((4, 4), np.float32)
    for tile in (0, -1, float("nan"), float("inf")):
        with pytest.raises(UsageError, match="tile factor"):
            resample_tiled(img, (4, 4), tile)
    with pytest.raises(UsageError, match="positive"):
        resample_tiled(img, (0, 4), 1)
    with pytest.raises(UsageError, match="shape"):
        resample_tiled(np.zeros(5, np.float32), (4, 4), 1)


sizes = st.integers(min_value=2, max_value=12)
tiles = st.sampled_from([0.5, 1.0, 1.5, 2.0, 3.0, 4.25])


@settings(max_examples=40, deadline=None)
@given(h=sizes, w=sizes, out_h=sizes, out_w=sizes, tile=tiles, seed=st.integers(0, 2**16),
       offset=st.floats(-3, 3))
def test_properties(h, w, out_h, out_w, tile, seed, offset):
    img = np.random.default_rng(seed).random((h, w)).astype(np.float32)
    out = resample_tiled(img, (out_h, out_w), tile)
    assert out.shape == (out_h, out_w) and out.dtype == np.float32
    assert np.all(np.isfinite(out))
    # Weights sum to one: a constant offset passes straight through, a constant stays constant.
    np.testing.assert_allclose(resample_tiled(img + np.float32(offset), (out_h, out_w), tile),
                               out + np.float32(offset), atol=1e-4)
    np.testing.assert_allclose(resample_tiled(np.full((h, w), 0.25, np.float32), (out_h, out_w), tile),
                               0.25, atol=1e-6)
    # Values in [0, 1] stay within the kernels' overshoot (Keys < 13%, Lanczos-3 < 14% on steps).
    assert out.min() > -0.2 and out.max() < 1.2


@settings(max_examples=30, deadline=None)
@given(n=st.integers(2, 10), m=st.integers(1, 3), k=st.integers(-9, 9), seed=st.integers(0, 999))
def test_shift_in_shift_out(n, m, k, seed):
    # Magnifying m times: a layer shifted by k texels comes out shifted by m * k texels, both axes.
    img = np.random.default_rng(seed).random((n, n + 1)).astype(np.float32)
    out = resample_tiled(img, (m * n, m * (n + 1)), 1.0)
    shifted = resample_tiled(np.roll(img, (k, -k), axis=(0, 1)), (m * n, m * (n + 1)), 1.0)
    np.testing.assert_allclose(shifted, np.roll(out, (m * k, -m * k), axis=(0, 1)), atol=1e-5)


def test_huge_tile_factor_gives_the_layer_mean():
    # 10^5 repeats into 8 texels: each output texel averages thousands of periods.
    img = np.random.default_rng(3).random((6, 5)).astype(np.float32)
    out = resample_tiled(img, (8, 8), 1e5)
    np.testing.assert_allclose(out, img.mean(), atol=1e-6)


def test_whole_period_footprint_matches_the_reference():
    # Footprint of 9 layer texels on a 4-texel layer: the shortcut (layer mean) against the full
    # wrapped Lanczos-3 sum, which is flat to its stop-band response.
    img = np.random.default_rng(4).random((4, 4)).astype(np.float32)
    want = ref_resample(img.astype(np.float64), 4, 4, 9.0)
    np.testing.assert_allclose(resample_tiled(img, (4, 4), 9.0), want, atol=5e-3)


@settings(max_examples=60, deadline=None)
@given(n=st.integers(1, 40), m=st.integers(1, 120), start=st.integers(0, 200), breaks=st.integers(0, 6),
       seed=st.integers(0, 1000), axis=st.integers(0, 2))
def test_the_run_gather_is_numpys_take(n, m, start, breaks, seed, axis):
    # index arrays of runs of consecutive indices (what a whole-tile resample gathers), and any others
    from mrtool.resample import _gather

    rng = np.random.default_rng(seed)
    shape = [3, 4, 2]
    shape[axis] = n
    a = rng.random(shape).astype(np.float32)
    idx = (start + np.arange(m)) % n
    for _ in range(breaks):   # jumps anywhere
        k = int(rng.integers(0, m))
        idx[k:] = (idx[k:] + int(rng.integers(1, n + 1))) % n
    got = _gather(a, idx, axis)
    np.testing.assert_array_equal(got, np.take(a, idx, axis=axis))
    assert not np.shares_memory(got, a)


def test_an_identity_resample_is_a_copy_not_the_input():
    img = np.random.default_rng(3).random((6, 5, 2)).astype(np.float32)
    out = resample_tiled(img, (6, 5), 1.0)
    np.testing.assert_array_equal(out, img)
    out[0, 0, 0] = -1.0
    assert img[0, 0, 0] >= 0.0
