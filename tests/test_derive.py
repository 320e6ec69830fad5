"""Photo -> depth (mrtool.derive): colour decoding, bands, normalisation, stability.

The band filters (FFT / DCT) are checked against scipy.ndimage's spatial Gaussian filter (a
separate implementation: sampled kernel, wrap or mirrored borders) on small images.
"""

import math
import warnings

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import ndimage

from mrtool import derive as dv
from mrtool import maps
from mrtool.errors import UsageError


def ref_blur(x, sigma_tile, wrap):
    h, w = x.shape
    mode = "grid-wrap" if wrap else "reflect"
    return ndimage.gaussian_filter(x.astype(np.float64), (sigma_tile * h, sigma_tile * w), mode=mode, truncate=12.0)


def ref_bands(x, wrap, sigmas=dv.BAND_SIGMA_TILE):
    """Differences of successive Gaussian blurs (sizes in tiles), finest first, in float64."""
    prev = x.astype(np.float64)
    out = []
    for s in sigmas:
        g = ref_blur(x, s, wrap)
        out.append(prev - g)
        prev = g
    return np.stack(out, -1)


# ------------------------------------------------------------------ colour

def test_srgb_decoding_known_values():
    v = dv.srgb_to_linear(np.array([0.0, dv.SRGB_THRESHOLD, 0.5, 1.0]))
    assert v[0] == 0.0 and v[3] == pytest.approx(1.0, abs=1e-7)
    assert v[1] == pytest.approx(dv.SRGB_THRESHOLD / 12.92, rel=1e-6)
    assert v[2] == pytest.approx(0.21404, abs=1e-5)  # the familiar "50% grey is 21% light"
    # Continuous at the threshold, monotonic everywhere.
    e = 1e-6
    a, b = dv.srgb_to_linear(np.array([dv.SRGB_THRESHOLD - e, dv.SRGB_THRESHOLD + e]))
    assert abs(a - b) < 1e-6
    grid = dv.srgb_to_linear(np.linspace(0, 1, 1001))
    assert np.all(np.diff(grid) > 0)


def test_luminance_table_equals_formula_and_channel_handling():
    rng = np.random.default_rng(0)
    px = (rng.integers(0, 256, (9, 7, 4)) / 255.0).astype(np.float32)
    direct = dv.luminance(px, srgb=True)
    table = dv.luminance(px, srgb=True, levels=255)
    assert np.abs(direct - table).max() < 1e-6
    px16 = (rng.integers(0, 65536, (9, 7, 3)) / 65535.0).astype(np.float32)
    assert np.abs(dv.luminance(px16, levels=65535) - dv.luminance(px16)).max() < 1e-6
    lin = dv.srgb_to_linear(px[..., :3])
    assert np.allclose(direct, lin @ np.array(dv.REC709_LUMA, np.float32), atol=1e-6)
    # Alpha is ignored, grey and grey + alpha use the grey channel.
    px2 = px.copy()
    px2[..., 3] = 0.0
    assert np.array_equal(dv.luminance(px2), direct)
    assert np.allclose(dv.luminance(px[..., :1]), lin[..., 0], atol=1e-6)
    assert np.allclose(dv.luminance(px[..., :2]), lin[..., 0], atol=1e-6)
    assert np.allclose(dv.luminance(px[..., 0], srgb=False), px[..., 0])
    # White is 1: the weights sum to one.
    assert dv.luminance(np.ones((2, 2, 3), np.float32))[0, 0] == pytest.approx(1.0, abs=1e-6)


# ------------------------------------------------------------------ bands

@pytest.mark.parametrize("wrap", [True, False])
@pytest.mark.parametrize("shape", [(512, 512), (512, 1024)])
def test_bands_match_spatial_gaussians(wrap, shape):
    rng = np.random.default_rng(3)
    x = ndimage.gaussian_filter(rng.random(shape), 1.0, mode="grid-wrap").astype(np.float32)
    got = dv.decompose(x, wrap=wrap)
    ref = ref_bands(x, wrap)
    assert got.shape == shape + (4,)
    assert np.abs(got - ref).max() < 2e-5 * np.abs(ref).max()


