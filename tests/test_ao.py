"""mrtool.ao: the paper's texture-space AO against a brute-force ground truth, plus hand-worked cases.

The ground truth (tests/naive/ao.py) is the conventions' definition evaluated slowly: 128+ azimuths,
every grid-line crossing and three points inside every cell piece of the bilinear surface, marching
until nothing farther can rise above the horizon. Accuracy targets are the issue's (D = 50, unfiltered).
"""

from __future__ import annotations

import functools
import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from mrtool import ao, io, maps, synth
from mrtool.errors import UsageError

from .conftest import FIXTURES
from .naive.ao import naive_ao

REF_AZIMUTHS = 128


def downscale(a, n):
    """Block mean down to n x n (crop to a multiple first)."""
    s = a.shape[0] // n
    a = a[: s * n, : s * n]
    return a.reshape(n, s, n, s).mean(axis=(1, 3)).astype(np.float32)


def real_depth(n=32):
    img = io.read_image(FIXTURES / "redeclipse_wicked_wickedstone5" / "wickedstone5z.jpg")
    return downscale(maps.depth_from_image(img, height=True), n)


@functools.cache
def case(name):
    """(depth, depth_scale) of a named test map."""
    table = {
        "sine": lambda: (synth.synth("sine", 32), 0.1),
        "pits": lambda: (synth.synth("pits", 32, radius=10), 0.1),
        "grooves": lambda: (synth.synth("grooves", 32, half_width=6), 0.1),
        "bricks-0.05": lambda: (synth.synth("bricks", 32), 0.05),
        "bricks-0.1": lambda: (synth.synth("bricks", 32), 0.1),
        "noise-0.05": lambda: (synth.synth("noise", 32, seed=3), 0.05),
        "noise-0.1": lambda: (synth.synth("noise", 32, seed=3), 0.1),
        "real-0.05": lambda: (real_depth(32), 0.05),
        "real-0.1": lambda: (real_depth(32), 0.1),
        "nonsquare": lambda: (synth.depth_function("noise", 32, seed=5)(
            *np.meshgrid((np.arange(40) + 0.5) / 40, 1 - (np.arange(24) + 0.5) / 24)).astype(np.float32), 0.1),
    }
    return table[name]()


@functools.cache
def truth(name):
    d, s = case(name)
    return naive_ao(d, s, azimuths=REF_AZIMUTHS)


def errors(a, ref):
    e = np.abs(a.astype(np.float64) - ref)
    return float(e.mean()), float(np.percentile(e, 99))


# ----------------------------------------------------------------------------------------------
# the reference itself, on answers worked out by hand


def test_reference_flat_is_one_and_groove_matches_closed_form():
    assert np.array_equal(naive_ao(np.zeros((8, 8)), 0.1, azimuths=16), np.ones((8, 8)))
    # groove along t, depth H = 0.1 tile, reaching the top b = 6 texels from its centre column:
    # cos^2 of the horizon averaged over azimuth = 1 / sqrt(1 + (H / b)^2) on the centre line
    d = synth.synth("grooves", 32, half_width=6)
    ref = naive_ao(d, 0.1, azimuths=REF_AZIMUTHS)
    expect = 1 / math.sqrt(1 + (0.1 / (6 / 32)) ** 2)
    assert abs(ref[:, 16].mean() - expect) < 0.002
    assert np.ptp(ref[:, 16]) < 1e-9  # the groove is invariant along t


# ----------------------------------------------------------------------------------------------
# accuracy against the ground truth (D = 50, unfiltered)


@pytest.mark.parametrize("name", ["sine", "pits", "grooves"])
def test_smooth_maps_meet_accuracy(name):
    d, s = case(name)
    mean, p99 = errors(ao.bake_ao(d, s, filtered=False), truth(name))
    assert mean <= 0.004 and p99 <= 0.025, (mean, p99)


@pytest.mark.parametrize("name", ["bricks-0.05", "bricks-0.1", "noise-0.05", "noise-0.1",
                                  "real-0.05", "real-0.1", "nonsquare"])
def test_edgy_and_noisy_maps_meet_accuracy(name):
    d, s = case(name)
    mean, p99 = errors(ao.bake_ao(d, s, filtered=False), truth(name))
    assert mean <= 0.01 and p99 <= 0.05, (mean, p99)


