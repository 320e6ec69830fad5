"""Relief intersection kernels against the brute-force reference and hand-worked answers."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mrtool import synth
from mrtool.errors import UsageError
from mrtool.preview import relief as R

from .naive.preview import bilinear_depth, brute_force_hit, stack_depth


def _rays(n, seed, max_slope):
    rng = np.random.default_rng(seed)
    s0 = rng.random(n) * 3 - 1
    t0 = rng.random(n) * 3 - 1
    ang = rng.random(n) * 2 * np.pi
    sl = rng.random(n) * max_slope
    return s0, t0, np.cos(ang) * sl, np.sin(ang) * sl


def _walls(size=32):
    """One-texel walls (depth 0) on a deep floor (depth 1): the feature linear search misses."""
    d = np.ones((size, size), np.float32)
    d[:, ::8] = 0.0
    d[::8, :] = 0.0
    return d


MAPS = {
    "noise": lambda: synth.synth("noise", 32, seed=3),
    "bricks": lambda: synth.synth("bricks", 32),
    "walls": _walls,
    "random": lambda: np.random.default_rng(7).random((16, 24)).astype(np.float32),
}


def _texel_error(depth, s0, t0, sd, td, d_a, d_b):
    """Distance between two hits along the same rays, in texels of the map."""
    h, w = depth.shape
    return np.hypot(sd * (d_a - d_b) * w, td * (d_a - d_b) * h)


@pytest.mark.parametrize("name", sorted(MAPS))
def test_exact_matches_brute_force(name):
    depth = MAPS[name]()
    s0, t0, sd, td = _rays(600, 1, max_slope=0.4)
    ref = brute_force_hit([(depth, 1.0, 1.0)], s0, t0, sd, td)
    got = R.intersect(R.depth_stack([(depth, 1.0, 1.0)]), s0, t0, sd, td)
    err = _texel_error(depth, s0, t0, sd, td, got, ref)
    assert np.mean(err <= 0.5) >= 0.995, np.sort(err)[-10:]
    # the hit lies on the surface (the solve is exact, not a step)
    surf = bilinear_depth(depth, s0 + sd * got, t0 + td * got)
    assert np.all(np.abs(surf - got) < 1e-6) or name == "walls"
    assert np.all((got >= 0) & (got <= 1)) and np.all(np.isfinite(got))


@pytest.mark.parametrize("name", sorted(MAPS))
def test_mip_traversal_equals_plain_traversal(name):
    depth = MAPS[name]()
    s0, t0, sd, td = _rays(2000, 2, max_slope=2.0)
    st_ = R.depth_stack([(depth, 1.0, 1.0)])
    a = R.intersect(st_, s0, t0, sd, td)
    b = R.intersect(st_, s0, t0, sd, td, use_mip=False)
    np.testing.assert_allclose(a, b, atol=1e-9)


def test_flat_map_hits_its_depth():
    for c in (0.0, 0.25, 1.0):
        depth = np.full((8, 8), c, np.float32)
        s0, t0, sd, td = _rays(200, 3, 1.0)
        for search in ("exact", "linear"):
            got = R.intersect(R.depth_stack([(depth, 1.0, 1.0)]), s0, t0, sd, td, search=search, refine=30)
            np.testing.assert_allclose(got, c, atol=1e-6 if search == "exact" else 1e-6 + 1.0 / 32)


def test_vertical_ray_hits_the_bilinear_depth_below_it():
    depth = synth.synth("noise", 16, seed=1)
    rng = np.random.default_rng(0)
    s0, t0 = rng.random(300), rng.random(300)
    got = R.intersect(R.depth_stack([(depth, 1.0, 1.0)]), s0, t0, 0.0, 0.0)
    np.testing.assert_allclose(got, bilinear_depth(depth, s0, t0), atol=1e-6)


def test_groove_worked_by_hand():
    # groove of depth 1 along t, 8 texels wide in a 32-texel map (columns 12..19 at depth 1).
    depth = np.zeros((32, 32), np.float32)
    depth[:, 12:20] = 1.0
    # vertical ray into the middle of the groove: floor at d = 1
    st_ = R.depth_stack([(depth, 1.0, 1.0)])
    assert R.intersect(st_, 16 / 32, 0.5, 0.0, 0.0)[0] == pytest.approx(1.0)
    # start above the groove's centre, move +s by 32 texels per unit depth (45 degrees in texels):
    # the far wall ramps from d = 1 at col 19 to d = 0 at col 20 (bilinear between centres), so
    # X(d) = 16 + 32 d meets 1 - (X - 19) when d = 4/33.
    x0 = 16.0
    d = R.intersect(st_, (x0 + 0.5) / 32, 0.5, 1.0, 0.0)[0]
    assert d == pytest.approx(4.0 / 33.0, abs=1e-9)


def test_pit_worked_by_hand():
    # one deep texel (a pit) in a flat map at depth 0: a vertical ray at the pit's centre reaches 1
    depth = np.zeros((9, 9), np.float32)
    depth[4, 4] = 1.0
    st_ = R.depth_stack([(depth, 1.0, 1.0)])
    assert R.intersect(st_, 4.5 / 9, 1 - 4.5 / 9, 0.0, 0.0)[0] == pytest.approx(1.0)
    # any ray starting on the flat part hits immediately, at d = 0
    assert R.intersect(st_, 0.5 / 9, 0.5 / 9, 0.3, 0.2)[0] == 0.0


def test_linear_search_misses_thin_walls_exact_does_not():
    depth = _walls(64)
    s0, t0, sd, td = _rays(2000, 5, max_slope=0.6)
    ref = brute_force_hit([(depth, 1.0, 1.0)], s0, t0, sd, td)
    st_ = R.depth_stack([(depth, 1.0, 1.0)])
    exact = _texel_error(depth, s0, t0, sd, td, R.intersect(st_, s0, t0, sd, td), ref)
    lin = _texel_error(depth, s0, t0, sd, td, R.intersect(st_, s0, t0, sd, td, search="linear", steps=16, refine=6), ref)
    assert np.mean(exact <= 0.5) >= 0.995
    assert np.mean(lin <= 0.5) < 0.9  # the known failure of the linear search: walls thinner than a step
    # more steps help the linear search
    lin256 = _texel_error(depth, s0, t0, sd, td, R.intersect(st_, s0, t0, sd, td, search="linear", steps=256, refine=6), ref)
    assert np.mean(lin256 <= 0.5) > np.mean(lin <= 0.5)


def test_layer_stack_equals_baked_stack():
    a = synth.synth("noise", 16, seed=1)
    b = synth.synth("bricks", 16)
    s0, t0, sd, td = _rays(800, 6, 0.5)
    # Eq. 2 with the same tile: the weighted mean, baked, is the same surface
    stack = R.depth_stack([(a, 1.0, 1.0), (b, 1.0, 0.3)])
    baked = R.depth_stack([((a + 0.3 * b) / 1.3, 1.0, 1.0)])
    np.testing.assert_allclose(R.intersect(stack, s0, t0, sd, td), R.intersect(baked, s0, t0, sd, td), atol=1e-5)
    # tile 2 is the map repeated 2 x 2
    tiled = R.depth_stack([(np.tile(b, (2, 2)), 1.0, 1.0)])
    np.testing.assert_allclose(R.intersect(R.depth_stack([(b, 2.0, 1.0)]), s0, t0, sd, td),
                               R.intersect(tiled, s0, t0, sd, td), atol=1e-9)


def test_fractional_tile_stack_matches_brute_force():
    a = synth.synth("noise", 16, seed=2)
    b = synth.synth("sine", 8, periods=1)
    layers = [(a, 1.0, 1.0), (b, 2.5, 0.5)]
    s0, t0, sd, td = _rays(400, 8, 0.4)
    ref = brute_force_hit(layers, s0, t0, sd, td)
    got = R.intersect(R.depth_stack(layers), s0, t0, sd, td)
    err = _texel_error(a, s0, t0, sd, td, got, ref)
    assert np.mean(err <= 0.5) >= 0.995
    np.testing.assert_allclose(stack_depth(layers, s0 + sd * got, t0 + td * got), got, atol=1e-6)


def test_zero_weight_layers_are_dropped_and_all_zero_is_an_error():
    a = synth.synth("noise", 8, seed=1)
    st_ = R.depth_stack([(a, 1.0, 1.0), (np.zeros((4, 4)), 3.0, 0.0)])
    assert st_.dh.tolist() == [8] and st_.nlev > 0  # a single layer: the pyramid is used
    with pytest.raises(UsageError, match="wd"):
        R.depth_stack([(a, 1.0, 0.0)])


def test_max_mip_is_conservative():
    d = np.random.default_rng(3).random((13, 10)).astype(np.float32)  # odd sizes
    levels = R.max_mip(d)
    assert levels[-1].shape == (1, 1) and levels[-1][0, 0] == d.min()
    # every cell's min corner is >= the level-k node above it
    cell = levels[0]
    for k, lv in enumerate(levels):
        for r in range(cell.shape[0]):
            for c in range(cell.shape[1]):
                assert lv[r >> k, c >> k] <= cell[r, c]


def test_bad_options_are_usage_errors():
    st_ = R.depth_stack([(np.zeros((4, 4)), 1.0, 1.0)])
    with pytest.raises(UsageError, match="--search"):
        R.intersect(st_, 0.0, 0.0, 0.0, 0.0, search="fast")
    with pytest.raises(UsageError, match="--steps"):
        R.intersect(st_, 0.0, 0.0, 0.0, 0.0, search="linear", steps=0)
    with pytest.raises(UsageError, match="tile"):
        R.depth_stack([(np.zeros((4, 4)), -1.0, 1.0)])


@settings(max_examples=25, deadline=None)
@given(shift_r=st.integers(0, 15), shift_c=st.integers(0, 15), seed=st.integers(0, 1000))
def test_shift_in_shift_out(shift_r, shift_c, seed):
    depth = synth.synth("noise", 16, seed=seed % 7)
    s0, t0, sd, td = _rays(64, seed, 0.8)
    a = R.intersect(R.depth_stack([(depth, 1.0, 1.0)]), s0, t0, sd, td)
    # rolling the map by (r, c) texels moves its content right by c/W and down by r/H
    moved = np.roll(depth, (shift_r, shift_c), (0, 1))
    b = R.intersect(R.depth_stack([(moved, 1.0, 1.0)]), s0 + shift_c / 16, t0 - shift_r / 16, sd, td)
    np.testing.assert_allclose(a, b, atol=1e-6)


@settings(max_examples=25, deadline=None)
@given(offset=st.floats(0.0, 0.5), seed=st.integers(0, 1000))
def test_constant_depth_offset_only_moves_the_start(offset, seed):
    depth = synth.synth("noise", 16, seed=seed % 5) * 0.5
    s0, t0, sd, td = _rays(64, seed, 0.8)
    # the offset map seen from d = offset is the original seen from d = 0: same path, same hit
    a = R.intersect(R.depth_stack([(depth, 1.0, 1.0)]), s0 + sd * offset, t0 + td * offset, sd, td)
    b = R.intersect(R.depth_stack([(depth + np.float32(offset), 1.0, 1.0)]), s0, t0, sd, td)
    # compare hit positions (the offset map's hit is `offset` deeper)
    np.testing.assert_allclose(b - offset, a, atol=2e-6)


@settings(max_examples=20, deadline=None)
@given(seed=st.integers(0, 10000), slope=st.floats(0.0, 50.0), search=st.sampled_from(["exact", "linear"]))
def test_hits_in_range_never_nan(seed, slope, search):
    depth = np.random.default_rng(seed).random((8, 8)).astype(np.float32)
    s0, t0, sd, td = _rays(50, seed, slope)
    got = R.intersect(R.depth_stack([(depth, 1.0, 1.0)]), s0, t0, sd, td, search=search)
    assert np.all(np.isfinite(got)) and np.all((got >= 0) & (got <= 1))


def test_stack_pyramid_skipping_equals_plain_walk():
    layers = [(synth.synth("noise", 32, seed=4), 1.0, 1.0), (_walls(16), 3.5, 0.4),
              (np.random.default_rng(2).random((5, 7)).astype(np.float32), 0.7, 0.2)]
    stack = R.depth_stack(layers)
    assert stack.nlev > 0
    s0, t0, sd, td = _rays(3000, 9, max_slope=1.5)
    a = R.intersect(stack, s0, t0, sd, td)
    b = R.intersect(stack, s0, t0, sd, td, use_mip=False)
    np.testing.assert_allclose(a, b, atol=1e-9)