def test_relief_signal_is_the_weighted_band_sum():
    rng = np.random.default_rng(4)
    x = rng.random((64, 48), dtype=np.float32)
    w = {"fine": 0.3, "medium": -1.0, "large": 2.0, "huge": 0.5}
    b = dv.decompose(x)
    expect = sum(w[n] * b[..., i] for i, n in enumerate(dv.BANDS))
    assert np.allclose(dv.relief_signal(x, w), expect, atol=1e-5)
    # All four bands with weight 1 give the photo minus its coarsest blur.
    ones = dict.fromkeys(dv.BANDS, 1.0)
    assert np.allclose(dv.relief_signal(x, ones), x - ref_blur(x, dv.BAND_SIGMA_TILE[-1], True), atol=1e-5)


def test_band_sizes_follow_the_tile_not_the_texel():
    # The same photo at two resolutions gives the same relief (2x2 box downsampling).
    rng = np.random.default_rng(5)
    big = ndimage.gaussian_filter(rng.random((512, 512)), 3.0, mode="grid-wrap").astype(np.float32)
    small = big.reshape(256, 2, 256, 2).mean(axis=(1, 3))
    d_big = dv.derive_depth(big).reshape(256, 2, 256, 2).mean(axis=(1, 3))
    d_small = dv.derive_depth(small)
    assert np.corrcoef(d_big.ravel(), d_small.ravel())[0, 1] > 0.995


# ------------------------------------------------------------------ hand-worked cases

def test_flat_photo_is_a_flat_map():
    depth, n = dv.derive(np.full((32, 32, 3), 0.4, np.float32), depth_scale=0.1, wrap=False)
    assert np.all(depth == 0.0)
    assert np.allclose(n, [0.0, 0.0, 1.0])


def test_dark_groove_is_deep_and_invert_flips():
    h, w = 128, 128
    photo = np.full((h, w), 0.8, np.float32)
    photo[:, 60:68] = 0.1  # a dark groove along t
    d = dv.derive_depth(dv.luminance(photo), weights=dv.band_weights(preset="bricks"))
    col = d.mean(axis=0)
    assert col[62:66].min() > 0.95  # deepest in the groove
    assert col[:40].max() < 0.3 and col[90:].max() < 0.3
    assert np.allclose(d, d[:1])  # constant along the groove
    di = dv.derive_depth(dv.luminance(photo), weights=dv.band_weights(preset="bricks"), invert=True)
    assert np.allclose(di, 1.0 - d, atol=1e-6)


def test_dark_pit_is_deep_and_its_walls_face_inwards():
    h = w = 128
    yy, xx = np.mgrid[0:h, 0:w]
    r = np.hypot(xx - 64, yy - 64)
    photo = np.where(r < 10, 0.05, 0.7).astype(np.float32)
    depth, n = dv.derive(photo, depth_scale=0.1, srgb=False)
    # Deep inside (a band-pass relief makes the rim a little deeper than the centre), high outside.
    assert depth[r < 8].min() > 0.8 and depth[r < 10].max() == 1.0
    assert depth[r > 20].max() < 0.1
    # Walls lean towards the pit's centre: on the right wall the normal points left (-x), on the
    # upper wall (row < 64, larger t) it points down (-y).
    assert n[64, 72, 0] < -0.1 and abs(n[64, 72, 1]) < 1e-3
    assert n[56, 64, 1] < -0.1 and abs(n[56, 64, 0]) < 1e-3


def test_a_few_dark_specks_do_not_flatten_the_rest():
    rng = np.random.default_rng(6)
    photo = ndimage.gaussian_filter(rng.random((128, 128)), 6, mode="grid-wrap").astype(np.float32)
    photo = 0.3 + 0.4 * (photo - photo.min()) / np.ptp(photo)
    specks = photo.copy()
    specks.flat[rng.choice(photo.size, 20, replace=False)] = 0.0
    d0 = dv.derive_depth(photo, weights=dv.band_weights(preset="stone"))
    d1 = dv.derive_depth(specks, weights=dv.band_weights(preset="stone"))
    assert np.ptp(d1) == 1.0
    assert np.corrcoef(d0.ravel(), d1.ravel())[0, 1] > 0.95
    assert d1.std() > 0.5 * d0.std()


def test_no_wrap_slopes_are_exact_on_ramps_up_to_the_border():
    h, w = 20, 30
    s = (np.arange(w) + 0.5) / w
    t = 1.0 - (np.arange(h) + 0.5) / h
    d = (0.2 + 0.3 * s[None, :] + 0.4 * t[:, None]).astype(np.float64)
    p, q = maps.depth_slopes(d, 0.1, wrap=False)
    # z = 0.1 (1 - d): dz/ds = -0.03, dz/dt = -0.04 everywhere, borders included.
    assert np.allclose(p, -0.03, atol=1e-6) and np.allclose(q, -0.04, atol=1e-6)