def test_exact_near_field_beats_a_one_texel_near_field():
    # the texel's own neighbourhood decides much of the occlusion on steep maps: reading it from
    # the parallel line (near_steps=1) must be clearly worse than the default
    d, s = case("noise-0.1")
    ref = truth("noise-0.1")
    good = errors(ao.bake_ao(d, s, filtered=False), ref)[0]
    poor = errors(ao.bake_ao(d, s, filtered=False, near_steps=1), ref)[0]
    assert good < 0.5 * poor, (good, poor)


# ----------------------------------------------------------------------------------------------
# analytic values


@pytest.mark.parametrize("shape", [(1, 1), (1, 7), (5, 1), (16, 16), (12, 20)])
@pytest.mark.parametrize("filtered", [False, True])
def test_flat_and_constant_maps_give_exactly_one(shape, filtered):
    for value in (0.0, 0.37, 1.0):
        a = ao.bake_ao(np.full(shape, value, np.float32), 0.2, filtered=filtered)
        assert a.dtype == np.float32 and a.shape == shape
        assert np.all(a == 1.0)
    # a tiny relief is almost open sky; depth scale 0 is refused (maps.check_depth_scale)
    assert ao.bake_ao(synth.synth("noise", 16), 1e-9).min() > 1.0 - 1e-6