# ------------------------------------------------------------------ options

def test_detail_parsing_and_presets():
    assert dv.parse_detail("fine=0.5, Large=2") == {"fine": 0.5, "large": 2.0}
    w = dv.band_weights("huge=0", "stone")
    assert w["huge"] == 0.0 and w["large"] == 1.0
    assert dv.band_weights() == dict.fromkeys(dv.BANDS, 1.0)
    # A gain multiplies its two bands of every channel; the others keep the preset's weights.
    full = dv.height_weights("stone")
    cut = dv.height_weights("stone", w)
    assert np.array_equal(cut[:, 6:], 0 * full[:, 6:]) and np.array_equal(cut[:, :6], full[:, :6])
    assert np.array_equal(dv.height_weights("stone", {"fine": -2.0})[:, :2], -2.0 * full[:, :2])
    for bad in ("fine", "tiny=1", "fine=x", "fine=nan", "fine=1,fine=2"):
        with pytest.raises(UsageError, match="--detail"):
            dv.parse_detail(bad)
    with pytest.raises(UsageError, match="all band weights are zero"):
        dv.band_weights("fine=0,medium=0,large=0,huge=0")
    with pytest.raises(UsageError, match="--preset.*stone"):
        dv.band_weights(preset="granite")
    for bad in (0, -1, math.inf, math.nan, "x", 2 * maps.MAX_DEPTH_SCALE):
        with pytest.raises(UsageError, match="^depth scale"):  # the library names the value, not a flag
            dv.derive(np.zeros((4, 4)), depth_scale=bad)


def test_extreme_gains_and_light_weights_give_the_relief_of_their_ratios():
    """Only the ratios of the gains matter (the depth is normalised): fine=1e20 is "the fine bands
    alone", 1e-300 with the rest off the same, and a light weight of 1e38 "the shading alone" -- no
    float32 overflow into a flat map, no NaN (found by trying silly values)."""
    rng = np.random.default_rng(21)
    photo = ndimage.gaussian_filter(rng.random((64, 80)), 1.5, mode="grid-wrap").astype(np.float32)
    alone = dv.derive_depth(photo, weights=dv.band_weights("medium=0,large=0,huge=0"))
    assert float(np.ptp(alone)) == 1.0
    for gains in ("fine=1e20", "fine=1e300", "fine=1e-300,medium=0,large=0,huge=0"):
        with warnings.catch_warnings():
            warnings.simplefilter("error")   # a numpy overflow warning fails the test
            d = dv.derive_depth(photo, weights=dv.band_weights(gains))
        assert np.abs(d - alone).max() < 2e-3, gains
    shade_only = dv.derive_depth(photo, light=30.0, light_weight=1e6)
    for lw in (1e30, 1e38, 1e300):
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            d = dv.derive_depth(photo, light=30.0, light_weight=lw)
        assert np.all(np.isfinite(d)) and float(np.ptp(d)) == 1.0
        assert np.abs(d - shade_only).max() < 2e-3, lw


# ------------------------------------------------------------------ stability and invariants

@pytest.mark.parametrize("wrap", [True, False])
@pytest.mark.parametrize(
    "photo",
    [
        np.zeros((1, 1, 3), np.float32),
        np.ones((3, 2), np.float32),
        np.random.default_rng(7).random((37, 53, 3), dtype=np.float32),
        # 8-bit photo with clipped blacks and whites
        np.clip(np.round(np.random.default_rng(8).normal(0.5, 0.6, (64, 64, 3)) * 255) / 255, 0, 1).astype(np.float32),
    ],
    ids=["1x1", "constant", "noise", "clipped"],
)
@pytest.mark.parametrize("depth_scale", [1e-9, 0.05, maps.MAX_DEPTH_SCALE])
def test_stable_finite_in_range_no_warnings(photo, wrap, depth_scale):
    with warnings.catch_warnings(), np.errstate(over="raise", invalid="raise", divide="raise"):
        warnings.simplefilter("error")
        depth, n = dv.derive(photo, depth_scale=depth_scale, wrap=wrap, levels=255)
    assert depth.shape == photo.shape[:2] and n.shape == photo.shape[:2] + (3,)
    assert np.all(np.isfinite(depth)) and depth.min() >= 0 and depth.max() <= 1
    assert np.all(np.isfinite(n)) and np.all(n[..., 2] >= 0)
    assert np.allclose(np.linalg.norm(n, axis=-1), 1.0, atol=1e-5)


@settings(max_examples=25, deadline=None)
@given(
    seed=st.integers(0, 2**31 - 1),
    h=st.integers(4, 40),
    w=st.integers(4, 40),
    dr=st.integers(-50, 50),
    dc=st.integers(-50, 50),
    gain=st.floats(0.1, 3.0),
    offset=st.floats(-1.0, 1.0),
)
def test_shift_in_shift_out_and_gain_offset_change_nothing(seed, h, w, dr, dc, gain, offset):
    rng = np.random.default_rng(seed)
    lum = rng.random((h, w), dtype=np.float32)
    d = dv.derive_depth(lum)
    assert np.all(np.isfinite(d)) and d.min() >= 0 and d.max() <= 1
    shifted = dv.derive_depth(np.roll(lum, (dr, dc), (0, 1)))
    assert np.abs(shifted - np.roll(d, (dr, dc), (0, 1))).max() < 1e-4
    # A linear channel's estimate does not care about exposure (gain) or black level (offset):
    # the normalisation takes both out.
    wts = np.zeros((1, 8))
    wts[0, 1:] = rng.normal(size=7)
    base = dv.normalize_depth(dv.plateaus(dv.height_signal(lum[..., None], wts)))
    moved = dv.normalize_depth(dv.plateaus(dv.height_signal((gain * lum + offset)[..., None].astype(np.float32), wts)))
    assert np.abs(moved - base).max() < 1e-3


def test_tiling_photo_gives_tiling_depth():
    # The filters wrap around: moving the tile's seam (rolling the photo by part of the tile)
    # moves the relief with it and changes nothing else, so the relief has no seam; and a photo
    # that repeats 2 x 2 gives a relief that repeats 2 x 2.
    rng = np.random.default_rng(12)
    photo = ndimage.gaussian_filter(rng.random((128, 192, 3)), (2, 2, 0), mode="grid-wrap").astype(np.float32)
    for preset in dv.PRESETS:
        d, _ = dv.derive(photo, preset=preset)
        rolled, _ = dv.derive(np.roll(photo, (64, 96), (0, 1)), preset=preset)
        assert np.abs(rolled - np.roll(d, (64, 96), (0, 1))).max() < 1e-3, preset
        d4, _ = dv.derive(np.tile(photo, (2, 2, 1)), preset=preset)
        assert np.abs(d4 - np.roll(d4, (128, 192), (0, 1))).max() < 1e-3, preset


@pytest.mark.parametrize("reps", [(2, 2), (3, 3)])
def test_deriving_a_tiled_photo_equals_tiling_the_derived_map(reps):
    # The contract: derive(2 x 2 tiled photo) == 2 x 2 tiling of derive(photo), max
    # difference 1e-3, every preset, with and without the key light. Sizes are fractions of the
    # fundamental period, which for the tiled photo is the original tile. Normals too, at the same
    # depth relative to the features: the depth scale is in widths of the whole texture, and the
    # tiled one spans r tiles, so its depth scale is the tile's / r.
    rng = np.random.default_rng(21)
    photo = ndimage.gaussian_filter(rng.random((96, 80, 3)), (1.5, 1.5, 0), mode="grid-wrap").astype(np.float32)
    photo[20:40, 10:30] *= 0.3  # a dark pit: structure at the plateau scale, not just noise
    tiled = np.tile(photo, reps + (1,))
    assert dv.fundamental_period(photo) == (96, 80)
    assert dv.fundamental_period(tiled) == (96, 80)
    for preset in dv.PRESETS:
        for light in (None, 135.0):
            d, n = dv.derive(photo, preset=preset, light=light, depth_scale=0.06)
            d4, n4 = dv.derive(tiled, preset=preset, light=light, depth_scale=0.06 / reps[1])
            assert np.abs(d4 - np.tile(d, reps)).max() < 1e-3, (preset, light)
            assert np.abs(n4 - np.tile(n, reps + (1,))).max() < 1e-3, (preset, light)
    # at the 8-bit levels a photo file gives, and tiled differently along s and t
    q = np.round(photo * 255) / 255
    d = dv.derive_depth(q, levels=255)
    for r in (reps, (reps[0], 1), (1, reps[1])):
        assert np.abs(dv.derive_depth(np.tile(q, r + (1,)), levels=255) - np.tile(d, r)).max() < 1e-3, r