@pytest.mark.parametrize("n, radius, scale", [(64, 20, 0.1), (128, 32, 0.1), (96, 24, 0.12)])
def test_pit_centre_matches_closed_form(n, radius, scale):
    # flat-bottomed pit of depth H and rim radius R (tile units): 1 / (1 + (H / R)^2)
    a = ao.bake_ao(synth.synth("pits", n, radius=radius), scale, filtered=False)
    expect = 1 / (1 + (scale / (radius / n)) ** 2)
    assert abs(a[n // 2, n // 2] - expect) <= 0.01


@pytest.mark.parametrize("n, half, scale", [(64, 20, 0.1), (128, 24, 0.1), (128, 32, 0.2)])
def test_groove_centre_line_matches_closed_form(n, half, scale):
    a = ao.bake_ao(synth.synth("grooves", n, half_width=half), scale, filtered=False)
    expect = 1 / math.sqrt(1 + (scale / (half / n)) ** 2)
    assert np.all(np.abs(a[:, n // 2] - expect) <= 0.01)


def test_occluded_where_expected():
    # the pit floor is occluded, the plateau far from it is not (exactly 1)
    d = synth.synth("pits", 64, radius=12)
    a = ao.bake_ao(d, 0.1)
    assert a[32, 32] < 0.95
    assert a[0, 0] == 1.0


# ----------------------------------------------------------------------------------------------
# properties


finite_maps = st.tuples(st.integers(1, 12), st.integers(1, 12), st.integers(0, 2**31 - 1)).map(
    lambda t: np.random.default_rng(t[2]).random((t[0], t[1])).astype(np.float32))


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(finite_maps, st.floats(0.0, 0.5, exclude_min=True), st.sampled_from([3, 8, 50]))
def test_values_in_range_never_nan(d, scale, n):
    a = ao.bake_ao(d, scale, directions=n, filtered=False)
    assert a.shape == d.shape and a.dtype == np.float32
    assert np.all(np.isfinite(a)) and np.all((a >= 0) & (a <= 1))
    f = ao.bake_ao(d, scale, directions=n)
    assert np.all(np.isfinite(f)) and np.all((f >= 0) & (f <= 1))


@pytest.mark.parametrize("d", [
    np.round(np.linspace(0, 1, 64)[None, :] * np.ones((64, 1)) * 255) / 255,  # 8-bit ramp staircase
    np.floor(np.linspace(0, 8, 64, endpoint=False))[None, :].repeat(16, 0) / 8,  # coarse steps
    np.pad(np.ones((1, 1)), ((10, 5), (3, 12))),  # a single deep spike (pit of one texel)
    1 - np.pad(np.ones((1, 1)), ((10, 5), (3, 12))),  # a single tall spike
    np.array([[0.0, 1.0]] * 3),  # extreme contrast, tiny
], ids=["staircase-8bit", "steps", "pit-spike", "tall-spike", "2x3"])
@pytest.mark.parametrize("scale", [0.05, 1.0, 50.0])
def test_hard_inputs_stay_in_range(d, scale):
    a = ao.bake_ao(d.astype(np.float32), scale, filtered=False)
    assert np.all(np.isfinite(a)) and np.all((a >= 0) & (a <= 1))


def test_spike_occludes_its_neighbours_only_nearby():
    d = 1 - np.pad(np.ones((1, 1)), 15)  # 31 x 31, one tall texel in the middle
    a = ao.bake_ao(d.astype(np.float32), 0.5, filtered=False)
    assert a[15, 15] == 1.0  # the top sees the whole sky
    assert a[15, 16] < 1.0 and a[16, 15] < 1.0
    assert a[15, 16] < a[15, 20] <= 1.0


@settings(max_examples=15, deadline=None)
@given(st.integers(0, 2**31 - 1), st.floats(-0.5, 0.5))
def test_constant_depth_offset_changes_nothing(seed, offset):
    d = synth.synth("noise", 24, seed=seed % 1000)
    a = ao.bake_ao(d, 0.1, filtered=False)
    b = ao.bake_ao(d + np.float32(offset), 0.1, filtered=False)
    assert np.max(np.abs(a - b)) < 1e-5


@settings(max_examples=15, deadline=None)
@given(st.integers(0, 999), st.floats(0.01, 0.3), st.floats(1.0, 3.0))
def test_larger_depth_scale_never_raises_ao(seed, scale, factor):
    d = synth.synth("noise", 20, seed=seed)
    lo = ao.bake_ao(d, scale, filtered=False)
    hi = ao.bake_ao(d, scale * factor, filtered=False)
    assert np.all(hi <= lo + 1e-6)


@pytest.mark.parametrize("transform", ["roll", "flip-s", "flip-t", "transpose"])
def test_rolling_and_mirroring_commute(transform):
    d = synth.synth("noise", 64, seed=11)
    ops = {
        "roll": lambda a: np.roll(a, (17, -29), axis=(0, 1)),
        "flip-s": lambda a: a[:, ::-1],
        "flip-t": lambda a: a[::-1, :],
        "transpose": lambda a: a.T,
    }
    op = ops[transform]
    a = op(ao.bake_ao(d, 0.1, filtered=False))
    b = ao.bake_ao(np.ascontiguousarray(op(d)), 0.1, filtered=False)
    e = np.abs(a - b)
    assert e.mean() <= 0.01 and np.percentile(e, 99) <= 0.05, (e.mean(), np.percentile(e, 99))


def test_borders_as_good_as_the_inside():
    d, s = case("noise-0.1")
    e = np.abs(ao.bake_ao(d, s, filtered=False) - truth("noise-0.1"))
    border = np.concatenate([e[0], e[-1], e[:, 0], e[:, -1]])
    assert border.mean() <= 2 * e[4:-4, 4:-4].mean() + 0.002


# ----------------------------------------------------------------------------------------------
# splitting azimuths, threads, the stack's slow path


def test_partials_add_up_bit_identically():
    d = synth.synth("bricks", 48)
    whole = ao.bake_ao(d, 0.1)
    rng = np.random.default_rng(1)
    labels = rng.integers(0, 3, 50)
    parts = [ao.bake_ao_partial(d, 0.1, 50, np.flatnonzero(labels == k)) for k in range(3)]
    assert np.array_equal(ao.finish_ao(*parts), whole)
    assert np.array_equal(ao.finish_ao(*reversed(parts), filtered=False), ao.bake_ao(d, 0.1, filtered=False))
    one = [ao.bake_ao_partial(d, 0.1, 50, [j]) for j in range(50)]
    assert np.array_equal(ao.finish_ao(*one), whole)


def test_finish_refuses_incomplete_or_mixed_partials():
    d = synth.synth("sine", 16)
    a = ao.bake_ao_partial(d, 0.1, 8, range(4))
    with pytest.raises(UsageError, match="missing"):
        ao.finish_ao(a)
    with pytest.raises(UsageError, match="repeated"):
        ao.finish_ao(a, a, ao.bake_ao_partial(d, 0.1, 8, range(4, 8)))
    with pytest.raises(UsageError, match="disagree"):
        ao.finish_ao(a, ao.bake_ao_partial(d, 0.2, 8, range(4, 8)))
    with pytest.raises(UsageError):
        ao.finish_ao(np.zeros((16, 16)))
    with pytest.raises(UsageError, match=r"\[0, 8\)"):
        ao.bake_ao_partial(d, 0.1, 8, [8])


def test_thread_count_does_not_change_a_byte(monkeypatch):
    from mrtool import threads

    d = synth.synth("weave", 64)
    serial = ao.bake_ao(d, 0.1)  # small maps run the kernels on one thread
    monkeypatch.setattr(ao, "PARALLEL_MIN_TEXELS", 1)  # threads from the first texel on
    old = threads.current()
    try:
        runs = []
        for n in (1, 2, 3, 5):  # more threads than azimuths per batch, and odd splits
            threads.configure(n)
            runs.append(ao.bake_ao(d, 0.1).tobytes())
    finally:
        threads.configure(old)
    assert all(r == serial.tobytes() for r in runs)


def test_stack_regrowth_gives_the_same_result(monkeypatch):
    d = synth.synth("sine", 32, periods=1)  # long smooth slopes: long hulls
    ref = ao.bake_ao(d, 0.2, filtered=False)
    monkeypatch.setattr(ao, "STACK_START", 2)
    assert np.array_equal(ao.bake_ao(d, 0.2, filtered=False), ref)


# ----------------------------------------------------------------------------------------------
# the low-pass filter


@pytest.mark.parametrize("directions", [6, 50])
def test_a_plateau_with_one_pit_stays_unoccluded_at_any_depth_scale(directions):
    """Heights were measured up from the deepest point: at depth scale 1e6 a plateau with one pit sat
    at 1e6, and its rounding read as horizons (AO 0.58 at D = 6, 0.85 at D = 50, on every plateau
    texel). From the top down the plateau is exactly 0 and nothing on it is occluded."""
    d = np.zeros((64, 64), np.float32)
    d[20, 30] = 1.0
    for scale in (1e6, 3e4, 1e3, 0.1):
        a = ao.bake_ao(d, scale, directions=directions, filtered=False)
        plateau = np.ones_like(a, bool)
        plateau[20, 30] = False
        assert np.all(a[plateau] == 1.0), (scale, float(a[plateau].min()))


def _filter_reference(raw):
    """The paper's filter, written out: the 3x3 binomial (wrapped) at occluded texels, blended in by
    min(1, (1 - a) / FILTER_RAMP); unoccluded texels exactly 1."""
    raw = raw.astype(np.float64)
    k = np.array([1.0, 2.0, 1.0])
    blur = sum(k[i] * k[j] * np.roll(raw, (1 - i, 1 - j), axis=(0, 1)) for i in range(3) for j in range(3)) / 16
    share = np.minimum(1.0, (1.0 - raw) / ao.FILTER_RAMP)
    return np.where(raw < 1.0, raw + share * (blur - raw), 1.0)


@pytest.mark.parametrize("kind", ["bricks", "noise"])
def test_filter_is_the_binomial_at_occluded_texels_only(kind):
    d = synth.synth(kind, 32)
    raw = ao.bake_ao(d, 0.1, filtered=False)
    got = ao.bake_ao(d, 0.1)
    assert np.allclose(got, _filter_reference(raw), atol=1e-6)
    assert np.all(got[raw == 1.0] == 1.0)
    deep = raw < 1.0 - ao.FILTER_RAMP   # where the ramp is full: the paper's binomial itself
    r64 = raw.astype(np.float64)
    binomial = (4 * r64 + 2 * sum(np.roll(r64, s, a) for s in (1, -1) for a in (0, 1))
                + sum(np.roll(r64, (i, j), (0, 1)) for i in (1, -1) for j in (1, -1))) / 16
    assert deep.any() and np.allclose(got[deep], binomial[deep], atol=1e-6)


def test_the_filter_does_not_jump_with_the_last_bit_of_the_estimate():
    """A texel at 0.9999996 (a local maximum a line grazes) became its neighbours' mean, 0.556, and
    the same texel at 1.0 (the map shifted a row) stayed 1: the filter's gate at exactly 1 turned
    1e-7 into 0.44. Blended in, the filtered map moves as little as the raw one near 1."""
    rng = np.random.default_rng(0)
    raw = np.clip(rng.random((24, 24)) * 0.6 + 0.3, 0, 1).astype(np.float32)
    raw[5, 7] = 1.0
    nudged = raw.copy()
    nudged[5, 7] = np.nextafter(np.float32(1.0), np.float32(0.0)) - np.float32(3e-7)
    a, b = (np.empty_like(raw) for _ in range(2))
    ao._lowpass_occluded(raw, a)
    ao._lowpass_occluded(nudged, b)
    assert a[5, 7] == 1.0 and abs(float(b[5, 7]) - 1.0) < 1e-3   # (was 0.44)
    assert np.abs(a - b).max() < 1e-3


# ----------------------------------------------------------------------------------------------
# Eq. 6


def test_rescale_matches_formula_and_limits():
    a = np.linspace(0, 1, 101, dtype=np.float32)
    for k in (0.25, 0.5, 1.0, 2.0, 3.0):
        expect = a / (k * k * (1 - a.astype(np.float64)) + a)
        expect[0] = 0.0
        assert np.allclose(ao.rescale_ao(a, k), expect, atol=1e-7)
    assert np.array_equal(ao.rescale_ao(a, 1.0), a)
    assert np.all(ao.rescale_ao(a, 0.0) == 1.0)
    assert ao.rescale_ao(np.ones((3, 3)), 5.0).min() == 1.0
    r = ao.rescale_ao(a, 2.0)
    assert np.all(np.diff(r) >= 0) and np.all(r <= a)  # deeper relief: darker, order kept


def test_rescale_in_blocks_gives_the_same_bytes(monkeypatch):
    a = np.random.default_rng(8).random((13, 11)).astype(np.float32)
    whole = ao.rescale_ao(a, 2.5)
    monkeypatch.setattr(ao, "RESCALE_BLOCK", 7)
    blocks = ao.rescale_ao(a, 2.5)
    assert blocks.shape == a.shape and blocks.dtype == np.float32
    np.testing.assert_array_equal(blocks, whole)
    with pytest.raises(UsageError, match="AO values must be in"):
        ao.rescale_ao(np.r_[a.ravel(), 1.5], 2.0)


def test_rescale_approximates_rebaking():
    d = synth.synth("noise", 48, seed=2)
    base = ao.bake_ao(d, 0.05, filtered=False)
    for k in (0.5, 2.0):
        rebaked = ao.bake_ao(d, 0.05 * k, filtered=False)
        e = np.abs(ao.rescale_ao(base, k) - rebaked)
        # the paper's approximation (psa ~ pi r^2): good, not exact
        assert e.mean() < 0.02, (k, e.mean())


@pytest.mark.parametrize("k", [-1.0, float("nan"), float("inf"), "x"])
def test_rescale_refuses_bad_scale(k):
    with pytest.raises(UsageError):
        ao.rescale_ao(np.ones((2, 2)), k)


def test_rescale_refuses_bad_values():
    with pytest.raises(UsageError, match=r"\[0, 1\]"):
        ao.rescale_ao(np.array([[1.5]]), 2.0)
    with pytest.raises(UsageError, match="NaN"):
        ao.rescale_ao(np.array([[np.nan]]), 2.0)


# ----------------------------------------------------------------------------------------------
# validation at the edge


@pytest.mark.parametrize("kwargs, match", [
    ({"depth": np.zeros(5)}, "2-D"),
    ({"depth": np.zeros((0, 4))}, "2-D"),
    ({"depth": np.array([[np.nan, 0.0]])}, "NaN"),
    ({"depth_scale": -0.1}, "depth scale"),
    ({"depth_scale": float("nan")}, "depth scale"),
    ({"directions": 2}, "directions"),
    ({"directions": 50.0}, "directions"),
    ({"directions": True}, "directions"),
    ({"directions": 100000}, "directions"),
])
def test_bad_arguments_are_usage_errors(kwargs, match):
    args = {"depth": np.zeros((4, 4)), "depth_scale": 0.1}
    args.update(kwargs)
    d = args.pop("depth")
    s = args.pop("depth_scale")
    with pytest.raises(UsageError, match=match):
        ao.bake_ao(d, s, **args)


@pytest.mark.parametrize("parallel", [False, True])
def test_line_order_and_direct_sweeps_agree_bit_for_bit(monkeypatch, parallel):
    # _sweep_sheared (line-order scratch, columns rotated back in place) against the direct sweep,
    # on shapes whose lines chain into one cycle, several cycles, and with k = 0 rows (gcd cases),
    # non-square maps in both orientations and a map narrower than the near field; both kernels'
    # serial twins and parallel forms
    if parallel:
        monkeypatch.setattr(ao, "PARALLEL_MIN_TEXELS", 1)
    for shape in [(32, 32), (24, 40), (40, 24), (7, 50), (50, 7), (3, 50), (33, 31)]:
        d = synth.synth("noise", 64, seed=11)[: shape[0], : shape[1]]
        a = ao.bake_ao(d, 0.1, filtered=False)
        with monkeypatch.context() as m:
            m.setattr(ao, "LINE_ORDER", False)
            b = ao.bake_ao(d, 0.1, filtered=False)
        assert a.tobytes() == b.tobytes(), shape


@pytest.mark.parametrize("shape, directions", [((32, 32), 8), ((32, 64), 17), ((64, 32), 27), ((24, 40), 49)])
def test_diagonal_lines_sweep_the_same_bytes_in_line_order_and_direct(monkeypatch, shape, directions):
    # azimuths whose lines move one row per column (k = +-w of their frame: through texel centres,
    # the cells' peak and quarter points on the hull); on the non-square maps a line visits 2 rows
    # of the line-order scratch before it closes (its cells' corners are read across that seam)
    assert any(abs(a.k) == (shape[1] if a.frame == "x" else shape[0]) for a in ao._plan(*shape, directions))
    noise = [np.random.default_rng(seed).random(shape).astype(np.float32) for seed in (1, 2)]
    for d in noise + [synth.synth("bricks", 64)[: shape[0], : shape[1]]]:
        a = ao.bake_ao(d, 0.2, directions=directions, filtered=False)
        monkeypatch.setattr(ao, "LINE_ORDER", False)
        b = ao.bake_ao(d, 0.2, directions=directions, filtered=False)
        monkeypatch.setattr(ao, "LINE_ORDER", True)
        assert a.tobytes() == b.tobytes()


def test_recomputing_azimuth_zero_gives_the_same_bytes(monkeypatch):
    # large maps compute azimuth 0 twice rather than hold its radii over the whole bake
    d = synth.synth("bricks", 40)
    held = ao.bake_ao(d, 0.1, directions=12, filtered=False)
    assert ao._order(12, set(range(12)), 40 * 40) == list(range(12))
    monkeypatch.setattr(ao, "RECOMPUTE_MIN_TEXELS", 1)
    assert ao._order(12, set(range(12)), 40 * 40) == list(range(12)) + [0]
    assert ao.bake_ao(d, 0.1, directions=12, filtered=False).tobytes() == held.tobytes()
    # and for splits, where azimuth 0 may be needed only to close the polygon (then it comes last)
    assert ao._order(12, {10, 11}, 40 * 40) == [10, 11, 0]
    for groups in ([range(0, 5), range(5, 12)], [[11], range(11)], [[0, 11], range(1, 11)],
                   [[0, 3, 6, 9], [1, 4, 7, 10], [2, 5, 8, 11]]):
        parts = [ao.bake_ao_partial(d, 0.1, 12, g) for g in groups]
        assert ao.finish_ao(*parts, filtered=False).tobytes() == held.tobytes(), groups


def test_radii_pool_stays_small(monkeypatch):
    # radii live in a pool of batch size + 2 slabs: every triangle of the polygon is added once,
    # with no slab left over at the end, for whole bakes and for scattered splits
    calls = []
    real = ao._radii

    def spy(frames, scratch, items, near, nearest, pool):
        calls.append(len(items))
        assert pool.shape[0] == ao._batch_size(*frames[items[0][0].frame][0].shape) + 2
        return real(frames, scratch, items, near, nearest, pool)

    monkeypatch.setattr(ao, "_radii", spy)
    d = synth.synth("noise", 24, seed=3)
    ao.bake_ao_partial(d, 0.1, 16, range(16))
    assert sum(calls) == 16
    calls.clear()
    ao.bake_ao_partial(d, 0.1, 16, [1, 5, 9, 15])
    assert sum(calls) == 8  # each chosen azimuth and its successor