def ref_period(x, axis):
    # the smallest p dividing n with x[i] == x[i + p] for all i: try every divisor, smallest first
    n = x.shape[axis]
    return next(p for p in range(1, n + 1) if n % p == 0 and np.array_equal(np.roll(x, p, axis), x))


@given(st.integers(1, 4), st.integers(1, 5), st.integers(1, 6), st.integers(1, 6), st.integers(0, 10**6))
@settings(max_examples=60, deadline=None)
def test_fundamental_period_is_the_smallest_exact_repeat(ry, rx, ty, tx, seed):
    rng = np.random.default_rng(seed)
    tile = rng.integers(0, 3, size=(ty, tx)).astype(np.float32) / 2
    x = np.tile(tile, (ry, rx))
    assert dv.fundamental_period(x) == (ref_period(x, 0), ref_period(x, 1))
    assert dv.fundamental_period(x[..., None].repeat(3, 2)) == (ref_period(x, 0), ref_period(x, 1))


def test_fundamental_period_of_a_photo_is_the_photo_unless_it_repeats_exactly():
    rng = np.random.default_rng(3)
    photo = rng.random((64, 48, 3)).astype(np.float32)
    assert dv.fundamental_period(photo) == (64, 48)
    t = np.tile(photo, (2, 3, 1))
    assert dv.fundamental_period(t) == (64, 48)
    t[5, 7, 1] += 1e-3  # one texel off: no longer a repeat
    assert dv.fundamental_period(t) == (128, 144)
    # a flat photo repeats with period 1
    assert dv.fundamental_period(np.full((8, 6), 0.5, np.float32)) == (1, 1)


# ------------------------------------------------------------------ height estimate

def test_colour_channels_hand_worked():
    px = np.array([[[0.8, 0.4, 0.2]]], np.float32)
    ch = dv.colour_channels(px)
    r, g, b = 0.8, 0.4, 0.2
    lin = dv.luminance(px)[0, 0]
    want = {"grey": 0.2126 * r + 0.7152 * g + 0.0722 * b, "log": math.log(lin + dv.LOG_EPSILON), "lum": lin,
            "sat": r - b, "rg": r - g, "yb": (r + g) / 2 - b}
    for i, name in enumerate(dv.HEIGHT_CHANNELS):
        assert ch[0, 0, i] == pytest.approx(want[name], abs=1e-6), name
    # Linear input is encoded first: the same channels as the encoded photo.
    lin_px = dv.srgb_to_linear(np.random.default_rng(13).random((5, 6, 3)))
    assert np.allclose(dv.colour_channels(lin_px, srgb=False), dv.colour_channels(dv.srgb_encode(lin_px)), atol=1e-5)
    grid = np.linspace(0, 1, 1001, dtype=np.float32)
    assert np.abs(dv.srgb_encode(dv.srgb_to_linear(grid)) - grid).max() < 1e-5
    # A grey photo has no colour; a subset comes in the order asked.
    grey = dv.colour_channels(np.full((3, 3), 0.5, np.float32), channels=("sat", "grey"))
    assert np.all(grey[..., 0] == 0) and np.allclose(grey[..., 1], 0.5)
    with pytest.raises(UsageError, match="unknown height channel"):
        dv.colour_channels(px, channels=("hue",))


@pytest.mark.parametrize("wrap", [True, False])
def test_height_bands_match_spatial_gaussians_and_the_signal_is_their_weighted_sum(wrap):
    # At 512 texels the finest sigma is one texel: the sampled spatial kernel and the transfer
    # function exp(-2 pi^2 sigma^2 f^2) then differ by aliasing only (the photo is smooth).
    rng = np.random.default_rng(14)
    chans = ndimage.gaussian_filter(rng.random((512, 384, 2)), (1.5, 1.5, 0), mode="grid-wrap").astype(np.float32)
    got = dv.height_bands(chans, wrap=wrap)
    ref = np.concatenate([ref_bands(chans[..., c], wrap, dv.HEIGHT_SIGMA_TILE) for c in range(2)], axis=-1)
    assert got.shape == (512, 384, 16)
    assert np.abs(got - ref).max() < 2e-3 * np.abs(ref).max()  # measured 5e-4 and 1e-3 (aliasing at sigma 1)
    w = rng.normal(size=(2, 8))
    w[1, 3] = 0.0
    want = (got.astype(np.float64) * w.ravel()).sum(-1)
    assert np.abs(dv.height_signal(chans, w, wrap=wrap) - want).max() < 1e-4 * np.abs(want).max()
    assert np.all(dv.height_signal(chans, np.zeros((2, 8)), wrap=wrap) == 0)
    with pytest.raises(UsageError, match="height weights"):
        dv.height_signal(chans, np.zeros((3, 8)))
    # The four --detail ranges are pairs of these bands, with the same edges.
    assert dv.BAND_SIGMA_TILE == dv.HEIGHT_SIGMA_TILE[1::2]
    assert sorted(i for lo, hi in dv.DETAIL_BANDS.values() for i in range(lo, hi + 1)) == list(range(8))


def ref_box(x, ry, rx, wrap):
    """Box mean by summing shifted copies: np.roll on the torus, or a half-sample symmetric pad."""
    h, w = x.shape
    if wrap:
        acc = sum(np.roll(x, (i, j), (0, 1)) for i in range(-ry, ry + 1) for j in range(-rx, rx + 1))
        return acc / ((2 * ry + 1) * (2 * rx + 1))
    p = np.pad(x, ((ry, ry), (rx, rx)), mode="symmetric")
    out = np.zeros((h, w))
    for i in range(h):
        for j in range(w):
            out[i, j] = p[i:i + 2 * ry + 1, j:j + 2 * rx + 1].mean()
    return out


@pytest.mark.parametrize("wrap", [True, False])
@pytest.mark.parametrize("radius", [0, 1, (2, 5), 6, 15])
def test_box_mean_matches_shifted_copies(wrap, radius):
    x = np.random.default_rng(15).random((13, 17))
    ry, rx = (radius, radius) if np.ndim(radius) == 0 else radius
    if not wrap and max(ry - 12, rx - 16) > 0:
        ry, rx = min(ry, 12), min(rx, 16)  # a mirror reaches at most one period
    assert np.abs(dv.box_mean(x, (ry, rx), wrap=wrap) - ref_box(x, ry, rx, wrap)).max() < 1e-6


def ref_guided(p, g, r, eps):
    """He et al.'s guided filter, window by window on the torus (explicit loops)."""
    h, w = p.shape
    a = np.zeros((h, w))
    b = np.zeros((h, w))
    for i in range(h):
        for j in range(w):
            rows = [(i + k) % h for k in range(-r, r + 1)]
            cols = [(j + k) % w for k in range(-r, r + 1)]
            gw = g[np.ix_(rows, cols)].ravel()
            pw = p[np.ix_(rows, cols)].ravel()
            cov = (gw * pw).mean() - gw.mean() * pw.mean()
            a[i, j] = cov / (gw.var() + eps)
            b[i, j] = pw.mean() - a[i, j] * gw.mean()
    out = np.zeros((h, w))
    for i in range(h):
        for j in range(w):
            rows = [(i + k) % h for k in range(-r, r + 1)]
            cols = [(j + k) % w for k in range(-r, r + 1)]
            out[i, j] = a[np.ix_(rows, cols)].mean() * g[i, j] + b[np.ix_(rows, cols)].mean()
    return out


def test_guided_filter_matches_window_by_window_reference():
    rng = np.random.default_rng(16)
    p = rng.random((9, 11))
    g = rng.random((9, 11))
    for r, eps in ((1, 0.01), (2, 0.1)):
        assert np.abs(dv.guided_filter(p, g, r, eps) - ref_guided(p, g, r, eps)).max() < 1e-5


def test_plateaus_flatten_speckle_and_keep_steps():
    rng = np.random.default_rng(17)
    step = np.zeros((128, 128))
    step[:, 64:] = 1.0
    noisy = step + 0.05 * rng.normal(size=step.shape)
    out = dv.plateaus(noisy)
    flat = (slice(None), slice(10, 54))
    assert out[flat].std() < 0.5 * noisy[flat].std()
    assert abs((out[:, 70:120].mean() - out[:, 10:54].mean()) - 1.0) < 0.05
    # The step stays sharp: within a few texels of the edge the level is already reached.
    prof = out.mean(axis=0)
    assert prof[60] < 0.2 and prof[68] > 0.8
    assert np.array_equal(dv.plateaus(noisy, radius_tile=0), noisy.astype(np.float32))
    assert np.all(dv.plateaus(np.full((8, 8), 3.0)) == 3.0)


def test_presets_are_well_formed():
    for name, p in dv.PRESETS.items():
        w = np.array(p["weights"], dtype=float)
        assert w.shape == (len(dv.HEIGHT_CHANNELS), 8), name
        assert np.all(np.isfinite(w)) and np.abs(w).max() == 1.0, name
    for old in ("default", "stone", "bricks", "fabric", "metal"):  # names from before the corpus
        assert old in dv.PRESETS


# ------------------------------------------------------------------ key light

def lit_photo(height, azimuth_deg, elevation_deg=40.0):
    """Lambert shading of z = 0.05 height under a light from the given azimuth (counter-clockwise
    from +s; t upwards): the photograph of an evenly coloured relief."""
    h, w = height.shape
    z = 0.05 * height.astype(np.float64)
    p = (np.roll(z, -1, 1) - np.roll(z, 1, 1)) * w / 2
    q = (np.roll(z, 1, 0) - np.roll(z, -1, 0)) * h / 2
    n = np.stack([-p, -q, np.ones_like(p)], -1)
    n /= np.linalg.norm(n, axis=-1, keepdims=True)
    a, e = np.radians(azimuth_deg), np.radians(elevation_deg)
    light = np.array([np.cos(e) * np.cos(a), np.cos(e) * np.sin(a), np.sin(e)])
    return np.clip(n @ light, 0, 1).astype(np.float32)


@pytest.mark.parametrize("azimuth", [0.0, 90.0, 135.0, 250.0])
def test_key_light_shading_is_integrated_back_to_the_relief(azimuth):
    rng = np.random.default_rng(9)
    height = ndimage.gaussian_filter(rng.random((128, 160)), 5.0, mode="grid-wrap")
    height = (height - height.min()) / np.ptp(height)
    photo = lit_photo(height, azimuth)
    truth_depth = 1.0 - height

    def corr(d):
        return np.corrcoef(d.ravel(), truth_depth.ravel())[0, 1]

    # The shading alone is a slope, nearly uncorrelated with the relief; integrated along the
    # light it is the relief; integrated against it, the relief turned over.
    assert abs(corr(dv.derive_depth(photo))) < 0.5
    assert corr(dv.derive_depth(photo, light=azimuth, light_weight=10.0)) > 0.85
    assert corr(dv.derive_depth(photo, light=azimuth + 180.0, light_weight=10.0)) < -0.85


def test_shading_signal_shift_in_shift_out_and_option_errors():
    rng = np.random.default_rng(10)
    x = rng.random((40, 56), dtype=np.float32)
    s = dv.shading_signal(x, 30.0)
    assert abs(float(s.mean())) < 1e-5 and np.all(np.isfinite(s))
    assert np.allclose(dv.shading_signal(np.roll(x, (7, -11), (0, 1)), 30.0), np.roll(s, (7, -11), (0, 1)), atol=1e-5)
    m = dv.shading_signal(x, 30.0, wrap=False)
    assert m.shape == x.shape and np.all(np.isfinite(m))
    for bad in ("x", math.nan, math.inf):
        with pytest.raises(UsageError, match="--light"):
            dv.check_light(bad, 1.0)
    for bad in (-1.0, math.nan):
        with pytest.raises(UsageError, match="--light-weight"):
            dv.check_light(90.0, bad)


def test_results_do_not_depend_on_the_thread_count():
    from mrtool import threads
    from mrtool.integrate import integrate_normals

    rng = np.random.default_rng(11)
    x = rng.random((512, 384), dtype=np.float32)
    out = []
    try:
        for n in (1, 2):
            threads.configure(n)
            d = dv.derive_depth(x, light=45.0)
            m = dv.derive_depth(x, wrap=False)
            z, ds = integrate_normals(maps.normals_from_slopes(*maps.depth_slopes(d, 0.1)))
            out.append((d, m, z, ds))
    finally:
        threads.configure(None)
    (d1, m1, z1, s1), (d2, m2, z2, s2) = out
    assert np.array_equal(d1, d2) and np.array_equal(m1, m2) and np.array_equal(z1, z2) and s1 == s2
